// Charts: uPlot for η against strain (curves.js: fast to redraw while points stream in),
// Vega-Lite for polar sector maps (arc marks) and feature plots. Colours are colour-blind safe
// and match the server's SVG figures (src/figures/svg.rs): a θ has the same colour in every
// job (viridis over |θ|, thetaColour), viridis for η12 maps, ColorBrewer PuOr centred on 0
// for η32 maps. Polar maps never invent data: angles without data are hatched, angles that
// follow by symmetry are outlined, and the legend says which.
import embed from 'vega-embed';

// `ast`: Vega evaluates its expressions with its interpreter instead of compiling them with
// `Function`, so the dashboard runs under the server's Content-Security-Policy, whose
// script-src has no 'unsafe-eval' (src/api/web.rs).
const EMBED = { renderer: 'svg', ast: true, actions: { export: true, source: false, compiled: false, editor: false } };

export const OKABE_ITO = ['#e69f00', '#56b4e9', '#009e73', '#d55e00', '#0072b2', '#cc79a7', '#f0e442'];
export const VIRIDIS = ['#440154', '#3b528b', '#21918c', '#5ec962', '#fde725'];
export const PUOR = ['#2d004b', '#8073ac', '#f7f7f7', '#e08214', '#7f3b08'];
/// Residuals (data − model)/σ: ColorBrewer RdBu, blue below the model, red above (svg.rs RDBU).
export const RDBU = ['#2166ac', '#92c5de', '#f7f7f7', '#f4a582', '#b2182b'];

function hex(c) {
  return [1, 3, 5].map((k) => parseInt(c.slice(k, k + 2), 16));
}

export function ramp(stops, t) {
  const x = Math.min(Math.max(Number.isFinite(t) ? t : 0.5, 0), 1) * (stops.length - 1);
  const k = Math.min(Math.floor(x), stops.length - 2);
  const f = x - k;
  const a = hex(stops[k]);
  const b = hex(stops[k + 1]);
  return `rgb(${a.map((v, i) => Math.round(v + (b[i] - v) * f)).join(',')})`;
}

/// The colour of an angle, the same in every job and in the SVG figures: viridis over
/// |θ| ∈ [0°, 180°] (η12 is even in θ), short of viridis' pale end.
export function thetaColour(theta) {
  return ramp(VIRIDIS, (0.9 * Math.min(Math.abs(theta), 180)) / 180);
}

/// Distinct colours for series that are not angles (sources, jobs): Okabe–Ito, then viridis.
export function seriesColour(k, n) {
  if (n <= OKABE_ITO.length) return OKABE_ITO[k % OKABE_ITO.length];
  return ramp(VIRIDIS, (0.9 * k) / (n - 1));
}

/// A page-wide SVG pattern for "no data" (polar maps refer to it as url(#shearlab-hatch)).
function ensureHatch() {
  if (document.getElementById('shearlab-hatch')) return;
  const ns = 'http://www.w3.org/2000/svg';
  const svg = document.createElementNS(ns, 'svg');
  svg.setAttribute('width', '0');
  svg.setAttribute('height', '0');
  svg.setAttribute('aria-hidden', 'true');
  svg.style.position = 'absolute';
  svg.innerHTML = '<defs><pattern id="shearlab-hatch" width="7" height="7" patternUnits="userSpaceOnUse" patternTransform="rotate(45)">'
    + '<rect width="7" height="7" fill="#eeeeee"/><line x1="0" y1="0" x2="0" y2="7" stroke="#969696" stroke-width="1.6"/></pattern></defs>';
  document.body.append(svg);
}

const rad = (deg) => (deg * Math.PI) / 180;

/// A Vega-Lite chart drawn as SVG with only vega-embed's export actions (SVG, PNG of what is
/// drawn), its "⋯" menu named for assistive technology.
async function embedChart(target, spec) {
  const result = await embed(target, spec, EMBED);
  const name = target.getAttribute('aria-label') || target.id.replace(/-/g, ' ') || 'chart';
  const menu = target.querySelector('.vega-actions-wrapper summary, details > summary');
  menu?.setAttribute('aria-label', `export ${name} as SVG or PNG`);
  return result;
}

