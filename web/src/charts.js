// Charts: uPlot for η against strain (fast to redraw while points stream in), Vega-Lite for
// polar sector maps (arc marks) and feature plots. Colours are colour-blind safe and match
// the server's SVG figures (src/figures/svg.rs): Okabe–Ito per θ (≤ 7 angles) or viridis,
// viridis for η12 maps, ColorBrewer PuOr centred on 0 for η32 maps.
import uPlot from 'uplot';
import embed from 'vega-embed';

export const OKABE_ITO = ['#e69f00', '#56b4e9', '#009e73', '#d55e00', '#0072b2', '#cc79a7', '#f0e442'];
export const VIRIDIS = ['#440154', '#3b528b', '#21918c', '#5ec962', '#fde725'];
export const PUOR = ['#2d004b', '#8073ac', '#f7f7f7', '#e08214', '#7f3b08'];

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

export function angleColour(k, n) {
  if (n <= OKABE_ITO.length) return OKABE_ITO[k % OKABE_ITO.length];
  return ramp(VIRIDIS, (0.9 * k) / (n - 1));
}

/// Lines of one quantity against strain, one per θ, redrawn cheaply as points arrive.
export class StrainChart {
  constructor(target, yLabel, title) {
    this.target = target;
    this.yLabel = yLabel;
    this.title = title;
    this.plot = null;
    this.thetas = [];
    this.observer = new ResizeObserver(() => this.resize());
    this.observer.observe(target);
  }

  size() {
    const w = Math.max(280, this.target.clientWidth || 600);
    return { width: w, height: Math.round(Math.min(360, Math.max(220, w * 0.5))) };
  }

  resize() {
    this.plot?.setSize(this.size());
  }

  /// curves: [{theta, strain: [], value: []}] sorted by θ.
  set(curves) {
    const thetas = curves.map((c) => c.theta);
    // One x axis for all angles: the union of their strains (usually the same grid).
    const xs = [...new Set(curves.flatMap((c) => c.strain))].sort((a, b) => a - b);
    const index = new Map(xs.map((x, k) => [x, k]));
    const ys = curves.map((c) => {
      const y = new Array(xs.length).fill(null);
      c.strain.forEach((s, k) => { y[index.get(s)] = c.value[k]; });
      return y;
    });
    const data = [xs, ...ys];
    if (!this.plot || thetas.join() !== this.thetas.join()) {
      this.plot?.destroy();
      this.thetas = thetas;
      this.plot = new uPlot({
        ...this.size(),
        title: this.title,
        scales: { x: { time: false } },
        legend: { live: true },
        cursor: { drag: { x: true, y: true } },
        axes: [
          { label: 'strain γ since the rotation (1)', labelSize: 24, size: 44 },
          { label: this.yLabel, labelSize: 24, size: 64 },
        ],
        series: [
          { label: 'γ', value: (u, v) => (v === null || v === undefined ? '—' : v.toPrecision(4)) },
          ...curves.map((c, k) => ({
            label: `θ = ${c.theta}°`,
            stroke: angleColour(k, curves.length),
            width: 1.6,
            spanGaps: true,
            points: { show: false },
            value: (u, v) => (v === null || v === undefined ? '—' : v.toPrecision(5)),
          })),
        ],
      }, data, this.target);
    } else {
      this.plot.setData(data);
    }
  }

  destroy() {
    this.observer.disconnect();
    this.plot?.destroy();
  }
}

const rad = (deg) => (deg * Math.PI) / 180;

/// Colour scale of a map: viridis over the values (η12), PuOr symmetric about 0 (η32).
export function mapScale(quantity, lo, hi) {
  if (quantity === 'eta32') {
    const m = Math.max(Math.abs(lo), Math.abs(hi)) || 1;
    return { domain: [-m, -m / 2, 0, m / 2, m], range: PUOR };
  }
  const w = hi - lo || 1;
  return { domain: VIRIDIS.map((_, k) => lo + (w * k) / (VIRIDIS.length - 1)), range: VIRIDIS };
}

