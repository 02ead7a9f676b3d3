//! The rows behind `shearlab export` / `import`: a lab's jobs with their points, summaries,
//! runs and uploads, read as column values exactly as stored, and written back all or
//! nothing. The file format is `crate::archive`'s business; this module only moves rows.

use std::collections::BTreeMap;

use sqlx::sqlite::{SqliteArguments, SqliteRow, SqliteTypeInfo};
use sqlx::{Arguments, Row, TypeInfo, ValueRef};

use super::{Result, Store, StoreError};

/// One stored value, with its SQLite storage class.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    Null,
    Integer(i64),
    Real(f64),
    Text(String),
    Blob(Vec<u8>),
}

/// A row as column name → value (sorted by name, so its rendering is stable).
pub type Rows = Vec<BTreeMap<String, Value>>;

/// Everything of one job.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct JobRows {
    pub job: BTreeMap<String, Value>,
    pub points: Rows,
    pub summaries: Rows,
    pub runs: Rows,
    pub uploads: Rows,
}

/// The columns of `jobs` an export carries: everything but the lease (only finished jobs
/// and experiments awaiting data are exported: nobody holds them) and the idempotency key
/// (a client's retry handle, meaningless in another store).
pub const JOB_COLUMNS: [&str; 24] = [
    "id",
    "kind",
    "spec",
    "spec_canonical",
    "spec_hash",
    "phi",
    "label",
    "tags",
    "priority",
    "status",
    "progress",
    "attempts",
    "created_at",
    "started_at",
    "finished_at",
    "wall_s",
    "cpu_s",
    "points",
    "error_reason",
    "error_message",
    "jammed",
    "lab",
    "token_id",
    "idempotency_response",
];

/// The `points` table's columns as an export carries them: the θ series' (`seq` … `raw`),
/// the job id, then a program point's place in its program (migration 0015; NULL for θ jobs).
pub const POINT_COLUMNS: [&str; 30] = [
    "seq",
    "theta_deg",
    "strain",
    "eta12",
    "eta32",
    "eta12_h",
    "eta12_c",
    "eta32_h",
    "eta32_c",
    "xi",
    "a11",
    "a22",
    "a33",
    "a12",
    "a13",
    "a23",
    "eta12_err",
    "eta32_err",
    "raw",
    "job_id",
    "program",
    "segment",
    "segment_strain",
    "direction_deg",
    "s11",
    "s22",
    "s33",
    "s12",
    "s13",
    "s23",
];

/// Where the program columns start in [`POINT_COLUMNS`].
pub const PROGRAM_POINT_COLUMNS_FROM: usize = 20;

const SUMMARY_COLUMNS: [&str; 4] = ["job_id", "summary", "accuracy", "timing"];
const RUN_COLUMNS: [&str; 11] = [
    "job_id",
    "attempt",
    "owner",
    "host",
    "version",
    "git_commit",
    "started_at",
    "ended_at",
    "outcome",
    "wall_s",
    "cpu_s",
];
const UPLOAD_COLUMNS: [&str; 12] = [
    "id",
    "job_id",
    "created_at",
    "file_name",
    "sha256",
    "bytes",
    "content",
    "thetas",
    "seq_first",
    "seq_last",
    "provenance",
    "token_id",
];

fn value(row: &SqliteRow, i: usize) -> Result<Value> {
    let raw = row.try_get_raw(i)?;
    if raw.is_null() {
        return Ok(Value::Null);
    }
    let info: SqliteTypeInfo = raw.type_info().into_owned();
    Ok(match info.name() {
        "INTEGER" => Value::Integer(row.try_get(i)?),
        "REAL" => Value::Real(row.try_get(i)?),
        "TEXT" => Value::Text(row.try_get(i)?),
        "BLOB" => Value::Blob(row.try_get(i)?),
        other => return Err(StoreError::Corrupt(format!("storage class {other}"))),
    })
}

