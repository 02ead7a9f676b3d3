// Exports of what a chart draws, made in the browser from the chart's own series: an SVG
// figure (the normalisation, log γ, the angles shown, error bars or bands, the legend — or a
// θ colour bar for many angles — beside the plot area, never over the data), the same figure
// as PNG (the SVG rasterised at 2×), and a "CSV of what is drawn" (every drawn point with its
// error and its series' η12_SS, under a units row). Also CSV of any table of rows. The
// server's /figures/eta12.svg and eta32.svg take the same options for scripts.
//
// A series is keyed by `seriesKey` (today its θ and source); the SVG carries it as data-key so
// that a test or a script can find a curve.

/// Up to this many series get a legend row each; more angles get a θ colour bar.
export const LEGEND_ROWS = 12;
const W = 900;
const H = 520;
const BOX = { left: 84, top: 44, width: 900 - 84 - 220, height: 520 - 44 - 62 };
/// Longest legend text; the full label is in the row's <title>.
const LEGEND_CHARS = 30;

const num = (v) => v !== null && v !== undefined && Number.isFinite(v);
const esc = (s) => String(s).replace(/[&<>"]/g, (c) => ({ '&': '&amp;', '<': '&lt;', '>': '&gt;', '"': '&quot;' })[c]);
const r2 = (v) => Math.round(v * 100) / 100;

/// The key of a drawn series: its source and its angle (the one place that says what tells
/// two curves apart).
export function seriesKey(s) {
  return `${s.group ?? ''}|${s.theta ?? s.label}`;
}

export function shortLabel(text, max = LEGEND_CHARS) {
  const t = String(text);
  return t.length > max ? `${t.slice(0, max - 1)}…` : t;
}

/// Round tick values over [lo, hi].
function linearTicks(lo, hi, n = 6) {
  const step0 = (hi - lo) / n;
  if (!(step0 > 0)) return [lo];
  const mag = 10 ** Math.floor(Math.log10(step0));
  const step = [1, 2, 2.5, 5, 10].map((m) => m * mag).find((s) => s >= step0);
  const out = [];
  for (let v = Math.ceil(lo / step) * step; v <= hi + step * 1e-9; v += step) out.push(Math.abs(v) < step * 1e-9 ? 0 : v);
  return out;
}

/// Decades over [lo, hi] (with 2 and 5 between them when the range is short).
function logTicks(lo, hi) {
  const out = [];
  const few = Math.log10(hi / lo) < 2.5;
  for (let e = Math.floor(Math.log10(lo)); e <= Math.ceil(Math.log10(hi)); e++) {
    for (const m of few ? [1, 2, 5] : [1]) {
      const v = m * 10 ** e;
      if (v >= lo * (1 - 1e-9) && v <= hi * (1 + 1e-9)) out.push(v);
    }
  }
  return out;
}

const tickText = (v) => (v === 0 ? '0' : Math.abs(v) >= 1e4 || Math.abs(v) < 1e-3 ? v.toExponential(1) : String(Number(v.toPrecision(4))));

/// The dash pattern of a series as an SVG attribute.
const dashAttr = (dash) => (dash?.length ? ` stroke-dasharray="${dash.join(' ')}"` : '');

/// A 26 px sample of a series' line or marker at (x, y).
function sample(s, x, y) {
  if (s.points) return `<circle cx="${x + 13}" cy="${y}" r="3.5" fill="${s.hollow ? 'white' : s.colour}" stroke="${s.colour}" stroke-width="1.5"/>`;
  return `<path d="M${x} ${y}h26" stroke="${s.colour}" stroke-width="${s.width ?? 2}"${dashAttr(s.dash)} fill="none"/>`;
}

/// The key beside the plot area: a row per series, or for many angles a θ colour bar with
/// the range, the rule for line styles and a row per source.
function legend(series, thetaColour) {
  const x0 = BOX.left + BOX.width + 18;
  const parts = [`<g class="legend" data-rows="${series.length <= LEGEND_ROWS ? series.length : 0}">`];
  let y = BOX.top + 8;
  const row = (s, text, full) => {
    parts.push(`<g class="legend-row">${full !== text ? `<title>${esc(full)}</title>` : ''}${sample(s, x0, y)}<text x="${x0 + 32}" y="${y + 4}" font-size="12">${esc(text)}</text></g>`);
    y += 19;
  };
  const angles = series.filter((s) => num(s.theta));
  if (series.length <= LEGEND_ROWS || angles.length < series.length) {
    for (const s of series.slice(0, 24)) row(s, shortLabel(s.label), s.label);
    if (series.length > 24) parts.push(`<text x="${x0}" y="${y + 4}" font-size="12">… and ${series.length - 24} more</text>`);
  } else {
    const id = 'theta-gradient';
    const stops = Array.from({ length: 11 }, (_, k) => `<stop offset="${k / 10}" stop-color="${thetaColour(18 * k)}"/>`).join('');
    const h = 200;
    parts.push(`<defs><linearGradient id="${id}" x1="0" y1="0" x2="0" y2="1">${stops}</linearGradient></defs>`,
      `<text x="${x0}" y="${y + 4}" font-size="12">|θ| (deg), colour</text>`,
      `<rect class="theta-bar" x="${x0}" y="${y + 14}" width="16" height="${h}" fill="url(#${id})"/>`,
      ...[0, 45, 90, 135, 180].map((t) => `<text x="${x0 + 22}" y="${r2(y + 14 + (h * t) / 180 + 4)}" font-size="11">${t}°</text>`));
    y += h + 36;
    const thetas = angles.map((s) => s.theta);
    parts.push(`<text x="${x0}" y="${y}" font-size="12">${new Set(thetas).size} angles, θ = ${Math.min(...thetas)}° … ${Math.max(...thetas)}°</text>`);
    y += 20;
    const groups = [...new Map(series.map((s) => [s.group ?? '', s])).values()];
    if (groups.length > 1) for (const g of groups) row({ ...g, colour: '#444', hollow: false }, shortLabel(g.group || 'this job'), g.group || 'this job');
    if (angles.some((s) => s.theta < 0)) {
      const neg = angles.find((s) => s.theta < 0);
      row({ ...neg, colour: '#444' }, 'θ < 0', 'θ < 0');
    }
  }
  parts.push('</g>');
  return parts.join('');
}

/// An SVG figure of curves against strain: {title, xLabel, yLabel, logX, yRange: [lo, hi]
/// (the chart's, so a clipped jam stays clipped), series: [{label, x, y, err, colour, dash,
/// width, points, hollow, errStyle: 'band'|'bars', theta, group}], notes: [text], marks:
/// [{x, colour, label}] (vertical dotted lines: segment boundaries)}, with
/// `thetaColour` for the colour bar. The plot group carries its scales (data-x-domain,
/// data-y-domain, data-box) so that what is drawn can be read back.
export function figureSvg({ title, xLabel, yLabel, logX, yRange, series, notes = [], marks = [] }, thetaColour) {
  const xs = series.flatMap((s) => s.x.filter((x) => num(x) && (!logX || x > 0)));
  let x0 = xs.length ? Math.min(...xs) : logX ? 1e-3 : 0;
  let x1 = xs.length ? Math.max(...xs) : 1;
  if (!logX) x0 = Math.min(0, x0);
  if (!(x1 > x0)) x1 = logX ? x0 * 10 : x0 + 1;
  let [y0, y1] = yRange || [0, 1];
  if (!(y1 > y0)) [y0, y1] = [y0 - 1, y0 + 1];
  const fx = logX ? (x) => (Math.log10(x) - Math.log10(x0)) / (Math.log10(x1) - Math.log10(x0)) : (x) => (x - x0) / (x1 - x0);
  const px = (x) => r2(BOX.left + fx(x) * BOX.width);
  const py = (y) => r2(BOX.top + (1 - (y - y0) / (y1 - y0)) * BOX.height);
  const out = [
    `<svg xmlns="http://www.w3.org/2000/svg" width="${W}" height="${H}" viewBox="0 0 ${W} ${H}" font-family="sans-serif">`,
    `<rect width="${W}" height="${H}" fill="white"/>`,
    `<text x="${W / 2}" y="24" font-size="16" text-anchor="middle">${esc(shortLabel(title, 90))}</text>`,
    `<clipPath id="plot-area"><rect x="${BOX.left}" y="${BOX.top}" width="${BOX.width}" height="${BOX.height}"/></clipPath>`,
  ];
  // Axes: frame, ticks with labels, the quantities and units.
  const axis = ['<g class="axes" font-size="12">', `<rect x="${BOX.left}" y="${BOX.top}" width="${BOX.width}" height="${BOX.height}" fill="none" stroke="#333"/>`];
  for (const t of logX ? logTicks(x0, x1) : linearTicks(x0, x1)) {
    const x = px(t);
    axis.push(`<path d="M${x} ${BOX.top + BOX.height}v5" stroke="#333"/><text class="x-tick" x="${x}" y="${BOX.top + BOX.height + 18}" text-anchor="middle">${tickText(t)}</text>`);
  }
  for (const t of linearTicks(y0, y1)) {
    const y = py(t);
    axis.push(`<path d="M${BOX.left - 5} ${y}h5" stroke="#333"/><path d="M${BOX.left} ${y}h${BOX.width}" stroke="#eee"/><text class="y-tick" x="${BOX.left - 8}" y="${r2(y + 4)}" text-anchor="end">${tickText(t)}</text>`);
  }
  axis.push(`<text x="${BOX.left + BOX.width / 2}" y="${H - 22}" font-size="14" text-anchor="middle">${esc(logX ? `${xLabel}, log scale` : xLabel)}</text>`,
    `<text transform="translate(20 ${BOX.top + BOX.height / 2}) rotate(-90)" font-size="14" text-anchor="middle">${esc(yLabel)}</text>`, '</g>');
  out.push(...axis);
  out.push(`<g class="plot" clip-path="url(#plot-area)" data-x-scale="${logX ? 'log' : 'linear'}" data-x-domain="${x0} ${x1}" data-y-domain="${y0} ${y1}" data-box="${BOX.left} ${BOX.top} ${BOX.width} ${BOX.height}">`);
  for (const m of marks) {
    if (!num(m.x) || m.x < x0 || m.x > x1 || (logX && !(m.x > 0))) continue;
    out.push(`<path class="mark" data-x="${m.x}" d="M${px(m.x)} ${BOX.top}V${BOX.top + BOX.height}" stroke="${m.colour || '#666'}" stroke-width="1" stroke-dasharray="2 3"><title>${esc(m.label || '')}</title></path>`);
  }
  for (const s of series) {
    const pts = s.x.map((x, k) => [x, s.y[k], s.err?.[k]]).filter(([x, y]) => num(x) && num(y) && (!logX || x > 0));
    const g = [`<g class="series" data-key="${esc(seriesKey(s))}" data-label="${esc(s.label)}"${num(s.theta) ? ` data-theta="${s.theta}"` : ''} data-points="${pts.length}">`];
    const withErr = pts.filter((p) => num(p[2]));
    if (withErr.length && s.errStyle === 'band') {
      const up = withErr.map(([x, y, e]) => `${px(x)} ${py(y + Math.abs(e))}`);
      const down = withErr.reverse().map(([x, y, e]) => `${px(x)} ${py(y - Math.abs(e))}`);
      g.push(`<path class="band" d="M${up.join('L')}L${down.join('L')}Z" fill="${s.colour}" fill-opacity="0.22" stroke="none"/>`);
    } else if (withErr.length) {
      g.push(`<path class="err" d="${withErr.map(([x, y, e]) => `M${px(x)} ${py(y + Math.abs(e))}V${py(y - Math.abs(e))}`).join('')}" stroke="${s.colour}" stroke-width="1"/>`);
    }
    if (s.points) {
      g.push(...pts.map(([x, y]) => `<circle class="point" cx="${px(x)}" cy="${py(y)}" r="2.5" fill="${s.hollow ? 'white' : s.colour}" stroke="${s.colour}"/>`));
    } else if (pts.length) {
      g.push(`<path class="line" d="M${pts.map(([x, y]) => `${px(x)} ${py(y)}`).join('L')}" fill="none" stroke="${s.colour}" stroke-width="${s.width ?? 1.6}"${dashAttr(s.dash)}/>`);
    }
    g.push('</g>');
    out.push(g.join(''));
  }
  out.push('</g>', legend(series, thetaColour));
  notes.forEach((n, k) => out.push(`<text x="${BOX.left}" y="${H - 4 - 14 * (notes.length - 1 - k)}" font-size="11" fill="#555">${esc(shortLabel(n, 140))}</text>`));
  out.push('</svg>');
  return out.join('\n');
}

/// Read the drawn curves back from a figure made by figureSvg: {key: [[strain, value]]}
/// (the inverse of its scales; for tests and scripts).
export function readFigure(svgText) {
  const doc = new DOMParser().parseFromString(svgText, 'image/svg+xml');
  const plot = doc.querySelector('g.plot');
  const [x0, x1] = plot.dataset.xDomain.split(' ').map(Number);
  const [y0, y1] = plot.dataset.yDomain.split(' ').map(Number);
  const [left, top, width, height] = plot.dataset.box.split(' ').map(Number);
  const log = plot.dataset.xScale === 'log';
  const vx = (p) => {
    const f = (p - left) / width;
    return log ? 10 ** (Math.log10(x0) + f * (Math.log10(x1) - Math.log10(x0))) : x0 + f * (x1 - x0);
  };
  const vy = (p) => y0 + (1 - (p - top) / height) * (y1 - y0);
  const out = {};
  for (const g of plot.querySelectorAll('g.series')) {
    const line = g.querySelector('path.line');
    const pts = line
      ? line.getAttribute('d').slice(1).split('L').map((xy) => xy.split(' ').map(Number))
      : [...g.querySelectorAll('circle.point')].map((c) => [Number(c.getAttribute('cx')), Number(c.getAttribute('cy'))]);
    out[g.dataset.key] = pts.map(([x, y]) => [vx(x), vy(y)]);
  }
  return out;
}

/// CSV text of rows (arrays), quoting what needs it.
export function csvText(rows) {
  const cell = (v) => {
    if (v === null || v === undefined || (typeof v === 'number' && !Number.isFinite(v))) return '';
    const t = String(v);
    return /[",\n]/.test(t) ? `"${t.replace(/"/g, '""')}"` : t;
  };
  return `${rows.map((r) => r.map(cell).join(',')).join('\n')}\n`;
}

/// The "CSV of what is drawn": one row per drawn point, under a header and a units row.
/// `quantity` names the value column (eta12, eta32); `unit` is what the values are in (η12_SS
/// of their own angle, or η0); each series' `ss` is the η12_SS it was divided by (in η0).
export function drawnCsv(series, { quantity, unit }) {
  const rows = [
    ['series', 'theta_deg', 'eta12_ss', 'strain', quantity, `${quantity}_err`],
    ['', 'deg', 'η0', '1', unit, unit],
  ];
  for (const s of series) {
    s.x.forEach((x, k) => {
      if (!num(x) || !num(s.y[k])) return;
      rows.push([s.label, s.theta ?? '', s.ss ?? '', x, s.y[k], num(s.err?.[k]) ? Math.abs(s.err[k]) : '']);
    });
  }
  return csvText(rows);
}

/// The SVG rasterised at `scale` × its size, as a PNG blob.
export async function svgToPng(svgText, scale = 2) {
  const url = URL.createObjectURL(new Blob([svgText], { type: 'image/svg+xml' }));
  try {
    const img = new Image();
    await new Promise((resolve, reject) => {
      img.onload = resolve;
      img.onerror = () => reject(new Error('the figure could not be rasterised'));
      img.src = url;
    });
    const canvas = document.createElement('canvas');
    canvas.width = img.naturalWidth * scale;
    canvas.height = img.naturalHeight * scale;
    const ctx = canvas.getContext('2d');
    ctx.fillStyle = 'white';
    ctx.fillRect(0, 0, canvas.width, canvas.height);
    ctx.drawImage(img, 0, 0, canvas.width, canvas.height);
    return await new Promise((resolve) => canvas.toBlob(resolve, 'image/png'));
  } finally {
    URL.revokeObjectURL(url);
  }
}

/// Offer `content` (text or a Blob) as a file download.
export function save(name, content, type = 'text/plain') {
  const blob = content instanceof Blob ? content : new Blob([content], { type });
  const a = document.createElement('a');
  a.href = URL.createObjectURL(blob);
  a.download = name;
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(a.href), 10000);
}

/// A file name from free text (a job's label).
export function fileName(text, max = 60) {
  return String(text).replace(/[^\p{L}\p{N}._-]+/gu, '-').replace(/^-+|-+$/g, '').slice(0, max).replace(/[-.]+$/, '') || 'figure';
}
