// Small fetch wrapper: JSON in and out, bearer auth, errors that say what went wrong.

export const API = "/api/v1";

export class ApiError extends Error {
  constructor(status, detail) {
    super(typeof detail === "string" ? detail : JSON.stringify(detail));
    this.status = status;
    this.detail = detail;
  }
}

/** True when the request never got an HTTP answer (server down, network gone), or a
 * 502/503/504. The server's own 503 says why (`detail`) and when to come back
 * (`retryAfter`, seconds); a proxy's leaves both null. */
export class Unreachable extends Error {
  constructor(message, detail = null, retryAfter = null) {
    super(message);
    this.detail = detail;
    this.retryAfter = retryAfter;
  }
}

export async function request(method, path, { token, body, signal } = {}) {
  const headers = { Accept: "application/json" };
  if (token) headers.Authorization = `Bearer ${token}`;
  if (body !== undefined) headers["Content-Type"] = "application/json";
  let response;
  try {
    response = await fetch(API + path, {
      method,
      headers,
      body: body === undefined ? undefined : JSON.stringify(body),
      signal,
      cache: "no-store",
    });
  } catch (err) {
    if (err.name === "AbortError") throw err;
    throw new Unreachable(String(err));
  }
  // A proxy in front of a stopped server answers 502/503/504: treat that as unreachable.
  if ([502, 503, 504].includes(response.status)) {
    const body = await response.json().catch(() => null);
    const detail = typeof body?.detail === "string" ? body.detail : null;
    const retry = Number(response.headers.get("Retry-After")) || null;
    throw new Unreachable(`HTTP ${response.status}`, detail, retry);
  }
  const text = await response.text();
  const data = text ? JSON.parse(text) : null;
  if (!response.ok)
    throw new ApiError(response.status, data?.detail ?? data ?? response.statusText);
  return { status: response.status, data, headers: response.headers };
}

/** The grid check ("grid 1x4: rows=1: must be in 2..12", "grid 12x4: grid x range ...
 * is beyond the reach") names the rows or the columns; x runs along the rows, y along
 * the columns. */
function gridField(reason) {
  if (!/^grid \d+x\d+:/.test(reason)) return null;
  return /\bcols\b|y range/.test(reason) ? "grid_cols" : "grid_rows";
}

/** Human-readable reasons from a 422 body, keyed by field name ("_" for the form). */
export function fieldErrors(detail) {
  const out = {};
  if (!Array.isArray(detail)) return out;
  for (const item of detail) {
    if (typeof item === "string") {
      // A domain check: "n_way=1 must be ..." belongs to its field, others to the form.
      const key = item.match(/^([a-z_]+)=/)?.[1] ?? gridField(item) ?? "_";
      out[key] = (out[key] ? out[key] + "; " : "") + item;
      continue;
    }
    const parts = Array.isArray(item.loc) ? item.loc : String(item.loc || "").split(".");
    const loc = parts.filter((p) => p !== "body" && p !== "");
    const key = loc.length ? String(loc[0]) : "_";
    out[key] = (out[key] ? out[key] + "; " : "") + item.msg;
  }
  return out;
}

export function sleep(ms) {
  return new Promise((resolve) => setTimeout(resolve, ms));
}
