// Crowd-platform links (Prolific, MTurk): the link's parameters go with the join, an MTurk
// preview makes no session, declining consent ends on the screen-out code, and a finished
// session goes back to the platform's completion URL.

import { ApiError, request } from "./api.js";

const $ = (id) => document.getElementById(id);
const MTURK_PREVIEW = "ASSIGNMENT_ID_NOT_AVAILABLE";
const PLATFORMS = { prolific: "Prolific", mturk: "MTurk" };

/** What the link says: `{ recruitment, preview, missing }`. `recruitment` is null on an
 * open link; `missing` names the parameters a platform link lacks. */
function fromLink(search) {
  const q = new URLSearchParams(search);
  const get = (name) => q.get(name) || null;
  if (q.has("PROLIFIC_PID")) {
    const recruitment = {
      platform: "prolific",
      participant_id: get("PROLIFIC_PID"),
      study_id: get("STUDY_ID"),
      session_id: get("SESSION_ID"),
    };
    const missing = ["PROLIFIC_PID", "SESSION_ID"].filter((name) => !get(name));
    return { recruitment, preview: false, missing };
  }
  if (q.has("assignmentId") || q.has("workerId")) {
    if (get("assignmentId") === MTURK_PREVIEW) return { recruitment: null, preview: true };
    const recruitment = {
      platform: "mturk",
      participant_id: get("workerId"),
      study_id: get("hitId"),
      session_id: get("assignmentId"),
    };
    const missing = ["workerId", "assignmentId"].filter((name) => !get(name));
    return { recruitment, preview: false, missing };
  }
  return { recruitment: null, preview: false, missing: [] };
}

const link = fromLink(location.search);

/** The join body's recruitment part ({} on an open link). */
export function recruitmentBody() {
  return link.recruitment ? { recruitment: link.recruitment } : {};
}

/** Send the participant back to the platform if the session has a completion URL (true),
 * saying so on the page in case the browser does not follow. */
export function leave(progress) {
  const url = progress.completion_url;
  if (!url) return false;
  const platform = link.recruitment ? PLATFORMS[link.recruitment.platform] : "the study";
  $("redirect-platform").textContent = platform;
  $("redirect-link").href = url;
  $("redirect").hidden = false;
  location.assign(url);
  return true;
}

/** The page's message for a refused join, or null when the refusal is not a limit. */
export function joinRefusal(err) {
  if (!(err instanceof ApiError)) return null;
  const detail = typeof err.detail === "string" ? err.detail : err.message;
  if (err.status === 429) {
    return `Many people are joining right now (${detail}). Please wait, then press Start again.`;
  }
  if (err.status === 403 || err.status === 409) return `You cannot start this study: ${detail}.`;
  return null;
}

/** Show what an MTurk preview, or a platform link that lost its parameters, says instead
 * of the consent form. True when the page stops there. */
export function linkStops() {
  if (link.preview) {
    $("intro").hidden = true;
    $("preview").hidden = false;
    return true;
  }
  if (link.missing?.length) {
    $("intro").hidden = true;
    const box = $("error");
    box.textContent =
      `This link lacks ${link.missing.join(" and ")}. ` +
      "Please open the study again from the platform's page.";
    box.hidden = false;
    return true;
  }
  return false;
}

/** The "I do not agree" button: records the decline; a crowd study answers with its
 * screen-out code and URL, an open one with a goodbye. `onError(message)` shows errors. */
export function wireDecline(studyId, onError) {
  $("decline").addEventListener("click", async () => {
    $("decline").disabled = true;
    try {
      const { data } = await request("POST", `/studies/${encodeURIComponent(studyId)}/decline`, {
        body: recruitmentBody(),
      });
      $("intro").hidden = true;
      $("done").hidden = false;
      $("done-title").textContent = "No problem";
      $("code-line").hidden = true;
      $("declined").hidden = false;
      $("done-title").focus();
      leave(data);
    } catch (err) {
      $("decline").disabled = false;
      onError(joinRefusal(err) ?? `Could not record your choice: ${err.message}`);
    }
  });
}