/// A polar sector map (Vega-Lite arc marks), θ = 0 to the right, counter-clockwise positive:
/// Vega measures angles clockwise from 12 o'clock, so a sector [θ1, θ2] is [90° − θ2, 90° − θ1].
/// `layers`: [{sectors, strain_max, source}]; all share one radial scale and one colour scale.
export async function polarMap(target, { quantity, layers, size = 380, title }) {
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
  const all = values.map((v) => v.value);
  const lo = all.length ? Math.min(...all) : 0;
  const hi = all.length ? Math.max(...all) : 1;
  const labels = [0, 45, 90, 135, 180, -135, -90, -45].map((t) => ({
    a: rad(90 - t), r: R + 16, text: t === 180 ? '±180°' : `${t}°`,
  }));
  const rings = [1, 2, 3, 4].map((k) => ({ a: Math.PI, r: (R * k) / 4, text: `γ ${Number((strainMax * k / 4).toPrecision(3))}` }));
  const what = quantity === 'eta32' ? 'η32 / η12_SS (1)' : 'η12 / η12_SS (1)';
  const spec = {
    $schema: 'https://vega.github.io/schema/vega-lite/v6.json',
    title: title ? { text: title, fontSize: 13 } : undefined,
    width: size,
    height: size,
    layer: [
      {
        data: { values },
        mark: { type: 'arc', stroke: null },
        encoding: {
          theta: { field: 'a0', type: 'quantitative', scale: null },
          theta2: { field: 'a1' },
          radius: { field: 'r0', type: 'quantitative', scale: null },
          radius2: { field: 'r1' },
          color: {
            field: 'value', type: 'quantitative', title: what,
            scale: mapScale(quantity, lo, hi),
            legend: { orient: 'right', gradientLength: size * 0.6, format: '.3~f' },
          },
          tooltip: [
            { field: 'source', title: 'source' },
            { field: 'theta', title: 'θ (deg)' },
            { field: 'strain_from', title: 'γ from', format: '.4~g' },
            { field: 'strain_to', title: 'γ to', format: '.4~g' },
            { field: 'value', title: what, format: '.5~f' },
            { field: 'mirrored', title: 'value' },
          ],
        },
      },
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
  const result = await embed(target, spec, { renderer: 'svg', actions: { export: true, source: false, compiled: false, editor: false } });
  target.dataset.sectors = String(values.length);
  return result;
}

/// Points and lines of features against θ, coloured by φ, dashed by source kind.
export async function featurePlot(target, rows, field, yTitle) {
  const spec = {
    $schema: 'https://vega.github.io/schema/vega-lite/v6.json',
    width: 'container',
    height: 240,
    data: { values: rows.filter((r) => Number.isFinite(r[field])) },
    mark: { type: 'line', point: true },
    encoding: {
      x: { field: 'theta', type: 'quantitative', title: 'rotation angle θ (deg)', scale: { domain: [-180, 180] }, axis: { values: [-180, -90, 0, 90, 180] } },
      y: { field, type: 'quantitative', title: yTitle, scale: { zero: false } },
      color: { field: 'phi', type: 'ordinal', title: 'φ', scale: { range: OKABE_ITO } },
      strokeDash: { field: 'kind', type: 'nominal', title: 'source' },
      shape: { field: 'kind', type: 'nominal', title: 'source' },
      detail: { field: 'job', type: 'nominal' },
      tooltip: [{ field: 'source', title: 'job' }, { field: 'phi' }, { field: 'theta', title: 'θ (deg)' }, { field, title: yTitle, format: '.4f' }],
    },
    config: { font: 'system-ui, sans-serif' },
  };
  return embed(target, spec, { renderer: 'svg', actions: { export: true, source: false, compiled: false, editor: false } });
}

/// Lines against strain from rows [{strain, value, series}] (harmonics).
export async function linePlot(target, rows, yTitle) {
  const spec = {
    $schema: 'https://vega.github.io/schema/vega-lite/v6.json',
    width: 'container',
    height: 240,
    data: { values: rows },
    mark: { type: 'line' },
    encoding: {
      x: { field: 'strain', type: 'quantitative', title: 'strain γ since the rotation (1)' },
      y: { field: 'value', type: 'quantitative', title: yTitle },
      color: { field: 'series', type: 'nominal', title: '', scale: { range: [OKABE_ITO[4], OKABE_ITO[3]] } },
      tooltip: [{ field: 'series' }, { field: 'strain', format: '.4~g' }, { field: 'value', format: '.5~f' }],
    },
    config: { font: 'system-ui, sans-serif' },
  };
  return embed(target, spec, { renderer: 'svg', actions: { export: true, source: false, compiled: false, editor: false } });
}
