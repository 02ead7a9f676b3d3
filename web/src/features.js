// Per-angle features of a summary with their uncertainty, in words where a number would
// mislead. Summaries differ by source and by version, so every field is optional:
// - an error is read from the angle (`<feature>_err`, or `errors`/`err`/`stderr` objects, or a
//   feature given as {value, err}), else from `accuracy.angles` (experiments), else — for
//   sources with per-point errors (DEM replicas, experiments) — from the point error at the
//   feature's strain divided by η12_SS (said so: "from the point errors");
// - a feature is unresolved when the summary says so (`unresolved`: true, a list of names, or
//   an object of reasons; `<feature>_unresolved`), when the minimum is at the boundary of the
//   data (η12 monotone: no minimum), or, for noisy sources, when its error is larger than its
//   distance from the value symmetry gives without any effect (η12_min/η12_SS = 1,
//   η32(0⁺)/η12_SS = 0).
import { fmt } from './api.js';

export const FEATURES = [
  { key: 'eta12_min_ratio', title: 'η12_min / η12_SS', symmetric: 1, at: 'gamma_min' },
  { key: 'gamma_min', title: 'γ_min' },
  { key: 'eta32_0_ratio', title: 'η32(0⁺) / η12_SS', symmetric: 0, at: 'first' },
  { key: 'eta12_0_ratio', title: 'η12(0⁺) / η12_SS', at: 'first' },
];

export const NO_MINIMUM = 'no minimum: η12 is monotone over the data (the smallest value is at its boundary)';

const num = (v) => typeof v === 'number' && Number.isFinite(v);

function valueOf(angle, key) {
  const v = angle?.[key];
  if (v && typeof v === 'object') return num(v.value) ? v.value : null;
  return num(v) ? v : null;
}

function errorOf(angle, acc, key) {
  const v = angle?.[key];
  const candidates = [
    v && typeof v === 'object' ? (v.err ?? v.stderr ?? v.error) : undefined,
    angle?.[`${key}_err`], angle?.[`${key}_stderr`],
    angle?.errors?.[key], angle?.err?.[key], angle?.stderr?.[key],
    acc?.[`${key}_err`], acc?.errors?.[key],
  ];
  return candidates.find(num) ?? null;
}

function flaggedOf(angle, key) {
  const u = angle?.unresolved;
  if (u === true) return 'the summary marks this angle unresolved';
  if (Array.isArray(u) && u.includes(key)) return 'the summary marks it unresolved';
  if (u && typeof u === 'object' && !Array.isArray(u) && u[key]) return typeof u[key] === 'string' ? u[key] : 'the summary marks it unresolved';
  const f = angle?.[`${key}_unresolved`];
  if (f) return typeof f === 'string' ? f : 'the summary marks it unresolved';
  const v = angle?.[key];
  if (v && typeof v === 'object' && (v.unresolved || v.resolved === false)) return typeof v.unresolved === 'string' ? v.unresolved : 'the summary marks it unresolved';
  return null;
}

/// The point error of angle θ nearest strain `at` (curves: Map θ → {strain, err12, err32}).
function pointError(curve, at, key) {
  if (!curve || !curve.strain.length) return null;
  const errs = key === 'eta32_0_ratio' ? curve.err32 : curve.err12;
  let k = 0;
  if (at === 'first') k = 0;
  else {
    let best = Infinity;
    curve.strain.forEach((s, i) => {
      const d = Math.abs(s - at);
      if (d < best) {
        best = d;
        k = i;
      }
    });
  }
  return num(errs[k]) ? Math.abs(errs[k]) : null;
}

