// Fitting the GW model from the dashboard, in a real Chromium against a real `shearlab serve`:
// an experiment's page offers "Fit GW"; freeing β submits a fit job and opens it; the fit's page
// shows β ± its standard error, χ²/dof, the residual map, and fits a 390 px phone.
import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { startServer, startBrowser, api, waitFor, screenshot } from './harness.mjs';

let server;
let browser;
let page;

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

/// A cross-rheometer experiment at θ = 90° (as in paper.test.mjs): preshear rows before t = 0,
/// then a relaxation with a little deterministic noise, so that the server finds a noise level.
let made = null;
const experiment = () => (made ??= makeExperiment());
async function makeExperiment(phi = 0.45) {
  const created = await api(server.base, '/api/v1/jobs', {
    method: 'POST', headers: { 'content-type': 'application/json' },
    body: JSON.stringify({
      kind: 'experiment', label: 'cross rheometer, 90°', phi,
      protocol: { preshear: { strain: 2 }, theta_deg: [90], strain: 2, rate: 1 },
      instrument: { plate_area_m2: 1e-3 }, sample: { eta0_pa_s: 1 },
    }),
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
}

/// The residual maps drawn on the fit's page against the summary's residuals: each drawn cell
/// is the residual linearly interpolated at its ring's middle strain (computed here from
/// accuracy.fit.residuals), the colour scale is centred on 0 and says (data − model)/σ, the
/// rings sit at round strains, the radius is the fitted window's end, which is ringed, and the
/// title ends inside the map's box.
async function checkResidualMaps(fit, f) {
  for (const q of ['eta12', 'eta32']) {
    const m = await page.evaluate((id) => {
      const t = document.getElementById(id);
      const box = t.getBoundingClientRect();
      const title = t.querySelector('.role-title-text, .role-title text');
      const tb = title?.getBoundingClientRect();
      return {
        values: JSON.parse(t.dataset.values), domain: JSON.parse(t.dataset.colourDomain), colourTitle: t.dataset.colourTitle,
        rings: JSON.parse(t.dataset.rings), key: t.querySelector('.map-key').textContent,
        title: title?.textContent, titleBox: tb ? [tb.left, tb.right] : null, box: [box.left, box.right],
      };
    }, `fit-residual-${q}`);
    const residuals = f.residuals.filter((a) => Array.isArray(a[q]));
    assert.ok(residuals.length, `${q} was fitted`);
    assert.ok(m.values.length >= 10, `${q}: ${m.values.length} cells`);
    for (const [theta, g0, g1, v] of m.values) {
      const a = residuals.find((x) => x.theta_deg === theta);
      assert.ok(a, `θ = ${theta}° is a fitted angle`);
      const g = (g0 + g1) / 2;
      const k = a.strain.findIndex((s) => s >= g);
      assert.ok(k >= 0, `${q} θ ${theta}: γ ${g} inside the fitted points`);
      const want = k === 0 || a.strain[k] === g ? a[q][k]
        : a[q][k - 1] + ((g - a.strain[k - 1]) / (a.strain[k] - a.strain[k - 1])) * (a[q][k] - a[q][k - 1]);
      assert.ok(Math.abs(v - want) <= 1e-9 * (1 + Math.abs(want)), `${q} θ ${theta} γ ${g}: ${v} vs ${want}`);
    }
    // The radius is the last fitted strain; nothing is drawn inside the window's start.
    const last = Math.max(...residuals.map((a) => a.strain.at(-1)));
    const first = Math.min(...residuals.map((a) => a.strain[0]));
    assert.ok(Math.abs(Math.max(...m.values.map((x) => x[2])) - last) <= 1e-9 * last, `${q}: radius ${last}`);
    assert.ok(m.values.every((x) => (x[1] + x[2]) / 2 >= first), `${q}: a cell before the window's start ${first}`);
    assert.match(m.key, /dashed rings: the fitted window/);
    assert.match(m.key, /hatched: not fitted/);
    // A diverging scale centred on 0, symmetric, covering every drawn value.
    const top = Math.max(...m.values.map((x) => Math.abs(x[3])));
    assert.equal(m.domain[2], 0);
    assert.equal(m.domain[0], -m.domain[4]);
    assert.ok(Math.abs(m.domain[4] - top) <= 1e-12 * top, `${m.domain} vs ${top}`);
    assert.match(m.colourTitle, /\(data − model\)\/σ/);
    // Round ring labels: 1, 2 or 5 × 10^k apart, each a short decimal, inside the radius.
    assert.ok(m.rings.length >= 1 && m.rings.length <= 4, m.rings.join());
    const step = m.rings[0];
    const mant = step / 10 ** Math.floor(Math.log10(step) + 1e-9);
    assert.ok([1, 2, 5].some((x) => Math.abs(mant - x) < 1e-9), `ring step ${step}`);
    m.rings.forEach((r, k) => assert.ok(Math.abs(r - (k + 1) * step) < 1e-9 && String(r).length <= 6, m.rings.join()));
    assert.ok(m.rings.at(-1) <= last * (1 + 1e-9));
    // The title is said and fits its box.
    assert.match(m.title || '', /residuals/);
    assert.ok(m.titleBox[0] >= m.box[0] - 1 && m.titleBox[1] <= m.box[1] + 1, `${q} title ${m.titleBox} in ${m.box}`);
  }
}

test('Fit GW from an experiment: β ± its error, χ²/dof and the residual map, at 390 px too', async () => {
  const exp = await experiment();
  await page.goto(`${server.base}/#/jobs/${exp}`);
  await page.click('#fit-gw');
  await page.waitForSelector('#fit-form');
  // A bad bound is refused by the API, and the page names the field.
  await page.fill('#fit-beta-min', '-1');
  await page.click('#fit-submit');
  await page.waitForSelector('#fit-error:not([hidden])');
  assert.match(await page.textContent('#fit-error'), /fit\.parameters\.beta\.min/);
  await page.fill('#fit-beta-min', '0.1');
  assert.ok(await page.isChecked('#fit-free-beta'));
  await page.click('#fit-submit');
  await page.waitForFunction((e) => /^#\/jobs\//.test(location.hash) && !location.hash.includes(e), exp);
  const fit = decodeURIComponent(await page.evaluate(() => location.hash.split('/')[2]));
  const job = (await api(server.base, `/api/v1/jobs/${fit}`)).body;
  assert.equal(job.kind, 'fit');
  assert.equal(job.spec.fit.target, exp);
  assert.deepEqual(Object.keys(job.spec.fit.parameters), ['beta']);
  await waitFor(async () => (await api(server.base, `/api/v1/jobs/${fit}`)).body.status === 'succeeded', { timeout: 180000, what: 'the fit' });
  await page.waitForSelector('#fit-results[data-ready="true"]', { timeout: 60000 });
  const cell = await page.textContent('#fit-result-table tr[data-parameter="beta"] [data-cell="value"]');
  const m = /^(\S+) ± (\S+)$/.exec(cell.trim());
  assert.ok(m, `β cell: ${cell}`);
  assert.ok(Number.isFinite(Number(m[1])) && Number(m[1]) > 0, cell);
  // The table's value is the summary's.
  const f = (await api(server.base, `/api/v1/jobs/${fit}/summary`)).body.accuracy.fit;
  const beta = f.parameters.find((p) => p.name === 'beta');
  assert.ok(Math.abs(Number(m[1]) - beta.value) <= 1e-3 * Math.abs(beta.value) + 1e-9, `${m[1]} vs ${beta.value}`);
  // The status in words, from the report's termination.
  const words = { cost: /^converged: χ² stopped decreasing$/, gradient: /^converged: the gradient/, step: /^converged: the parameter steps/ };
  assert.match(await page.textContent('#fit-status'), words[f.termination] || /^not converged|^stopped/, f.termination);
  assert.match(await page.textContent('#fit-curve-note'), /Fitted strain window: /);
  const chi = Number(await page.textContent('#fit-chi2-dof'));
  assert.ok(Number.isFinite(chi) && chi >= 0, `χ²/dof ${chi}`);
  await page.waitForSelector('#fit-residual-eta32[data-sectors]', { timeout: 30000 });
  await checkResidualMaps(fit, f);
  await page.setViewportSize({ width: 1440, height: 900 });
  await page.waitForTimeout(300);
  await screenshot(page, 'fit-residual-maps', page.locator('#fit-results .grid2').last());
  await page.setViewportSize({ width: 1280, height: 800 });

  // Compare offers the fit as the model source: the experiment against the fitted GW, with
  // the residuals of the fit against the data.
  await page.goto(`${server.base}/#/compare?job=${fit}`);
  await page.waitForSelector('#cmp-info[data-ready="true"]', { timeout: 60000 });
  assert.equal(await page.inputValue('#cmp-gw'), fit);
  assert.match(await page.textContent(`#cmp-gw option[value="${fit}"]`), /^fit: /);
  assert.equal(await page.inputValue('#cmp-experiment'), exp);
  await waitFor(async () => (await page.textContent('#cmp-curve-info')).includes('RMS residuals'), { what: 'the comparison' });
  const residuals = await page.evaluate(() => [...document.querySelectorAll('#cmp-res12 .u-legend .u-series .u-label')].map((x) => x.textContent));
  assert.ok(residuals.some((l) => /^fit − experiment/.test(l)), residuals.join(' | '));

  await page.setViewportSize({ width: 390, height: 844 });
  try {
    // The experiment first: the page is on the fit already (the same URL would not re-render).
    for (const hash of [`#/jobs/${exp}`, `#/jobs/${fit}`]) {
      await page.goto(`${server.base}/${hash}`);
      if (hash.endsWith(fit)) await page.waitForSelector('#fit-results[data-ready="true"]', { timeout: 60000 });
      else {
        await page.click('#fit-gw');
        await page.waitForSelector('#fit-form');
      }
      // The job view's own polar maps are drawn for the window's width once they have data.
      await page.waitForSelector('#polar-eta32[data-sectors]', { timeout: 60000, state: 'attached' });
      await page.waitForTimeout(400);
      const w = await page.evaluate(() => {
        const d = document.documentElement;
        const inner = [...document.querySelectorAll('.polar, .chart, .wide-chart, .card')]
          .filter((e) => e.scrollWidth > e.clientWidth + 1).map((e) => `${e.id || e.className}: ${e.scrollWidth} > ${e.clientWidth}`);
        const maps = [...document.querySelectorAll('[id^="fit-residual-eta"] svg')];
        return { scroll: d.scrollWidth, client: d.clientWidth, inner, img: Math.max(0, ...maps.map((m) => m.getBoundingClientRect().right)) };
      });
      assert.ok(w.scroll <= w.client, `${hash}: the page is ${w.scroll} px wide in a ${w.client} px window`);
      assert.deepEqual(w.inner, [], `${hash}: boxes wider than their content area`);
      assert.ok(w.img <= w.client, `${hash}: the residual map ends at ${w.img} px`);
    }
    await page.goto(`${server.base}/#/jobs/${fit}`);
    await page.waitForSelector('#fit-residual-eta32[data-sectors]', { timeout: 60000 });
    await checkResidualMaps(fit, f);
    await screenshot(page, 'fit-residual-maps-narrow', page.locator('#fit-results .grid2').last());
  } finally {
    await page.setViewportSize({ width: 1280, height: 800 });
  }
});

test('the fit form offers what the job schema has: quantities, window, search and limits; the fitted window is drawn', async () => {
  const exp = await experiment();
  await page.goto(`${server.base}/#/jobs/${exp}`);
  await page.click('#fit-gw');
  await page.waitForSelector('#fit-options');
  // A window edge that is not a number is refused by the API and the box it names is marked.
  await page.fill('#fit-strain-min', 'small');
  await page.click('#fit-submit');
  await page.waitForSelector('#fit-error:not([hidden])');
  const said = await page.textContent('#fit-error');
  const field = /fit\.fit_to\.strain_(min|max)/.exec(said);
  assert.ok(field, said);
  assert.equal(await page.getAttribute(`#fit-strain-${field[1]}`, 'aria-invalid'), 'true');
  await page.fill('#fit-strain-min', '0.05');
  await page.fill('#fit-strain-max', '1.5');
  await page.uncheck('#fit-q-eta32');
  await page.selectOption('#fit-search', 'local');
  assert.ok(await page.isDisabled('#fit-starts'), 'starts belong to a global search');
  await page.fill('#fit-max-iterations', '40');
  await page.click('#fit-submit');
  await page.waitForFunction((e) => /^#\/jobs\//.test(location.hash) && !location.hash.includes(e), exp);
  const fit = decodeURIComponent(await page.evaluate(() => location.hash.split('/')[2]));
  const job = (await api(server.base, `/api/v1/jobs/${fit}`)).body;
  assert.deepEqual(job.spec.fit.fit_to.quantities, ['eta12']);
  assert.equal(job.spec.fit.fit_to.strain_min, 0.05);
  assert.equal(job.spec.fit.fit_to.strain_max, 1.5);
  assert.equal(job.spec.fit.search, 'local');
  assert.equal(job.spec.fit.max_iterations, 40);
  // The service fitted the points of that window only.
  const strains = job.spec.fit.data.angles.flatMap((a) => a.strain);
  assert.ok(strains.length > 10 && strains.every((g) => g >= 0.05 && g <= 1.5), `${Math.min(...strains)} … ${Math.max(...strains)}`);
  await waitFor(async () => (await api(server.base, `/api/v1/jobs/${fit}`)).body.status === 'succeeded', { timeout: 180000, what: 'the local fit' });
  await page.waitForSelector('#fit-results[data-ready="true"]', { timeout: 60000 });
  const charts = await page.evaluate(() => window.shearlabFit.charts());
  for (const c of charts) assert.deepEqual(c.marks.map((m) => m.x), [0.05, 1.5]);
  assert.match(await page.textContent('#fit-curve-note'), /Fitted: eta12 only/);
  // The quality checks, in words (a warning lists its reason).
  const q = (await api(server.base, `/api/v1/jobs/${fit}/summary`)).body.accuracy.fit.quality;
  assert.equal(await page.getAttribute('#fit-quality', 'data-status'), q.status);
  const warnings = await page.$$eval('#fit-quality li[data-check][data-status="warning"]', (l) => l.map((x) => x.dataset.check));
  assert.deepEqual(warnings, q.checks.filter((c) => c.status === 'warning').map((c) => c.name));
  // Every check is listed, the warnings first, each with its reason; the list stands before
  // the parameters' table.
  const listed = await page.$$eval('#fit-quality li[data-check]', (l) => l.map((x) => [x.dataset.check, x.dataset.status, x.textContent]));
  assert.deepEqual(listed.map((x) => x[0]), [...q.checks.filter((c) => c.status === 'warning'), ...q.checks.filter((c) => c.status !== 'warning')].map((c) => c.name));
  for (const [name, status, text] of listed) {
    const c = q.checks.find((x) => x.name === name);
    assert.equal(status, c.status);
    assert.ok(text.includes(c.reason), `${name}: ${text}`);
  }
  assert.ok(await page.evaluate(() => !!(document.querySelector('#fit-quality').compareDocumentPosition(document.querySelector('#fit-result-table')) & Node.DOCUMENT_POSITION_FOLLOWING)));
  // The profile interval beside each covariance error.
  const f = (await api(server.base, `/api/v1/jobs/${fit}/summary`)).body.accuracy.fit;
  for (const p of f.parameters) {
    const cell = await page.textContent(`#fit-result-table tr[data-parameter="${p.name}"] [data-cell="profile"]`);
    const say = (v) => (Number.isFinite(v) ? (Math.abs(v) >= 1e4 || Math.abs(v) < 1e-3 ? v.toExponential(2) : Number(v.toPrecision(4)).toString()) : 'open');
    if (p.profile) assert.ok(cell.startsWith(`[${say(p.profile.lower)}, ${say(p.profile.upper)}]`), `${p.name}: ${cell}`);
  }
});

test('a series fit shows each target\'s own χ²/dof in its table', async () => {
  const a = await experiment();
  const b = await makeExperiment(0.5);
  const created = await api(server.base, '/api/v1/jobs', {
    method: 'POST', headers: { 'content-type': 'application/json' },
    body: JSON.stringify({ kind: 'fit', fit: { target: [a, b], parameters: { beta: { start: 7, min: 0.5, max: 50 } }, per_target: ['beta'], search: 'local' } }),
  });
  assert.equal(created.status, 201, created.text);
  const fit = created.body.id;
  await waitFor(async () => (await api(server.base, `/api/v1/jobs/${fit}`)).body.status === 'succeeded', { timeout: 180000, what: 'the series fit' });
  await page.goto(`${server.base}/#/jobs/${fit}`);
  await page.waitForSelector('#fit-results[data-ready="true"]', { timeout: 60000 });
  const f = (await api(server.base, `/api/v1/jobs/${fit}/summary`)).body.accuracy.fit;
  assert.equal(f.targets.length, 2);
  const rows = await page.$$eval('#fit-targets tbody tr', (l) => l.map((r) => [r.dataset.target, r.querySelector('[data-cell="chi2_dof"]').textContent]));
  assert.deepEqual(rows.map((r) => r[0]), [a, b]);
  rows.forEach(([, text], k) => assert.ok(Math.abs(Number(text) - f.targets[k].chi2_dof) <= 0.01 * f.targets[k].chi2_dof, `${text} vs ${f.targets[k].chi2_dof}`));
  // Each target's own β is a row of the parameters' table.
  for (const p of f.parameters) assert.ok(await page.$(`#fit-result-table tr[data-parameter="${p.name}"]`), p.name);
});
