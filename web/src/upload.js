// Upload page for experiment files, in two steps. 1. Preview: the chosen file is sent with the
// parameters to POST /api/v1/jobs/{id}/data/preview, which stores nothing and says how the
// file was read (encoding, format, delimiter, decimal separator, label column, blocks), each
// column with its unit and the channel it was taken for, the first rows as written and as
// numbers, every choice made and every problem with its line, column and field. The user
// fixes what is wrong on the page — a column's channel (which becomes the `columns` mapping),
// θ, the rotation time, η12_SS, the decimal separator, the force axes, a rotational
// rheometer's preshear and rotation blocks — and the preview follows. Every block is shown
// with its name, columns and rows, marked used or not and why (`blocks[].conversion`). 2. Store: the same file and parameters to POST /api/v1/jobs/{id}/data.
import { getJSON, el, jobName, jobPath, authHeaders } from './api.js';

const CHANNELS = ['', 'time', 'F_parallel', 'F_perp', 'Fx', 'Fz', 'x', 'z', 'theta_deg', 'index',
  'shear_stress', 'shear_rate', 'viscosity', 'strain', 'torque'];

function send(url, file, params, onProgress) {
  return new Promise((resolve) => {
    const xhr = new XMLHttpRequest();
    xhr.open('POST', url);
    for (const [k, v] of Object.entries(authHeaders())) xhr.setRequestHeader(k, v);
    if (onProgress) xhr.upload.onprogress = (e) => e.lengthComputable && onProgress(e.loaded / e.total);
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
    for (const [k, v] of Object.entries(params)) if (v !== '') form.append(k, v);
    form.append('file', file, file.name);
    xhr.send(form);
  });
}

