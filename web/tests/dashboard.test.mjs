// The dashboard in a real Chromium against a real `shearlab serve`: form errors next to their
// field, a GW sweep submitted through the form streaming into the charts, polar maps with the
// sector count the symmetries imply, downloads equal to the API's, a reload in the middle of a
// running simulation resuming without gaps or duplicates, the compare view, the jobs list
// following the events stream. The paper's terms, uncertainty, honest polar maps and the phone
// layout are in paper.test.mjs. Screenshots: target/screenshots/.
import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { readFileSync } from 'node:fs';
import { startServer, startBrowser, api, waitFor, parseCsv, screenshot } from './harness.mjs';

let server;
let browser;
let page;
let gwJob;
let demJob;
// Every Content-Security-Policy violation the pages report (Chromium logs each as a console
// error): the last test asserts there was none.
const cspViolations = [];

const shot = (name, on = page) => screenshot(on, name);

before(async () => {
  server = await startServer();
  browser = await startBrowser();
  page = browser.context.pages()[0] || (await browser.context.newPage());
  page.on('pageerror', (e) => console.error('page error:', e.message));
  page.on('console', (m) => {
    if (m.type() === 'error' && /Content Security Policy/i.test(m.text())) cspViolations.push(m.text());
  });
});

after(async () => {
  await browser?.stop();
  await server?.stop();
});

const ANGLES = [0, 30, 60, 90, 120, 150, 180];
const POINTS = 400;
const RINGS = 40;
const DEM_SPEC = {
  kind: 'dem', label: 'browser test DEM', phi: 0.45,
  // Long enough to be still running after a reload and a drop with the faster DEM
  // engine (compact pair blocks: 0.6 strain finished before the drop; session 9's faster
  // step: 2 strain did too).
  protocol: { preshear: { strain: 0.05 }, theta_deg: [0, 90, 180], strain: 4 },
  dem: { n: 100, seed: 3, output_every_strain: 0.01 },
};

// Each test can run alone (`npm test -- --test-name-pattern=…`): a test that needs the GW sweep
// or the DEM job an earlier test makes through the page submits the same job by the API when
// that test did not run, and waits for it.
async function submitAndWait(spec) {
  const created = await api(server.base, '/api/v1/jobs', { method: 'POST', headers: { 'content-type': 'application/json' }, body: JSON.stringify(spec) });
  assert.equal(created.status, 201, created.text);
  const id = created.body.id;
  await waitFor(async () => (await api(server.base, `/api/v1/jobs/${id}`)).body.status === 'succeeded', { timeout: 180000, what: `job ${id}` });
  return id;
}

async function theGwSweep() {
  gwJob ??= await submitAndWait({
    kind: 'gw', label: 'browser test sweep', phi: 0.45,
    protocol: { theta_deg: ANGLES, strain: 5 }, output: { points: POINTS, spacing: 'log' },
  });
  return gwJob;
}

async function theDemJob() {
  demJob ??= await submitAndWait(DEM_SPEC);
  return demJob;
}

test('the dashboard is served by the binary itself', async () => {
  const index = await api(server.base, '/');
  assert.equal(index.status, 200);
  assert.match(index.headers.get('content-type'), /text\/html/);
  const script = index.text.match(/src="(\/assets\/[^"]+\.js)"/);
  assert.ok(script, 'index.html loads a bundled script');
  const js = await api(server.base, script[1]);
  assert.equal(js.status, 200);
  assert.match(js.headers.get('content-type'), /javascript/);
  // API paths stay problem+json, not the page.
  const missing = await api(server.base, '/api/v1/nothing');
  assert.equal(missing.status, 404);
  assert.match(missing.headers.get('content-type'), /problem\+json/);
});

test('an invalid value is shown next to its field, from the form and from the server', async () => {
  await page.goto(`${server.base}/#/new`);
  await page.fill('#field-gw-beta', 'abc');
  let posted = false;
  // (The form's cost estimate posts to /api/v1/estimate as it is typed: not a submission.)
  const onRequest = (r) => { if (r.method() === 'POST' && r.url().endsWith('/api/v1/jobs')) posted = true; };
  page.on('request', onRequest);
  await page.click('#submit-job');
  await page.waitForSelector('#field-gw-beta-error:not(:empty)');
  assert.match(await page.textContent('#field-gw-beta-error'), /not a number/);
  assert.equal(posted, false, 'an unreadable number is caught before sending');
  page.off('request', onRequest);

  await page.fill('#field-gw-beta', '');
  await page.fill('#field-phi', '0.7');
  // Keyboard: Enter in a field submits the form.
  const answer = page.waitForResponse((r) => r.url().endsWith('/api/v1/jobs') && r.request().method() === 'POST');
  await page.focus('#field-phi');
  await page.keyboard.press('Enter');
  const res = await answer;
  assert.equal(res.status(), 422);
  const problem = await res.json();
  const phiError = problem.errors.find((e) => e.field === 'phi');
  assert.ok(phiError, 'the server names the field phi');
  await page.waitForSelector('#field-phi-error:not(:empty)');
  const shown = await page.textContent('#field-phi-error');
  assert.ok(shown.includes(phiError.message), `shown: ${shown}`);
  assert.equal(await page.getAttribute('#field-phi', 'aria-invalid'), 'true');
  assert.equal(await page.evaluate(() => document.activeElement?.id), 'field-phi', 'focus moves to the field');
  await shot('new-job-form');
});

