// ClipPlayer: draws a state clip (server-simulated poses) with three.js in a WebGL2 canvas,
// looking like the EGL clips (core/render/renderer.py): main view, inset, force bar.
// PlayerGroup: one clock for the side-by-side clips of a preference query.

import * as THREE from "three";
import { checkClipAgainstManifest, decodeClip } from "./clip.js";
import { buildDecor, buildForceBar, forceRgba } from "./decor.js";
import { insetCamera, insetSize, mainCamera } from "./camera.js";
import { LAYER_ARM, LAYER_SHADOW, applyOverrides, buildScene } from "./manifest.js";
import { litMaterial, makeLighting, setColor, setupLighting } from "./material.js";

const manifests = new Map(); // URL -> Promise<{ manifest, digest }>

/** Whether this browser can draw state clips (WebGL2). */
export function webgl2Available() {
  try {
    const c = document.createElement("canvas");
    const gl = c.getContext("webgl2");
    if (!gl) return false;
    gl.getExtension("WEBGL_lose_context")?.loseContext();
    return true;
  } catch {
    return false;
  }
}

async function fetchOk(url, headers) {
  const r = await fetch(url, { headers: headers || {}, credentials: "same-origin" });
  if (!r.ok) throw new Error(`${url}: HTTP ${r.status}`);
  return r;
}

async function sha256Hex(buffer) {
  if (!globalThis.crypto?.subtle) return null; // insecure context: skip the digest check
  const d = new Uint8Array(await crypto.subtle.digest("SHA-256", buffer));
  return Array.from(d, (b) => b.toString(16).padStart(2, "0")).join("");
}

function loadManifest(url, headers) {
  let p = manifests.get(url);
  if (!p) {
    p = (async () => {
      const buf = await (await fetchOk(url, headers)).arrayBuffer();
      const manifest = JSON.parse(new TextDecoder().decode(buf));
      return { manifest, digest: await sha256Hex(buf) };
    })();
    manifests.set(url, p);
    p.catch(() => manifests.delete(url));
  }
  return p;
}

export class ClipPlayer {
  constructor(canvas, opts = {}) {
    this.canvas = canvas;
    this.mode = opts.mode === "id" ? "id" : "color";
    const id = this.mode === "id";
    this.overlays = !id && opts.overlays !== false;
    this.insets = !id && opts.insets !== false;
    this.loop = true;
    this._rate = 1;
    this._time = 0;
    this._drawn = NaN;
    this._playing = false;
    this._raf = 0;
    this._last = 0;
    this.clip = null;
    this.manifest = null;
    this.renderer = new THREE.WebGLRenderer({
      canvas,
      antialias: false,
      alpha: false,
      preserveDrawingBuffer: id,
      powerPreference: "high-performance",
    });
    this.renderer.setPixelRatio(1);
    // MuJoCo writes its lit colours to the framebuffer as they are: so do we.
    this.renderer.outputColorSpace = THREE.LinearSRGBColorSpace;
    this.renderer.autoClear = false;
    this.renderer.shadowMap.enabled = false;
    this.renderer.info.autoReset = false; // renderer.info counts one whole frame (all passes)
    this._size = [0, 0];
    this._resize();
    if (typeof ResizeObserver !== "undefined") {
      this._observer = new ResizeObserver(() => {
        if (this._resize()) this._redraw();
      });
      this._observer.observe(canvas);
    }
  }

  _resize() {
    const dpr = window.devicePixelRatio || 1;
    const cw = this.canvas.clientWidth || this.canvas.width || 640;
    const w = Math.max(16, Math.round(cw * dpr));
    const h = Math.round((w * 3) / 4);
    if (w === this._size[0] && h === this._size[1]) return false;
    this._size = [w, h];
    this.renderer.setSize(w, h, false);
    if (this.clip) this._layout();
    return true;
  }

