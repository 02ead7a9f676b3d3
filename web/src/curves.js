// Curves against strain (uPlot): one chart of several series, each with its own strain points,
// drawn as a line (GW, experiments) or as points (DEM), with its uncertainty as a band
// (experiments: ± the noise level) or as error bars (DEM: ± the standard error over replicas),
// on a linear or logarithmic strain axis. The y range ignores a jamming spike: points in the
// last JAM_MARGIN of the strain to a jam are left out of the range (still drawn, clipped at the
// top, with a ▲ where a curve leaves the frame and a note saying so), unless the full range is
// asked for. Used by the job view (one series per θ, overlays of other jobs) and Compare (one
// series per source).
import uPlot from 'uplot';
import { LEGEND_ROWS, figureSvg, drawnCsv, svgToPng, save, fileName, seriesKey } from './export.js';
import { thetaColour } from './charts.js';

/// Share of the strain to a jam whose points do not set the y range.
const JAM_MARGIN = 0.2;
/// Most error bars drawn per series: denser outputs get a bar on every k-th point.
const MAX_BARS = 120;

const num = (v) => v !== null && v !== undefined && Number.isFinite(v);

/// The y range of `series` (values and their error extents), leaving out what precedes a jam
/// by less than JAM_MARGIN of its strain. {lo, hi, clipped: [labels of series beyond hi or lo]}.
/// `zeroApart`: the point at γ = 0 (the stress at the instant of the turn) sets no range.
export function yRange(series, { full = false, logX = false, zeroApart = false } = {}) {
  let lo = Infinity;
  let hi = -Infinity;
  let allLo = Infinity;
  let allHi = -Infinity;
  for (const s of series) {
    const cut = !full && num(s.jamStrain) ? s.jamStrain * (1 - JAM_MARGIN) : Infinity;
    s.x.forEach((x, k) => {
      if (logX && !(x > 0)) return;
      if (zeroApart && x === 0) return;
      const y = s.y[k];
      if (!num(y)) return;
      const e = num(s.err?.[k]) ? Math.abs(s.err[k]) : 0;
      allLo = Math.min(allLo, y - e);
      allHi = Math.max(allHi, y + e);
      if (x > cut) return;
      lo = Math.min(lo, y - e);
      hi = Math.max(hi, y + e);
    });
  }
  if (!Number.isFinite(lo)) {
    lo = allLo;
    hi = allHi;
  }
  if (!Number.isFinite(lo)) return null;
  const pad = hi > lo ? 0.06 * (hi - lo) : 0.06 * Math.max(Math.abs(lo), 1e-12);
  const range = { lo: lo - pad, hi: hi + pad, clipped: [] };
  if (allHi > range.hi || allLo < range.lo) {
    for (const s of series) {
      if (s.y.some((y, k) => num(y) && (!logX || s.x[k] > 0) && !(zeroApart && s.x[k] === 0) && (y > range.hi || y < range.lo))) range.clipped.push(s.label);
    }
  }
  return range;
}

/// One x axis for all series (the union of their strains) and each series' y and errors on it.
function align(series, logX) {
  const xs = [...new Set(series.flatMap((s) => s.x.filter((x) => num(x) && (!logX || x > 0))))].sort((a, b) => a - b);
  const at = new Map(xs.map((x, k) => [x, k]));
  const ys = [];
  const errs = [];
  for (const s of series) {
    const y = new Array(xs.length).fill(null);
    const e = new Array(xs.length).fill(null);
    s.x.forEach((x, k) => {
      const i = at.get(x);
      if (i === undefined) return;
      y[i] = num(s.y[k]) ? s.y[k] : null;
      e[i] = num(s.err?.[k]) ? Math.abs(s.err[k]) : null;
    });
    ys.push(y);
    errs.push(e);
  }
  return { xs, ys, errs };
}

/// Many angles: a θ colour bar under the chart instead of a legend row each.
function thetaKey(series) {
  const bar = document.createElement('div');
  bar.className = 'theta-key';
  const thetas = series.map((s) => s.theta);
  const stops = Array.from({ length: 11 }, (_, k) => `${thetaColour(18 * k)} ${k * 10}%`).join(', ');
  const groups = [...new Set(series.map((s) => s.group ?? ''))];
  bar.innerHTML = `<span class="theta-bar" style="background: linear-gradient(to right, ${stops})" aria-hidden="true"></span>`
    + '<span class="theta-ticks" aria-hidden="true"><span>0°</span><span>90°</span><span>180°</span></span>';
  const text = document.createElement('span');
  text.className = 'muted';
  text.textContent = `Colour: |θ| from 0° to 180°; ${new Set(thetas).size} angles, θ = ${Math.min(...thetas)}° … ${Math.max(...thetas)}°`
    + `${thetas.some((t) => t < 0) ? '; θ < 0 dashed (hollow markers for points)' : ''}${groups.length > 1 ? '; other jobs in their own line style (listed above)' : ''}.`;
  bar.append(text);
  bar.setAttribute('role', 'note');
  return bar;
}