/// A measured point as a row of `points` (parts, ξ and fabric NULL).
fn point_row(job_id: &str, p: &crate::series::Point, raw: String) -> BTreeMap<String, Value> {
    let real = |v: f64| Value::Real(v);
    let opt = |v: Option<f64>| v.map_or(Value::Null, Value::Real);
    let mut m = BTreeMap::new();
    m.insert("seq".into(), Value::Integer(p.seq as i64));
    m.insert("theta_deg".into(), real(p.theta_deg));
    m.insert("strain".into(), real(p.strain));
    m.insert("eta12".into(), real(p.eta12));
    m.insert("eta32".into(), real(p.eta32));
    for c in [
        "eta12_h", "eta12_c", "eta32_h", "eta32_c", "xi", "a11", "a22", "a33", "a12", "a13", "a23",
    ] {
        m.insert(c.into(), Value::Null);
    }
    m.insert("eta12_err".into(), opt(p.eta12_err));
    m.insert("eta32_err".into(), opt(p.eta32_err));
    m.insert("raw".into(), Value::Text(raw));
    m.insert("job_id".into(), Value::Text(job_id.to_string()));
    // A θ upload's point has no place in a program (the columns of migration 0015); a
    // program upload's has its program, segment, segment strain and ψ (no stress).
    for c in &POINT_COLUMNS[PROGRAM_POINT_COLUMNS_FROM..] {
        m.insert((*c).into(), Value::Null);
    }
    if let Some(at) = p.program {
        m.insert("program".into(), Value::Integer(i64::from(at.program)));
        m.insert("segment".into(), Value::Integer(i64::from(at.segment)));
        m.insert("segment_strain".into(), real(at.segment_strain));
        m.insert("direction_deg".into(), opt(at.direction_deg));
    }
    m
}

fn to_map(row: &SqliteRow, columns: &[&str]) -> Result<BTreeMap<String, Value>> {
    columns
        .iter()
        .enumerate()
        .map(|(i, c)| Ok((c.to_string(), value(row, i)?)))
        .collect()
}

impl Store {
    /// The ids of the lab's jobs in creation order, with their status.
    pub async fn lab_jobs(&self, lab: &str) -> Result<Vec<(String, String)>> {
        let rows = sqlx::query("SELECT id, status FROM jobs WHERE lab = ? ORDER BY num")
            .bind(lab)
            .fetch_all(&self.pool)
            .await?;
        rows.iter()
            .map(|r| Ok((r.try_get("id")?, r.try_get("status")?)))
            .collect()
    }