  async load({ manifestUrl, clipUrl, headers } = {}) {
    const [{ manifest, digest }, clipBuf] = await Promise.all([
      loadManifest(manifestUrl, headers),
      fetchOk(clipUrl, headers).then((r) => r.arrayBuffer()),
    ]);
    const clip = decodeClip(clipBuf);
    checkClipAgainstManifest(clip, manifest, digest);
    this._build(manifest, clip);
    this._time = 0;
    this._drawn = NaN;
    this.renderAt(0);
  }

  _material(obj) {
    if (this.mode === "id") {
      const cls = this.manifest.classes[obj.class] || 0;
      const key = `id${cls}`;
      if (!this._materials.has(key)) {
        const color = new THREE.Color().setRGB((cls * 16) / 255, 0, 0, THREE.LinearSRGBColorSpace);
        this._materials.set(key, new THREE.MeshBasicMaterial({ color }));
      }
      return this._materials.get(key);
    }
    const rgba = obj.rgba;
    const tool = obj.kind === "geom" && obj.id === this.manifest.tool_geom;
    const key = tool ? "tool" : rgba.join(",");
    if (!this._materials.has(key)) this._materials.set(key, litMaterial(this._lighting, rgba));
    return this._materials.get(key);
  }

  _build(manifest, clip) {
    this._disposeScene();
    this.manifest = manifest;
    this.clip = clip;
    this._materials = new Map();
    this._lighting = makeLighting();
    this._aim = setupLighting(this._lighting, manifest);
    const scene = new THREE.Scene();
    scene.background = new THREE.Color(0, 0, 0);
    const built = buildScene(manifest, (o) => this._material(o));
    applyOverrides(built.objects, clip.header.overrides);
    this._built = built;
    this._overridesAt = -1;
    this._overrides = clip.header.overrides;
    scene.add(built.world);
    this._roots = manifest.bodies.map((b) => built.roots.get(b.id));
    for (const g of this._roots) scene.add(g);
    this._anchor = manifest.anchors?.tool;
    this._toolMaterial = this.mode === "color" ? this._materials.get("tool") || null : null;
    this.scene = scene;
    this.camera = mainCamera(manifest, clip.header.camera);
    this.camera.layers.enable(LAYER_ARM);
    this._inset = this.insets ? insetCamera(manifest, clip.header.camera) : null;
    if (this._inset) {
      const c = this._inset.camera;
      if (!this._inset.inset.xray) c.layers.enable(LAYER_ARM);
      if (this._inset.inset.shadow) c.layers.enable(LAYER_SHADOW);
    }
    this._decor = this.overlays ? buildDecor(manifest, clip.header, this._lighting) : null;
    if (this._decor) scene.add(this._decor.group);
    this._pose = { a: new THREE.Quaternion(), b: new THREE.Quaternion() };
    this._layout();
  }

  _layout() {
    const [w, h] = this._size;
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
    this._bar?.dispose();
    this._bar = this.overlays ? buildForceBar(w, h, this.manifest.decor.force) : null;
    if (this._inset) {
      const [iw, ih] = insetSize(this._inset.inset, w);
      const d = this.manifest.decor;
      const scale = w / d.reference_width_px;
      this._insetRect = {
        w: iw,
        h: ih,
        m: Math.round(d.inset_margin_px * scale),
        b: Math.max(1, Math.round(2 * scale)),
      };
      this._inset.camera.aspect = iw / ih;
      this._inset.camera.updateProjectionMatrix();
    }
    this._drawn = NaN;
  }

  get frames() {
    return this.clip ? this.clip.frames : 0;
  }

  get duration() {
    return this.clip ? this.clip.frames / this.clip.fps : 0;
  }

  get currentTime() {
    return this._time;
  }

  set currentTime(t) {
    this._time = Math.min(Math.max(0, Number(t) || 0), this.duration);
    this.renderAt(this._time);
  }

  setRate(rate) {
    if (!(rate > 0)) throw new Error(`rate must be > 0, got ${rate}`);
    this._rate = rate;
  }

