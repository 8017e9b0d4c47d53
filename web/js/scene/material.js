// MuJoCo's look at a low cost: per-vertex (Gouraud) lighting, as MuJoCo's fixed-function
// renderer lights, from ambient + directional lights (the manifest's and the headlight),
// colour = rgba * (ambient + emission + sum diffuse * max(0, n.l)), written unconverted
// (MuJoCo's numbers are the framebuffer's). Per-vertex lighting costs a fraction of
// three's per-fragment Lambert on a CPU rasteriser (SwiftShader), where the desk and the
// floor fill most of the frame; on flat faces lit by directional lights it is exact.

import * as THREE from "three";

export const MAX_LIGHTS = 4;

/** Light uniforms shared by every material of a player (world-space directions). */
export function makeLighting() {
  return {
    uAmbient: { value: new THREE.Vector3() },
    uLightDir: { value: Array.from({ length: MAX_LIGHTS }, () => new THREE.Vector3()) },
    uLightColor: { value: Array.from({ length: MAX_LIGHTS }, () => new THREE.Vector3()) },
  };
}

const vertexShader = `
#define MAX_LIGHTS ${MAX_LIGHTS}
uniform vec3 uColor;
uniform float uEmission;
uniform vec3 uAmbient;
uniform vec3 uLightDir[MAX_LIGHTS];
uniform vec3 uLightColor[MAX_LIGHTS];
varying vec3 vColor;
void main() {
  vec3 n = normalize(mat3(modelMatrix) * normal);
  vec3 light = uAmbient + vec3(uEmission);
  for (int i = 0; i < MAX_LIGHTS; i++) light += uLightColor[i] * max(dot(n, uLightDir[i]), 0.0);
  vColor = min(uColor * light, vec3(1.0));
  gl_Position = projectionMatrix * modelViewMatrix * vec4(position, 1.0);
}`;

const fragmentShader = `
uniform float uOpacity;
varying vec3 vColor;
void main() {
  gl_FragColor = vec4(vColor, uOpacity);
}`;

/** A material of MuJoCo colour `rgba` (linear numbers) lit by `lighting`. */
export function litMaterial(lighting, rgba, emission = 0) {
  const transparent = rgba[3] < 1;
  return new THREE.ShaderMaterial({
    uniforms: {
      ...lighting,
      uColor: { value: new THREE.Vector3(rgba[0], rgba[1], rgba[2]) },
      uOpacity: { value: rgba[3] },
      uEmission: { value: emission },
    },
    vertexShader,
    fragmentShader,
    transparent,
    depthWrite: !transparent,
  });
}

/** Set a lit material's colour (the tool's force tint). */
export function setColor(material, rgba) {
  material.uniforms.uColor.value.set(rgba[0], rgba[1], rgba[2]);
  material.uniforms.uOpacity.value = rgba[3];
}

/**
 * Fill `lighting` from the manifest: returns aim(camera), which points the headlight
 * along that camera's view (call it before each pass).
 */
export function setupLighting(lighting, manifest) {
  const head = manifest.headlight;
  const amb = head.active ? [...head.ambient] : [0, 0, 0];
  const lights = manifest.lights.slice(0, MAX_LIGHTS - 1);
  for (const l of manifest.lights) l.ambient.forEach((v, i) => (amb[i] += v));
  lighting.uAmbient.value.fromArray(amb);
  lights.forEach((l, i) => {
    lighting.uLightDir.value[i].set(-l.dir[0], -l.dir[1], -l.dir[2]).normalize();
    lighting.uLightColor.value[i].fromArray(l.diffuse);
  });
  const k = lights.length;
  const fwd = new THREE.Vector3();
  return (camera) => {
    if (!head.active) return;
    camera.getWorldDirection(fwd);
    lighting.uLightDir.value[k].copy(fwd).negate();
    lighting.uLightColor.value[k].fromArray(head.diffuse);
  };
}
