// Fitting the GW model from the dashboard (docs/fit.md): the "Fit GW" form on an experiment's
// or a DEM job's page (which parameters to free, their start and bounds, prefilled with the
// model's defaults and bounds; what to fit to — quantities, normalised or η/η0, the strain
// window, the angles; the model's preshear; the search and its limits), and a fit job's
// results: the fitted curves over the target's data with the fitted window marked, the
// parameters with ± their standard errors, χ²/dof, the quality checks' warnings, the search,
// the identifiability flags in words, and the polar map of the residuals.
import { getJSON, postJSON, el, fmt, jobPath, jobName, thetaText } from './api.js';
import { CurveChart } from './curves.js';
import { thetaColour, polarMap } from './charts.js';
import { curvesOf, pointsOfSeries, normaliser } from './job.js';

/// The GW parameters the form offers, with the model's defaults (docs/gw-model.md) and the
/// fit's default bounds (docs/fit.md); φ_J's lower bound is the target's φ + 0.001.
const PARAMETERS = [
  { name: 'beta', label: 'β', start: 7, min: 0.1, max: 100 },
  { name: 'alpha0', label: 'α0', start: 2.4, min: 0, max: 100 },
  { name: 'chi0', label: 'χ0', start: 2.3, min: 0, max: 100 },
  { name: 'phi_j', label: 'φ_J', start: 0.58, min: null, max: 0.7 },
  { name: 'phi_rcp', label: 'φ_rcp', start: 0.65, min: null, max: 0.75 },
];
const LABELS = Object.fromEntries(PARAMETERS.map((p) => [p.name, p.label]));

/// The angles of a job's protocol.
const anglesOf = (job) => {
  const t = job.spec?.protocol?.theta_deg;
  return Array.isArray(t) ? t : Number.isFinite(t) ? [t] : [];
};

/// The "Fit GW" button and its form, for an experiment or a DEM job with data. `host` is
/// where the form opens.
/// Why the minimiser stopped, in words (the report's `termination`).
const TERMINATION = {
  cost: 'converged: χ² stopped decreasing',
  gradient: 'converged: the gradient of χ² vanished',
  step: 'converged: the parameter steps became negligible',
  max_iterations: 'not converged: the iteration limit was reached first',
  no_descent: 'not converged: no step lowered χ² any more',
  stopped: 'stopped before converging (cancelled)',
};

export function statusWords(f) {
  return TERMINATION[f.termination] || (f.status ? String(f.status).replace(/_/g, ' ') : '—');
}

/// The freed parameters' correlation matrix (one row and column each, the diagonal 1).
function correlationTable(f) {
  const names = (f.parameters || []).map((p) => LABELS[p.name] || p.name);
  const c = f.correlation || [];
  if (names.length < 2 || !c.length) return '';
  return el('div', { class: 'table-wrap', tabindex: '0', role: 'region', 'aria-label': 'correlation matrix' },
    el('table', { id: 'fit-correlation' },
      el('caption', {}, 'Correlations of the fitted parameters (|r| near 1: the data cannot tell them apart)'),
      el('thead', {}, el('tr', {}, el('th', {}, ''), ...names.map((n) => el('th', { scope: 'col' }, n)))),
      el('tbody', {}, ...names.map((n, i) => el('tr', {}, el('th', { scope: 'row' }, n),
        ...names.map((_, j) => el('td', { class: 'num' }, Number.isFinite(c[i]?.[j]) ? c[i][j].toFixed(2) : '—')))))));
}

