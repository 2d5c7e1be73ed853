// The 3D view, drawn with Canvas 2D: a perspective projection of the world frame ENU (metres,
// z up) seen from an orbiting camera. Drag rotates (azimuth, elevation), the wheel zooms (the
// distance), "follow" puts a vehicle at the centre. Vehicles are drawn as a plus-frame quadrotor
// (arm i along body x, y, -x, -y; the front arm red) rotated by quat_wxyz_enu_flu.
"use strict";

const ARM_M = 0.225;          // the paper's arm length l
const FOV_RAD = 50 * Math.PI / 180;
const LABELLED_MARKS = 3;     // the newest marks of a vehicle drawn with their text
const HOLLOW_PHASES = new Set(["end", "cleared"]);   // marks drawn as an outline (a fault's end)

function sub(a, b) { return [a[0] - b[0], a[1] - b[1], a[2] - b[2]]; }
function dot(a, b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
function cross(a, b) { return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]; }
function unit(a) { const n = Math.hypot(a[0], a[1], a[2]); return [a[0] / n, a[1] / n, a[2] / n]; }

// v rotated by the unit quaternion q = (w, x, y, z): body FLU into world ENU.
function rotate(q, v) {
  const [w, x, y, z] = q;
  const t = [2 * (y * v[2] - z * v[1]), 2 * (z * v[0] - x * v[2]), 2 * (x * v[1] - y * v[0])];
  return [v[0] + w * t[0] + y * t[2] - z * t[1], v[1] + w * t[1] + z * t[0] - x * t[2],
          v[2] + w * t[2] + x * t[1] - y * t[0]];
}

