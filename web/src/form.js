// New-job form for GW and DEM jobs: every field of the job schema (src/job/) with its unit
// and default. Empty fields are left out, so the server fills in its defaults (the canonical
// spec of the created job shows them all). The server validates; its problem details are
// shown next to the field they name (`protocol.theta_deg[3]` → the θ field). A JSON editor
// submits any spec as is (for kinds without a form yet, e.g. experiments).
import { postJSON, el, Problem } from './api.js';

// [path, label, unit, default (text), kinds, input type, options]
const FIELDS = [
  ['label', 'Label', '', '', ['gw', 'dem'], 'text'],
  ['tags', 'Tags (comma separated)', '', '', ['gw', 'dem'], 'list-text'],
  ['phi', 'Volume fraction φ', '1', '(required)', ['gw', 'dem'], 'number', { required: true, value: '0.45' }],
  ['protocol.preshear', 'Preshear', '', 'steady', ['gw', 'dem'], 'preshear'],
  ['protocol.theta_deg', 'Rotation angles θ (list or a:b:step)', 'deg', '(required)', ['gw', 'dem'], 'angles', { required: true, value: '0:180:30' }],
  ['protocol.strain', 'Strain after the rotation', '1', '(required)', ['gw', 'dem'], 'number', { required: true, value: '10' }],
  ['protocol.rate', 'Shear rate', '1/s', 'none (models are rate independent)', ['gw', 'dem'], 'number'],
  ['gw.alpha0', 'α0', '1', '2.4', ['gw'], 'number'],
  ['gw.chi0', 'χ0', '1', '2.3', ['gw'], 'number'],
  ['gw.beta', 'β', '1', '7', ['gw'], 'number'],
  ['gw.phi_rcp', 'φ_RCP', '1', '0.65', ['gw'], 'number'],
  ['gw.phi_j', 'φ_J', '1', '0.58', ['gw'], 'number'],
  ['gw.method', 'Method', '', 'exact', ['gw'], 'select', { options: ['', 'exact', 'adaptive'] }],
  ['output.points', 'Output points per angle', 'count', '200', ['gw'], 'integer'],
  ['output.spacing', 'Spacing', '', 'linear', ['gw'], 'select', { options: ['', 'linear', 'log'] }],
  ['output.first_strain', 'First strain of a log grid', '1', '0.001', ['gw'], 'number'],
  ['output.strains', 'Or exactly these strains (list)', '1', 'none', ['gw'], 'list-number'],
  ['tolerance', 'Tolerance (relative, adaptive method)', '1', '1e-9', ['gw'], 'number'],
  ['dem.n', 'Particles N', 'count', '2000', ['dem'], 'integer'],
  ['dem.size_ratio', 'Radius ratio', '1', '1.4', ['dem'], 'number'],
  ['dem.mu', 'Friction μ', '1', '0.5', ['dem'], 'number'],
  ['dem.seed', 'Seed', '', '1', ['dem'], 'integer'],
  ['dem.replicas', 'Replicas', 'count', '1', ['dem'], 'integer'],
  ['dem.lubrication', 'Lubrication', '', 'full', ['dem'], 'select', { options: ['', 'full', 'normal'] }],
  ['dem.kn', 'Normal stiffness kn', 'F0/a', '1e4', ['dem'], 'number'],
  ['dem.kt', 'Tangential stiffness kt', 'F0/a', '5e3', ['dem'], 'number'],
  ['dem.max_displacement', 'Largest displacement per step', 'a', '1e-3', ['dem'], 'number'],
  ['dem.output_every_strain', 'Strain between outputs', '1', '0.01', ['dem'], 'number'],
  ['dem.contact_damping', 'Contact damping', '', 'frozen_lubrication', ['dem'], 'damping'],
  ['dem.initial', 'Start from LF_DEM file (relative path)', '', 'generated packing', ['dem'], 'text'],
  ['dem.compat', 'Compatibility', '', 'none', ['dem'], 'select', { options: ['', 'lfdem'] }],
];