export class CurveChart {
  /// options: {title, yLabel, xLabel, quantity (the CSV's value column: eta12, eta32),
  /// fileBase (the exports' file name without extension)}.
  constructor(target, { title, yLabel, xLabel = 'strain γ since the rotation (1)', quantity = 'value', fileBase = 'figure' }) {
    this.target = target;
    this.title = title;
    this.yLabel = yLabel;
    this.xLabel = xLabel;
    this.quantity = quantity;
    this.fileBase = fileBase;
    this.plot = null;
    this.key = '';
    this.series = [];
    this.opts = { logX: false, fullRange: false };
    this.note = document.createElement('p');
    this.note.className = 'chart-note';
    this.note.setAttribute('aria-live', 'polite');
    this.holder = document.createElement('div');
    this.legendKey = document.createElement('div');
    this.tools = document.createElement('div');
    this.tools.className = 'chart-tools';
    this.tools.setAttribute('role', 'group');
    this.tools.setAttribute('aria-label', `export ${title}`);
    const id = target.id || 'chart';
    for (const [what, text, run] of [
      ['svg', 'SVG', () => save(`${this.fileName()}.svg`, this.svg(), 'image/svg+xml')],
      ['png', 'PNG', async () => save(`${this.fileName()}.png`, await svgToPng(this.svg()))],
      ['csv', 'CSV of what is drawn', () => save(`${this.fileName()}.csv`, this.csv(), 'text/csv')],
    ]) {
      const b = document.createElement('button');
      Object.assign(b, { type: 'button', className: 'secondary small', id: `${id}-export-${what}`, textContent: text });
      b.setAttribute('aria-label', `${text} of the ${title} chart`);
      b.addEventListener('click', () => Promise.resolve(run()).catch((e) => { this.note.textContent = `Export failed: ${e.message}`; }));
      this.tools.append(b);
    }
    // The plot is the image; the export buttons beside it stay reachable (an element with
    // role img hides its children from assistive technology).
    if (target.getAttribute('role') === 'img') {
      this.holder.setAttribute('role', 'img');
      this.holder.setAttribute('aria-label', target.getAttribute('aria-label') || title);
      target.removeAttribute('role');
    }
    target.append(this.holder, this.legendKey, this.note, this.tools);
    this.observer = new ResizeObserver(() => this.resize());
    this.observer.observe(target);
  }

  size() {
    const w = Math.max(240, (this.target.clientWidth || 600) - 2);
    return { width: w, height: Math.round(Math.min(360, Math.max(220, w * 0.5))) };
  }

  resize() {
    this.plot?.setSize(this.size());
  }

  /// series: [{label, x, y, err?, colour, dash?, points?, errStyle?: 'band'|'bars',
  /// jamStrain?}]; opts: {logX, fullRange, yLabel, xMax (the last strain shown), marks
  /// ([{x, colour, label}]: vertical dotted lines, e.g. a program's segment boundaries),
  /// zeroApart (the γ = 0 point ringed and left out of the y range)}.
  set(series, opts = {}) {
    this.series = series;
    Object.assign(this.opts, opts);
    if (opts.yLabel) this.yLabel = opts.yLabel;
    const { logX, fullRange, xMax } = this.opts;
    if (Number.isFinite(xMax)) {
      series = series.map((s) => {
        const n = s.x.findIndex((x) => x > xMax);
        if (n < 0) return s;
        return { ...s, x: s.x.slice(0, n), y: s.y.slice(0, n), err: s.err?.slice(0, n) };
      });
      this.series = series;
    }
    const { xs, ys, errs } = align(series, logX);
    this.errs = errs;
    this.range = yRange(series, { full: fullRange, logX, zeroApart: this.opts.zeroApart });
    const clipped = this.range?.clipped || [];
    this.note.textContent = clipped.length
      ? `y axis clipped (▲ where a curve leaves it): ${clipped.join(', ')} rise${clipped.length === 1 ? 's' : ''} towards a jam beyond ${this.range.hi.toPrecision(3)}. Choose “full y range” to see all.`
      : '';
    this.target.dataset.clipped = String(clipped.length);
    const key = [logX, this.yLabel, ...series.map((s) => `${seriesKey(s)}|${s.label}|${s.colour}|${s.points ? 1 : 0}|${s.dash || ''}`)].join(';');
    const data = [xs, ...ys];
    if (!this.plot || key !== this.key) {
      this.plot?.destroy();
      this.key = key;
      this.plot = new uPlot(this.options(series), data, this.holder);
    } else {
      this.plot.setData(data);
    }
    const many = this.manyAngles(series);
    this.legendKey.replaceChildren(...(many ? [thetaKey(series)] : []));
    this.target.dataset.legend = many ? 'colour-bar' : 'rows';
    this.target.dataset.xDistr = logX ? 'log' : 'linear';
    this.target.dataset.errorBars = String(errs.reduce((n, e) => n + e.filter(num).length, 0));
    const thinned = series.some((s, k) => s.errStyle !== 'band' && this.barStep(errs[k]) > 1);
    const apart = this.opts.zeroApart && !logX && xs[0] === 0;
    this.target.dataset.barsThinned = String(thinned);
    if (thinned || apart) {
      this.note.textContent = [this.note.textContent,
        thinned ? `Dense outputs: error bars thinned to one every ${Math.max(...errs.map((e, k) => (series[k].errStyle === 'band' ? 1 : this.barStep(e))))} points (every point keeps its error in the CSV).` : '',
        apart ? '○ at γ = 0: the stress at the instant of the turn, left out of the y range.' : ''].filter(Boolean).join(' ');
    }
  }

