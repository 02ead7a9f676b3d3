// The dashboard in the paper's terms, in a real Chromium against a real `shearlab serve`:
// Compare draws the experiment, DEM and GW curves of one θ with their uncertainty and the
// residuals; a one-angle experiment's polar map leaves the other sectors empty; a DEM job with
// replicas shows error bars and ± in its summary; a jammed GW angle is shown as jammed (and
// its spike clipped); an unknown job is a not-found page; cancel asks first; every view fits
// a 390 px phone. Screenshots: target/screenshots/ (SHEARLAB_DOC_SCREENSHOTS=1: docs/ too).
import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { readFileSync } from 'node:fs';
import { startServer, startBrowser, api, waitFor, parseCsv, screenshot } from './harness.mjs';

let server;
let browser;
let page;

const shot = (name, on = page) => screenshot(on, name);

before(async () => {
  server = await startServer();
  browser = await startBrowser();
  page = browser.context.pages()[0] || (await browser.context.newPage());
  page.on('pageerror', (e) => console.error('page error:', e.message));
});

after(async () => {
  await browser?.stop();
  await server?.stop();
});

const post = (spec) => api(server.base, '/api/v1/jobs', { method: 'POST', headers: { 'content-type': 'application/json' }, body: JSON.stringify(spec) });

async function finished(spec) {
  const created = await post(spec);
  assert.equal(created.status, 201, created.text);
  const id = created.body.id;
  await waitFor(async () => (await api(server.base, `/api/v1/jobs/${id}`)).body.status === 'succeeded', { timeout: 180000, what: `job ${id}` });
  return id;
}

const once = (make) => {
  let p = null;
  return () => (p ??= make());
};

const gwSweep = once(() => finished({
  kind: 'gw', label: 'GW sweep', phi: 0.45,
  protocol: { theta_deg: [0, 30, 60, 90, 120, 150, 180], strain: 5 }, output: { points: 200, spacing: 'log' },
}));

const demReplicas = once(() => finished({
  kind: 'dem', label: 'DEM, 2 replicas', phi: 0.45,
  protocol: { preshear: { strain: 0.05 }, theta_deg: [0, 90, 180], strain: 0.3 },
  dem: { n: 100, seed: 3, replicas: 2, output_every_strain: 0.02 },
}));

const jammedGw = once(() => finished({
  kind: 'gw', label: 'close to jamming', phi: 0.5795,
  protocol: { theta_deg: [0, 20, 90, 180], strain: 5 }, output: { points: 200 },
}));

/// A cross-rheometer experiment at θ = 90° only: preshear rows before t = 0 (the rotation),
/// then a relaxation with a little deterministic noise (σ ≈ 0.3 % of the steady value), so that
/// the server finds a noise level. F in N, S = 1e-3 m², rate 1/s, η0 = 1 Pa·s: η/η0 = F/1e-3.
const experiment = once(async () => {
  const created = await post({
    kind: 'experiment', label: 'cross rheometer, 90°', phi: 0.45,
    protocol: { preshear: { strain: 2 }, theta_deg: [90], strain: 2, rate: 1 },
    instrument: { plate_area_m2: 1e-3 }, sample: { eta0_pa_s: 1 },
  });
  assert.equal(created.status, 201, created.text);
  const id = created.body.id;
  const noise = (k) => 0.003 * Math.sqrt(3) * 2 * ((Math.abs(Math.sin(k * 12.9898) * 43758.5453) % 1) - 0.5);
  const rows = ['time,F_parallel,F_perp', 's,N,N'];
  for (let k = -200; k <= 200; k++) {
    const t = k / 100;
    const f12 = t < 0 ? 1 : 1 - 0.22 * Math.exp(-t / 0.3);
    const f32 = t < 0 ? 0 : 0.05 * Math.exp(-t / 0.5);
    rows.push(`${t.toFixed(2)},${(f12 + noise(k)).toFixed(6)},${(f32 + noise(k + 1000)).toFixed(6)}`);
  }
  const form = new FormData();
  form.append('file', new Blob([`${rows.join('\n')}\n`], { type: 'text/csv' }), 'theta-90.csv');
  const up = await api(server.base, `/api/v1/jobs/${id}/data`, { method: 'POST', body: form });
  assert.equal(up.status, 201, up.text);
  await waitFor(async () => (await api(server.base, `/api/v1/jobs/${id}`)).body.status === 'succeeded', { what: 'the experiment' });
  return id;
});

const legend = (sel) => page.$$eval(`${sel} .u-legend .u-series`, (s) => s.map((x) => x.querySelector('.u-label')?.textContent ?? ''));
const info = () => page.evaluate(() => window.shearlabView.charts());

