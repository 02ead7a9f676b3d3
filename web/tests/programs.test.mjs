// Flow programs in the dashboard, in a real Chromium against a real `shearlab serve`: the
// program editor (programs and segments added, edited, reordered and removed, the plate's path
// drawn as typed against the closed form of an arc, a server error shown next to the segment
// field it names), a two-program GW job submitted from it, and its page: η12, η32 and ψ against
// the program's strain with the segment boundary marked and the traces equal to the API's series,
// and the path the plate took checked against an independent integration of the series' ψ and
// the server's own sideways drift of the force segment.
import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { startServer, startBrowser, api, waitFor, screenshot } from './harness.mjs';

let server;
let browser;
let page;
const problems = [];

before(async () => {
  server = await startServer();
  browser = await startBrowser();
  page = browser.context.pages()[0] || (await browser.context.newPage());
  page.on('pageerror', (e) => problems.push(e.message));
});

after(async () => {
  await browser?.stop();
  await server?.stop();
});

const RAD = Math.PI / 180;
/// End of a turn from a to b (deg) over strain γ at gap 1 mm, from (x0, z0): the closed form of
/// ∫ (cos ψ, −sin ψ) dγ with ψ linear in γ.
function arcEnd([x0, z0], a, b, strain) {
  const w = ((b - a) * RAD) / strain;
  return [x0 + (Math.sin(b * RAD) - Math.sin(a * RAD)) / w, z0 + (Math.cos(b * RAD) - Math.cos(a * RAD)) / w];
}

const endOf = async (label) => (await page.getAttribute(`#program-path path.taken[data-label="${label}"]`, 'data-end')).split(',').map(Number);
const near = (a, b, tol, what) => assert.ok(a.every((v, k) => Math.abs(v - b[k]) <= tol), `${what}: ${a} vs ${b}`);

