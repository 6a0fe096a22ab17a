// A 3D view on a 2D canvas: a floor grid and the tracked person (A) and the friend (B) as
// cone-like stick figures, orbitable with the mouse (drag) and zoomable (wheel).

// The 16 segments of the canonical 14-vertex body (pipeline/skeleton.py SEGMENTS), as
// [start, end, radius as a fraction of stature]; a test checks they match the Python table.
export const SEGMENTS = [
  [1, 0, 0.046], [1, 2, 0.041], [1, 5, 0.041], [2, 3, 0.027], [3, 4, 0.020], [5, 6, 0.027], [6, 7, 0.020],
  [1, 8, 0.057], [1, 11, 0.057], [2, 8, 0.042], [5, 11, 0.042], [8, 11, 0.055], [8, 9, 0.037], [9, 10, 0.025],
  [11, 12, 0.037], [12, 13, 0.025],
];

const COLOURS = { a: [64, 140, 230], b: [240, 140, 40] };

export class View3D {
  constructor(canvas) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.azimuth = 0.0;      // radians about +y; 0 looks from +z towards the origin
    this.elevation = 0.35;   // radians above the floor
    this.distance = 5.5;     // metres
    this.target = [0, 0.9, 0];
    this.a = null;
    this.b = null;
    this.drawCount = 0;
    let dragging = null;
    canvas.addEventListener("pointerdown", e => { dragging = [e.clientX, e.clientY]; canvas.setPointerCapture(e.pointerId); });
    canvas.addEventListener("pointerup", () => { dragging = null; });
    canvas.addEventListener("pointermove", e => {
      if (!dragging) return;
      this.azimuth -= (e.clientX - dragging[0]) * 0.01;
      this.elevation = Math.max(-0.1, Math.min(1.5, this.elevation + (e.clientY - dragging[1]) * 0.01));
      dragging = [e.clientX, e.clientY];
      this.draw();
    });
    canvas.addEventListener("wheel", e => {
      e.preventDefault();
      this.distance = Math.max(1.5, Math.min(20, this.distance * Math.exp(e.deltaY * 0.001)));
      this.draw();
    }, { passive: false });
  }

  show(a, b) { this.a = a; this.b = b; this.draw(); }

  // world (x, y, z) -> [px, py, depth] for the orbit camera
  project(p) {
    const ca = Math.cos(this.azimuth), sa = Math.sin(this.azimuth);
    const ce = Math.cos(this.elevation), se = Math.sin(this.elevation);
    const eye = [this.target[0] + this.distance * ce * sa, this.target[1] + this.distance * se, this.target[2] + this.distance * ce * ca];
    const d = [p[0] - eye[0], p[1] - eye[1], p[2] - eye[2]];
    // camera axes: forward f (eye -> target), right r, up u
    const f = [-ce * sa, -se, -ce * ca];
    const r = [ca, 0, -sa];
    const u = [r[1] * f[2] - r[2] * f[1], r[2] * f[0] - r[0] * f[2], r[0] * f[1] - r[1] * f[0]];  // r × f: up
    const z = d[0] * f[0] + d[1] * f[1] + d[2] * f[2];
    const x = d[0] * r[0] + d[1] * r[1] + d[2] * r[2];
    const y = d[0] * u[0] + d[1] * u[1] + d[2] * u[2];
    const focal = 0.9 * this.canvas.height;
    return [this.canvas.width / 2 + focal * x / Math.max(z, 0.05), this.canvas.height / 2 - focal * y / Math.max(z, 0.05), z];
  }

  draw() {
    const { ctx, canvas } = this;
    this.drawCount += 1;
    ctx.fillStyle = "#10141a";
    ctx.fillRect(0, 0, canvas.width, canvas.height);
    ctx.strokeStyle = "#2c3644";
    ctx.lineWidth = 1;
    for (let i = -4; i <= 4; i++) {
      this.line([i * 0.5, 0, -2], [i * 0.5, 0, 2]);
      this.line([-2, 0, i * 0.5], [2, 0, i * 0.5]);
    }
    const pieces = [];
    for (const [who, pose] of [["a", this.a], ["b", this.b]]) {
      if (!pose) continue;
      const stature = Math.max(1.2, (pose[0][1] - Math.min(pose[10][1], pose[13][1])) * 1.04);
      for (const [s, e, r] of SEGMENTS) {
        const p = this.project(pose[s]), q = this.project(pose[e]);
        pieces.push({ who, p, q, depth: (p[2] + q[2]) / 2, width: r * stature });
      }
    }
    pieces.sort((m, n) => n.depth - m.depth);
    const focal = 0.9 * canvas.height;
    for (const { who, p, q, depth, width } of pieces) {
      const [r, g, b] = COLOURS[who];
      const shade = Math.max(0.45, Math.min(1.0, 1.2 - depth / 12));
      ctx.strokeStyle = `rgb(${r * shade | 0}, ${g * shade | 0}, ${b * shade | 0})`;
      ctx.lineWidth = Math.max(2, 2 * focal * width / Math.max(depth, 0.1));
      ctx.lineCap = "round";
      ctx.beginPath(); ctx.moveTo(p[0], p[1]); ctx.lineTo(q[0], q[1]); ctx.stroke();
    }
  }

  line(p, q) {
    const a = this.project(p), b = this.project(q);
    if (a[2] <= 0.05 || b[2] <= 0.05) return;
    this.ctx.beginPath(); this.ctx.moveTo(a[0], a[1]); this.ctx.lineTo(b[0], b[1]); this.ctx.stroke();
  }
}