test('a GW sweep submitted through the form streams into the charts; maps and summary follow', async () => {
  await page.goto(`${server.base}/#/new`);
  await page.fill('#field-label', 'browser test sweep');
  await page.fill('#field-phi', '0.45');
  await page.fill('#field-protocol-theta_deg', '0:180:30');
  await page.fill('#field-protocol-strain', '5');
  await page.fill('#field-output-points', String(POINTS));
  // Log strain spacing is the form's default for GW.
  assert.equal(await page.inputValue('#field-output-spacing'), 'log');
  const frames = [];
  page.on('websocket', (ws) => ws.on('framereceived', (f) => frames.push(JSON.parse(f.payload))));
  const created = page.waitForResponse((r) => r.url().endsWith('/api/v1/jobs') && r.request().method() === 'POST');
  await page.click('#submit-job');
  const res = await created;
  assert.equal(res.status(), 201);
  gwJob = (await res.json()).id;
  await page.waitForURL(`**/#/jobs/${gwJob}`);
  await page.waitForSelector('#chart-eta12[data-complete="true"]', { timeout: 60000 });

  const expected = ANGLES.length * (POINTS + 1);
  const job = (await api(server.base, `/api/v1/jobs/${gwJob}`)).body;
  assert.equal(job.status, 'succeeded');
  assert.equal(job.points, expected);
  assert.equal(job.spec.output.spacing, 'log');
  // A log grid: the strains after the first grow by one ratio (not one step).
  const strains90 = parseCsv((await api(server.base, `/api/v1/jobs/${gwJob}/series?theta_deg=90`)).text).map((p) => p.strain).filter((g) => g > 0);
  const ratios = strains90.slice(1).map((g, k) => g / strains90[k]);
  assert.ok(ratios.every((r) => Math.abs(r / ratios[0] - 1) < 1e-6), `ratios ${ratios[0]} … ${ratios.at(-1)}`);
  // Every point came over the WebSocket once, in sequence order, then the final status.
  const seqs = frames.filter((f) => f.type === 'points').flatMap((f) => f.points.map((p) => p.seq));
  assert.deepEqual(seqs, [...Array(expected).keys()]);
  assert.equal(frames.at(-1).type, 'status');
  assert.equal(await page.getAttribute('#chart-eta12', 'data-points'), String(expected));
  assert.equal(await page.getAttribute('#chart-eta12', 'data-duplicates'), '0');
  // uPlot drew one line per angle on each chart, with the units on the axes.
  for (const id of ['#chart-eta12', '#chart-eta32']) {
    const legend = await page.$$eval(`${id} .u-legend .u-series`, (s) => s.length);
    assert.equal(legend, ANGLES.length + 1);
  }
  // In the paper's terms by default: η / η12_SS, once the summary gives η12_SS.
  await page.waitForSelector('#summary-table');
  await waitFor(async () => (await page.evaluate(() => window.shearlabView.axes()))[0][1] === 'η12 / η12_SS (1)', { what: 'η12_SS axes' });
  assert.deepEqual(await page.evaluate(() => window.shearlabView.axes()), [
    ['strain γ since the rotation (1)', 'η12 / η12_SS (1)'],
    ['strain γ since the rotation (1)', 'η32 / η12_SS (1)'],
  ]);
  const ss = (await api(server.base, `/api/v1/jobs/${gwJob}/summary`)).body.summary.eta12_ss;
  // θ = 0 stays in the steady state: η12/η12_SS = 1 there, so the range holds 1 and not η12_SS.
  const [r12] = (await page.evaluate(() => window.shearlabView.charts())).map((c) => c.yRange);
  assert.ok(r12[0] < 1 && r12[1] > 1 && r12[1] < 1.5, `η12/η12_SS range ${r12}`);
  // The η/η0 toggle: the same curves times η12_SS.
  await page.selectOption('#curve-norm', 'eta0');
  await waitFor(async () => (await page.evaluate(() => window.shearlabView.axes()))[0][1] === 'η12 / η0', { what: 'η0 axes' });
  const [r0] = (await page.evaluate(() => window.shearlabView.charts())).map((c) => c.yRange);
  assert.ok(Math.abs(r0[1] / r12[1] - ss) < 1e-6 * ss, `η0 range ${r0} = η12_SS ${ss} × ${r12}`);
  // The log-γ axis: a logarithmic strain scale, named so on the axis.
  await page.check('#curve-logx');
  await waitFor(async () => (await page.evaluate(() => window.shearlabView.charts()))[0].xDistr === 3, { what: 'log axis' });
  assert.deepEqual((await page.evaluate(() => window.shearlabView.axes()))[1], ['strain γ since the rotation (1), log scale', 'η32 / η0']);
  assert.equal(await page.getAttribute('#chart-eta12', 'data-x-distr'), 'log');
  await page.uncheck('#curve-logx');
  await page.selectOption('#curve-norm', 'ss');

  // Polar maps: 0 and 180 are their own mirrors, 30…150 gain −30…−150 by symmetry, so
  // 12 angles × 40 rings, each an arc mark; a 30° sweep tiles the disc (nothing empty), and
  // the five mirrored angles are outlined. Out to γ = 2 by default (the transient).
  const sectors = 12 * RINGS;
  for (const id of ['#polar-eta12', '#polar-eta32']) {
    await page.waitForSelector(`${id}[data-sectors]`, { timeout: 30000 });
    assert.equal(await page.getAttribute(id, 'data-sectors'), String(sectors));
    const arcs = await page.$$eval(`${id} .sectors_marks path`, (p) => p.length);
    assert.equal(arcs, sectors);
    assert.equal(await page.getAttribute(id, 'data-empty'), '[]');
    assert.equal(await page.$$eval(`${id} .mirrored_marks path`, (p) => p.length), 5);
    assert.ok((await page.textContent(id)).includes('γ 2'));
  }
  // Zoom on the transient: 10 rings out to γ = 1, from the keyboard.
  await page.selectOption('#polar-rings', '10');
  await page.fill('#polar-strain', '1');
  await page.press('#polar-strain', 'Enter');
  await waitFor(async () => (await page.getAttribute('#polar-eta32', 'data-sectors')) === String(12 * 10), { what: 'zoomed maps' });
  assert.equal(await page.$$eval('#polar-eta12 .sectors_marks path', (p) => p.length), 12 * 10);
  assert.ok((await page.textContent('#polar-eta12')).includes('γ 1'));
  // Summary table: one row per angle, the API's numbers.
  const summary = (await api(server.base, `/api/v1/jobs/${gwJob}/summary`)).body.summary;
  const rows = await page.$$eval('#summary-table tbody tr', (r) => r.map((x) => [...x.cells].map((c) => c.textContent)));
  assert.equal(rows.length, ANGLES.length);
  const at90 = summary.angles.find((a) => a.theta_deg === 90);
  const row90 = rows.find((r) => r[0] === '90');
  assert.ok(Math.abs(Number(row90[1]) - at90.eta12_min_ratio) < 1e-3 * at90.eta12_min_ratio);
  await page.waitForSelector('#harmonics .mark-line');
  // The harmonics carry bands of ± their standard errors: the drawn band is the summary's
  // amplitude ± error, and the error at one strain is recomputed here from the series by the
  // normal equations of η32(θ) = a1 sin θ + a2 sin 2θ (s² = RSS/(n − 2)).
  await page.waitForSelector('#harmonics .mark-area');
  const band = JSON.parse(await page.getAttribute('#harmonics', 'data-band'));
  const harm = summary.harmonics;
  assert.equal(band.length, 2 * harm.filter((h) => Number.isFinite(h.sin1_ratio_err)).length);
  for (const [series, strain, lo, hi] of band) {
    const h = harm.find((x) => x.strain === strain);
    const n = series.startsWith('a1') ? 1 : 2;
    const [v, e] = [h[`sin${n}_ratio`], h[`sin${n}_ratio_err`]];
    assert.ok(Math.abs(lo - (v - e)) < 1e-12 && Math.abs(hi - (v + e)) < 1e-12, `${series} γ ${strain}`);
  }
  const csvAll = parseCsv((await api(server.base, `/api/v1/jobs/${gwJob}/series`)).text);
  const mid = harm[Math.floor(harm.length / 2)];
  const at = csvAll.filter((p) => Math.abs(p.strain - mid.strain) <= 1e-12 * mid.strain);
  assert.equal(at.length, ANGLES.length);
  let [s11, s12, s22, r1, r2] = [0, 0, 0, 0, 0];
  const rowsLs = at.map((p) => { const t = (p.theta_deg * Math.PI) / 180; return [Math.sin(t), Math.sin(2 * t), p.eta32]; });
  for (const [u, w, y] of rowsLs) { s11 += u * u; s12 += u * w; s22 += w * w; r1 += u * y; r2 += w * y; }
  const det = s11 * s22 - s12 * s12;
  const [a1, a2] = [(r1 * s22 - r2 * s12) / det, (s11 * r2 - s12 * r1) / det];
  const rss = rowsLs.reduce((acc, [u, w, y]) => acc + (y - a1 * u - a2 * w) ** 2, 0);
  const e1 = Math.sqrt((rss / (rowsLs.length - 2)) * s22 / det) / Math.abs(summary.eta12_ss);
  assert.ok(Math.abs(mid.sin1_ratio_err - e1) <= 1e-6 * e1 + 1e-14, `${mid.sin1_ratio_err} vs ${e1}`);
  assert.match(await page.textContent('#harmonics-note'), /Bands: ± one standard error/);
  await shot('job-view');
});