/// Every quality check beside the numbers, the warnings first (the server's order), each
/// with its status and reason (docs/fit.md#quality).
const CHECK_WORDS = { warning: 'warning', ok: 'ok', skipped: 'not judged' };
function qualityList(f) {
  const checks = f.quality?.checks || [];
  const warn = checks.filter((c) => c.status === 'warning');
  if (!checks.length) return '';
  const ordered = [...warn, ...checks.filter((c) => c.status !== 'warning')];
  return el('div', { id: 'fit-quality', class: warn.length ? 'warning' : 'ok', 'data-status': f.quality.status || '' },
    warn.length ? el('strong', {}, `Quality: ${warn.length} warning${warn.length === 1 ? '' : 's'}`) : el('strong', {}, 'Quality: every check passed'),
    el('ul', {}, ...ordered.map((c) => el('li', { 'data-check': c.name, 'data-status': c.status, class: c.status === 'warning' ? 'warning' : 'muted' },
      el('strong', {}, `${c.name} — ${CHECK_WORDS[c.status] || c.status}: `), c.reason))));
}

/// The profile likelihood interval of a parameter in words, beside its covariance error.
function profileText(p) {
  const pr = p.profile;
  if (!pr) return '—';
  const end = (v) => (Number.isFinite(v) ? fmt(v) : 'open');
  const words = `[${end(pr.lower)}, ${end(pr.upper)}]`;
  return pr.covariance_trusted === false ? `${words} (covariance error not to be trusted)` : words;
}

/// The bootstrap's 95 % interval and spread of a parameter, when there is one.
function bootstrapText(f, p) {
  const b = (f.bootstrap?.parameters || []).find((x) => x.name === p.name);
  return b ? `[${fmt(b.lower)}, ${fmt(b.upper)}], spread ${fmt(b.std, 2)}` : '—';
}

/// A series fit's table: each target's φ, values and own χ²/dof, flagged by the `targets`
/// check when the shared parameters miss it (docs/fit.md#one-parameter-set-for-a-series).
function targetsTable(f) {
  const targets = f.targets || [];
  if (!targets.length) return '';
  const missed = new Set((f.quality?.checks || []).find((c) => c.name === 'targets')?.concerns || []);
  return el('div', { class: 'table-wrap', tabindex: '0', role: 'region', 'aria-label': 'targets of the series' },
    el('table', { id: 'fit-targets' },
      el('caption', {}, 'Each target of the series: its own χ² with the shared parameters'),
      el('thead', {}, el('tr', {}, ...['target', 'φ', 'values', 'χ²/dof', 'dof', 'p', 'verdict'].map((h) => el('th', { scope: 'col' }, h)))),
      el('tbody', {}, ...targets.map((t, k) => el('tr', { 'data-target': t.target, class: missed.has(t.target) ? 'warning' : '' },
        el('th', { scope: 'row' }, el('a', { href: `#/jobs/${encodeURIComponent(t.target)}` }, `${k}: ${t.target.slice(0, 8)}`)),
        el('td', { class: 'num' }, fmt(t.phi)),
        el('td', { class: 'num' }, String(t.values)),
        el('td', { class: 'num', 'data-cell': 'chi2_dof' }, fmt(t.chi2_dof)),
        el('td', { class: 'num' }, fmt(t.dof)),
        el('td', { class: 'num' }, Number.isFinite(t.p_value) ? t.p_value.toExponential(1) : '—'),
        el('td', { 'data-cell': 'verdict' }, missed.has(t.target) ? 'not described by the shared parameters' : 'described within its errors'))))));
}

export function fitAction(job, host) {
  return el('button', { type: 'button', class: 'secondary', id: 'fit-gw', onclick: () => openForm(job, host) }, 'Fit GW');
}

