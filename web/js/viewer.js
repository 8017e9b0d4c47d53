// The standalone clip viewer: /static/viewer.html?manifest=URL&clip=URL&mode=color|id
// &width=640&height=480&frame=K draws one state clip with a ClipPlayer and exposes
// window.coachlabViewer = { ready, player, renderFrame(k), fps(seconds) } for tests and
// the page benchmark. Same-origin URLs only.

import { ClipPlayer, webgl2Available } from "./scene/player.js";

function sameOrigin(value, name) {
  if (!value) throw new Error(`viewer: missing ?${name}=`);
  const url = new URL(value, location.href);
  if (url.origin !== location.origin) throw new Error(`viewer: ${name} must be same-origin`);
  return url.href;
}

function size(value, fallback) {
  const n = Number.parseInt(value ?? "", 10);
  return Number.isFinite(n) && n >= 16 && n <= 4096 ? n : fallback;
}

function median(xs) {
  const s = [...xs].sort((a, b) => a - b);
  if (!s.length) return 0;
  const k = Math.floor(s.length / 2);
  return s.length % 2 ? s[k] : (s[k - 1] + s[k]) / 2;
}

const params = new URLSearchParams(location.search);
const canvas = document.getElementById("clip");
const width = size(params.get("width"), 640);
const height = size(params.get("height"), 480);
canvas.style.width = `${width}px`;
canvas.style.height = `${height}px`;
canvas.style.display = "block";

const viewer = { player: null, ready: null, renderFrame: null, fps: null };
window.coachlabViewer = viewer;

viewer.ready = (async () => {
  if (!webgl2Available()) throw new Error("viewer: WebGL2 is not available");
  const mode = params.get("mode") === "id" ? "id" : "color";
  const player = new ClipPlayer(canvas, { mode });
  viewer.player = player;
  await player.load({
    manifestUrl: sameOrigin(params.get("manifest"), "manifest"),
    clipUrl: sameOrigin(params.get("clip"), "clip"),
  });
  const frame = Number.parseInt(params.get("frame") ?? "0", 10) || 0;
  viewer.renderFrame(frame);
  return true;
})();

/** Draw frame k (0-based, clamped) now. */
viewer.renderFrame = (k) => {
  const p = viewer.player;
  const i = Math.min(Math.max(0, Math.trunc(k)), p.frames - 1);
  p.pause();
  p.currentTime = i / p.clip.fps;
  p.renderAt(i / p.clip.fps);
  return i;
};

/** Play for `seconds`, drawing every animation frame; resolves with the median frames
 * per second drawn (over the intervals between drawn frames). */
viewer.fps = (seconds) =>
  new Promise((resolve) => {
    const p = viewer.player;
    p.pause();
    const gl = p.renderer.getContext();
    const pixel = new Uint8Array(4);
    const intervals = [];
    const t0 = performance.now();
    let last = null;
    const step = (now) => {
      p.advance(last === null ? 0 : (now - last) / 1000);
      // Wait for the GPU to finish this frame, so the count is frames really drawn.
      gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, pixel);
      const done = performance.now();
      if (last !== null) intervals.push(now - last);
      last = now;
      if (done - t0 < seconds * 1000) requestAnimationFrame(step);
      else {
        const m = median(intervals);
        viewer.lastFps = { frames: intervals.length, seconds: (done - t0) / 1000 };
        resolve(m > 0 ? 1000 / m : 0);
      }
    };
    requestAnimationFrame(step);
  });

viewer.ready.catch((err) => {
  const el = document.getElementById("viewer-error");
  el.textContent = String(err?.message || err);
  el.hidden = false;
});
