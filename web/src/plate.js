// The upper plate's path in the x–z plane of the stages, in mm: planned from a program's
// segments (the editor, as it is typed) or integrated from the direction ψ the points carry
// (the job view: the path the plate actually took, for force segments the one the solved ψ
// gives). Drawn as SVG with one stage's stroke as a box.
//
// Conventions of docs/programs.md: the plate's velocity along direction d is
// u(d) = cos d e1 − sin d e3; stage x moves along e1, stage z along e3; strain is path length
// over the gap. So a strain dγ along ψ moves the plate by g dγ (cos ψ, −sin ψ).
import { el } from './api.js';

const RAD = Math.PI / 180;
/// The cross rheometer's numbers (docs/cross-rheometer.md): gap 1 mm, 25 mm of stroke per stage.
export const GAP_MM = 1;
export const STROKE_MM = 25;
/// Largest number of points drawn for one turn segment.
const TURN_SAMPLES = 720;

/// Moves `at` = [x, z] (mm) along a direction turning linearly from a to b (deg) over strain
/// γ, exactly (an arc; a straight line when a = b). Returns the end point.
export function arc(at, a, b, strain, gap) {
  const [x, z] = at;
  const ra = a * RAD;
  const rb = b * RAD;
  if (Math.abs(rb - ra) < 1e-12) return [x + gap * strain * Math.cos(ra), z - gap * strain * Math.sin(ra)];
  const w = (rb - ra) / strain;
  return [x + (gap * (Math.sin(rb) - Math.sin(ra))) / w, z + (gap * (Math.cos(rb) - Math.cos(ra))) / w];
}

/// The planned path of one program: [{kind, points: [[x, z], …], guess?}] per segment (and a
/// first `preshear` leg along +x when the preshear is a finite strain). A force segment's
/// direction ψ is solved by the job, so it is drawn along its force direction d and marked
/// `guess`; a flow segment has no plate and does not move it.
export function plannedPath(segments, { gap = GAP_MM, preshearStrain = 0 } = {}) {
  let at = [0, 0];
  const out = [];
  if (preshearStrain > 0) {
    const end = arc(at, 0, 0, preshearStrain, gap);
    out.push({ kind: 'preshear', points: [at, end] });
    at = end;
  }
  for (const s of segments) {
    const pts = [at];
    if (s.kind === 'turn') {
      const n = Math.min(TURN_SAMPLES, Math.max(8, Math.ceil(Math.abs(s.to_deg - s.from_deg) / 5)));
      for (let k = 1; k <= n; k++) {
        const f = k / n;
        pts.push(arc(at, s.from_deg, s.from_deg + f * (s.to_deg - s.from_deg), f * s.strain, gap));
      }
    } else if (s.kind === 'shear' || s.kind === 'force') {
      pts.push(arc(at, s.direction_deg, s.direction_deg, s.strain, gap));
    }
    out.push({ kind: s.kind, points: pts, guess: s.kind === 'force' });
    at = pts.at(-1);
  }
  return out;
}

/// The path taken, from output points [{strain, psi}] of one program in order (ψ in degrees,
/// null where there is no plate): between two points ψ is taken to change linearly with strain
/// (exact for shear and turn segments, second order for force control), by less than 180°.
export function takenPath(samples, { gap = GAP_MM } = {}) {
  let at = [0, 0];
  const pts = [at];
  for (let k = 1; k < samples.length; k++) {
    const p = samples[k - 1];
    const q = samples[k];
    const dg = q.strain - p.strain;
    if (!(dg > 0) || !Number.isFinite(p.psi) || !Number.isFinite(q.psi)) continue;
    const turn = ((((q.psi - p.psi) % 360) + 540) % 360) - 180;
    at = arc(at, p.psi, p.psi + turn, dg, gap);
    pts.push(at);
  }
  return pts;
}

/// x and z extent of a list of points: {x: [lo, hi], z: [lo, hi]}.
export function extent(points) {
  const xs = points.map((p) => p[0]);
  const zs = points.map((p) => p[1]);
  return { x: [Math.min(...xs), Math.max(...xs)], z: [Math.min(...zs), Math.max(...zs)] };
}

const r4 = (v) => Math.round(v * 1e4) / 1e4;

/// A round length of about a quarter of `span` (1, 2 or 5 × 10^k).
function roundLength(span) {
  const t = span / 4;
  const p = 10 ** Math.floor(Math.log10(t));
  return [1, 2, 5, 10].map((m) => m * p).reduce((a, b) => (Math.abs(b - t) < Math.abs(a - t) ? b : a));
}