  play() {
    if (this._playing || !this.clip) return;
    if (this._time >= this.duration) this._time = 0;
    this._playing = true;
    this._last = performance.now();
    const step = (now) => {
      if (!this._playing) return;
      this.advance((now - this._last) / 1000);
      this._last = now;
      if (this._playing) this._raf = requestAnimationFrame(step);
    };
    this._raf = requestAnimationFrame(step);
  }

  /** Move the clock by `dt` seconds of wall time (times the rate) and draw. */
  advance(dt) {
    const d = this.duration;
    let t = this._time + dt * this._rate;
    if (t >= d) {
      if (this.loop) t = d > 0 ? t % d : 0;
      else {
        t = d;
        this.pause();
      }
    }
    this._time = t;
    if (t !== this._drawn) this.renderAt(t);
  }

  pause() {
    this._playing = false;
    cancelAnimationFrame(this._raf);
  }

  replay() {
    this._time = 0;
    this.renderAt(0);
    this.play();
  }

  get playing() {
    return this._playing;
  }

  _redraw() {
    if (this.clip) {
      this._drawn = NaN;
      this.renderAt(this._time);
    }
  }

  /** World markers that move during the clip (`override_changes`): the latest change at
   * or before frame i, placed only when it changes. */
  _applyOverridesAt(i) {
    const changes = this.clip.header.override_changes || [];
    let at = -1;
    for (let j = 0; j < changes.length && changes[j][0] <= i; j++) at = j;
    if (at === this._overridesAt) return;
    this._overridesAt = at;
    this._overrides = at < 0 ? this.clip.header.overrides : changes[at][1];
    applyOverrides(this._built.objects, this._overrides);
  }

  /** Set the streamed bodies to the state at time t (positions lerped, rotations slerped). */
  _applyState(t) {
    const c = this.clip;
    const x = Math.min(Math.max(0, t * c.fps), c.frames - 1);
    const i0 = Math.floor(x);
    const i1 = Math.min(i0 + 1, c.frames - 1);
    const a = x - i0;
    const p = c.poses;
    const { a: qa, b: qb } = this._pose;
    for (let k = 0; k < this._roots.length; k++) {
      const o0 = (i0 * c.bodies + k) * 7;
      const o1 = (i1 * c.bodies + k) * 7;
      const g = this._roots[k];
      g.position.set(
        p[o0] + a * (p[o1] - p[o0]),
        p[o0 + 1] + a * (p[o1 + 1] - p[o0 + 1]),
        p[o0 + 2] + a * (p[o1 + 2] - p[o0 + 2]),
      );
      qa.set(p[o0 + 4], p[o0 + 5], p[o0 + 6], p[o0 + 3]);
      if (a > 0) {
        qb.set(p[o1 + 4], p[o1 + 5], p[o1 + 6], p[o1 + 3]);
        qa.slerp(qb, a);
      }
      g.quaternion.copy(qa);
    }
    return i0;
  }

  /** The tool anchor (or another manifest anchor) in world coordinates, after _applyState. */
  _anchorWorld(name) {
    const an = this.manifest.anchors?.[name];
    if (!an) return null;
    if (an.root === 0) {
      // A world point (the push target): where this clip's world puts its site, as
      // MuJoCo's inset follows `site_xpos`, not where the manifest's model has it.
      const moved = an.site === undefined ? null : this._overrides?.site?.[String(an.site)];
      return new THREE.Vector3().fromArray(moved || an.pos);
    }
    const v = new THREE.Vector3().fromArray(an.pos);
    const k = this.manifest.bodies.findIndex((b) => b.id === an.root);
    const g = this._roots[k];
    g.updateMatrixWorld(true);
    return v.applyMatrix4(g.matrixWorld);
  }

