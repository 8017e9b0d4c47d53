// The post-session questionnaire: the study's Likert and free-text items after the last
// query; sent once (a retry after a lost reply is answered with what was stored).

import { ApiError, Unreachable, request } from "./api.js";

const $ = (id) => document.getElementById(id);

function el(tag, props = {}, ...children) {
  const node = Object.assign(document.createElement(tag), props);
  node.append(...children);
  return node;
}

function legend(item) {
  const text = el("legend", { textContent: item.text });
  if (!item.required) text.append(el("span", { className: "muted", textContent: " (optional)" }));
  return text;
}

/** A rating 1..scale as radio buttons; labels at the two ends or under every point. */
function likert(item) {
  const set = el("fieldset", { className: "q-item likert" }, legend(item));
  const points = el("div", { className: "likert-points" });
  const every = item.labels.length === item.scale;
  for (let v = 1; v <= item.scale; v += 1) {
    const label = every
      ? item.labels[v - 1]
      : (v === 1 && item.labels[0]) || (v === item.scale && item.labels[1]) || "";
    const input = el("input", { type: "radio", name: item.id, value: String(v) });
    input.required = item.required;
    points.append(
      el(
        "label",
        { className: "likert-point" },
        input,
        el("span", { textContent: String(v) }),
        el("small", { textContent: label }),
      ),
    );
  }
  set.append(points);
  return set;
}

function freeText(item) {
  const area = el("textarea", { name: item.id, maxLength: item.max_length, rows: 3 });
  area.required = item.required;
  return el("fieldset", { className: "q-item" }, legend(item), el("label", {}, area));
}

function answers(form, items) {
  const out = {};
  for (const item of items) {
    if (item.kind === "likert") {
      const picked = form.querySelector(`input[name="${item.id}"]:checked`);
      out[item.id] = picked ? Number(picked.value) : null;
    } else {
      out[item.id] = form.elements[item.id].value || null;
    }
  }
  return out;
}

function reasons(err) {
  if (err instanceof ApiError && Array.isArray(err.detail)) {
    return err.detail.map((d) => (typeof d === "string" ? d : d.msg)).join("; ");
  }
  if (err instanceof Unreachable) return "The server can't be reached; press Send again.";
  return err.message;
}

/** Ask the questionnaire of `token`'s session and resolve with the session's progress once
 * it is stored (with the completion code and URL it now has). */
export async function askQuestionnaire(token) {
  const { data } = await request("GET", "/session/questionnaire", { token });
  if (data.answered) return (await request("GET", "/session", { token })).data;
  const form = $("questionnaire-form");
  $("questionnaire-items").replaceChildren(
    ...data.items.map((item) => (item.kind === "likert" ? likert(item) : freeText(item))),
  );
  $("questionnaire").hidden = false;
  $("questionnaire-title").focus();
  return new Promise((resolve) => {
    form.addEventListener("submit", async (event) => {
      event.preventDefault();
      const send = $("questionnaire-send");
      send.disabled = true;
      try {
        const { data: stored } = await request("POST", "/session/questionnaire", {
          token,
          body: { answers: answers(form, data.items) },
        });
        $("questionnaire").hidden = true;
        resolve(stored.progress);
      } catch (err) {
        const box = $("questionnaire-error");
        box.textContent = reasons(err);
        box.hidden = false;
        send.disabled = false;
      }
    });
  });
}
