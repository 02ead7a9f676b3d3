// Job view: status in words (what a DEM job is doing during its preshear, which angles
// jammed), live η12 and η32 against strain per θ (WebSocket, resumed by sequence number after
// a reconnect or reload) in the paper's terms — η/η12_SS by default or η/η0, linear or log γ,
// a y range that ignores a jamming spike — with error bars where the points have errors and
// other jobs overlaid; the summary table with ± on every feature (in words when unresolved);
// the features and the sine harmonics of η32 against θ and strain; polar maps out to γ = 2 by
// default (angles without data hatched); downloads (CSV, JSON, SVG).
//
// A job still queued or running, or a finished one of at most LIVE_MAX points, is drawn from
// the WebSocket (replay, then live). A larger finished job is drawn from the series endpoint
// downsampled to DISPLAY_POINTS (the downloads are always full resolution).
//
// A flow-program job (protocol.programs) gets the program view instead of the θ curves,
// features, harmonics and polar maps (programs.js).
import { getJSON, request, el, fmt, jobPath, TERMINAL, thetaText, duration, jobName, onJobEvent, preshearText, statusOf, resubmittedLabels } from './api.js';
import { LiveSeries, forgetCache } from './live.js';
import { polarMap, linePlot, featurePlot, thetaColour } from './charts.js';
import { CurveChart } from './curves.js';
import { FEATURES, featureRows, cellText, shown, summaryRows, openOf } from './features.js';
import { fitAction, renderFitResults } from './fit.js';
import { csvText, save, fileName, readFigure } from './export.js';
import { anglePicker, curveKey, keyText, keysOf } from './angles.js';
import { experimentCard } from './experiment.js';
import { ProgramView, isProgramJob } from './programs.js';

const DISPLAY_POINTS = 8000;
const LIVE_MAX = 200000;
/// Largest number of points a curve draws (every k-th beyond it).
const DRAW_PER_CURVE = 4000;
/// Default outer radius of the polar maps: the transient after a rotation is over by γ ≈ 2.
export const TRANSIENT_STRAIN = 2;
/// Line styles of overlaid jobs (this job is solid, its θ < 0 dashed as NEGATIVE_DASH).
const DASHES = [[2, 3], [10, 3, 2, 3], [14, 4]];
const DASH_NAMES = ['dotted', 'dash-dot', 'long-dashed'];
/// The first usable strain after the turn (docs/conventions.md#strain): a simulation's
/// contacts relax over γ ≈ 0.02; an experiment's instrument default (`first_usable_strain`).
const DEM_FIRST_USABLE = 0.02;
const EXPERIMENT_FIRST_USABLE = 0.01;
/// θ < 0 in this job; in an overlay, θ < 0 keeps the overlay's pattern with a thinner line.
const NEGATIVE_DASH = [6, 4];

/// Points [seq, θ, strain, η12, η32, err12, err32] → per θ {theta, strain, eta12, eta32, err12, err32}.
export function curvesOf(points) {
  const by = new Map();
  for (const p of points) {
    let c = by.get(p[1]);
    if (!c) by.set(p[1], (c = { theta: p[1], strain: [], eta12: [], eta32: [], err12: [], err32: [] }));
    c.strain.push(p[2]);
    c.eta12.push(p[3]);
    c.eta32.push(p[4]);
    c.err12.push(p[5] ?? null);
    c.err32.push(p[6] ?? null);
  }
  const list = [...by.values()].sort((a, b) => a.theta - b.theta);
  for (const c of list) {
    const n = c.strain.length;
    if (n > DRAW_PER_CURVE) {
      const k = Math.ceil(n / DRAW_PER_CURVE);
      const keep = (_, i) => i % k === 0 || i === n - 1;
      for (const f of ['strain', 'eta12', 'eta32', 'err12', 'err32']) c[f] = c[f].filter(keep);
    }
  }
  return list;
}

/// A series JSON body (`/series?format=json`) as points [seq, θ, strain, η12, η32, e12, e32,
/// program, segment, segment_strain, ψ] (a program job's θ is its ψ, as on the WebSocket).
export function pointsOfSeries(body) {
  const cols = body.columns.map((c) => c.name);
  const theta = cols.includes('theta_deg') ? 'theta_deg' : 'direction_deg';
  const at = [theta, 'strain', 'eta12', 'eta32', 'eta12_err', 'eta32_err', 'program', 'segment', 'segment_strain', 'direction_deg'].map((n) => cols.indexOf(n));
  return body.rows.map((r, k) => [k, ...at.map((i) => (i < 0 ? null : r[i]))]);
}

/// Centred moving average over `n` points (fewer at the ends, always symmetric about the
/// point): a display-only smoothing of noisy data; null values are kept null and skipped.
export function smooth(y, n) {
  if (!(n > 1)) return y;
  const h = Math.floor(n / 2);
  return y.map((v, k) => {
    if (v === null) return null;
    const w = Math.min(h, k, y.length - 1 - k);
    let sum = 0;
    let m = 0;
    for (let i = k - w; i <= k + w; i++) if (y[i] !== null) { sum += y[i]; m += 1; }
    return sum / m;
  });
}

/// The η12_SS of each angle: an experiment's angles have their own preshear.
export function normaliser(body) {
  const ss = body?.summary?.eta12_ss;
  const per = new Map((body?.accuracy?.angles || []).filter((a) => Number.isFinite(a.eta12_ss)).map((a) => [a.theta_deg, a.eta12_ss]));
  if (!Number.isFinite(ss) && !per.size) return null;
  return (theta) => per.get(theta) ?? ss;
}

