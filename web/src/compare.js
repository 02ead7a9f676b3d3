// Compare view, like Fig. 2 of the shear-rotation paper: for one φ, source A in the upper
// half of a polar map (θ ∈ [0°, 180°]) against source B in the lower half (θ ∈ [−180°, 0°]),
// on one strain radius and one colour scale, each normalised by its own η12_SS; and
// η12_min/η12_SS and η32(0⁺)/η12_SS against θ for every finished job (several φ, every
// source kind). Sources are any finished jobs with a summary — GW and DEM now, experiments
// (kind "experiment") as soon as they exist, with nothing to change here.
import { getJSON, el, fmt, jobPath, jobName } from './api.js';
import { polarMap, featurePlot } from './charts.js';

const MAX_JOBS = 60;

export function compareView(root) {
  let closed = false;
  const phiSel = el('select', { id: 'cmp-phi' });
  const aSel = el('select', { id: 'cmp-a' });
  const bSel = el('select', { id: 'cmp-b' });
  const qSel = el('select', { id: 'cmp-q' }, el('option', { value: 'eta12' }, 'η12 / η12_SS'), el('option', { value: 'eta32' }, 'η32 / η12_SS'));
  const map = el('div', { id: 'compare-map', class: 'polar' });
  const mapNote = el('p', { class: 'muted', id: 'compare-note' });
  const f12 = el('div', { id: 'features-min', class: 'wide-chart' });
  const f32 = el('div', { id: 'features-eta32', class: 'wide-chart' });
  const info = el('p', { class: 'muted', role: 'status' }, 'Loading finished jobs…');

  root.append(
    el('section', { class: 'card' }, el('h1', {}, 'Compare sources'), info,
      el('div', { class: 'filters' },
        el('label', {}, 'φ ', phiSel),
        el('label', {}, 'Upper half (A) ', aSel),
        el('label', {}, 'Lower half (B) ', bSel),
        el('label', {}, 'Map ', qSel)),
      mapNote, map),
    el('section', { class: 'card' }, el('h2', {}, 'Features against θ, several φ'),
      el('p', { class: 'muted' }, 'One line per job, colour by φ, line style and marker by source.'),
      f12, f32));

  let jobs = [];
  const summaries = new Map();

  function fillSources() {
    const phi = Number(phiSel.value);
    const same = jobs.filter((j) => j.phi === phi);
    const opt = (j) => el('option', { value: j.id }, `${j.kind}: ${jobName(j)}`);
    const prevA = aSel.value;
    const prevB = bSel.value;
    aSel.replaceChildren(...same.map(opt));
    bSel.replaceChildren(...same.map(opt));
    // Default: an experiment on top if there is one, and another kind (or job) below.
    const a = same.find((j) => j.id === prevA) || same.find((j) => j.kind === 'experiment') || same[0];
    const b = same.find((j) => j.id === prevB && j.id !== a?.id) ||
      same.find((j) => a && j.kind !== a.kind) || same.find((j) => j !== a) || a;
    if (a) aSel.value = a.id;
    if (b) bSel.value = b.id;
  }

  async function drawMap() {
    const a = jobs.find((j) => j.id === aSel.value);
    const b = jobs.find((j) => j.id === bSel.value);
    if (!a || !b) {
      map.replaceChildren(el('p', { class: 'muted' }, 'No finished job with this φ.'));
      return;
    }
    const q = qSel.value;
    // One strain axis: the strain range both sources cover.
    const common = Math.min(a.spec?.protocol?.strain ?? Infinity, b.spec?.protocol?.strain ?? Infinity);
    const limit = Number.isFinite(common) ? `&strain_max=${common}` : '';
    try {
      const [ga, gb] = await Promise.all([
        getJSON(`${jobPath(a.id)}/polar?quantity=${q}&half=upper${limit}`),
        getJSON(`${jobPath(b.id)}/polar?quantity=${q}&half=lower${limit}`),
      ]);
      if (closed) return;
      mapNote.textContent = `Upper half: ${a.kind} “${jobName(a)}” (η12_SS = ${fmt(ga.eta12_ss)} η0). Lower half: ${b.kind} “${jobName(b)}” (η12_SS = ${fmt(gb.eta12_ss)} η0). φ = ${a.phi}. Radius: strain γ since the rotation; angle θ; missing angles filled by symmetry (η32 changes sign under θ → −θ).`;
      await polarMap(map, {
        quantity: q,
        size: 440,
        title: `${q === 'eta12' ? 'η12' : 'η32'}(γ, θ) / η12_SS — A above, B below`,
        layers: [{ ...ga, source: `A: ${jobName(a)}` }, { ...gb, source: `B: ${jobName(b)}` }],
      });
    } catch (e) {
      map.replaceChildren(el('p', { class: 'muted' }, `Cannot draw: ${e.message}`));
    }
  }

  async function drawFeatures() {
    const rows = [];
    for (const j of jobs) {
      const s = summaries.get(j.id);
      for (const a of s?.angles || []) {
        rows.push({ job: j.id, source: jobName(j), kind: j.kind, phi: j.phi, theta: a.theta_deg, min: a.eta12_min_ratio, eta32: a.eta32_0_ratio });
      }
    }
    if (!rows.length) {
      f12.replaceChildren(el('p', { class: 'muted' }, 'No summaries yet.'));
      return;
    }
    await featurePlot(f12, rows, 'min', 'η12_min / η12_SS (1)');
    await featurePlot(f32, rows, 'eta32', 'η32(0⁺) / η12_SS (1)');
  }

  phiSel.addEventListener('change', () => { fillSources(); drawMap(); });
  aSel.addEventListener('change', drawMap);
  bSel.addEventListener('change', drawMap);
  qSel.addEventListener('change', drawMap);

  (async () => {
    try {
      const page = await getJSON(`/api/v1/jobs?status=succeeded&limit=${MAX_JOBS}`);
      jobs = page.jobs;
      await Promise.all(jobs.map(async (j) => {
        try {
          summaries.set(j.id, (await getJSON(`${jobPath(j.id)}/summary`)).summary);
        } catch {
          /* no summary: left out of the feature plots */
        }
      }));
    } catch (e) {
      info.textContent = `Cannot list jobs: ${e.message}`;
      return;
    }
    if (closed) return;
    const phis = [...new Set(jobs.map((j) => j.phi))].sort((a, b) => a - b);
    info.textContent = `${jobs.length} finished jobs at ${phis.length} volume fractions.`;
    phiSel.replaceChildren(...phis.map((p) => el('option', { value: String(p) }, String(p))));
    fillSources();
    await drawMap();
    await drawFeatures();
  })();

  return () => { closed = true; };
}
