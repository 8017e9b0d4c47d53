// The EGL clips' decorations (core/render/decor.py, overlay.py, renderer.py) for the page:
// grid tiles, cell outlines and the arrow of a feedback step, the goal disc of a wipe, the
// shadow mark of the contact inset, the tool's force tint and the force bar.

import * as THREE from "three";
import { LAYER_SHADOW } from "./manifest.js";
import { litMaterial } from "./material.js";

const SEG = 16;

/** "none" | "safe" | "unsafe" for a force (N), as overlay.force_band. */
export function forceBand(force, f) {
  if (Number.isNaN(force) || force < f.contact_min) return "none";
  return force <= f.safe_max ? "safe" : "unsafe";
}

export function forceRgba(force, f) {
  return { none: f.none_rgba, safe: f.safe_rgba, unsafe: f.unsafe_rgba }[forceBand(force, f)];
}

let lighting = null;

function decorMaterial(rgba, emission) {
  // MuJoCo's decor geoms: no specular, `emission` times their colour added to the light.
  return litMaterial(lighting, rgba, emission);
}

const unitBox = new THREE.BoxGeometry(2, 2, 2);
const unitDisc = new THREE.CylinderGeometry(1, 1, 2, SEG).rotateX(Math.PI / 2);
const unitCone = new THREE.ConeGeometry(1, 1, SEG).rotateX(Math.PI / 2).translate(0, 0, 0.5);

function box(center, half, material) {
  const m = new THREE.Mesh(unitBox, material);
  m.position.fromArray(center);
  m.scale.fromArray(half);
  return m;
}

function disc(radius, halfHeight, material) {
  const m = new THREE.Mesh(unitDisc, material);
  m.scale.set(radius, radius, halfHeight);
  return m;
}

/**
 * The 3D decorations of one clip: `group` goes into the scene, `shadow` (its own layer)
 * follows the tool; `update(frame)` sets the wiped tiles.
 */
export function buildDecor(manifest, header, lights) {
  lighting = lights;
  const d = manifest.decor;
  const group = new THREE.Group();
  group.name = "decor";
  const z0 = header.desk_height;
  const tiles = [];
  const grid = header.grid;
  const g = d.grid;
  const cellMat = decorMaterial(g.cell_rgba, 0.35);
  const wipedMat = decorMaterial(g.wiped_rgba, 0.35);
  if (grid) {
    const sx = (grid.x_range[1] - grid.x_range[0]) / grid.rows;
    const sy = (grid.y_range[1] - grid.y_range[0]) / grid.cols;
    const center = (r, c) => [grid.x_range[0] + (r + 0.5) * sx, grid.y_range[0] + (c + 0.5) * sy];
    const z = z0 + g.lift;
    const hx = sx / 2 - g.gap / 2;
    const hy = sy / 2 - g.gap / 2;
    for (let r = 0; r < grid.rows; r++) {
      for (let c = 0; c < grid.cols; c++) {
        const [cx, cy] = center(r, c);
        const t = box([cx, cy, z], [hx, hy, 0.0005], cellMat);
        t.renderOrder = 1;
        tiles.push(t);
        group.add(t);
      }
    }
    const outline = (cell, zz, rgba) => {
      const mat = decorMaterial(rgba, 0.35);
      const [cx, cy] = center(cell[0], cell[1]);
      const w = g.outline_width / 2;
      const t = 0.0008;
      const bx = sx / 2;
      const by = sy / 2;
      for (const [p, h] of [
        [
          [cx - bx + w, cy, zz],
          [w, by, t],
        ],
        [
          [cx + bx - w, cy, zz],
          [w, by, t],
        ],
        [
          [cx, cy - by + w, zz],
          [bx, w, t],
        ],
        [
          [cx, cy + by - w, zz],
          [bx, w, t],
        ],
      ]) {
        const b = box(p, h, mat);
        b.renderOrder = 2;
        group.add(b);
      }
    };
    const same = (a, b) => a && b && a[0] === b[0] && a[1] === b[1];
    if (grid.current) outline(grid.current, z + 0.0008, g.current_rgba);
    if (grid.target && !same(grid.target, grid.current)) {
      outline(grid.target, z + 0.001, g.target_rgba);
      if (grid.current) {
        const [ax, ay] = center(grid.current[0], grid.current[1]);
        const [bx, by] = center(grid.target[0], grid.target[1]);
        group.add(
          arrow(
            [ax, ay, z + 0.004],
            [ax + 0.75 * (bx - ax), ay + 0.75 * (by - ay), z + 0.004],
            g.arrow_rgba,
          ),
        );
      }
    }
  }
  if (header.goal_xy) {
    const gd = d.goal_disc;
    const m = disc(gd.radius, gd.half_height, decorMaterial(d.goal_rgba, 0.6));
    m.position.set(header.goal_xy[0], header.goal_xy[1], z0 + gd.lift);
    m.renderOrder = 3;
    group.add(m);
  }
  const s = d.shadow;
  const shadow = disc(s.radius, s.half_height, decorMaterial(s.rgba, 0.6));
  shadow.layers.set(LAYER_SHADOW);
  shadow.renderOrder = 3;
  group.add(shadow);
  let lastMask = -1;
  return {
    group,
    update(wiped, toolTip) {
      if (tiles.length && wiped !== lastMask) {
        lastMask = wiped;
        tiles.forEach((t, i) => {
          // Bit r*cols + c; beyond 32 cells the mask cannot say (the clip's uint32).
          t.material = i < 32 && (wiped >>> i) & 1 ? wipedMat : cellMat;
        });
      }
      if (toolTip) shadow.position.set(toolTip.x, toolTip.y, z0 + s.lift);
    },
  };
}

