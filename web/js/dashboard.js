// Researcher dashboard: token login, studies, a create form, live sessions, plots, export.

import { ApiError, API, Unreachable, fieldErrors, request } from "./api.js";
import { crowdBody, showPlatformLink } from "./crowd_form.js";
import { textsBody } from "./texts.js";
import { showReplay } from "./replay.js";
import { showQuality } from "./quality.js";

const $ = (id) => document.getElementById(id);
const TOKEN_KEY = "coachlab.researcher";
let token = sessionStorage.getItem(TOKEN_KEY);
let selectedStudy = null;
let selectedSession = null;
let timer = null;
/** The export formats a study row offers (docs/exports.md). */
/** A session's status in words. */
const STATUS_WORDS = {
  active: "answering",
  complete: "complete",
  screened_out: "screened out",
};
const EXPORTS = [
  ["jsonl", "JSON Lines"],
  ["csv", "CSV"],
  ["parquet", "Parquet"],
];

function showError(message) {
  $("error").textContent = message;
  $("error").hidden = !message;
}

/** What went wrong, in words for the researcher (never an exception's name). */
function problem(err) {
  if (err instanceof Unreachable) {
    return err.detail
      ? `The server cannot take requests right now: ${err.detail}.`
      : "The server cannot be reached right now; the dashboard refreshes once it is back.";
  }
  if (err instanceof ApiError) return err.message;
  return "Something on this page went wrong; reloading it may help.";
}

const api = (method, path, body) => request(method, path, { token, body });

async function login(candidate) {
  token = candidate;
  await api("GET", "/studies"); // 401 if the token is wrong
  sessionStorage.setItem(TOKEN_KEY, token);
  $("login").hidden = true;
  $("app").hidden = false;
  $("logout").hidden = false;
  await refreshStudies();
  let ticks = 0;
  // One refresh at a time: a tick that finds the last one still running (a slow server)
  // is skipped, so plots and tables are never fetched twice over, nor one load cut off
  // by the next.
  let running = false;
  timer = setInterval(() => {
    if (running) return;
    ticks += 1;
    running = true;
    const work = ticks % 3 === 0 ? refreshStudies() : refreshSessions();
    work
      .then(() => showError(""))
      .catch((e) => showError(problem(e)))
      .finally(() => {
        running = false;
      });
  }, 2000);
}

/** Replace a table body's rows, keeping the focus on the same control when it was in
 * the old rows (the tables refresh every few seconds). Controls carry data-focus-key. */
function replaceRows(tbody, rows) {
  const key = tbody.contains(document.activeElement)
    ? document.activeElement.dataset.focusKey
    : null;
  tbody.replaceChildren(...rows);
  if (key) tbody.querySelector(`[data-focus-key="${key}"]`)?.focus();
}

function cell(text) {
  const td = document.createElement("td");
  td.textContent = text;
  return td;
}

/** A table's only row when it has none: what will appear there, and when. */
function emptyRow(columns, text) {
  const tr = document.createElement("tr");
  tr.className = "empty";
  const td = cell(text);
  td.colSpan = columns;
  tr.append(td);
  return tr;
}

const ROLE_WORDS = [
  ["practice", "practice", "practice"],
  ["catch", "catch query", "catch queries"],
  ["repeat", "repeat", "repeats"],
];

/** "40 / 40" in the study's own terms (answers that count toward the budget), with the
 * practice answers (not data) and the catch and repeat queries (part of the budget)
 * said apart beneath. */
function answeredCell(s) {
  const td = cell(`${s.counts.data} / ${s.budget}`);
  td.className = "answered";
  const parts = ROLE_WORDS.filter(([k]) => s.counts[k] > 0).map(
    ([k, one, many]) => `${s.counts[k]} ${s.counts[k] === 1 ? one : many}`,
  );
  if (parts.length) {
    const note = document.createElement("span");
    note.className = "muted role-counts";
    note.textContent = parts.join(" · ");
    td.append(document.createElement("br"), note);
  }
  return td;
}

async function download(study, format) {
  const response = await fetch(`${API}/studies/${study.id}/export?format=${format}`, {
    headers: { Authorization: `Bearer ${token}` },
  });
  if (!response.ok) throw new ApiError(response.status, await response.text());
  const blob = await response.blob();
  const link = document.createElement("a");
  link.href = URL.createObjectURL(blob);
  link.download = `study-${study.id}.${format === "parquet" ? "parquet.zip" : format}`;
  document.body.append(link);
  link.click();
  link.remove();
}