class Scene {
  constructor(canvas, onChange) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.azimuth = -2.2;       // rad, from east towards north, of the camera around its target
    this.elevation = 0.45;     // rad above the ground plane
    this.distance = 7;         // m
    this.home = [0, 0, 0.5];
    this.background = "#0f172a";
    let drag = null;
    canvas.addEventListener("mousedown", e => { drag = [e.clientX, e.clientY]; });
    window.addEventListener("mouseup", () => { drag = null; });
    window.addEventListener("mousemove", e => {
      if (!drag) return;
      this.azimuth -= (e.clientX - drag[0]) * 0.01;
      this.elevation = Math.max(-1.5, Math.min(1.5, this.elevation + (e.clientY - drag[1]) * 0.01));
      drag = [e.clientX, e.clientY];
      onChange();
    });
    canvas.addEventListener("wheel", e => {
      e.preventDefault();
      this.distance = Math.max(0.5, Math.min(500, this.distance * Math.exp(e.deltaY * 0.001)));
      onChange();
    }, { passive: false });
  }

  _camera(target) {
    const ce = Math.cos(this.elevation);
    const eye = [target[0] + this.distance * ce * Math.cos(this.azimuth),
                 target[1] + this.distance * ce * Math.sin(this.azimuth),
                 target[2] + this.distance * Math.sin(this.elevation)];
    const forward = unit(sub(target, eye));
    const right = unit(cross(forward, [0, 0, 1]));
    const up = cross(right, forward);
    const focal = 0.5 * this.canvas.height / Math.tan(FOV_RAD / 2);
    this.cam = { eye, forward, right, up, focal };
  }

  // [x, y] in canvas pixels of a world point (m, ENU), or null behind the camera.
  project(p) {
    const c = this.cam, d = sub(p, c.eye), z = dot(d, c.forward);
    if (z < 0.05) return null;
    return [this.canvas.width / 2 + c.focal * dot(d, c.right) / z,
            this.canvas.height / 2 - c.focal * dot(d, c.up) / z];
  }

  _line(points, color, width, dash) {
    const ctx = this.ctx;
    ctx.strokeStyle = color; ctx.lineWidth = width; ctx.setLineDash(dash || []);
    ctx.beginPath();
    let open = false;
    for (const p of points) {
      const s = this.project(p);
      if (!s) { open = false; continue; }
      if (open) ctx.lineTo(s[0], s[1]); else ctx.moveTo(s[0], s[1]);
      open = true;
    }
    ctx.stroke();
    ctx.setLineDash([]);
  }

  _label(p, text, color) {
    const s = this.project(p);
    if (!s) return;
    this.ctx.fillStyle = color; this.ctx.font = "bold 13px system-ui, sans-serif";
    this.ctx.fillText(text, s[0] + 4, s[1] - 4);
  }

  _ground(target) {
    const step = Math.pow(10, Math.floor(Math.log10(this.distance / 1.5)));
    const n = 12, cx = Math.round(target[0] / step) * step, cy = Math.round(target[1] / step) * step;
    for (let i = -n; i <= n; i++) {
      const xs = [], ys = [];
      for (let j = -n; j <= n; j++) {
        xs.push([cx + i * step, cy + j * step, 0]);
        ys.push([cx + j * step, cy + i * step, 0]);
      }
      this._line(xs, "#334155", 1); this._line(ys, "#334155", 1);
    }
    const axis = Math.max(1, step * 2);
    for (const [v, color, name] of [[[axis, 0, 0], "#ef4444", "E (x)"], [[0, axis, 0], "#22c55e", "N (y)"],
                                    [[0, 0, axis], "#3b82f6", "U (z)"]]) {
      this._line([[0, 0, 0], v], color, 2.5);
      this._label(v, name, color);
    }
    this.gridStep = step;
  }

  _vehicle(id, v) {
    const s = v.latest.state, p = s.pos_enu_m, q = s.quat_wxyz_enu_flu;
    const arm = Math.max(ARM_M, 0.03 * this.distance);
    this._line([p, [p[0], p[1], 0]], v.color + "88", 1, [3, 3]);            // drop line to the ground
    const arms = [[1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]].map(a => rotate(q, a.map(c => c * arm)));
    arms.forEach((a, i) => {
      const tip = [p[0] + a[0], p[1] + a[1], p[2] + a[2]];
      this._line([p, tip], i === 0 ? "#f87171" : v.color, 3);
      const ring = [];
      for (let k = 0; k <= 16; k++) {
        const t = k / 16 * 2 * Math.PI;
        const r = rotate(q, [0.35 * arm * Math.cos(t), 0.35 * arm * Math.sin(t), 0]);
        ring.push([tip[0] + r[0], tip[1] + r[1], tip[2] + r[2]]);
      }
      this._line(ring, v.stale ? "#64748b" : "#e2e8f0", 1.5);
    });
    const upTip = rotate(q, [0, 0, 0.6 * arm]);
    this._line([p, [p[0] + upTip[0], p[1] + upTip[1], p[2] + upTip[2]]], "#3b82f6", 2);
    this._label(p, id + (v.stale ? " (stale)" : ""), v.color);
  }

  // Where a mark is on the flight: the first trail point at or after its time (the latest state
  // if the trail has none yet and the vehicle is past it), fixed once found; null until then.
  _markPosition(v, m) {
    if (m.pos) return m.pos;
    const h = v.history.state.find(p => p.t >= m.t - 1e-9);
    const s = v.latest.state;
    if (h) m.pos = h.pos; else if (s && s.t_s >= m.t - 1e-9) m.pos = s.pos_enu_m;
    return m.pos || null;
  }

  // A mark: a diamond of its colour, ringed in white, with its text on line `row` below it (the
  // newest few only: row null for the others). A fault's end or clearing is a hollow diamond, its
  // outline only, so that the start it closes stays seen where the two fall on the same spot (a
  // fault cleared before the vehicle moved away).
  _mark(p, m, row) {
    const s = this.project(p);
    if (!s) return;
    const ctx = this.ctx, r = 7;
    ctx.beginPath();
    ctx.moveTo(s[0], s[1] - r); ctx.lineTo(s[0] + r, s[1]); ctx.lineTo(s[0], s[1] + r); ctx.lineTo(s[0] - r, s[1]);
    ctx.closePath();
    if (HOLLOW_PHASES.has(m.phase)) {
      ctx.strokeStyle = m.color; ctx.lineWidth = 2.5; ctx.stroke();
    } else {
      ctx.fillStyle = m.color; ctx.strokeStyle = "#fff"; ctx.lineWidth = 1.5; ctx.fill(); ctx.stroke();
    }
    if (row !== null) {
      ctx.fillStyle = m.color; ctx.font = "12px system-ui, sans-serif";
      ctx.fillText(m.text, s[0] + r + 3, s[1] + 4 + 14 * row);
    }
  }

  // vehicles: id -> {latest, history: {state: points}, marks, reference, color, stale}; follow: an id or "".
  draw(vehicles, follow) {
    const ctx = this.ctx, followed = vehicles.get(follow);
    const target = followed && followed.latest.state ? followed.latest.state.pos_enu_m : this.home;
    this._camera(target);
    ctx.fillStyle = this.background;
    ctx.fillRect(0, 0, this.canvas.width, this.canvas.height);
    this._ground(target);
    for (const v of vehicles.values()) {
      if (v.reference) this._line(v.reference.points_enu_m, "#cbd5e1", 1.5, [6, 5]);
      if (v.history.state.length > 1) this._line(v.history.state.map(h => h.pos), v.color, 2);
    }
    for (const [id, v] of vehicles) if (v.latest.state) this._vehicle(id, v);
    for (const v of vehicles.values()) {
      const first = v.marks.length - LABELLED_MARKS;
      v.marks.forEach((m, i) => {
        const p = this._markPosition(v, m);
        if (p) this._mark(p, m, i >= first ? i - Math.max(0, first) : null);
      });
    }
  }
}
