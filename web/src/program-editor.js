// The program editor of the new-job form (`protocol.programs`, docs/programs.md): programs and
// their segments (shear, turn, force and, for the GW model, flow) added, edited, removed and
// reordered, with the plate's path drawn in the x–z plane as the values are typed and one
// stage's stroke as a box. Every input carries the path the server names in its problem
// details (`protocol.programs[1].segments[0].turn.to_deg`), so an error is shown next to it.
import { el } from './api.js';
import { OKABE_ITO } from './charts.js';
import { plannedPath, pathFigure, GAP_MM, STROKE_MM } from './plate.js';

/// Fields of each segment kind: [name, label, unit].
export const SEGMENT_FIELDS = {
  shear: [['direction_deg', 'direction d', 'deg'], ['strain', 'strain', '1']],
  turn: [['from_deg', 'from', 'deg'], ['to_deg', 'to', 'deg'], ['strain', 'strain', '1']],
  force: [['direction_deg', 'force direction d', 'deg'], ['strain', 'strain', '1']],
  flow: [['velocity_gradient', 'velocity gradient L (3 rows; a b c; d e f; g h i)', '1'], ['strain', 'strain', '1']],
};
const KIND_WORDS = {
  shear: 'shear: velocity held along d',
  turn: 'turn: the direction turns linearly with strain',
  force: 'force: the force held along d, the direction ψ solved',
  flow: 'flow: any traceless velocity gradient (no plate)',
};
const DEFAULTS = {
  shear: { direction_deg: '90', strain: '5' },
  turn: { from_deg: '0', to_deg: '90', strain: '1.5708' },
  force: { direction_deg: '30', strain: '3' },
  flow: { velocity_gradient: '0 1 0; 0 0 0; 0 0 0', strain: '1' },
};

const NUMBER = /^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$/;

/// "a b c; d e f; g h i" → [[a, b, c], …] or {error}.
export function parseGradient(text) {
  const rows = text.split(';').map((r) => r.trim().split(/[\s,]+/).filter(Boolean));
  if (rows.length !== 3 || rows.some((r) => r.length !== 3)) return { error: 'write three rows of three numbers, rows separated by ;' };
  const bad = rows.flat().find((v) => !NUMBER.test(v));
  if (bad !== undefined) return { error: `${JSON.stringify(bad)} is not a number` };
  return { value: rows.map((r) => r.map(Number)) };
}