  options(series) {
    const { logX } = this.opts;
    return {
      ...this.size(),
      title: this.title,
      scales: {
        x: logX ? { time: false, distr: 3 } : { time: false },
        y: { range: (u, min, max) => (this.range ? [this.range.lo, this.range.hi] : uPlot.rangeNum(min, max, 0.1, true)) },
      },
      legend: { show: !this.manyAngles(series), live: true },
      cursor: { drag: { x: true, y: true } },
      axes: [
        { label: logX ? `${this.xLabel}, log scale` : this.xLabel, labelSize: 24, size: 44 },
        { label: this.yLabel, labelSize: 24, size: 64 },
      ],
      series: [
        { label: 'γ', value: (u, v) => (v === null || v === undefined ? '—' : v.toPrecision(4)) },
        ...series.map((s, k) => ({
          label: s.label,
          stroke: s.colour,
          width: s.points ? 0 : (s.width ?? 1.6),
          dash: s.dash,
          spanGaps: true,
          ...(s.points ? { paths: () => null, points: { show: true, size: 6, fill: s.hollow ? '#fff' : s.colour, stroke: s.colour } } : { points: { show: false } }),
          value: (u, v, si, i) => {
            if (v === null || v === undefined) return '—';
            const e = i === null || i === undefined ? null : this.errs?.[k]?.[i];
            return num(e) ? `${v.toPrecision(4)} ± ${e.toPrecision(2)}` : v.toPrecision(5);
          },
        })),
      ],
      hooks: { draw: [(u) => this.drawExtras(u)] },
    };
  }