async function refreshStudies() {
  const { data } = await api("GET", "/studies");
  const rows = data.data.map((study) => {
    const tr = document.createElement("tr");
    if (selectedStudy?.id === study.id) tr.classList.add("selected");
    const name = document.createElement("td");
    const pick = document.createElement("button");
    pick.className = "secondary study-name";
    pick.textContent = study.name;
    pick.title = study.name; // the whole name, where a long one is cut short
    pick.setAttribute("aria-label", `Show sessions of ${study.name}`);
    pick.dataset.focusKey = `study-${study.id}`;
    pick.addEventListener("click", () => selectStudy(study));
    name.append(pick);
    const join = document.createElement("td");
    const a = document.createElement("a");
    a.href = `/join/${study.id}`;
    a.textContent = `/join/${study.id}`;
    a.dataset.focusKey = `join-${study.id}`;
    join.append(a);
    const exp = document.createElement("td");
    exp.className = "actions";
    for (const [format, label] of EXPORTS) {
      const b = document.createElement("button");
      b.className = "secondary";
      b.textContent = label;
      b.dataset.export = format;
      b.dataset.focusKey = `export-${study.id}-${format}`;
      b.setAttribute("aria-label", `Export ${study.name} as ${b.textContent}`);
      b.addEventListener("click", () =>
        download(study, format).catch((e) => showError(problem(e))),
      );
      exp.append(b);
    }
    tr.append(name, cell(study.task), cell(study.mode), cell(String(study.n_sessions)), join, exp);
    return tr;
  });
  if (!rows.length)
    rows.push(
      emptyRow(6, "No studies yet: create one below, and it appears here with its join link."),
    );
  replaceRows($("studies"), rows);
  if (!selectedStudy && data.data.length) await selectStudy(data.data[0]);
}

async function selectStudy(study) {
  selectedStudy = study;
  selectedSession = null;
  $("sessions-study").textContent = `· ${study.name}`;
  showPlatformLink(study);
  await refreshStudies();
  await refreshSessions();
}

/** Show a plot, fetched only when it changed: the server names the data it drew in the
 * ETag and answers 304 (nothing drawn, nothing sent) while that data stays the same. The
 * image is swapped only for a new ETag, and the old picture is let go once the new one
 * has loaded, so no load is ever cut off by the next. */
async function showPlot(img, path) {
  const headers = { Authorization: `Bearer ${token}` };
  const shown = img.dataset.path === path ? img.dataset.etag : "";
  if (shown) headers["If-None-Match"] = shown;
  const response = await fetch(`${API}${path}`, { headers });
  if (response.status === 304 || !response.ok) return;
  const etag = response.headers.get("ETag") || "";
  const blob = await response.blob();
  if (etag && etag === shown) return; // the same picture: nothing to load
  const url = URL.createObjectURL(blob);
  const old = img.src;
  await new Promise((resolve) => {
    img.addEventListener("load", resolve, { once: true });
    img.addEventListener("error", resolve, { once: true });
    img.src = url;
  });
  img.dataset.path = path;
  img.dataset.etag = etag;
  img.dataset.bytes = String(blob.size);
  img.dataset.loaded = String(Number(img.dataset.loaded || 0) + 1);
  if (old.startsWith("blob:")) URL.revokeObjectURL(old);
}

/** The selected study's pool (sessions prepared ahead of joins) and clip cache. */
async function refreshPool() {
  const { data } = await api("GET", `/studies/${selectedStudy.id}/pool`);
  const pool = data.size
    ? `${data.ready} of ${data.pooled} pooled sessions ready (pool of ${data.size})`
    : "no pool";
  const rate = data.clip_cache_hit_rate;
  const cache =
    rate === null ? "" : ` · clip cache: ${Math.round(100 * rate)} % of ${data.clips} clips`;
  $("pool-state").textContent = `Ready to join: ${pool}${cache}`;
}