function openForm(job, host) {
  if (host.querySelector('#fit-form')) return;
  const phi = Number(job.phi);
  const error = el('div', { id: 'fit-error', role: 'alert', class: 'warning', hidden: true });
  const rows = PARAMETERS.map((p) => {
    const min = p.min ?? (Number.isFinite(phi) ? Number((phi + 0.001).toFixed(4)) : 0.5);
    const num = (field, v) => el('input', { type: 'text', inputmode: 'decimal', size: 5, id: `fit-${p.name}-${field}`, name: `${p.name}.${field}`, value: String(v), 'aria-label': `${p.label} ${field}` });
    return {
      p,
      free: el('input', { type: 'checkbox', id: `fit-free-${p.name}`, checked: p.name === 'beta' }),
      start: num('start', p.start), min: num('min', min), max: num('max', p.max),
    };
  });
  // What to fit to, the model's preshear and the search (docs/fit.md); an empty box keeps the
  // default the hint names.
  const text = (id, field, hint) => el('input', { type: 'text', inputmode: 'decimal', size: 7, id, 'data-field': field, placeholder: hint, 'aria-label': `${field} (${hint})` });
  const box = (id, field, checked, label) => el('label', {}, el('input', { type: 'checkbox', id, 'data-field': field, checked }), ` ${label}`);
  const opts = {
    eta12: box('fit-q-eta12', 'fit.fit_to.quantities', true, 'η12'),
    eta32: box('fit-q-eta32', 'fit.fit_to.quantities', true, 'η32'),
    normalised: box('fit-normalised', 'fit.fit_to.normalised', true, 'normalised (each angle over its own η12_SS; off: η/η0)'),
    strainMin: text('fit-strain-min', 'fit.fit_to.strain_min', job.kind === 'experiment' ? 'first usable strain' : '0.02'),
    strainMax: text('fit-strain-max', 'fit.fit_to.strain_max', 'end of the data'),
    preshear: el('select', { id: 'fit-preshear', 'data-field': 'protocol.preshear', 'aria-label': 'the model’s preshear' },
      el('option', { value: 'steady' }, 'steady state (default)'), el('option', { value: 'strain' }, 'strain from rest γp')),
    preshearStrain: text('fit-preshear-strain', 'protocol.preshear.strain', 'γp'),
    search: el('select', { id: 'fit-search', 'data-field': 'fit.search', 'aria-label': 'search' },
      el('option', { value: 'global' }, 'global: several starts (default)'), el('option', { value: 'local' }, 'local: from the start values')),
    starts: text('fit-starts', 'fit.starts', '8 · 2^k'),
    seed: text('fit-seed', 'fit.seed', '1'),
    maxEvaluations: text('fit-max-evaluations', 'fit.max_evaluations', 'starts × (iterations + 1) × (k + 2)'),
    maxIterations: text('fit-max-iterations', 'fit.max_iterations', 'default'),
  };
  const targetPre = job.spec?.protocol?.preshear?.strain;
  if (Number.isFinite(targetPre)) opts.preshearStrain.value = String(targetPre);
  opts.preshearStrain.disabled = true;
  opts.preshear.addEventListener('change', () => { opts.preshearStrain.disabled = opts.preshear.value !== 'strain'; });
  opts.search.addEventListener('change', () => {
    for (const b of [opts.starts, opts.seed]) b.disabled = opts.search.value === 'local';
  });
  const angles = anglesOf(job);
  const angleBoxes = angles.map((t) => el('label', {}, el('input', { type: 'checkbox', id: `fit-theta-${String(t).replace(/[^\d]/g, '_')}`, value: String(t), 'data-field': 'fit.fit_to.theta_deg', checked: true }), ` ${t}°`));
  const row = (label, ...c) => el('div', { class: 'row' }, el('span', { class: 'fit-option' }, label), ...c);
  const options = el('fieldset', { class: 'fit-options', id: 'fit-options' }, el('legend', {}, 'What to fit, and how'),
    row('Quantities', opts.eta12, opts.eta32), row('Units', opts.normalised),
    row('Strain window γ', opts.strainMin, ' … ', opts.strainMax),
    angles.length > 1 ? row('Angles θ', el('span', { class: 'angle-boxes' }, ...angleBoxes)) : '',
    row('The model’s preshear', opts.preshear, opts.preshearStrain),
    row('Search', opts.search, el('label', {}, 'starts ', opts.starts), el('label', {}, 'seed ', opts.seed)),
    row('Limits', el('label', {}, 'evaluations ', opts.maxEvaluations), el('label', {}, 'iterations per start ', opts.maxIterations)));
  const submit = el('button', { type: 'submit', id: 'fit-submit' }, 'Start the fit');
  const cancel = el('button', { type: 'button', class: 'secondary', onclick: () => form.remove() }, 'Close');
  const form = el('form', { id: 'fit-form', class: 'card fit-form', onsubmit: (e) => { e.preventDefault(); send(); } },
    el('h2', {}, 'Fit the GW model to this job'),
    el('p', { class: 'muted' }, 'Free the parameters to fit; the others keep the model’s defaults. By default a normalised fit of η12 and η32 at all of the job’s angles, from its first usable strain, by a global search (docs/fit.md); an empty box keeps the default it shows.'),
    el('div', { class: 'table-wrap', tabindex: '0', role: 'region', 'aria-label': 'fit parameters' },
      el('table', { id: 'fit-parameters' },
        el('thead', {}, el('tr', {}, ...['free', 'parameter', 'start', 'min', 'max'].map((h) => el('th', { scope: 'col' }, h)))),
        el('tbody', {}, ...rows.map((r) => el('tr', { 'data-parameter': r.p.name },
          el('td', {}, r.free), el('td', {}, el('label', { for: `fit-free-${r.p.name}` }, r.p.label)),
          el('td', {}, r.start), el('td', {}, r.min), el('td', {}, r.max)))))),
    options, error, el('div', { class: 'row' }, submit, cancel));
  host.append(form);

  async function send() {
    error.hidden = true;
    for (const i of form.querySelectorAll('[aria-invalid]')) i.removeAttribute('aria-invalid');
    const parameters = {};
    for (const r of rows.filter((x) => x.free.checked)) {
      const v = {};
      for (const f of ['start', 'min', 'max']) {
        const t = r[f].value.trim();
        if (t === '') continue;
        const n = Number(t);
        v[f] = Number.isFinite(n) ? n : t; // the API names a value that is not a number
      }
      parameters[r.p.name] = v;
    }
    // A number where one was typed; the text as typed otherwise, so the API names it.
    const value = (input) => {
      const t = input.value.trim();
      if (t === '' || input.disabled) return undefined;
      const n = Number(t);
      return Number.isFinite(n) ? n : t;
    };
    const fitTo = {};
    const quantities = ['eta12', 'eta32'].filter((q) => opts[q].querySelector('input').checked);
    if (quantities.length !== 2) fitTo.quantities = quantities;
    if (!opts.normalised.querySelector('input').checked) fitTo.normalised = false;
    if (value(opts.strainMin) !== undefined) fitTo.strain_min = value(opts.strainMin);
    if (value(opts.strainMax) !== undefined) fitTo.strain_max = value(opts.strainMax);
    const chosen = angleBoxes.map((b) => b.querySelector('input')).filter((b) => b.checked).map((b) => Number(b.value));
    if (angles.length > 1 && chosen.length !== angles.length) fitTo.theta_deg = chosen;
    const fit = { target: job.id, model: 'gw', parameters };
    if (Object.keys(fitTo).length) fit.fit_to = fitTo;
    if (opts.search.value === 'local') fit.search = 'local';
    for (const [key, input] of [['starts', opts.starts], ['seed', opts.seed], ['max_evaluations', opts.maxEvaluations], ['max_iterations', opts.maxIterations]]) {
      if (value(input) !== undefined) fit[key] = value(input);
    }
    const spec = { kind: 'fit', label: `GW fit of ${jobName(job)}`, fit };
    if (opts.preshear.value === 'strain') spec.protocol = { preshear: { strain: value(opts.preshearStrain) ?? opts.preshearStrain.value } };
    submit.disabled = true;
    try {
      const created = await postJSON('/api/v1/jobs', spec);
      location.hash = `#/jobs/${encodeURIComponent(created.id)}`;
    } catch (e) {
      const errs = e.errors?.length ? e.errors : [{ field: e.body?.field, message: e.message }];
      error.replaceChildren(el('strong', {}, 'The fit was not accepted: '),
        el('ul', {}, ...errs.map((x) => el('li', {}, x.field ? el('code', {}, x.field) : '', x.field ? ': ' : '', x.message || x.detail || e.message))));
      error.hidden = false;
      for (const x of errs) {
        const m = /^fit\.parameters\.([a-z0-9_]+)\.(start|min|max)$/.exec(x.field || '');
        if (m) form.querySelector(`#fit-${m[1]}-${m[2]}`)?.setAttribute('aria-invalid', 'true');
        // The other options by the field they carry (an angle's index dropped, then parents).
        let f = String(x.field || '').replace(/\[\d+\]$/, '');
        while (f && !m) {
          const hit = [...form.querySelectorAll('[data-field]')].filter((i) => i.dataset.field === f);
          if (hit.length) {
            for (const i of hit) i.setAttribute('aria-invalid', 'true');
            break;
          }
          f = f.includes('.') ? f.slice(0, f.lastIndexOf('.')) : '';
        }
      }
    } finally {
      submit.disabled = false;
    }
  }
}

