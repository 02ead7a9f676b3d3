// Making a paper's figures with the dashboard, in a real Chromium against a real
// `shearlab serve`: each chart's SVG, PNG and "CSV of what is drawn" exports hold what is on
// screen (checked against the API's series and η12_SS), the server's eta12.svg link carries the
// same options, the summary table exports as CSV in θ order; the angle picker changes what is
// drawn (for the job and an overlay); many angles get a θ colour bar and θ < 0 its own line
// style; an experiment's card lists its angles, files and η12_SS scatter and stops offering
// "Upload data" once every angle has data; all of it at 390 px with 80-character labels.
import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { readFileSync } from 'node:fs';
import { createHash } from 'node:crypto';
import { copyFileSync, writeFileSync } from 'node:fs';
import path from 'node:path';
import { startServer, startBrowser, api, waitFor, artifacts, repo, screenshot } from './harness.mjs';

let server;
let browser;
let page;

/// Keep an exported figure beside the screenshots (and in docs/ when asked).
function keep(name, bytes) {
  const file = path.join(artifacts, name);
  writeFileSync(file, bytes);
  if (process.env.SHEARLAB_DOC_SCREENSHOTS) copyFileSync(file, path.join(repo, 'docs', 'screenshots', name));
}

const shot = (name) => screenshot(page, name);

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

const LONG = 'GW sweep with signed angles for the figure of the paper, φ = 0.45, log-spaced output';
const signed = once(() => finished({
  kind: 'gw', label: LONG, phi: 0.45,
  protocol: { theta_deg: [90, -90, -30, 0, 30, 150], strain: 5 }, output: { points: 80, spacing: 'log' },
}));
const many = once(() => finished({
  kind: 'gw', label: '37 angles', phi: 0.45,
  protocol: { theta_deg: Array.from({ length: 37 }, (_, k) => 10 * k - 180), strain: 3 }, output: { points: 40 },
}));

/// Click `selector` and read the file it downloads.
async function download(selector) {
  const [dl] = await Promise.all([page.waitForEvent('download'), page.click(selector)]);
  return { name: dl.suggestedFilename(), bytes: readFileSync(await dl.path()) };
}

/// The API's series of one angle: [[strain, eta12, eta32]].
async function seriesOf(id, theta) {
  const body = (await api(server.base, `/api/v1/jobs/${id}/series?format=json&theta_deg=${theta}`)).body;
  const cols = body.columns.map((c) => c.name);
  const [s, a, b] = ['strain', 'eta12', 'eta32'].map((n) => cols.indexOf(n));
  return body.rows.map((r) => [r[s], r[a], r[b]]);
}

const charts = () => page.evaluate(() => window.shearlabView.charts());

async function pick(picker, keys) {
  if (!(await page.$eval(picker, (d) => d.open))) await page.click(`${picker} summary`);
  await page.click(`${picker} [data-pick="none"]`);
  for (const k of keys) await page.check(`${picker} input[data-key="${k}"]`);
}

