// Job view: status and progress, live η12 and η32 against strain per θ (WebSocket, resumed
// by sequence number after a reconnect or reload), the summary table, the sine harmonics of
// η32, polar maps of η12 and η32 normalised by η12_SS, and downloads (CSV, JSON, SVG).
//
// A job still queued or running, or a finished one of at most LIVE_MAX points, is drawn from
// the WebSocket (replay, then live). A larger finished job is drawn from the series endpoint
// downsampled to DISPLAY_POINTS (the downloads are always full resolution).
import { getJSON, request, el, fmt, jobPath, TERMINAL, thetaText, duration, jobName, onJobEvent } from './api.js';
import { LiveSeries, forgetCache } from './live.js';
import { StrainChart, polarMap, linePlot } from './charts.js';

const DISPLAY_POINTS = 8000;
const LIVE_MAX = 200000;
/// Largest number of points a curve draws (every k-th beyond it).
const DRAW_PER_CURVE = 4000;

function curvesOf(points, col) {
  const by = new Map();
  for (const p of points) {
    let c = by.get(p[1]);
    if (!c) by.set(p[1], (c = { theta: p[1], strain: [], value: [] }));
    c.strain.push(p[2]);
    c.value.push(p[col]);
  }
  const list = [...by.values()].sort((a, b) => a.theta - b.theta);
  for (const c of list) {
    const n = c.strain.length;
    if (n > DRAW_PER_CURVE) {
      const k = Math.ceil(n / DRAW_PER_CURVE);
      const keep = (_, i) => i % k === 0 || i === n - 1;
      c.strain = c.strain.filter(keep);
      c.value = c.value.filter(keep);
    }
  }
  return list;
}

