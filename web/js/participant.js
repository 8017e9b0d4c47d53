// Participant flow: consent, then queries until the budget is spent, then a thank-you.

import { ApiError, Unreachable, request, sleep } from "./api.js";
import { joinRefusal, leave, linkStops, recruitmentBody, wireDecline } from "./crowd.js";
import { FeedbackView } from "./feedback.js";
import { renderGrid } from "./grid.js";
import { newAnswerId, Outbox } from "./outbox.js";
import { PreferenceView } from "./preference.js";
import { askQuestionnaire } from "./questionnaire.js";
import { showQuestion } from "./question.js";
import { practiceResult, runTutorial } from "./tutorial.js";

const $ = (id) => document.getElementById(id);
const studyId = decodeURIComponent(location.pathname.split("/").filter(Boolean).pop());
const storeKey = `coachlab.session.${studyId}`;
// What the page last showed (progress, the query on screen), kept for a reload while
// the server cannot be reached: the page redraws it instead of an empty stage.
const viewKey = `coachlab.view.${studyId}`;

function remember(patch) {
  try {
    sessionStorage.setItem(viewKey, JSON.stringify({ ...recalled(), ...patch }));
  } catch {
    // storage full or refused: a reload during an outage just shows less
  }
}

function recalled() {
  try {
    return JSON.parse(sessionStorage.getItem(viewKey) || "{}") || {};
  } catch {
    return {};
  }
}

const offline = (on) => {
  $("offline").hidden = !on;
};

function showError(message) {
  const box = $("error");
  box.textContent = message;
  box.hidden = false;
}

function setProgress(progress) {
  remember({ progress });
  const { answered, budget } = progress;
  $("progress-box").hidden = false;
  $("progress-label").textContent = `${answered} / ${budget}`;
  const bar = $("progress");
  bar.setAttribute("aria-valuemax", String(budget));
  bar.setAttribute("aria-valuenow", String(answered));
  $("progress-fill").style.width = `${budget ? (100 * answered) / budget : 0}%`;
}

/** Join once: the key is kept until the join is acknowledged, so a retry after a lost
 * reply (Start again) gets the same session instead of a second one. */
async function join() {
  const keyName = `coachlab.join.${studyId}`;
  let joinKey = sessionStorage.getItem(keyName);
  if (!joinKey) {
    const bytes = crypto.getRandomValues(new Uint8Array(16));
    joinKey = Array.from(bytes, (b) => b.toString(16).padStart(2, "0")).join("");
    sessionStorage.setItem(keyName, joinKey);
  }
  const { data } = await request("POST", `/studies/${encodeURIComponent(studyId)}/join`, {
    body: { join_key: joinKey, ...recruitmentBody() },
  });
  const session = {
    token: data.token,
    session_id: data.session_id,
    task: data.task,
    texts: data.texts,
  };
  sessionStorage.setItem(storeKey, JSON.stringify(session));
  sessionStorage.removeItem(keyName);
  return session;
}

/** GET the next query, waiting out "rendering" and outages. The server holds the
 * request until the query is ready (long-poll, up to `wait_s`), so it shows the moment
 * rendering ends; "rendering" comes back only when that time ran out. */
async function nextQuery(token, views, onOffline) {
  for (;;) {
    try {
      const { data } = await request("GET", "/session/next?wait_s=5", { token });
      offline(false);
      $("error").hidden = true;
      if (data.status === "rendering") {
        views.waiting(true);
        await sleep(1000 * (data.retry_after_s || 0.3));
        continue;
      }
      return data;
    } catch (err) {
      if (!(err instanceof Unreachable)) throw err;
      if (err.detail) {
        // The server is up, but this query's clips failed: say why, try again when told.
        offline(false);
        showError(err.detail);
        views.waiting(true);
        await sleep(1000 * Math.min(err.retryAfter || 5, 10));
        continue;
      }
      offline(true);
      onOffline();
      await sleep(1000);
    }
  }
}

/** Redraw the query the participant was on (from `remember`) while the server cannot be
 * reached after a reload: its question, its grid and move for a feedback step, and the
 * progress; the clip comes back with the server, and the answer buttons with it. */
