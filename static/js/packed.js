// The packed numbers of the bulky frame fields (docs/protocol.md, "Packed"): base64 of int16
// (times `scale`, -32768 a gap) or float32 (NaN a gap), decoded into Float64Arrays that plotly
// draws directly (NaN breaks a line, like null).

const GAP_INT16 = -32768;
const decoded = new WeakMap(); // a frame's Packed object -> its array: decoded once, however often drawn

/** A Packed array as a Float64Array (NaN where the wire has a gap); do not modify it. */
export function unpack(packed) {
  if (!packed || !packed.data) return new Float64Array(0);
  let out = decoded.get(packed);
  if (!out) {
    out = decode(packed);
    decoded.set(packed, out);
  }
  return out;
}

function decode(packed) {
  const binary = atob(packed.data);
  const bytes = new Uint8Array(binary.length);
  for (let i = 0; i < binary.length; i += 1) bytes[i] = binary.charCodeAt(i);
  if (packed.dtype === "f4") return Float64Array.from(new Float32Array(bytes.buffer));
  const ints = new Int16Array(bytes.buffer);
  const out = new Float64Array(ints.length);
  const scale = packed.scale;
  for (let i = 0; i < ints.length; i += 1) out[i] = ints[i] === GAP_INT16 ? NaN : ints[i] * scale;
  return out;
}

/** PackedLines as the { x, y } of one plotly line trace (NaN between the polylines). */
export function unpackLines(lines) {
  return { x: unpack(lines?.x), y: unpack(lines?.y) };
}

/** Does PackedLines hold any point? */
export function hasPoints(lines) {
  return unpack(lines?.x).some((v) => !Number.isNaN(v));
}