    /// Every row of one job, in one read transaction (a consistent picture while serving).
    pub async fn job_rows(&self, id: &str) -> Result<JobRows> {
        let mut tx = self.pool.begin().await?;
        let select = |table: &str, columns: &[&str], key: &str, order: &str| {
            format!(
                "SELECT {} FROM {table} WHERE {key} = ? ORDER BY {order}",
                columns.join(", ")
            )
        };
        let job = sqlx::query(sqlx::AssertSqlSafe(select(
            "jobs",
            &JOB_COLUMNS,
            "id",
            "id",
        )))
        .bind(id)
        .fetch_optional(&mut *tx)
        .await?
        .ok_or(StoreError::NotFound)?;
        let mut out = JobRows {
            job: to_map(&job, &JOB_COLUMNS)?,
            ..JobRows::default()
        };
        for (table, columns, order, into) in [
            ("points", &POINT_COLUMNS[..], "seq", &mut out.points),
            (
                "summaries",
                &SUMMARY_COLUMNS[..],
                "job_id",
                &mut out.summaries,
            ),
            ("runs", &RUN_COLUMNS[..], "attempt", &mut out.runs),
            (
                "uploads",
                &UPLOAD_COLUMNS[..],
                "seq_first",
                &mut out.uploads,
            ),
        ] {
            let rows = sqlx::query(sqlx::AssertSqlSafe(select(table, columns, "job_id", order)))
                .bind(id)
                .fetch_all(&mut *tx)
                .await?;
            for row in &rows {
                into.push(to_map(row, columns)?);
            }
        }
        // Points in compact blocks leave as the rows the row layout would hold: the folder
        // format is one, whichever layout stores a job.
        let blocks = sqlx::query(
            "SELECT seq_first, data FROM point_blocks WHERE job_id = ?1 \
             AND NOT EXISTS (SELECT 1 FROM upload_staging s WHERE s.job_id = ?1 \
             AND point_blocks.seq_first BETWEEN s.seq_first AND s.seq_last) ORDER BY seq_first",
        )
        .bind(id)
        .fetch_all(&mut *tx)
        .await?;
        if !blocks.is_empty() {
            for b in &blocks {
                let first: i64 = b.try_get("seq_first")?;
                let data: &[u8] = b.try_get("data")?;
                let block = super::blocks::decode(data, first.max(0) as u64)?;
                for (i, p) in block.points.iter().enumerate() {
                    out.points.push(point_row(id, p, block.raw.json(i)));
                }
            }
            let seq = |r: &BTreeMap<String, Value>| match r.get("seq") {
                Some(Value::Integer(s)) => *s,
                _ => i64::MIN,
            };
            out.points.sort_by_key(seq);
        }
        // A file stored in parts (a staged upload, `upload_parts`) leaves whole.
        for u in &mut out.uploads {
            let empty = matches!(u.get("content"), Some(Value::Blob(b)) if b.is_empty());
            if let (true, Some(Value::Text(uid))) = (empty, u.get("id").cloned()) {
                let bytes = self.upload_parts(&mut *tx, &uid).await?;
                if !bytes.is_empty() {
                    u.insert("content".into(), Value::Blob(bytes));
                }
            }
        }
        tx.commit().await?;
        Ok(out)
    }