export function jobView(root, id) {
  const base = jobPath(id);
  let job = null;
  let live = null;
  let points = [];
  let redraw = null;
  let closed = false;

  const title = el('h1', {}, 'Job');
  const meta = el('dl', { class: 'meta' });
  const bar = el('progress', { max: 100, value: 0, id: 'job-progress', 'aria-label': 'progress' });
  const statusLine = el('p', { role: 'status', id: 'job-status' });
  const actions = el('div', { class: 'row' });
  const streamInfo = el('p', { class: 'muted', id: 'stream-info', 'aria-live': 'polite' });
  const c12 = el('div', { class: 'chart', id: 'chart-eta12', role: 'img', 'aria-label': 'η12 against strain, one line per θ' });
  const c32 = el('div', { class: 'chart', id: 'chart-eta32', role: 'img', 'aria-label': 'η32 against strain, one line per θ' });
  const summary = el('div', { id: 'summary' }, el('p', { class: 'muted' }, 'The summary appears when the job has finished.'));
  const harmonics = el('div', { id: 'harmonics', class: 'wide-chart' });
  const polar12 = el('div', { id: 'polar-eta12', class: 'polar' });
  const polar32 = el('div', { id: 'polar-eta32', class: 'polar' });
  const polarNote = el('p', { class: 'muted' },
    'Radius: strain γ since the rotation; angle: θ (0° to the right, counter-clockwise). Angles not computed are filled by the symmetries η12(−θ) = η12(θ) and η32(−θ) = −η32(θ); computed angles are always shown as computed.');
  const downloads = el('ul', { class: 'downloads', id: 'downloads' });
  const ringsSel = el('select', { id: 'polar-rings' }, ...[10, 20, 40, 80, 160].map((n) => el('option', { value: n, selected: n === 40 }, String(n))));
  const outer = el('input', { id: 'polar-strain', type: 'text', inputmode: 'decimal', size: 8, placeholder: 'all' });
  const polarControls = el('form', { class: 'filters', onsubmit: (e) => { e.preventDefault(); renderPolar(); } },
    el('label', {}, 'Rings ', ringsSel),
    el('label', {}, 'Outer radius γ [1] ', outer),
    el('button', { type: 'submit', class: 'secondary' }, 'Redraw maps'));

  root.append(
    el('section', { class: 'card' }, title, statusLine, bar, actions, meta),
    el('section', { class: 'card' }, el('h2', {}, 'η12 and η32 against strain'), streamInfo,
      el('div', { class: 'grid2' }, c12, c32)),
    el('section', { class: 'card' }, el('h2', {}, 'Summary'), summary),
    el('section', { class: 'card' }, el('h2', {}, 'Sine harmonics of η32(θ)'), harmonics),
    el('section', { class: 'card' }, el('h2', {}, 'Polar maps'), polarNote, polarControls, el('div', { class: 'grid2' }, polar12, polar32)),
    el('section', { class: 'card' }, el('h2', {}, 'Downloads (full resolution)'), downloads));

  const chart12 = new StrainChart(c12, 'η12 / η0', 'η12');
  const chart32 = new StrainChart(c32, 'η32 / η0', 'η32');

  function draw() {
    redraw = null;
    chart12.set(curvesOf(points, 3));
    chart32.set(curvesOf(points, 4));
    c12.dataset.points = String(points.length);
    if (live) {
      Object.assign(c12.dataset, {
        lastSeq: String(live.last),
        duplicates: String(live.duplicates),
        gaps: String(live.gaps),
        resumedFrom: String(live.resumedFrom),
        fromCache: String(live.fromCache),
      });
      streamInfo.textContent = `${points.length} points received (last seq ${live.last}${live.fromCache ? `, ${live.fromCache} from this browser's cache` : ''}); ${live.state || ''}`;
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
    statusLine.replaceChildren(el('span', { class: `status s-${job.status}` }, job.status), ` ${pct}%`,
      job.eta_s ? ` — about ${duration(job.eta_s)} left` : '',
      job.error ? ` — ${job.error.reason}: ${job.error.message}` : '');
    statusLine.dataset.status = job.status;
    const jammed = (job.jammed || []).map((j) => `θ = ${j.theta_deg}° at γ = ${fmt(j.strain)} (${j.phase})`).join('; ');
    const rows = [
      ['id', job.id], ['kind', job.kind], ['φ', fmt(job.phi)], ['θ', thetaText(job.spec)],
      ['strain after the rotation', fmt(job.spec?.protocol?.strain)],
      ['preshear', JSON.stringify(job.spec?.protocol?.preshear)],
      ['points stored', job.points], ['attempts', job.attempts],
      ['created', new Date(job.created_at).toLocaleString()],
      ['wall time', job.wall_s ? `${fmt(job.wall_s)} s` : '—'],
      ['tags', (job.tags || []).join(', ') || '—'],
    ];
    if (jammed) rows.push(['jammed', jammed]);
    meta.replaceChildren(...rows.flatMap(([k, v]) => [el('dt', {}, k), el('dd', {}, String(v))]));
    actions.replaceChildren(...[
      !TERMINAL.has(job.status) ? el('button', { type: 'button', class: 'secondary', onclick: cancel }, 'Cancel job') : null,
      job.kind === 'experiment' ? el('a', { class: 'button secondary', href: `#/upload?job=${job.id}` }, 'Upload data') : null,
      el('a', { class: 'button secondary', href: '#/compare' }, 'Compare')].filter(Boolean));
  }

  async function cancel() {
    try {
      job = await request(`${base}/cancel`, { method: 'POST' });
      renderJob();
    } catch (e) {
      statusLine.append(` — cannot cancel: ${e.message}`);
    }
  }

  function renderDownloads() {
    const link = (href, text, file) => el('li', {}, el('a', { href, download: file || true }, text));
    downloads.replaceChildren(
      link(`${base}/series`, 'Series, CSV', `${id}.csv`),
      link(`${base}/series?format=json`, 'Series, JSON (columns with units)', `${id}.json`),
      link(`${base}/summary`, 'Summary, JSON', `${id}-summary.json`),
      ...['eta12', 'eta32', 'polar-eta12', 'polar-eta32', 'features', 'harmonics'].map((f) =>
        link(`${base}/figures/${f}.svg`, `Figure ${f}.svg`, `${id}-${f}.svg`)));
  }

  // A feature's cell: its value, ± its standard error where the source has one (simulations,
  // experiments), and "unresolved" with the reason as a tooltip when its error does not
  // resolve it (docs/analysis.md).
  function feature(a, name) {
    const err = a[`${name}_err`];
    const why = (a.unresolved || []).find((u) => u.feature === name);
    const text = fmt(a[name]) + (err === undefined || err === null ? '' : ` ± ${fmt(err, 2)}`);
    return el('td', why ? { class: 'num unresolved', title: why.reason } : { class: 'num' },
      why ? `${text} (unresolved)` : text);
  }

  async function renderFinished() {
    let s;
    try {
      s = await getJSON(`${base}/summary`);
    } catch (e) {
      summary.replaceChildren(el('p', { class: 'muted' }, `No summary: ${e.message}`));
      return;
    }
    if (closed) return;
    const sm = s.summary || {};
    const ss = sm.eta12_ss;
    summary.replaceChildren(
      el('p', {}, 'η12_SS = ', el('strong', { id: 'eta12-ss' }, fmt(ss, 6)), ' η0 (the preshear state)'),
      el('div', { class: 'table-wrap' }, el('table', { id: 'summary-table' },
        el('thead', {}, el('tr', {}, ...['θ (deg)', 'η12_min / η12_SS', 'γ_min', 'η32(0⁺) / η12_SS', 'η12(0⁺) / η12_SS', 'points']
          .map((h) => el('th', { scope: 'col' }, h)))),
        el('tbody', {}, ...(sm.angles || []).map((a) => el('tr', {},
          el('td', { class: 'num' }, fmt(a.theta_deg)),
          feature(a, 'eta12_min_ratio'),
          a.min_at_boundary ? el('td', { class: 'num' }, '— (monotone)') : feature(a, 'gamma_min'),
          feature(a, 'eta32_0_ratio'),
          feature(a, 'eta12_0_ratio'),
          el('td', { class: 'num' }, a.points)))))));
    const h = sm.harmonics || [];
    if (h.length) {
      const rows = h.flatMap((x) => [
        { strain: x.strain, value: x.sin1_ratio ?? x.sin1, series: 'a1 (sin θ)' },
        { strain: x.strain, value: x.sin2_ratio ?? x.sin2, series: 'a2 (sin 2θ)' },
      ]);
      await linePlot(harmonics, rows, 'amplitude / η12_SS (1)');
    } else {
      harmonics.replaceChildren(el('p', { class: 'muted' }, 'Needs at least two angles strictly between 0° and 180° (in |θ|).'));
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
    const body = await getJSON(`${base}/series?${q}`);
    const cols = body.columns.map((c) => c.name);
    const [t, s, e12, e32] = ['theta_deg', 'strain', 'eta12', 'eta32'].map((n) => cols.indexOf(n));
    points = body.rows.map((r, k) => [k, r[t], r[s], r[e12], r[e32]]);
    streamInfo.textContent = `Finished job: ${points.length} of ${job.points} points drawn (downsampled for display; the downloads are full resolution).`;
    draw();
  }

  // Progress and ETA while running (the events stream carries status changes).
  const poll = setInterval(async () => {
    if (!job || TERMINAL.has(job.status)) return;
    try {
      job = await getJSON(base);
      renderJob();
    } catch {
      /* the next tick tries again */
    }
  }, 3000);
  const offEvents = onJobEvent((ev) => {
    if (ev.id !== id || !job) return;
    Object.assign(job, { status: ev.status, progress: ev.progress, points: ev.points });
    renderJob();
  });

  (async () => {
    try {
      job = await getJSON(base);
    } catch (e) {
      title.textContent = 'Job not found';
      statusLine.textContent = e.message;
      return;
    }
    renderJob();
    renderDownloads();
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
    // For tests and the curious: what the view holds.
    window.shearlabView = {
      job: id, live, points: () => live.points,
      axes: () => [chart12, chart32].map((c) => c.plot?.axes.map((a) => a.label)),
    };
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
  };
}