function table(id, head, rows) {
  return el('div', { class: 'table-wrap' }, el('table', { id },
    el('thead', {}, el('tr', {}, ...head.map((h) => el('th', { scope: 'col' }, h)))),
    el('tbody', {}, ...rows.map((r) => el('tr', {}, ...r.map((c) => (c instanceof Node ? el('td', {}, c) : el('td', {}, c ?? '—'))))))));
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
  const field = (id, label, control, hint) => el('div', { class: 'field' }, el('label', { for: id }, label), control, hint ? el('small', { class: 'hint' }, hint) : null);
  const input = (id, placeholder) => el('input', { id, type: 'text', autocomplete: 'off', inputmode: 'decimal', placeholder });
  const jobSel = el('select', { id: 'upload-job' }, el('option', { value: '' }, '— choose an experiment job —'));
  const jobId = el('input', { id: 'upload-job-id', type: 'text', placeholder: 'or paste a job id', autocomplete: 'off', value: preselect || null });
  const jobInfo = el('p', { id: 'upload-job-info', class: 'muted' });
  const files = el('input', { id: 'upload-files', type: 'file', accept: '.csv,.txt,.tsv,.dat,.json,text/*,application/json' });
  const theta = input('upload-theta', 'from the file, or the job’s only angle');
  const rotation = input('upload-rotation', '0');
  const eta12ss = input('upload-eta12ss', 'from the file’s preshear');
  const decimal = el('select', { id: 'upload-decimal' }, ...['auto', 'point', 'comma'].map((d) => el('option', { value: d }, d)));
  const columns = el('input', { id: 'upload-columns', type: 'text', autocomplete: 'off', placeholder: 'e.g. F_parallel:Force parallel,F_perp:Kraft 2' });
  const axes = el('select', { id: 'upload-force-axes' }, el('option', { value: '' }, '— (F_parallel/F_perp columns)'), el('option', { value: 'flow' }, 'flow: Fx = F∥, Fz = F⊥'), el('option', { value: 'stage' }, 'stage: x along e1, z along e3'));
  const blockMenu = (id) => el('select', { id }, el('option', { value: '' }, 'as the rates say'));
  const preshearBlock = blockMenu('upload-preshear-block');
  const rotationBlock = blockMenu('upload-rotation-block');
  const preview = el('div', { id: 'upload-preview', 'aria-live': 'polite' });
  const results = el('div', { id: 'upload-results', 'aria-live': 'polite' });
  const previewButton = el('button', { type: 'button', id: 'upload-preview-button', class: 'secondary', onclick: () => { shown = ''; runPreview(); } }, 'Preview');
  const button = el('button', { type: 'submit', id: 'upload-submit', disabled: true }, 'Store');
  const form = el('form', { id: 'upload-form', onsubmit: submit },
    field('upload-job', 'Experiment job', jobSel), field('upload-job-id', 'Job id', jobId), jobInfo,
    field('upload-files', 'File (one run: one angle, or several with a θ column, θ lines or θ per block)', files,
      'CSV, tab-separated instrument exports (label column, intervals, [step] sections, units in a row or in the header, UTF-8 or UTF-16, decimal point or comma), or this service’s JSON export. docs/experiments-files.md lists them.'),
    el('h2', {}, 'How to read it'),
    field('upload-theta', 'θ [deg] (one, or one per block: 90,180)', theta),
    field('upload-rotation', 'Rotation time on the file’s clock [s]', rotation, 'rows before it are the preshear'),
    field('upload-eta12ss', 'η12_SS [Pa·s] (only for a file without preshear rows)', eta12ss),
    field('upload-decimal', 'Decimal separator', decimal),
    field('upload-columns', 'Column mapping (channel:column, …; wins over the names)', columns, 'set it here or with the channel menus of the columns below'),
    field('upload-force-axes', 'Axes of Fx/Fz columns', axes),
    field('upload-preshear-block', 'Preshear block (rotational rheometer)', preshearBlock, 'default: the constant-rate block before the first that reverses its rate'),
    field('upload-rotation-block', 'Rotation block (rotational rheometer)', rotationBlock, 'default: the block after the preshear'),
    el('div', { class: 'row' }, previewButton, button));

  root.append(el('section', { class: 'card' }, el('h1', {}, 'Upload experiment data'),
    el('p', { class: 'muted' }, 'Create the experiment job first (New job → kind experiment). Choose a file: its preview shows how it is read; fix what is wrong, then store it. Nothing is stored before “Store”, and a rejected file leaves nothing.'),
    form, preview, results));

  let job = null;
  async function loadJob() {
    const id = jobId.value.trim();
    job = null;
    jobInfo.textContent = '';
    if (!id) return;
    try {
      job = await getJSON(jobPath(id));
      const p = job.spec?.protocol || {};
      jobInfo.textContent = `${jobName(job)}: ${job.kind}, ${job.status}; θ = ${(p.theta_deg || []).join(', ')}°, rate ${p.rate ?? '—'} 1/s, preshear ${p.preshear?.strain ?? '—'}, strain ${p.strain}`;
    } catch (e) {
      jobInfo.textContent = `job ${id}: ${e.message}`;
    }
  }
  jobSel.addEventListener('change', () => { if (jobSel.value) { jobId.value = jobSel.value; loadJob().then(runPreview); } });
  jobId.addEventListener('change', () => loadJob().then(runPreview));
  getJSON('/api/v1/jobs?kind=experiment&limit=100').then(async (page) => {
    for (const j of page.jobs) jobSel.append(el('option', { value: j.id }, `${jobName(j)} (φ = ${j.phi}, ${j.status})`));
    // Opened from a job: the menu shows it (read on its own when it is not in the first page).
    if (preselect && !page.jobs.some((j) => j.id === preselect)) {
      const j = await getJSON(jobPath(preselect)).catch(() => null);
      if (j?.kind === 'experiment') jobSel.append(el('option', { value: j.id }, `${jobName(j)} (φ = ${j.phi}, ${j.status})`));
    }
    if (preselect && [...jobSel.options].some((o) => o.value === preselect)) jobSel.value = preselect;
  }).catch(() => {});
  if (preselect) loadJob();
  files.addEventListener('change', () => runPreview());
  for (const c of [theta, rotation, eta12ss, columns]) c.addEventListener('change', () => runPreview());
  for (const c of [decimal, axes, preshearBlock, rotationBlock]) c.addEventListener('change', () => runPreview());

  // The block menus list the blocks of the last preview, keeping what is chosen.
  function fillBlockMenus(blocks) {
    for (const menu of [preshearBlock, rotationBlock]) {
      const keep = menu.value;
      menu.replaceChildren(el('option', { value: '' }, 'as the rates say'),
        ...blocks.map((b) => el('option', { value: String(b.number), selected: String(b.number) === keep }, `${b.number}: ${b.name ?? `line ${b.line}`}`)));
      menu.value = blocks.some((b) => String(b.number) === keep) ? keep : '';
    }
  }

  function params() {
    return {
      theta_deg: theta.value.trim(), rotation_at_s: rotation.value.trim(), eta12_ss_pa_s: eta12ss.value.trim(),
      decimal: decimal.value === 'auto' ? '' : decimal.value, columns: columns.value.trim(), force_axes: axes.value,
      preshear_block: preshearBlock.value, rotation_block: rotationBlock.value,
    };
  }

  // A column's channel menu rewrites the mapping: every column given a channel, by its name.
  function setChannel(name, channel) {
    const entries = columns.value.split(',').map((p) => p.trim()).filter(Boolean)
      .map((p) => [p.slice(0, p.indexOf(':')).trim(), p.slice(p.indexOf(':') + 1).trim()])
      .filter(([ch, col]) => col !== name && ch !== channel);
    if (channel) entries.push([channel, name]);
    columns.value = entries.map(([ch, col]) => `${ch}:${col}`).join(',');
    runPreview();
  }

  let seq = 0;
  let shown = '';
  async function runPreview() {
    const id = jobId.value.trim();
    const file = files.files[0];
    // A change event that changes nothing (a field losing the focus) keeps the preview.
    const key = JSON.stringify([id, file?.name, file?.size, file?.lastModified, params()]);
    if (key === shown) return;
    shown = key;
    results.replaceChildren();
    button.disabled = true;
    if (!id || !file) {
      preview.replaceChildren();
      return;
    }
    const mine = ++seq;
    preview.replaceChildren(el('p', { class: 'muted' }, `Reading ${file.name}…`));
    const { status, body } = await send(`${jobPath(id)}/data/preview`, file, params());
    if (mine !== seq) return;
    if (status !== 200) {
      preview.replaceChildren(problemView(status, body));
      return;
    }
    button.disabled = !body.accepted;
    fillBlockMenus(body.blocks || []);
    preview.replaceChildren(previewView(file, body));
  }

  function previewView(file, v) {
    const read = [
      ['encoding', v.encoding], ['format', v.format], ['delimiter', v.delimiter === '\t' ? 'tab' : v.delimiter],
      ['decimal separator', v.decimal || 'none needed'], ['label column', v.label_column ?? 'none'],
      ['blocks', `${v.blocks.length} (${v.blocks.filter((b) => b.used).length} used)`],
      ['data rows', String(v.rows)],
    ];
    const cols = v.columns.map((c) => {
      const menu = el('select', { 'aria-label': `channel of column ${c.name}`, 'data-column': c.name, disabled: c.role === 'label' },
        ...CHANNELS.map((ch) => el('option', { value: ch, selected: (c.channel || '') === ch }, ch || (c.role === 'label' ? 'label' : '— raw'))));
      menu.addEventListener('change', () => setChannel(c.name, menu.value));
      return [String(c.field), c.name, c.unit || '—', c.unit_from.replace('_', ' '), menu, c.channel_from || '—', c.cells_not_numbers ? String(c.cells_not_numbers) : ''];
    });
    const width = Math.max(0, ...v.first_rows.map((r) => r.cells.length));
    const first = v.first_rows.map((r) => [String(r.line), String(r.block),
      ...Array.from({ length: width }, (_, i) => `${r.cells[i] ?? ''}${r.values[i] != null && String(r.values[i]) !== r.cells[i] ? ` → ${r.values[i]}` : ''}`)]);
    return el('section', { class: 'card', 'data-accepted': String(v.accepted) },
      el('h2', {}, `Preview of ${file.name}: `, v.accepted ? el('span', { class: 'ok' }, 'it reads; nothing stored yet') : el('span', { class: 'field-error' }, `${v.problems.length + v.more_problems} problem(s)`)),
      el('dl', { id: 'preview-reading', class: 'reading' }, ...read.flatMap(([k, x]) => [el('dt', {}, k), el('dd', {}, x ?? '—')])),
      v.series ? el('div', { id: 'preview-channels' }, el('h3', {}, 'The file’s channels against time'), channelPlots(v.series, v.angles || [])) : null,
      el('h3', {}, 'Blocks'), blockTable(v),
      el('h3', {}, 'Columns'), table('preview-columns', ['field', 'name', 'unit', 'unit from', 'channel', 'channel from', 'not numbers'], cols),
      el('h3', {}, 'First rows (as written → as read)'), table('preview-rows', ['line', 'block', ...Array.from({ length: width }, (_, i) => String(i + 1))], first),
      v.problems.length ? el('div', { class: 'problem', role: 'alert', id: 'preview-problems' }, el('strong', {}, 'Problems'),
        table('preview-problem-table', ['line', 'column', 'field', 'message'], v.problems.map((p) => [p.line == null ? '—' : String(p.line), p.column == null ? '—' : String(p.column), p.field || 'file', p.message])),
        v.more_problems ? el('p', {}, `and ${v.more_problems} more`) : null) : null,
      v.choices.length ? el('div', { id: 'preview-choices' }, el('h3', {}, 'Choices made'), el('ul', {}, ...v.choices.map((c) => el('li', {}, c)))) : null,
      v.angles.length ? el('div', { id: 'preview-angles' }, el('h3', {}, 'Per angle'),
        table('preview-angle-table', ['θ [deg]', 'rows', 'preshear rows', 'η12_SS [Pa·s]', 'from', 'strain range'], v.angles.map((a) => [String(a.theta_deg), String(a.rows), String(a.preshear_rows), a.eta12_ss_pa_s.toPrecision(6), a.eta12_ss_source, `${a.strain_range[0].toPrecision(3)} … ${a.strain_range[1].toPrecision(3)}`]))) : null);
  }

  // Every block: its name, first line, rows, columns (name [unit] → channel), whether the
  // conversion uses it and why, its metadata; a click on a row's button picks it as the
  // preshear or the rotation.
  function blockTable(v) {
    const pick = (menu, b, what) => el('button', { type: 'button', class: 'secondary small', 'data-pick': what, 'aria-label': `block ${b.number} is the ${what}`,
      onclick: () => { menu.value = String(b.number); runPreview(); } }, what);
    const rows = v.blocks.map((b) => el('tr', { 'data-block': String(b.number), 'data-used': String(b.used), class: b.used ? 'used' : 'unused' },
      el('td', {}, String(b.number)), el('td', {}, b.name ?? '—'), el('td', {}, String(b.line)), el('td', {}, String(b.rows)),
      el('td', {}, b.columns.filter((c) => c.role !== 'label').map((c) => `${c.name}${c.unit ? ` [${c.unit}]` : ''}${c.channel ? ` → ${c.channel}` : ''}`).join(', ')),
      el('td', {}, b.used ? 'used' : 'not used'),
      el('td', { class: 'block-conversion' }, b.conversion),
      el('td', {}, b.meta.map(([a, b2]) => (b2 ? `${a}: ${b2}` : a)).join('; ') || '—'),
      el('td', {}, pick(preshearBlock, b, 'preshear'), ' ', pick(rotationBlock, b, 'rotation'))));
    return el('div', { class: 'table-wrap' }, el('table', { id: 'preview-blocks' },
      el('thead', {}, el('tr', {}, ...['block', 'name', 'line', 'rows', 'columns [unit] → channel', 'used', 'what the conversion makes of it', 'metadata', 'pick'].map((h) => el('th', { scope: 'col' }, h)))),
      el('tbody', {}, ...rows)));
  }

  async function submit(e) {
    e.preventDefault();
    results.replaceChildren();
    const id = jobId.value.trim();
    const file = files.files[0];
    if (!id || !file) {
      results.append(el('p', { class: 'problem', role: 'alert' }, 'Choose a job and a file.'));
      return;
    }
    button.disabled = true;
    const bar = el('progress', { max: 100, value: 0, 'aria-label': `upload of ${file.name}` });
    const out = el('div');
    results.append(el('section', { class: 'upload', 'data-file': file.name }, el('h3', {}, file.name, ` (${file.size} bytes) `), bar, out));
    const { status, body } = await send(`${jobPath(id)}/data`, file, params(), (f) => { bar.value = Math.round(100 * f); });
    bar.value = 100;
    out.replaceChildren(status >= 200 && status < 300
      ? el('div', { class: 'ok' }, el('strong', {}, `Stored (${status}): θ = ${body.upload.thetas.join(', ')}°, job ${body.job.status}. `), el('a', { href: `#/jobs/${id}`, id: 'upload-open-job' }, 'Open the job'))
      : problemView(status, body));
    if (status >= 300) button.disabled = false;
  }

  return () => {};
}

