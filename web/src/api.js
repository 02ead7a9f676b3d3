// Talking to the shearlab API v1 (same origin): JSON requests, problem+json errors, the
// server-sent events of job status changes, and small formatting helpers shared by views.

export class Problem extends Error {
  constructor(status, body) {
    super(body?.detail || body?.title || `HTTP ${status}`);
    this.status = status;
    this.body = body || {};
    this.errors = Array.isArray(body?.errors) ? body.errors : [];
  }
}

async function decode(res) {
  const type = res.headers.get('content-type') || '';
  if (type.includes('json')) return res.json();
  return res.text();
}

// A shared server (`serve --auth token`) wants a lab's token. It is kept in localStorage and
// mirrored into the `shearlab_token` cookie (SameSite=Strict), because EventSource, WebSocket
// and download links cannot carry a header; the server takes the cookie for reads only, so
// every write below also sends the Authorization header.
const TOKEN_KEY = 'shearlab_token';

export function storedToken() {
  try {
    return localStorage.getItem(TOKEN_KEY) || '';
  } catch {
    return '';
  }
}

export function setToken(token) {
  try {
    if (token) localStorage.setItem(TOKEN_KEY, token);
    else localStorage.removeItem(TOKEN_KEY);
  } catch {
    /* private mode: the cookie still works for this session */
  }
  document.cookie = token
    ? `${TOKEN_KEY}=${encodeURIComponent(token)}; path=/; SameSite=Strict`
    : `${TOKEN_KEY}=; path=/; max-age=0; SameSite=Strict`;
}

// A page opened later finds the token in localStorage: put it back into the cookie.
if (storedToken()) setToken(storedToken());

export function authHeaders(headers = {}) {
  const token = storedToken();
  return token ? { ...headers, authorization: `Bearer ${token}` } : headers;
}

export async function request(path, options = {}) {
  return (await answer(path, options)).body;
}

/// A request's body with its status (201 created, 200 an identical job already there).
export async function answer(path, options = {}) {
  const res = await fetch(path, { ...options, headers: authHeaders(options.headers || {}) });
  const body = await decode(res).catch(() => null);
  if (!res.ok) {
    const problem = new Problem(res.status, typeof body === 'object' ? body : { detail: body });
    if (res.status === 401) window.dispatchEvent(new CustomEvent('shearlab:unauthorized', { detail: problem }));
    throw problem;
  }
  return { status: res.status, body };
}

/// Labels a user gave to a resubmission that opened an existing identical job, kept in this
/// browser as notes of that job (the server keeps the job as first submitted).
const NOTES_KEY = 'shearlab.resubmitted-labels';
export function resubmittedLabels(id) {
  try {
    return JSON.parse(localStorage.getItem(NOTES_KEY) || '{}')[id] || [];
  } catch {
    return [];
  }
}
export function noteResubmission(id, label) {
  let all = {};
  try {
    all = JSON.parse(localStorage.getItem(NOTES_KEY) || '{}');
  } catch {
    /* a broken store starts again */
  }
  const list = all[id] || [];
  if (label && !list.includes(label)) list.push(label);
  all[id] = list;
  localStorage.setItem(NOTES_KEY, JSON.stringify(all));
  sessionStorage.setItem('shearlab.opened-existing', JSON.stringify({ id, label: label || '' }));
}

export const getJSON = (path) => request(path);

export const postJSON = (path, value, headers = {}) =>
  request(path, {
    method: 'POST',
    headers: { 'content-type': 'application/json', ...headers },
    body: JSON.stringify(value),
  });

export const jobPath = (id) => `/api/v1/jobs/${encodeURIComponent(id)}`;

export const TERMINAL = new Set(['succeeded', 'failed', 'cancelled']);

/// One EventSource for the whole page: `job` events ({id, kind, status, progress, points, phi}).
let events = null;
const listeners = new Set();
export function onJobEvent(fn) {
  listeners.add(fn);
  if (!events) {
    events = new EventSource('/api/v1/events');
    events.addEventListener('job', (e) => {
      let data;
      try {
        data = JSON.parse(e.data);
      } catch {
        return;
      }
      for (const l of listeners) l(data);
    });
    const conn = document.getElementById('conn');
    events.onopen = () => conn && (conn.textContent = 'live');
    events.onerror = () => conn && (conn.textContent = 'reconnecting…');
  }
  return () => listeners.delete(fn);
}