/** MuJoCo's arrow (mjv_connector, width w): a shaft and a cone head. */
function arrow(start, end, rgba, width = 0.008) {
  const a = new THREE.Vector3(...start);
  const b = new THREE.Vector3(...end);
  const dir = b.clone().sub(a);
  const len = dir.length();
  const group = new THREE.Group();
  const mat = decorMaterial(rgba, 0.5);
  const head = Math.min(len * 0.5, 4 * width);
  const shaft = new THREE.Mesh(unitDisc, mat);
  shaft.scale.set(width, width, (len - head) / 2);
  shaft.position.set(0, 0, (len - head) / 2);
  const cone = new THREE.Mesh(unitCone, mat);
  cone.scale.set(2 * width, 2 * width, head);
  cone.position.set(0, 0, len - head);
  group.add(shaft, cone);
  group.position.copy(a);
  group.quaternion.setFromUnitVectors(new THREE.Vector3(0, 0, 1), dir.normalize());
  group.renderOrder = 4;
  return group;
}

// -- the force bar (overlay.draw_force_bar), as pixel rectangles in an ortho HUD ----------

const PANEL = [24, 24, 28];
const BAND = [28, 72, 36];
const FRAME = [200, 200, 200];
const WHITE = [255, 255, 255];
const RED = [255, 80, 60];
const CYAN = [80, 200, 255];

const unitQuad = new THREE.PlaneGeometry(1, 1).translate(0.5, -0.5, 0);

function rgb8(c) {
  return new THREE.Color().setRGB(c[0] / 255, c[1] / 255, c[2] / 255, THREE.LinearSRGBColorSpace);
}

function flat(color) {
  return new THREE.MeshBasicMaterial({ color, depthTest: false, depthWrite: false });
}

/** A HUD of w x h pixels: rect(x0, y0, x1, y1) in rows from the top, like numpy slices. */
class Hud {
  constructor(w, h) {
    this.scene = new THREE.Scene();
    this.camera = new THREE.OrthographicCamera(0, w, 0, -h, -1, 1);
    this.order = 0;
  }

  rect(x0, y0, x1, y1, color) {
    const m = new THREE.Mesh(unitQuad, flat(rgb8(color)));
    m.renderOrder = this.order++;
    this.scene.add(m);
    const r = { mesh: m, set: (a, b, c, d) => place(m, a, b, c, d) };
    r.set(x0, y0, x1, y1);
    return r;
  }