test('compare draws the experiment, DEM and GW curves of one θ with error bands, error bars and residuals', async () => {
  const [gw, dem, exp] = [await gwSweep(), await demReplicas(), await experiment()];
  await page.goto(`${server.base}/#/jobs/${dem}`);
  await page.waitForSelector('#compare-job');
  // The job page's Compare button preselects the job.
  await page.click('#compare-job');
  await page.waitForURL(`**/#/compare?job=${dem}`);
  await page.waitForSelector('#cmp-info[data-ready]', { timeout: 60000 });
  assert.equal(await page.inputValue('#cmp-dem'), dem);
  assert.equal(await page.inputValue('#cmp-phi'), '0.45');
  // 90° is the angle all three sources share.
  assert.equal(await page.inputValue('#cmp-theta'), '90');
  assert.equal(await page.inputValue('#cmp-experiment'), exp);
  assert.equal(await page.inputValue('#cmp-gw'), gw);
  await waitFor(async () => (await page.getAttribute('#cmp-curve-info', 'data-sources')) === 'experiment,dem,gw', { what: 'three sources' });
  for (const id of ['#cmp-eta12', '#cmp-eta32']) {
    const labels = await legend(id);
    assert.equal(labels.length, 4, labels.join(' | '));
    assert.ok(labels[1].startsWith('experiment') && labels[2].startsWith('dem') && labels[3].startsWith('gw'), labels.join(' | '));
    // Errors drawn: the experiment's noise band and the DEM's bars (every point of both).
    assert.ok(Number(await page.getAttribute(id, 'data-error-bars')) > 100);
  }
  // Each source's strain range is stated; the DEM (γ ≤ 0.3) ends before the others.
  const caption = await page.textContent('#cmp-curve-info');
  assert.match(caption, /dem “DEM, 2 replicas” \(η12_SS = [^)]*, γ = 0 … 0\.3\)/);
  assert.match(caption, /dem “DEM, 2 replicas” ends at γ = 0\.3[^.]*before the others/);
  // The Vega charts' export menus have names.
  await page.waitForSelector('#features-min details summary[aria-label]', { state: 'attached', timeout: 60000 });
  assert.match(await page.getAttribute('#features-min details summary', 'aria-label'), /^export .* as SVG or PNG$/);
  // Distinct colours per source.
  const strokes = await page.evaluate(() => [...document.querySelectorAll('#cmp-eta12 .u-legend .u-series .u-marker')].slice(1).map((m) => getComputedStyle(m).borderColor));
  assert.equal(new Set(strokes).size, 3, strokes.join(' '));
  // Residuals: the reference (the experiment) as the zero line, DEM and GW against it.
  for (const id of ['#cmp-res12', '#cmp-res32']) {
    const labels = await legend(id);
    assert.deepEqual(labels.slice(1), ['experiment (reference)', 'dem − experiment', 'gw − experiment']);
  }
  // The zero line carries the experiment's noise band, one error per experiment point; each
  // residual carries its own source's error at the reference's strains: the DEM's standard
  // error (its series' eta12_err over its η12_SS) interpolated here from the API's series.
  const expPoints = (await api(server.base, `/api/v1/jobs/${exp}/series?theta_deg=90`)).text.trim().split('\n').length - 1;
  const cmp = (await api(server.base, `/api/v1/compare?phi=0.45&theta_deg=90&experiment=${exp}&dem=${dem}&gw=${gw}&max_points=2000`)).body;
  const demSs = cmp.sources.find((x) => x.kind === 'dem').eta12_ss;
  const demSeries = (await api(server.base, `/api/v1/jobs/${dem}/series?theta_deg=90&format=json`)).body;
  const colOf = (n) => demSeries.columns.findIndex((c) => c.name === n);
  const drawnRes = await page.evaluate(() => window.shearlabView.residuals());
  for (const [key, q] of [['res12', 'eta12'], ['res32', 'eta32']]) {
    const [zero, demRes, gwRes] = drawnRes[key];
    assert.equal(zero.err.filter(Number.isFinite).length, expPoints, `${key}: the experiment's band`);
    assert.equal(gwRes.err, null, `${key}: the model has no error band`);
    const xs = demSeries.rows.map((r) => r[colOf("strain")]);
    const es = demSeries.rows.map((r) => r[colOf(`${q}_err`)] / Math.abs(demSs));
    let banded = 0;
    demRes.x.forEach((g, k) => {
      const j = xs.findIndex((x) => x >= g);
      if (!(g >= xs[0] && g <= xs.at(-1))) return assert.equal(demRes.err[k], null, `${key} γ ${g} outside the DEM`);
      const want = xs[j] === g || j === 0 ? es[j] : es[j - 1] + ((g - xs[j - 1]) / (xs[j] - xs[j - 1])) * (es[j] - es[j - 1]);
      assert.ok(Math.abs(demRes.err[k] - want) <= 1e-9 * want + 1e-15, `${key} γ ${g}: ${demRes.err[k]} vs ${want}`);
      banded += 1;
    });
    assert.ok(banded > 10, `${key}: ${banded} banded residual points`);
  }
  assert.match(await page.textContent('#cmp-curve-info'), /Band on a residual: ± the error of its source/);
  // The drawn curves' CSV: each source's own points divided by its own η12_SS (checked
  // against the series and the comparison's η12_SS), with the DEM's errors; then the residuals
  // exactly as the API's comparison table has them.
  const [download] = await Promise.all([page.waitForEvent('download'), page.click('#cmp-csv-drawn')]);
  const csv = readFileSync(await download.path(), 'utf8').trim().split('\n');
  assert.equal(csv[0], 'series,job_id,strain,eta12,eta12_err,eta32,eta32_err');
  const view = (await api(server.base, `/api/v1/compare?phi=0.45&theta_deg=90&experiment=${exp}&dem=${dem}&gw=${gw}&max_points=2000`)).body;
  const rows = csv.slice(2).map((l) => l.split(','));
  for (const s of view.sources) {
    const mine = rows.filter((r) => r[0] === s.kind);
    const series = parseCsv((await api(server.base, `/api/v1/jobs/${s.job_id}/series?theta_deg=90`)).text);
    assert.equal(mine.length, series.length, s.kind);
    mine.forEach((r, k) => {
      assert.ok(Math.abs(Number(r[3]) * s.eta12_ss - series[k].eta12) <= 1e-9 * Math.abs(series[k].eta12) + 1e-12, `${s.kind} ${r}`);
    });
    if (s.kind !== 'gw') assert.ok(mine.every((r) => Number(r[4]) > 0), `${s.kind} has errors`);
  }
  const res = rows.filter((r) => r[0] === 'dem_minus_experiment');
  const col = view.columns.findIndex((c) => c.name === 'dem_minus_experiment_eta12');
  assert.equal(res.length, view.rows.length);
  res.forEach((r, k) => assert.equal(r[3], view.rows[k][col] === null ? '' : String(view.rows[k][col])));
  assert.match(await page.getAttribute('#cmp-csv-api', 'href'), /format=csv/);
  // The log-γ axis here too.
  await page.check('#cmp-logx');
  await waitFor(async () => (await page.getAttribute('#cmp-eta12', 'data-x-distr')) === 'log', { what: 'log γ' });
  await page.uncheck('#cmp-logx');
  await page.waitForSelector('#compare-map[data-sectors]');
  await shot('compare-curves');
});

