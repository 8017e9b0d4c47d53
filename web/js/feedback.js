// A feedback step: the clip of the planned move, the grid view, and good/neutral/bad.

import { ClipView } from "./clipview.js";
import { renderGrid } from "./grid.js";
import { bindKeys, unbindKeys } from "./keys.js";

const KEYS = { ArrowRight: "1", "+": "1", ArrowDown: "0", 0: "0", ArrowLeft: "-1", "-": "-1" };

export class FeedbackView {
  constructor(token) {
    this.token = token;
    this.root = document.getElementById("feedback-view");
    this.clip = new ClipView(document.getElementById("step-frame"), "The robot's planned step");
    this.shownId = null;
    this.wait = document.getElementById("feedback-wait");
    this.buttons = [...this.root.querySelectorAll("button[data-feedback]")];
  }

  hide() {
    this.root.hidden = true;
  }

  waiting(on) {
    this.wait.hidden = !on;
    for (const b of this.buttons) b.disabled = on;
  }

  async ask(query) {
    const view = query.feedback;
    this.root.hidden = false;
    const clip = query.clips[0];
    // No verdict until this step's clip is on screen (the last step's buttons are off).
    for (const b of this.buttons) b.disabled = true;
    if (this.shownId !== clip.id) {
      this.shownId = clip.id;
      await this.clip.show(clip, this.token);
    }
    renderGrid(document.getElementById("grid"), view);
    const done = view.before.wiped.length;
    document.getElementById("move-text").textContent =
      `Planned move: ${view.move}. ${done} of ${view.rows * view.cols} squares wiped ` +
      `(episode ${view.episode + 1}).`;
    this.waiting(false);
    // Keyboard users go on from the first verdict, not from the top of the page.
    this.buttons[0].focus();
    return new Promise((resolve) => {
      const answer = (value) => {
        unbindKeys();
        for (const b of this.buttons) b.onclick = null;
        resolve({ body: { feedback: value }, position: this.clip.currentTime || 0 });
      };
      for (const b of this.buttons) {
        b.onclick = () => answer(Number(b.dataset.feedback));
      }
      bindKeys((key) => {
        const value = KEYS[key];
        return value === undefined ? null : this.buttons.find((b) => b.dataset.feedback === value);
      });
    });
  }
}
