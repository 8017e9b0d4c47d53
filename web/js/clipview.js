// One clip on screen, whichever way the server made it: a state clip drawn by three.js in
// a <canvas> (the live path), or an MP4 in a <video> (studies with clips "video", and the
// fallback where WebGL2 is missing: the MP4 of the same clip, made by the server on demand).
// A ClipGroup keeps a query's clips on one clock (replay, slower) either way.

let sceneModule = null; // the three.js renderer, loaded on first use (never when unused)
async function scene() {
  if (sceneModule === null) {
    sceneModule = import("./scene/player.js").then(
      (m) => (m.webgl2Available() ? m : null),
      () => null, // three.js missing: play the MP4s instead, without alarming anyone
    );
  }
  return sceneModule;
}

/** Fetch a session clip's MP4 with the reader's token (a <video> cannot send one). */
async function videoBlobUrl(url, token) {
  const r = await fetch(url, { headers: token ? { Authorization: `Bearer ${token}` } : {} });
  if (!r.ok) throw new Error(`clip video: HTTP ${r.status}`);
  return URL.createObjectURL(await r.blob());
}

export class ClipView {
  /** `frame`: the element the clip fills; `label`: its accessible name. */
  constructor(frame, label) {
    this.frame = frame;
    frame.clipView = this; // what tests and assistive tools read: kind, currentTime
    this.label = label;
    this.player = null;
    this.video = null;
    this.blobUrl = null;
    this.rate = 1;
  }

  get kind() {
    return this.player ? "canvas" : "video";
  }

  get element() {
    return this.player ? this.player.canvas : this.video;
  }

  /** Show `clip` (a ClipPublic); `token` reads a session's own clips. */
  async show(clip, token) {
    this.dispose();
    const m = clip.format === "state" ? await scene() : null;
    if (m) {
      const canvas = document.createElement("canvas");
      canvas.className = "clip-canvas";
      canvas.setAttribute("role", "img");
      canvas.setAttribute("aria-label", this.label);
      this.frame.prepend(canvas);
      const player = new m.ClipPlayer(canvas);
      this.player = player;
      try {
        const headers = token ? { Authorization: `Bearer ${token}` } : {};
        await player.load({ manifestUrl: clip.manifest_url, clipUrl: clip.state_url, headers });
        if (this.player !== player) return; // replaced while loading
        player.setRate(this.rate);
        player.play();
        return;
      } catch (err) {
        console.warn("drawing the clip failed; playing its video instead", err);
        this.dispose();
      }
    }
    const video = document.createElement("video");
    Object.assign(video, { muted: true, loop: true, autoplay: true, playsInline: true });
    video.preload = "auto";
    video.setAttribute("aria-label", this.label);
    this.frame.prepend(video);
    this.video = video;
    video.src =
      clip.format === "state" ? (this.blobUrl = await videoBlobUrl(clip.url, token)) : clip.url;
    video.playbackRate = this.rate;
    video.play().catch(() => {});
  }

  get currentTime() {
    if (this.player) return this.player.currentTime;
    return this.video ? this.video.currentTime : 0;
  }

  set currentTime(t) {
    if (this.player) this.player.currentTime = t;
    else if (this.video) this.video.currentTime = t;
  }

  play() {
    if (this.player) this.player.play();
    else this.video?.play().catch(() => {});
  }

  replay() {
    if (this.player) this.player.replay();
    else if (this.video) {
      this.video.currentTime = 0;
      this.video.play().catch(() => {});
    }
  }

  setRate(rate) {
    this.rate = rate;
    if (this.player) this.player.setRate(rate);
    else if (this.video) this.video.playbackRate = rate;
  }

  dispose() {
    this.player?.dispose();
    this.player?.canvas.remove();
    this.player = null;
    this.video?.remove();
    this.video = null;
    if (this.blobUrl) URL.revokeObjectURL(this.blobUrl);
    this.blobUrl = null;
  }
}

/** A query's clips on one clock: the first leads, the others follow it. */
export class ClipGroup {
  constructor(views) {
    this.views = views;
    this.timer = setInterval(() => this.sync(), 250);
  }

  sync() {
    const [lead, ...rest] = this.views;
    if (!lead) return;
    for (const v of rest) {
      if (Math.abs(v.currentTime - lead.currentTime) > 0.15) v.currentTime = lead.currentTime;
    }
  }

  replay() {
    for (const v of this.views) v.replay();
  }

  setRate(rate) {
    for (const v of this.views) v.setRate(rate);
  }

  get currentTime() {
    return this.views[0]?.currentTime || 0;
  }

  dispose() {
    clearInterval(this.timer);
    for (const v of this.views) v.dispose();
  }
}