test('compare draws several θ at once (Fig. 2(a)): each source at each checked angle it has, over its own η12_SS', async () => {
  const [gw, dem, exp] = [await gwSweep(), await demReplicas(), await experiment()];
  await page.goto(`${server.base}/#/compare?job=${exp}`);
  await page.waitForSelector('#cmp-info[data-ready]', { timeout: 60000 });
  await waitFor(async () => Number(await page.getAttribute('#cmp-panel-info', 'data-series')) > 0, { what: 'the panel' });
  // Checked first: the angles two of the three sources share (DEM and GW: 0, 90, 180).
  const checked = await page.$$eval('#cmp-panel-angles input:checked', (b) => b.map((x) => Number(x.value)));
  assert.deepEqual(checked, [0, 90, 180]);
  let p = await page.evaluate(() => window.shearlabView.panel());
  assert.deepEqual(p.eta12.series, ['experiment θ = 90°', 'DEM θ = 0°', 'DEM θ = 90°', 'DEM θ = 180°', 'GW θ = 0°', 'GW θ = 90°', 'GW θ = 180°']);
  assert.match(await page.textContent('#cmp-panel-info'), /experiment “cross rheometer, 90°” has no 0°, 180°/);
  // 60°: only the GW sweep has it.
  await page.check('#cmp-panel-theta-60');
  await waitFor(async () => Number(await page.getAttribute('#cmp-panel-info', 'data-series')) === 8, { what: 'θ = 60°' });
  p = await page.evaluate(() => window.shearlabView.panel());
  assert.ok(p.eta12.series.includes('GW θ = 60°') && !p.eta12.series.includes('DEM θ = 60°'));
  // What is drawn (the figure read back) is each source's series at that θ over that angle's
  // η12_SS (the experiment's own, the models' summary value), up to the reference's strain.
  const figs = await page.evaluate(() => window.shearlabView.panel().svg.map((t) => window.shearlabView.readFigure(t)));
  const expEnd = (await api(server.base, `/api/v1/jobs/${exp}`)).body.spec.protocol.strain;
  for (const [id, kind] of [[exp, 'experiment'], [dem, 'dem'], [gw, 'gw']]) {
    const sum = (await api(server.base, `/api/v1/jobs/${id}/summary`)).body;
    for (const theta of kind === 'experiment' ? [90] : kind === 'dem' ? [0, 90, 180] : [0, 60, 90, 180]) {
      const own = (sum.accuracy?.angles || []).find((a) => a.theta_deg === theta)?.eta12_ss;
      const ss = Number.isFinite(own) ? own : sum.summary.eta12_ss;
      const rows = parseCsv((await api(server.base, `/api/v1/jobs/${id}/series?theta_deg=${theta}`)).text).filter((r) => r.strain <= expEnd);
      const drawn = figs[0][`${id}|${theta}`];
      assert.ok(drawn, `${kind} θ = ${theta} drawn`);
      assert.equal(drawn.length, rows.length, `${kind} θ = ${theta}: every point up to γ = ${expEnd}`);
      const [lo, hi] = p.eta12.yRange;
      rows.forEach((r, k) => assert.ok(Math.abs(drawn[k][1] - r.eta12 / ss) <= 2e-3 * (hi - lo), `${kind} θ = ${theta} at γ = ${r.strain}: ${drawn[k][1]} vs ${r.eta12 / ss}`));
    }
  }
  await shot('compare-angles');
});