const SVG_NS = 'http://www.w3.org/2000/svg';
function svgEl(tag, attrs, ...children) {
  const e = document.createElementNS(SVG_NS, tag);
  for (const [k, v] of Object.entries(attrs || {})) e.setAttribute(k, String(v));
  e.append(...children);
  return e;
}

/// A short tick label.
const tick = (v) => (v === 0 ? '0' : Math.abs(v) >= 1e4 || Math.abs(v) < 1e-3 ? v.toExponential(1) : String(Number(v.toPrecision(3))));

/// The preview's channels against the file's time, before anything is stored: one panel per
/// channel (forces in N; a rotational file's stress, rate, viscosity or torque in their own
/// units), each block its own line (a step clock restarts), with each angle's rotation instant
/// (a solid line) and the window its η12_SS was averaged over (shaded) on the file's clock.
/// Each panel's plot group carries its scales (data-x-domain, data-y-domain, data-box) so the
/// drawn lines can be read back.
export function channelPlots(series, angles) {
  const W = 640;
  const H = 150;
  const box = { left: 70, right: W - 12, top: 10, bottom: H - 30 };
  const t = series.time_s;
  const x0 = Math.min(...t);
  const x1 = Math.max(...t);
  const sx = (x) => box.left + ((x - x0) / (x1 - x0 || 1)) * (box.right - box.left);
  const marks = angles.map((a) => ({ theta: a.theta_deg, at: a.rotation_at_s, win: a.eta12_ss_window_s }));
  const panels = series.channels.map((c) => {
    const ys = c.values.filter(Number.isFinite);
    let y0 = Math.min(...ys);
    let y1 = Math.max(...ys);
    if (!(y1 > y0)) { y0 -= Math.abs(y0) * 0.05 + 1e-12; y1 += Math.abs(y1) * 0.05 + 1e-12; }
    const pad = (y1 - y0) * 0.05;
    [y0, y1] = [y0 - pad, y1 + pad];
    const sy = (y) => box.bottom - ((y - y0) / (y1 - y0)) * (box.bottom - box.top);
    // One path per block, broken at empty cells.
    let d = '';
    let pen = false;
    c.values.forEach((v, k) => {
      if (k > 0 && series.block[k] !== series.block[k - 1]) pen = false;
      if (!Number.isFinite(v)) { pen = false; return; }
      d += `${pen ? 'L' : 'M'}${sx(t[k]).toFixed(2)},${sy(v).toFixed(2)}`;
      pen = true;
    });
    const inRange = (x) => Number.isFinite(x) && x >= x0 && x <= x1;
    const overlay = marks.flatMap((m) => [
      ...(Array.isArray(m.win) && inRange(m.win[0]) && inRange(m.win[1]) ? [svgEl('rect', { class: 'ss-window', 'data-from': m.win[0], 'data-to': m.win[1], x: sx(m.win[0]), y: box.top, width: Math.max(1, sx(m.win[1]) - sx(m.win[0])), height: box.bottom - box.top, fill: '#009e73', 'fill-opacity': 0.15 },
        svgEl('title', {}, `η12_SS window of θ = ${m.theta}°: t = ${m.win[0]} … ${m.win[1]} s`))] : []),
      ...(inRange(m.at) ? [svgEl('line', { class: 'rotation', 'data-at': m.at, x1: sx(m.at), x2: sx(m.at), y1: box.top, y2: box.bottom, stroke: '#d55e00', 'stroke-width': 1.5 },
        svgEl('title', {}, `rotation of θ = ${m.theta}° at t = ${m.at} s`))] : []),
    ]);
    const yt = [y0 + pad, (y0 + y1) / 2, y1 - pad];
    const xt = [x0, (x0 + x1) / 2, x1];
    return svgEl('svg', { viewBox: `0 0 ${W} ${H}`, width: '100%', role: 'img', class: 'channel-plot', 'data-channel': c.channel, 'aria-label': `${c.channel} (${c.unit}) against time` },
      svgEl('g', { class: 'plot', 'data-x-domain': JSON.stringify([x0, x1]), 'data-y-domain': JSON.stringify([y0, y1]), 'data-box': JSON.stringify([box.left, box.top, box.right, box.bottom]) },
        svgEl('rect', { x: box.left, y: box.top, width: box.right - box.left, height: box.bottom - box.top, fill: 'none', stroke: '#999' }),
        ...overlay,
        svgEl('path', { class: 'channel', d, fill: 'none', stroke: '#0072b2', 'stroke-width': 1.2 })),
      ...yt.map((v) => svgEl('text', { x: box.left - 4, y: sy(v) + 4, 'text-anchor': 'end', 'font-size': 11 }, tick(v))),
      ...xt.map((v) => svgEl('text', { x: sx(v), y: box.bottom + 14, 'text-anchor': 'middle', 'font-size': 11 }, tick(v))),
      svgEl('text', { x: (box.left + box.right) / 2, y: H - 2, 'text-anchor': 'middle', 'font-size': 11 }, 'time t (s), the file’s clock'),
      svgEl('text', { x: 12, y: (box.top + box.bottom) / 2, transform: `rotate(-90 12 ${(box.top + box.bottom) / 2})`, 'text-anchor': 'middle', 'font-size': 11 }, `${c.channel} (${c.unit})`));
  });
  const said = marks.filter((m) => Number.isFinite(m.at)).map((m) => `θ = ${m.theta}°: rotation at t = ${m.at} s${Array.isArray(m.win) ? `, η12_SS from t = ${m.win[0]} … ${m.win[1]} s` : ''}`);
  return el('div', { class: 'channel-plots' },
    el('p', { class: 'muted', id: 'preview-channels-note' },
      `${series.every === 1 ? `All ${series.rows}` : `Every ${series.every}th of the ${series.rows}`} timed rows as read, in SI units; solid orange line: the rotation; shaded green: the window averaged for η12_SS.${said.length ? ` ${said.join('; ')}.` : ' (Neither is known until the file reads.)'}`),
    ...panels);
}