/// `kinds`: the segment kinds offered (flow only where the source can run it).
export function programEditor({ kinds = ['shear', 'turn', 'force', 'flow'], onChange = () => {}, gap = () => GAP_MM, stroke = () => STROKE_MM, preshearStrain = () => 0 } = {}) {
  // The editor's state is the text typed, so that moving a segment keeps what was written.
  let programs = [{ label: 'quarter turn then back', segments: [{ kind: 'shear', values: { direction_deg: '90', strain: '2' } }, { kind: 'shear', values: { direction_deg: '0', strain: '2' } }] }];
  let offered = kinds;
  const list = el('div', { class: 'programs', id: 'program-list' });
  const figure = el('div', { id: 'program-path', 'aria-live': 'polite' });
  const general = el('p', { class: 'field-error', id: 'prog-error', role: 'alert', 'data-error-for': 'protocol.programs' });
  const add = el('button', { type: 'button', class: 'secondary', id: 'prog-add', onclick: () => { programs.push({ label: '', segments: [{ kind: 'shear', values: { ...DEFAULTS.shear } }] }); render(`prog-${programs.length - 1}-label`); } }, 'Add program');
  const root = el('div', { class: 'program-editor', id: 'program-editor' },
    el('p', { class: 'muted' }, 'Each program runs from the same preshear state (as each θ does); its segments run one after the other. Directions are absolute, like θ: 0° is the preshear direction. Strain counts along the path.'),
    list, general, add, figure);

  const move = (arr, k, by) => {
    const j = k + by;
    if (j < 0 || j >= arr.length) return false;
    [arr[k], arr[j]] = [arr[j], arr[k]];
    return true;
  };

  function field(path, id, label, unit, value, onInput) {
    const input = el('input', { id, type: 'text', autocomplete: 'off', inputmode: unit === 'deg' || unit === '1' ? 'decimal' : null, value, 'data-path': path, 'aria-describedby': `${id}-error` });
    input.addEventListener('input', () => { onInput(input.value); changed(); });
    return el('label', { class: 'seg-field' }, `${label}${unit && unit !== '1' ? ` [${unit}]` : ''}`, input,
      el('span', { class: 'field-error', id: `${id}-error`, role: 'alert', 'data-error-for': path }));
  }

  function render(focusId) {
    list.replaceChildren(...programs.map((p, i) => {
      const base = `protocol.programs[${i}]`;
      const pid = `prog-${i}`;
      const tools = el('span', { class: 'row' },
        el('button', { type: 'button', class: 'secondary small', id: `${pid}-up`, 'aria-label': `move program ${i + 1} up`, disabled: i === 0, onclick: () => move(programs, i, -1) && render(`prog-${i - 1}-up`) }, '↑'),
        el('button', { type: 'button', class: 'secondary small', id: `${pid}-down`, 'aria-label': `move program ${i + 1} down`, disabled: i === programs.length - 1, onclick: () => move(programs, i, 1) && render(`prog-${i + 1}-down`) }, '↓'),
        el('button', { type: 'button', class: 'secondary small', id: `${pid}-remove`, 'aria-label': `remove program ${i + 1}`, disabled: programs.length === 1, onclick: () => { programs.splice(i, 1); render('prog-add'); } }, 'remove'));
      const segs = p.segments.map((s, j) => {
        const sid = `${pid}-seg-${j}`;
        const spath = `${base}.segments[${j}]`;
        const kind = el('select', { id: `${sid}-kind`, 'aria-label': `program ${i + 1}, segment ${j + 1}: kind` },
          ...offered.map((k) => el('option', { value: k, selected: k === s.kind }, KIND_WORDS[k])));
        kind.addEventListener('change', () => { s.kind = kind.value; s.values = { ...DEFAULTS[s.kind], ...s.values }; render(`${sid}-kind`); });
        return el('li', { class: 'segment', 'data-path': spath },
          el('div', { class: 'row' }, el('strong', {}, `${j + 1}.`), kind,
            el('button', { type: 'button', class: 'secondary small', id: `${sid}-up`, 'aria-label': `move segment ${j + 1} of program ${i + 1} up`, disabled: j === 0, onclick: () => move(p.segments, j, -1) && render(`${pid}-seg-${j - 1}-up`) }, '↑'),
            el('button', { type: 'button', class: 'secondary small', id: `${sid}-down`, 'aria-label': `move segment ${j + 1} of program ${i + 1} down`, disabled: j === p.segments.length - 1, onclick: () => move(p.segments, j, 1) && render(`${pid}-seg-${j + 1}-down`) }, '↓'),
            el('button', { type: 'button', class: 'secondary small', id: `${sid}-remove`, 'aria-label': `remove segment ${j + 1} of program ${i + 1}`, disabled: p.segments.length === 1, onclick: () => { p.segments.splice(j, 1); render(`${pid}-add-segment`); } }, 'remove')),
          el('div', { class: 'seg-fields' }, ...SEGMENT_FIELDS[s.kind].map(([name, label, unit]) =>
            field(`${spath}.${s.kind}.${name}`, `${sid}-${name}`, label, unit, s.values[name] ?? '', (v) => { s.values[name] = v; }))),
          el('p', { class: 'field-error', id: `${sid}-error`, role: 'alert', 'data-error-for': spath }));
      });
      return el('fieldset', { class: 'program', 'data-path': base, style: `border-left: 4px solid ${OKABE_ITO[i % OKABE_ITO.length]}` },
        el('legend', {}, `Program ${i + 1}`),
        el('div', { class: 'row' }, field(`${base}.label`, `${pid}-label`, 'label', '', p.label, (v) => { p.label = v; }), tools),
        el('ol', { class: 'segments' }, ...segs),
        el('p', { class: 'field-error', id: `${pid}-error`, role: 'alert', 'data-error-for': base }),
        el('button', { type: 'button', class: 'secondary small', id: `${pid}-add-segment`, onclick: () => { p.segments.push({ kind: 'shear', values: { ...DEFAULTS.shear } }); render(`${pid}-seg-${p.segments.length - 1}-kind`); } }, 'Add segment'));
    }));
    changed();
    if (focusId) document.getElementById(focusId)?.focus();
  }

  /// The programs as the job schema has them, and the values that could not be read
  /// ([{field, message}], field paths as the server writes them).
  function read() {
    const local = [];
    const value = programs.map((p, i) => {
      const out = {};
      if (p.label.trim()) out.label = p.label.trim();
      out.segments = p.segments.map((s, j) => {
        const body = {};
        for (const [name] of SEGMENT_FIELDS[s.kind]) {
          const path = `protocol.programs[${i}].segments[${j}].${s.kind}.${name}`;
          const text = (s.values[name] ?? '').trim();
          if (name === 'velocity_gradient') {
            const r = parseGradient(text);
            if (r.error) local.push({ field: path, message: r.error });
            else body[name] = r.value;
          } else if (!NUMBER.test(text)) local.push({ field: path, message: text ? `${JSON.stringify(text)} is not a number` : 'required' });
          else body[name] = Number(text);
        }
        return { [s.kind]: body };
      });
      return out;
    });
    return { value, local };
  }

  /// The planned path of every program whose values read, for the figure.
  function paths() {
    const { value } = read();
    return value.map((p, i) => {
      const segments = p.segments.map((s) => {
        const [kind, body] = Object.entries(s)[0];
        return { kind, ...body };
      }).filter((s) => Object.values(s).every((v) => v !== undefined) && Number.isFinite(s.strain) && s.strain > 0
        && (s.kind === 'flow' || SEGMENT_FIELDS[s.kind].every(([n]) => Number.isFinite(s[n]))));
      const legs = plannedPath(segments, { gap: gap(), preshearStrain: preshearStrain() });
      return { label: p.label || `program ${i + 1}`, colour: OKABE_ITO[i % OKABE_ITO.length], points: legs.flatMap((l, k) => (k ? l.points.slice(1) : l.points)), legs };
    });
  }

  function changed() {
    const ps = paths();
    const force = ps.some((p) => p.legs.some((l) => l.guess));
    const flow = programs.some((p) => p.segments.some((s) => s.kind === 'flow'));
    figure.replaceChildren(pathFigure(ps, {
      stroke: stroke(), gap: gap(), title: 'The plate’s path as planned',
      note: [force ? 'A force segment is drawn along its force direction d: the direction ψ the plate takes is solved by the job (its page draws the path taken).' : '',
        flow ? 'A flow segment has no plate and does not move it.' : '',
        preshearStrain() > 0 ? 'The first leg along +x is the preshear.' : ''].filter(Boolean).join(' '),
    }));
    onChange();
  }

  function clearErrors() {
    for (const e of root.querySelectorAll('[data-error-for]')) e.textContent = '';
    for (const e of root.querySelectorAll('[aria-invalid]')) e.removeAttribute('aria-invalid');
  }

  /// Shows an error next to the field it names, or the nearest enclosing part (a segment, a
  /// program, the list); returns the element to focus, or null when the path is not here.
  function showError(fieldPath, message) {
    if (!String(fieldPath).startsWith('protocol.programs')) return null;
    let p = String(fieldPath);
    for (;;) {
      const box = [...root.querySelectorAll('[data-error-for]')].find((e) => e.dataset.errorFor === p);
      if (box) {
        box.textContent = box.textContent ? `${box.textContent}; ${fieldPath}: ${message}` : `${fieldPath}: ${message}`;
        const input = [...root.querySelectorAll('input[data-path]')].find((e) => e.dataset.path === p);
        input?.setAttribute('aria-invalid', 'true');
        return input || box;
      }
      const cut = p.match(/^(.*)(\.[^.[\]]+|\[\d+\])$/);
      if (!cut) return null;
      p = cut[1];
    }
  }

  function setKinds(k) {
    offered = k;
    for (const p of programs) for (const s of p.segments) if (!offered.includes(s.kind)) s.kind = 'shear';
    render();
  }

  render();
  return { root, read, clearErrors, showError, setKinds, redraw: changed, programs: () => programs };
}
