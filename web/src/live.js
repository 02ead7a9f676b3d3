// A job's points over the WebSocket (GET /api/v1/jobs/{id}/stream?after_seq=N), resumable
// without gaps or duplicates by sequence number:
// - every received `points` message is also written to IndexedDB (one record per message),
//   so a reload starts from the cached contiguous prefix and asks for `after_seq` = its last
//   seq instead of replaying everything;
// - a dropped socket reconnects (with back-off) from the last seq held;
// - `lagged` messages need nothing from the client (the server continues from the store);
// - a point whose seq is not the next one is counted (duplicates are dropped, a gap forces a
//   reconnect from the last contiguous seq), and the counts are shown, so a broken stream is
//   visible rather than silently drawn.
// Points are kept compactly: per point [seq, θ, strain, η12, η32, η12_err, η32_err, program,
// segment, segment_strain, direction_deg] (the errors null where the source has none, the
// program's place null for a θ job's point; cached as NaN, records of WIDTH numbers per point).

const DB = 'shearlab-live';
const STORE = 'chunks';
/// Numbers per cached point (records written before the errors were kept have 5 and no
/// `width`, before the program's place 7).
const WIDTH = 11;
const orNull = (v) => (v === undefined || v === null || Number.isNaN(v) ? null : v);

function openDb() {
  return new Promise((resolve) => {
    if (!('indexedDB' in window)) return resolve(null);
    const req = indexedDB.open(DB, 1);
    req.onupgradeneeded = () => req.result.createObjectStore(STORE, { keyPath: ['job', 'first'] });
    req.onsuccess = () => resolve(req.result);
    req.onerror = () => resolve(null);
  });
}

function range(job) {
  return IDBKeyRange.bound([job, -Infinity], [job, Infinity]);
}

async function readCache(db, job) {
  if (!db) return [];
  return new Promise((resolve) => {
    const req = db.transaction(STORE).objectStore(STORE).getAll(range(job));
    req.onsuccess = () => resolve(req.result || []);
    req.onerror = () => resolve([]);
  });
}

export async function forgetCache(job) {
  const db = await openDb();
  if (!db) return;
  db.transaction(STORE, 'readwrite').objectStore(STORE).delete(range(job));
}

export class LiveSeries {
  /// onPoints(newPoints) after each batch; onStatus(job) at the end; onState(text) for the UI.
  constructor(jobId, { onPoints, onStatus, onState }) {
    this.job = jobId;
    this.points = [];
    this.last = -1;
    this.duplicates = 0;
    this.gaps = 0;
    this.resumedFrom = null;
    this.connections = 0;
    this.fromCache = 0;
    this.closed = false;
    this.onPoints = onPoints;
    this.onStatus = onStatus;
    this.onState = onState || (() => {});
    this.retry = 500;
  }

  async start() {
    this.db = await openDb();
    const chunks = (await readCache(this.db, this.job)).sort((a, b) => a.first - b.first);
    for (const c of chunks) {
      if (c.first !== this.last + 1) break; // keep the contiguous prefix only
      const d = c.data;
      const w = c.width || 5;
      for (let k = 0; k < d.length; k += w) {
        const p = [d[k], d[k + 1], d[k + 2], d[k + 3], d[k + 4]];
        for (let i = 5; i < WIDTH; i++) p.push(i < w ? orNull(d[k + i]) : null);
        this.points.push(p);
      }
      this.last = c.last;
    }
    this.fromCache = this.points.length;
    if (this.points.length) this.onPoints(this.points);
    this.connect();
  }

  connect() {
    if (this.closed) return;
    const proto = location.protocol === 'https:' ? 'wss' : 'ws';
    const url = `${proto}://${location.host}/api/v1/jobs/${encodeURIComponent(this.job)}/stream?after_seq=${this.last}`;
    this.resumedFrom = this.last;
    this.connections += 1;
    const ws = new WebSocket(url);
    this.ws = ws;
    this.onState(this.last >= 0 ? `resuming after seq ${this.last}` : 'connecting');
    ws.onopen = () => {
      this.retry = 500;
      this.onState('live');
    };
    ws.onmessage = (e) => {
      if (ws !== this.ws) return; // a socket being replaced
      let msg;
      try {
        msg = JSON.parse(e.data);
      } catch {
        return;
      }
      if (msg.type === 'points') this.take(msg.points);
      else if (msg.type === 'status') {
        this.finished = true;
        this.onStatus(msg.job);
      } else if (msg.type === 'lagged') this.onState(`caught up from the store after seq ${msg.resume_after_seq}`);
    };
    ws.onclose = () => {
      if (this.closed || this.finished) {
        this.onState(this.finished ? 'complete' : 'closed');
        return;
      }
      this.onState('disconnected, reconnecting…');
      setTimeout(() => this.connect(), this.retry);
      this.retry = Math.min(this.retry * 2, 8000);
    };
  }

  take(points) {
    const fresh = [];
    for (const p of points) {
      if (p.seq <= this.last) {
        this.duplicates += 1;
        continue;
      }
      if (p.seq !== this.last + 1) {
        // Never draw across a hole: resync from the last contiguous point.
        this.gaps += 1;
        this.ws?.close();
        break;
      }
      this.last = p.seq;
      const at = p.program;
      fresh.push([p.seq, p.theta_deg, p.strain, p.eta12, p.eta32, orNull(p.eta12_err), orNull(p.eta32_err),
        orNull(at?.program), orNull(at?.segment), orNull(at?.segment_strain), orNull(at?.direction_deg)]);
    }
    if (!fresh.length) return;
    for (const p of fresh) this.points.push(p);
    this.save(fresh);
    this.onPoints(fresh);
  }

  save(fresh) {
    if (!this.db) return;
    const data = new Float64Array(fresh.length * WIDTH);
    fresh.forEach((p, k) => data.set(p.map((v) => (v === null ? NaN : v)), WIDTH * k));
    try {
      this.db.transaction(STORE, 'readwrite').objectStore(STORE)
        .put({ job: this.job, first: fresh[0][0], last: fresh.at(-1)[0], width: WIDTH, data });
    } catch {
      /* a full or closed database only costs the resume-from-cache */
    }
  }

  close() {
    this.closed = true;
    this.ws?.close();
  }
}