test('an experiment can be smoothed for display only: a centred moving average, said on the chart, the data raw', async () => {
  const exp = await experiment();
  await page.goto(`${server.base}/#/jobs/${exp}`);
  await page.waitForSelector('#summary-table', { timeout: 60000 });
  const raw = parseCsv((await api(server.base, `/api/v1/jobs/${exp}/series?theta_deg=90`)).text);
  const ss = (await api(server.base, `/api/v1/jobs/${exp}/summary`)).body.accuracy.angles.find((a) => a.theta_deg === 90).eta12_ss;
  const drawnAt = async () => (await page.evaluate(() => window.shearlabView.svgs().map((t) => window.shearlabView.readFigure(t))))[0]['|90'];
  const tol = async () => { const [lo, hi] = (await info())[0].yRange; return 2e-3 * (hi - lo); };
  // Unsmoothed: the points as stored.
  let drawn = await drawnAt();
  let t = await tol();
  raw.forEach((r, k) => assert.ok(Math.abs(drawn[k][1] - r.eta12 / ss) < t, `raw at ${k}`));
  await page.selectOption('#curve-smooth', '5');
  await waitFor(async () => /Smoothed for display only: a centred 5-point moving average/.test(await page.textContent('#curve-note')), { what: 'the smoothing note' });
  drawn = await drawnAt();
  t = await tol();
  // Each point the mean of the five around it (fewer, symmetric, at the ends).
  raw.forEach((r, k) => {
    const w = Math.min(2, k, raw.length - 1 - k);
    const mean = raw.slice(k - w, k + w + 1).reduce((a, p) => a + p.eta12, 0) / (2 * w + 1) / ss;
    assert.ok(Math.abs(drawn[k][1] - mean) < t, `smoothed at ${k}: ${drawn[k][1]} vs ${mean}`);
  });
  // It smooths: the point-to-point scatter drops.
  const rough = (ys) => ys.slice(1).reduce((a, y, k) => a + (y - ys[k]) ** 2, 0);
  assert.ok(rough(drawn.map((p) => p[1])) < 0.5 * rough(raw.map((r) => r.eta12 / ss)));
  // The figure says so; the stored series is unchanged.
  const svg = await page.evaluate(() => window.shearlabView.svgs()[0]);
  assert.match(svg, /Smoothed for display/);
  assert.deepEqual(parseCsv((await api(server.base, `/api/v1/jobs/${exp}/series?theta_deg=90`)).text), raw);
  await page.selectOption('#curve-smooth', '1');
});