/// A fit job's results, drawn into `section` once the job has succeeded.
export async function renderFitResults(section, job) {
  const base = jobPath(job.id);
  // A series fit's curves are drawn for its first target (its table lists them all).
  const targets = [job.spec?.fit?.target].flat().filter(Boolean);
  const target = targets[0];
  const [sum, fitSeries, targetSeries, targetSum] = await Promise.all([
    getJSON(`${base}/summary`),
    getJSON(`${base}/series?format=json&max_points=4000`),
    target ? getJSON(`${jobPath(target)}/series?format=json&max_points=4000`).catch(() => null) : null,
    target ? getJSON(`${jobPath(target)}/summary`).catch(() => null) : null,
  ]);
  const f = sum?.accuracy?.fit || {};
  const ident = f.identifiability || {};
  const pm = (v, e) => (Number.isFinite(e) ? `${fmt(v)} ± ${fmt(e, 2)}` : `${fmt(v)} (no standard error)`);
  const paramRows = (f.parameters || []).map((p) => el('tr', { 'data-parameter': p.name },
    el('th', { scope: 'row' }, LABELS[p.name] || p.name),
    el('td', { class: 'num', 'data-cell': 'value' }, pm(p.value, p.stderr)),
    el('td', { class: 'num', 'data-cell': 'profile' }, profileText(p)),
    ...(f.bootstrap ? [el('td', { class: 'num', 'data-cell': 'bootstrap' }, bootstrapText(f, p))] : []),
    el('td', { class: 'num' }, fmt(p.start)),
    el('td', { class: 'num' }, `${fmt(p.min)} … ${fmt(p.max)}`),
    el('td', {}, p.at_bound ? 'at a bound' : '—')));
  const fixed = Object.entries(f.fixed || {}).map(([k, v]) => `${LABELS[k] || k} = ${fmt(v)}`).join(', ');
  const flags = ident.flags || [];
  const chart12 = el('div', { class: 'chart', id: 'fit-chart-eta12', role: 'img', 'aria-label': 'η12 data and fit against strain' });
  const chart32 = el('div', { class: 'chart', id: 'fit-chart-eta32', role: 'img', 'aria-label': 'η32 data and fit against strain' });
  // The residual maps, η12 beside η32, drawn from the server's grids once the window is known.
  const residualMaps = ['eta12', 'eta32'].map((q) => el('div', { class: 'polar', id: `fit-residual-${q}`, role: 'img', 'aria-label': `${q === 'eta12' ? 'η12' : 'η32'} residuals (data − model)/σ over strain and θ` }));
  const residualNote = el('p', { class: 'muted', id: 'fit-residual-note' });
  section.replaceChildren(
    el('h2', {}, 'GW fit'),
    el('p', {}, targets.length > 1 ? `Targets (${targets.length}, curves of the first): ` : 'Target: ',
      target ? el('a', { href: `#/jobs/${encodeURIComponent(target)}`, id: 'fit-target' }, target) : '—',
      ` — θ ${thetaText(job.spec)}; `, el('strong', { id: 'fit-status' }, statusWords(f))),
    qualityList(f),
    el('div', { class: 'table-wrap', tabindex: '0', role: 'region', 'aria-label': 'fitted parameters' },
      el('table', { id: 'fit-result-table' },
        el('thead', {}, el('tr', {}, ...['parameter', 'value ± standard error', 'profile interval (Δχ² = s²)', ...(f.bootstrap ? ['bootstrap 95 %'] : []), 'start', 'range', 'bound'].map((h) => el('th', { scope: 'col' }, h)))),
        el('tbody', {}, ...paramRows))),
    targetsTable(f),
    el('p', {}, 'χ²/dof = ', el('strong', { id: 'fit-chi2-dof' }, fmt(f.chi2_dof)),
      ` (χ² = ${fmt(f.chi2)}, ${f.dof ?? '—'} degrees of freedom, ${f.values ?? '—'} values fitted)`),
    f.search?.summary ? el('p', { class: 'muted', id: 'fit-search-summary' }, `Search: ${f.search.summary}`) : '',
    f.weighting ? el('p', { class: 'muted', id: 'fit-weighting' }, `Weighting: ${f.weighting.detail || f.weighting.kind || f.weighting}`) : '',
    fixed ? el('p', { class: 'muted' }, `Fixed: ${fixed}.`) : '',
    correlationTable(f),
    el('div', { id: 'fit-identifiability' },
      el('h3', {}, 'Identifiability'),
      el('p', {}, ident.identified ? 'Every freed parameter is determined by the data, and no two are strongly correlated.' : 'Not every freed parameter is determined by the data:'),
      flags.length ? el('ul', {}, ...flags.map((x) => el('li', {}, `${(x.parameters || []).map((n) => LABELS[n] || n).join(', ')}: ${x.message}`))) : '',
      ident.summary ? el('p', { class: 'muted' }, ident.summary) : ''),
    el('h3', {}, 'Data and fit against strain'),
    el('p', { class: 'muted', id: 'fit-curve-note' }),
    el('div', { class: 'grid2' }, chart12, chart32),
    el('h3', {}, 'Residuals (data − model)/σ over (γ, θ)'),
    residualNote,
    el('div', { class: 'grid2' }, ...residualMaps));

  const data = targetSeries ? curvesOf(pointsOfSeries(targetSeries)) : [];
  const model = curvesOf(pointsOfSeries(fitSeries));
  // As fitted: a normalised fit compares each angle's data over its own η12_SS with the model
  // over the model's η12_SS (docs/fit.md), so the curves are drawn that way too.
  const dataSS = normaliser(targetSum);
  const modelSS = normaliser(sum);
  const normalised = job.spec?.fit?.fit_to?.normalised !== false && dataSS && modelSS;
  const unit = normalised ? 'η12_SS' : 'η0';
  const win = job.spec?.fit?.fit_to || {};
  // The window as fitted: the strains of the points the service wrote into the spec.
  const fitted = job.spec?.fit?.data?.angles || [];
  const lo = Math.min(...fitted.map((a) => a.strain?.[0]).filter(Number.isFinite));
  const hi = Math.max(...fitted.map((a) => a.strain?.at(-1)).filter(Number.isFinite));
  const from = Number.isFinite(win.strain_min) ? win.strain_min : lo;
  const to = Number.isFinite(win.strain_max) ? win.strain_max : hi;
  const marks = [from, to].filter(Number.isFinite).map((x, k) => ({ x, colour: '#555', label: k ? 'end of the fitted window' : 'start of the fitted window' }));
  const said = Number.isFinite(win.strain_min) || Number.isFinite(win.strain_max)
    ? `γ = ${Number.isFinite(win.strain_min) ? fmt(win.strain_min) : 'the first usable strain'} … ${Number.isFinite(win.strain_max) ? fmt(win.strain_max) : 'the end of the data'}`
    : 'from the target’s first usable strain to the end of its data';
  const windowText = ` Fitted strain window: ${said}${Number.isFinite(lo) ? ` (points fitted from γ = ${fmt(lo, 4)} to ${fmt(hi, 4)}; dotted lines)` : ''}.`
    + `${win.quantities ? ` Fitted: ${win.quantities.join(' and ')} only.` : ''}${Array.isArray(win.theta_deg) ? ` Angles fitted: ${win.theta_deg.map((t) => `${t}°`).join(', ')}.` : ''}`;
  section.querySelector('#fit-curve-note').textContent = `Points: the target’s data; lines: the GW model at the fitted parameters; both in η/${unit}${normalised ? ' (the data of each angle over its own η12_SS, the model over its own, as fitted)' : ''}.${windowText}`;
  const scale = (c, by) => {
    if (!normalised) return c;
    const ss = by(c.theta);
    const div = (a) => a.map((v) => (v === null ? null : v / ss));
    const divAbs = (a) => a.map((v) => (v === null || v === undefined ? null : v / Math.abs(ss)));
    return { ...c, eta12: div(c.eta12), eta32: div(c.eta32), err12: divAbs(c.err12), err32: divAbs(c.err32) };
  };
  const dataN = data.map((c) => scale(c, dataSS));
  const modelN = model.map((c) => scale(c, modelSS));
  const charts = [];
  for (const [q, box] of [['eta12', chart12], ['eta32', chart32]]) {
    const c = new CurveChart(box, { title: q === 'eta12' ? 'η12' : 'η32', yLabel: `${q === 'eta12' ? 'η12' : 'η32'} / ${unit}`, quantity: q, fileBase: `fit-${job.id.slice(0, 8)}-${q}` });
    const err = q === 'eta12' ? 'err12' : 'err32';
    c.set([
      ...dataN.map((d) => ({ label: `data θ = ${d.theta}°`, x: d.strain, y: d[q], err: d[err], colour: thetaColour(d.theta), points: true, errStyle: 'bars', theta: d.theta, group: 'data', ss: normalised ? dataSS(d.theta) : null })),
      ...modelN.map((m) => ({ label: `fit θ = ${m.theta}°`, x: m.strain, y: m[q], err: m[err], colour: thetaColour(m.theta), theta: m.theta, group: 'fit', ss: normalised ? modelSS(m.theta) : null })),
    ], { yLabel: `${q === 'eta12' ? 'η12' : 'η32'} / ${unit}`, marks, notes: ['Dotted lines: the fitted strain window.'] });
    charts.push(c);
  }
  await drawResiduals(base, residualMaps, residualNote, [from, to]);
  section.dataset.ready = 'true';
  // For tests and the curious: what the fit's charts draw.
  window.shearlabFit = { charts: () => charts.map((c) => c.info()) };
  return () => charts.forEach((c) => c.destroy());
}

