// New-job form for GW, DEM and experiment jobs: every field of the job schema (src/job/) with
// its unit and default. Empty fields are left out, so the server fills in its defaults (the
// canonical spec of the created job shows them all). The server validates; its problem
// details are shown next to the field they name (`protocol.theta_deg[3]` → the θ field). For
// an experiment the stroke check (the top plate's path must fit each stage) is shown as the
// fields change, before submitting. A JSON editor submits any spec as typed, so that the
// server's syntax errors point at the line and column the user wrote. While the fields
// change, the job's cost is asked of the server (`POST /api/v1/estimate`, debounced) and
// shown under the form: particle-steps, CPU hours, memory and wall time here (and on the
// cluster), or why it cannot be estimated yet, or the limit it would pass. The protocol is
// either θ (one turn by each angle) or flow programs (program-editor.js).
import { postJSON, answer, el, Problem, noteResubmission } from './api.js';
import { programEditor } from './program-editor.js';
import { GAP_MM, STROKE_MM } from './plate.js';

// [path, label, unit, default (text), kinds, input type, options]
const ALL = ['gw', 'dem', 'experiment'];
const FIELDS = [
  ['label', 'Label', '', '', ALL, 'text'],
  ['tags', 'Tags (comma separated)', '', '', ALL, 'list-text'],
  ['phi', 'Volume fraction φ', '1', '(required)', ALL, 'number', { required: true, value: '0.45' }],
  ['protocol.preshear', 'Preshear', '', 'steady', ALL, 'preshear'],
  ['protocol.theta_deg', 'Rotation angles θ (list or a:b:step)', 'deg', '(required)', ALL, 'angles', { required: true, value: '0:180:30' }],
  ['protocol.strain', 'Strain after the rotation', '1', '(required)', ALL, 'number', { required: true, value: '10' }],
  ['protocol.rate', 'Shear rate', '1/s', 'none (models are rate independent); required for experiments', ALL, 'number'],
  ['instrument.plate_area_m2', 'Plate area S', 'm²', '(required)', ['experiment'], 'number'],
  ['instrument.gap_m', 'Gap', 'm', '0.001', ['experiment'], 'number'],
  ['instrument.stroke_m', 'Stroke of each stage', 'm', '0.025', ['experiment'], 'number'],
  ['instrument.first_usable_strain', 'First usable strain', '1', '0.01', ['experiment'], 'number'],
  ['instrument_profile.name', 'Instrument and software', '', 'none', ['experiment'], 'text'],
  ['instrument_profile.columns', 'Column names of its exports (channel:column, …)', '', 'the built-in names', ['experiment'], 'mapping'],
  ['instrument_profile.force_axes', 'Axes of Fx/Fz columns', '', 'none (F_parallel/F_perp columns)', ['experiment'], 'select', { options: ['', 'flow', 'stage'] }],
  ['sample.eta0_pa_s', 'Suspending fluid viscosity η0', 'Pa·s', '(required)', ['experiment'], 'number'],
  ['sample.particle_diameter_m', 'Particle diameter', 'm', 'none', ['experiment'], 'number'],
  ['sample.fluid', 'Fluid', '', 'none', ['experiment'], 'text'],
  ['sample.temperature_c', 'Temperature', '°C', 'none', ['experiment'], 'number'],
  ['operator', 'Operator', '', 'none', ['experiment'], 'text'],
  ['date', 'Date', '', 'none', ['experiment'], 'text'],
  ['notes', 'Notes', '', 'none', ['experiment'], 'text'],
  ['gw.alpha0', 'α0', '1', '2.4', ['gw'], 'number'],
  ['gw.chi0', 'χ0', '1', '2.3', ['gw'], 'number'],
  ['gw.beta', 'β', '1', '7', ['gw'], 'number'],
  ['gw.phi_rcp', 'φ_RCP', '1', '0.65', ['gw'], 'number'],
  ['gw.phi_j', 'φ_J', '1', '0.58', ['gw'], 'number'],
  ['gw.method', 'Method', '', 'exact', ['gw'], 'select', { options: ['', 'exact', 'adaptive'] }],
  ['output.points', 'Output points per angle', 'count', '200', ['gw'], 'integer'],
  // Log by default here (the server's default stays linear for scripts): 200 linear points to
  // γ = 5 leave six before the η12 minimum, a log grid puts half of them in the transient.
  ['output.spacing', 'Spacing (log here by default: the transient after the turn gets the points)', '', 'linear', ['gw'], 'select', { options: ['', 'linear', 'log'], initial: 'log' }],
  ['output.first_strain', 'First strain of a log grid', '1', '0.001', ['gw'], 'number'],
  ['output.strains', 'Or exactly these strains (list)', '1', 'none', ['gw'], 'list-number'],
  ['tolerance', 'Tolerance (GW: the adaptive method\'s; DEM: standard error of η12/η12_SS)', '1', 'GW 1e-9, DEM none', ['gw', 'dem'], 'number'],
  ['dem.n', 'Particles N (or auto, with a tolerance)', 'count', '2000', ['dem'], 'integer-or-auto'],
  ['dem.size_ratio', 'Radius ratio', '1', '1.4', ['dem'], 'number'],
  ['dem.mu', 'Friction μ', '1', '0.5', ['dem'], 'number'],
  ['dem.seed', 'Seed', '', '1', ['dem'], 'integer'],
  ['dem.replicas', 'Replicas', 'count', '1', ['dem'], 'integer'],
  ['dem.max_replicas', 'Most replicas a tolerance may add', 'count', '16', ['dem'], 'integer'],
  ['dem.n_start', 'First size of N = auto', 'count', '250', ['dem'], 'integer'],
  ['dem.max_n', 'Largest size of N = auto', 'count', '2000', ['dem'], 'integer'],
  ['dem.lubrication', 'Lubrication', '', 'full', ['dem'], 'select', { options: ['', 'full', 'normal'] }],
  ['dem.kn', 'Normal stiffness kn', 'F0/a', '1e4', ['dem'], 'number'],
  ['dem.kt', 'Tangential stiffness kt', 'F0/a', '5e3', ['dem'], 'number'],
  ['dem.max_displacement', 'Largest displacement per step', 'a', '1e-3', ['dem'], 'number'],
  ['dem.output_every_strain', 'Strain between outputs', '1', '0.01', ['dem'], 'number'],
  ['dem.contact_damping', 'Contact damping', '', 'frozen_lubrication', ['dem'], 'damping'],
  ['dem.initial', 'Start from LF_DEM file (relative path)', '', 'generated packing', ['dem'], 'text'],
  ['dem.compat', 'Compatibility', '', 'none', ['dem'], 'select', { options: ['', 'lfdem'] }],
];