test('the program editor: a two-program GW job with its path as typed, its errors by field, its traces, boundaries and the path taken', async () => {
  await page.goto(`${server.base}/#/new`);
  await page.waitForSelector('#job-form');
  await page.selectOption('#field-protocol-mode', 'programs');
  assert.equal(await page.isVisible('#field-protocol-theta_deg'), false, 'θ is hidden for programs');
  assert.ok(await page.isVisible('#program-editor'));

  // Program 1: shear along 90° for 0.5, then (as typed) along 0° for 2: the path ends at
  // (2, −0.5) mm at a gap of 1 mm.
  await page.fill('#prog-0-label', 'quarter turn then turn');
  await page.fill('#prog-0-seg-0-direction_deg', '90');
  await page.fill('#prog-0-seg-0-strain', '0.5');
  near(await endOf('quarter turn then turn'), [2, -0.5], 1e-4, 'two shears');
  // … then the second segment becomes a turn from 90° to 180° over 1: an arc.
  await page.selectOption('#prog-0-seg-1-kind', 'turn');
  await page.fill('#prog-0-seg-1-from_deg', '90');
  await page.fill('#prog-0-seg-1-to_deg', '180');
  await page.fill('#prog-0-seg-1-strain', '1');
  const planned = arcEnd([0, -0.5], 90, 180, 1);
  near(await endOf('quarter turn then turn'), planned, 1e-4, 'shear then turn');
  // The stroke box is 25 mm, centred on the paths.
  const box = (await page.getAttribute('#program-path rect.stroke-box', 'data-box')).split(',').map(Number);
  assert.equal(box[2], 25);

  // Reordering: a third segment added, moved to the front, then removed; the order comes back.
  await page.click('#prog-0-add-segment');
  await page.fill('#prog-0-seg-2-direction_deg', '45');
  await page.click('#prog-0-seg-2-up');
  await page.click('#prog-0-seg-1-up');
  assert.equal(await page.inputValue('#prog-0-seg-0-direction_deg'), '45');
  assert.equal(await page.inputValue('#prog-0-seg-1-direction_deg'), '90');
  assert.equal(await page.inputValue('#prog-0-seg-2-kind'), 'turn');
  assert.equal(await page.inputValue('#prog-0-seg-2-to_deg'), '180', 'a moved segment keeps what was typed');
  await page.click('#prog-0-seg-0-remove');
  near(await endOf('quarter turn then turn'), planned, 1e-4, 'after the reorder');

  // Program 2: a turn whose end is out of range first (the server names the field).
  await page.click('#prog-add');
  await page.fill('#prog-1-label', 'force at 30°');
  await page.selectOption('#prog-1-seg-0-kind', 'turn');
  await page.fill('#prog-1-seg-0-from_deg', '0');
  await page.fill('#prog-1-seg-0-to_deg', '1e6');
  await page.fill('#prog-1-seg-0-strain', '2');
  await page.fill('#field-output-points', '60');
  // A linear grid (the form's default is log): the trapezoids below are checked to 1e-4.
  await page.selectOption('#field-output-spacing', 'linear');
  await page.click('#submit-job');
  await page.waitForFunction(() => document.querySelector('#prog-1-seg-0-to_deg-error')?.textContent);
  assert.match(await page.textContent('#prog-1-seg-0-to_deg-error'), /protocol\.programs\[1\]\.segments\[0\]\.turn\.to_deg/);
  assert.equal(await page.getAttribute('#prog-1-seg-0-to_deg', 'aria-invalid'), 'true');
  assert.equal(await page.evaluate(() => document.activeElement?.id), 'prog-1-seg-0-to_deg', 'focus moves to the field');
  assert.match(await page.evaluate(() => location.hash), /#\/new$/);
  // A value that cannot be read is named before anything is sent.
  await page.selectOption('#prog-1-seg-0-kind', 'force');
  await page.fill('#prog-1-seg-0-direction_deg', 'thirty');
  await page.click('#submit-job');
  await page.waitForFunction(() => document.querySelector('#prog-1-seg-0-direction_deg-error')?.textContent);
  assert.match(await page.textContent('#prog-1-seg-0-direction_deg-error'), /"thirty" is not a number/);
  await page.fill('#prog-1-seg-0-direction_deg', '30');
  await screenshot(page, 'program-editor');

  // A flow segment (GW only): a velocity gradient typed as three rows; it has no plate, so the
  // path of its program stays at the start. A gradient of the wrong size is named locally.
  await page.click('#prog-add');
  await page.selectOption('#prog-2-seg-0-kind', 'flow');
  await page.fill('#prog-2-seg-0-velocity_gradient', '0 1; 0 0');
  await page.click('#submit-job');
  await page.waitForFunction(() => document.querySelector('#prog-2-seg-0-velocity_gradient-error')?.textContent);
  assert.match(await page.textContent('#prog-2-seg-0-velocity_gradient-error'), /three rows of three numbers/);
  await page.fill('#prog-2-seg-0-velocity_gradient', '0 1 0; 0 0 0; 0 0 0');
  near(await endOf('program 3'), [0, 0], 1e-12, 'a flow segment moves no plate');
  await page.click('text=Show as JSON');
  assert.deepEqual(JSON.parse(await page.inputValue('#json-spec')).protocol.programs[2],
    { segments: [{ flow: { velocity_gradient: [[0, 1, 0], [0, 0, 0], [0, 0, 0]], strain: 5 } }] });
  await page.click('#prog-2-remove');
  assert.equal(await page.$('#prog-2-label'), null);

  // The spec the editor writes.
  await page.click('text=Show as JSON');
  const spec = JSON.parse(await page.inputValue('#json-spec'));
  assert.deepEqual(spec.protocol.programs, [
    { label: 'quarter turn then turn', segments: [{ shear: { direction_deg: 90, strain: 0.5 } }, { turn: { from_deg: 90, to_deg: 180, strain: 1 } }] },
    { label: 'force at 30°', segments: [{ force: { direction_deg: 30, strain: 2 } }] },
  ]);
  assert.equal(spec.protocol.theta_deg, undefined);
  await page.click('#submit-job');
  await page.waitForFunction(() => /^#\/jobs\//.test(location.hash));
  const id = decodeURIComponent(await page.evaluate(() => location.hash.split('/')[2]));
  await waitFor(async () => (await api(server.base, `/api/v1/jobs/${id}`)).body.status === 'succeeded', { what: 'the program job' });
  await page.waitForSelector('#program-summary-table', { timeout: 60000 });
  await page.waitForFunction(() => window.shearlabView?.programs()?.paths?.length === 2);
  assert.equal(await page.$('#polar-eta12'), null, 'no polar map for a program job');
  assert.equal(await page.$('#compare-job'), null, 'Compare is of θ jobs');

  // The API's series (program columns) and summary: the independent side.
  const csv = (await api(server.base, `/api/v1/jobs/${id}/series`)).text.trim().split('\n');
  const cols = csv[0].split(',');
  const rows = csv.slice(1).map((r) => Object.fromEntries(r.split(',').map((v, k) => [cols[k], v === '' ? null : Number(v)])));
  assert.deepEqual(cols.slice(0, 5), ['program', 'segment', 'strain', 'segment_strain', 'direction_deg']);
  const sum = (await api(server.base, `/api/v1/jobs/${id}/summary`)).body.summary;
  const ss = sum.programs[0].segments[0].eta12_before;

  const info = await page.evaluate(() => window.shearlabView.programs());
  const [c12, c32, cpsi] = info.charts;
  for (const c of info.charts) {
    assert.deepEqual(c.series, ['P1: quarter turn then turn', 'P2: force at 30°']);
    // One boundary: program 1's shear → turn at γ = 0.5; program 2 has one segment.
    assert.deepEqual(c.marks.map((m) => m.x), [0.5]);
  }
  assert.match(c12.axes[1], /η12_SS/);
  assert.match(cpsi.axes[1], /ψ/);
  assert.match(c32.axes[0], /program/);

  // The traces as drawn (the charts' SVG, read back) equal the series over η12_SS, and ψ.
  const figures = await page.evaluate(() => window.shearlabView.programSvgs().map((t) => window.shearlabView.readFigure(t)));
  const marks = await page.evaluate(() => window.shearlabView.programSvgs().map((t) => [...new DOMParser().parseFromString(t, 'image/svg+xml').querySelectorAll('path.mark')].map((m) => Number(m.dataset.x))));
  assert.deepEqual(marks, [[0.5], [0.5], [0.5]], 'the exported figures mark the boundary');
  for (const [q, fig, scale, chart] of [['eta12', figures[0], ss, c12], ['eta32', figures[1], ss, c32], ['direction_deg', figures[2], 1, cpsi]]) {
    const tol = 1e-3 * (chart.yRange[1] - chart.yRange[0]);
    for (const program of [0, 1]) {
      const drawn = fig[`program-${program}|${['P1: quarter turn then turn', 'P2: force at 30°'][program]}`];
      const mine = rows.filter((r) => r.program === program);
      assert.equal(drawn.length, mine.length, `${q} of program ${program}: every point drawn`);
      mine.forEach((r, k) => {
        assert.ok(Math.abs(drawn[k][0] - r.strain) < 2e-3 * 3, `${q} strain ${drawn[k][0]} vs ${r.strain}`);
        assert.ok(Math.abs(drawn[k][1] - r[q] / scale) < tol, `${q} of program ${program} at γ = ${r.strain}: ${drawn[k][1]} vs ${r[q] / scale}`);
      });
    }
  }
  // ψ: the shear's 90°, the turn's 90° → 180° linear in strain, the solved force direction near 30°.
  const p0 = rows.filter((r) => r.program === 0);
  assert.ok(p0.filter((r) => r.segment === 0).every((r) => r.direction_deg === 90));
  assert.ok(p0.filter((r) => r.segment === 1).every((r) => Math.abs(r.direction_deg - (90 + 90 * r.segment_strain)) < 1e-9));
  const p1 = rows.filter((r) => r.program === 1);
  assert.ok(p1.some((r) => r.direction_deg !== 30), 'force control solves ψ (it is not held at d)');

  // The path taken: an independent integration (trapezoids of g (cos ψ, −sin ψ) over the
  // series' rows, g = 1 mm) against the page's, at every segment end.
  const trapezoid = (list) => {
    const out = [[0, 0]];
    for (let k = 1; k < list.length; k++) {
      const a = list[k - 1].direction_deg * RAD;
      const b = list[k].direction_deg * RAD;
      const dg = list[k].strain - list[k - 1].strain;
      const [x, z] = out.at(-1);
      out.push([x + (dg * (Math.cos(a) + Math.cos(b))) / 2, z - (dg * (Math.sin(a) + Math.sin(b))) / 2]);
    }
    return out;
  };
  for (const program of [0, 1]) {
    const mine = rows.filter((r) => r.program === program);
    const ref = trapezoid(mine);
    const taken = info.paths[program].points;
    near(taken.at(-1), ref.at(-1), 1e-4, `program ${program}: end of the path taken vs trapezoids`);
    const bend = mine.findIndex((r, k) => k > 0 && r.segment !== mine[k - 1].segment);
    if (bend > 0) near(taken.find((p) => Math.abs(p[1] + 0.5) < 1e-12 && Math.abs(p[0]) < 1e-12) || [NaN, NaN], ref[bend], 1e-9, 'the shear ends at (0, −0.5) mm');
  }
  // The turn: the page's path is exact for a direction linear in strain (the closed form).
  near(info.paths[0].points.at(-1), planned, 1e-9, 'shear then turn, as taken');
  // The force segment: the displacement perpendicular to the force is the server's sideways
  // drift ∫ sin(ψ − d) dγ times the gap; it is not zero (ψ is not d).
  const drift = sum.programs[1].segments[0].force.sideways_drift;
  const [x, z] = info.paths[1].points.at(-1);
  const d = 30 * RAD;
  const across = -x * Math.sin(d) - z * Math.cos(d);
  assert.ok(Math.abs(drift) > 1e-3, `drift ${drift}`);
  assert.ok(Math.abs(across - drift) <= 1e-4 * Math.abs(drift) + 1e-9, `perpendicular ${across} vs drift ${drift}`);
  // The planned force path (along d) and the taken one differ by that drift.
  const plannedForce = (await page.getAttribute('#program-taken-path path.planned[data-label="P2: force at 30°, as planned"]', 'data-end')).split(',').map(Number);
  near(plannedForce, [2 * Math.cos(d), -2 * Math.sin(d)], 1e-4, 'force planned along d');
  await screenshot(page, 'program-job');

  // At 390 px nothing is wider than the window.
  await page.setViewportSize({ width: 390, height: 844 });
  try {
    for (const hash of ['#/new', `#/jobs/${id}`]) {
      await page.goto(`${server.base}/${hash}`);
      if (hash === '#/new') {
        await page.selectOption('#field-protocol-mode', 'programs');
      } else await page.waitForSelector('#program-summary-table', { timeout: 60000 });
      await page.waitForTimeout(300);
      const w = await page.evaluate(() => ({ scroll: document.documentElement.scrollWidth, client: document.documentElement.clientWidth }));
      assert.ok(w.scroll <= w.client, `${hash}: ${w.scroll} px wide in ${w.client}`);
    }
    await screenshot(page, 'program-job-narrow');
  } finally {
    await page.setViewportSize({ width: 1280, height: 800 });
  }
  assert.deepEqual(problems, []);
});

test('a program that jams is said so: in the status, the job card and its trace', async () => {
  const created = await api(server.base, '/api/v1/jobs', {
    method: 'POST', headers: { 'content-type': 'application/json' },
    body: JSON.stringify({
      kind: 'gw', label: 'close to jamming', phi: 0.5795, output: { points: 100 },
      protocol: { programs: [
        { label: 'turn then on', segments: [{ shear: { direction_deg: 90, strain: 0.5 } }, { shear: { direction_deg: 20, strain: 5 } }] },
        { label: 'short quarter turn', segments: [{ shear: { direction_deg: 90, strain: 1 } }] }] },
    }),
  });
  assert.equal(created.status, 201, created.text);
  const id = created.body.id;
  const job = await waitFor(async () => {
    const j = (await api(server.base, `/api/v1/jobs/${id}`)).body;
    return ['succeeded', 'failed'].includes(j.status) && j;
  }, { what: 'the jamming program job' });
  assert.equal(job.status, 'succeeded', JSON.stringify(job.error));
  assert.equal(job.jammed.length, 1);
  const jam = job.jammed[0];
  assert.equal(jam.program, 0);
  await page.goto(`${server.base}/#/jobs/${id}`);
  await page.waitForSelector('#program-summary-table', { timeout: 60000 });
  assert.match(await page.textContent('#job-status'), /succeeded, 1 of 2 programs jammed/);
  assert.match(await page.textContent('.meta'), new RegExp(`P1 in segment ${jam.segment + 1} at γ = `));
  const series = await page.evaluate(() => window.shearlabView.programs().charts[0].series);
  assert.match(series[0], /^P1: turn then on \(jammed at γ = \d/);
  assert.equal(series[1], 'P2: short quarter turn');
});
