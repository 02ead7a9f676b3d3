// The job view of a flow-program job (any kind whose points carry the program columns,
// docs/programs.md): η12, η32 and ψ (the direction of the plate's velocity) against the
// program's strain, one trace per program, with the segment boundaries marked; the path the
// plate took in the x–z plane, integrated from the ψ of the points (for force segments the
// solved one), beside the planned path and the stage's stroke; the per-segment features.
import { el, fmt } from './api.js';
import { OKABE_ITO } from './charts.js';
import { CurveChart } from './curves.js';
import { shortLabel } from './export.js';
import { plannedPath, takenPath, pathFigure, GAP_MM, STROKE_MM } from './plate.js';

/// A job is a program job when its protocol has programs.
export const isProgramJob = (job) => Array.isArray(job?.spec?.protocol?.programs);

/// The kind and body of a spec segment ({shear: {…}} → {kind: 'shear', …}).
export function segmentOf(s) {
  const [kind, body] = Object.entries(s)[0];
  return { kind, ...body };
}

/// Strains (from the program's start) where each segment after the first begins.
export function boundaries(program) {
  const out = [];
  let at = 0;
  for (const s of program.segments.slice(0, -1)) {
    at += segmentOf(s).strain;
    out.push(at);
  }
  return out;
}

/// Points [seq, θ, strain, η12, η32, e12, e32, program, segment, segment_strain, ψ] → per
/// program {program, strain, segment, eta12, eta32, err12, err32, psi}, in seq order.
export function programCurves(points) {
  const by = new Map();
  for (const p of points) {
    if (p[7] === null || p[7] === undefined) continue;
    let c = by.get(p[7]);
    if (!c) by.set(p[7], (c = { program: p[7], strain: [], segment: [], segmentStrain: [], eta12: [], eta32: [], err12: [], err32: [], psi: [] }));
    c.strain.push(p[2]);
    c.segment.push(p[8]);
    c.segmentStrain.push(p[9]);
    c.eta12.push(p[3]);
    c.eta32.push(p[4]);
    c.err12.push(p[5] ?? null);
    c.err32.push(p[6] ?? null);
    c.psi.push(p[10]);
  }
  return [...by.values()].sort((a, b) => a.program - b.program);
}

/// A segment's 0⁺ shares its strain with the previous segment's last point; it is drawn 10⁻⁹
/// (relative) after it so that the jump at the boundary is a vertical step on a shared x axis.
function drawnStrains(c) {
  return c.strain.map((x, k) => (k > 0 && c.segment[k] !== c.segment[k - 1] && x === c.strain[k - 1] ? x + 1e-9 * Math.max(1, Math.abs(x)) : x));
}

export class ProgramView {
  constructor(job, fileBase) {
    this.job = job;
    this.programs = job.spec.protocol.programs;
    this.norm = el('select', { id: 'prog-norm', 'aria-label': 'normalisation' },
      el('option', { value: 'ss', selected: true }, 'η / η12_SS'), el('option', { value: 'eta0' }, 'η / η0'));
    this.fullY = el('input', { type: 'checkbox', id: 'prog-fully' });
    const chart = (id, label) => el('div', { class: 'chart', id, role: 'img', 'aria-label': label });
    this.c12 = chart('chart-prog-eta12', 'η12 against the program’s strain, one line per program');
    this.c32 = chart('chart-prog-eta32', 'η32 against the program’s strain, one line per program');
    this.cpsi = chart('chart-prog-psi', 'ψ, the direction of the plate’s velocity, against the program’s strain');
    const xLabel = 'strain γ since the program’s start (1)';
    this.charts = [
      new CurveChart(this.c12, { title: 'η12', yLabel: 'η12 / η0', xLabel, quantity: 'eta12', fileBase: fileBase('program-eta12') }),
      new CurveChart(this.c32, { title: 'η32', yLabel: 'η32 / η0', xLabel, quantity: 'eta32', fileBase: fileBase('program-eta32') }),
      new CurveChart(this.cpsi, { title: 'ψ', yLabel: 'ψ (deg)', xLabel, quantity: 'direction_deg', fileBase: fileBase('program-psi') }),
    ];
    this.note = el('p', { class: 'muted', id: 'prog-note' });
    this.paths = el('div', { id: 'program-taken-path' });
    this.table = el('div', { id: 'program-summary' }, el('p', { class: 'muted' }, 'The features per segment appear when the job has finished.'));
    for (const c of [this.norm, this.fullY]) c.addEventListener('change', () => this.draw());
    this.points = [];
    this.summary = null;
    const inst = job.spec.instrument || {};
    this.gap = Number.isFinite(inst.gap_m) ? inst.gap_m * 1e3 : GAP_MM;
    this.stroke = Number.isFinite(inst.stroke_m) ? inst.stroke_m * 1e3 : STROKE_MM;
    const pre = job.spec.protocol.preshear?.strain;
    this.preshear = Number.isFinite(pre) ? pre : 0;
  }