test('a polar map of a one-angle experiment leaves the other sectors empty, and says so', async () => {
  const exp = await experiment();
  await page.goto(`${server.base}/#/jobs/${exp}`);
  for (const id of ['#polar-eta12', '#polar-eta32']) {
    await page.waitForSelector(`${id}[data-sectors]`, { timeout: 30000 });
    // 90° measured and −90° by symmetry, 40 rings each out to γ = 2; nothing else coloured.
    assert.equal(await page.getAttribute(id, 'data-sectors'), String(2 * 40));
    assert.equal(await page.$$eval(`${id} .sectors_marks path`, (p) => p.length), 2 * 40);
    const empty = JSON.parse(await page.getAttribute(id, 'data-empty'));
    assert.deepEqual(empty, [{ from: -75, to: 75 }, { from: 105, to: 255 }]);
    // The hatched disc underneath, the outline of the mirrored angle, and the key.
    assert.equal(await page.$$eval(`${id} .nodata_marks path`, (p) => p.map((x) => x.getAttribute('fill'))[0]), 'url(#shearlab-hatch)');
    assert.equal(await page.$$eval(`${id} .mirrored_marks path`, (p) => p.length), 1);
    const key = await page.textContent(`${id} .map-key`);
    assert.match(key, /hatched: not measured/);
    assert.match(key, id.includes('32') ? /by symmetry η32\(−θ\) = −η32\(θ\)/ : /by symmetry η12\(−θ\) = η12\(θ\)/);
  }
  // One angle cannot give sine harmonics: said in words.
  assert.match(await page.textContent('#harmonics'), /Not fitted/);
  // The summary: every feature with its ± (from the noise), or in words.
  const cells = await page.$$eval('#summary-table tbody td[data-feature]', (c) => c.map((x) => x.textContent));
  assert.ok(cells.length === 4 && cells.every((c) => /±|not resolved|no minimum/.test(c)), cells.join(' | '));
  // The bands of the noise level on the curves.
  assert.ok(Number(await page.getAttribute('#chart-eta12', 'data-error-bars')) > 100);
  await shot('experiment-polar');
});

test('a DEM job with replicas shows error bars on its curves and ± in its summary', async () => {
  const dem = await demReplicas();
  await page.goto(`${server.base}/#/jobs/${dem}`);
  await page.waitForSelector('#summary-table', { timeout: 60000 });
  const series = parseCsv((await api(server.base, `/api/v1/jobs/${dem}/series`)).text);
  // Every point of the three angles has its error bar on each chart.
  for (const id of ['#chart-eta12', '#chart-eta32']) {
    await waitFor(async () => Number(await page.getAttribute(id, 'data-error-bars')) === series.length, { what: `${id} error bars` });
  }
  const cells = await page.$$eval('#summary-table tbody tr', (r) => r.map((x) => [...x.querySelectorAll('td[data-feature]')].map((c) => [c.dataset.feature, c.textContent])));
  assert.equal(cells.length, 3);
  for (const row of cells) {
    for (const [feature, text] of row) {
      if (feature === 'gamma_min' || feature === 'eta12_min_ratio') {
        // A minimum is either there with its ± or said not to be (the strain of a minimum
        // has no error from the point errors alone unless the summary gives one), or it is
        // said in words not to be resolved (the summary's `unresolved` reason).
        assert.match(text, feature === 'gamma_min' ? /±|no minimum|no error given|^not resolved|^\d/ : /±|no minimum/, `${feature}: ${text}`);
      } else {
        assert.match(text, /±/, `${feature}: ${text}`);
      }
    }
  }
  // Each ± is the point error at the feature's strain over η12_SS (the summary has none yet,
  // or its own): η32(0⁺) at 90° against the first point's eta32_err.
  const body = (await api(server.base, `/api/v1/jobs/${dem}/summary`)).body;
  const at90 = cells[1].find(([f]) => f === 'eta32_0_ratio')[1];
  const shown = Number(at90.match(/±\s*([0-9.eE+-]+)/)[1]);
  const first = series.find((p) => p.theta_deg === 90);
  const csv = (await api(server.base, `/api/v1/jobs/${dem}/series?theta_deg=90`)).text.split('\n');
  const errCol = csv[0].split(',').indexOf('eta32_err');
  const err = Number(csv[1].split(',')[errCol]);
  const own = body.summary.angles[1].eta32_0_ratio_err;
  const expected = Number.isFinite(own) ? own : err / body.summary.eta12_ss;
  assert.ok(first && Math.abs(shown - expected) <= 0.05 * expected, `${shown} vs ${expected}`);
  // The jobs list says what tells this run apart: N, μ, replicas, γp and the strain, as its spec.
  const spec = (await api(server.base, `/api/v1/jobs/${dem}`)).body.spec;
  await page.goto(`${server.base}/#/`);
  const setup = await page.textContent(`#jobs-table tr[data-job="${dem}"] td[data-col="setup"]`, { timeout: 30000 });
  assert.equal(setup, `N = 100, μ = ${spec.dem.mu}, 2 replicas, γp = 0.05, γ = 0.3`);
  await page.goto(`${server.base}/#/jobs/${dem}`);
  await page.waitForSelector('#summary-table', { timeout: 60000 });
  // The DEM points are drawn as points (no line), errors as bars.
  assert.match(await page.textContent('#curve-note'), /error bars/);
  // The first usable strain is marked, and the γ = 0 points (the instant of the turn) set no
  // y range: the range is that of every other point ± its error over η12_SS, padded by 6 %.
  const drawn = await info();
  const head = csv[0].split(',');
  const all = (await api(server.base, `/api/v1/jobs/${dem}/series`)).text.trim().split('\n').slice(1).map((l) => l.split(','));
  for (const [k, q] of [[0, 'eta12'], [1, 'eta32']]) {
    assert.deepEqual(drawn[k].marks.map((m) => m.x), [0.02]);
    assert.ok(drawn[k].zeroApart);
    const [iq, ie, is] = [q, `${q}_err`, 'strain'].map((n) => head.indexOf(n));
    const ss = body.summary.eta12_ss;
    const lo = Math.min(...all.filter((r) => Number(r[is]) > 0).map((r) => (Number(r[iq]) - Math.abs(Number(r[ie]) || 0)) / ss));
    const hi = Math.max(...all.filter((r) => Number(r[is]) > 0).map((r) => (Number(r[iq]) + Math.abs(Number(r[ie]) || 0)) / ss));
    const pad = 0.06 * (hi - lo);
    assert.ok(Math.abs(drawn[k].yRange[0] - (lo - pad)) < 1e-9 && Math.abs(drawn[k].yRange[1] - (hi + pad)) < 1e-9, `${q}: ${drawn[k].yRange} vs ${[lo - pad, hi + pad]}`);
  }
  assert.match(await page.textContent('#chart-eta12 .chart-note'), /○ at γ = 0: the stress at the instant of the turn/);
  await page.waitForSelector('#job-features-eta32 .mark-symbol path');
  await shot('job-view-dem');
});

