// The scene manifest (core/render/manifest.py) as three.js objects: one Group per weld
// root (the world's is `world`), holding a Mesh per visible geom and site posed in its
// root's frame. MuJoCo's geoms are z-up: its cylinders and capsules lie along local z,
// three's along y, so their geometries are turned once when built.

import * as THREE from "three";

export const SEGMENTS = 16;
/** Radial segments of round geoms: low-poly, as the EGL clips (12 slices) are. */

export const LAYER_ARM = 1;
/** Geoms an x-ray inset leaves out (the arm's links): the main camera sees this layer. */
export const LAYER_SHADOW = 2;
/** What only a shadow inset draws (the mark under the tool). */

const geometryCache = new Map();

function cached(key, make) {
  let g = geometryCache.get(key);
  if (!g) {
    g = make();
    geometryCache.set(key, g);
  }
  return g;
}

function alongZ(geometry) {
  geometry.rotateX(Math.PI / 2); // three's y axis onto MuJoCo's z
  return geometry;
}

function decodeB64(text, Type) {
  const bin = atob(text);
  const bytes = new Uint8Array(bin.length);
  for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
  return new Type(bytes.buffer);
}

function meshGeometry(mesh) {
  const vert = decodeB64(mesh.vert, Float32Array);
  const face = decodeB64(mesh.face, Int32Array);
  const g = new THREE.BufferGeometry();
  // Unindexed: faceted normals, as MuJoCo draws a mesh without its own normals.
  const pos = new Float32Array(face.length * 3);
  for (let i = 0; i < face.length; i++) {
    pos.set(vert.subarray(3 * face[i], 3 * face[i] + 3), 3 * i);
  }
  g.setAttribute("position", new THREE.BufferAttribute(pos, 3));
  g.computeVertexNormals();
  return g;
}

/** The unit-free geometry of a geom type at MuJoCo `size` (a cached, shared instance). */
export function geomGeometry(type, size, meshes, meshId, segments = SEGMENTS) {
  const [a, b, c] = size;
  switch (type) {
    case "plane": {
      // Size 0 means infinite in MuJoCo: draw it large.
      const sx = a > 0 ? 2 * a : 200;
      const sy = b > 0 ? 2 * b : 200;
      return cached(`plane:${sx}:${sy}`, () => new THREE.PlaneGeometry(sx, sy));
    }
    case "sphere":
      return cached(
        `sphere:${a}:${segments}`,
        () => new THREE.SphereGeometry(a, segments, segments / 2),
      );
    case "ellipsoid":
      return cached(`ellipsoid:${a}:${b}:${c}:${segments}`, () =>
        new THREE.SphereGeometry(1, segments, segments / 2).scale(a, b, c),
      );
    case "capsule":
      return cached(`capsule:${a}:${b}:${segments}`, () =>
        alongZ(new THREE.CapsuleGeometry(a, 2 * b, segments / 4, segments)),
      );
    case "cylinder":
      return cached(`cylinder:${a}:${b}:${segments}`, () =>
        alongZ(new THREE.CylinderGeometry(a, a, 2 * b, segments)),
      );
    case "box":
      return cached(`box:${a}:${b}:${c}`, () => new THREE.BoxGeometry(2 * a, 2 * b, 2 * c));
    case "mesh":
      if (!meshes || !meshes[meshId]) throw new Error(`manifest: no mesh ${meshId}`);
      return meshGeometry(meshes[meshId]); // one per geom: meshes differ between tasks
    default:
      throw new Error(`manifest: unknown geom type ${type}`);
  }
}

/** A colour from MuJoCo's linear rgba numbers, as MuJoCo writes them (no sRGB decode). */
export function linearColor(rgba) {
  return new THREE.Color().setRGB(rgba[0], rgba[1], rgba[2], THREE.LinearSRGBColorSpace);
}

/** Check the manifest's shape before anything is built from it. */
export function checkManifest(m) {
  const ok =
    m &&
    typeof m === "object" &&
    Array.isArray(m.objects) &&
    Array.isArray(m.bodies) &&
    m.cameras &&
    typeof m.fovy === "number" &&
    m.classes &&
    m.decor;
  if (!ok) throw new Error("manifest: missing objects, bodies, cameras, fovy, classes or decor");
}

/**
 * Build the scene graph of a manifest.
 * `material(obj)` makes (or shares) the material of one object.
 * Returns { world, roots: Map(bodyId -> Group), objects: [{obj, mesh}], toolMeshes }.
 */
export function buildScene(manifest, material, { segments = SEGMENTS } = {}) {
  checkManifest(manifest);
  const world = new THREE.Group();
  world.name = "world";
  const roots = new Map([[0, world]]);
  for (const b of manifest.bodies) {
    const g = new THREE.Group();
    g.name = b.name || `body${b.id}`;
    g.matrixAutoUpdate = true;
    roots.set(b.id, g);
  }
  const objects = [];
  for (const obj of manifest.objects) {
    const parent = roots.get(obj.root);
    if (!parent) throw new Error(`manifest: object on unknown root ${obj.root}`);
    const geometry = geomGeometry(obj.type, obj.size, manifest.meshes, obj.mesh, segments);
    const mesh = new THREE.Mesh(geometry, material(obj));
    mesh.position.fromArray(obj.pos);
    const [w, x, y, z] = obj.quat;
    mesh.quaternion.set(x, y, z, w);
    mesh.name = `${obj.kind}${obj.id}`;
    mesh.userData.obj = obj;
    mesh.matrixAutoUpdate = false;
    mesh.updateMatrix();
    const hiddenByXray =
      obj.kind === "geom" &&
      obj.root !== 0 &&
      obj.id !== manifest.tool_geom &&
      obj.root !== manifest.cube_root;
    if (hiddenByXray) mesh.layers.set(LAYER_ARM);
    parent.add(mesh);
    objects.push({ obj, mesh });
  }
  return { world, roots, objects };
}

/** Place the world objects a clip moves (`overrides`: world-frame positions by id). */
export function applyOverrides(objects, overrides) {
  for (const { obj, mesh } of objects) {
    if (obj.root !== 0) continue;
    const pos = overrides?.[obj.kind]?.[String(obj.id)];
    mesh.position.fromArray(pos || obj.pos);
    mesh.updateMatrix();
  }
}