/// What a running job is doing, in words.
function phaseText(job) {
  const p = job.spec?.protocol || {};
  if (job.status === 'queued') return 'Queued: waiting for a free worker.';
  if (job.status === 'awaiting_data') return 'Awaiting data: upload the measured files of its angles.';
  if (job.status === 'cancel_requested') return 'Cancelling: it stops after the current batch of outputs (its points stay).';
  if (job.status !== 'running') return '';
  if (job.kind === 'dem') {
    const pre = Number.isFinite(p.preshear?.strain) ? p.preshear.strain : 0;
    const angles = Array.isArray(p.theta_deg) ? p.theta_deg.length : 1;
    const share = pre / (pre + (p.strain || 0) * angles || 1);
    if (pre > 0 && ((job.points || 0) === 0 || (job.progress || 0) < share)) {
      const done = Math.min(1, (job.progress || 0) / (share || 1));
      return `Preshearing: the particles are sheared from rest to build the steady state before the rotation (about γ = ${fmt(done * pre, 2)} of ${fmt(pre)}); the curves start when it is done.`;
    }
    return 'Simulating the angles after the rotation; points arrive in batches.';
  }
  return 'Computing.';
}

export function jobView(root, id) {
  const base = jobPath(id);
  let job = null;
  let live = null;
  let points = [];
  let redraw = null;
  let closed = false;
  let summaryBody = null;
  const overlays = [];

  const title = el('h1', {}, 'Job');
  const loading = el('section', { class: 'card' }, title, el('p', { class: 'muted', role: 'status' }, 'Loading the job…'));
  root.append(loading);

  const meta = el('dl', { class: 'meta' });
  const bar = el('progress', { max: 100, value: 0, id: 'job-progress', 'aria-label': 'progress' });
  const statusLine = el('p', { role: 'status', id: 'job-status' });
  const phase = el('p', { class: 'muted', id: 'job-phase', 'aria-live': 'polite' });
  const actions = el('div', { class: 'row', id: 'job-actions' });
  // Opened by a resubmission of an identical job (the form got 200, not 201): said once.
  const existing = (() => {
    try {
      const o = JSON.parse(sessionStorage.getItem('shearlab.opened-existing') || 'null');
      if (o?.id !== id) return null;
      sessionStorage.removeItem('shearlab.opened-existing');
      return o;
    } catch {
      return null;
    }
  })();
  const existingNote = el('p', { id: 'job-existing', class: 'notice', role: 'status', hidden: !existing });
  const fitHost = el('div', { id: 'fit-host' });
  const fitSection = el('section', { class: 'card', id: 'fit-results' }, el('h2', {}, 'GW fit'), el('p', { class: 'muted' }, 'The fit’s results appear when it has finished.'));
  let fitCleanup = null;
  const streamInfo = el('p', { class: 'muted', id: 'stream-info', 'aria-live': 'polite' });
  const c12 = el('div', { class: 'chart', id: 'chart-eta12', role: 'img', 'aria-label': 'η12 against strain, one line per θ' });
  const c32 = el('div', { class: 'chart', id: 'chart-eta32', role: 'img', 'aria-label': 'η32 against strain, one line per θ' });
  const norm = el('select', { id: 'curve-norm', 'aria-label': 'normalisation' },
    el('option', { value: 'ss', selected: true }, 'η / η12_SS'), el('option', { value: 'eta0' }, 'η / η0'));
  const logX = el('input', { type: 'checkbox', id: 'curve-logx' });
  const fullY = el('input', { type: 'checkbox', id: 'curve-fully' });
  // Display-only smoothing of noisy data (experiments, DEM): stated on the chart, never stored.
  const smoothSel = el('select', { id: 'curve-smooth', 'aria-label': 'smoothing for display' },
    ...[[1, 'no smoothing'], [5, 'smooth: 5-point moving average'], [11, 'smooth: 11 points'], [21, 'smooth: 21 points']].map(([v, t]) => el('option', { value: String(v) }, t)));
  const overlaySel = el('select', { id: 'overlay-job', 'aria-label': 'overlay another job' }, el('option', { value: '' }, 'overlay another job…'));
  const overlayList = el('ul', { class: 'overlays', id: 'overlay-list' });
  const curveNote = el('p', { class: 'muted', id: 'curve-note' });
  const summary = el('div', { id: 'summary' }, el('p', { class: 'muted' }, 'The summary appears when the job has finished.'));
  const featuresMin = el('div', { id: 'job-features-min', class: 'wide-chart' });
  const features32 = el('div', { id: 'job-features-eta32', class: 'wide-chart' });
  const harmonicsNote = el('p', { id: 'harmonics-note' });
  const harmonics = el('div', { id: 'harmonics', class: 'wide-chart' });
  const polar12 = el('div', { id: 'polar-eta12', class: 'polar' });
  const polar32 = el('div', { id: 'polar-eta32', class: 'polar' });
  const polarNote = el('p', { class: 'muted' },
    'Radius: strain γ since the rotation; angle: θ (0° to the right, counter-clockwise). Only measured angles are coloured, and their mirrors −θ where the symmetries η12(−θ) = η12(θ), η32(−θ) = −η32(θ) give them (outlined); everything else is hatched: not measured.');
  const downloads = el('ul', { class: 'downloads', id: 'downloads' });
  const ringsSel = el('select', { id: 'polar-rings' }, ...[10, 20, 40, 80, 160].map((n) => el('option', { value: n, selected: n === 40 }, String(n))));
  const outer = el('input', { id: 'polar-strain', type: 'text', inputmode: 'decimal', size: 6, value: String(TRANSIENT_STRAIN) });
  const polarControls = el('form', { class: 'filters', onsubmit: (e) => { e.preventDefault(); renderPolar(); } },
    el('label', {}, 'Rings ', ringsSel),
    el('label', {}, 'Outer radius γ [1] ', outer),
    el('button', { type: 'submit', class: 'secondary' }, 'Redraw maps'));

  // A simulation's preshear (η12 against preshear strain, the window of η12_SS), from the
  // moment every replica's preshear is done: a user judges there whether it reached steady
  // state, and the charts are in η/η12_SS from then on, not only once the job has ended.
  let preshearBody = null;
  const cPre = el('div', { class: 'chart', id: 'chart-preshear', role: 'img', 'aria-label': 'η12 against preshear strain, with the window η12_SS is the mean of' });
  const preshearNote = el('p', { id: 'preshear-note' }, 'The preshear is drawn when every replica has finished it.');
  const fileBase = (q) => () => `${fileName(job ? jobName(job) : id)}-${q}`;
  const chart12 = new CurveChart(c12, { title: 'η12', yLabel: 'η12 / η0', quantity: 'eta12', fileBase: fileBase('eta12') });
  const chart32 = new CurveChart(c32, { title: 'η32', yLabel: 'η32 / η0', quantity: 'eta32', fileBase: fileBase('eta32') });
  const chartPre = new CurveChart(cPre, { title: 'preshear η12', yLabel: 'η12 / η0', xLabel: 'preshear strain γp (1)', quantity: 'eta12', fileBase: fileBase('preshear') });
  /// The angles drawn of this job (null: all), by curveKey.
  let picked = null;
  const pickerHost = el('div', { id: 'angle-picker-host' });
  const summaryTools = el('div', { class: 'row', id: 'summary-tools' });
  const experimentHost = el('div', { id: 'experiment-host' });

  let programView = null;
  function layout() {
    loading.remove();
    if (isProgramJob(job)) {
      programView = new ProgramView(job, fileBase);
      root.append(el('section', { class: 'card' }, title, existingNote, statusLine, bar, phase, actions, fitHost, meta),
        ...programView.sections(), streamInfo,
        el('section', { class: 'card' }, el('h2', {}, 'Downloads (full resolution)'), downloads));
      return;
    }
    root.append(
      el('section', { class: 'card' }, title, existingNote, statusLine, bar, phase, actions, fitHost, meta),
      job.kind === 'fit' ? fitSection : '',
      el('section', { class: 'card' }, el('h2', {}, 'η12 and η32 against strain'),
        el('div', { class: 'filters' },
          el('label', {}, 'y ', norm),
          el('label', {}, logX, ' log γ axis'),
          el('label', {}, fullY, ' full y range'),
          job.kind === 'experiment' || job.kind === 'dem' ? smoothSel : '',
          overlaySel),
        pickerHost, overlayList, curveNote, streamInfo,
        el('div', { class: 'grid2' }, c12, c32)),
      job.kind === 'experiment' ? experimentHost : '',
      job.kind === 'dem' ? el('section', { class: 'card', id: 'preshear' }, el('h2', {}, 'Preshear: η12 against preshear strain'), preshearNote, cPre) : '',
      el('section', { class: 'card' }, el('h2', {}, 'Summary'), summary, summaryTools),
      el('section', { class: 'card' }, el('h2', {}, 'Features against θ'), featuresMin, features32),
      el('section', { class: 'card' }, el('h2', {}, 'Sine harmonics of η32(θ)'), harmonicsNote, harmonics),
      el('section', { class: 'card' }, el('h2', {}, 'Polar maps'), polarNote, polarControls, el('div', { class: 'grid2' }, polar12, polar32)),
      el('section', { class: 'card' }, el('h2', {}, 'Downloads (full resolution)'), downloads));
  }

  function notFound(e) {
    loading.remove();
    root.append(el('section', { class: 'card', id: 'job-not-found' },
      el('h1', {}, 'Job not found'),
      el('p', {}, e.status === 404 ? `There is no job with id “${id}” in this lab (it may have been deleted).` : `The job cannot be read: ${e.message}`),
      el('p', {}, el('a', { href: '#/' }, 'Back to the jobs list'))));
  }

  /// The series of this job and its overlays for one quantity, in η/η12_SS or η/η0 (an
  /// overlay without η12_SS is left out of an η12_SS chart rather than drawn in other units).
  function seriesFor(q, useSS) {
    const jams = new Map((job?.jammed || []).map((j) => [j.theta_deg, j.strain]));
    const out = [];
    const add = (curves, by, { prefix = '', dash, jam = new Map(), chosen = null, group = '' }) => {
      if (useSS && !by) return;
      for (const c of curves) {
        if (chosen && !chosen.has(curveKey(c))) continue;
        const ss = useSS ? by(c.theta) : 1;
        const negative = c.theta < 0;
        const y = q === 'eta12' ? c.eta12 : c.eta32;
        const e = q === 'eta12' ? c.err12 : c.err32;
        const j = jam.get(c.theta);
        out.push({
          label: `${prefix}θ = ${c.theta}°${Number.isFinite(j) ? ` (jammed at γ = ${fmt(j, 3)})` : ''}`,
          x: c.strain,
          y: smooth(y.map((v) => (v === null ? null : v / ss)), prefix ? 1 : Number(smoothSel.value)),
          err: e.map((v) => (v === null || v === undefined ? null : v / Math.abs(ss))),
          colour: thetaColour(c.theta),
          dash: dash || (negative ? NEGATIVE_DASH : undefined),
          width: dash && negative ? 0.9 : undefined,
          hollow: negative,
          theta: c.theta,
          group,
          ss: useSS ? ss : null,
          points: job.kind === 'dem' && !prefix,
          errStyle: job.kind === 'experiment' ? 'band' : 'bars',
          jamStrain: j,
        });
      }
    };
    const ss = ownNormaliser();
    add(curvesOf(points), ss, { jam: jams, chosen: picked });
    overlays.forEach((o, k) => add(o.curves, o.ss, { prefix: `${o.name}: `, dash: DASHES[k % DASHES.length], jam: o.jams, chosen: o.picked, group: o.id }));
    return out;
  }

  /// This job's η12_SS: the summary's, else (a running simulation) its finished preshear's.
  function ownNormaliser() {
    const fromSummary = normaliser(summaryBody);
    if (fromSummary) return fromSummary;
    const ss = preshearBody?.eta12_ss;
    return Number.isFinite(ss) && ss !== 0 ? () => ss : null;
  }

  /// The preshear series, asked for until the simulation's preshear is done (409 before).
  async function loadPreshear() {
    if (job?.kind !== 'dem' || preshearBody) return;
    let body;
    try {
      body = await getJSON(`${base}/preshear`);
    } catch (e) {
      if (e.status !== 409) preshearNote.textContent = `No preshear series: ${e.message}`;
      return;
    }
    if (closed) return;
    preshearBody = body;
    drawPreshear();
    draw();
  }

  function drawPreshear() {
    const p = preshearBody;
    const [from, to] = p.window;
    cPre.dataset.outputs = String(p.strain.length);
    cPre.dataset.eta12Ss = String(p.eta12_ss);
    cPre.dataset.window = `${from},${to}`;
    const inWindow = p.strain.filter((x) => x >= from && x <= to);
    const series = [
      { label: p.replicas > 1 ? `η12 (mean of ${p.replicas} replicas)` : 'η12', x: p.strain, y: p.eta12, err: p.eta12_err, colour: '#0072b2', points: true, errStyle: 'bars' },
      // At every output of the window (the curves share one strain axis: a line drawn
      // through the window's outputs, not between its two ends only).
      { label: `η12_SS = ${fmt(p.eta12_ss, 6)} (mean over the window)`, x: inWindow, y: inWindow.map(() => p.eta12_ss), colour: '#d55e00', dash: [6, 4], width: 2 },
    ];
    const marks = [
      { x: from, colour: '#d55e00', label: `window from γp = ${fmt(from)}` },
      { x: to, colour: '#d55e00', label: `to γp = ${fmt(to)}` },
    ];
    chartPre.set(series, { notes: [`Dotted lines: the window γp = ${fmt(from)} … ${fmt(to)} (the last quarter of the outputs) whose mean is η12_SS.`], marks, yLabel: 'η12 / η0', figureTitle: `Preshear — ${jobName(job)}, φ = ${job.phi}` });
    preshearNote.textContent = `η12_SS = ${fmt(p.eta12_ss, 6)} η0: the mean of η12 over γp = ${fmt(from)} … ${fmt(to)}, the last quarter of the ${p.strain.length} preshear outputs${p.replicas > 1 ? ` (each replica's, then over ${p.replicas} replicas)` : ''}. A curve still drifting in the window has not reached steady state: preshear longer.`;
  }

  let pickerSig = '';
  /// A picker per job drawn (this one when it has several angles, each overlay), rebuilt only
  /// when the angles they offer change (points stream in).
  function renderPickers() {
    const main = keysOf(curvesOf(points));
    const sig = JSON.stringify([main, overlays.map((o) => [o.id, keysOf(o.curves)])]);
    if (sig === pickerSig) return;
    pickerSig = sig;
    const open = new Set([...pickerHost.querySelectorAll('details[open]')].map((d) => d.id));
    pickerHost.replaceChildren(
      main.length > 1 ? anglePicker({ id: 'angles-job', name: 'This job', keys: main, chosen: picked, onChange: (c) => { picked = c; draw(); } }) : '',
      ...overlays.map((o, k) => anglePicker({
        id: `angles-overlay-${k}`, name: `“${o.name}”`, keys: keysOf(o.curves), chosen: o.picked,
        onChange: (c) => { o.picked = c; draw(); },
      })));
    for (const d of pickerHost.querySelectorAll('details')) if (open.has(d.id)) d.open = true;
  }

  function draw() {
    redraw = null;
    if (!job) return;
    if (programView) {
      programView.job = job;
      programView.set(points, summaryBody);
      renderDownloads();
      return showStream();
    }
    renderPickers();
    const ssKnown = !!ownNormaliser();
    const useSS = norm.value === 'ss' && ssKnown;
    const unit = useSS ? 'η12_SS (1)' : 'η0';
    const notes = [
      job.kind === 'experiment' && useSS ? 'Each angle is divided by its own η12_SS.' : '',
      job.kind === 'experiment' ? 'Bands: ± the noise level of each angle.' : '',
      job.kind === 'dem' ? 'Error bars: ± one standard error over the replicas.' : '',
      picked ? `Angles shown: ${[...picked].map(keyText).join(', ') || 'none'}.` : '',
      Number(smoothSel.value) > 1 ? `Smoothed for display: centred ${smoothSel.value}-point moving average (errors as measured; the stored data and downloads are raw).` : '',
    ].filter(Boolean);
    // The first strain the data can be trusted from (docs/conventions.md#strain): marked on
    // DEM and experiment charts; a DEM's γ = 0 point (the instant of the turn) is ringed and
    // sets no range.
    const usable = job.kind === 'dem' ? DEM_FIRST_USABLE : job.kind === 'experiment' ? (job.spec?.instrument?.first_usable_strain ?? EXPERIMENT_FIRST_USABLE) : null;
    const marks = Number.isFinite(usable) ? [{ x: usable, colour: '#777', label: `first usable strain γ = ${usable}` }] : [];
    if (marks.length) notes.push(`Dotted line: the first usable strain, γ = ${usable}.`);
    const opts = { logX: logX.checked, fullRange: fullY.checked, notes, marks, zeroApart: job.kind === 'dem' };
    chart12.set(seriesFor('eta12', useSS), { ...opts, yLabel: `η12 / ${unit}`, figureTitle: `η12 against strain — ${jobName(job)}, φ = ${job.phi}` });
    chart32.set(seriesFor('eta32', useSS), { ...opts, yLabel: `η32 / ${unit}`, figureTitle: `η32 against strain — ${jobName(job)}, φ = ${job.phi}` });
    renderDownloads(useSS);
    curveNote.textContent = [
      norm.value === 'ss' && !ssKnown ? (job.kind === 'dem' ? 'Shown in η/η0 until the preshear is done (η12_SS).' : 'Shown in η/η0 until the job has its summary (η12_SS).') : '',
      norm.value === 'ss' && ssKnown && !normaliser(summaryBody) && preshearBody ? `Divided by the preshear's η12_SS = ${fmt(preshearBody.eta12_ss, 6)} η0 (known since the preshear ended).` : '',
      job.kind === 'experiment' && useSS ? 'Each angle is divided by its own η12_SS (each angle has its own preshear).' : '',
      job.kind === 'dem' ? 'DEM: points with error bars of ± one standard error over the replicas (where there are several).' : '',
      job.kind === 'experiment' ? 'Bands: ± the noise level of each angle.' : '',
      Number(smoothSel.value) > 1 ? `Smoothed for display only: a centred ${smoothSel.value}-point moving average of this job's curves (bands and bars: the errors as measured; the stored data and the downloads are raw).` : '',
      logX.checked ? 'Log γ axis: the point at γ = 0 is left out.' : '',
    ].filter(Boolean).join(' ');
    showStream();
  }

  function showStream() {
    c12.dataset.points = String(points.length);
    if (live) {
      Object.assign(c12.dataset, {
        lastSeq: String(live.last),
        duplicates: String(live.duplicates),
        gaps: String(live.gaps),
        resumedFrom: String(live.resumedFrom),
        fromCache: String(live.fromCache),
      });
      const state = { live: 'live', complete: 'complete', connecting: 'connecting…' }[live.state] || live.state || '';
      streamInfo.textContent = points.length
        ? `${points.length} points received${live.fromCache ? ` (${live.fromCache} from this browser's cache)` : ''}; ${state}.`
        : `No points yet${job.status === 'running' ? ' (the first arrive after the preshear and the first output)' : ''}; ${state}.`;
    }
  }

  function schedule() {
    // Redraw at most ~5 times a second however fast points arrive.
    if (!redraw) redraw = setTimeout(draw, 200);
  }

  function renderJob() {
    title.textContent = jobName(job);
    const pct = Math.round((job.progress || 0) * 100);
    bar.value = pct;
    const st = statusOf(job);
    statusLine.replaceChildren(el('span', { class: `status ${st.cls}` }, st.text), ` ${pct}%`,
      job.eta_s ? ` — about ${duration(job.eta_s)} left` : '',
      job.error ? ` — ${job.error.reason}: ${job.error.message}` : '');
    statusLine.dataset.status = job.status;
    phase.textContent = phaseText(job);
    const jammed = (job.jammed || []).map((j) => (Number.isInteger(j.program)
      ? `P${j.program + 1} ${j.phase === 'preshear' ? 'in the preshear' : `in segment ${j.segment + 1} at γ = ${fmt(j.strain)} (${fmt(j.segment_strain)} into the segment)`}`
      : `θ = ${j.theta_deg}° at γ = ${fmt(j.strain)} (${j.phase === 'preshear' ? 'in the preshear' : 'after the rotation'})`)).join('; ');
    const rows = [
      ['id', job.id], ['kind', job.kind], ['φ', fmt(job.phi)],
      ...(isProgramJob(job) ? [['programs', job.spec.protocol.programs.map((p, k) => `P${k + 1}: ${p.label || `program ${k + 1}`} (${p.segments.map((s) => Object.keys(s)[0]).join(', ')})`).join('; ')]]
        : [['θ', thetaText(job.spec)], ['strain after the rotation', fmt(job.spec?.protocol?.strain)]]),
      ['preshear', preshearText(job.spec?.protocol?.preshear)],
      ['points stored', job.points], ['attempts', job.attempts],
      ['created', new Date(job.created_at).toLocaleString()],
      ['wall time', job.wall_s ? `${fmt(job.wall_s)} s` : '—'],
      ['tags', (job.tags || []).join(', ') || '—'],
    ];
    if (job.spec?.dem?.replicas > 1) rows.push(['replicas', job.spec.dem.replicas]);
    const notes = resubmittedLabels(job.id);
    if (notes.length) rows.push(['also submitted as (notes in this browser)', notes.map((n) => `“${n}”`).join(', ')]);
    if (existing) {
      existingNote.textContent = `An identical job already existed (created ${new Date(job.created_at).toLocaleString()}): this is it, opened instead of running the same again.${existing.label && existing.label !== job.label ? ` The label you gave, “${existing.label}”, is kept as a note of it in this browser.` : ''}`;
    }
    if (jammed) rows.push(['jammed', jammed]);
    meta.replaceChildren(...rows.flatMap(([k, v]) => [el('dt', {}, k), el('dd', {}, String(v))]));
    if (!actions.querySelector('.confirm')) {
      actions.replaceChildren(...[
        !TERMINAL.has(job.status) && job.status !== 'cancel_requested' ? el('button', { type: 'button', class: 'secondary', id: 'cancel-job', onclick: askCancel }, 'Cancel job') : null,
        job.kind === 'experiment' && wantsData() ? el('a', { class: 'button secondary', id: 'upload-data', href: `#/upload?job=${job.id}` }, 'Upload data') : null,
        // Fits and Compare are of θ jobs (docs/programs.md: fits of programs are not built).
        (job.kind === 'experiment' || job.kind === 'dem') && job.status === 'succeeded' && !isProgramJob(job) ? fitAction(job, fitHost) : null,
        isProgramJob(job) ? null : el('a', { class: 'button secondary', id: 'compare-job', href: `#/compare?job=${encodeURIComponent(job.id)}` }, 'Compare')].filter(Boolean));
    }
  }

  /// Angles of an experiment without data, once its card has read its uploads.
  let missingAngles = null;
  /// An experiment is offered "Upload data" while an angle of its protocol has none.
  function wantsData() {
    if (['cancelled', 'failed'].includes(job.status)) return false;
    return missingAngles ? missingAngles.length > 0 : job.status !== 'succeeded';
  }

  function renderExperiment() {
    experimentCard(experimentHost, job).then((r) => {
      if (closed) return;
      missingAngles = r.missing;
      if (!actions.querySelector('.confirm')) actions.replaceChildren();
      renderJob();
    }).catch((e) => experimentHost.replaceChildren(el('section', { class: 'card' }, el('h2', {}, 'Experiment'), el('p', { class: 'muted' }, `Cannot read its files: ${e.message}`))));
  }

  function askCancel() {
    const yes = el('button', { type: 'button', id: 'cancel-confirm', onclick: cancel }, 'Yes, cancel it');
    const no = el('button', { type: 'button', class: 'secondary', id: 'cancel-keep', onclick: () => { actions.replaceChildren(); renderJob(); } }, 'Keep it running');
    actions.replaceChildren(el('div', { class: 'confirm row', role: 'alertdialog', 'aria-label': 'confirm cancel' },
      el('span', {}, 'Cancel this job? It stops within one batch of outputs; the points so far are kept.'), yes, no));
    yes.focus();
  }

  async function cancel() {
    try {
      job = await request(`${base}/cancel`, { method: 'POST' });
      actions.replaceChildren();
      renderJob();
    } catch (e) {
      statusLine.append(` — cannot cancel: ${e.message}`);
    }
  }

  /// The query of the server's line figures for what the charts show (the same options).
  function lineQuery(useSS) {
    const q = new URLSearchParams();
    if (useSS) q.set('normalised', 'true');
    if (logX.checked) q.set('log_strain', 'true');
    if (picked) q.set('theta_deg', [...picked].join(','));
    return q.toString();
  }

  let downloadsFor = null;
  function renderDownloads(useSS = false) {
    const link = (href, text, file) => el('li', {}, el('a', { href, download: file || true }, text));
    const line = lineQuery(useSS);
    // Redrawn only when the charts' options change (draw runs as points stream in).
    if (line === downloadsFor) return;
    downloadsFor = line;
    const data = [
      link(`${base}/series`, 'Series, CSV', `${id}.csv`),
      link(`${base}/series?format=json`, 'Series, JSON (columns with units)', `${id}.json`),
      link(`${base}/summary`, 'Summary, JSON', `${id}-summary.json`)];
    // The server's figures are of θ jobs; a program job's charts export from their buttons.
    if (programView) return downloads.replaceChildren(...data);
    downloads.replaceChildren(
      ...data,
      ...['eta12', 'eta32'].map((f) => el('li', {}, el('a', { href: `${base}/figures/${f}.svg${line ? `?${line}` : ''}`, download: `${id}-${f}.svg`, id: `download-${f}` },
        `Figure ${f}.svg`), el('span', { class: 'muted' }, ' (as the chart shows it)'))),
      ...['polar-eta12', 'polar-eta32', 'features', 'harmonics'].map((f) =>
        link(`${base}/figures/${f}.svg`, `Figure ${f}.svg`, `${id}-${f}.svg`)));
  }

  function summaryTable(body) {
    const curveMap = new Map(curvesOf(points).map((c) => [c.theta, c]));
    const rows = featureRows(job.kind, body, curveMap, job.jammed || []);
    const fromPoints = rows.some((r) => Object.values(r.cells).some((c) => c.errFrom === 'points'));
    const sm = body.summary || {};
    const acc = body.accuracy || {};
    const ssErr = [acc.eta12_ss_err, acc.eta12_ss_err_replicas, acc.eta12_ss_err_blocks].find(Number.isFinite);
    const notes = [
      job.kind === 'gw' ? 'GW model: deterministic, its features have no statistical error.' : '',
      fromPoints ? 'Errors marked * are the point errors (± one standard error) at the feature’s strain divided by η12_SS; the summary gives none.' : '',
      'A feature is “not resolved” when its error is larger than its distance from the value symmetry gives without an effect (1 for η12_min/η12_SS, 0 for η32(0⁺)/η12_SS), or when the summary says so.',
    ].filter(Boolean);
    const wrap = el('div', { class: 'table-wrap', tabindex: '0', role: 'region', 'aria-label': 'summary table' },
      el('table', { id: 'summary-table' },
        el('thead', {}, el('tr', {}, el('th', { scope: 'col' }, 'θ (deg)'), ...FEATURES.map((f) => el('th', { scope: 'col' }, f.title)), el('th', { scope: 'col' }, 'points'))),
        el('tbody', {}, ...rows.map((r) => el('tr', { 'data-theta': r.theta, class: r.jam ? 'jammed' : null },
          el('td', { class: 'num' }, fmt(r.theta), r.jam ? el('span', { class: 'jam-tag' }, ` jammed at γ = ${fmt(r.jam.strain, 3)}`) : ''),
          ...FEATURES.map((f) => {
            const c = r.cells[f.key];
            return el('td', { class: `num${c.unresolved ? ' unresolved' : ''}`, 'data-feature': f.key, title: c.unresolved || '' },
              cellText(c, job.kind), c.errFrom === 'points' && Number.isFinite(c.err) && c.value !== null && !/^no minimum/.test(cellText(c, job.kind)) ? '*' : '');
          }),
          el('td', { class: 'num' }, r.points))))));
    summaryTools.replaceChildren(el('button', {
      type: 'button', class: 'secondary small', id: 'summary-csv',
      onclick: () => save(`${fileName(jobName(job))}-summary.csv`, csvText(summaryRows(rows)), 'text/csv'),
    }, 'Summary table, CSV'));
    summary.replaceChildren(
      el('p', {}, 'η12_SS = ', el('strong', { id: 'eta12-ss' }, fmt(sm.eta12_ss, 6)), Number.isFinite(ssErr) ? ` ± ${fmt(ssErr, 2)}` : '', ' η0 (the preshear state)'),
      wrap, ...notes.map((n) => el('p', { class: 'muted' }, n)));
    return rows;
  }

  async function renderFeatures(rows) {
    const frows = [];
    const add = (name, kind, list) => {
      for (const r of list) {
        frows.push({
          job: name, source: name, kind, phi: job.phi, theta: r.theta,
          min: shown(r.cells.eta12_min_ratio), min_err: r.cells.eta12_min_ratio.err,
          eta32: shown(r.cells.eta32_0_ratio), eta32_err: r.cells.eta32_0_ratio.err,
          ...openOf('min', r.cells.eta12_min_ratio), ...openOf('eta32', r.cells.eta32_0_ratio),
        });
      }
    };
    add(jobName(job), job.kind, rows);
    for (const o of overlays) if (o.rows) add(o.name, o.kind, o.rows);
    if (!frows.length) {
      featuresMin.replaceChildren(el('p', { class: 'muted' }, 'No features: the summary has no angles.'));
      return;
    }
    await featurePlot(featuresMin, frows, 'min', 'η12_min / η12_SS (1)');
    await featurePlot(features32, frows, 'eta32', 'η32(0⁺) / η12_SS (1)');
  }

  async function renderFinished() {
    let s;
    try {
      s = await getJSON(`${base}/summary`);
    } catch (e) {
      summary.replaceChildren(el('p', { class: 'muted' }, e.status === 409 ? 'No summary: the job finished without one (no angle has enough points).' : `No summary: ${e.message}`));
      return;
    }
    if (closed) return;
    summaryBody = s;
    draw();
    if (programView) return programView.renderSummary(s);
    if (job.kind === 'fit' && job.status === 'succeeded' && !fitCleanup) {
      fitCleanup = () => {};
      renderFitResults(fitSection, job).then((c) => { fitCleanup = c; if (closed) c(); })
        .catch((e) => fitSection.replaceChildren(el('h2', {}, 'GW fit'), el('p', { class: 'muted' }, `No fit results: ${e.message}`)));
    }
    const rows = summaryTable(s);
    await renderFeatures(rows);
    const h = s.summary?.harmonics || [];
    if (h.length) {
      // Two harmonics (sin θ, sin 2θ) need two angles strictly between 0° and 180° in |θ|
      // (sin θ = 0 at the others); a check of the form needs a third.
      const inner = new Set((s.summary?.angles || []).map((a) => Math.abs(a.theta_deg)).filter((t) => t > 0 && t < 180)).size;
      const warn = inner < 3;
      harmonicsNote.className = warn ? 'warning' : 'muted';
      harmonicsNote.textContent = warn
        ? `Warning: fitted from ${inner} angle${inner === 1 ? '' : 's'} strictly between 0° and 180° in |θ| — as many as the two amplitudes, so the fit is exact and cannot show whether η32(θ) has the form a1 sin θ + a2 sin 2θ. Measure at least three such angles.`
        : `Least-squares fit of a1 sin θ + a2 sin 2θ at each strain, from ${inner} angles strictly between 0° and 180° in |θ| (and 0°, 180°, where both vanish).`;
      // Each amplitude with ± its standard error as a band (the summary's, from the scatter
      // of the angles about the fit; none for an exact fit).
      const ratio = h.some((x) => Number.isFinite(x.sin1_ratio));
      const rowsH = h.flatMap((x) => [1, 2].map((n) => {
        const value = ratio ? x[`sin${n}_ratio`] : x[`sin${n}`];
        const err = ratio ? x[`sin${n}_ratio_err`] : x[`sin${n}_err`];
        return { strain: x.strain, value, series: n === 1 ? 'a1 (sin θ)' : 'a2 (sin 2θ)', ...(Number.isFinite(err) ? { lo: value - err, hi: value + err, err } : {}) };
      }));
      const banded = rowsH.some((r) => Number.isFinite(r.err));
      if (banded) harmonicsNote.textContent += ' Bands: ± one standard error of each amplitude, from the scatter of the angles about the fit.';
      await linePlot(harmonics, rowsH, `amplitude / ${ratio ? 'η12_SS (1)' : 'η0'}`);
    } else {
      harmonicsNote.className = 'muted';
      harmonics.replaceChildren(el('p', { class: 'muted' }, 'Not fitted: the sine harmonics need at least two angles strictly between 0° and 180° (in |θ|), and three to test the form.'));
    }
    await renderPolar();
  }

  async function renderPolar() {
    const q0 = new URLSearchParams({ rings: ringsSel.value });
    const limit = Number(outer.value);
    if (outer.value.trim() && Number.isFinite(limit) && limit > 0) q0.set('strain_max', String(limit));
    for (const [q, target] of [['eta12', polar12], ['eta32', polar32]]) {
      try {
        const grid = await getJSON(`${base}/polar?quantity=${q}&${q0}`);
        if (closed) return;
        await polarMap(target, {
          quantity: q,
          layers: [{ ...grid, source: jobName(job) }],
          title: q === 'eta12' ? 'η12(γ, θ) / η12_SS' : 'η32(γ, θ) / η12_SS',
        });
      } catch (e) {
        target.replaceChildren(el('p', { class: 'muted' }, `No map: ${e.message}`));
      }
    }
  }

  async function loadFinished() {
    const q = new URLSearchParams({ format: 'json', max_points: String(DISPLAY_POINTS) });
    points = pointsOfSeries(await getJSON(`${base}/series?${q}`));
    streamInfo.textContent = `Finished job: ${points.length} of ${job.points} points drawn (downsampled for display; the downloads are full resolution).`;
    draw();
  }

  async function fillOverlayChoices() {
    try {
      const page = await getJSON('/api/v1/jobs?status=succeeded&limit=100');
      // Overlays are curves per θ: program jobs are left out.
      const others = page.jobs.filter((j) => j.id !== id && !isProgramJob(j));
      overlaySel.replaceChildren(el('option', { value: '' }, others.length ? 'overlay another job…' : 'no other finished job to overlay'),
        ...others.map((j) => el('option', { value: j.id }, `${j.kind} φ = ${j.phi}: ${jobName(j)}`)));
    } catch {
      /* no list: no overlays */
    }
  }

  async function addOverlay(otherId) {
    if (!otherId || overlays.some((o) => o.id === otherId) || overlays.length >= DASHES.length) return;
    try {
      const [other, body, sum] = await Promise.all([
        getJSON(jobPath(otherId)),
        getJSON(`${jobPath(otherId)}/series?format=json&max_points=4000`),
        getJSON(`${jobPath(otherId)}/summary`).catch(() => null),
      ]);
      const pts = pointsOfSeries(body);
      const curves = curvesOf(pts);
      // An overlay draws the angles it shares with this job (all of them if it shares none):
      // a 37-angle sweep over a one-angle experiment would bury it.
      const mine = new Set(keysOf(curvesOf(points)));
      const shared = keysOf(curves).filter((k) => mine.has(k));
      overlays.push({
        id: otherId, name: jobName(other), kind: other.kind, curves, ss: normaliser(sum),
        picked: shared.length && shared.length < curves.length ? new Set(shared) : null,
        jams: new Map((other.jammed || []).map((j) => [j.theta_deg, j.strain])),
        rows: sum ? featureRows(other.kind, sum, new Map(curves.map((c) => [c.theta, c])), other.jammed || []) : null,
      });
    } catch (e) {
      curveNote.textContent = `Cannot overlay ${otherId}: ${e.message}`;
      return;
    }
    renderOverlays();
  }

  function renderOverlays() {
    overlayList.replaceChildren(...overlays.map((o, k) => el('li', {},
      el('span', { class: 'dash-sample', 'data-dash': k }), ` ${o.kind} “${o.name}” (${DASH_NAMES[k % DASH_NAMES.length]}) `,
      el('button', { type: 'button', class: 'secondary small', onclick: () => { overlays.splice(k, 1); renderOverlays(); } }, 'remove'))));
    overlaySel.value = '';
    draw();
    if (summaryBody) renderFeatures(featureRows(job.kind, summaryBody, new Map(curvesOf(points).map((c) => [c.theta, c])), job.jammed || []));
  }

  for (const c of [norm, logX, fullY, smoothSel]) c.addEventListener('change', draw);
  overlaySel.addEventListener('change', () => addOverlay(overlaySel.value));

  // Progress and ETA while running (the events stream carries status changes).
  const poll = setInterval(async () => {
    if (!job || TERMINAL.has(job.status)) return;
    try {
      job = await getJSON(base);
      renderJob();
      await loadPreshear();
      draw();
    } catch {
      /* the next tick tries again */
    }
  }, 3000);
  const offEvents = onJobEvent((ev) => {
    if (ev.id !== id || !job) return;
    Object.assign(job, { status: ev.status, progress: ev.progress, points: ev.points });
    renderJob();
    loadPreshear();
  });

  (async () => {
    try {
      job = await getJSON(base);
    } catch (e) {
      if (!closed) notFound(e);
      return;
    }
    if (closed) return;
    layout();
    renderJob();
    renderDownloads();
    if (job.kind === 'experiment') renderExperiment();
    loadPreshear();
    fillOverlayChoices();
    // For tests and the curious: what the view holds.
    window.shearlabView = {
      job: id, live: null, points: () => points,
      axes: () => [chart12, chart32].map((c) => c.plot?.axes.map((a) => a.label)),
      charts: () => [chart12.info(), chart32.info()],
      preshear: () => (preshearBody ? chartPre.info() : null),
      svgs: () => [chart12.svg(), chart32.svg()],
      programs: () => programView?.info(),
      programSvgs: () => programView?.charts.map((c) => c.svg()),
      readFigure,
    };
    if (TERMINAL.has(job.status) && job.points > LIVE_MAX) {
      forgetCache(id);
      await loadFinished();
      await renderFinished();
      return;
    }
    live = new LiveSeries(id, {
      onPoints: () => {
        points = live.points;
        schedule();
      },
      onState: (s) => {
        live.state = s;
        schedule();
      },
      onStatus: async (j) => {
        job = j;
        renderJob();
        draw();
        c12.dataset.complete = 'true';
        forgetCache(id);
        await renderFinished();
      },
    });
    window.shearlabView.live = live;
    window.shearlabView.points = () => live.points;
    await live.start();
  })();

  return () => {
    closed = true;
    clearInterval(poll);
    offEvents();
    live?.close();
    clearTimeout(redraw);
    chart12.destroy();
    chart32.destroy();
    chartPre.destroy();
    programView?.destroy();
    fitCleanup?.();
  };
}