const idOf = (path) => `field-${path.replace(/\./g, '-')}`;

function parseNumber(text, integer) {
  const t = text.trim();
  if (!/^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$/.test(t)) return { error: `${JSON.stringify(t)} is not a number` };
  const v = Number(t);
  if (integer && !Number.isInteger(v)) return { error: `${t} is not a whole number` };
  return { value: v };
}

/// "0:180:30" → 0, 30, …, 180; "0, 45, 90" → the list.
export function parseAngles(text) {
  const t = text.trim();
  const range = t.match(/^([-+\d.eE]+)\s*:\s*([-+\d.eE]+)\s*:\s*([-+\d.eE]+)$/);
  if (range) {
    const [a, b, s] = range.slice(1).map(Number);
    if (![a, b, s].every(Number.isFinite) || s <= 0 || b < a) return { error: 'write a:b:step with a ≤ b and step > 0' };
    const n = Math.floor((b - a) / s + 1e-9);
    if (n > 3600) return { error: 'more than 3601 angles' };
    const out = [];
    for (let k = 0; k <= n; k++) out.push(Number((a + k * s).toPrecision(12)));
    return { value: out };
  }
  return parseList(t, false);
}

function parseList(text, integer) {
  const parts = text.split(/[\s,;]+/).filter(Boolean);
  const out = [];
  for (const p of parts) {
    const r = parseNumber(p, integer);
    if (r.error) return r;
    out.push(r.value);
  }
  return { value: out };
}

function setPath(obj, path, value) {
  const keys = path.split('.');
  let o = obj;
  for (const k of keys.slice(0, -1)) o = o[k] ??= {};
  o[keys.at(-1)] = value;
}