  /// The cards of the view, in page order.
  sections() {
    return [
      el('section', { class: 'card', id: 'program-curves' }, el('h2', {}, 'η12, η32 and ψ against the program’s strain'),
        el('div', { class: 'filters' }, el('label', {}, 'y ', this.norm), el('label', {}, this.fullY, ' full y range')),
        this.note, el('div', { class: 'grid2' }, this.c12, this.c32), this.cpsi),
      el('section', { class: 'card' }, el('h2', {}, 'The plate’s path'), this.paths),
      el('section', { class: 'card' }, el('h2', {}, 'Features per segment'), this.table),
    ];
  }

  label(k) {
    return `P${k + 1}: ${this.programs[k]?.label || `program ${k + 1}`}`;
  }

  /// η12_SS: η12 before the first segment of any program (the preshear's steady value).
  ss() {
    const v = this.summary?.summary?.programs?.[0]?.segments?.[0]?.eta12_before;
    return Number.isFinite(v) && v !== 0 ? v : null;
  }

  set(points, summary = this.summary) {
    this.points = points;
    this.summary = summary;
    this.draw();
  }

  draw() {
    const curves = programCurves(this.points);
    const ss = this.norm.value === 'ss' ? this.ss() : null;
    const unit = ss ? 'η12_SS (1)' : 'η0';
    const colour = (k) => OKABE_ITO[k % OKABE_ITO.length];
    const marks = this.programs.flatMap((p, k) => boundaries(p).map((x, j) => ({ x, colour: colour(k), label: `${this.label(k)}: segment ${j + 1} → ${j + 2}` })));
    // Where a program jammed (job.jammed names the program): its label says so, and its
    // last stretch before the jam sets no y range (as for a θ job's jam).
    const jams = new Map((this.job.jammed || []).filter((j) => Number.isInteger(j.program)).map((j) => [j.program, j]));
    const series = (q) => curves.map((c) => {
      const y = c[q];
      const scale = q === 'psi' || !ss ? 1 : ss;
      const err = q === 'eta12' ? c.err12 : q === 'eta32' ? c.err32 : [];
      return {
        label: `${shortLabel(this.label(c.program))}${jams.has(c.program) ? ` (jammed at γ = ${fmt(jams.get(c.program).strain, 3)})` : ''}`,
        jamStrain: jams.get(c.program)?.strain, x: drawnStrains(c), y: y.map((v) => (v === null ? null : v / scale)),
        err: err.map((v) => (v === null || v === undefined ? null : v / Math.abs(scale))), colour: colour(c.program),
        group: `program-${c.program}`, ss, points: this.job.kind === 'dem', errStyle: this.job.kind === 'experiment' ? 'band' : 'bars',
      };
    });
    const opts = { fullRange: this.fullY.checked, marks, notes: ['Dotted vertical lines: segment boundaries, in each program’s colour.'] };
    const name = this.job.label || this.job.id;
    this.charts[0].set(series('eta12'), { ...opts, yLabel: `η12 / ${unit}`, figureTitle: `η12 against the program’s strain — ${name}` });
    this.charts[1].set(series('eta32'), { ...opts, yLabel: `η32 / ${unit}`, figureTitle: `η32 against the program’s strain — ${name}` });
    this.charts[2].set(series('psi'), { ...opts, fullRange: true, yLabel: 'ψ, direction of the plate’s velocity (deg)', figureTitle: `ψ against the program’s strain — ${name}` });
    this.note.textContent = [
      this.norm.value === 'ss' && !ss ? 'Shown in η/η0 until the job has its summary (η12_SS).' : '',
      ss ? `η12_SS = ${fmt(ss, 6)} η0 (the preshear state every program starts from).` : '',
      'Dotted vertical lines mark where a segment ends and the next begins; a segment’s 0⁺ is drawn just after its boundary, so a jump is a vertical step.',
      'ψ is the direction of the plate’s velocity (0° along the preshear): the segment’s d for shear, the turning direction for a turn, the solved direction for force control.',
    ].filter(Boolean).join(' ');
    this.drawPaths(curves);
  }