/// Colour scale of a map: viridis over the values (η12), PuOr symmetric about 0 (η32), RdBu
/// symmetric about 0 for a fit's residuals (either quantity).
export function mapScale(quantity, lo, hi, residual = false) {
  if (residual) {
    const m = Math.max(Math.abs(lo), Math.abs(hi)) || 1;
    return { domain: [-m, -m / 2, 0, m / 2, m], range: RDBU };
  }
  if (quantity === 'eta32') {
    const m = Math.max(Math.abs(lo), Math.abs(hi)) || 1;
    return { domain: [-m, -m / 2, 0, m / 2, m], range: PUOR };
  }
  const w = hi - lo || 1;
  return { domain: VIRIDIS.map((_, k) => lo + (w * k) / (VIRIDIS.length - 1)), range: VIRIDIS };
}

/// A polar sector map (Vega-Lite arc marks), θ = 0 to the right, counter-clockwise positive:
/// Vega measures angles clockwise from 12 o'clock, so a sector [θ1, θ2] is [90° − θ2, 90° − θ1].
/// `layers`: [{sectors, empty, strain_max, source}] (the server's grids); all share one radial
/// scale and one colour scale. Under the sectors the whole disc is hatched, so whatever has no
/// data (angles not measured, rings past a jam) shows as hatched; angles filled by the
/// symmetry η12(−θ) = η12(θ), η32(−θ) = −η32(θ) are outlined in white. The size follows the
/// container (a phone gets a smaller disc with the colour bar below it). A residual grid
/// (`residual`, a fit's (data − model)/σ) is drawn on RdBu centred on 0, says so on its colour
/// bar, and `window` [γ_from, γ_to] rings the fitted strain window (its end is the radius).
/// Rings are labelled at the grid's round `ring_labels`.
export async function polarMap(target, { quantity, layers, size = 380, title, window: fitted }) {
  ensureHatch();
  const room = target.clientWidth || size + 120;
  const narrow = room < size + 130;
  size = Math.max(200, Math.min(size, narrow ? room - 24 : size));
  const R = size / 2 - 34;
  const strainMax = Math.max(...layers.map((l) => l.strain_max), 1e-300);
  const scale = R / strainMax;
  const values = layers.flatMap((l) => l.sectors.map((s) => ({
    a0: rad(90 - s.theta_to_deg),
    a1: rad(90 - s.theta_from_deg),
    r0: s.strain_from * scale,
    r1: s.strain_to * scale,
    theta: s.theta_deg,
    strain_from: s.strain_from,
    strain_to: s.strain_to,
    value: s.value,
    source: l.source || '',
    mirrored: s.mirrored ? 'by symmetry' : 'computed',
  })));
  // One outline per angle filled by symmetry, over its whole radius.
  const outlines = [];
  for (const l of layers) {
    const seen = new Map();
    for (const s of l.sectors) {
      if (!s.mirrored) continue;
      const o = seen.get(s.theta_deg);
      if (o) o.r1 = Math.max(o.r1, s.strain_to * scale);
      else seen.set(s.theta_deg, { a0: rad(90 - s.theta_to_deg), a1: rad(90 - s.theta_from_deg), r0: 0, r1: s.strain_to * scale });
    }
    outlines.push(...seen.values());
  }
  const empty = layers.flatMap((l) => (l.empty || []).map((e) => ({ from: e.theta_from_deg, to: e.theta_to_deg })));
  const all = values.map((v) => v.value);
  const lo = all.length ? Math.min(...all) : 0;
  const hi = all.length ? Math.max(...all) : 1;
  const labels = [0, 45, 90, 135, 180, -135, -90, -45].map((t) => ({
    a: rad(90 - t), r: R + 16, text: t === 180 ? '±180°' : `${t}°`,
  }));
  const residual = layers.some((l) => l.residual);
  // Round strains (the server's ring_labels), else quarters of the radius.
  const round = layers.find((l) => Array.isArray(l.ring_labels) && l.ring_labels.length && l.strain_max === strainMax)?.ring_labels
    ?? [1, 2, 3, 4].map((k) => Number((strainMax * k / 4).toPrecision(2)));
  const ringStrains = round.filter((g) => g > 0 && g <= strainMax * (1 + 1e-9));
  const rings = ringStrains.map((g) => ({ a: Math.PI, r: g * scale, g, text: `γ ${g}` }));
  const windowRings = (fitted || []).filter((g) => Number.isFinite(g) && g > 0 && g <= strainMax * (1 + 1e-9))
    .map((g) => ({ a0: 0, a1: 2 * Math.PI, r0: g * scale, r1: g * scale, g }));
  const q = quantity === 'eta32' ? 'η32' : 'η12';
  const what = residual ? `${q}: (data − model)/σ` : `${q} / η12_SS (1)`;
  const rule = quantity === 'eta32' ? 'η32(−θ) = −η32(θ)' : 'η12(−θ) = η12(θ)';
  const key = [
    { k: 0, text: residual ? 'hatched: not fitted (outside the fitted window or angles)' : 'hatched: not measured', fill: 'url(#shearlab-hatch)', stroke: '#969696' },
    ...(windowRings.length ? [{ k: 2, text: `dashed rings: the fitted window γ = ${windowRings.map((w) => Number(w.g.toPrecision(4))).join(' … ')}`, fill: '#ffffff', stroke: '#222222' }] : []),
    ...(outlines.length ? [{ k: 1, text: `white outline: by symmetry ${rule}`, fill: '#8c8c8c', stroke: '#ffffff' }] : []),
  ];
  const arc = (name, data, mark, extra = {}) => ({
    name,
    data: { values: data },
    mark: { type: 'arc', ...mark },
    encoding: {
      theta: { field: 'a0', type: 'quantitative', scale: null },
      theta2: { field: 'a1' },
      radius: { field: 'r0', type: 'quantitative', scale: null },
      radius2: { field: 'r1' },
      ...extra,
    },
  });
  const spec = {
    $schema: 'https://vega.github.io/schema/vega-lite/v6.json',
    // The title is cut to the disc's width (the full title is the chart's accessible name).
    title: title ? { text: title, fontSize: 13, limit: size + (narrow ? 0 : 90) } : undefined,
    width: size,
    height: size,
    layer: [
      // The whole disc, hatched: what no sector covers has no data.
      arc('nodata', [{ a0: 0, a1: 2 * Math.PI, r0: 0, r1: R }], { fill: 'url(#shearlab-hatch)', stroke: '#969696', strokeWidth: 0.5, tooltip: null }),
      arc('sectors', values, { stroke: null }, {
        color: {
          field: 'value', type: 'quantitative', title: what,
          scale: mapScale(quantity, lo, hi, residual),
          legend: narrow
            ? { orient: 'bottom', direction: 'horizontal', gradientLength: size * 0.7, format: '.3~f', titleLimit: size }
            : { orient: 'right', gradientLength: size * 0.6, format: '.3~f' },
        },
        tooltip: [
          { field: 'source', title: 'source' },
          { field: 'theta', title: 'θ (deg)' },
          { field: 'strain_from', title: 'γ from', format: '.4~g' },
          { field: 'strain_to', title: 'γ to', format: '.4~g' },
          { field: 'value', title: what, format: '.5~f' },
          { field: 'mirrored', title: 'value' },
        ],
      }),
      arc('mirrored', outlines, { fill: null, stroke: '#ffffff', strokeWidth: 1.5, strokeDash: [4, 2], tooltip: null }),
      // Thin grey rings at the labelled strains, the fitted window's edges dashed in black.
      arc('rings', rings.map((x) => ({ a0: 0, a1: 2 * Math.PI, r0: x.r, r1: x.r })), { fill: null, stroke: '#787878', strokeWidth: 0.6, tooltip: null }),
      ...(windowRings.length ? [arc('window', windowRings, { fill: null, stroke: '#222222', strokeWidth: 1.2, strokeDash: [5, 3], tooltip: null })] : []),
      {
        data: { values: labels },
        mark: { type: 'text', fontSize: 11, color: '#222' },
        encoding: {
          theta: { field: 'a', type: 'quantitative', scale: null },
          radius: { field: 'r', type: 'quantitative', scale: null },
          text: { field: 'text' },
        },
      },
      {
        data: { values: rings },
        mark: { type: 'text', fontSize: 10, color: '#333', dy: -6, align: 'center' },
        encoding: {
          theta: { field: 'a', type: 'quantitative', scale: null },
          radius: { field: 'r', type: 'quantitative', scale: null },
          text: { field: 'text' },
        },
      },
    ],
    config: { view: { stroke: null }, font: 'system-ui, sans-serif' },
  };
  const result = await embedChart(target, spec);
  // The key of hatching and outlines, as HTML under the map (Vega's legends are for scales).
  target.append(el('ul', { class: 'map-key' }, ...key.map((x) => el('li', {},
    el('span', { class: 'swatch', style: `background: ${x.k === 0 ? 'repeating-linear-gradient(45deg,#eee 0 3px,#969696 3px 4.5px)' : x.fill}; outline: 1.5px dashed ${x.stroke}; outline-offset: -3px` }),
    ' ', x.text))));
  target.dataset.sectors = String(values.length);
  target.dataset.empty = JSON.stringify(empty);
  target.dataset.mirrored = String(outlines.length);
  target.dataset.rings = JSON.stringify(ringStrains);
  target.dataset.colourDomain = JSON.stringify(mapScale(quantity, lo, hi, residual).domain);
  target.dataset.colourTitle = what;
  target.dataset.values = JSON.stringify(values.map((v) => [v.theta, v.strain_from, v.strain_to, v.value]));
  return result;
}

