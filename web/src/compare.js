// Compare view, in the paper's terms:
// 1. for one φ and θ, η12/η12_SS and η32/η12_SS against γ of the experiment (a line with its
//    noise band), the DEM simulation (points with error bars) and the GW model (a line), each
//    normalised by its own η12_SS, from `GET /api/v1/compare` (which picks the sources and
//    the residuals on the reference's strains) and each source's own points (`/series`, with
//    their errors); the residuals against the reference below; CSV of what is drawn and the
//    API's comparison table;
// 1b. like Fig. 2(a), several θ at once: the sources chosen above at each checked angle,
//    colour by θ (the one θ scale), line style by source;
// 2. like Fig. 2(d–g), source A in the upper half of a polar map (θ ∈ [0°, 180°]) against
//    source B in the lower half, on one strain radius and one colour scale; angles without
//    data are hatched;
// 3. η12_min/η12_SS and η32(0⁺)/η12_SS against θ for every finished job, with error bars, one
//    colour per job, the θ axis over the measured angles.
// `#/compare?job=ID` (the job page's Compare button) preselects that job, its φ and an angle.
import { getJSON, el, fmt, jobPath, jobName } from './api.js';
import { polarMap, featurePlot, thetaColour } from './charts.js';
import { CurveChart } from './curves.js';
import { shortLabel, readFigure } from './export.js';
import { featureRows, shown, openOf } from './features.js';
import { pointsOfSeries, curvesOf, normaliser, TRANSIENT_STRAIN } from './job.js';
import { isProgramJob } from './programs.js';

const MAX_JOBS = 60;
const KINDS = ['experiment', 'dem', 'gw'];
/// One colour per source kind (Okabe–Ito black, vermillion, blue, bluish green for a fitted
/// GW model): distinct on screen and in print.
const KIND_COLOUR = { experiment: '#000000', dem: '#d55e00', gw: '#0072b2', fit: '#009e73' };
const KIND_STYLE = {
  experiment: { errStyle: 'band' },
  dem: { points: true, errStyle: 'bars' },
  gw: {},
  fit: {},
};

/// The angles of a job: its protocol's, or for a fit job the angles its summary has (the
/// target's, where the model was evaluated at the fitted parameters).
const anglesOf = (job, summary) => {
  if (job.kind === 'fit') return (summary?.summary?.angles || []).map((a) => a.theta_deg);
  const t = job.spec?.protocol?.theta_deg;
  return Array.isArray(t) ? t : t === undefined ? [] : [t];
};
/// A fit job is a GW source: the model at its fitted parameters.
const sourceKind = (job) => (job.kind === 'fit' ? 'gw' : job.kind);
/// Most angles the several-θ panel checks by default (the paper's Fig. 2(a) has three).
const PANEL_DEFAULT = 3;
/// How each source is told apart in the panel, where colour is θ's.
const PANEL_STYLE = {
  experiment: { errStyle: 'band', width: 2.6, name: 'experiment' },
  dem: { points: true, errStyle: 'bars', name: 'DEM' },
  gw: { width: 1.4, name: 'GW' },
  fit: { width: 1.4, dash: [8, 3, 2, 3], name: 'GW fit' },
};

/// The angles the panel checks first: those at least two of the chosen sources share (all of
/// a single source's), spread over at most PANEL_DEFAULT (first, middle, last).
export function panelDefault(anglesBySource) {
  const count = new Map();
  for (const list of anglesBySource) for (const t of new Set(list)) count.set(t, (count.get(t) || 0) + 1);
  const need = anglesBySource.length > 1 ? 2 : 1;
  const shared = [...count].filter(([, n]) => n >= need).map(([t]) => t).sort((a, b) => a - b);
  if (shared.length <= PANEL_DEFAULT) return shared;
  return [...new Set(Array.from({ length: PANEL_DEFAULT }, (_, k) => shared[Math.round((k * (shared.length - 1)) / (PANEL_DEFAULT - 1))]))];
}