test('a GW value zero by symmetry is printed as 0, not as its rounding', async () => {
  const gw = await gwSweep();
  await page.goto(`${server.base}/#/jobs/${gw}`);
  await page.waitForSelector('#summary-table', { timeout: 60000 });
  const angles = (await api(server.base, `/api/v1/jobs/${gw}/summary`)).body.summary.angles;
  for (const theta of [0, 180]) {
    const v = angles.find((a) => a.theta_deg === theta).eta32_0_ratio;
    assert.ok(Math.abs(v) < 1e-12, `η32(0⁺) at ${theta}°: ${v}`);
    assert.equal(await page.textContent(`#summary-table tr[data-theta="${theta}"] td[data-feature="eta32_0_ratio"]`), '0 (by symmetry)');
  }
  // Elsewhere the value as computed.
  const at90 = angles.find((a) => a.theta_deg === 90).eta32_0_ratio;
  assert.ok(Math.abs(Number(await page.textContent('#summary-table tr[data-theta="90"] td[data-feature="eta32_0_ratio"]')) - at90) < 1e-3 * at90);
  // Features against θ keep every angle: the ones the table calls "no minimum" or "not
  // resolved" are open markers at the summary's raw value, and the θ axis spans all angles.
  await page.waitForSelector('#job-features-min[data-open]', { timeout: 60000 });
  const open = JSON.parse(await page.getAttribute('#job-features-min', 'data-open'));
  const cells = await page.$$eval('#summary-table tbody tr', (r) => r.map((x) => [Number(x.dataset.theta), x.querySelector('td[data-feature="eta12_min_ratio"]').textContent]));
  const notNumbers = cells.filter(([t, text]) => /^no minimum|^not resolved/.test(text) && Number.isFinite(angles.find((a) => a.theta_deg === t).eta12_min_ratio)).map(([t]) => t);
  assert.ok(notNumbers.length >= 1, `the 0°/180° turns have no η12 minimum: ${cells.map((c) => c.join(' ')).join(' | ')}`);
  assert.deepEqual(open.map((o) => o[0]), notNumbers);
  for (const [theta, value, why] of open) {
    const a = angles.find((x) => x.theta_deg === theta);
    assert.ok(Math.abs(value - a.eta12_min_ratio) <= 1e-12 * Math.abs(a.eta12_min_ratio), `θ ${theta}: ${value} vs ${a.eta12_min_ratio}`);
    assert.match(why, /no minimum|not resolved/);
  }
  assert.equal(await page.$$eval('#job-features-min .open_marks path', (p) => p.length), open.length);
  const domain = JSON.parse(await page.getAttribute('#job-features-min', 'data-theta-domain'));
  assert.ok(domain[0] <= 0 && domain[1] >= 180, `θ axis ${domain}`);
  await page.setViewportSize({ width: 1440, height: 900 });
  await screenshot(page, 'features-open-markers', page.locator('#job-features-min'));
  await page.setViewportSize({ width: 390, height: 844 });
  await page.waitForTimeout(300);
  await screenshot(page, 'features-open-markers-narrow', page.locator('#job-features-min'));
  await page.setViewportSize({ width: 1280, height: 800 });
});

