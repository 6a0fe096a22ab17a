// A small MessagePack decoder/encoder: the subset the service uses (nil, bool, int, float,
// str, bin, array, map). Written here so the page needs nothing from the network.

export function decode(buffer) {
  const bytes = buffer instanceof Uint8Array ? buffer : new Uint8Array(buffer);
  const view = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
  const text = new TextDecoder();
  let pos = 0;

  function str(n) { const s = text.decode(bytes.subarray(pos, pos + n)); pos += n; return s; }
  function bin(n) { const b = bytes.slice(pos, pos + n); pos += n; return b; }
  function array(n) { const a = new Array(n); for (let i = 0; i < n; i++) a[i] = read(); return a; }
  function map(n) { const m = {}; for (let i = 0; i < n; i++) { const k = read(); m[k] = read(); } return m; }

  function read() {
    const b = bytes[pos++];
    if (b <= 0x7f) return b;
    if (b >= 0xe0) return b - 0x100;
    if ((b & 0xf0) === 0x80) return map(b & 0x0f);
    if ((b & 0xf0) === 0x90) return array(b & 0x0f);
    if ((b & 0xe0) === 0xa0) return str(b & 0x1f);
    let v;
    switch (b) {
      case 0xc0: return null;
      case 0xc2: return false;
      case 0xc3: return true;
      case 0xc4: v = bytes[pos]; pos += 1; return bin(v);
      case 0xc5: v = view.getUint16(pos); pos += 2; return bin(v);
      case 0xc6: v = view.getUint32(pos); pos += 4; return bin(v);
      case 0xca: v = view.getFloat32(pos); pos += 4; return v;
      case 0xcb: v = view.getFloat64(pos); pos += 8; return v;
      case 0xcc: return bytes[pos++];
      case 0xcd: v = view.getUint16(pos); pos += 2; return v;
      case 0xce: v = view.getUint32(pos); pos += 4; return v;
      case 0xcf: v = Number(view.getBigUint64(pos)); pos += 8; return v;
      case 0xd0: v = view.getInt8(pos); pos += 1; return v;
      case 0xd1: v = view.getInt16(pos); pos += 2; return v;
      case 0xd2: v = view.getInt32(pos); pos += 4; return v;
      case 0xd3: v = Number(view.getBigInt64(pos)); pos += 8; return v;
      case 0xd9: v = bytes[pos]; pos += 1; return str(v);
      case 0xda: v = view.getUint16(pos); pos += 2; return str(v);
      case 0xdb: v = view.getUint32(pos); pos += 4; return str(v);
      case 0xdc: v = view.getUint16(pos); pos += 2; return array(v);
      case 0xdd: v = view.getUint32(pos); pos += 4; return array(v);
      case 0xde: v = view.getUint16(pos); pos += 2; return map(v);
      case 0xdf: v = view.getUint32(pos); pos += 4; return map(v);
      default: throw new Error(`msgpack: unsupported type byte 0x${b.toString(16)}`);
    }
  }
  return read();
}

// Encodes plain objects whose values are strings, numbers, booleans, null or Uint8Array.
export function encode(value) {
  const parts = [];
  const text = new TextEncoder();
  function header(small, n, codes) {
    if (n < 16 && small !== null) parts.push(new Uint8Array([small | n]));
    else if (n < 0x10000) parts.push(new Uint8Array([codes[0], n >> 8, n & 0xff]));
    else parts.push(new Uint8Array([codes[1], n >>> 24, (n >>> 16) & 0xff, (n >>> 8) & 0xff, n & 0xff]));
  }
  function write(v) {
    if (v === null || v === undefined) parts.push(new Uint8Array([0xc0]));
    else if (v === true || v === false) parts.push(new Uint8Array([v ? 0xc3 : 0xc2]));
    else if (typeof v === "number") {
      const b = new Uint8Array(9); b[0] = 0xcb; new DataView(b.buffer).setFloat64(1, v); parts.push(b);
    } else if (typeof v === "string") {
      const s = text.encode(v);
      if (s.length < 32) parts.push(new Uint8Array([0xa0 | s.length]));
      else header(null, s.length, [0xda, 0xdb]);
      parts.push(s);
    } else if (v instanceof Uint8Array) {
      const n = v.length;
      if (n < 0x100) parts.push(new Uint8Array([0xc4, n]));
      else if (n < 0x10000) parts.push(new Uint8Array([0xc5, n >> 8, n & 0xff]));
      else parts.push(new Uint8Array([0xc6, n >>> 24, (n >>> 16) & 0xff, (n >>> 8) & 0xff, n & 0xff]));
      parts.push(v);
    } else if (Array.isArray(v)) { header(0x90, v.length, [0xdc, 0xdd]); v.forEach(write); }
    else { const keys = Object.keys(v); header(0x80, keys.length, [0xde, 0xdf]); keys.forEach(k => { write(k); write(v[k]); }); }
  }
  write(value);
  const out = new Uint8Array(parts.reduce((n, p) => n + p.length, 0));
  let pos = 0;
  for (const p of parts) { out.set(p, pos); pos += p.length; }
  return out;
}