export function compareView(root, params = new URLSearchParams()) {
  let closed = false;
  // One job (a job page's Compare button) or several (`job=A&job=B`, the jobs list's selection):
  // each preselected in its source's menu; the first sets φ and θ.
  const wantedAll = params.getAll('job');
  const wanted = wantedAll[0] ?? null;
  const phiSel = el('select', { id: 'cmp-phi' });
  const thetaSel = el('select', { id: 'cmp-theta' });
  const srcSel = Object.fromEntries(KINDS.map((k) => [k, el('select', { id: `cmp-${k}` })]));
  const logX = el('input', { type: 'checkbox', id: 'cmp-logx' });
  const fullY = el('input', { type: 'checkbox', id: 'cmp-fully' });
  const curveInfo = el('p', { class: 'muted', id: 'cmp-curve-info', 'aria-live': 'polite' });
  const csvLinks = el('p', { class: 'row', id: 'cmp-csv' });
  // What the curve charts show, for their exports' file names.
  let shownName = '';
  const cmpName = () => shownName;
  const charts = {
    eta12: new CurveChart(el('div', { class: 'chart', id: 'cmp-eta12' }), { title: 'η12', yLabel: 'η12 / η12_SS (1)', quantity: 'eta12', fileBase: () => `compare-eta12-${cmpName()}` }),
    eta32: new CurveChart(el('div', { class: 'chart', id: 'cmp-eta32' }), { title: 'η32', yLabel: 'η32 / η12_SS (1)', quantity: 'eta32', fileBase: () => `compare-eta32-${cmpName()}` }),
    res12: new CurveChart(el('div', { class: 'chart residual', id: 'cmp-res12' }), { title: 'η12 residual', yLabel: 'Δη12 / η12_SS (1)', quantity: 'eta12_residual', fileBase: () => `compare-res12-${cmpName()}` }),
    res32: new CurveChart(el('div', { class: 'chart residual', id: 'cmp-res32' }), { title: 'η32 residual', yLabel: 'Δη32 / η12_SS (1)', quantity: 'eta32_residual', fileBase: () => `compare-res32-${cmpName()}` }),
  };
  const aSel = el('select', { id: 'cmp-a' });
  const bSel = el('select', { id: 'cmp-b' });
  const qSel = el('select', { id: 'cmp-q' }, el('option', { value: 'eta12' }, 'η12 / η12_SS'), el('option', { value: 'eta32' }, 'η32 / η12_SS'));
  const map = el('div', { id: 'compare-map', class: 'polar' });
  const mapNote = el('p', { class: 'muted', id: 'compare-note' });
  const f12 = el('div', { id: 'features-min', class: 'wide-chart' });
  const f32 = el('div', { id: 'features-eta32', class: 'wide-chart' });
  const info = el('p', { class: 'muted', role: 'status', id: 'cmp-info' }, 'Loading finished jobs…');
  const panelAngles = el('fieldset', { class: 'angle-boxes', id: 'cmp-panel-angles' }, el('legend', {}, 'Angles θ'));
  const panelInfo = el('p', { class: 'muted', id: 'cmp-panel-info', 'aria-live': 'polite' });
  const panel = {
    eta12: new CurveChart(el('div', { class: 'chart', id: 'cmp-panel-eta12', role: 'img', 'aria-label': 'η12 / η12_SS against strain at several θ, one line style per source' }), { title: 'η12, several θ', yLabel: 'η12 / η12_SS (1)', quantity: 'eta12', fileBase: () => `compare-angles-eta12-phi${phiSel.value}` }),
    eta32: new CurveChart(el('div', { class: 'chart', id: 'cmp-panel-eta32', role: 'img', 'aria-label': 'η32 / η12_SS against strain at several θ, one line style per source' }), { title: 'η32, several θ', yLabel: 'η32 / η12_SS (1)', quantity: 'eta32', fileBase: () => `compare-angles-eta32-phi${phiSel.value}` }),
  };

  root.append(
    el('section', { class: 'card' }, el('h1', {}, 'Compare sources'), info,
      el('div', { class: 'filters' },
        el('label', {}, 'φ ', phiSel),
        el('label', {}, 'θ (deg) ', thetaSel),
        ...KINDS.map((k) => el('label', {}, `${k === 'dem' ? 'DEM' : k === 'gw' ? 'GW' : 'Experiment'} `, srcSel[k])),
        el('label', {}, logX, ' log γ axis'),
        el('label', {}, fullY, ' full y range')),
      el('p', { class: 'muted' }, 'Each source divided by its own η12_SS. Experiment: line with ± its noise level (band); DEM: points with ± one standard error (bars); GW model: line. Residuals: each source minus the reference (the experiment when there is one), on the reference’s strains; the band around zero is ± the reference’s own error.'),
      curveInfo,
      el('div', { class: 'grid2' }, charts.eta12.target, charts.eta32.target),
      el('div', { class: 'grid2' }, charts.res12.target, charts.res32.target),
      csvLinks),
    el('section', { class: 'card', id: 'cmp-panel' }, el('h2', {}, 'Several θ at once (as the paper’s Fig. 2(a))'),
      el('p', { class: 'muted' }, 'The sources chosen above, at every angle checked that each has: colour by θ (the one θ scale), line style by source — experiment: thick line with its noise band; DEM: points with error bars; GW: thin line; a GW fit: dash-dot. Each source and angle divided by its own η12_SS, on the reference’s strain range.'),
      panelAngles, panelInfo,
      el('div', { class: 'grid2' }, panel.eta12.target, panel.eta32.target)),
    el('section', { class: 'card' }, el('h2', {}, 'Polar map: one source per half'),
      el('div', { class: 'filters' },
        el('label', {}, 'Upper half (A) ', aSel),
        el('label', {}, 'Lower half (B) ', bSel),
        el('label', {}, 'Map ', qSel)),
      mapNote, map),
    el('section', { class: 'card' }, el('h2', {}, 'Features against θ, several φ'),
      el('p', { class: 'muted' }, 'One colour per job, marker by source; bars: ± one standard error where known.'),
      f12, f32));

  let jobs = [];
  const summaries = new Map();
  let drawn = null;

  const atPhi = () => jobs.filter((j) => j.phi === Number(phiSel.value));

  function fillAngles() {
    const same = atPhi();
    const count = new Map();
    for (const j of same) for (const t of anglesOf(j, summaries.get(j.id))) count.set(t, (count.get(t) || new Set()).add(sourceKind(j)));
    const thetas = [...count.keys()].sort((a, b) => a - b);
    const pre = jobs.find((j) => j.id === wanted);
    const prev = thetaSel.value === '' ? NaN : Number(thetaSel.value);
    thetaSel.replaceChildren(...thetas.map((t) => el('option', { value: String(t) }, `${t}° (${[...count.get(t)].join(', ')})`)));
    // Default: the angle most kinds share, among the preselected job's angles if any.
    const candidates = pre && pre.phi === Number(phiSel.value) ? anglesOf(pre, summaries.get(pre.id)) : thetas;
    const best = thetas.includes(prev) ? prev
      : candidates.reduce((b, t) => ((count.get(t)?.size || 0) > (count.get(b)?.size || 0) ? t : b), candidates[0]);
    if (best !== undefined) thetaSel.value = String(best);
  }

  function fillSources() {
    const theta = Number(thetaSel.value);
    for (const k of KINDS) {
      const list = atPhi().filter((j) => sourceKind(j) === k && anglesOf(j, summaries.get(j.id)).includes(theta));
      const prev = srcSel[k].value;
      const name = (j) => (j.kind === 'fit' ? `fit: ${jobName(j)}` : jobName(j));
      srcSel[k].replaceChildren(...(list.length ? list.map((j) => el('option', { value: j.id }, name(j))) : [el('option', { value: '' }, 'none at this φ and θ')]));
      const pick = list.find((j) => j.id === prev && wantedAll.includes(j.id)) || list.find((j) => wantedAll.includes(j.id)) || list.find((j) => j.id === prev) || list[0];
      if (pick) srcSel[k].value = pick.id;
      srcSel[k].disabled = !list.length;
    }
  }

  function fillMapSources() {
    // Polar maps are of θ sweeps.
    const same = atPhi().filter((j) => !isProgramJob(j));
    const opt = (j) => el('option', { value: j.id }, `${j.kind}: ${jobName(j)}`);
    const prevA = aSel.value;
    const prevB = bSel.value;
    aSel.replaceChildren(...same.map(opt));
    bSel.replaceChildren(...same.map(opt));
    // Default: the preselected job or an experiment on top, another kind (or job) below.
    const a = same.find((j) => j.id === prevA) || same.find((j) => j.id === wanted) || same.find((j) => j.kind === 'experiment') || same[0];
    const b = same.find((j) => j.id === prevB && j.id !== a?.id) ||
      same.find((j) => a && j.kind !== a.kind) || same.find((j) => j !== a) || a;
    if (a) aSel.value = a.id;
    if (b) bSel.value = b.id;
  }

  let curvesGeneration = 0;
  async function drawCurves() {
    const generation = ++curvesGeneration;
    const phi = Number(phiSel.value);
    const theta = Number(thetaSel.value);
    if (!Number.isFinite(theta)) {
      curveInfo.textContent = 'No finished job at this φ.';
      return;
    }
    const q = new URLSearchParams({ phi: String(phi), theta_deg: String(theta) });
    for (const k of KINDS) if (srcSel[k].value) q.set(k, srcSel[k].value);
    let view;
    try {
      view = await getJSON(`/api/v1/compare?${q}&max_points=2000`);
    } catch (e) {
      if (generation !== curvesGeneration) return;
      curveInfo.textContent = `Nothing to compare: ${e.message}`;
      for (const c of Object.values(charts)) c.set([], {});
      return;
    }
    let sources;
    try {
      sources = await sourcesAt(view, theta);
    } catch (e) {
      curveInfo.textContent = `Cannot read the sources' series: ${e.message}`;
      return;
    }
    // A newer choice of φ, θ or source has been made meanwhile: its own call draws.
    if (closed || generation !== curvesGeneration) return;
    drawSources(view, sources, theta, q);
    await drawPanel(view.sources.map((s) => s.job_id), sources[0]);
  }

  /// Every angle's curves of a job, divided by each angle's η12_SS (read once per job).
  const seriesCache = new Map();
  function allAngles(id) {
    if (!seriesCache.has(id)) {
      seriesCache.set(id, getJSON(`${jobPath(id)}/series?format=json&max_points=20000`).then((body) => {
        const by = normaliser(summaries.get(id));
        return curvesOf(pointsOfSeries(body)).map((c) => {
          const ss = by ? by(c.theta) : NaN;
          const n = (v) => (v === null || v === undefined ? null : v / ss);
          return { ...c, ss, eta12: c.eta12.map(n), eta32: c.eta32.map(n), err12: c.err12.map(n), err32: c.err32.map(n) };
        });
      }).catch((e) => { seriesCache.delete(id); throw e; }));
    }
    return seriesCache.get(id);
  }

  let panelFor = '';
  let panelChecked = null;
  /// Fig. 2(a): the chosen sources at several θ.
  async function drawPanel(ids, ref) {
    const chosen = ids.map((id) => jobs.find((j) => j.id === id)).filter(Boolean);
    const anglesBy = chosen.map((j) => anglesOf(j, summaries.get(j.id)));
    const all = [...new Set(anglesBy.flat())].sort((a, b) => a - b);
    const sig = JSON.stringify([phiSel.value, ids]);
    if (sig !== panelFor) {
      panelFor = sig;
      panelChecked = new Set(panelDefault(anglesBy));
      panelAngles.replaceChildren(el('legend', {}, 'Angles θ'), ...all.map((t) => {
        const box = el('input', { type: 'checkbox', value: String(t), id: `cmp-panel-theta-${String(t).replace(/[^\d]/g, '_')}`, checked: panelChecked.has(t) });
        box.addEventListener('change', () => {
          if (box.checked) panelChecked.add(t);
          else panelChecked.delete(t);
          drawPanel(ids, ref);
        });
        return el('label', {}, box, ` ${t}°`);
      }));
    }
    let curves;
    try {
      curves = await Promise.all(chosen.map((j) => allAngles(j.id)));
    } catch (e) {
      panelInfo.textContent = `Cannot read the sources' series: ${e.message}`;
      return;
    }
    if (closed) return;
    const thetas = [...panelChecked].sort((a, b) => a - b);
    const series = { eta12: [], eta32: [] };
    const missing = [];
    const ranges = [];
    chosen.forEach((j, k) => {
      const style = PANEL_STYLE[j.kind] || PANEL_STYLE.gw;
      const have = new Map(curves[k].map((c) => [c.theta, c]));
      const lacks = thetas.filter((t) => !have.has(t));
      if (lacks.length) missing.push(`${style.name} “${jobName(j)}” has no ${lacks.map((t) => `${t}°`).join(', ')}`);
      for (const t of thetas) {
        const c = have.get(t);
        if (!c || !Number.isFinite(c.ss)) continue;
        if (c.strain.length) ranges.push(`${style.name} θ = ${t}°: γ = ${fmt(c.strain[0], 3)} … ${fmt(c.strain.at(-1), 3)} (η12_SS = ${fmt(c.ss)} η0)`);
        for (const q of ['eta12', 'eta32']) {
          series[q].push({
            label: `${style.name} θ = ${t}°`, x: c.strain, y: c[q], err: q === 'eta12' ? c.err12 : c.err32,
            colour: thetaColour(t), theta: t, group: j.id, ss: c.ss, hollow: t < 0,
            points: style.points, errStyle: style.errStyle, width: style.width, dash: style.dash,
          });
        }
      }
    });
    const opts = { logX: logX.checked, fullRange: fullY.checked, xMax: ref?.strain.length ? ref.strain.at(-1) : undefined };
    panel.eta12.set(series.eta12, { ...opts, figureTitle: `η12 / η12_SS at several θ, φ = ${phiSel.value}` });
    panel.eta32.set(series.eta32, { ...opts, figureTitle: `η32 / η12_SS at several θ, φ = ${phiSel.value}` });
    panelInfo.textContent = `${thetas.length ? `θ = ${thetas.map((t) => `${t}°`).join(', ')}` : 'No angle checked'}; sources: ${chosen.map((j) => `${(PANEL_STYLE[j.kind] || PANEL_STYLE.gw).name} “${jobName(j)}”`).join(', ')}.`
      + `${missing.length ? ` ${missing.join('; ')}.` : ''}${ranges.length ? ` Strain ranges: ${ranges.join('; ')}.` : ''}`
      + `${Number.isFinite(opts.xMax) ? ` Drawn to γ = ${fmt(opts.xMax, 3)}, the reference’s last strain.` : ''}`;
    panelInfo.dataset.series = String(series.eta12.length);
  }

  /// Each source's own points at θ, divided by its own η12_SS.
  function sourcesAt(view, theta) {
    return Promise.all(view.sources.map(async (s) => {
      const body = await getJSON(`${jobPath(s.job_id)}/series?theta_deg=${theta}&format=json&max_points=4000`);
      const c = curvesOf(pointsOfSeries(body))[0] || { strain: [], eta12: [], eta32: [], err12: [], err32: [] };
      const job = jobs.find((j) => j.id === s.job_id);
      const jam = (job?.jammed || []).find((j) => j.theta_deg === theta);
      const n = (v) => (v === null || v === undefined ? null : v / s.eta12_ss);
      return { ...s, name: s.label || `${s.kind} ${s.job_id.slice(0, 8)}`, strain: c.strain, eta12: c.eta12.map(n), eta32: c.eta32.map(n), err12: c.err12.map(n), err32: c.err32.map(n), jam: jam?.strain };
    }));
  }

  function drawSources(view, sources, theta, q) {
    const phi = view.phi;
    // The strain axis of the reference (the experiment when there is one): the model's long
    // tail after the transient is not what is compared.
    const ref = sources[0];
    const opts = { logX: logX.checked, fullRange: fullY.checked, xMax: ref?.strain.length ? ref.strain.at(-1) : undefined };
    const line = (s, q2) => ({
      // A short name in the legend (long labels would widen the page); the full one is in
      // the caption under the charts and in the exported figure's <title>.
      label: `${s.kind}: ${shortLabel(s.name, 28)}`,
      x: s.strain,
      y: s[q2],
      err: s[q2 === 'eta12' ? 'err12' : 'err32'],
      colour: KIND_COLOUR[s.kind] || '#666',
      jamStrain: s.jam,
      theta,
      group: s.job_id,
      ss: s.eta12_ss,
      ...KIND_STYLE[s.kind],
    });
    shownName = `phi${phi}-theta${theta}`;
    charts.eta12.set(sources.map((s) => line(s, 'eta12')), opts);
    charts.eta32.set(sources.map((s) => line(s, 'eta32')), opts);
    // Residuals: columns "<kind>_minus_<reference>_eta12|eta32" on the reference's strains.
    const cols = view.columns.map((c) => c.name);
    const strain = view.rows.map((r) => r[0]);
    const residual = (suffix) => cols.map((name, i) => [name, i]).filter(([name]) => name.includes('_minus_') && name.endsWith(suffix))
      .map(([name, i]) => {
        const kind = name.split('_minus_')[0];
        // The residual's own band: ± its source's error (a simulation's standard error, an
        // experiment's noise), interpolated onto the reference's strains like the residual.
        const src = sources.find((x) => x.kind === kind);
        const err = src ? errorAt(src.strain, src[suffix === '_eta12' ? 'err12' : 'err32'], strain) : [];
        const banded = err.some((e) => Number.isFinite(e));
        return { label: `${kind} − ${view.reference}`, x: strain, y: view.rows.map((r) => r[i]), colour: KIND_COLOUR[kind] || '#666', ...(banded ? { err, errStyle: 'band' } : {}) };
      });
    // The reference's zero line carries its own uncertainty as a band (an experiment's noise
    // level, a simulation's standard error): a residual inside it is within the reference's
    // errors.
    const zero = (err) => {
      const has = ref && ref[err].some((e) => Number.isFinite(e));
      return {
        label: `${view.reference} (reference)`, colour: KIND_COLOUR[view.reference] || '#666', errStyle: 'band',
        ...(has ? { x: ref.strain, y: ref.strain.map(() => 0), err: ref[err] }
          : { x: strain.length ? [strain[0], strain.at(-1)] : [], y: strain.length ? [0, 0] : [] }),
      };
    };
    const bandNote = [
      ref && ref.err12.some((e) => Number.isFinite(e)) ? `Band on the zero line: ± the reference's own error (${view.reference}), in its η12_SS.` : '',
      sources.slice(1).some((x) => x.err12.some((e) => Number.isFinite(e))) ? 'Band on a residual: ± the error of its source at the reference’s strains; a residual whose band meets the zero line’s is within the errors.' : '',
    ].filter(Boolean);
    charts.res12.set([zero('err12'), ...residual('_eta12')], { ...opts, notes: bandNote });
    charts.res32.set([zero('err32'), ...residual('_eta32')], { ...opts, notes: bandNote });
    const rms = (view.rms_residuals || []).map((r) => `${r.column.replace('_minus_', ' − ').replace(/_eta(12|32)$/, ' η$1')}: ${fmt(r.rms, 3)}`).join('; ');
    // Each source's strain range, and which end before the others (their curves stop there).
    const ends = sources.map((s) => (s.strain.length ? s.strain.at(-1) : NaN));
    const last = Math.max(...ends.filter(Number.isFinite));
    const range = (s, k) => (s.strain.length ? `, γ = ${fmt(s.strain[0], 3)} … ${fmt(ends[k], 3)}` : '');
    const short = sources.filter((s, k) => ends[k] < last * (1 - 1e-6)).map((s) => `${s.kind} “${s.name}” ends at γ = ${fmt(s.strain.at(-1), 3)}`);
    curveInfo.textContent = `φ = ${view.phi}, θ = ${view.theta_deg}°: ${sources.map((s, k) => `${s.kind} “${s.name}” (η12_SS = ${fmt(s.eta12_ss)} η0, ${s.points} points${range(s, k)})`).join(', ')}.`
      + `${short.length ? ` ${short.join('; ')}, before the others.` : ''}${rms ? ` RMS residuals (in η12_SS): ${rms}.` : ''}${bandNote.length ? ` ${bandNote.join(' ')}` : ''}`;
    curveInfo.dataset.sources = sources.map((s) => s.kind).join(',');
    drawn = { view, sources, theta };
    const api = `/api/v1/compare?${q}&format=csv`;
    csvLinks.replaceChildren(
      el('a', { class: 'button secondary', id: 'cmp-csv-drawn', href: '#', onclick: (e) => { e.preventDefault(); downloadDrawn(); } }, 'CSV of the drawn curves'),
      el('a', { class: 'button secondary', id: 'cmp-csv-api', href: api, download: `compare-phi${phi}-theta${theta}.csv` }, 'CSV of the comparison table (API)'));
  }

  /// The drawn curves as one CSV: every source's own points with their errors, then the
  /// residuals, in units of each source's η12_SS.
  function drawnCsv() {
    if (!drawn) return '';
    const lines = ['series,job_id,strain,eta12,eta12_err,eta32,eta32_err', ',,1,eta12_ss,eta12_ss,eta12_ss,eta12_ss'];
    const v = (x) => (x === null || x === undefined || !Number.isFinite(x) ? '' : String(x));
    for (const s of drawn.sources) {
      s.strain.forEach((g, k) => lines.push([s.kind, s.job_id, v(g), v(s.eta12[k]), v(s.err12[k]), v(s.eta32[k]), v(s.err32[k])].join(',')));
    }
    const cols = drawn.view.columns.map((c) => c.name);
    for (const [name, i] of cols.map((n, i) => [n, i]).filter(([n]) => n.includes('_minus_') && n.endsWith('_eta12'))) {
      const j = cols.indexOf(name.replace(/_eta12$/, '_eta32'));
      drawn.view.rows.forEach((r) => lines.push([name.replace(/_eta12$/, ''), '', v(r[0]), v(r[i]), '', v(r[j]), ''].join(',')));
    }
    return `${lines.join('\n')}\n`;
  }

  function downloadDrawn() {
    const blob = new Blob([drawnCsv()], { type: 'text/csv' });
    const a = el('a', { href: URL.createObjectURL(blob), download: `compare-phi${phiSel.value}-theta${drawn?.theta}.csv` });
    document.body.append(a);
    a.click();
    a.remove();
    setTimeout(() => URL.revokeObjectURL(a.href), 1000);
  }

  // Only the latest map request draws: a slower, older answer (the pair before a change of A,
  // B or φ) must not overwrite the newer one.
  let mapGeneration = 0;
  async function drawMap() {
    const generation = ++mapGeneration;
    const a = jobs.find((j) => j.id === aSel.value);
    const b = jobs.find((j) => j.id === bSel.value);
    if (!a || !b) {
      map.replaceChildren(el('p', { class: 'muted' }, 'No finished job with this φ.'));
      return;
    }
    const q = qSel.value;
    // One strain axis: the range both sources cover, at most the transient (γ = 2).
    const common = Math.min(a.spec?.protocol?.strain ?? Infinity, b.spec?.protocol?.strain ?? Infinity, TRANSIENT_STRAIN);
    const limit = Number.isFinite(common) ? `&strain_max=${common}` : '';
    try {
      const [ga, gb] = await Promise.all([
        getJSON(`${jobPath(a.id)}/polar?quantity=${q}&half=upper${limit}`),
        getJSON(`${jobPath(b.id)}/polar?quantity=${q}&half=lower${limit}`),
      ]);
      if (closed || generation !== mapGeneration) return;
      mapNote.textContent = `Upper half: ${a.kind} “${jobName(a)}” (η12_SS = ${fmt(ga.eta12_ss)} η0). Lower half: ${b.kind} “${jobName(b)}” (η12_SS = ${fmt(gb.eta12_ss)} η0). φ = ${a.phi}. Radius: strain γ since the rotation; angle θ. Only measured angles and those following by symmetry (outlined) are coloured; hatched: not measured.`;
      await polarMap(map, {
        quantity: q,
        size: 440,
        title: `${q === 'eta12' ? 'η12' : 'η32'}(γ, θ) / η12_SS — A above, B below`,
        layers: [{ ...ga, source: `A: ${jobName(a)}` }, { ...gb, source: `B: ${jobName(b)}` }],
      });
      if (generation === mapGeneration) map.dataset.pair = JSON.stringify([a.id, b.id, q]);
    } catch (e) {
      if (generation !== mapGeneration) return;
      map.replaceChildren(el('p', { class: 'muted' }, `Cannot draw: ${e.message}`));
    }
  }

  async function drawFeatures() {
    const rows = [];
    for (const j of jobs) {
      const s = summaries.get(j.id);
      if (!s) continue;
      for (const r of featureRows(j.kind, s, new Map(), j.jammed || [])) {
        rows.push({
          job: j.id, source: `${jobName(j)} (φ = ${j.phi})`, kind: j.kind, phi: j.phi, theta: r.theta,
          min: shown(r.cells.eta12_min_ratio), min_err: r.cells.eta12_min_ratio.err,
          eta32: shown(r.cells.eta32_0_ratio), eta32_err: r.cells.eta32_0_ratio.err,
          ...openOf('min', r.cells.eta12_min_ratio), ...openOf('eta32', r.cells.eta32_0_ratio),
        });
      }
    }
    if (!rows.length) {
      f12.replaceChildren(el('p', { class: 'muted' }, 'No summaries yet.'));
      return;
    }
    await featurePlot(f12, rows, 'min', 'η12_min / η12_SS (1)');
    await featurePlot(f32, rows, 'eta32', 'η32(0⁺) / η12_SS (1)');
  }

  phiSel.addEventListener('change', () => { fillAngles(); fillSources(); fillMapSources(); drawCurves(); drawMap(); });
  thetaSel.addEventListener('change', () => { fillSources(); drawCurves(); });
  for (const k of KINDS) srcSel[k].addEventListener('change', drawCurves);
  for (const c of [logX, fullY]) c.addEventListener('change', drawCurves);
  aSel.addEventListener('change', drawMap);
  bSel.addEventListener('change', drawMap);
  qSel.addEventListener('change', drawMap);

  (async () => {
    try {
      const page = await getJSON(`/api/v1/jobs?status=succeeded&limit=${MAX_JOBS}`);
      jobs = page.jobs;
      for (const w of wantedAll.filter((x) => !jobs.some((j) => j.id === x)).reverse()) {
        try {
          jobs.unshift(await getJSON(jobPath(w)));
        } catch {
          /* an unknown job preselects nothing */
        }
      }
      await Promise.all(jobs.map(async (j) => {
        try {
          summaries.set(j.id, await getJSON(`${jobPath(j.id)}/summary`));
        } catch {
          /* no summary: left out of the feature plots */
        }
      }));
    } catch (e) {
      info.textContent = `Cannot list jobs: ${e.message}`;
      return;
    }
    if (closed) return;
    window.shearlabView = {
      panel: () => ({ eta12: panel.eta12.info(), eta32: panel.eta32.info(), svg: [panel.eta12.svg(), panel.eta32.svg()] }),
      // The residual charts' drawn series with their bands (label, strains, values, errors).
      residuals: () => Object.fromEntries(['res12', 'res32'].map((k) => [k, charts[k].drawn().map((x) => ({ label: x.label, x: x.x, y: x.y, err: x.err || null }))])),
      readFigure,
    };
    const phis = [...new Set(jobs.map((j) => j.phi))].sort((a, b) => a - b);
    info.textContent = jobs.length ? `${jobs.length} finished jobs at ${phis.length} volume fraction${phis.length === 1 ? '' : 's'}.` : 'No finished jobs yet: run or upload one, then compare.';
    phiSel.replaceChildren(...phis.map((p) => el('option', { value: String(p) }, String(p))));
    const pre = jobs.find((j) => j.id === wanted);
    if (pre) phiSel.value = String(pre.phi);
    fillAngles();
    fillSources();
    fillMapSources();
    await drawCurves();
    await drawMap();
    await drawFeatures();
    info.dataset.ready = 'true';
  })();

  return () => {
    closed = true;
    for (const c of [...Object.values(charts), ...Object.values(panel)]) c.destroy();
  };
}

/// A source's point errors at other strains `at`, linearly interpolated between its own
/// strains (null outside them or where it has none).
export function errorAt(strain, err, at) {
  return at.map((g) => {
    if (!strain.length || !(g >= strain[0] && g <= strain.at(-1))) return null;
    const k = strain.findIndex((x) => x >= g);
    if (strain[k] === g || k === 0) return Number.isFinite(err[k]) ? err[k] : null;
    const [e0, e1] = [err[k - 1], err[k]];
    if (!Number.isFinite(e0) || !Number.isFinite(e1)) return null;
    return e0 + ((g - strain[k - 1]) / (strain[k] - strain[k - 1])) * (e1 - e0);
  });
}