  /// Error bands and bars, and ▲ where a curve leaves a clipped axis.
  drawExtras(u) {
    const ctx = u.ctx;
    const { left, top, width, height } = u.bbox;
    ctx.save();
    ctx.beginPath();
    ctx.rect(left, top, width, height);
    ctx.clip();
    const xs = u.data[0];
    for (const m of this.opts.marks || []) {
      const x = u.valToPos(m.x, 'x', true);
      if (!Number.isFinite(x) || x < left || x > left + width) continue;
      ctx.strokeStyle = m.colour || '#666';
      ctx.lineWidth = 1.2 * devicePixelRatio;
      ctx.setLineDash([2 * devicePixelRatio, 3 * devicePixelRatio]);
      ctx.beginPath();
      ctx.moveTo(x, top);
      ctx.lineTo(x, top + height);
      ctx.stroke();
      ctx.setLineDash([]);
    }
    this.series.forEach((s, k) => {
      const ys = u.data[k + 1];
      const es = this.errs?.[k];
      if (!u.series[k + 1]?.show) return;
      if (es && es.some(num)) {
        const X = (i) => u.valToPos(xs[i], 'x', true);
        const Y = (v) => u.valToPos(v, 'y', true);
        ctx.strokeStyle = s.colour;
        ctx.fillStyle = s.colour;
        if (s.errStyle === 'band') {
          // One polygon per run of points with errors: upper edge forward, lower back.
          let run = [];
          const flush = () => {
            if (run.length > 1) {
              ctx.globalAlpha = 0.22;
              ctx.beginPath();
              run.forEach((i, n) => (n ? ctx.lineTo(X(i), Y(ys[i] + es[i])) : ctx.moveTo(X(i), Y(ys[i] + es[i]))));
              for (let n = run.length - 1; n >= 0; n--) ctx.lineTo(X(run[n]), Y(ys[run[n]] - es[run[n]]));
              ctx.closePath();
              ctx.fill();
              ctx.globalAlpha = 1;
            }
            run = [];
          };
          for (let i = 0; i < xs.length; i++) {
            if (num(ys[i]) && num(es[i])) run.push(i);
            else if (!num(ys[i])) continue;
            else flush();
          }
          flush();
        } else {
          ctx.lineWidth = 1.2 * devicePixelRatio;
          const cap = 3 * devicePixelRatio;
          const every = this.barStep(es);
          let n = 0;
          for (let i = 0; i < xs.length; i++) {
            if (!num(ys[i]) || !num(es[i])) continue;
            if (n++ % every) continue;
            const x = X(i);
            const a = Y(ys[i] + es[i]);
            const b = Y(ys[i] - es[i]);
            ctx.beginPath();
            ctx.moveTo(x, a);
            ctx.lineTo(x, b);
            ctx.moveTo(x - cap, a);
            ctx.lineTo(x + cap, a);
            ctx.moveTo(x - cap, b);
            ctx.lineTo(x + cap, b);
            ctx.stroke();
          }
        }
      }
      if (this.opts.zeroApart && !this.opts.logX && xs[0] === 0 && num(ys[0])) {
        // The instant of the turn, ringed.
        ctx.strokeStyle = s.colour;
        ctx.lineWidth = 1.5 * devicePixelRatio;
        ctx.beginPath();
        ctx.arc(u.valToPos(0, 'x', true), u.valToPos(ys[0], 'y', true), 6 * devicePixelRatio, 0, 2 * Math.PI);
        ctx.stroke();
      }
      if (this.range?.clipped.includes(s.label)) {
        // The first point of the curve above the frame.
        const i = ys.findIndex((v) => num(v) && v > this.range.hi);
        if (i >= 0) {
          const x = u.valToPos(xs[i], 'x', true);
          const h = 7 * devicePixelRatio;
          ctx.fillStyle = s.colour;
          ctx.beginPath();
          ctx.moveTo(x, top + 1);
          ctx.lineTo(x - h * 0.6, top + h + 1);
          ctx.lineTo(x + h * 0.6, top + h + 1);
          ctx.closePath();
          ctx.fill();
        }
      }
    });
    ctx.restore();
  }

  /// Every how many points an error bar is drawn (1 until a series has MAX_BARS).
  barStep(es) {
    return Math.max(1, Math.ceil(es.filter(num).length / MAX_BARS));
  }

  /// More series than legend rows, all of them angles: a colour bar says which is which.
  manyAngles(series) {
    return series.length > LEGEND_ROWS && series.every((s) => Number.isFinite(s.theta));
  }

  /// The series as drawn: the ones shown (a legend click hides one), on the strains the
  /// axis can show (γ > 0 on a log axis).
  drawn() {
    const { logX } = this.opts;
    return this.series.filter((_, k) => this.plot?.series[k + 1]?.show !== false).map((s) => {
      if (!logX) return s;
      const keep = s.x.map((x) => x > 0);
      const f = (v) => v?.filter((_, k) => keep[k]);
      return { ...s, x: f(s.x), y: f(s.y), err: f(s.err) };
    });
  }

  fileName() {
    return fileName(typeof this.fileBase === 'function' ? this.fileBase() : this.fileBase, 120);
  }

  /// The figure of what is drawn, as SVG text.
  svg() {
    return figureSvg({
      title: this.opts.figureTitle || this.title,
      xLabel: this.xLabel,
      yLabel: this.yLabel,
      logX: this.opts.logX,
      yRange: this.range && [this.range.lo, this.range.hi],
      series: this.drawn(),
      notes: this.opts.notes || [],
      marks: this.opts.marks || [],
    }, thetaColour);
  }

  /// The CSV of what is drawn (values in the y axis' units, each series' η12_SS beside it).
  csv() {
    const unit = /η12_SS/.test(this.yLabel) ? 'η12_SS' : 'η0';
    return drawnCsv(this.drawn(), { quantity: this.quantity, unit });
  }

  /// What is drawn, for tests and the curious.
  info() {
    return {
      axes: this.plot?.axes.map((a) => a.label),
      xDistr: this.plot?.scales.x.distr,
      yRange: this.range && [this.range.lo, this.range.hi],
      clipped: this.range?.clipped || [],
      series: this.series.map((s) => s.label),
      keys: this.series.map(seriesKey),
      dashes: this.series.map((s) => (s.dash ? s.dash.join(',') : '')),
      legend: this.manyAngles(this.series) ? 'colour-bar' : 'rows',
      marks: (this.opts.marks || []).map((m) => ({ x: m.x, label: m.label })),
      zeroApart: !!this.opts.zeroApart,
    };
  }

  destroy() {
    this.observer.disconnect();
    this.plot?.destroy();
  }
}