/// Kinds offered flow programs (the server says why when a kind cannot run them yet), and the
/// kinds that can run a `flow` segment (a sheared gap cannot impose a general gradient).
const PROGRAM_KINDS = ALL;
const FLOW_KINDS = ['gw'];
/// The fields a program replaces.
const THETA_FIELDS = ['protocol.theta_deg', 'protocol.strain'];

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

/// "F_parallel:Force parallel, F_perp:Kraft 2 [mN]" → {F_parallel: "Force parallel", …}.
export function parseMapping(text) {
  const out = {};
  for (const part of text.split(',').map((p) => p.trim()).filter(Boolean)) {
    const at = part.indexOf(':');
    if (at <= 0) return { error: `${JSON.stringify(part)}: write channel:column` };
    out[part.slice(0, at).trim()] = part.slice(at + 1).trim();
  }
  return { value: out };
}

/// The stroke check of src/job/experiment.rs, for the page: per stage axis, the span of the
/// top plate's path (preshear along x, then along (cos θ, −sin θ)) over every angle.
export function strokeCheck(spec) {
  const gap = spec.instrument?.gap_m ?? 1e-3;
  const stroke = spec.instrument?.stroke_m ?? 0.025;
  const pre = spec.protocol?.preshear?.strain;
  const strain = spec.protocol?.strain;
  const thetas = spec.protocol?.theta_deg || [];
  if (!(pre >= 0) || !(strain > 0) || !(gap > 0) || !(stroke > 0) || !thetas.length) return null;
  const worst = [null, null];
  for (const t of thetas) {
    const r = (t * Math.PI) / 180;
    const corners = [[0, 0], [pre * gap, 0], [pre * gap + strain * gap * Math.cos(r), -strain * gap * Math.sin(r)]];
    for (const axis of [0, 1]) {
      const v = corners.map((c) => c[axis]);
      const span = Math.max(...v) - Math.min(...v);
      if (!worst[axis] || span > worst[axis].span) worst[axis] = { theta: t, span };
    }
  }
  return ['x', 'z'].map((name, axis) => ({ axis: name, ...worst[axis], stroke, fits: worst[axis].span <= stroke * (1 + 1e-12) }));
}