function el(tag, attrs, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) e.setAttribute(k, v);
  e.append(...children);
  return e;
}

/// Features against θ: one colour per job (distinct), marker by source kind, error bars where
/// the feature has one, the θ axis over the measured angles only. Rows:
/// [{job, source, kind, phi, theta, [field]: value, [field + '_err']: error}]. An angle whose
/// feature is not a plain number (not resolved, or no minimum: monotone) carries its raw value
/// in `[field + '_open']` and the reason in `[field + '_why']`: it is drawn as an open marker
/// at that value, off the line, so that no measured angle is dropped from the plot.
export async function featurePlot(target, rows, field, yTitle) {
  const data = rows.filter((r) => Number.isFinite(r[field]));
  const open = rows.filter((r) => !Number.isFinite(r[field]) && Number.isFinite(r[`${field}_open`]))
    .map((r) => ({ ...r, value: r[`${field}_open`], why: r[`${field}_why`] || 'not resolved' }));
  if (!data.length && !open.length) {
    target.replaceChildren(el('p', { class: 'muted' }, `${yTitle}: no value at any angle (see the summary table).`));
    return null;
  }
  const thetas = [...data, ...open].map((r) => r.theta);
  const t0 = Math.min(...thetas);
  const t1 = Math.max(...thetas);
  const pad = Math.max(5, (t1 - t0) * 0.04);
  const jobs = [...new Set([...data, ...open].map((r) => r.source))];
  const colour = { field: 'source', type: 'nominal', title: 'job', scale: { domain: jobs, range: jobs.map((_, k) => seriesColour(k, jobs.length)) }, legend: { orient: 'bottom', columns: 1, labelLimit: Math.max(120, Math.min(320, (target.clientWidth || 400) - 70)) } };
  const bars = data.filter((r) => Number.isFinite(r[`${field}_err`])).map((r) => ({ ...r, lo: r[field] - r[`${field}_err`], hi: r[field] + r[`${field}_err`] }));
  const x = { field: 'theta', type: 'quantitative', title: 'rotation angle θ (deg)', scale: { domain: [t0 - pad, t1 + pad], nice: false } };
  const spec = {
    $schema: 'https://vega.github.io/schema/vega-lite/v6.json',
    width: 'container',
    height: 240,
    layer: [
      ...(data.length ? [{
        data: { values: data },
        mark: { type: 'line', point: true },
        encoding: {
          x,
          y: { field, type: 'quantitative', title: yTitle, scale: { zero: false } },
          color: colour,
          shape: { field: 'kind', type: 'nominal', title: 'source' },
          detail: { field: 'job', type: 'nominal' },
          tooltip: [{ field: 'source', title: 'job' }, { field: 'phi', title: 'φ' }, { field: 'theta', title: 'θ (deg)' }, { field, title: yTitle, format: '.4f' }, { field: `${field}_err`, title: '± (1 s.e.)', format: '.2g' }],
        },
      }] : []),
      ...(bars.length ? [{
        data: { values: bars },
        mark: { type: 'rule', strokeWidth: 1.5 },
        encoding: { x, y: { field: 'lo', type: 'quantitative' }, y2: { field: 'hi' }, color: { ...colour, legend: null } },
      }] : []),
      ...(open.length ? [{
        name: 'open',
        data: { values: open },
        mark: { type: 'point', filled: false, size: 70, strokeWidth: 1.8 },
        encoding: {
          x,
          y: { field: 'value', type: 'quantitative', title: yTitle, scale: { zero: false } },
          color: { ...colour, legend: data.length ? null : colour.legend },
          tooltip: [{ field: 'source', title: 'job' }, { field: 'theta', title: 'θ (deg)' }, { field: 'value', title: yTitle, format: '.4f' }, { field: 'why', title: 'open marker' }],
        },
      }] : []),
    ],
    config: { font: 'system-ui, sans-serif' },
  };
  target.dataset.errorBars = String(bars.length);
  target.dataset.thetaDomain = JSON.stringify([t0 - pad, t1 + pad]);
  target.dataset.open = JSON.stringify(open.map((r) => [r.theta, r.value, r.why]));
  const result = await embedChart(target, spec);
  if (open.length) {
    target.append(el('p', { class: 'muted feature-open-note' }, `Open markers: ${open.map((r) => `θ = ${r.theta}° (${r.why})`).join('; ')} — the raw value, not a resolved feature.`));
  }
  return result;
}