    /// Insert jobs with all their rows, all or nothing. A job whose id exists already must be
    /// identical (`job_rows` equal), else nothing is written; identical jobs are skipped.
    /// Returns (inserted, skipped). A missing lab is created. The creation order (`num`) is
    /// given anew, in the order of `jobs`.
    pub async fn insert_job_rows(&self, jobs: &[JobRows]) -> Result<(usize, usize)> {
        let mut skipped = Vec::new();
        for (i, j) in jobs.iter().enumerate() {
            let Some(Value::Text(id)) = j.job.get("id") else {
                return Err(StoreError::Invalid("a job without an id".into()));
            };
            match self.job_rows(id).await {
                Ok(existing) => {
                    if existing != *j {
                        return Err(StoreError::Conflict(format!(
                            "job {id} exists in this store with other content; nothing imported"
                        )));
                    }
                    skipped.push(i);
                }
                Err(StoreError::NotFound) => {}
                Err(e) => return Err(e),
            }
        }
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        for (i, j) in jobs.iter().enumerate() {
            if skipped.contains(&i) {
                continue;
            }
            // The lab comes into being with its first job, inside the same transaction.
            let Some(Value::Text(lab)) = j.job.get("lab") else {
                return Err(StoreError::Invalid("a job without a lab".into()));
            };
            crate::auth::check_lab_name(lab).map_err(StoreError::Invalid)?;
            sqlx::query("INSERT OR IGNORE INTO labs (name, created_at) VALUES (?, ?)")
                .bind(lab)
                .bind(super::now_ms())
                .execute(&mut *tx)
                .await?;
            insert(&mut tx, "jobs", &JOB_COLUMNS, &j.job).await?;
            // Measured points (an upload's) go back into compact blocks, the rest as rows.
            let (blocks, points) = measured_blocks(&j.points)?;
            let job_id = j.job.get("id").and_then(text).unwrap_or_default();
            for b in &blocks {
                sqlx::query(
                    "INSERT INTO point_blocks (job_id, seq_first, seq_last, theta_deg, \
                     strain_min, strain_max, n, data) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                )
                .bind(&job_id)
                .bind(b.seq_first)
                .bind(b.seq_last)
                .bind(b.theta_deg)
                .bind(b.strain_min)
                .bind(b.strain_max)
                .bind(b.n)
                .bind(b.data.as_slice())
                .execute(&mut *tx)
                .await?;
            }
            for (table, columns, rows) in [
                ("points", &POINT_COLUMNS[..], &points),
                ("summaries", &SUMMARY_COLUMNS[..], &j.summaries),
                ("runs", &RUN_COLUMNS[..], &j.runs),
                ("uploads", &UPLOAD_COLUMNS[..], &j.uploads),
            ] {
                for row in rows {
                    insert(&mut tx, table, columns, row).await?;
                }
            }
        }
        tx.commit().await?;
        Ok((jobs.len() - skipped.len(), skipped.len()))
    }
}

fn text(v: &Value) -> Option<String> {
    match v {
        Value::Text(t) => Some(t.clone()),
        _ => None,
    }
}

/// A block of measured points, encoded, ready to insert.
struct BlockRow {
    seq_first: i64,
    seq_last: i64,
    theta_deg: f64,
    strain_min: f64,
    strain_max: f64,
    n: i64,
    data: Vec<u8>,
}

/// A measured point of a row of `points` (raw channels as a JSON text, no parts, ξ or
/// fabric), with its raw channels: (point, line, [(name, value)]).
type MeasuredRow = (crate::series::Point, u64, Vec<(String, f64)>);

fn measured_row(row: &BTreeMap<String, Value>) -> Option<MeasuredRow> {
    let real = |c: &str| match row.get(c) {
        Some(Value::Real(x)) => Some(*x),
        _ => None,
    };
    let opt = |c: &str| match row.get(c) {
        Some(Value::Real(x)) => Some(Some(*x)),
        None | Some(Value::Null) => Some(None),
        _ => None,
    };
    // A program's measured point (its place in the `program` columns) stays a row: the
    // blocks rebuilt here are version 1, keyed by θ.
    let none = [
        "eta12_h", "eta12_c", "eta32_h", "eta32_c", "xi", "a11", "a22", "a33", "a12", "a13", "a23",
        "program",
    ];
    if none
        .iter()
        .any(|c| !matches!(row.get(*c), None | Some(Value::Null)))
    {
        return None;
    }
    let Some(Value::Integer(seq)) = row.get("seq") else {
        return None;
    };
    let Some(Value::Text(raw)) = row.get("raw") else {
        return None;
    };
    let serde_json::Value::Object(map) = serde_json::from_str(raw).ok()? else {
        return None;
    };
    let mut line = None;
    let mut columns = Vec::with_capacity(map.len());
    for (k, v) in map {
        if k == "line" {
            line = Some(v.as_u64()?);
            continue;
        }
        match v {
            serde_json::Value::Null => columns.push((k, f64::NAN)),
            serde_json::Value::Number(n) => columns.push((k, n.as_f64()?)),
            _ => return None,
        }
    }
    let point = crate::series::Point {
        theta_deg: real("theta_deg")?,
        seq: u64::try_from(*seq).ok()?,
        strain: real("strain")?,
        eta12: real("eta12")?,
        eta32: real("eta32")?,
        eta12_h: f64::NAN,
        eta12_c: f64::NAN,
        eta32_h: f64::NAN,
        eta32_c: f64::NAN,
        xi: f64::NAN,
        eta12_err: opt("eta12_err")?,
        eta32_err: opt("eta32_err")?,
        fabric: [f64::NAN; 6],
        only_totals: true,
        program: None,
    };
    Some((point, line?, columns))
}

/// The measured points among `rows` (sorted by seq) in blocks of consecutive sequence
/// numbers of one angle with the same raw channels, as an upload stores them (bit for bit:
/// the folder's numbers are the shortest round-trip texts); the other rows as they are.
fn measured_blocks(rows: &Rows) -> Result<(Vec<BlockRow>, Rows)> {
    use super::blocks::{self, BLOCK_POINTS, RawColumns};
    let mut out = Vec::new();
    let mut rest = Vec::new();
    let mut run: Vec<MeasuredRow> = Vec::new();
    let flush = |run: &mut Vec<MeasuredRow>, out: &mut Vec<BlockRow>| -> Result<()> {
        if run.is_empty() {
            return Ok(());
        }
        let points: Vec<crate::series::Point> = run.iter().map(|r| r.0).collect();
        let raw = RawColumns {
            lines: run.iter().map(|r| r.1).collect(),
            columns: run[0]
                .2
                .iter()
                .enumerate()
                .map(|(k, (name, _))| (name.clone(), run.iter().map(|r| r.2[k].1).collect()))
                .collect(),
        };
        blocks::check(&points, &raw).map_err(StoreError::Invalid)?;
        let strains = points.iter().map(|p| p.strain);
        out.push(BlockRow {
            seq_first: points[0].seq as i64,
            seq_last: points[points.len() - 1].seq as i64,
            theta_deg: points[0].theta_deg,
            strain_min: strains.clone().fold(f64::INFINITY, f64::min),
            strain_max: strains.fold(f64::NEG_INFINITY, f64::max),
            n: points.len() as i64,
            data: blocks::encode(&points, &raw),
        });
        run.clear();
        Ok(())
    };
    for row in rows {
        let Some(m) = measured_row(row) else {
            flush(&mut run, &mut out)?;
            rest.push(row.clone());
            continue;
        };
        let fits = run.last().is_some_and(|last| {
            let (p, q) = (&last.0, &m.0);
            run.len() < BLOCK_POINTS
                && q.seq == p.seq + 1
                && q.theta_deg.to_bits() == p.theta_deg.to_bits()
                && q.eta12_err.is_some() == p.eta12_err.is_some()
                && q.eta32_err.is_some() == p.eta32_err.is_some()
                && last.2.iter().map(|c| &c.0).eq(m.2.iter().map(|c| &c.0))
        });
        if !fits {
            flush(&mut run, &mut out)?;
        }
        run.push(m);
    }
    flush(&mut run, &mut out)?;
    Ok((out, rest))
}

/// Insert one row; its column names must be among `allowed` (they come from files).
async fn insert(
    tx: &mut sqlx::Transaction<'_, sqlx::Sqlite>,
    table: &str,
    allowed: &[&str],
    row: &BTreeMap<String, Value>,
) -> Result<()> {
    let columns: Vec<&str> = row.keys().map(String::as_str).collect();
    if let Some(bad) = columns.iter().find(|c| !allowed.contains(c)) {
        return Err(StoreError::Invalid(format!(
            "{table} has no column {bad:?}"
        )));
    }
    let sql = format!(
        "INSERT INTO {table} ({}) VALUES ({})",
        columns.join(", "),
        vec!["?"; columns.len()].join(", ")
    );
    let mut args = SqliteArguments::default();
    for v in row.values() {
        let added = match v {
            Value::Null => args.add(None::<i64>),
            Value::Integer(x) => args.add(*x),
            Value::Real(x) => args.add(*x),
            Value::Text(x) => args.add(x.clone()),
            Value::Blob(x) => args.add(x.clone()),
        };
        added.map_err(|e| StoreError::Invalid(format!("{table}: {e}")))?;
    }
    sqlx::query_with(sqlx::AssertSqlSafe(sql), args)
        .execute(&mut **tx)
        .await
        .map_err(|e| match e {
            sqlx::Error::Database(d) if d.is_unique_violation() => {
                StoreError::Conflict(format!("{table}: a row exists already ({d})"))
            }
            other => other.into(),
        })?;
    Ok(())
}