async function refreshSessions() {
  if (!selectedStudy) return;
  await refreshPool();
  const { data } = await api("GET", `/studies/${selectedStudy.id}/sessions`);
  const rows = data.data.map((s) => {
    const tr = document.createElement("tr");
    if (selectedSession === s.id) tr.classList.add("selected");
    const id = document.createElement("td");
    const pick = document.createElement("button");
    pick.className = "secondary";
    pick.textContent = s.id.slice(0, 8);
    pick.setAttribute("aria-label", `Show plots for session ${s.id}`);
    pick.dataset.focusKey = `session-${s.id}`;
    pick.addEventListener("click", () => {
      selectedSession = s.id;
      refreshSessions();
    });
    id.append(pick);
    const cov = s.metrics.coverage_by_episode;
    const si = s.metrics.si;
    const last = si.length ? si[si.length - 1] : null;
    tr.dataset.session = s.id;
    tr.append(
      id,
      cell(STATUS_WORDS[s.status] ?? s.status),
      answeredCell(s),
      cell(s.controller_text),
      cell(cov.length ? cov[cov.length - 1].toFixed(2) : "—"),
      cell(last ? `${last.estimate.toFixed(3)} / ${last.error?.toFixed(3) ?? "?"}` : "—"),
    );
    return tr;
  });
  if (!rows.length) {
    rows.push(
      emptyRow(
        6,
        "No sessions yet: each person who opens the join link appears here, with live " +
          "coverage and system-ID plots below.",
      ),
    );
  }
  replaceRows($("sessions"), rows);
  await showQuality(api, selectedStudy.id, $("quality-panel"));
  $("quality-panel").hidden = false;
  if (!selectedSession && data.data.length) selectedSession = data.data[0].id;
  $("plots").hidden = !selectedSession;
  if (selectedSession) {
    // A study's plots only: coverage for feedback steps, the SI estimate for preferences.
    const mode = selectedStudy.mode;
    $("plot-coverage").closest("figure").hidden = mode === "preference";
    $("plot-si").closest("figure").hidden = mode === "feedback";
    if (mode !== "preference") {
      await showPlot($("plot-coverage"), `/sessions/${selectedSession}/plots/coverage.png`);
    }
    if (mode !== "feedback") {
      await showPlot($("plot-si"), `/sessions/${selectedSession}/plots/si.png`);
    }
    await showReplay(api, selectedSession, $("replay"), token);
    $("replay-session").textContent = `· session ${selectedSession.slice(0, 8)}`;
  }
  $("replay-panel").hidden = !selectedSession;
}

function formBody(form) {
  const f = new FormData(form);
  const num = (k) => (f.get(k) === "" ? undefined : Number(f.get(k)));
  return {
    name: String(f.get("name") || "").trim(),
    task: f.get("task"),
    mode: f.get("mode"),
    grid_rows: num("grid_rows"),
    grid_cols: num("grid_cols"),
    n_way: num("n_way"),
    p: num("p"),
    budget: num("budget"),
    speed: { pool_size: num("pool_size") },
    ...textsBody(f),
    ...crowdBody(f),
  };
}

function clearFieldErrors(form) {
  for (const e of form.querySelectorAll(".field-error")) e.textContent = "";
  for (const e of form.querySelectorAll("[aria-invalid]")) e.removeAttribute("aria-invalid");
}

/** Each message next to its field (the field marked invalid and described by it); what
 * belongs to no field goes under the Create button. The first invalid field takes focus. */
function showFieldErrors(form, errors) {
  let first = null;
  for (const [field, message] of Object.entries(errors)) {
    const control = form.elements.namedItem(field);
    const slot = control && form.querySelector(`[data-for="${field}"]`);
    if (!slot) {
      const general = form.querySelector('[data-for="_"]');
      general.textContent = (general.textContent ? general.textContent + "; " : "") + message;
      continue;
    }
    slot.textContent = message;
    control.setAttribute("aria-invalid", "true");
    first ??= control;
  }
  first?.focus();
}

function main() {
  $("login-form").addEventListener("submit", async (event) => {
    event.preventDefault();
    $("login-error").textContent = "";
    try {
      await login($("token").value.trim());
    } catch (err) {
      token = null;
      $("login-error").textContent =
        err instanceof ApiError && err.status === 401
          ? "That token was not accepted."
          : `Could not log in: ${problem(err)}`;
    }
  });
  $("logout").addEventListener("click", () => {
    sessionStorage.removeItem(TOKEN_KEY);
    clearInterval(timer);
    location.reload();
  });
  $("study-form").addEventListener("submit", async (event) => {
    event.preventDefault();
    const form = event.currentTarget;
    clearFieldErrors(form);
    const body = formBody(form);
    if (!body.name) {
      showFieldErrors(form, { name: "Give the study a name." });
      return;
    }
    try {
      const { data } = await api("POST", "/studies", body);
      form.reset();
      await selectStudy(data);
    } catch (err) {
      const errors =
        err instanceof ApiError && err.status === 422
          ? fieldErrors(err.detail)
          : { _: problem(err) };
      showFieldErrors(form, errors);
    }
  });
  if (token) {
    login(token).catch(() => {
      sessionStorage.removeItem(TOKEN_KEY);
      token = null;
    });
  }
}

main();
