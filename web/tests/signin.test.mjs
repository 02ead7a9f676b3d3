// A shared server (`serve --auth token`): the dashboard asks for a token, refuses a wrong one
// with the server's reason, and once signed in lists the lab's jobs live (the events stream
// authenticates with the cookie), streams a job's points over the WebSocket, downloads its
// series, and signs out again.
import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { startServer, startBrowser, api, waitFor, parseCsv } from './harness.mjs';

let server;
let browser;
let page;

before(async () => {
  server = await startServer({ auth: 'token' });
  browser = await startBrowser();
  page = browser.context.pages()[0] || (await browser.context.newPage());
  page.on('pageerror', (e) => console.error('page error:', e.message));
});

after(async () => {
  await browser?.stop();
  await server?.stop();
});

const bearer = () => ({ authorization: `Bearer ${server.token}` });

test('sign in with a token, work live in the lab, sign out', async () => {
  // Without a token the API refuses, and the page asks for one.
  assert.equal((await api(server.base, '/api/v1/jobs')).status, 401);
  await page.goto(`${server.base}/#/`);
  await page.locator('#signin #token-input').waitFor();
  // A wrong token: the server's reason, still not signed in.
  await page.fill('#token-input', 'shl_0000000000000000_' + '0'.repeat(64));
  await page.click('#signin button[type=submit]');
  await page.locator('#signin [role=alert]', { hasText: 'not valid' }).waitFor();
  // The right one: the lab and scope in the header.
  await page.fill('#token-input', server.token);
  await page.click('#signin button[type=submit]');
  await page.locator('#whoami', { hasText: 'alpha · write' }).waitFor();
  assert.equal(await page.locator('#signin').isHidden(), true);

  // A job submitted elsewhere appears in the list by the events stream (cookie-authenticated).
  const spec = { kind: 'gw', phi: 0.5, label: 'signed in', protocol: { theta_deg: [0, 90], strain: 2 }, output: { points: 30 } };
  const created = await api(server.base, '/api/v1/jobs', { method: 'POST', headers: { ...bearer(), 'content-type': 'application/json' }, body: JSON.stringify(spec) });
  assert.equal(created.status, 201, created.text);
  const id = created.body.id;
  await page.locator(`a[href="#/jobs/${id}"]`).first().waitFor({ timeout: 30000 });

  // The job view streams over the WebSocket (cookie) and shows the finished job.
  await page.goto(`${server.base}/#/jobs/${id}`);
  await page.locator('#job-status[data-status=succeeded]').waitFor({ timeout: 30000 });
  // The series download (a plain link: the cookie) equals the API's series.
  const link = page.locator('#downloads a', { hasText: 'Series, CSV' });
  const [download] = await Promise.all([page.waitForEvent('download'), link.click()]);
  const fs = await import('node:fs');
  const file = fs.readFileSync(await download.path(), 'utf8');
  const fromApi = await api(server.base, `/api/v1/jobs/${id}/series`, { headers: bearer() });
  assert.equal(fromApi.status, 200);
  assert.deepEqual(parseCsv(file), parseCsv(fromApi.text));
  assert.equal(parseCsv(file).length, 2 * 31);

  // Signing out forgets the token: the page asks again.
  await page.click('#signout');
  await page.locator('#signin #token-input').waitFor();
  const cookies = await browser.context.cookies(server.base);
  assert.equal(cookies.some((c) => c.name === 'shearlab_token' && c.value), false);
  await waitFor(async () => (await page.locator('#whoami').count()) === 0, { what: 'signed out' });
});