  /** Draw the state at time t now (always; the play loop skips unchanged times). */
  renderAt(t) {
    if (!this.clip) return;
    this._drawn = t;
    this.renderer.info.reset();
    const i = this._applyState(t);
    this._applyOverridesAt(i);
    const c = this.clip;
    const force = c.force[i];
    const nominal = c.nominal[i];
    const f = this.manifest.decor.force;
    if (this._toolMaterial) setColor(this._toolMaterial, forceRgba(force, f));
    this.scene.updateMatrixWorld(true);
    const anchorName = this._inset?.inset.anchor;
    const anchor = anchorName && anchorName !== "fixed" ? this._anchorWorld(anchorName) : null;
    const tip = this._decor && this._inset?.inset.shadow ? this._anchorWorld("tool") : null;
    this._decor?.update(c.wiped[i], tip);
    const r = this.renderer;
    const [w, h] = this._size;
    r.setScissorTest(false);
    r.setViewport(0, 0, w, h);
    r.setClearColor(0x000000, 1);
    r.clear();
    this._aimHead(this.camera);
    r.render(this.scene, this.camera);
    if (this._inset) {
      const { w: iw, h: ih, m, b } = this._insetRect;
      this._inset.update(anchor);
      r.setScissorTest(true);
      const [br, bg, bb] = this.manifest.decor.inset_border_rgb;
      r.setScissor(m - b, h - m - ih - b, iw + 2 * b, ih + 2 * b);
      r.setClearColor(
        new THREE.Color().setRGB(br / 255, bg / 255, bb / 255, THREE.LinearSRGBColorSpace),
        1,
      );
      r.clear();
      r.setScissor(m, h - m - ih, iw, ih);
      r.setViewport(m, h - m - ih, iw, ih);
      r.setClearColor(0x000000, 1);
      r.clear();
      this._aimHead(this._inset.camera);
      r.render(this.scene, this._inset.camera);
      r.setScissorTest(false);
      r.setViewport(0, 0, w, h);
    }
    if (this._bar) {
      this._bar.update(force, nominal);
      r.render(this._bar.scene, this._bar.camera);
    }
  }

  _aimHead(camera) {
    this._aim(camera); // MuJoCo's headlight shines along each camera's view
  }

  /** World points -> canvas pixels [x, y] (origin top-left) through the main camera. */
  project(points) {
    const [w, h] = this._size;
    const v = new THREE.Vector3();
    return points.map((p) => {
      v.set(p[0], p[1], p[2]).project(this.camera);
      return [((v.x + 1) / 2) * w, ((1 - v.y) / 2) * h];
    });
  }

  _disposeScene() {
    this._bar?.dispose();
    this._bar = null;
    if (this._materials) for (const m of this._materials.values()) m.dispose();
    this.scene = null;
  }

  dispose() {
    this.pause();
    this._observer?.disconnect();
    this._disposeScene();
    this.renderer.dispose();
    this.clip = null;
  }
}

/** One clock for N players: the side-by-side clips of a preference query stay in step. */
export class PlayerGroup {
  constructor(players) {
    this.players = players;
    this._time = 0;
    this._rate = 1;
    this._playing = false;
    this._raf = 0;
    this.loop = true;
  }

  get duration() {
    return Math.max(0, ...this.players.map((p) => p.duration));
  }

  get currentTime() {
    return this._time;
  }

  set currentTime(t) {
    this._time = Math.min(Math.max(0, Number(t) || 0), this.duration);
    for (const p of this.players) p.currentTime = this._time;
  }

  setRate(rate) {
    if (!(rate > 0)) throw new Error(`rate must be > 0, got ${rate}`);
    this._rate = rate;
  }

  play() {
    if (this._playing) return;
    for (const p of this.players) p.pause();
    if (this._time >= this.duration) this._time = 0;
    this._playing = true;
    let last = performance.now();
    const step = (now) => {
      if (!this._playing) return;
      const d = this.duration;
      let t = this._time + ((now - last) / 1000) * this._rate;
      last = now;
      if (t >= d) {
        if (this.loop) t = d > 0 ? t % d : 0;
        else {
          t = d;
          this._playing = false;
        }
      }
      this.currentTime = t;
      if (this._playing) this._raf = requestAnimationFrame(step);
    };
    this._raf = requestAnimationFrame(step);
  }

  pause() {
    this._playing = false;
    cancelAnimationFrame(this._raf);
  }

  replay() {
    this.currentTime = 0;
    this.play();
  }
}