export function newJobView(root) {
  let kind = 'gw';
  const inputs = new Map();
  const errors = new Map();
  const general = el("div", { class: "problem", role: "alert", id: "form-problem", tabindex: "-1", hidden: true });
  const form = el('form', { id: 'job-form', novalidate: true, onsubmit: submit });
  const kindSel = el('select', { id: 'field-kind', name: 'kind', onchange: (e) => { kind = e.target.value; showKind(); } },
    el('option', { value: 'gw' }, 'gw — Gillissen–Wilson fabric model'),
    el('option', { value: 'dem' }, 'dem — particle simulation'));
  form.append(el('div', { class: 'field', 'data-kinds': 'gw dem' },
    el('label', { for: 'field-kind' }, 'Kind'), kindSel,
    el('small', { class: 'hint' }, 'required; experiments are created through the JSON editor below')));

  let group = null;
  for (const [path, label, unit, def, kinds, type, opts = {}] of FIELDS) {
    const block = path.includes('.') ? path.split('.')[0] : 'job';
    if (block !== group) {
      group = block;
      const titles = { job: 'Job', protocol: 'Protocol', gw: 'GW model parameters', output: 'Output strains', dem: 'Particle simulation' };
      if (titles[block] && !(block === 'job' && path !== 'label')) form.append(el('h2', { 'data-kinds': kinds.join(' ') }, titles[block]));
    }
    if (path === 'tolerance') form.append(el('h2', { 'data-kinds': 'gw' }, 'Accuracy'));
    const id = idOf(path);
    const err = el('p', { class: 'field-error', id: `${id}-error`, role: 'alert' });
    errors.set(path, err);
    let control;
    if (type === 'select') {
      control = el('select', { id, name: path }, ...opts.options.map((o) => el('option', { value: o }, o || `default (${def})`)));
    } else if (type === 'preshear') {
      const mode = el('select', { id, name: path, 'aria-describedby': `${id}-hint` },
        el('option', { value: 'steady' }, 'steady state'), el('option', { value: 'strain' }, 'strain from rest'));
      const strain = el('input', { id: `${id}-strain`, type: 'text', inputmode: 'decimal', 'aria-label': 'preshear strain γp', placeholder: 'γp', disabled: true });
      mode.addEventListener('change', () => { strain.disabled = mode.value !== 'strain'; });
      control = el('span', { class: 'pair' }, mode, strain);
      control.read = () => (mode.value === 'steady' ? { value: undefined } : (() => {
        const r = parseNumber(strain.value, false);
        return r.error ? r : { value: { strain: r.value } };
      })());
    } else if (type === 'damping') {
      const mode = el('select', { id, name: path },
        el('option', { value: '' }, 'default (frozen_lubrication)'),
        el('option', { value: 'frozen_lubrication' }, 'frozen_lubrication'),
        el('option', { value: 'relaxation_time' }, 'relaxation time τn'));
      const tau = el('input', { id: `${id}-tau`, type: 'text', inputmode: 'decimal', 'aria-label': 'relaxation time τn (units of the shear time)', placeholder: 'τn', disabled: true });
      mode.addEventListener('change', () => { tau.disabled = mode.value !== 'relaxation_time'; });
      control = el('span', { class: 'pair' }, mode, tau);
      control.read = () => {
        if (!mode.value) return { value: undefined };
        if (mode.value === 'frozen_lubrication') return { value: 'frozen_lubrication' };
        const r = parseNumber(tau.value, false);
        return r.error ? r : { value: { relaxation_time: r.value } };
      };
    } else {
      control = el('input', {
        id, name: path, type: 'text', autocomplete: 'off',
        inputmode: ['number', 'integer', 'list-number', 'angles'].includes(type) ? 'decimal' : null,
        placeholder: def.startsWith('(') ? '' : def,
        value: opts.value || null,
        'aria-describedby': `${id}-hint ${id}-error`,
        'aria-required': opts.required ? 'true' : null,
      });
    }
    inputs.set(path, { control, type, kinds });
    form.append(el('div', { class: 'field', 'data-kinds': kinds.join(' '), 'data-path': path },
      el('label', { for: id }, label, unit ? el('span', { class: 'unit' }, ` [${unit}]`) : null),
      control,
      el('small', { class: 'hint', id: `${id}-hint` }, def === '(required)' ? 'required' : def ? `default: ${def}` : 'optional'),
      err));
  }
  const submitButton = el('button', { type: 'submit', id: 'submit-job' }, 'Submit job');
  form.append(general, el('div', { class: 'row' }, submitButton,
    el('button', { type: 'button', class: 'secondary', onclick: () => { json.value = JSON.stringify(collect().spec, null, 2); jsonBox.open = true; } }, 'Show as JSON')));

  const json = el('textarea', { id: 'json-spec', rows: 14, spellcheck: 'false', 'aria-label': 'job spec as JSON' });
  const jsonProblem = el('div', { class: 'problem', role: 'alert', hidden: true });
  const jsonBox = el('details', { class: 'card' }, el('summary', {}, 'JSON editor (any kind)'), json, jsonProblem,
    el('button', { type: 'button', onclick: submitJson }, 'Submit JSON'));

  root.append(el('section', { class: 'card' }, el('h1', {}, 'New job'),
    el('p', { class: 'muted' }, 'Viscosities come out in units of the solvent viscosity η0; strain is counted from the rotation. Leave a field empty for its default.'),
    form), jsonBox);

  function showKind() {
    for (const n of form.querySelectorAll('[data-kinds]')) n.hidden = !n.dataset.kinds.split(' ').includes(kind);
    kindSel.closest('.field').hidden = false;
    submitButton.hidden = kind === 'experiment';
    if (kind === 'experiment') {
      // No form for this kind yet: start the JSON editor from a minimal experiment job.
      json.value = JSON.stringify({ kind: 'experiment', phi: 0.45, protocol: { theta_deg: [90], strain: 10, rate: 1 } }, null, 2);
      jsonBox.open = true;
      json.focus();
    }
  }
  showKind();
  // Kinds this server knows beyond the form's (e.g. experiments once they land), from its
  // OpenAPI document.
  fetch('/api/v1/openapi.json').then((r) => r.json()).then((doc) => {
    for (const k of doc?.components?.schemas?.Kind?.enum || []) {
      if (![...kindSel.options].some((o) => o.value === k)) kindSel.append(el('option', { value: k }, `${k} (JSON editor)`));
    }
  }).catch(() => {});

  function collect() {
    const spec = { kind };
    const local = [];
    for (const [path, { control, type, kinds }] of inputs) {
      if (!kinds.includes(kind)) continue;
      let r;
      if (control.read) r = control.read();
      else {
        const text = control.value;
        if (text.trim() === '') continue;
        if (type === 'number' || type === 'integer') r = parseNumber(text, type === 'integer');
        else if (type === 'angles') r = parseAngles(text);
        else if (type === 'list-number') r = parseList(text, false);
        else if (type === 'list-text') r = { value: text.split(',').map((s) => s.trim()).filter(Boolean) };
        else r = { value: text };
      }
      if (r.error) local.push({ field: path, message: r.error });
      else if (r.value !== undefined) setPath(spec, path, r.value);
    }
    return { spec, local };
  }

  function clearErrors() {
    for (const e of errors.values()) e.textContent = '';
    for (const { control } of inputs.values()) (control.querySelector?.('select,input') || control).removeAttribute('aria-invalid');
    general.hidden = true;
    general.replaceChildren();
  }

  function showErrors(list, detail) {
    const unplaced = [];
    let first = null;
    for (const { field, message } of list) {
      const path = String(field).replace(/\[\d+\]/g, '');
      let key = path;
      while (key && !errors.has(key)) key = key.includes('.') ? key.slice(0, key.lastIndexOf('.')) : '';
      const box = errors.get(key);
      if (box && inputs.get(key)?.kinds.includes(kind)) {
        box.textContent = box.textContent ? `${box.textContent}; ${field}: ${message}` : `${field}: ${message}`;
        const c = inputs.get(key).control;
        const target = c.querySelector?.('select,input') || c;
        target.setAttribute('aria-invalid', 'true');
        first ??= target;
      } else unplaced.push(`${field}: ${message}`);
    }
    if (unplaced.length || (!list.length && detail)) {
      general.hidden = false;
      general.append(el('strong', {}, detail || 'The job was not accepted'), el('ul', {}, ...unplaced.map((u) => el('li', {}, u))));
    }
    (first || general).focus?.();
  }

  async function submit(e) {
    e.preventDefault();
    clearErrors();
    const { spec, local } = collect();
    if (local.length) return showErrors(local, 'Some values could not be read');
    await send(spec, (p) => showErrors(p.errors, p.errors.length ? null : p.message));
  }

  async function submitJson() {
    jsonProblem.hidden = true;
    let spec;
    try {
      spec = JSON.parse(json.value);
    } catch (err) {
      jsonProblem.hidden = false;
      jsonProblem.textContent = `Not JSON: ${err.message}`;
      return;
    }
    await send(spec, (p) => {
      jsonProblem.hidden = false;
      jsonProblem.replaceChildren(el('strong', {}, p.message), el('ul', {}, ...p.errors.map((x) => el('li', {}, `${x.field}: ${x.message}`))));
    });
  }

  async function send(spec, onProblem) {
    submitButton.disabled = true;
    try {
      const job = await postJSON('/api/v1/jobs', spec);
      location.hash = `#/jobs/${job.id}`;
    } catch (err) {
      if (err instanceof Problem) onProblem(err);
      else onProblem({ message: err.message, errors: [] });
    } finally {
      submitButton.disabled = false;
    }
  }

  return () => {};
}
