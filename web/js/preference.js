// A preference query: N clips side by side, played in sync; pick one, tie, or can't tell.

import { bindKeys, unbindKeys } from "./keys.js";

const SIDES = ["Left", "Right"];
// The answers besides a clip, each shown when the query allows it: [kind, button label].
const OTHER_ANSWERS = [
  ["tie", "About the same <kbd>T</kbd>"],
  ["cant_tell", "Can't tell <kbd>C</kbd>"],
];

export class PreferenceView {
  constructor() {
    this.root = document.getElementById("preference-view");
    this.clipsBox = document.getElementById("pref-clips");
    this.choices = document.getElementById("pref-choices");
    this.wait = document.getElementById("preference-wait");
    this.slow = false;
    this.videos = [];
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
    for (const v of this.videos) {
      v.currentTime = 0;
      v.play().catch(() => {});
    }
  }

  toggleSlow() {
    this.slow = !this.slow;
    document.getElementById("slower").setAttribute("aria-pressed", String(this.slow));
    for (const v of this.videos) v.playbackRate = this.slow ? 0.5 : 1;
  }

  _buildClips(query) {
    const n = query.clips.length;
    // --n: columns side by side (at most 3); --count: rows when stacked on a phone.
    this.clipsBox.style.setProperty("--n", String(Math.min(n, 3)));
    this.clipsBox.style.setProperty("--count", String(n));
    this.videos = query.clips.map((clip, i) => {
      const frame = document.createElement("div");
      frame.className = "clip-frame";
      const video = document.createElement("video");
      Object.assign(video, { muted: true, loop: true, autoplay: true, playsInline: true });
      video.preload = "auto";
      video.src = clip.url;
      video.playbackRate = this.slow ? 0.5 : 1;
      const name = n === 2 ? SIDES[i] : `Clip ${i + 1}`;
      video.setAttribute("aria-label", `${name} clip`);
      const label = document.createElement("span");
      label.className = "label";
      label.textContent = n === 2 ? `${name} (${i + 1})` : String(i + 1);
      frame.append(video, label);
      return { frame, video };
    });
    this.clipsBox.replaceChildren(...this.videos.map((x) => x.frame));
    this.videos = this.videos.map((x) => x.video);
    // Keep the clips in step: the first one leads.
    const lead = this.videos[0];
    lead.addEventListener("timeupdate", () => {
      for (const v of this.videos.slice(1)) {
        if (Math.abs(v.currentTime - lead.currentTime) > 0.15) v.currentTime = lead.currentTime;
      }
    });
    for (const v of this.videos) v.play().catch(() => {});
  }

  ask(query) {
    this.root.hidden = false;
    this._buildClips(query);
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
        resolve({ body, position: this.videos[0]?.currentTime || 0 });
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