const fmt = (x, digits = 3) => Number(x).toPrecision(digits).replace(/\.?0+e/, 'e').replace(/e\+?/, '×10^');

/// Seconds as the rheologist reads them: s, min, h, days.
export function duration(s) {
  if (!(s >= 0)) return '—';
  if (s < 1) return `${(s * 1e3).toFixed(0)} ms`;
  if (s < 120) return `${s.toFixed(1)} s`;
  if (s < 7200) return `${(s / 60).toFixed(1)} min`;
  if (s < 172800) return `${(s / 3600).toFixed(1)} h`;
  return `${(s / 86400).toFixed(1)} days`;
}

function bytes(b) {
  if (b < 1 << 20) return `${(b / 1024).toFixed(0)} KiB`;
  if (b < 1 << 30) return `${(b / (1 << 20)).toFixed(1)} MiB`;
  return `${(b / (1 << 30)).toFixed(2)} GiB`;
}

/// The lines of an estimate (`POST /api/v1/estimate`'s answer).
function describeEstimate(r) {
  const { expected: x, bound: b } = r.estimate;
  const lines = [];
  if (x.particles.length) {
    lines.push(el('span', { id: 'cost-particle-steps', 'data-value': String(x.particle_steps) },
      `${fmt(x.particle_steps)} particle-steps (N = ${x.particles.join(' then ')}, ${x.replicas} replica${x.replicas === 1 ? '' : 's'}, ${x.tracks} tracks, ${fmt(x.steps)} steps)`));
  }
  lines.push(el('span', { id: 'cost-cpu' }, `${x.cpu_hours < 0.01 ? `${(x.cpu_hours * 3600).toPrecision(2)} CPU s` : `${x.cpu_hours.toPrecision(3)} CPU h`}`));
  if (x.memory_bytes > 0) lines.push(el('span', {}, `memory ≈ ${bytes(x.memory_bytes)}`));
  lines.push(el('span', { id: 'cost-wall' }, `wall time here ≈ ${duration(x.wall_s)} alone, ${duration(x.wall_s_busy)} with every worker busy`));
  if (x.cluster_wall_s != null) lines.push(el('span', {}, `on the cluster ≈ ${duration(x.cluster_wall_s)} (${x.cluster_core_hours.toPrecision(3)} core-h billed)`));
  if (b.particle_steps > x.particle_steps * (1 + 1e-9) || b.cpu_hours > x.cpu_hours * (1 + 1e-9)) {
    lines.push(el('span', { id: 'cost-bound' }, `at most ${fmt(b.particle_steps)} particle-steps, ${b.cpu_hours.toPrecision(3)} CPU h, ${duration(b.wall_s)} (${b.replicas} replicas${b.particles.length > 1 ? `, N up to ${b.particles.at(-1)}` : ''})`));
  }
  const out = [el('ul', {}, ...lines.map((l) => el('li', {}, l)))];
  if (r.refused.length) {
    out.push(el('p', { class: 'field-error', id: 'cost-refused' }, `This server would refuse it: ${r.refused.map((x) => x.message).join('; ')}`));
  }
  return out;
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
    el('option', { value: 'dem' }, 'dem — particle simulation'),
    el('option', { value: 'experiment' }, 'experiment — cross-rheometer measurement'));
  form.append(el('div', { class: 'field', 'data-kinds': ALL.join(' ') },
    el('label', { for: 'field-kind' }, 'Kind'), kindSel,
    el('small', { class: 'hint' }, 'required; an experiment awaits its data files (Upload data) once created')));

  let ready = false;
  const modeSel = el('select', { id: 'field-protocol-mode', 'aria-describedby': 'field-protocol-mode-hint' },
    el('option', { value: 'theta' }, 'θ: one sudden turn by each angle'),
    el('option', { value: 'programs' }, 'flow programs: segments of shear, turns, force control'));
  const numberOf = (path) => {
    const c = document.getElementById(idOf(path));
    const v = Number(c?.value);
    return c && c.value.trim() && Number.isFinite(v) && v > 0 ? v : null;
  };
  const editor = programEditor({
    kinds: FLOW_KINDS.includes(kind) ? undefined : ['shear', 'turn', 'force'],
    onChange: () => { if (ready) scheduleEstimate(); },
    // The instrument's gap and stroke where the job has them (experiments), else the cross
    // rheometer's (docs/cross-rheometer.md).
    gap: () => (kind === 'experiment' && numberOf('instrument.gap_m') ? numberOf('instrument.gap_m') * 1e3 : GAP_MM),
    stroke: () => (kind === 'experiment' && numberOf('instrument.stroke_m') ? numberOf('instrument.stroke_m') * 1e3 : STROKE_MM),
    preshearStrain: () => {
      const mode = document.getElementById('field-protocol-preshear');
      const v = Number(document.getElementById('field-protocol-preshear-strain')?.value);
      return mode?.value === 'strain' && Number.isFinite(v) && v > 0 ? v : 0;
    },
  });
  const programsBlock = el('div', { class: 'field wide', id: 'programs-block', 'data-kinds': PROGRAM_KINDS.join(' '), 'data-mode': 'programs' },
    el('label', {}, 'Flow programs'), editor.root);

  let group = null;
  for (const [path, label, unit, def, kinds, type, opts = {}] of FIELDS) {
    if (path === 'protocol.theta_deg') {
      form.append(el('div', { class: 'field', 'data-kinds': PROGRAM_KINDS.join(' ') },
        el('label', { for: 'field-protocol-mode' }, 'What the plate does after the preshear'), modeSel,
        el('small', { class: 'hint', id: 'field-protocol-mode-hint' }, 'θ jobs: theta_deg and strain; flow programs: protocol.programs (docs/programs.md)')),
      programsBlock);
    }
    const block = path.includes('.') ? path.split('.')[0] : (path === 'operator' ? 'operator' : ['date', 'notes'].includes(path) ? group : 'job');
    if (block !== group) {
      group = block;
      const titles = { job: 'Job', protocol: 'Protocol', gw: 'GW model parameters', output: 'Output strains', dem: 'Particle simulation', instrument: 'Instrument (cross rheometer)', instrument_profile: 'Instrument exports', sample: 'Sample', operator: 'Run' };
      if (titles[block] && !(block === 'job' && path !== 'label')) form.append(el('h2', { 'data-kinds': kinds.join(' ') }, titles[block]));
    }
    if (path === 'tolerance') form.append(el('h2', { 'data-kinds': 'gw dem' }, 'Accuracy'));
    const id = idOf(path);
    const err = el('p', { class: 'field-error', id: `${id}-error`, role: 'alert' });
    errors.set(path, err);
    let control;
    if (type === 'select') {
      control = el('select', { id, name: path }, ...opts.options.map((o) => el('option', { value: o, selected: o === (opts.initial ?? '') }, o || `default (${def})`)));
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
    form.append(el('div', { class: 'field', 'data-kinds': kinds.join(' '), 'data-path': path, 'data-mode': THETA_FIELDS.includes(path) ? 'theta' : null },
      el('label', { for: id }, label, unit ? el('span', { class: 'unit' }, ` [${unit}]`) : null),
      control,
      el('small', { class: 'hint', id: `${id}-hint` }, def === '(required)' ? 'required' : def ? `default: ${def}` : 'optional'),
      err));
  }
  const stroke = el('div', { id: 'stroke-check', class: 'card', 'data-kinds': 'experiment', 'aria-live': 'polite' });
  form.append(stroke);
  const cost = el('div', { id: 'cost-estimate', class: 'card', 'data-kinds': 'gw dem', 'aria-live': 'polite' });
  form.append(cost);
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
    editor.setKinds(FLOW_KINDS.includes(kind) ? ['shear', 'turn', 'force', 'flow'] : ['shear', 'turn', 'force']);
    applyMode();
    if (kind === 'experiment') {
      // An experiment shears a finite preshear on the stages (the paper's 10 strain units).
      const pre = document.getElementById('field-protocol-preshear');
      const preStrain = document.getElementById('field-protocol-preshear-strain');
      if (pre.value === 'steady') {
        pre.value = 'strain';
        preStrain.disabled = false;
        if (!preStrain.value) preStrain.value = '10';
      }
      const rate = document.getElementById('field-protocol-rate');
      if (!rate.value) rate.value = '0.4';
      // A valid experiment job for the JSON editor: the paper's instrument and sample.
      json.value = JSON.stringify({
        kind: 'experiment', label: 'cross rheometer', phi: 0.45,
        protocol: { preshear: { strain: 10 }, theta_deg: [90, 180], strain: 5, rate: 0.4 },
        instrument: { plate_area_m2: 1.2e-3, gap_m: 1e-3, stroke_m: 0.025 },
        sample: { eta0_pa_s: 38.4, particle_diameter_m: 40e-6, fluid: 'PEG-PPG', temperature_c: 25 },
      }, null, 2);
    }
    updateStroke();
  }

  /// θ fields or the program editor, as the mode says (for the kinds offered programs).
  function applyMode() {
    const programs = modeSel.value === 'programs' && PROGRAM_KINDS.includes(kind);
    for (const n of form.querySelectorAll('[data-mode]')) {
      if (n.dataset.kinds.split(' ').includes(kind)) n.hidden = (n.dataset.mode === 'programs') !== programs;
    }
    stroke.hidden = kind !== 'experiment' || programs;
  }
  const programMode = () => modeSel.value === 'programs' && PROGRAM_KINDS.includes(kind);
  modeSel.addEventListener('change', () => { applyMode(); editor.redraw(); });

  function updateStroke(e) {
    if (e && !editor.root.contains(e.target)) editor.redraw();
    if (kind !== 'experiment' || programMode()) return;
    const { spec } = collect();
    const check = strokeCheck(spec);
    if (!check) {
      stroke.replaceChildren(el('strong', {}, 'Stroke check: '), 'give the preshear strain, the angles and the strain to see whether the path fits the stages.');
      stroke.dataset.fits = '';
      return;
    }
    const fits = check.every((c) => c.fits);
    stroke.dataset.fits = String(fits);
    stroke.replaceChildren(el('strong', {}, fits ? 'Stroke check: the path fits both stages' : 'Stroke check: the path does not fit'),
      el('ul', {}, ...check.map((c) => el('li', { class: c.fits ? 'ok' : 'field-error' },
        `stage ${c.axis}: ${(c.span * 1e3).toFixed(3)} mm of ${(c.stroke * 1e3).toFixed(3)} mm at θ = ${c.theta}°${c.fits ? '' : `, ${((c.span - c.stroke) * 1e3).toFixed(3)} mm beyond`}`))));
  }
  form.addEventListener('input', updateStroke);
  form.addEventListener('change', updateStroke);

  // The cost estimate, asked 400 ms after the last keystroke; an answer to an older spec
  // than the latest asked is dropped.
  let costTimer = null;
  let costAsked = 0;
  function scheduleEstimate() {
    clearTimeout(costTimer);
    costTimer = setTimeout(updateEstimate, 400);
  }
  async function updateEstimate() {
    if (kind === 'experiment') return;
    const { spec, local } = collect();
    const asked = ++costAsked;
    const title = el('strong', {}, 'Estimated cost: ');
    if (local.length) {
      cost.dataset.state = 'waiting';
      cost.replaceChildren(title, `waiting for readable values (${local.map((l) => l.field).join(', ')})`);
      return;
    }
    try {
      const r = await postJSON('/api/v1/estimate', spec);
      if (asked !== costAsked) return;
      cost.dataset.state = r.refused.length ? 'refused' : 'ok';
      cost.replaceChildren(title, ...describeEstimate(r));
    } catch (err) {
      if (asked !== costAsked) return;
      cost.dataset.state = 'invalid';
      const list = err instanceof Problem ? err.errors : [];
      cost.replaceChildren(title, list.length ? 'not until the job is valid:' : err.message,
        el('ul', {}, ...list.map((x) => el('li', { class: 'field-error' }, `${x.field}: ${x.message}`))));
    }
  }
  form.addEventListener('input', scheduleEstimate);
  form.addEventListener('change', scheduleEstimate);
  kindSel.addEventListener('change', scheduleEstimate);
  showKind();
  ready = true;
  scheduleEstimate();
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
      if (programMode() && THETA_FIELDS.includes(path)) continue;
      let r;
      if (control.read) r = control.read();
      else {
        const text = control.value;
        if (text.trim() === '') continue;
        if (type === 'integer-or-auto' && text.trim() === 'auto') r = { value: 'auto' };
        else if (type === 'number' || type === 'integer' || type === 'integer-or-auto') r = parseNumber(text, type !== 'number');
        else if (type === 'angles') r = parseAngles(text);
        else if (type === 'list-number') r = parseList(text, false);
        else if (type === 'list-text') r = { value: text.split(',').map((s) => s.trim()).filter(Boolean) };
        else if (type === 'mapping') r = parseMapping(text);
        else r = { value: text };
      }
      if (r.error) local.push({ field: path, message: r.error });
      else if (r.value !== undefined && r.value !== '') setPath(spec, path, r.value);
    }
    if (programMode()) {
      const p = editor.read();
      local.push(...p.local);
      setPath(spec, 'protocol.programs', p.value);
    }
    return { spec, local };
  }

  function clearErrors() {
    for (const e of errors.values()) e.textContent = '';
    editor.clearErrors();
    for (const { control } of inputs.values()) (control.querySelector?.('select,input') || control).removeAttribute('aria-invalid');
    general.hidden = true;
    general.replaceChildren();
  }

  function showErrors(list, detail) {
    const unplaced = [];
    let first = null;
    for (const { field, message } of list) {
      const inEditor = programMode() ? editor.showError(field, message) : null;
      if (inEditor) {
        first ??= inEditor;
        continue;
      }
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
    // Sent as typed (not re-serialised): the server's errors name the line and column here.
    await send(json.value, (p) => {
      jsonProblem.hidden = false;
      jsonProblem.replaceChildren(el('strong', {}, p.message), el('ul', {}, ...p.errors.map((x) => el('li', {}, `${x.field}: ${x.message}`))));
    });
  }

  async function send(spec, onProblem) {
    submitButton.disabled = true;
    try {
      const { status, body: job } = await answer('/api/v1/jobs', { method: 'POST', headers: { 'content-type': 'application/json' }, body: typeof spec === 'string' ? spec : JSON.stringify(spec) });
      // 200: an identical job of the lab already exists (dedup); the job page says so, and
      // the label typed now is kept as a note of it.
      if (status === 200) {
        let label = '';
        try {
          label = (typeof spec === 'string' ? JSON.parse(spec) : spec).label || '';
        } catch {
          /* the server read it; no label to keep */
        }
        noteResubmission(job.id, label);
      }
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
