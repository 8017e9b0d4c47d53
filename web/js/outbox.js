// Answers wait here, in localStorage, until the server has acknowledged them.
// Each carries a client-generated answer_id, so a retry after a lost response is
// recognised by the server and never stored twice.

import { ApiError, Unreachable, request, sleep } from "./api.js";

export class Outbox {
  constructor(key, token, { onOffline, onOnline } = {}) {
    this.key = `coachlab.outbox.${key}`;
    this.token = token;
    this.onOffline = onOffline || (() => {});
    this.onOnline = onOnline || (() => {});
  }

  pending() {
    try {
      return JSON.parse(localStorage.getItem(this.key) || "[]");
    } catch {
      return [];
    }
  }

  _save(items) {
    localStorage.setItem(this.key, JSON.stringify(items));
  }

  add(answer) {
    const items = this.pending();
    if (!items.some((a) => a.answer_id === answer.answer_id)) items.push(answer);
    this._save(items);
  }

  _remove(answerId) {
    this._save(this.pending().filter((a) => a.answer_id !== answerId));
  }

  /** Send everything pending, retrying while the server is unreachable. */
  async flush() {
    let delay = 500;
    let offline = false;
    let last = null;
    for (;;) {
      const items = this.pending();
      if (!items.length) break;
      const answer = items[0];
      try {
        const { data } = await request("POST", "/session/answers", {
          token: this.token,
          body: answer,
        });
        this._remove(answer.answer_id);
        last = data;
        if (offline) {
          offline = false;
          this.onOnline();
        }
        delay = 500;
      } catch (err) {
        // Unreachable, or the server failed to store it (5xx): keep it, try again.
        if (err instanceof Unreachable || (err instanceof ApiError && err.status >= 500)) {
          if (!offline) {
            offline = true;
            this.onOffline();
          }
          await sleep(delay);
          delay = Math.min(delay * 2, 5000);
          continue;
        }
        // The server saw it and refused it (4xx, e.g. 409: this query already has an answer).
        this._remove(answer.answer_id);
        if (err instanceof ApiError && err.status === 409) continue;
        throw err;
      }
    }
    return last;
  }
}

export function newAnswerId() {
  if (crypto.randomUUID) return crypto.randomUUID();
  return `a${Date.now().toString(36)}${Math.random().toString(36).slice(2, 12)}`;
}
