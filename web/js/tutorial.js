// The tutorial a study opens with (what to judge, a good and a bad example) and the
// feedback shown after each practice query ("Right: ..." / "Not quite: ...").

import { bindKeys, unbindKeys } from "./keys.js";

const $ = (id) => document.getElementById(id);
const doneKey = (sessionId) => `coachlab.tutorial.${sessionId}`;

/** Wait for `button` (or Enter) to be pressed; the button takes the focus. */
function pressed(button) {
  button.focus();
  return new Promise((resolve) => {
    button.onclick = () => {
      button.onclick = null;
      unbindKeys();
      resolve();
    };
    bindKeys((key) => (key === "Enter" ? button : null));
  });
}

/** The tutorial screen, once per session (a reload goes straight on), when the study
 * asks for it: its instructions and the task's annotated good and bad example stills. */
export async function runTutorial(session) {
  const texts = session.texts;
  if (!texts?.tutorial || sessionStorage.getItem(doneKey(session.session_id))) return;
  $("tutorial-text").textContent = texts.instructions;
  for (const [which, caption] of [
    ["good", texts.good_example],
    ["bad", texts.bad_example],
  ]) {
    $(`example-${which}-img`).src = `/static/img/tutorial/${session.task}-${which}.jpg`;
    $(`example-${which}-caption`).textContent = caption;
  }
  $("tutorial").hidden = false;
  await pressed($("tutorial-start"));
  $("tutorial").hidden = true;
  sessionStorage.setItem(doneKey(session.session_id), "1");
}

/** Whether `body` (the answer posted) is the practice query's known answer; null when
 * the query has none (clips that look alike, a step with no clear verdict). */
function isRight(practice, body) {
  if (body.feedback !== undefined) {
    return practice.expected_feedback == null ? null : body.feedback === practice.expected_feedback;
  }
  if (practice.expected_clip_id == null) return null;
  return body.preference.clip_id === practice.expected_clip_id;
}

const VERDICTS = new Map([
  [true, "Right:"],
  [false, "Not quite:"],
  [null, "Noted:"],
]);

/** After a practice answer: right or not, and why; Enter (or Continue) goes on. */
export async function practiceResult(query, body) {
  const practice = query.practice;
  if (query.role !== "practice" || !practice) return;
  const right = isRight(practice, body);
  const box = $("practice-result");
  box.dataset.verdict = String(right);
  $("practice-verdict").textContent = VERDICTS.get(right);
  $("practice-explanation").textContent = practice.explanation;
  box.hidden = false;
  await pressed($("practice-next"));
  box.hidden = true;
}