test('downloads are the API resources at full resolution', async () => {
  await theGwSweep();
  await page.goto(`${server.base}/#/jobs/${gwJob}`);
  await page.waitForSelector('#chart-eta12[data-complete="true"]', { timeout: 60000 });
  const get = async (text) => {
    const [download] = await Promise.all([page.waitForEvent('download'), page.click(`#downloads a:text-is("${text}")`)]);
    return readFileSync(await download.path(), 'utf8');
  };
  const csv = await get('Series, CSV');
  const direct = await api(server.base, `/api/v1/jobs/${gwJob}/series`);
  assert.equal(csv, direct.text);
  assert.ok(csv.startsWith('theta_deg,strain,eta12,eta32,eta12_h,eta12_c,eta32_h,eta32_c,xi'));
  assert.equal(parseCsv(csv).length, ANGLES.length * (POINTS + 1));
  const json = JSON.parse(await get('Series, JSON (columns with units)'));
  assert.equal(json.rows.length, ANGLES.length * (POINTS + 1));
  assert.equal(json.columns.find((c) => c.name === 'eta12').unit, 'eta0');
  const svg = await get('Figure polar-eta12.svg');
  assert.ok(svg.includes('<svg'));
  assert.equal((svg.match(/<polygon/g) || []).length, 12 * RINGS);
  const lines = await get('Figure eta32.svg');
  assert.equal((lines.match(/<polyline/g) || []).length >= ANGLES.length, true);
});

test('a reload while a simulation runs resumes the curves without gaps or duplicates', async () => {
  const created = await api(server.base, '/api/v1/jobs', { method: 'POST', headers: { 'content-type': 'application/json' }, body: JSON.stringify(DEM_SPEC) });
  assert.equal(created.status, 201);
  demJob = created.body.id;
  await page.goto(`${server.base}/#/jobs/${demJob}`);
  // Some points, but not all: the job is still running.
  const before = await waitFor(async () => {
    const n = Number(await page.getAttribute('#chart-eta12', 'data-points'));
    return n >= 8 ? n : 0;
  }, { timeout: 90000, what: 'first DEM points' });
  assert.equal(await page.getAttribute('#chart-eta12', 'data-complete'), null, 'still running at the reload');
  // Meanwhile, in another tab, the jobs list shows it running (from the events stream).
  const list = await browser.context.newPage();
  await list.goto(`${server.base}/#/`);
  await list.waitForSelector(`tr[data-job="${demJob}"][data-status="running"]`);
  // Its points count moves while it runs.
  const cell = `tr[data-job="${demJob}"] td[data-col="points"]`;
  const first = Number(await list.textContent(cell));
  await list.waitForFunction(([sel, n]) => Number(document.querySelector(sel)?.textContent) > n, [cell, first], { timeout: 20000 });
  await shot('jobs-list', list);
  await list.close();
  const sockets = [];
  page.on('websocket', (ws) => sockets.push(ws.url()));
  await page.reload();
  // Then a dropped connection (not a reload) while points still arrive: the page reconnects
  // from the last point it holds.
  const dropAt = await waitFor(async () => {
    const n = Number(await page.getAttribute('#chart-eta12', 'data-points'));
    return n >= before + 4 ? n : 0;
  }, { timeout: 90000, what: 'points after the reload' });
  assert.equal(await page.getAttribute('#chart-eta12', 'data-complete'), null, 'still running at the drop');
  const lastBeforeDrop = await page.evaluate(() => {
    const { live } = window.shearlabView;
    live.ws.close();
    return live.last;
  });
  assert.ok(lastBeforeDrop >= dropAt - 1);
  await page.waitForSelector('#chart-eta12[data-complete="true"]', { timeout: 120000 });
  assert.equal(sockets.length, 2, sockets.join(' '));
  const reconnectedAfter = Number(new URL(sockets[1]).searchParams.get('after_seq'));
  assert.ok(reconnectedAfter >= lastBeforeDrop, `${reconnectedAfter} < ${lastBeforeDrop}`);
  assert.equal(await page.getAttribute('#chart-eta12', 'data-resumed-from'), String(reconnectedAfter));
  // The reloaded page resumed from its cached points, by sequence number.
  const resumed = Number(new URL(sockets[0]).searchParams.get('after_seq'));
  assert.ok(resumed >= before - 1, `after_seq = ${resumed}: the cache held what was shown`);
  assert.equal(await page.getAttribute('#chart-eta12', 'data-from-cache'), String(resumed + 1));
  assert.equal(await page.getAttribute('#chart-eta12', 'data-duplicates'), '0');
  assert.equal(await page.getAttribute('#chart-eta12', 'data-gaps'), '0');
  const held = await page.evaluate(() => window.shearlabView.points());
  const series = parseCsv((await api(server.base, `/api/v1/jobs/${demJob}/series`)).text);
  assert.equal(held.length, series.length);
  held.forEach((p, k) => {
    assert.equal(p[0], k, 'sequence numbers 0..N-1, each once');
    const s = series[k];
    assert.deepEqual([p[1], p[2], p[3], p[4]], [s.theta_deg, s.strain, s.eta12, s.eta32]);
  });
  const job = (await api(server.base, `/api/v1/jobs/${demJob}`)).body;
  assert.equal(job.points, held.length);
  assert.ok(resumed < job.points - 1, `the reload resumed mid-run (after_seq ${resumed} of ${job.points})`);
});

