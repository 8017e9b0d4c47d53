// A preference query: N clips side by side, played in sync; pick one, tie, or can't tell.

import { ClipGroup, ClipView } from "./clipview.js";
import { bindKeys, unbindKeys } from "./keys.js";

const SIDES = ["Left", "Right"];
// The answers besides a clip, each shown when the query allows it: [kind, button label].
const OTHER_ANSWERS = [
  ["tie", "About the same <kbd>T</kbd>"],
  ["cant_tell", "Can't tell <kbd>C</kbd>"],
];

export class PreferenceView {
  constructor(token) {
    this.token = token;
    this.group = null;
    this.root = document.getElementById("preference-view");
    this.clipsBox = document.getElementById("pref-clips");
    this.choices = document.getElementById("pref-choices");
    this.wait = document.getElementById("preference-wait");
    this.slow = false;
    document.getElementById("replay").addEventListener("click", () => this.replay());
    document.getElementById("slower").addEventListener("click", () => this.toggleSlow());
  }

  hide() {
    this.root.hidden = true;
  }

  waiting(on) {
    this.wait.hidden = !on;
    for (const b of this.choices.querySelectorAll("button")) b.disabled = on;
  }

  replay() {
    this.group?.replay();
  }

  toggleSlow() {
    this.slow = !this.slow;
    document.getElementById("slower").setAttribute("aria-pressed", String(this.slow));
    this.group?.setRate(this.slow ? 0.5 : 1);
  }

  async _buildClips(query) {
    const n = query.clips.length;
    // --n: columns side by side (at most 3); --count: rows when stacked on a phone.
    this.clipsBox.style.setProperty("--n", String(Math.min(n, 3)));
    this.clipsBox.style.setProperty("--count", String(n));
    this.group?.dispose();
    const frames = [];
    const views = query.clips.map((clip, i) => {
      const frame = document.createElement("div");
      frame.className = "clip-frame";
      const name = n === 2 ? SIDES[i] : `Clip ${i + 1}`;
      const label = document.createElement("span");
      label.className = "label";
      label.textContent = n === 2 ? `${name} (${i + 1})` : String(i + 1);
      frame.append(label);
      frames.push(frame);
      const view = new ClipView(frame, `${name} clip`);
      view.rate = this.slow ? 0.5 : 1;
      return view;
    });
    this.clipsBox.replaceChildren(...frames);
    this.group = new ClipGroup(views);
    await Promise.all(views.map((v, i) => v.show(query.clips[i], this.token)));
    this.group.replay(); // all from the start together, once every clip is loaded
  }

  async ask(query) {
    this.root.hidden = false;
    // No choice until this query's clips are on screen (the last query's buttons go).
    this.choices.replaceChildren();
    await this._buildClips(query);
    const n = query.clips.length;
    const allowed = new Set(query.preference?.allowed || ["choice", "tie", "cant_tell"]);
    const buttons = [];
    query.clips.forEach((clip, i) => {
      const b = document.createElement("button");
      const key = n === 2 ? `${i === 0 ? "←" : "→"}/${i + 1}` : String(i + 1);
      b.innerHTML = `${n === 2 ? SIDES[i] : `Clip ${i + 1}`} <kbd>${key}</kbd>`;
      b.dataset.kind = "choice";
      b.dataset.clip = clip.id;
      b.dataset.key = String(i + 1);
      buttons.push(b);
    });
    for (const [kind, label] of OTHER_ANSWERS) {
      if (!allowed.has(kind)) continue;
      const b = document.createElement("button");
      b.className = "secondary";
      b.innerHTML = label;
      b.dataset.kind = kind;
      buttons.push(b);
    }
    this.choices.replaceChildren(...buttons);
    this.waiting(false);
    // Keyboard users go on from the first choice, not from the top of the page.
    buttons[0].focus();
    return new Promise((resolve) => {
      const answer = (b) => {
        unbindKeys();
        const body =
          b.dataset.kind === "choice"
            ? { preference: { kind: "choice", clip_id: b.dataset.clip } }
            : { preference: { kind: b.dataset.kind } };
        resolve({ body, position: this.group?.currentTime || 0 });
      };
      for (const b of buttons) b.onclick = () => answer(b);
      bindKeys((key) => {
        const k = key.toLowerCase();
        if (k === "r") {
          this.replay();
          return null;
        }
        if (k === "s") {
          this.toggleSlow();
          return null;
        }
        if (k === "t") return buttons.find((b) => b.dataset.kind === "tie") || null;
        if (k === "c") return buttons.find((b) => b.dataset.kind === "cant_tell") || null;
        if (n === 2 && key === "ArrowLeft") return buttons[0];
        if (n === 2 && key === "ArrowRight") return buttons[1];
        return buttons.find((b) => b.dataset.key === key) || null;
      });
    });
  }
}
