// Jobs list: newest first from GET /api/v1/jobs (cursor pages), kept live by the events
// stream (status, progress, points; unseen jobs are fetched and added). Filter by kind,
// status and text (label, tags, id); sort by any column. The set-up column says what tells
// runs apart (strain, preshear; N, μ, replicas; what a fit frees).
import { getJSON, request, onJobEvent, el, fmt, thetaText, setupText, duration, jobPath, TERMINAL, jobName, statusOf } from './api.js';

const COLUMNS = [
  ['kind', 'Kind', (j) => j.kind],
  ['phi', 'φ', (j) => j.phi],
  ['theta', 'θ', (j) => (j.spec?.protocol?.theta_deg || []).length],
  ['setup', 'Set-up', (j) => setupText(j.spec)],
  ['status', 'Status', (j) => j.status],
  ['progress', 'Progress', (j) => j.progress],
  ['points', 'Points', (j) => j.points],
  ['created', 'Created', (j) => j.created_at],
  ['label', 'Label / tags', (j) => (j.label || '') + (j.tags || []).join(' ')],
];

function eta(job) {
  if (job.status !== 'running' || !job.started_at || !(job.progress > 0) || job.progress >= 1) return null;
  const elapsed = (Date.now() - job.started_at) / 1000;
  return (elapsed * (1 - job.progress)) / job.progress;
}