/// The polar maps of a fit's residuals (data − model)/σ, η12 and η32, out to the fitted
/// window's end with its edges ringed; a quantity not fitted says so instead. Each map's SVG
/// figure (the server's, for scripts) is linked under it.
async function drawResiduals(base, maps, note, window) {
  const said = [];
  for (const target of maps) {
    const q = target.id.replace('fit-residual-', '');
    const name = q === 'eta12' ? 'η12' : 'η32';
    try {
      const grid = await getJSON(`${base}/polar?residuals=true&quantity=${q}`);
      await polarMap(target, { quantity: q, layers: [{ ...grid, source: 'fit' }], title: `${name} residuals (data − model)/σ`, window });
      target.append(el('p', {}, el('a', { href: `${base}/figures/polar-residual.svg?quantity=${q}`, download: '' }, `${name} residual map (SVG)`)));
      said.push(`${name}: from ${fmt(grid.value_min, 3)} to ${fmt(grid.value_max, 3)}`);
    } catch (e) {
      target.replaceChildren(el('p', { class: 'muted' }, `${name}: ${e.status === 400 ? 'not fitted' : `no map (${e.message})`}.`));
    }
  }
  note.textContent = `Each cell is the residual (data − model)/σ of the fitted points at that strain and angle: 0 (white) is the model through the data, ±1 a typical noise, blue the data below the model and red above; the radius is the fitted strain window's end${said.length ? `. Residuals ${said.join('; ')}` : ''}.`;
}

