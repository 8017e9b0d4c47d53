// Session replay: the selected session's timeline (GET /sessions/{id}/timeline), each
// query's clips as the participant saw them, the answer, its response time and the
// model after it. Redrawn only when the timeline changed, so playing clips keep playing
// through the dashboard's refreshes.

import { ClipView } from "./clipview.js";

const ANSWER_WORDS = { tie: "tie", cant_tell: "can't tell" };
const VERDICT_WORDS = { 1: "+1 good", 0: "0 neutral", "-1": "-1 bad" };

function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === "class") node.className = v;
    else if (k === "text") node.textContent = v;
    else node.setAttribute(k, v);
  }
  node.append(...children);
  return node;
}

function answerText(entry) {
  const a = entry.answer;
  if (!a) return "not answered yet";
  if (a.kind === "feedback") return `verdict ${VERDICT_WORDS[a.feedback] ?? a.feedback}`;
  if (a.kind === "choice") return `chose clip ${a.choice + 1}`;
  return ANSWER_WORDS[a.kind] ?? a.kind;
}

function afterText(entry, truePhi) {
  const after = entry.after;
  if (!after) return entry.answer ? "model not updated" : "";
  if (after.estimate !== null) {
    const truth = truePhi === null ? "" : ` vs true φ ${truePhi.toFixed(3)}`;
    return `v${after.model_version}: SI estimate ${after.estimate.toFixed(3)}${truth} (error ${after.abs_error?.toFixed(3) ?? "?"})`;
  }
  if (after.coverage !== null) {
    return `v${after.model_version}: coverage ${after.coverage.toFixed(2)}`;
  }
  return `v${after.model_version}`;
}

// One clip plays at a time: a session has dozens, and a browser keeps only ~16 WebGL
// contexts alive. Clicking a clip draws it with the participant page's renderer (or plays
// its MP4 where WebGL2 is missing); the one playing before stops.
let playing = null;

function clipStage(clip, label, token) {
  const play = el("button", { class: "secondary replay-play", type: "button", text: "▶ Play" });
  play.setAttribute("aria-label", `Play ${label}`);
  const stage = el("div", { class: "replay-stage", "data-format": clip.format }, play);
  play.addEventListener("click", async () => {
    playing?.view.dispose();
    if (playing) playing.button.hidden = false;
    const view = new ClipView(stage, label);
    playing = { view, button: play };
    play.hidden = true;
    await view.show(clip, token);
  });
  return stage;
}

function clipFigure(entry, clip, index, token) {
  const chosen = entry.answer?.clip_id === clip.id;
  const video = clipStage(clip, `Clip ${index + 1} of query ${entry.seq + 1}`, token);
  const phi = entry.candidates ? ` · believed φ ${entry.candidates[index].toFixed(3)}` : "";
  const caption = el("figcaption", {
    class: "muted",
    text: `clip ${index + 1}${phi}${chosen ? " · chosen" : ""}`,
  });
  return el("figure", { class: chosen ? "replay-clip chosen" : "replay-clip" }, video, caption);
}

function entryItem(entry, truePhi, token) {
  const rt = entry.answer?.response_s;
  const head = el("p", { class: "replay-head" });
  head.append(
    el("strong", { text: `#${entry.seq + 1} ${entry.kind}` }),
    entry.role === "learn" ? "" : el("span", { class: "replay-role", text: entry.role }),
  );
  const facts = el("p", { class: "replay-facts" });
  facts.append(
    el("span", { "data-answer": entry.answer?.kind ?? "", text: answerText(entry) }),
    el("span", { text: rt === null || rt === undefined ? "" : ` · ${rt.toFixed(1)} s` }),
    el("span", { class: "muted", text: ` · ${afterText(entry, truePhi)}` }),
  );
  const clips = el(
    "div",
    { class: "replay-clips" },
    ...entry.clips.map((c, i) => clipFigure(entry, c, i, token)),
  );
  return el("li", { "data-query": entry.query_id }, head, clips, facts);
}

/** Show session `sessionId`'s timeline in `list` (an <ol>), fetched with `api`; its
 * clips are read with the researcher's `token`. */
export async function showReplay(api, sessionId, list, token) {
  const { data } = await api("GET", `/sessions/${sessionId}/timeline`);
  const signature = JSON.stringify([
    sessionId,
    data.entries.map((e) => [e.query_id, e.answer?.kind, e.after?.model_version]),
  ]);
  if (list.dataset.signature === signature) return;
  list.dataset.signature = signature;
  playing?.view.dispose();
  playing = null;
  list.replaceChildren(...data.entries.map((e) => entryItem(e, data.true_phi, token)));
  list.dataset.session = sessionId;
}
