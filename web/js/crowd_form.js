// The study form's crowd section (platform, codes, capacity, questionnaire) and the
// selected study's link to paste into the platform (docs/studies.md).

const $ = (id) => document.getElementById(id);
const PLATFORMS = { prolific: "Prolific", mturk: "MTurk" };

/** `crowd`, `limits` and `questionnaire` of a study body, from the form's data. The
 * questionnaire is JSON (a list of items); text that is not JSON goes as it is, so the
 * server's reason shows next to the field. */
export function crowdBody(formData) {
  const text = (k) => String(formData.get(k) || "").trim();
  const num = (k) => (text(k) === "" ? null : Number(text(k)));
  const out = {
    limits: { max_sessions: num("max_sessions"), max_concurrent: num("max_concurrent") },
  };
  const platform = text("platform");
  if (platform) {
    out.crowd = {
      platform,
      completion_code: text("completion_code"),
      screen_out_code: text("screen_out_code"),
      completion_url: text("completion_url") || null,
      store_clear_ids: formData.get("store_clear_ids") === "on",
    };
  }
  const items = text("questionnaire");
  if (items) {
    try {
      out.questionnaire = JSON.parse(items);
    } catch {
      out.questionnaire = items;
    }
  }
  return out;
}

/** Under the sessions' title: the selected crowd study's link for its platform. */
export function showPlatformLink(study) {
  const link = study.platform_link;
  $("platform-link").hidden = !link;
  if (!link) return;
  $("platform-name").textContent = PLATFORMS[study.config.crowd.platform];
  $("platform-url").textContent = location.origin + link;
}
