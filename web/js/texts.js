// The study form's texts section: what participants read, sent as the study's `texts`
// (a field left blank is the task's default) and `tutorial`.

const TEXT_FIELDS = ["preference_question", "feedback_question", "instructions"];

/** `texts` and `tutorial` of a study body, from the form's data. Each text is one line
 * (the server refuses control characters such as a newline from the textarea). */
export function textsBody(formData) {
  const texts = {};
  for (const name of TEXT_FIELDS) {
    const value = String(formData.get(name) || "")
      .replace(/\s+/g, " ")
      .trim();
    if (value) texts[name] = value;
  }
  return { texts, tutorial: formData.get("tutorial") === "on" };
}