export function jobsView(root) {
  const jobs = new Map();
  let cursor = null;
  let sort = { key: 'created', dir: -1 };
  const filter = { kind: '', status: '', text: '' };

  const kindSel = el('select', { id: 'f-kind', onchange: (e) => { filter.kind = e.target.value; render(); } },
    el('option', { value: '' }, 'all kinds'), el('option', { value: 'gw' }, 'gw'),
    el('option', { value: 'dem' }, 'dem'), el('option', { value: 'experiment' }, 'experiment'));
  const statusSel = el('select', { id: 'f-status', onchange: (e) => { filter.status = e.target.value; render(); } },
    el('option', { value: '' }, 'any status'),
    ...['queued', 'running', 'cancel_requested', 'succeeded', 'failed', 'cancelled'].map((s) => el('option', { value: s }, s)));
  const text = el('input', { id: 'f-text', type: 'search', placeholder: 'label, tag or id', oninput: (e) => { filter.text = e.target.value.toLowerCase(); render(); } });
  const tbody = el('tbody');
  const head = el('tr');
  const more = el('button', { type: 'button', class: 'secondary', onclick: () => load(cursor) }, 'Load older jobs');
  const count = el('p', { class: 'muted', role: 'status' });
  // Selection: a box per row; the selected jobs are compared (each in its source's menu) or
  // deleted (after a confirmation naming them).
  const selected = new Set();
  const selInfo = el('span', { id: 'jobs-selection', class: 'muted', 'aria-live': 'polite' });
  const compareSel = el('button', { type: 'button', class: 'secondary', id: 'jobs-compare', disabled: true, onclick: () => {
    location.hash = `#/compare?${[...selected].map((id) => `job=${encodeURIComponent(id)}`).join('&')}`;
  } }, 'Compare selected');
  const deleteSel = el('button', { type: 'button', class: 'secondary', id: 'jobs-delete', disabled: true, onclick: askDelete }, 'Delete selected');
  const selTools = el('div', { class: 'row', id: 'jobs-selection-tools' }, compareSel, deleteSel, selInfo);
  function selectionChanged() {
    for (const id of [...selected]) if (!jobs.has(id)) selected.delete(id);
    compareSel.disabled = selected.size === 0;
    deleteSel.disabled = selected.size === 0;
    selInfo.textContent = selected.size ? `${selected.size} selected` : 'Select jobs with their boxes to compare or delete them.';
  }
  function askDelete() {
    const names = [...selected].map((id) => jobName(jobs.get(id)));
    const yes = el('button', { type: 'button', id: 'jobs-delete-confirm', onclick: () => removeSelected() }, `Yes, delete ${selected.size}`);
    const no = el('button', { type: 'button', class: 'secondary', id: 'jobs-delete-keep', onclick: () => { selTools.replaceChildren(compareSel, deleteSel, selInfo); deleteSel.focus(); } }, 'Keep them');
    selTools.replaceChildren(el('div', { class: 'confirm row', role: 'alertdialog', 'aria-label': 'confirm delete' },
      el('span', {}, `Delete ${names.length === 1 ? `“${names[0]}”` : `${names.length} jobs (${names.map((n) => `“${n}”`).join(', ')})`} with ${names.length === 1 ? 'its' : 'their'} points and files? This cannot be undone.`), yes, no));
    yes.focus();
  }
  async function removeSelected() {
    const failed = [];
    for (const id of [...selected]) {
      try {
        await request(jobPath(id), { method: 'DELETE' });
        jobs.delete(id);
        selected.delete(id);
      } catch (e) {
        failed.push(`${jobName(jobs.get(id))}: ${e.message}`);
      }
    }
    selTools.replaceChildren(compareSel, deleteSel, selInfo);
    render();
    if (failed.length) selInfo.textContent = `Not deleted: ${failed.join('; ')}`;
  }

  root.append(
    el('section', { class: 'card' },
      el('div', { class: 'row spread' },
        el('h1', {}, 'Jobs'),
        el('a', { class: 'button', href: '#/new' }, 'New job')),
      el('div', { class: 'filters' },
        el('label', {}, 'Kind ', kindSel), el('label', {}, 'Status ', statusSel), el('label', {}, 'Search ', text)),
      selTools,
      el('div', { class: 'table-wrap' }, el('table', { class: 'jobs', id: 'jobs-table' }, el('thead', {}, head), tbody)),
      count, more));

  function header() {
    head.replaceChildren(el('th', { scope: 'col' }, el('span', { class: 'visually-hidden' }, 'select')), ...COLUMNS.map(([key, title]) => {
      const active = sort.key === key;
      return el('th', { scope: 'col', 'aria-sort': active ? (sort.dir > 0 ? 'ascending' : 'descending') : 'none' },
        el('button', { type: 'button', class: 'sort', 'data-key': key, onclick: () => { sort = { key, dir: active ? -sort.dir : 1 }; render(); } },
          title, active ? (sort.dir > 0 ? ' ▲' : ' ▼') : ''));
    }), el('th', { scope: 'col' }, 'ETA'));
  }

  function row(job) {
    const pct = Math.round((job.progress || 0) * 100);
    const e = job.status === 'running' ? (job.eta_s ?? eta(job)) : null;
    const tags = (job.tags || []).map((t) => el('span', { class: 'tag' }, t));
    const box = el('input', { type: 'checkbox', class: 'select-job', 'data-job': job.id, 'aria-label': `select ${jobName(job)}`, checked: selected.has(job.id) });
    box.addEventListener('change', () => { if (box.checked) selected.add(job.id); else selected.delete(job.id); selectionChanged(); });
    return el('tr', { 'data-job': job.id, 'data-status': job.status },
      el('td', {}, box),
      el('td', {}, el('a', { href: `#/jobs/${job.id}` }, job.kind)),
      el('td', { class: 'num' }, fmt(job.phi)),
      el('td', {}, thetaText(job.spec)),
      el('td', { 'data-col': 'setup' }, setupText(job.spec)),
      el('td', {}, (({ text, cls }) => el('span', { class: `status ${cls}` }, text))(statusOf(job))),
      el('td', {}, el('progress', { max: 100, value: pct, 'aria-label': `progress ${pct}%` }), ` ${pct}%`),
      el('td', { class: 'num', 'data-col': 'points' }, job.points ?? 0),
      el('td', {}, new Date(job.created_at).toLocaleString()),
      el('td', {}, el('a', { href: `#/jobs/${job.id}` }, jobName(job)), ' ', tags),
      el('td', {}, e === null ? '—' : duration(e)));
  }

  function render() {
    // Re-rendering replaces rows and headers: keep the keyboard focus where it was.
    const active = document.activeElement;
    const focusRow = active?.closest?.('tr[data-job]')?.dataset.job;
    const focusLink = active?.closest?.('td') ? [...active.closest('tr').querySelectorAll('a, input')].indexOf(active) : -1;
    const focusSort = active?.dataset?.key;
    header();
    const col = COLUMNS.find((c) => c[0] === sort.key);
    const list = [...jobs.values()].filter((j) =>
      (!filter.kind || j.kind === filter.kind) &&
      (!filter.status || j.status === filter.status) &&
      (!filter.text || `${j.label || ''} ${(j.tags || []).join(' ')} ${j.id}`.toLowerCase().includes(filter.text)));
    list.sort((a, b) => {
      const x = col[2](a);
      const y = col[2](b);
      return (x < y ? -1 : x > y ? 1 : 0) * sort.dir;
    });
    tbody.replaceChildren(...list.map(row));
    count.textContent = `${list.length} of ${jobs.size} loaded jobs shown`;
    if (focusSort) head.querySelector(`[data-key="${focusSort}"]`)?.focus();
    else if (focusRow && focusLink >= 0) tbody.querySelector(`tr[data-job="${focusRow}"]`)?.querySelectorAll('a, input')[focusLink]?.focus();
    selectionChanged();
    more.hidden = !cursor;
  }

  async function load(after) {
    const q = new URLSearchParams({ limit: '50' });
    if (after) q.set('cursor', after);
    try {
      const page = await getJSON(`/api/v1/jobs?${q}`);
      // A job an event already refreshed is newer than this page of the list.
      for (const j of page.jobs) if (!jobs.has(j.id)) jobs.set(j.id, j);
      cursor = page.next_cursor || null;
      render();
    } catch (e) {
      count.textContent = `Cannot list jobs: ${e.message}`;
    }
  }

  // Jobs being fetched, and those whose events arrived meanwhile (fetched again, so that a
  // change during the request is never lost).
  const pending = new Set();
  const dirty = new Set();
  async function refresh(id) {
    if (pending.has(id)) {
      dirty.add(id);
      return;
    }
    pending.add(id);
    try {
      do {
        dirty.delete(id);
        jobs.set(id, await getJSON(jobPath(id)));
      } while (dirty.has(id));
      render();
    } catch {
      /* deleted meanwhile */
    } finally {
      pending.delete(id);
    }
  }
  const off = onJobEvent((ev) => {
    const known = jobs.get(ev.id);
    // A new job, or one that just started (its started_at is needed for the ETA).
    if (!known || pending.has(ev.id) || (known.status !== 'running' && ev.status === 'running')) {
      refresh(ev.id);
      return;
    }
    Object.assign(known, { status: ev.status, progress: ev.progress, points: ev.points });
    render();
  });
  // The events stream tells status changes; progress, points and ETA of running jobs are
  // read from the jobs themselves every few seconds.
  const tick = setInterval(() => {
    const running = [...jobs.values()].filter((j) => j.status === 'running' || j.status === 'cancel_requested');
    for (const j of running.slice(0, 20)) refresh(j.id);
  }, 3000);
  load(null);
  return () => {
    off();
    clearInterval(tick);
  };
}

export { TERMINAL };