/// SVG of paths [{label, colour, points, dashed?, thin?}] with the stroke box centred on their
/// extent (`box: false`: a close-up of the paths with a scale bar). Each path element carries
/// its points (`data-points`, mm) and end (`data-end`).
export function pathSvg(paths, { stroke = STROKE_MM, title = 'plate path', box: withBox = true } = {}) {
  const all = paths.flatMap((p) => p.points);
  const ns = 'http://www.w3.org/2000/svg';
  const make = (tag, attrs) => {
    const e = document.createElementNS(ns, tag);
    for (const [k, v] of Object.entries(attrs)) if (v !== undefined && v !== null) e.setAttribute(k, String(v));
    return e;
  };
  const e = all.length ? extent(all) : { x: [0, 0], z: [0, 0] };
  const cx = (e.x[0] + e.x[1]) / 2;
  const cz = (e.z[0] + e.z[1]) / 2;
  const box = [cx - stroke / 2, cz - stroke / 2, stroke, stroke];
  let lo = [Math.min(box[0], e.x[0]), Math.min(box[1], e.z[0])];
  let hi = [Math.max(box[0] + stroke, e.x[1]), Math.max(box[1] + stroke, e.z[1])];
  if (!withBox) {
    // A square around the paths.
    const half = Math.max(e.x[1] - e.x[0], e.z[1] - e.z[0], 1e-6) / 2;
    lo = [cx - half, cz - half];
    hi = [cx + half, cz + half];
  }
  const pad = 0.08 * Math.max(hi[0] - lo[0], hi[1] - lo[1]);
  const W = hi[0] - lo[0] + 2 * pad;
  const H = hi[1] - lo[1] + 2 * pad;
  // z up: the SVG's y is −z.
  const svg = make('svg', { viewBox: `${lo[0] - pad} ${-(hi[1] + pad)} ${W} ${H}`, class: 'plate-path', role: 'img', 'aria-label': title, preserveAspectRatio: 'xMidYMid meet' });
  const unit = W / 300;
  if (withBox) svg.append(make('rect', { x: box[0], y: -(box[1] + stroke), width: stroke, height: stroke, fill: 'none', stroke: '#888', 'stroke-width': unit, 'stroke-dasharray': `${4 * unit} ${3 * unit}`, class: 'stroke-box', 'data-box': [box[0], box[1], stroke, stroke].map(r4).join(',') }));
  svg.append(make('line', { x1: lo[0] - pad, x2: hi[0] + pad, y1: 0, y2: 0, stroke: '#ddd', 'stroke-width': unit / 2 }));
  svg.append(make('line', { y1: -(lo[1] - pad), y2: -(hi[1] + pad), x1: 0, x2: 0, stroke: '#ddd', 'stroke-width': unit / 2 }));
  if (!withBox) {
    const len = roundLength(hi[0] - lo[0]);
    const y = -(lo[1] - pad / 2);
    svg.append(make('line', { x1: lo[0], x2: lo[0] + len, y1: y, y2: y, stroke: '#333', 'stroke-width': 1.5 * unit, class: 'scale-bar', 'data-mm': len }));
    const t = make('text', { x: lo[0] + len + 4 * unit, y: y + 4 * unit, 'font-size': 12 * unit, fill: '#333' });
    t.textContent = `${len} mm`;
    svg.append(t);
  }
  for (const p of paths) {
    if (!p.points.length) continue;
    const d = p.points.map((q, k) => `${k ? 'L' : 'M'}${q[0]} ${-q[1]}`).join(' ');
    const path = make('path', {
      d, fill: 'none', stroke: p.colour, 'stroke-width': (p.thin ? 1 : 2.2) * unit,
      'stroke-dasharray': p.dashed ? `${3 * unit} ${2 * unit}` : null,
      'data-label': p.label, 'data-points': JSON.stringify(p.points.map((q) => q.map(r4))),
      'data-end': p.points.at(-1).map(r4).join(','), class: p.thin ? 'planned' : 'taken',
    });
    const t = make('title', {});
    t.textContent = p.label;
    path.append(t);
    svg.append(path);
  }
  svg.append(make('circle', { cx: 0, cy: 0, r: 2.5 * unit, fill: '#333' }));
  return svg;
}

/// Spans of each program's path against the stroke, in words: [{label, x, z, fits, text}].
export function strokeLines(paths, stroke = STROKE_MM) {
  return paths.map((p) => {
    const e = extent(p.points);
    const x = e.x[1] - e.x[0];
    const z = e.z[1] - e.z[0];
    const fits = x <= stroke * (1 + 1e-12) && z <= stroke * (1 + 1e-12);
    return {
      label: p.label, x, z, fits,
      text: `${p.label}: ${x.toFixed(2)} mm along x, ${z.toFixed(2)} mm along z — ${fits ? `fits the ${stroke} mm stroke` : `beyond the ${stroke} mm stroke by ${(Math.max(x, z) - stroke).toFixed(2)} mm`}`,
    };
  });
}

/// A figure: the SVG, a key in words and the stroke lines.
export function pathFigure(paths, { stroke = STROKE_MM, gap = GAP_MM, title, note = '' } = {}) {
  const lines = strokeLines(paths.filter((p) => !p.thin), stroke);
  return el('figure', { class: 'plate-figure' },
    el('div', { class: 'program-paths' }, pathSvg(paths, { stroke, title: `${title}, on the stages` }), pathSvg(paths, { stroke, title: `${title}, close-up`, box: false })),
    el('figcaption', { class: 'muted' },
      `${title} (left: on the stages; right: close-up with a scale bar): x along the preshear (stage x, e1) to the right, z (stage z, e3) up, in mm at a gap of ${gap} mm (strain 1 = ${gap} mm of travel); ● where the program starts; dashed box: one stage's ${stroke} mm stroke, centred on the paths. ${note}`,
      el('ul', { class: 'stroke-lines' }, ...lines.map((l) => el('li', { class: l.fits ? 'ok' : 'field-error' }, l.text)))));
}
