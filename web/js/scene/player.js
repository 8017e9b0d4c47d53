// ClipPlayer: draws a state clip (server-simulated poses) with three.js in a WebGL2 canvas,
// looking like the EGL clips (core/render/renderer.py): main view, inset, force bar.
// PlayerGroup: one clock for the side-by-side clips of a preference query.

import * as THREE from "three";
import { checkClipAgainstManifest, decodeClip } from "./clip.js";
import { buildDecor, buildForceBar, forceRgba } from "./decor.js";
import { insetCamera, insetSize, mainCamera } from "./camera.js";
import { LAYER_ARM, LAYER_SHADOW, applyOverrides, buildScene, linearColor } from "./manifest.js";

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

const PI = Math.PI; // three's Lambert divides by pi; MuJoCo's lights do not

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
    if (!this._materials.has(key)) {
      this._materials.set(
        key,
        new THREE.MeshLambertMaterial({
          color: linearColor(rgba),
          transparent: rgba[3] < 1,
          opacity: rgba[3],
          side: obj.type === "plane" ? THREE.FrontSide : THREE.FrontSide,
        }),
      );
    }
    return this._materials.get(key);
  }

  _build(manifest, clip) {
    this._disposeScene();
    this.manifest = manifest;
    this.clip = clip;
    this._materials = new Map();
    const scene = new THREE.Scene();
    scene.background = new THREE.Color(0, 0, 0);
    const built = buildScene(manifest, (o) => this._material(o));
    applyOverrides(built.objects, clip.header.overrides);
    scene.add(built.world);
    this._roots = manifest.bodies.map((b) => built.roots.get(b.id));
    for (const g of this._roots) scene.add(g);
    this._anchor = manifest.anchors?.tool;
    if (this.mode === "color") {
      const amb = manifest.headlight.active ? manifest.headlight.ambient : [0, 0, 0];
      const ambient = manifest.lights.reduce((s, l) => s.map((v, i) => v + l.ambient[i]), amb);
      scene.add(new THREE.AmbientLight(linearColor(ambient), PI));
      for (const l of manifest.lights) {
        const d = new THREE.DirectionalLight(linearColor(l.diffuse), PI);
        d.position.set(-l.dir[0], -l.dir[1], -l.dir[2]);
        scene.add(d, d.target);
      }
      if (manifest.headlight.active) {
        this._head = new THREE.DirectionalLight(linearColor(manifest.headlight.diffuse), PI);
        scene.add(this._head, this._head.target);
      }
      this._toolMaterial = this._materials.get("tool") || null;
    }
    this.scene = scene;
    this.camera = mainCamera(manifest, clip.header.camera);
    this.camera.layers.enable(LAYER_ARM);
    this._inset = this.insets ? insetCamera(manifest, clip.header.camera) : null;
    if (this._inset) {
      const c = this._inset.camera;
      if (!this._inset.inset.xray) c.layers.enable(LAYER_ARM);
      if (this._inset.inset.shadow) c.layers.enable(LAYER_SHADOW);
    }
    this._decor = this.overlays ? buildDecor(manifest, clip.header) : null;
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
      this._insetRect = { w: iw, h: ih, m: Math.round(d.inset_margin_px * scale), b: Math.max(1, Math.round(2 * scale)) };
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
    this.renderAt(t);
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
    const v = new THREE.Vector3().fromArray(an.pos);
    if (an.root === 0) return v;
    const k = this.manifest.bodies.findIndex((b) => b.id === an.root);
    const g = this._roots[k];
    g.updateMatrixWorld(true);
    return v.applyMatrix4(g.matrixWorld);
  }

  renderAt(t) {
    if (!this.clip) return;
    if (t === this._drawn) return;
    this._drawn = t;
    const i = this._applyState(t);
    const c = this.clip;
    const force = c.force[i];
    const nominal = c.nominal[i];
    const f = this.manifest.decor.force;
    if (this._toolMaterial) this._toolMaterial.color.copy(linearColor(forceRgba(force, f)));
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
      r.setClearColor(new THREE.Color().setRGB(br / 255, bg / 255, bb / 255, THREE.LinearSRGBColorSpace), 1);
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
    if (!this._head) return;
    // The headlight shines along the camera's view, from the camera (MuJoCo's headlight).
    const fwd = new THREE.Vector3();
    camera.getWorldDirection(fwd);
    this._head.position.copy(camera.position);
    this._head.target.position.copy(camera.position).add(fwd);
    this._head.updateMatrixWorld();
    this._head.target.updateMatrixWorld();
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