/// Lines against strain from rows [{strain, value, series, lo?, hi?}] (harmonics): where a
/// row has lo and hi, its series gets a band between them (± its error), under the line.
export async function linePlot(target, rows, yTitle) {
  const colour = { field: 'series', type: 'nominal', title: '', scale: { range: [OKABE_ITO[4], OKABE_ITO[3]] } };
  const x = { field: 'strain', type: 'quantitative', title: 'strain γ since the rotation (1)' };
  const band = rows.filter((r) => Number.isFinite(r.lo) && Number.isFinite(r.hi));
  const spec = {
    $schema: 'https://vega.github.io/schema/vega-lite/v6.json',
    width: 'container',
    height: 240,
    layer: [
      ...(band.length ? [{
        data: { values: band },
        mark: { type: 'area', opacity: 0.22 },
        encoding: { x, y: { field: 'lo', type: 'quantitative', title: yTitle }, y2: { field: 'hi' }, color: { ...colour, legend: null } },
      }] : []),
      {
        data: { values: rows },
        mark: { type: 'line' },
        encoding: {
          x,
          y: { field: 'value', type: 'quantitative', title: yTitle },
          color: colour,
          tooltip: [{ field: 'series' }, { field: 'strain', format: '.4~g' }, { field: 'value', format: '.5~f' }, { field: 'err', title: '± (1 s.e.)', format: '.2g' }],
        },
      },
    ],
    config: { font: 'system-ui, sans-serif' },
  };
  target.dataset.bands = String(band.length);
  target.dataset.band = JSON.stringify(band.map((r) => [r.series, r.strain, r.lo, r.hi]));
  return embedChart(target, spec);
}
