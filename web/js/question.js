// The question above every query screen, in words: what the participant judges.

/** Show `query`'s question (and a "Practice" mark on a practice query) above its clips;
 * the answer buttons' group is named by the same words for screen readers. */
export function showQuestion(query) {
  const text = query.question || "Which looks right?";
  document.getElementById("question").textContent = text;
  document.getElementById("practice-mark").hidden = query.role !== "practice";
  for (const group of document.querySelectorAll("#pref-choices, .feedback-choices")) {
    group.setAttribute("aria-label", text);
  }
  document.getElementById("question-box").hidden = false;
}