function redrawRemembered(views) {
  const { progress, query } = recalled();
  if (progress) setProgress(progress);
  if (!query) return;
  $("stage-wait").hidden = true;
  $("stage").dataset.query = query.id;
  $("stage").dataset.kind = query.kind;
  showQuestion(query);
  if (query.kind === "feedback" && query.feedback) {
    views.preference.hide();
    $("feedback-view").hidden = false;
    const view = query.feedback;
    renderGrid($("grid"), view);
    $("move-text").textContent =
      `Planned move: ${view.move}. ${view.before.wiped.length} of ${view.rows * view.cols} ` +
      `squares wiped (episode ${view.episode + 1}).`;
  } else {
    views.feedback.hide();
    $("preference-view").hidden = false;
  }
  views.waiting(true);
}

async function finish(session, progress) {
  $("stage").hidden = true;
  // The study's questionnaire first; then the platform's completion URL, if it has one.
  if (progress.questionnaire_pending) progress = await askQuestionnaire(session.token);
  $("done").hidden = false;
  if (leave(progress)) return;
  $("completion-code").textContent = progress.completion_code || "—";
  setProgress(progress);
  // The answer buttons are gone: the thank-you takes the focus (and is read out).
  $("done-title").focus();
}

async function run(session) {
  $("intro").hidden = true;
  await runTutorial(session);
  $("stage").hidden = false;
  // Until the first query is on screen the stage says so (rendering can take seconds).
  $("stage-wait").hidden = false;
  const feedback = new FeedbackView(session.token);
  const preference = new PreferenceView(session.token);
  const views = {
    feedback,
    preference,
    waiting(on) {
      feedback.waiting(on);
      preference.waiting(on);
    },
  };
  // Until the server has answered once, an outage shows what the page showed last.
  let answered = false;
  let redrawn = false;
  const unreachable = () => {
    if (answered || redrawn) return;
    redrawn = true;
    redrawRemembered(views);
  };
  const outbox = new Outbox(session.session_id, session.token, {
    onOffline: () => {
      offline(true);
      unreachable();
    },
    onOnline: () => offline(false),
  });
  // Answers given before a reload or an outage go first.
  await outbox.flush();
  for (;;) {
    const next = await nextQuery(session.token, views, unreachable);
    answered = true;
    setProgress(next.progress);
    if (next.status === "complete") return finish(session, next.progress);
    $("stage-wait").hidden = true;
    const query = next.query;
    // Which query is on screen: lets tests and assistive tools follow the flow.
    $("stage").dataset.query = query.id;
    $("stage").dataset.kind = query.kind;
    remember({ query });
    const view = query.kind === "feedback" ? feedback : preference;
    (view === feedback ? preference : feedback).hide();
    showQuestion(query);
    const shownAt = new Date().toISOString();
    const answer = await view.ask(query);
    outbox.add({
      answer_id: newAnswerId(),
      query_id: query.id,
      ...answer.body,
      shown_at: shownAt,
      answered_at: new Date().toISOString(),
      playback_position_s: answer.position,
    });
    await practiceResult(query, answer.body);
    view.waiting(true);
    const ack = await outbox.flush();
    if (ack) setProgress(ack.progress);
  }
}

function main() {
  if (linkStops()) return; // an MTurk preview, or a platform link without its ids
  wireDecline(studyId, showError);
  const saved = sessionStorage.getItem(storeKey);
  const consent = $("consent");
  consent.addEventListener("change", () => {
    $("start").disabled = !consent.checked;
  });
  const start = (session) =>
    run(session).catch((err) => {
      if (err instanceof ApiError && err.status === 401) {
        sessionStorage.removeItem(storeKey);
        showError("Your session has expired. Reload the page to start again.");
      } else {
        console.error(err); // the details for whoever debugs it, not for the participant
        showError("Something went wrong. Reload the page to go on: your answers are kept.");
      }
    });
  if (saved) {
    start(JSON.parse(saved));
    return;
  }
  $("start").addEventListener("click", async () => {
    const label = $("start").textContent;
    $("start").disabled = true;
    $("start").textContent = "Preparing…"; // from the first moment: the join itself waits
    try {
      start(await join());
    } catch (err) {
      $("start").disabled = false;
      $("start").textContent = label;
      showError(
        err instanceof ApiError && err.status === 404
          ? "This study does not exist. Check the link you were given."
          : (joinRefusal(err) ??
              (err instanceof Unreachable
                ? "The server can't be reached right now. Try again in a moment."
                : `Could not join: ${err.message}`)),
      );
    }
  });
}

main();
