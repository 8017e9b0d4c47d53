// Decode a state clip (core/render/state_clip.py): b"CLST" | uint32 header length |
// JSON header | float32 poses[frames, bodies, 7] | float32 force | float32 nominal |
// uint32 wiped. Little-endian throughout; a malformed clip throws an Error saying why.

const MAGIC = [0x43, 0x4c, 0x53, 0x54]; // "CLST"
const FORMAT_VERSION = 1;
const MAX_HEADER = 64 * 1024;
const MAX_FRAMES = 20 * 60;

export function decodeClip(buffer) {
  if (!(buffer instanceof ArrayBuffer)) throw new Error("state clip: not an ArrayBuffer");
  const bytes = new Uint8Array(buffer);
  if (bytes.length < 8 || MAGIC.some((b, i) => bytes[i] !== b)) {
    throw new Error("state clip: bad magic (not a state clip)");
  }
  const view = new DataView(buffer);
  const h = view.getUint32(4, true);
  if (h > MAX_HEADER || h % 4 !== 0 || 8 + h > bytes.length) {
    throw new Error(`state clip: header of ${h} bytes does not fit the clip`);
  }
  let header;
  try {
    header = JSON.parse(new TextDecoder().decode(bytes.subarray(8, 8 + h)));
  } catch (err) {
    throw new Error(`state clip: header is not JSON (${err.message})`);
  }
  if (!header || typeof header !== "object" || header.v !== FORMAT_VERSION) {
    throw new Error("state clip: unknown format version");
  }
  const n = header.frames;
  const bodies = header.bodies;
  if (!Number.isInteger(n) || n <= 0 || n > MAX_FRAMES || !Array.isArray(bodies)) {
    throw new Error("state clip: no valid frame count or body list");
  }
  if (!Number.isInteger(header.fps) || header.fps <= 0) {
    throw new Error("state clip: no valid fps");
  }
  const nb = bodies.length;
  const want = 8 + h + 4 * n * (7 * nb + 3);
  if (bytes.length !== want) {
    throw new Error(`state clip: ${bytes.length} bytes, its header says ${want}`);
  }
  // 8 + h is a multiple of 4, so typed views on the buffer are aligned (little-endian
  // hosts: every browser this runs on).
  let off = 8 + h;
  const poses = new Float32Array(buffer, off, n * nb * 7);
  off += 4 * n * nb * 7;
  const force = new Float32Array(buffer, off, n);
  const nominal = new Float32Array(buffer, off + 4 * n, n);
  const wiped = new Uint32Array(buffer, off + 8 * n, n);
  return { header, frames: n, bodies: nb, fps: header.fps, poses, force, nominal, wiped };
}

/** Check that a clip names the manifest it is drawn with (same digest, same bodies). */
export function checkClipAgainstManifest(clip, manifest, digest) {
  if (digest && clip.header.manifest !== digest) {
    throw new Error("state clip: made for another manifest");
  }
  const ids = manifest.bodies.map((b) => b.id);
  const same =
    ids.length === clip.header.bodies.length && ids.every((id, i) => id === clip.header.bodies[i]);
  if (!same) throw new Error("state clip: its bodies are not the manifest's");
  if (!manifest.cameras[clip.header.camera]) {
    throw new Error(`state clip: unknown camera ${clip.header.camera}`);
  }
}