test('a chart exports what it draws: SVG, PNG and CSV match the API, the server figure takes the same options', async () => {
  const id = await signed();
  const ss = (await api(server.base, `/api/v1/jobs/${id}/summary`)).body.summary.eta12_ss;
  await page.goto(`${server.base}/#/jobs/${id}`);
  await page.waitForSelector('#summary-table', { timeout: 60000 });
  await page.waitForSelector('#angles-job');
  // The picker: only θ = 90° and −90° drawn.
  await pick('#angles-job', [90, -90]);
  await waitFor(async () => (await charts())[0].series.length === 2, { what: 'two angles drawn' });
  let [c12] = await charts();
  assert.deepEqual(c12.series, ['θ = -90°', 'θ = 90°']);
  assert.match(await page.textContent('#angles-job summary'), /2 of 6 angles drawn/);
  // −90° is dashed, 90° solid; both one colour.
  assert.deepEqual(c12.dashes, ['6,4', '']);

  // SVG: the drawn curves, read back through the figure's own scales, are η12/η12_SS.
  const svg = await download('#chart-eta12-export-svg');
  assert.match(svg.name, /-eta12\.svg$/);
  const text = svg.bytes.toString();
  assert.match(text, /η12 \/ η12_SS \(1\)/);
  const drawn = await page.evaluate((t) => window.shearlabView.readFigure(t), text);
  assert.deepEqual(Object.keys(drawn).sort(), ['|-90', '|90']);
  const truth = await seriesOf(id, 90);
  assert.equal(drawn['|90'].length, truth.length);
  const ys = truth.map((p) => p[1] / ss);
  const span = Math.max(...ys) - Math.min(...ys);
  for (let k = 0; k < truth.length; k++) {
    const [x, y] = drawn['|90'][k];
    // Screen coordinates are rounded to 0.01 px: 596 px span γ = 0 … 5, 414 px about 1.1 spans.
    assert.ok(Math.abs(x - truth[k][0]) <= 1e-4, `strain ${x} vs ${truth[k][0]}`);
    assert.ok(Math.abs(y - ys[k]) <= 2e-4 * span, `η12/η12_SS ${y} vs ${ys[k]} at γ = ${truth[k][0]}`);
  }
  await shot('job-angle-picker');
  // The legend is beside the plot area, not over it.
  assert.match(text, /<g class="legend" data-rows="2">/);

  // Log γ: the γ = 0 point is left out, the figure says log scale.
  await page.check('#curve-logx');
  await waitFor(async () => (await charts())[0].xDistr === 3, { what: 'the log axis' });
  const log = (await download('#chart-eta12-export-svg')).bytes.toString();
  assert.match(log, /data-x-scale="log"/);
  assert.match(log, /log scale/);
  const positive = truth.filter((p) => p[0] > 0).length;
  assert.match(log, new RegExp(`data-key="\\|90" data-label="θ = 90°" data-theta="90" data-points="${positive}"`));

  // CSV of what is drawn: a units row, each angle's η12_SS, values equal to the API's / η12_SS.
  const csv = (await download('#chart-eta12-export-csv')).bytes.toString().trim().split('\n');
  assert.equal(csv[0], 'series,theta_deg,eta12_ss,strain,eta12,eta12_err');
  assert.equal(csv[1], ',deg,η0,1,η12_SS,η12_SS');
  const rows = csv.slice(2).map((l) => l.split(','));
  assert.deepEqual([...new Set(rows.map((r) => r[1]))].sort(), ['-90', '90']);
  const at90 = rows.filter((r) => r[1] === '90');
  assert.equal(at90.length, positive);
  const positives = truth.filter((p) => p[0] > 0);
  at90.forEach((r, k) => {
    assert.equal(Number(r[2]), ss);
    assert.equal(Number(r[3]), positives[k][0]);
    assert.ok(Math.abs(Number(r[4]) - positives[k][1] / ss) < 1e-12 * Math.abs(positives[k][1] / ss) + 1e-15);
  });

  // PNG: a real PNG of the figure at twice its size.
  const png = (await download('#chart-eta32-export-png')).bytes;
  assert.equal(png.subarray(1, 4).toString(), 'PNG');
  assert.deepEqual([png.readUInt32BE(16), png.readUInt32BE(20)], [1800, 1040]);
  keep('export-eta32-two-angles.png', png);

  // The server's figure link carries the same options and draws the same curves.
  const href = await page.getAttribute('#download-eta12', 'href');
  const q = new URL(href, server.base).searchParams;
  assert.deepEqual([q.get('normalised'), q.get('log_strain'), q.get('theta_deg')], ['true', 'true', '-90,90']);
  const served = await api(server.base, href);
  assert.equal(served.status, 200);
  assert.match(served.text, /η12 \/ η12_SS \(1\)/);
  assert.match(served.text, /θ = -90°[\s\S]*θ = 90°/);
  await page.uncheck('#curve-logx');

  // The summary table as CSV, in θ order, with a units row.
  const sum = (await download('#summary-csv')).bytes.toString().trim().split('\n');
  assert.match(sum[0], /^theta_deg,eta12_min_ratio,eta12_min_ratio_err,eta12_min_ratio_note,/);
  assert.match(sum[1], /^deg,1,1,,/);
  assert.deepEqual(sum.slice(2).map((l) => Number(l.split(',')[0])), [-90, -30, 0, 30, 90, 150]);
  const api90 = (await api(server.base, `/api/v1/jobs/${id}/summary`)).body.summary.angles.find((a) => a.theta_deg === 90);
  assert.equal(Number(sum.slice(2).find((l) => l.startsWith('90,')).split(',')[1]), api90.eta12_min_ratio);
  // The table itself is in θ order too.
  assert.deepEqual(await page.$$eval('#summary-table tbody tr', (r) => r.map((x) => Number(x.dataset.theta))), [-90, -30, 0, 30, 90, 150]);
});