test('a simulation\'s preshear is drawn with the window of η12_SS, and the charts are in η/η12_SS as soon as it is done', async () => {
  // Issue 33 item 7: 20 preshear outputs (γp = 0.01 … 0.2), then a long branch so the job
  // still runs when its preshear is drawn.
  const spec = { ...DEM_SPEC, label: 'browser test preshear', protocol: { ...DEM_SPEC.protocol, preshear: { strain: 0.2 } }, dem: { ...DEM_SPEC.dem, seed: 7 } };
  const created = await api(server.base, '/api/v1/jobs?dedup=false', { method: 'POST', headers: { 'content-type': 'application/json' }, body: JSON.stringify(spec) });
  assert.equal(created.status, 201, created.text);
  const id = created.body.id;
  await page.goto(`${server.base}/#/jobs/${id}`);
  await page.waitForSelector('#chart-preshear[data-outputs]', { timeout: 120000 });
  // Drawn while the job runs: no summary yet, and the curves already divided by the
  // preshear's η12_SS.
  assert.equal(await page.$('#summary-table'), null, 'the preshear was drawn before the job ended');
  const pre = (await api(server.base, `/api/v1/jobs/${id}/preshear`)).body;
  assert.equal(pre.strain.length, 20);
  assert.ok(Math.abs(pre.strain[19] - 0.2) < 1e-12);
  // η12_SS is the mean of the last quarter (5 outputs) of the preshear, the window drawn.
  assert.deepEqual(pre.window, [pre.strain[15], pre.strain[19]]);
  const tail = pre.eta12.slice(15);
  const mean = tail.reduce((a, b) => a + b, 0) / tail.length;
  assert.ok(Math.abs(mean - pre.eta12_ss) <= 1e-12 * Math.abs(mean), `${mean} vs ${pre.eta12_ss}`);
  assert.equal(await page.getAttribute('#chart-preshear', 'data-window'), `${pre.window[0]},${pre.window[1]}`);
  assert.equal(Number(await page.getAttribute('#chart-preshear', 'data-eta12-ss')), pre.eta12_ss);
  await waitFor(async () => (await page.evaluate(() => window.shearlabView.axes()))[0]?.some((l) => /η12_SS/.test(l || '')), { what: 'η12 in η12_SS units before the end' });
  assert.equal(await page.getAttribute('#chart-eta12', 'data-complete'), null, 'still running when the charts switched');
  assert.match(await page.textContent('#curve-note'), /preshear's η12_SS/);
  // The chart's CSV export is the API's preshear series, and the η12_SS line spans the window.
  const [dl] = await Promise.all([page.waitForEvent('download'), page.click('#chart-preshear-export-csv')]);
  const rows = readFileSync(await dl.path()).toString().trim().split('\n').slice(2).map((l) => l.split(','));
  const drawn = rows.filter((r) => r[0] === 'η12');
  assert.equal(drawn.length, pre.strain.length);
  drawn.forEach((r, k) => {
    assert.equal(Number(r[3]), pre.strain[k]);
    assert.equal(Number(r[4]), pre.eta12[k]);
  });
  const line = rows.filter((r) => r[0].startsWith('η12_SS'));
  assert.deepEqual(line.map((r) => [Number(r[3]), Number(r[4])]), pre.strain.slice(15).map((x) => [x, pre.eta12_ss]));
  await shot('job-dem-preshear');
  // The job's η12_SS, once it has ended, is the preshear's.
  await page.waitForSelector('#summary-table', { timeout: 240000 });
  const summary = (await api(server.base, `/api/v1/jobs/${id}/summary`)).body;
  assert.ok(Math.abs(summary.summary.eta12_ss - pre.eta12_ss) <= 1e-12 * Math.abs(pre.eta12_ss));
});

test('compare view: one source per half of the map, features against θ', async () => {
  await theGwSweep();
  await theDemJob();
  await page.goto(`${server.base}/#/compare`);
  await page.waitForSelector('#cmp-info[data-ready]', { timeout: 60000 });
  await page.selectOption('#cmp-phi', '0.45');
  await page.selectOption('#cmp-a', gwJob);
  await page.selectOption('#cmp-b', demJob);
  // Upper half of one source and lower half of the other, both at φ = 0.45: GW has 7 angles
  // in [0, 180] and (mirrored) in [−180, 0]; DEM has 0, 90, 180 and 0, −90, −180.
  // The map drawn is of this pair (an older request's answer must not overwrite it).
  await waitFor(async () => (await page.getAttribute('#compare-map', 'data-pair')) === JSON.stringify([gwJob, demJob, 'eta12']), { what: 'the GW/DEM map' });
  assert.equal(await page.getAttribute('#compare-map', 'data-sectors'), String((7 + 3) * RINGS));
  // The DEM half has its gaps (0, −90, −180 own ±15° each): 180° − 3 × 30°... in pieces.
  const empty = JSON.parse(await page.getAttribute('#compare-map', 'data-empty'));
  const width = empty.reduce((w, e) => w + e.to - e.from, 0);
  assert.ok(Math.abs(width - (180 - 15 - 30 - 15)) < 1e-9, JSON.stringify(empty));
  await page.waitForSelector('#features-min .mark-symbol path');
  await page.waitForSelector('#features-eta32 .mark-symbol path');
  const text = await page.textContent('#features-min');
  assert.ok(text.includes('rotation angle θ (deg)') && text.includes('η12_min / η12_SS (1)'));
  // The θ axis spans the measured angles (all in 0…180° here), not −180…180. (On the η12_min
  // plot θ = 0 has no minimum: it is an open marker, so that axis starts at 0° too.)
  const [t0, t1] = JSON.parse(await page.getAttribute('#features-eta32', 'data-theta-domain'));
  const [m0] = JSON.parse(await page.getAttribute('#features-min', 'data-theta-domain'));
  assert.ok(m0 < 0 && m0 > -10, `η12_min from ${m0}`);
  assert.ok(JSON.parse(await page.getAttribute('#features-min', 'data-open')).some((o) => o[0] === 0 && /no minimum/.test(o[2])), 'θ = 0 as an open marker');
  assert.ok(t0 >= -10 && t0 < 0 && t1 > 180 && t1 <= 190, `${t0}…${t1}`);
  // One colour per job: every job's line has its own stroke.
  const strokes = await page.$$eval('#features-min .mark-line path', (p) => p.map((x) => x.getAttribute('stroke')));
  assert.equal(new Set(strokes).size, strokes.length, strokes.join(' '));
  await page.selectOption('#cmp-q', 'eta32');
  await waitFor(async () => (await page.textContent('#compare-map')).includes('η32 / η12_SS'), { what: 'the η32 map' });
  await shot('compare');
});

test('the jobs list follows the events stream; upload page; narrow window', async () => {
  await theGwSweep();
  await page.goto(`${server.base}/#/`);
  await page.waitForSelector(`tr[data-job="${gwJob}"]`);
  const spec = { kind: 'gw', label: 'arrives live', phi: 0.5, protocol: { theta_deg: [45], strain: 2 } };
  const created = await api(server.base, '/api/v1/jobs', { method: 'POST', headers: { 'content-type': 'application/json' }, body: JSON.stringify(spec) });
  const id = created.body.id;
  await page.waitForSelector(`tr[data-job="${id}"][data-status="succeeded"]`, { timeout: 30000 });
  assert.ok((await page.textContent(`tr[data-job="${id}"]`)).includes('arrives live'));
  // Keyboard: sorting by φ from the keyboard keeps the focus on the sort button.
  await page.focus('button.sort[data-key="phi"]');
  await page.keyboard.press('Enter');
  assert.equal(await page.evaluate(() => document.activeElement?.dataset.key), 'phi');
  const phis = await page.$$eval('#jobs-table tbody tr td:nth-child(2)', (c) => c.map((x) => Number(x.textContent)));
  assert.deepEqual(phis, [...phis].sort((a, b) => a - b));

  // Upload page: a GW job has no data resource, and the page shows that problem as the
  // server wrote it; nothing can be stored.
  await page.goto(`${server.base}/#/upload?job=${gwJob}`);
  await page.setInputFiles('#upload-files', { name: 'theta-90.csv', mimeType: 'text/csv', buffer: Buffer.from('t,F_parallel,F_perp\ns,mN,mN\n0,1,0\n') });
  await page.waitForSelector('#upload-preview .problem');
  assert.match(await page.textContent('#upload-preview .problem'), /experiments only/);
  assert.equal(await page.isDisabled('#upload-submit'), true);

});

test('upload page: a rejected file shows its line and column, a good one is stored', async () => {
  const spec = {
    kind: 'experiment', label: 'upload through the page', phi: 0.45,
    protocol: { preshear: { strain: 2 }, theta_deg: [90], strain: 2, rate: 1 },
    instrument: { plate_area_m2: 1e-3 }, sample: { eta0_pa_s: 1 },
  };
  const created = await api(server.base, '/api/v1/jobs', { method: 'POST', headers: { 'content-type': 'application/json' }, body: JSON.stringify(spec) });
  assert.equal(created.status, 201);
  const id = created.body.id;
  // Preshear rows before t = 0 (the rotation), then a relaxation: F in N, S = 1e-3 m², rate 1/s.
  const rows = ['time,F_parallel,F_perp', 's,N,N'];
  for (let k = -200; k <= 200; k++) {
    const t = k / 100;
    const f = t < 0 ? 1 : 1 - 0.2 * Math.exp(-t / 0.3);
    rows.push(`${t.toFixed(2)},${f.toFixed(6)},${t < 0 ? '0.000000' : '0.100000'}`);
  }
  const bad = [...rows];
  bad[1] = 's,N,furlongs';
  bad[5] = '-1.97,abc,0';
  await page.goto(`${server.base}/#/upload?job=${id}`);
  // Opened from the job: its menu shows that job.
  await page.waitForFunction((j) => document.querySelector('#upload-job')?.value === j, id);
  await page.setInputFiles('#upload-files', { name: 'bad.csv', mimeType: 'text/csv', buffer: Buffer.from(bad.join('\n') + '\n') });
  await page.waitForSelector('#preview-problems');
  const problem = await page.textContent('#preview-problems');
  assert.match(problem, /furlongs/);
  // Both problems, each with its line and column.
  const cells = await page.$$eval('#preview-problem-table tbody tr', (r) => r.map((x) => [...x.cells].slice(0, 3).map((c) => c.textContent)));
  assert.deepEqual(cells, [['2', '3', 'F_perp'], ['6', '2', 'F_parallel']]);
  assert.equal(await page.isDisabled('#upload-submit'), true, 'a file with problems cannot be stored');
  assert.equal((await api(server.base, `/api/v1/jobs/${id}`)).body.points, 0);
  await page.setInputFiles('#upload-files', { name: 'theta-90.csv', mimeType: 'text/csv', buffer: Buffer.from(rows.join('\n') + '\n') });
  await page.waitForSelector('#upload-preview [data-accepted="true"]');
  // Before storing, the file's channels against time: each drawn line read back through its
  // panel's scales is the file's own column, the rotation is marked at t = 0 (where this file
  // turns), and the η12_SS window lies in the preshear (t < 0).
  await page.waitForSelector('#preview-channels svg[data-channel="F_parallel"]');
  const plots = await page.$$eval('#preview-channels svg.channel-plot', (svgs) => svgs.map((s) => {
    const g = s.querySelector('g.plot');
    return {
      channel: s.dataset.channel, x: JSON.parse(g.dataset.xDomain), y: JSON.parse(g.dataset.yDomain), box: JSON.parse(g.dataset.box),
      d: s.querySelector('path.channel').getAttribute('d'),
      rotation: [...s.querySelectorAll('line.rotation')].map((l) => Number(l.dataset.at)),
      win: [...s.querySelectorAll('rect.ss-window')].map((r) => [Number(r.dataset.from), Number(r.dataset.to)]),
    };
  }));
  assert.deepEqual(plots.map((p) => p.channel), ['F_parallel', 'F_perp']);
  const fileRows = rows.slice(2).map((r) => r.split(',').map(Number));
  for (const [c, p] of plots.entries()) {
    const pts = p.d.match(/[ML][^ML]+/g).map((m) => m.slice(1).split(',').map(Number));
    assert.equal(pts.length, fileRows.length, p.channel);
    const [l, t, r, b] = p.box;
    pts.forEach(([px, py], k) => {
      const time = p.x[0] + ((px - l) / (r - l)) * (p.x[1] - p.x[0]);
      const value = p.y[0] + ((b - py) / (b - t)) * (p.y[1] - p.y[0]);
      // Two decimals of a pixel: the drawing's resolution.
      assert.ok(Math.abs(time - fileRows[k][0]) <= 0.006 * (p.x[1] - p.x[0]) / (r - l), `${p.channel} t ${time} vs ${fileRows[k][0]}`);
      assert.ok(Math.abs(value - fileRows[k][c + 1]) <= 0.006 * (p.y[1] - p.y[0]) / (b - t), `${p.channel} row ${k}: ${value} vs ${fileRows[k][c + 1]}`);
    });
    assert.deepEqual(p.rotation, [0], `${p.channel}: the rotation at t = 0`);
    assert.equal(p.win.length, 1);
    assert.ok(p.win[0][0] >= -2 && p.win[0][1] <= 0 && p.win[0][1] > p.win[0][0], `η12_SS window ${p.win[0]}`);
  }
  for (const [w, name] of [[1440, 'upload-channels'], [390, 'upload-channels-narrow']]) {
    await page.setViewportSize({ width: w, height: 900 });
    await page.waitForTimeout(200);
    const over = await page.evaluate(() => document.documentElement.scrollWidth - document.documentElement.clientWidth);
    assert.ok(over <= 0, `${w} px: the page scrolls sideways by ${over} px`);
    await screenshot(page, name, page.locator('#preview-channels'));
  }
  await page.setViewportSize({ width: 1280, height: 800 });
  await page.click('#upload-submit');
  await page.waitForSelector('#upload-results .ok');
  assert.match(await page.textContent('#upload-results .ok'), /Stored \(201\)/);
  const job = await waitFor(async () => {
    const j = (await api(server.base, `/api/v1/jobs/${id}`)).body;
    return j.status === 'succeeded' ? j : null;
  }, { what: 'the experiment to succeed' });
  assert.equal(job.points, 201);
});

test('upload page: the block table of a rotational rheometer\'s file; the preshear and rotation picked on the page', async () => {
  const spec = {
    kind: 'experiment', label: 'a reversal on a rotational rheometer', phi: 0.45,
    protocol: { preshear: { strain: 10 }, theta_deg: [180], strain: 2, rate: 0.5 },
    instrument: { type: 'rotational' }, sample: { eta0_pa_s: 1 },
  };
  const created = await api(server.base, '/api/v1/jobs', { method: 'POST', headers: { 'content-type': 'application/json' }, body: JSON.stringify(spec) });
  assert.equal(created.status, 201, JSON.stringify(created.body));
  const id = created.body.id;
  // TRIOS text: a peak hold at +0.5/s, a flow sweep between, the peak hold reversed.
  const step = (name, rows) => ['[step]', name, 'Step time\tStress\tShear rate\tViscosity', 's\tPa\t1/s\tPa.s', ...rows, ''];
  const hold = (rate, n, dt) => Array.from({ length: n }, (_, k) => `${(k * dt).toFixed(3)}\t${(2 * rate).toFixed(4)}\t${rate}\t2`);
  const sweep = [0.01, 0.1, 1, 10, 100].map((r, k) => `${k + 1}\t${(2 * r).toFixed(4)}\t${r}\t2`);
  const text = [...step('Peak hold - 1', hold(0.5, 40, 0.5)), ...step('Flow sweep - 2', sweep), ...step('Peak hold - 3', hold(-0.5, 40, 0.1))].join('\n');
  await page.goto(`${server.base}/#/upload?job=${id}`);
  await page.setInputFiles('#upload-files', { name: 'reversal.txt', mimeType: 'text/plain', buffer: Buffer.from(text) });
  await page.waitForSelector('#preview-blocks');
  // No reversal pair one after the other: refused, each block said in words.
  const blocks = async () => page.$$eval('#preview-blocks tbody tr', (r) => r.map((x) => [x.dataset.block, x.cells[1].textContent, x.dataset.used, x.querySelector('.block-conversion').textContent]));
  let got = await blocks();
  assert.deepEqual(got.map((b) => b.slice(0, 3)), [['1', 'Peak hold - 1', 'false'], ['2', 'Flow sweep - 2', 'false'], ['3', 'Peak hold - 3', 'false']]);
  assert.match(got[0][3], /a constant shear rate of 0.5 1\/s over 40 rows: not used/);
  assert.match(got[1][3], /a flow curve, not a transient: not used/);
  assert.match(await page.textContent('#preview-problems'), /preshear_block/);
  assert.equal(await page.isDisabled('#upload-submit'), true);
  // The columns of each block with their channels.
  assert.match(await page.textContent('#preview-blocks tbody tr[data-block="1"]'), /Stress \[Pa\] → shear_stress, Shear rate \[1\/s\] → shear_rate/);
  // Pick block 1 as the preshear and block 3 as the rotation on the page.
  await page.click('#preview-blocks tr[data-block="1"] [data-pick="preshear"]');
  await waitFor(async () => (await page.inputValue('#upload-preshear-block')) === '1' && (await page.$('#preview-blocks')), { what: 'the preshear pick' });
  await page.click('#preview-blocks tr[data-block="3"] [data-pick="rotation"]');
  await page.waitForSelector('#upload-preview [data-accepted="true"]');
  assert.equal(await page.inputValue('#upload-rotation-block'), '3');
  got = await blocks();
  assert.deepEqual(got.map((b) => b[2]), ['true', 'false', 'true']);
  assert.match(got[0][3], /the preshear of θ = 180: converted/);
  assert.match(got[2][3], /the rotation to θ = 180: converted/);
  assert.match(await page.textContent('#preview-choices'), /block 1 'Peak hold - 1' is the preshear and block 3 'Peak hold - 3' the rotation \(preshear_block, rotation_block\)/);
  await page.click('#upload-submit');
  await page.waitForSelector('#upload-results .ok');
  assert.match(await page.textContent('#upload-results .ok'), /Stored \(201\): θ = 180°/);
});

test('an experiment made with the form; a file needing a mapping and a rotation time fixed on the upload page; its curves', async () => {
  await page.goto(`${server.base}/#/new`);
  await page.selectOption('#field-kind', 'experiment');
  await page.fill('#field-label', 'cross rheometer, through the page');
  await page.fill('#field-protocol-theta_deg', '90');
  await page.fill('#field-instrument-plate_area_m2', '1e-3');
  await page.fill('#field-sample-eta0_pa_s', '1');
  // The stroke check follows the fields: 30 strain units at 90° take 30 mm of stage z.
  await page.fill('#field-protocol-strain', '30');
  await waitFor(async () => (await page.getAttribute('#stroke-check', 'data-fits')) === 'false', { what: 'the stroke check to fail' });
  assert.match(await page.textContent('#stroke-check'), /stage z: 30\.000 mm of 25\.000 mm at θ = 90°, 5\.000 mm beyond/);
  await page.fill('#field-protocol-strain', '2');
  await waitFor(async () => (await page.getAttribute('#stroke-check', 'data-fits')) === 'true', { what: 'the stroke check to pass' });
  await shot('new-experiment-form');
  const created = page.waitForResponse((r) => r.url().endsWith('/api/v1/jobs') && r.request().method() === 'POST');
  await page.click('#submit-job');
  const res = await created;
  assert.equal(res.status(), 201, JSON.stringify(await res.json()));
  const id = (await res.json()).id;
  await page.waitForURL(`**/#/jobs/${id}`);
  const spec = (await api(server.base, `/api/v1/jobs/${id}`)).body.spec;
  assert.deepEqual([spec.protocol.preshear, spec.protocol.rate, spec.instrument.plate_area_m2], [{ strain: 10 }, 0.4, 1e-3]);

  // A German export: `;`, decimal commas, names no alias knows, and the preshear at the start
  // of the file (t = 0 … 25 s at 0.4/s), the rotation at t = 25 s.
  const rows = ['Zeit;Kraft 1;Kraft 2', 's;mN;mN'];
  for (let k = 0; k <= 600; k++) {
    const t = k * 0.05;
    const g = 0.4 * Math.max(0, t - 25);
    // η/η0 = F / (S rate η0) = F [mN] / 0.4.
    const e12 = t < 25 ? 10 : 10 * (1 - 0.3 * Math.exp(-g / 0.2));
    const e32 = t < 25 ? 0 : 0.5 * Math.exp(-g / 0.3);
    rows.push([t.toFixed(2), (0.4 * e12).toFixed(6), (0.4 * e32).toFixed(6)].join(';').replace(/\./g, ','));
  }
  await page.goto(`${server.base}/#/upload?job=${id}`);
  await page.setInputFiles('#upload-files', { name: 'messung-90.csv', mimeType: 'text/csv', buffer: Buffer.from(rows.join('\r\n') + '\r\n') });
  await page.waitForSelector('#preview-problems');
  assert.match(await page.textContent('#preview-problems'), /missing column\(s\) F_parallel, F_perp/);
  assert.match(await page.textContent('#preview-reading'), /comma/);
  // Fix the mapping with the columns' channel menus.
  await page.selectOption('select[data-column="Kraft 1"]', 'F_parallel');
  await waitFor(async () => (await page.inputValue('#upload-columns')).includes('F_parallel:Kraft 1'), { what: 'the mapping' });
  await page.waitForSelector('select[data-column="Kraft 1"] option[value="F_parallel"][selected]', { state: 'attached' });
  await page.selectOption('select[data-column="Kraft 2"]', 'F_perp');
  await page.waitForSelector('select[data-column="Kraft 2"] option[value="F_perp"][selected]', { state: 'attached' });
  // Now it reads, but the whole file is taken for the series: the page asks for the rotation.
  await waitFor(async () => /rotation_at_s/.test(await page.textContent('#upload-preview')), { what: 'the rotation-time problem' });
  await page.fill('#upload-rotation', '25');
  await page.dispatchEvent('#upload-rotation', 'change');
  await page.waitForSelector('#upload-preview [data-accepted="true"]');
  const angles = await page.textContent('#preview-angle-table');
  assert.match(angles, /preshear/);
  assert.match(await page.textContent('#preview-choices'), /F_parallel is column 2 "Kraft 1" \[mN\] \(the upload's mapping\)/);
  await shot('upload');
  await page.click('#upload-submit');
  await page.waitForSelector('#upload-results .ok, #upload-results .problem');
  assert.ok(await page.$('#upload-results .ok'), await page.textContent('#upload-results'));
  await page.click('#upload-open-job');
  await page.waitForSelector('#chart-eta12[data-complete="true"]', { timeout: 30000 });
  assert.equal(await page.getAttribute('#chart-eta12', 'data-points'), '101');
  const job = (await api(server.base, `/api/v1/jobs/${id}`)).body;
  assert.equal(job.status, 'succeeded');
  // The stored series is the file's, converted: η12/η0 = F/0.4 at each strain.
  const series = parseCsv((await api(server.base, `/api/v1/jobs/${id}/series`)).text);
  assert.equal(series.length, 101);
  for (const p of series) assert.ok(Math.abs(p.eta12 - 10 * (1 - 0.3 * Math.exp(-p.strain / 0.2))) < 1e-4, JSON.stringify(p));
  await shot('experiment-view');
});

test('resubmitting an identical job opens the existing one and keeps the new label; the jobs list selects jobs to compare and delete', async () => {
  await theGwSweep();
  const submit = async (label) => {
    await page.goto(`${server.base}/#/new`);
    await page.fill('#field-label', label);
    await page.fill('#field-phi', '0.45');
    await page.fill('#field-protocol-theta_deg', '90');
    await page.fill('#field-protocol-strain', '1');
    await page.fill('#field-output-points', '20');
    const answered = page.waitForResponse((r) => r.url().endsWith('/api/v1/jobs') && r.request().method() === 'POST');
    await page.click('#submit-job');
    const res = await answered;
    await page.waitForURL(/#\/jobs\//);
    return { status: res.status(), id: (await res.json()).id };
  };
  const first = await submit('dedup: first');
  assert.equal(first.status, 201);
  assert.ok(await page.isHidden('#job-existing'));
  await waitFor(async () => (await api(server.base, `/api/v1/jobs/${first.id}`)).body.status === 'succeeded', { what: 'the first job' });
  const again = await submit('dedup: the same, named again');
  assert.equal(again.status, 200, 'the server answers an identical job with the existing one');
  assert.equal(again.id, first.id);
  await page.waitForSelector('#job-existing:not([hidden])');
  const said = await page.textContent('#job-existing');
  assert.match(said, /An identical job already existed/);
  assert.match(said, /“dedup: the same, named again”, is kept as a note/);
  assert.match(await page.textContent('.meta'), /also submitted as[^“]*“dedup: the same, named again”/);
  // The server's job is as first submitted.
  assert.equal((await api(server.base, `/api/v1/jobs/${first.id}`)).body.label, 'dedup: first');

  // The jobs list: select the experiment stored through the upload page and the GW sweep, and
  // compare them: each is preselected in its source's menu.
  const list = (await api(server.base, '/api/v1/jobs?limit=100')).body.jobs;
  const exp = list.find((j) => j.label === 'upload through the page' && j.status === 'succeeded');
  assert.ok(exp, 'the experiment stored through the upload page');
  await page.goto(`${server.base}/#/`);
  await page.waitForSelector(`#jobs-table tr[data-job="${gwJob}"]`);
  assert.ok(await page.isDisabled('#jobs-compare'));
  await page.check(`#jobs-table input.select-job[data-job="${exp.id}"]`);
  await page.check(`#jobs-table input.select-job[data-job="${gwJob}"]`);
  assert.equal(await page.textContent('#jobs-selection'), '2 selected');
  assert.match(await page.getAttribute(`#jobs-table input.select-job[data-job="${gwJob}"]`, 'aria-label'), /^select /);
  await page.click('#jobs-compare');
  await page.waitForURL(/#\/compare\?job=/);
  await page.waitForSelector('#cmp-info[data-ready="true"]', { timeout: 60000 });
  assert.equal(await page.inputValue('#cmp-experiment'), exp.id);
  assert.equal(await page.inputValue('#cmp-gw'), gwJob);
  // Delete asks first, names the job, and removes it from the list and the server.
  await page.goto(`${server.base}/#/`);
  await page.waitForSelector(`#jobs-table tr[data-job="${first.id}"]`);
  await page.check(`#jobs-table input.select-job[data-job="${first.id}"]`);
  await page.click('#jobs-delete');
  assert.match(await page.textContent('#jobs-selection-tools'), /Delete “dedup: first” with its points and files\?/);
  await page.click('#jobs-delete-keep');
  assert.equal((await api(server.base, `/api/v1/jobs/${first.id}`)).status, 200, 'kept');
  await page.click('#jobs-delete');
  await page.click('#jobs-delete-confirm');
  await page.waitForSelector(`#jobs-table tr[data-job="${first.id}"]`, { state: 'detached' });
  assert.equal((await api(server.base, `/api/v1/jobs/${first.id}`)).status, 404);
  for (const [w, name] of [[1440, 'jobs-list-selection'], [390, 'jobs-list-selection-narrow']]) {
    await page.setViewportSize({ width: w, height: 900 });
    await page.check(`#jobs-table input.select-job[data-job="${gwJob}"]`);
    await screenshot(page, name);
    await page.uncheck(`#jobs-table input.select-job[data-job="${gwJob}"]`);
  }
  await page.setViewportSize({ width: 1280, height: 800 });
});

test('the dashboard carries a Content-Security-Policy that forbids framing, and no page broke it', async () => {
  const r = await fetch(`${server.base}/`);
  const csp = r.headers.get('content-security-policy') || '';
  assert.match(csp, /frame-ancestors 'none'/);
  assert.match(csp, /script-src 'self'(;|$)/, 'no inline script, no eval');
  assert.equal(r.headers.get('x-frame-options'), 'DENY');
  // Every test above drew charts (uPlot, Vega with its expression interpreter), streamed
  // over a WebSocket and read the events stream under this policy.
  if (!process.env.SHEARLAB_WEB_DIST) assert.deepEqual(cspViolations, []);
});