export function fmt(v, digits = 4) {
  if (v === null || v === undefined || Number.isNaN(v)) return '—';
  if (typeof v !== 'number') return String(v);
  if (v === 0) return '0';
  const a = Math.abs(v);
  if (a >= 1e4 || a < 1e-3) return v.toExponential(2);
  return Number(v.toPrecision(digits)).toString();
}

export function thetaText(spec) {
  const programs = spec?.protocol?.programs;
  if (Array.isArray(programs)) return `${programs.length} flow program${programs.length === 1 ? '' : 's'}`;
  const t = spec?.protocol?.theta_deg;
  if (!Array.isArray(t)) return t === undefined ? '—' : `${t}°`;
  if (t.length === 1) return `${t[0]}°`;
  const lo = Math.min(...t);
  const hi = Math.max(...t);
  return `sweep ${lo}…${hi}° (${t.length})`;
}

/// What tells runs apart in a list, in a few words: the strain after the rotation, the
/// preshear, and for a simulation N, μ and the replicas; for a fit what it frees.
export function setupText(spec) {
  const p = spec?.protocol || {};
  const parts = [];
  const dem = spec?.dem;
  if (dem) {
    if (dem.n !== undefined) parts.push(`N = ${dem.n}`);
    if (Number.isFinite(dem.mu)) parts.push(`μ = ${dem.mu}`);
    if (dem.replicas > 1) parts.push(`${dem.replicas} replicas`);
  }
  if (spec?.fit) parts.push(`frees ${Object.keys(spec.fit.parameters || {}).join(', ') || '—'}`);
  if (Number.isFinite(p.preshear?.strain)) parts.push(`γp = ${p.preshear.strain}`);
  else if (p.preshear === 'steady' || p.preshear === undefined) parts.push('steady preshear');
  if (Number.isFinite(p.strain)) parts.push(`γ = ${p.strain}`);
  return parts.join(', ');
}

export function duration(s) {
  if (s === null || s === undefined || !Number.isFinite(s)) return '—';
  if (s < 1) return '<1 s';
  if (s < 90) return `${Math.round(s)} s`;
  if (s < 5400) return `${Math.round(s / 60)} min`;
  return `${(s / 3600).toFixed(1)} h`;
}

export function el(tag, attrs = {}, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (v === null || v === undefined || v === false) continue;
    if (k === 'class') e.className = v;
    else if (k === 'text') e.textContent = v;
    else if (k.startsWith('on')) e.addEventListener(k.slice(2), v);
    else e.setAttribute(k, v === true ? '' : v);
  }
  for (const c of children.flat()) {
    if (c === null || c === undefined || c === false) continue;
    e.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
  return e;
}

export function jobName(job) {
  return job.label || `${job.kind} ${job.id.slice(0, 8)}`;
}

/// A preshear in words: "steady" is the exact steady state, {strain: γp} a shear from rest.
export function preshearText(p) {
  if (p === undefined || p === null || p === 'steady') return 'steady state of shear along e1 (exact)';
  if (typeof p === 'object' && Number.isFinite(p.strain)) return `γ = ${fmt(p.strain)} of shear from rest`;
  if (typeof p === 'string') return p;
  return Object.entries(p).map(([k, v]) => `${k.replace(/_/g, ' ')} ${typeof v === 'object' ? JSON.stringify(v) : v}`).join(', ');
}

/// A job's status in words and the class to colour it: a succeeded job in which some angles
/// jammed is "succeeded, k of n angles jammed" (a warning colour, not the green of a full
/// success).
export function statusOf(job) {
  const jammed = (job.jammed || []).length;
  const t = job.spec?.protocol?.theta_deg;
  const programs = job.spec?.protocol?.programs;
  const n = Array.isArray(programs) ? programs.length : Array.isArray(t) ? t.length : 1;
  const what = Array.isArray(programs) ? 'program' : 'angle';
  if (job.status === 'succeeded' && jammed) return { text: `succeeded, ${jammed} of ${n} ${what}${n === 1 ? '' : 's'} jammed`, cls: 's-partial' };
  const words = { cancel_requested: 'cancelling', awaiting_data: 'awaiting data' };
  return { text: words[job.status] || job.status, cls: `s-${job.status}` };
}
