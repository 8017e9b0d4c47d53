// Answer quality: the selected study's reliability per session (GET /studies/{id}/quality):
// ε with its 95 % interval, catch accuracy, repeat agreement, median response time, share
// of "can't tell", the exclusion rule a session breaks; Krippendorff's α on shared queries.
// Redrawn only when the report changed, so the table keeps its scroll and focus.

const pct = (x) => (x === null ? "—" : `${Math.round(100 * x)} %`);

function cell(text, className) {
  const td = document.createElement("td");
  td.textContent = text;
  if (className) td.className = className;
  return td;
}

function row(s) {
  const tr = document.createElement("tr");
  tr.dataset.session = s.session_id;
  if (s.status === "screened_out") tr.classList.add("screened-out");
  const eps = `${s.eps.mean.toFixed(2)} [${s.eps.low.toFixed(2)}, ${s.eps.high.toFixed(2)}]`;
  const catches = s.catches ? `${s.catches_passed} / ${s.catches} (${pct(s.catch_accuracy)})` : "—";
  const repeats = s.repeats ? `${pct(s.repeat_agreement)} of ${s.repeats}` : "—";
  const rt = s.median_response_s === null ? "—" : `${s.median_response_s.toFixed(1)} s`;
  const state = s.status === "screened_out" ? "screened out" : s.status;
  tr.append(
    cell(s.session_id.slice(0, 8)),
    cell(state),
    cell(String(s.answered)),
    cell(eps, "eps"),
    cell(catches),
    cell(repeats),
    cell(rt),
    cell(pct(s.cant_tell_share)),
    cell(s.exclusion ?? "—", "exclusion"),
  );
  return tr;
}

function rulesText(rules) {
  const parts = [`catch rate ${pct(rules.catch_rate)}`, `repeat rate ${pct(rules.repeat_rate)}`];
  if (rules.max_failed_catches !== null) {
    const n = rules.max_failed_catches;
    parts.push(`screen out at ${n} failed ${n === 1 ? "catch" : "catches"}`);
  }
  if (rules.min_catch_accuracy !== null) {
    parts.push(`or under ${pct(rules.min_catch_accuracy)} after ${rules.min_catches} catches`);
  }
  return parts.join(" · ");
}

/** Fill `panel` (the quality section) with study `studyId`'s report. */
export async function showQuality(api, studyId, panel) {
  const { data } = await api("GET", `/studies/${studyId}/quality`);
  const key = JSON.stringify(data);
  if (panel.dataset.report === key) return;
  panel.dataset.report = key;
  const alpha = panel.querySelector("#quality-alpha");
  alpha.textContent =
    data.alpha === null
      ? `Krippendorff's α: not enough shared queries yet (${data.alpha_units})`
      : `Krippendorff's α ${data.alpha.toFixed(2)} on ${data.alpha_units} shared queries`;
  panel.querySelector("#quality-rules").textContent = rulesText(data.rules);
  panel.querySelector("#quality-sessions").replaceChildren(...data.sessions.map(row));
}