  label(text, size, color, right, midY) {
    const c = document.createElement("canvas");
    const ctx = c.getContext("2d");
    const font = `${size}px sans-serif`;
    ctx.font = font;
    const w = Math.ceil(ctx.measureText(text).width) + 2;
    const h = Math.ceil(size * 1.2);
    c.width = w;
    c.height = h;
    ctx.font = font;
    ctx.textBaseline = "middle";
    ctx.fillStyle = `rgb(${color.join(",")})`;
    ctx.fillText(text, 1, h / 2);
    const tex = new THREE.CanvasTexture(c);
    tex.colorSpace = THREE.LinearSRGBColorSpace;
    tex.minFilter = THREE.LinearFilter;
    tex.generateMipmaps = false;
    const mat = new THREE.MeshBasicMaterial({
      map: tex,
      transparent: true,
      depthTest: false,
      depthWrite: false,
    });
    const m = new THREE.Mesh(unitQuad, mat);
    m.renderOrder = this.order++;
    this.scene.add(m);
    const r = {
      mesh: m,
      set: (rr, my) => place(m, rr - w, Math.round(my - h / 2), rr, Math.round(my - h / 2) + h),
    };
    r.set(right, midY);
    return r;
  }

  dispose() {
    this.scene.traverse((o) => {
      if (o.material) {
        o.material.map?.dispose();
        o.material.dispose();
      }
    });
  }
}

function place(m, x0, y0, x1, y1) {
  m.position.set(x0, -y0, 0);
  m.scale.set(Math.max(0, x1 - x0), Math.max(0, y1 - y0), 1);
  m.visible = x1 > x0 && y1 > y0;
}

/** The force bar of a w x h frame; `update(force, nominal)` per frame. */
export function buildForceBar(w, h, f) {
  const hud = new Hud(w, h);
  const bw = Math.max(4, Math.floor(w / 28));
  const x1 = w - Math.max(3, Math.floor(w / 64));
  const x0 = x1 - bw;
  const y0 = Math.floor(h / 10);
  const y1 = h - Math.floor(h / 10);
  const span = y1 - y0;
  const text = Math.max(8, Math.floor(h / 24));
  const frac = (v) =>
    !Number.isFinite(v) || v <= 0 ? 0 : Math.min(1, Math.sqrt(v / f.full_scale));
  const row = (v) => y1 - Math.round(span * frac(v));
  hud.rect(Math.max(0, x0 - 5 - 3 * text), Math.max(0, y0 - text), w, Math.min(h, y1 + 4), PANEL);
  hud.rect(x0, row(f.safe_max), x1, row(f.contact_min), BAND);
  hud.rect(x0 - 1, y0 - 1, x1 + 1, y0, FRAME);
  hud.rect(x0 - 1, y1, x1 + 1, y1 + 1, FRAME);
  hud.rect(x0 - 1, y0 - 1, x0, y1 + 1, FRAME);
  hud.rect(x1, y0 - 1, x1 + 1, y1 + 1, FRAME);
  const fill = hud.rect(x0, y1, x1, y1, WHITE);
  const fillColors = {
    none: rgb8(f.none_rgba.map((c) => Math.round(255 * c))),
    safe: rgb8(f.safe_rgba.map((c) => Math.round(255 * c))),
    unsafe: rgb8(f.unsafe_rgba.map((c) => Math.round(255 * c))),
  };
  const mark = (value, color, label) => {
    const y = Math.min(Math.max(row(value), y0), y1 - 1);
    hud.rect(Math.max(0, x0 - 4), y, x1, y + 1, color);
    hud.label(label, text, color, x0 - 5, y);
  };
  mark(f.contact_min, WHITE, "1 N");
  mark(f.safe_max, RED, "60 N");
  const aim = [0, 1, 2, 3].map(() => hud.rect(0, 0, 0, 0, CYAN));
  const aimLine = hud.rect(0, 0, 0, 0, CYAN);
  const aimLabel = hud.label("aim", text, CYAN, x0 - 7, y0);
  return {
    scene: hud.scene,
    camera: hud.camera,
    update(force, nominal) {
      const n = Math.round(span * frac(force));
      fill.set(x0, y1 - n, x1, y1);
      fill.mesh.material.color.copy(fillColors[forceBand(force, f)]);
      const show = Number.isFinite(nominal) && nominal > 0;
      aimLabel.mesh.visible = show;
      if (!show) {
        for (const a of aim) a.mesh.visible = false;
        aimLine.mesh.visible = false;
        return;
      }
      const y = Math.min(Math.max(row(nominal), y0 + 2), y1 - 3);
      aim.forEach((a, k) =>
        a.set(Math.max(0, x0 - 2 - k), y - k, Math.max(0, x0 - 2 - k) + 1, y + k + 1),
      );
      aimLine.set(x0, y, x1, y + 1);
      aimLabel.set(x0 - 7, y);
    },
    dispose: () => hud.dispose(),
  };
}
