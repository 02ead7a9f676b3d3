// The cost estimate in the new-job form (issue 19.3): shown while typing, from the server's
// `POST /api/v1/estimate`, and changing when N changes; an invalid field says why there is
// no estimate yet; nothing is created by estimating.
import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import path from 'node:path';
import { startServer, startBrowser, api, waitFor, artifacts } from './harness.mjs';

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

const particleSteps = async () => Number(await page.getAttribute('#cost-particle-steps', 'data-value'));

test('the form shows the estimate while typing and it follows N', async () => {
  await page.goto(`${server.base}/#/new`);
  await page.selectOption('#field-kind', 'dem');
  await page.selectOption('#field-protocol-preshear', 'strain');
  await page.fill('#field-protocol-preshear-strain', '1');
  await page.fill('#field-protocol-theta_deg', '0, 90');
  await page.fill('#field-protocol-strain', '1');
  await page.fill('#field-dem-replicas', '2');
  const answered = page.waitForResponse((r) => r.url().endsWith('/api/v1/estimate') && r.request().postData()?.includes('"n":500'));
  await page.fill('#field-dem-n', '500');
  const first = await (await answered).json();
  await page.waitForSelector('#cost-particle-steps');
  await waitFor(async () => (await particleSteps()) === first.estimate.expected.particle_steps, { what: 'the estimate for N = 500' });
  const at500 = await particleSteps();
  assert.match(await page.textContent('#cost-estimate'), /particle-steps \(N = 500, 2 replicas, 6 tracks/);
  assert.match(await page.textContent('#cost-wall'), /wall time here/);

  // Typing a new N asks again (once typing pauses) and the figure follows: from N = 500 on
  // the steps per strain no longer grow with N, so the work is linear in N.
  await page.fill('#field-dem-n', '1000');
  await waitFor(async () => (await particleSteps()) !== at500, { what: 'the estimate to change with N' });
  const at1000 = await particleSteps();
  assert.ok(Math.abs(at1000 / at500 - 2) < 1e-9, `${at1000} / ${at500}`);
  assert.match(await page.textContent('#cost-estimate'), /N = 1000/);

  // An invalid N: the estimate says why it is missing, naming the field.
  await page.fill('#field-dem-n', '3');
  await page.waitForSelector('#cost-estimate[data-state="invalid"]');
  assert.match(await page.textContent('#cost-estimate'), /dem\.n: 3 is outside/);
  await page.screenshot({ path: path.join(artifacts, 'new-job-estimate.png'), fullPage: true });

  // Estimating created nothing.
  const list = await api(server.base, '/api/v1/jobs');
  assert.equal(list.body.jobs.length, 0);
});
