// Curves against strain (uPlot): one chart of several series, each with its own strain points,
// drawn as a line (GW, experiments) or as points (DEM), with its uncertainty as a band
// (experiments: ± the noise level) or as error bars (DEM: ± the standard error over replicas),
// on a linear or logarithmic strain axis. The y range ignores a jamming spike: points in the
// last JAM_MARGIN of the strain to a jam are left out of the range (still drawn, clipped at the
// top, with a ▲ where a curve leaves the frame and a note saying so), unless the full range is
// asked for. Used by the job view (one series per θ, overlays of other jobs) and Compare (one
// series per source).
import uPlot from 'uplot';

/// Share of the strain to a jam whose points do not set the y range.
const JAM_MARGIN = 0.2;

const num = (v) => v !== null && v !== undefined && Number.isFinite(v);

/// The y range of `series` (values and their error extents), leaving out what precedes a jam
/// by less than JAM_MARGIN of its strain. {lo, hi, clipped: [labels of series beyond hi or lo]}.
export function yRange(series, { full = false, logX = false } = {}) {
  let lo = Infinity;
  let hi = -Infinity;
  let allLo = Infinity;
  let allHi = -Infinity;
  for (const s of series) {
    const cut = !full && num(s.jamStrain) ? s.jamStrain * (1 - JAM_MARGIN) : Infinity;
    s.x.forEach((x, k) => {
      if (logX && !(x > 0)) return;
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
      if (s.y.some((y, k) => num(y) && (!logX || s.x[k] > 0) && (y > range.hi || y < range.lo))) range.clipped.push(s.label);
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

export class CurveChart {
  /// options: {title, yLabel, xLabel}.
  constructor(target, { title, yLabel, xLabel = 'strain γ since the rotation (1)' }) {
    this.target = target;
    this.title = title;
    this.yLabel = yLabel;
    this.xLabel = xLabel;
    this.plot = null;
    this.key = '';
    this.series = [];
    this.opts = { logX: false, fullRange: false };
    this.note = document.createElement('p');
    this.note.className = 'chart-note';
    this.note.setAttribute('aria-live', 'polite');
    this.holder = document.createElement('div');
    target.append(this.holder, this.note);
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
  /// jamStrain?}]; opts: {logX, fullRange, yLabel, xMax (the last strain shown)}.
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
    this.range = yRange(series, { full: fullRange, logX });
    const clipped = this.range?.clipped || [];
    this.note.textContent = clipped.length
      ? `y axis clipped (▲ where a curve leaves it): ${clipped.join(', ')} rise${clipped.length === 1 ? 's' : ''} towards a jam beyond ${this.range.hi.toPrecision(3)}. Choose “full y range” to see all.`
      : '';
    this.target.dataset.clipped = String(clipped.length);
    const key = [logX, this.yLabel, ...series.map((s) => `${s.label}|${s.colour}|${s.points ? 1 : 0}`)].join(';');
    const data = [xs, ...ys];
    if (!this.plot || key !== this.key) {
      this.plot?.destroy();
      this.key = key;
      this.plot = new uPlot(this.options(series), data, this.holder);
    } else {
      this.plot.setData(data);
    }
    this.target.dataset.xDistr = logX ? 'log' : 'linear';
    this.target.dataset.errorBars = String(errs.reduce((n, e) => n + e.filter(num).length, 0));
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
      legend: { live: true },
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
          width: s.points ? 0 : 1.6,
          dash: s.dash,
          spanGaps: true,
          ...(s.points ? { paths: () => null, points: { show: true, size: 6, fill: s.colour, stroke: s.colour } } : { points: { show: false } }),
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
          for (let i = 0; i < xs.length; i++) {
            if (!num(ys[i]) || !num(es[i])) continue;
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

  /// What is drawn, for tests and the curious.
  info() {
    return {
      axes: this.plot?.axes.map((a) => a.label),
      xDistr: this.plot?.scales.x.distr,
      yRange: this.range && [this.range.lo, this.range.hi],
      clipped: this.range?.clipped || [],
      series: this.series.map((s) => s.label),
    };
  }

  destroy() {
    this.observer.disconnect();
    this.plot?.destroy();
  }
}
