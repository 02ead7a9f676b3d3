// Test harness: the real `shearlab serve` (release binary, $SHEARLAB_BIN) on a temporary
// database and a free port, and Debian's Chromium driven by playwright-core with a fresh
// profile and no background networking (the test machine has no internet).
import { spawn, execFileSync } from 'node:child_process';
import { mkdtempSync, mkdirSync, rmSync, existsSync, readFileSync, copyFileSync } from 'node:fs';
import { tmpdir } from 'node:os';
import path from 'node:path';
import { fileURLToPath } from 'node:url';
import { chromium } from 'playwright-core';

const here = path.dirname(fileURLToPath(import.meta.url));
export const repo = path.resolve(here, '..', '..');
export const artifacts = path.join(repo, 'target', 'screenshots');

/// `auth: 'token'` serves a shared store: a lab `alpha` and a write token for it are made
/// with the admin CLI first (returned as `token`).
export async function startServer({ auth = 'none' } = {}) {
  const bin = process.env.SHEARLAB_BIN || path.join(repo, 'target', 'release', 'shearlab');
  const dir = mkdtempSync(path.join(tmpdir(), 'shearlab-web-'));
  const db = `sqlite://${dir}/lab.db`;
  let token = null;
  if (auth === 'token') {
    execFileSync(bin, ['admin', '--db', db, 'create-lab', 'alpha']);
    const out = execFileSync(bin, ['admin', '--db', db, 'create-token', '--lab', 'alpha', '--scope', 'write']).toString();
    token = out.trim().split('\n').pop();
  }
  const child = spawn(bin, ['serve', '--addr', '127.0.0.1:0', '--db', db, '--workers', '1', '--grace-secs', '1', '--auth', auth], {
    cwd: dir,
    stdio: ['ignore', 'pipe', 'pipe'],
    env: { ...process.env, RUST_LOG: 'warn' },
  });
  let log = '';
  child.stderr.on('data', (d) => { log += d; });
  const base = await new Promise((resolve, reject) => {
    let out = '';
    const timer = setTimeout(() => reject(new Error(`server did not start: ${log}`)), 20000);
    child.stdout.on('data', (d) => {
      out += d;
      const m = out.match(/listening on (http:\/\/\S+)/);
      if (m) {
        clearTimeout(timer);
        resolve(m[1]);
      }
    });
    child.on('exit', (code) => reject(new Error(`server exited ${code}: ${log}`)));
  });
  return {
    base,
    token,
    log: () => log,
    async stop() {
      child.kill('SIGTERM');
      await new Promise((r) => (child.exitCode !== null ? r() : child.on('exit', r)));
      rmSync(dir, { recursive: true, force: true });
    },
  };
}

export async function startBrowser() {
  const profile = mkdtempSync(path.join(tmpdir(), 'shearlab-chromium-'));
  const dist = process.env.SHEARLAB_WEB_DIST;
  mkdirSync(artifacts, { recursive: true });
  const context = await chromium.launchPersistentContext(profile, {
    executablePath: process.env.CHROMIUM || '/usr/bin/chromium',
    headless: true,
    acceptDownloads: true,
    viewport: { width: 1280, height: 800 },
    args: [
      '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
      '--disable-background-networking', '--disable-component-update', '--disable-sync',
      // Pages served by route() count as another address space: let them reach the server.
      ...(dist ? ['--disable-features=LocalNetworkAccessChecks'] : []),
    ],
  });
  // SHEARLAB_WEB_DIST=web/dist serves the dashboard's files from that directory instead of
  // the binary's embedded copy: for iterating on web/ without rebuilding the binary.
  if (dist) {
    const types = { '.js': 'text/javascript', '.css': 'text/css', '.html': 'text/html' };
    await context.route((url) => !url.pathname.startsWith('/api/') && url.hostname === '127.0.0.1', async (route) => {
      const url = new URL(route.request().url());
      const file = path.join(path.resolve(dist), url.pathname === '/' ? 'index.html' : url.pathname);
      if (!existsSync(file)) return route.continue();
      await route.fulfill({ body: readFileSync(file), contentType: types[path.extname(file)] || 'application/octet-stream' });
    });
  }
  return {
    context,
    async stop() {
      await context.close();
      rmSync(profile, { recursive: true, force: true });
    },
  };
}

export async function api(base, pathname, options = {}) {
  const res = await fetch(base + pathname, options);
  const text = await res.text();
  let body = text;
  try {
    body = JSON.parse(text);
  } catch {
    /* text */
  }
  return { status: res.status, body, text, headers: res.headers };
}

export async function waitFor(fn, { timeout = 60000, interval = 100, what = 'condition' } = {}) {
  const end = Date.now() + timeout;
  for (;;) {
    const v = await fn();
    if (v) return v;
    if (Date.now() > end) throw new Error(`timed out waiting for ${what}`);
    await new Promise((r) => setTimeout(r, interval));
  }
}

/// Parse the series CSV: [{theta_deg, strain, eta12, eta32}] in seq order.
export function parseCsv(text) {
  const [head, ...rows] = text.trim().split('\n');
  const cols = head.split(',');
  const at = (n) => cols.indexOf(n);
  const [t, s, a, b] = ['theta_deg', 'strain', 'eta12', 'eta32'].map(at);
  return rows.map((r) => {
    const v = r.split(',').map(Number);
    return { theta_deg: v[t], strain: v[s], eta12: v[a], eta32: v[b] };
  });
}

/// A full-page screenshot into target/screenshots/ (SHEARLAB_DOC_SCREENSHOTS=1: docs/ too).
/// `what`: a locator to shoot that element alone (a section of a long page).
export async function screenshot(page, name, what = null) {
  const file = path.join(artifacts, `${name}.png`);
  if (what) await what.screenshot({ path: file });
  else await page.screenshot({ path: file, fullPage: true });
  if (process.env.SHEARLAB_DOC_SCREENSHOTS) {
    const docs = path.join(repo, 'docs', 'screenshots');
    mkdirSync(docs, { recursive: true });
    copyFileSync(file, path.join(docs, `${name}.png`));
  }
}
