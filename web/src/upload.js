// Upload page for experiment files: each chosen file is sent on its own to
// POST /api/v1/jobs/{id}/data (multipart, field `file`, with its name), with upload progress,
// and the server's answer is shown per file: the stored result, or its problem details with
// every error's field (line and column) and message.
import { getJSON, el, jobName, jobPath, authHeaders } from './api.js';

function send(url, file, onProgress) {
  return new Promise((resolve) => {
    const xhr = new XMLHttpRequest();
    xhr.open('POST', url);
    for (const [k, v] of Object.entries(authHeaders())) xhr.setRequestHeader(k, v);
    xhr.upload.onprogress = (e) => e.lengthComputable && onProgress(e.loaded / e.total);
    xhr.onload = () => {
      let body = xhr.responseText;
      try {
        body = JSON.parse(body);
      } catch {
        /* plain text */
      }
      resolve({ status: xhr.status, body });
    };
    xhr.onerror = () => resolve({ status: 0, body: { detail: 'the connection failed' } });
    const form = new FormData();
    form.append('file', file, file.name);
    xhr.send(form);
  });
}

function problemView(status, body) {
  if (typeof body !== 'object' || !body) return el('p', {}, `HTTP ${status}: ${body}`);
  const errors = Array.isArray(body.errors) ? body.errors : [];
  const keys = [...new Set(errors.flatMap((e) => Object.keys(e)))];
  return el('div', { class: 'problem', role: 'alert' },
    el('strong', {}, `${body.title || 'Rejected'} (${status})`), el('p', {}, body.detail || ''),
    errors.length ? el('div', { class: 'table-wrap' }, el('table', { class: 'upload-errors' },
      el('thead', {}, el('tr', {}, ...keys.map((k) => el('th', { scope: 'col' }, k)))),
      el('tbody', {}, ...errors.map((e) => el('tr', {}, ...keys.map((k) => el('td', {}, e[k] ?? '—'))))))) : null);
}

export function uploadView(root, preselect) {
  const jobSel = el('select', { id: 'upload-job' }, el('option', { value: '' }, '— choose an experiment job —'));
  const jobId = el('input', { id: 'upload-job-id', type: 'text', placeholder: 'or paste a job id', autocomplete: 'off', value: preselect || null });
  const files = el('input', { id: 'upload-files', type: 'file', multiple: true, accept: '.csv,.txt,.tsv,.json,text/*,application/json' });
  const results = el('div', { id: 'upload-results', 'aria-live': 'polite' });
  const button = el('button', { type: 'submit', id: 'upload-submit' }, 'Upload');
  const form = el('form', { id: 'upload-form', onsubmit: submit },
    el('div', { class: 'field' }, el('label', { for: 'upload-job' }, 'Experiment job'), jobSel),
    el('div', { class: 'field' }, el('label', { for: 'upload-job-id' }, 'Job id'), jobId),
    el('div', { class: 'field' }, el('label', { for: 'upload-files' }, 'Files (one per θ, or one with a θ column)'), files,
      el('small', { class: 'hint' }, 'CSV with a header and a units row (time s/ms/min, F_parallel and F_perp in N/mN/µN, optional displacements m/mm/µm), instrument text exports (tab separated, UTF-8 or UTF-16, decimal point or comma), or this service\'s JSON export.')),
    button);

  root.append(el('section', { class: 'card' }, el('h1', {}, 'Upload experiment data'),
    el('p', { class: 'muted' }, 'Create the experiment job first (New job → JSON editor, kind "experiment"), then upload its files here. A rejected file leaves nothing stored; the errors name the line and column.'),
    form, results));

  jobSel.addEventListener('change', () => { if (jobSel.value) jobId.value = jobSel.value; });
  getJSON('/api/v1/jobs?kind=experiment&limit=100').then((page) => {
    for (const j of page.jobs) jobSel.append(el('option', { value: j.id }, `${jobName(j)} (φ = ${j.phi}, ${j.status})`));
  }).catch(() => {});

  async function submit(e) {
    e.preventDefault();
    results.replaceChildren();
    const id = jobId.value.trim();
    if (!id) {
      results.append(el('p', { class: 'problem', role: 'alert' }, 'Choose a job or paste its id.'));
      return;
    }
    if (!files.files.length) {
      results.append(el('p', { class: 'problem', role: 'alert' }, 'Choose at least one file.'));
      return;
    }
    button.disabled = true;
    for (const file of files.files) {
      const bar = el('progress', { max: 100, value: 0, 'aria-label': `upload of ${file.name}` });
      const out = el('div');
      results.append(el('section', { class: 'upload', 'data-file': file.name }, el('h3', {}, file.name, ` (${file.size} bytes) `), bar, out));
      const { status, body } = await send(`${jobPath(id)}/data`, file, (f) => { bar.value = Math.round(100 * f); });
      bar.value = 100;
      out.replaceChildren(status >= 200 && status < 300
        ? el('div', { class: 'ok' }, el('strong', {}, `Stored (${status}). `), el('a', { href: `#/jobs/${id}` }, 'Open the job'),
          el('pre', {}, typeof body === 'string' ? body : JSON.stringify(body, null, 2)))
        : problemView(status, body));
    }
    button.disabled = false;
  }

  return () => {};
}