test('many angles: a θ colour bar instead of a legend row each, θ < 0 dashed; an overlay draws the shared angles and has its own picker', async () => {
  const [id, other] = [await many(), await signed()];
  await page.goto(`${server.base}/#/jobs/${id}`);
  await page.waitForSelector('#summary-table', { timeout: 60000 });
  await page.waitForSelector('#chart-eta32[data-legend="colour-bar"]');
  assert.equal(await page.$$eval('#chart-eta32 .u-legend .u-series', (s) => s.filter((x) => x.offsetParent).length), 0);
  assert.match(await page.textContent('#chart-eta32 .theta-key'), /37 angles, θ = -180° … 180°; θ < 0 dashed/);
  const [, c32] = await charts();
  c32.series.forEach((label, k) => {
    const theta = Number(label.match(/θ = (-?\d+)°/)[1]);
    assert.equal(c32.dashes[k], theta < 0 ? '6,4' : '', label);
  });
  await shot('job-view-many-angles');
  keep('export-eta32-many-angles.png', (await download('#chart-eta32-export-png')).bytes);
  const svg = (await download('#chart-eta32-export-svg')).bytes.toString();
  assert.match(svg, /<g class="legend" data-rows="0">/);
  assert.match(svg, /class="theta-bar"/);
  assert.match(svg, /37 angles, θ = -180° … 180°/);
  // The server's figure of many angles has its colour bar too.
  const served = await api(server.base, `/api/v1/jobs/${id}/figures/eta32.svg`);
  assert.match(served.text, /\|θ\| \(deg\), colour/);

  // Overlay the six-angle job: only the angles both have (all six are in the 37) are added.
  await page.waitForSelector(`#overlay-job option[value="${other}"]`, { state: 'attached' });
  await page.selectOption('#overlay-job', other);
  await waitFor(async () => (await charts())[0].series.length === 37 + 6, { what: 'the overlay' });
  await page.waitForSelector('#angles-overlay-0');
  // This job down to 0° and 90°, the overlay to 90°.
  await pick('#angles-job', [0, 90]);
  await pick('#angles-overlay-0', [90]);
  await waitFor(async () => (await charts())[0].series.length === 3, { what: 'three curves' });
  const [c12] = await charts();
  assert.deepEqual(c12.series, ['θ = 0°', 'θ = 90°', `${LONG}: θ = 90°`]);
  assert.equal(c12.legend, 'rows');
});

/// A file for one angle of the experiment: preshear rows before t = 0, a relaxation after.
function angleFile(depth) {
  const rows = ['time,F_parallel,F_perp', 's,N,N'];
  const noise = (k) => 0.003 * ((Math.abs(Math.sin(k * 12.9898) * 43758.5453) % 1) - 0.5);
  for (let k = -200; k <= 200; k++) {
    const t = k / 100;
    const f12 = t < 0 ? 1 + depth / 10 : 1 + depth / 10 - depth * Math.exp(-t / 0.3);
    rows.push(`${t.toFixed(2)},${(f12 + noise(k)).toFixed(6)},${(0.02 * Math.exp(-Math.max(t, 0)) + noise(k + 7)).toFixed(6)}`);
  }
  return `${rows.join('\n')}\n`;
}

async function upload(id, theta, name, body) {
  const form = new FormData();
  form.append('file', new Blob([body], { type: 'text/csv' }), name);
  const up = await api(server.base, `/api/v1/jobs/${id}/data?theta_deg=${theta}`, { method: 'POST', body: form });
  assert.equal(up.status, 201, up.text);
}

