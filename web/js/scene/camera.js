// MuJoCo's free-camera math, so the page looks through the same cameras as the EGL
// clips: the main view uses MuJoCo's own resolved GL camera from the manifest (`gl`),
// the inset views an orbit (look-at, distance, azimuth, elevation) around their anchor.

import * as THREE from "three";

const DEG = Math.PI / 180;

/** forward, up and position of a MuJoCo free camera (azimuth/elevation in degrees). */
export function orbitPose(lookat, distance, azimuth, elevation) {
  const ca = Math.cos(azimuth * DEG);
  const sa = Math.sin(azimuth * DEG);
  const ce = Math.cos(elevation * DEG);
  const se = Math.sin(elevation * DEG);
  const forward = [ce * ca, ce * sa, se];
  const up = [-se * ca, -se * sa, ce];
  const pos = lookat.map((v, i) => v - distance * forward[i]);
  return { pos, forward, up };
}

/** Point a three camera from `pos` along `forward` with `up` (all world, z-up). */
export function poseCamera(camera, { pos, forward, up }) {
  camera.position.fromArray(pos);
  camera.up.fromArray(up);
  camera.lookAt(pos[0] + forward[0], pos[1] + forward[1], pos[2] + forward[2]);
  camera.updateMatrixWorld(true);
}

/** A perspective camera with MuJoCo's vertical fovy; aspect set per viewport. */
export function makeCamera(fovy, near, far) {
  const cam = new THREE.PerspectiveCamera(fovy, 4 / 3, near, far);
  cam.up.set(0, 0, 1);
  return cam;
}

/**
 * The main camera of a preset. Its frustum (near, far, top) is MuJoCo's resolved GL
 * camera's (`gl`); its pose is the orbit's. MuJoCo resolves two GL cameras (the stereo
 * eyes, `ipd` apart) and draws a mono view through their average (`mjv_averageCamera`):
 * `gl` holds the left eye, half an ipd (34 mm) to the side, while the orbit pose is the
 * average exactly (same forward and up, checked here against `gl`).
 */
export function mainCamera(manifest, presetName) {
  const preset = manifest.cameras[presetName];
  const gl = preset.gl;
  const o = preset.orbit;
  const pose = orbitPose(o.lookat, o.distance, o.azimuth, o.elevation);
  const off = pose.forward.reduce((s, v, i) => s + Math.abs(v - gl.forward[i]), 0);
  if (off > 1e-4) throw new Error(`manifest: camera ${presetName}: orbit and gl disagree`);
  // MuJoCo's frustum: top = near * tan(fovy / 2); keep its exact near plane and height.
  const fovy = (2 * Math.atan(gl.top / gl.near)) / DEG;
  const cam = makeCamera(fovy, gl.near, gl.far);
  poseCamera(cam, pose);
  return cam;
}

/** The inset camera of a preset, or null; `update(anchorPoint)` re-aims it each frame. */
export function insetCamera(manifest, presetName) {
  const inset = manifest.cameras[presetName].inset;
  if (!inset) return null;
  const cam = makeCamera(manifest.fovy, manifest.znear, manifest.zfar);
  const point = new THREE.Vector3();
  return {
    inset,
    camera: cam,
    update(anchor) {
      if (inset.anchor === "fixed" || !anchor) point.set(0, 0, 0);
      else point.copy(anchor);
      const lookat = [
        point.x + inset.offset[0],
        point.y + inset.offset[1],
        point.z + inset.offset[2],
      ];
      poseCamera(cam, orbitPose(lookat, inset.distance, inset.azimuth, inset.elevation));
    },
  };
}

/** The inset's picture in pixels for a frame `width` wide (core/render/camera.py Inset.size). */
export function insetSize(inset, width) {
  const w = Math.max(16, 2 * Math.round((inset.width * width) / 2));
  return [w, Math.max(16, 2 * Math.round((w * 3) / 8))];
}