/// Rows of the summary table: [{theta, points, jam, cells: {key: {value, err, errFrom, unresolved}}}].
/// `kind`: the job's kind (a model has no noise); `curves`: Map θ → {strain, err12, err32} (η0).
export function featureRows(kind, body, curves = new Map(), jammed = []) {
  const sm = body?.summary || {};
  const accAngles = Array.isArray(body?.accuracy?.angles) ? body.accuracy.angles : [];
  const noisy = kind !== 'gw';
  return (sm.angles || []).map((a) => {
    const acc = accAngles.find((x) => x.theta_deg === a.theta_deg);
    const ss = num(acc?.eta12_ss) ? acc.eta12_ss : sm.eta12_ss;
    const cells = {};
    for (const f of FEATURES) {
      const value = valueOf(a, f.key);
      let err = errorOf(a, acc, f.key);
      let errFrom = err === null ? null : 'summary';
      if (err === null && noisy && f.at && num(ss) && ss !== 0) {
        const at = f.at === 'first' ? 'first' : valueOf(a, 'gamma_min');
        const e = at === null ? null : pointError(curves.get(a.theta_deg), at, f.key);
        if (e !== null) {
          err = e / Math.abs(ss);
          errFrom = 'points';
        }
      }
      let unresolved = flaggedOf(a, f.key);
      if (!unresolved && a.min_at_boundary && (f.key === 'eta12_min_ratio' || f.key === 'gamma_min')) {
        unresolved = NO_MINIMUM;
      }
      if (!unresolved && noisy && num(value) && num(err) && f.symmetric !== undefined && Math.abs(value - f.symmetric) <= err) {
        unresolved = `within its error of ${f.symmetric}, the value without any effect`;
      }
      // The model's η32 after a turn by 0° or 180° is zero by the mirror symmetry e3 → −e3;
      // what is left (4e-47) is rounding, printed as the 0 it is.
      const bySymmetry = kind === 'gw' && f.key === 'eta32_0_ratio' && Math.abs(a.theta_deg) % 180 === 0 && num(value) && Math.abs(value) < 1e-12;
      cells[f.key] = { value: bySymmetry ? 0 : value, err, errFrom, unresolved, bySymmetry };
    }
    const jam = jammed.find((j) => j.theta_deg === a.theta_deg) || null;
    return { theta: a.theta_deg, points: a.points, jam, cells };
  }).sort((a, b) => a.theta - b.theta);
}

/// The summary table as CSV rows: per angle each feature's value, its error and, where it
/// is not a plain number, why (not resolved, no minimum); a units row under the header.
export function summaryRows(rows) {
  const head = ['theta_deg', ...FEATURES.flatMap((f) => [f.key, `${f.key}_err`, `${f.key}_note`]), 'points', 'jammed_at_strain'];
  const units = ['deg', ...FEATURES.flatMap(() => ['1', '1', '']), '1', '1'];
  return [head, units, ...rows.map((r) => [
    r.theta,
    ...FEATURES.flatMap((f) => {
      const c = r.cells[f.key];
      return [c.value, c.err, c.unresolved === NO_MINIMUM ? 'no minimum (monotone)' : c.unresolved ? `not resolved: ${c.unresolved}` : c.errFrom === 'points' ? 'error from the point errors' : ''];
    }),
    r.points, r.jam?.strain,
  ])];
}

/// A cell's text: "0.774 ± 0.012", "0.774" (a model), or "not resolved (…)".
export function cellText(cell, kind) {
  if (cell?.unresolved === NO_MINIMUM) return 'no minimum (monotone)';
  if (!cell || cell.value === null) return cell?.unresolved ? `not resolved — ${cell.unresolved}` : '—';
  if (cell.bySymmetry) return '0 (by symmetry)';
  const v = fmt(cell.value);
  const pm = num(cell.err) ? `${v} ± ${fmt(cell.err, 2)}` : v;
  if (cell.unresolved) return `not resolved (${pm}): ${cell.unresolved}`;
  if (num(cell.err)) return pm;
  return kind === 'gw' ? v : `${v} (no error given)`;
}

/// The value to plot: none for a feature that is not resolved or has no minimum (said in
/// words in the table, not drawn as a number).
export const shown = (cell) => (cell && !cell.unresolved ? cell.value : null);

/// A feature that is not a plain number (not resolved, no minimum) as an open marker: its
/// raw value and why (featurePlot).
export function openOf(field, cell) {
  if (!cell?.unresolved || !Number.isFinite(cell.value)) return {};
  return { [`${field}_open`]: cell.value, [`${field}_why`]: cell.unresolved === NO_MINIMUM ? 'no minimum (monotone)' : `not resolved: ${cell.unresolved}` };
}