test('an experiment has its own card: angles with and without data, each η12_SS ± and their scatter, files with SHA-256, records; no upload once complete', async () => {
  const created = await post({
    kind: 'experiment', label: 'cross rheometer, three angles, a long label that must wrap rather than widen', phi: 0.45,
    protocol: { preshear: { strain: 2 }, theta_deg: [180, 90, 0], strain: 2, rate: 1 },
    instrument: { plate_area_m2: 1e-3 }, sample: { eta0_pa_s: 1, fluid: 'PEG-PPG', temperature_c: 25 }, operator: 'A. Rheologist',
  });
  assert.equal(created.status, 201, created.text);
  const id = created.body.id;
  const files = { 90: angleFile(0.2), 180: angleFile(0.1) };
  await upload(id, 90, 'theta-90.csv', files[90]);
  await page.goto(`${server.base}/#/jobs/${id}`);
  await page.waitForSelector('#exp-angle-table');
  assert.match(await page.textContent('#exp-coverage'), /Angles with data: 90° \(1 of 3\)\. Missing: 0°, 180°\./);
  assert.ok(await page.$('#upload-data'), 'upload is offered while angles are missing');
  assert.deepEqual(await page.$$eval('#exp-angle-table tbody tr', (r) => r.map((x) => [Number(x.dataset.theta), x.children[1].textContent])),
    [[0, 'missing'], [90, 'yes'], [180, 'missing']]);

  await upload(id, 180, 'theta-180.csv', files[180]);
  await waitFor(async () => (await api(server.base, `/api/v1/jobs/${id}`)).body.status === 'awaiting_data', { what: 'the second file' });
  await upload(id, 0, 'theta-0.csv', angleFile(0.15));
  await waitFor(async () => (await api(server.base, `/api/v1/jobs/${id}`)).body.status === 'succeeded', { what: 'the experiment' });
  await page.reload();
  await page.waitForSelector('#exp-files tbody tr[data-upload]');
  assert.match(await page.textContent('#exp-coverage'), /\(3 of 3\)\. Every angle of the protocol has data\./);
  await waitFor(async () => !(await page.$('#upload-data')), { what: 'no upload once complete' });
  // Each file with its SHA-256, the hash of the bytes sent.
  const hashes = await page.$$eval('#exp-files tbody tr', (r) => r.map((x) => [x.children[0].textContent, x.children[1].textContent, x.children[2].textContent]));
  const sha = (t) => createHash('sha256').update(t).digest('hex');
  assert.deepEqual(hashes.slice(0, 2), [['theta-90.csv', sha(files[90]), '90°'], ['theta-180.csv', sha(files[180]), '180°']]);
  // Each angle's η12_SS as the API analysed it, and the scatter over the three.
  const acc = (await api(server.base, `/api/v1/jobs/${id}/summary`)).body.accuracy.angles;
  const shown = await page.$$eval('#exp-angle-table tbody tr', (r) => r.map((x) => [Number(x.dataset.theta), Number(x.children[2].textContent)]));
  for (const [t, v] of shown) {
    const a = acc.find((x) => x.theta_deg === t);
    assert.ok(Math.abs(v - a.eta12_ss) <= 1e-4 * Math.abs(a.eta12_ss), `${t}: ${v} vs ${a.eta12_ss}`);
  }
  const v = acc.map((a) => a.eta12_ss);
  const mean = v.reduce((a, b) => a + b) / v.length;
  const sd = Math.sqrt(v.reduce((a, b) => a + (b - mean) ** 2, 0) / (v.length - 1));
  const m = (await page.textContent('#exp-ss-scatter')).match(/over the 3 angles: ([\d.]+) ± ([\d.e-]+) η0/);
  assert.ok(m, await page.textContent('#exp-ss-scatter'));
  assert.ok(Math.abs(Number(m[1]) - mean) < 1e-4 * mean);
  assert.ok(Math.abs(Number(m[2]) - sd / Math.sqrt(3)) < 0.01 * sd);
  await shot('experiment-card');
  assert.match(await page.textContent('#exp-records'), /sample\.fluidPEG-PPG[\s\S]*operatorA\. Rheologist/);
  assert.deepEqual(await page.$$eval('#summary-table tbody tr', (r) => r.map((x) => Number(x.dataset.theta))), [0, 90, 180]);

  // At 390 and 1440 px with long labels: nothing widens the page.
  try {
    for (const width of [390, 1440]) for (const [hash, ready] of [[`#/jobs/${id}`, '#summary-table'], [`#/jobs/${await signed()}`, '#summary-table'], [`#/jobs/${await many()}`, '#summary-table'],
      [`#/compare?job=${await signed()}`, '#features-eta32 .mark-symbol']]) {
      await page.setViewportSize({ width, height: 844 });
      await page.goto(`${server.base}/${hash}`);
      await page.waitForSelector(ready, { timeout: 60000, state: 'attached' });
      await page.waitForTimeout(400);
      const w = await page.evaluate(() => {
        const d = document.documentElement;
        const wide = [...document.querySelectorAll('body *')].filter((e) => e.getBoundingClientRect().right > d.clientWidth + 1)
          .slice(0, 5).map((e) => `${e.tagName} ${e.id || e.getAttribute('class') || ''}: ${Math.round(e.getBoundingClientRect().right)}`);
        return [d.scrollWidth, d.clientWidth, wide.join('; ')];
      });
      assert.ok(w[0] <= w[1], `${hash} at ${width} px: the page is ${w[0]} px wide in a ${w[1]} px window (${w[2]})`);
      if (width === 390 && hash.startsWith('#/jobs/') && hash.endsWith(id)) await shot('experiment-card-narrow');
    }
  } finally {
    await page.setViewportSize({ width: 1280, height: 800 });
  }
});