  drawPaths(curves) {
    const taken = curves.map((c) => ({
      label: this.label(c.program), colour: OKABE_ITO[c.program % OKABE_ITO.length], program: c.program,
      points: this.withPreshear(takenPath(c.strain.map((s, k) => ({ strain: s, psi: c.psi[k] })), { gap: this.gap })),
    }));
    const planned = this.programs.map((p, k) => {
      const legs = plannedPath(p.segments.map(segmentOf), { gap: this.gap, preshearStrain: this.preshear });
      return { label: `${this.label(k)}, as planned`, colour: OKABE_ITO[k % OKABE_ITO.length], points: legs.flatMap((l, i) => (i ? l.points.slice(1) : l.points)), dashed: true, thin: true };
    });
    const force = this.programs.some((p) => p.segments.some((s) => segmentOf(s).kind === 'force'));
    this.paths.replaceChildren(pathFigure([...planned, ...taken], {
      stroke: this.stroke, gap: this.gap, title: 'The plate’s path as taken',
      note: `Solid: integrated from the direction ψ of the output points (between two points ψ is taken to change linearly with strain)${force ? ', so a force segment follows its solved ψ' : ''}; thin dashed: as planned from the segments${force ? ' (a force segment along its force direction d)' : ''}.${this.preshear > 0 ? ' The first leg along +x is the preshear.' : ''}`,
    }));
    this.takenPaths = taken;
  }

  /// Shifts a path to start where the preshear leaves the plate.
  withPreshear(points) {
    const dx = this.preshear * this.gap;
    return [[0, 0], ...points.map(([x, z]) => [x + dx, z])].slice(dx > 0 ? 0 : 1);
  }

  renderSummary(body) {
    const progs = body?.summary?.programs || [];
    if (!progs.length) {
      this.table.replaceChildren(el('p', { class: 'muted' }, 'No features: the summary has no programs.'));
      return;
    }
    const n = (v, d = 4) => (Number.isFinite(v) ? fmt(v, d) : '—');
    const cols = ['program', 'segment', 'kind', 'η12 before / η0', 'η12_min / η12 before', 'γ_min', 'η12(0⁺) / η12 before', 'η32(0⁺) / η12 before', 'ψ − d at 0⁺ (deg)', 'largest ψ − d (deg)', 'sideways drift (gap)'];
    this.table.replaceChildren(el('div', { class: 'table-wrap', tabindex: '0', role: 'region', 'aria-label': 'features per segment' },
      el('table', { id: 'program-summary-table' },
        el('thead', {}, el('tr', {}, ...cols.map((c) => el('th', { scope: 'col' }, c)))),
        el('tbody', {}, ...progs.flatMap((p) => p.segments.map((s) => el('tr', { 'data-program': p.program, 'data-segment': s.segment },
          el('td', {}, this.label(p.program)), el('td', { class: 'num' }, s.segment + 1), el('td', {}, s.kind),
          el('td', { class: 'num' }, n(s.eta12_before)), el('td', { class: 'num' }, n(s.eta12_min_ratio)), el('td', { class: 'num' }, n(s.gamma_min, 3)),
          el('td', { class: 'num' }, n(s.eta12_0_ratio)), el('td', { class: 'num' }, n(s.eta32_0_ratio)),
          el('td', { class: 'num' }, n(s.force?.deviation_0_deg)), el('td', { class: 'num' }, n(s.force?.max_deviation_deg)),
          el('td', { class: 'num', 'data-feature': 'sideways_drift' }, n(s.force?.sideways_drift)))))))),
    el('p', { class: 'muted' }, 'Per segment, over η12 just before it (for the first segment η12_SS of the preshear). Force segments: ψ − d, and the sideways drift ∫ sin(ψ − d) dγ, the plate’s displacement perpendicular to the force in units of the gap.'));
  }

  /// What is drawn, for tests and the curious.
  info() {
    return { charts: this.charts.map((c) => c.info()), paths: this.takenPaths };
  }

  destroy() {
    for (const c of this.charts) c.destroy();
  }
}