test('a jammed GW angle is shown as jammed, its spike clipped, and the harmonics warn', async () => {
  const id = await jammedGw();
  await page.goto(`${server.base}/#/jobs/${id}`);
  await page.waitForSelector('#summary-table', { timeout: 60000 });
  const status = await page.$eval('#job-status .status', (s) => [s.className, s.textContent]);
  assert.ok(!status[0].includes('s-succeeded') && status[0].includes('s-partial'), status[0]);
  assert.equal(status[1], 'succeeded, 3 of 4 angles jammed');
  const labels = await legend('#chart-eta12');
  assert.ok(labels.some((l) => /θ = 20° \(jammed at γ = 0\.7/.test(l)), labels.join(' | '));
  assert.ok(!labels.some((l) => /θ = 0° \(jammed/.test(l)));
  assert.equal(await page.$$eval('#summary-table tr.jammed', (r) => r.length), 3);
  // The spike towards each jam is left out of the y range (η12/η12_SS reaches 190 at 20°).
  const [c12] = await info();
  assert.ok(c12.clipped.length === 3 && c12.yRange[1] < 5, JSON.stringify(c12));
  assert.match(await page.textContent('#chart-eta12 .chart-note'), /clipped/);
  await page.check('#curve-fully');
  await waitFor(async () => (await info())[0].clipped.length === 0, { what: 'the full range' });
  assert.ok((await info())[0].yRange[1] > 100);
  await page.uncheck('#curve-fully');
  // Two angles strictly between 0° and 180°: the harmonics fit is exact, and says so.
  assert.match(await page.textContent('#harmonics-note'), /Warning: fitted from 2 angles/);
  await shot('job-view-jammed');
  // The jobs list says it too.
  await page.goto(`${server.base}/#/`);
  await page.waitForSelector(`tr[data-job="${id}"] .s-partial`);
});

test('overlaying another job draws its shared angles too, dotted, in the same θ colours; its picker adds the others', async () => {
  const [gw, jam] = [await gwSweep(), await jammedGw()];
  await page.goto(`${server.base}/#/jobs/${gw}`);
  await page.waitForSelector('#summary-table', { timeout: 60000 });
  await page.waitForSelector(`#overlay-job option[value="${jam}"]`, { state: 'attached' });
  await page.selectOption('#overlay-job', jam);
  // 0°, 90° and 180° are in both jobs; the overlay's 20° waits for its picker.
  await waitFor(async () => (await legend('#chart-eta12')).length === 1 + 7 + 3, { what: 'the overlay' });
  let labels = await legend('#chart-eta12');
  assert.ok(labels.some((l) => l.startsWith('close to jamming: θ = 90°')), labels.join(' | '));
  assert.ok(!labels.some((l) => l.startsWith('close to jamming: θ = 20°')), labels.join(' | '));
  await page.click('#angles-overlay-0 summary');
  await page.check('#angles-overlay-0 input[data-key="20"]');
  await waitFor(async () => (await legend('#chart-eta12')).length === 1 + 7 + 4, { what: 'the overlay’s 20°' });
  labels = await legend('#chart-eta12');
  assert.ok(labels.some((l) => l.startsWith('close to jamming: θ = 20°')), labels.join(' | '));
  // θ = 90° has one colour in both jobs.
  const colours = await page.evaluate(() => Object.fromEntries([...document.querySelectorAll('#chart-eta12 .u-legend .u-series')].map((s) => [s.querySelector('.u-label').textContent, getComputedStyle(s.querySelector('.u-marker')).borderColor])));
  const own = Object.entries(colours).find(([k]) => k.startsWith('θ = 90°'))[1];
  const other = Object.entries(colours).find(([k]) => k.startsWith('close to jamming: θ = 90°'))[1];
  assert.equal(own, other);
});

test('an unknown job id is a not-found page, not the job layout', async () => {
  await page.goto(`${server.base}/#/jobs/00000000-0000-0000-0000-000000000000`);
  await page.waitForSelector('#job-not-found');
  assert.match(await page.textContent('#job-not-found'), /no job with id/i);
  assert.equal(await page.$('#chart-eta12'), null);
  assert.equal(await page.$('#downloads'), null);
});

test('every view fits a 390 px phone: no sideways scrolling, maps and colour bars on screen', async () => {
  const [gw, dem, exp, jam] = [await gwSweep(), await demReplicas(), await experiment(), await jammedGw()];
  await page.setViewportSize({ width: 390, height: 844 });
  const views = [
    ['#/', '#jobs-table tbody tr'],
    ['#/new', '#submit-job'],
    [`#/jobs/${gw}`, '#polar-eta32[data-sectors]'],
    [`#/jobs/${dem}`, '#polar-eta32[data-sectors]'],
    [`#/jobs/${exp}`, '#polar-eta32[data-sectors]'],
    [`#/jobs/${jam}`, '#polar-eta32[data-sectors]'],
    [`#/compare?job=${exp}`, '#features-eta32 .mark-symbol'],
    [`#/upload?job=${exp}`, '#upload-files'],
    ['#/jobs/nope', '#job-not-found'],
  ];
  try {
    for (const [hash, ready] of views) {
      await page.goto(`${server.base}/${hash}`);
      await page.waitForSelector(ready, { timeout: 60000, state: 'attached' });
      await page.waitForTimeout(400);
      const m = await page.evaluate(() => {
        const d = document.documentElement;
        const inner = [...document.querySelectorAll('.polar, .chart, .wide-chart, .card')]
          .filter((e) => e.scrollWidth > e.clientWidth + 1)
          .map((e) => `${e.id || e.className}: ${e.scrollWidth} > ${e.clientWidth}`);
        // A table wider than the screen scrolls in its box, and says so.
        const silent = [...document.querySelectorAll('.table-wrap')]
          .filter((w) => w.scrollWidth > w.clientWidth + 1)
          .filter((w) => !w.classList.contains('overflowing') || getComputedStyle(w, '::before').content.indexOf('scroll sideways') < 0)
          .map((w) => w.querySelector('table')?.id || w.querySelector('table')?.className);
        return { scroll: d.scrollWidth, client: d.clientWidth, inner, silent };
      });
      assert.ok(m.scroll <= m.client, `${hash}: the page is ${m.scroll} px wide in a ${m.client} px window`);
      assert.deepEqual(m.inner, [], `${hash}: boxes wider than their content area`);
      assert.deepEqual(m.silent, [], `${hash}: a table scrolls without a hint`);
      if (hash === `#/jobs/${gw}`) await shot('job-view-narrow');
      if (hash.startsWith('#/compare')) await shot('compare-narrow');
    }
  } finally {
    await page.setViewportSize({ width: 1280, height: 800 });
  }
});

test('a DEM job says what it does during its preshear, and cancel asks first', async () => {
  const created = await post({
    kind: 'dem', label: 'long preshear', phi: 0.45,
    protocol: { preshear: { strain: 20 }, theta_deg: [0], strain: 1 },
    dem: { n: 100, seed: 5, output_every_strain: 0.05 },
  });
  assert.equal(created.status, 201, created.text);
  const id = created.body.id;
  await page.goto(`${server.base}/#/jobs/${id}`);
  await waitFor(async () => /Preshearing/.test(await page.textContent('#job-phase')), { timeout: 60000, what: 'the preshear phase' });
  await waitFor(async () => /No points yet/.test(await page.textContent('#stream-info')), { what: 'the empty state of the stream' });
  const text = await page.textContent('main');
  assert.ok(!/last seq|-1\b|"steady"|\{"strain"/.test(text), 'no raw sequence numbers or JSON in the page');
  assert.match(text, /γ = 20 of shear from rest/);
  await page.click('#cancel-job');
  await page.waitForSelector('#cancel-confirm');
  assert.notEqual((await api(server.base, `/api/v1/jobs/${id}`)).body.status, 'cancel_requested', 'nothing is cancelled before the confirmation');
  await page.click('#cancel-keep');
  await page.waitForSelector('#cancel-job');
  assert.equal((await api(server.base, `/api/v1/jobs/${id}`)).body.status, 'running');
  await page.click('#cancel-job');
  await page.click('#cancel-confirm');
  await waitFor(async () => ['cancel_requested', 'cancelled'].includes((await api(server.base, `/api/v1/jobs/${id}`)).body.status), { what: 'the cancel' });
  await waitFor(async () => (await api(server.base, `/api/v1/jobs/${id}`)).body.status === 'cancelled', { timeout: 120000, what: 'the job to stop' });
});
