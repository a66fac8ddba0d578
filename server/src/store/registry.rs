//! The SQLite registry (`registry.sqlite`): jobs, artifacts and the workers seen.
//!
//! One connection behind a std mutex; every call is a short synchronous
//! statement, so it is never held across an await.

use prost::Message;
use rusqlite::{params, Connection, OptionalExtension};
use std::path::Path;
use std::sync::Mutex;
use stirl_proto::v1::Progress;

use crate::store::dataset::DatasetMeta;
use crate::store::job_state::JobState;

#[derive(Debug, thiserror::Error)]
pub enum RegistryError {
    #[error("registry: {0}")]
    Sqlite(#[from] rusqlite::Error),
    #[error("registry row for job {0} is corrupt: {1}")]
    Corrupt(String, String),
}

/// A job as stored: the resolved spec (JSON of the wire `JobSpec`) plus its state.
#[derive(Debug, Clone, PartialEq)]
pub struct JobRow {
    pub id: String,
    pub name: String,
    pub state: JobState,
    pub reason: String,
    pub spec_json: String,
    pub created_ms: i64,
    pub updated_ms: i64,
    pub env_steps: u64,
    pub updates: u64,
    pub best_eval: Option<f64>,
    /// The last progress the learner published (kept for finished jobs).
    pub progress: Option<Progress>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct ArtifactRow {
    pub job_id: String,
    pub name: String,
    pub kind: String,
    pub size_bytes: u64,
}

pub struct Registry {
    conn: Mutex<Connection>,
}

const SCHEMA: &str = "
CREATE TABLE IF NOT EXISTS jobs (
    id TEXT PRIMARY KEY,
    name TEXT NOT NULL,
    state TEXT NOT NULL,
    reason TEXT NOT NULL DEFAULT '',
    spec_json TEXT NOT NULL,
    created_ms INTEGER NOT NULL,
    updated_ms INTEGER NOT NULL,
    env_steps INTEGER NOT NULL DEFAULT 0,
    updates INTEGER NOT NULL DEFAULT 0,
    best_eval REAL,
    progress BLOB
);
CREATE TABLE IF NOT EXISTS artifacts (
    job_id TEXT NOT NULL REFERENCES jobs(id),
    name TEXT NOT NULL,
    kind TEXT NOT NULL,
    size_bytes INTEGER NOT NULL,
    created_ms INTEGER NOT NULL,
    PRIMARY KEY (job_id, name)
);
CREATE TABLE IF NOT EXISTS datasets (
    id TEXT PRIMARY KEY,
    env TEXT NOT NULL,
    meta_json TEXT NOT NULL,
    created_ms INTEGER NOT NULL
);
CREATE TABLE IF NOT EXISTS workers (
    worker_id TEXT PRIMARY KEY,
    incarnation TEXT NOT NULL,
    env_count INTEGER NOT NULL,
    first_seen_ms INTEGER NOT NULL,
    last_seen_ms INTEGER NOT NULL
);
";

pub fn now_ms() -> i64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_millis() as i64).unwrap_or(0)
}

impl Registry {
    pub fn open(path: &Path) -> Result<Self, RegistryError> {
        let conn = Connection::open(path)?;
        conn.pragma_update(None, "journal_mode", "WAL")?;
        conn.pragma_update(None, "synchronous", "NORMAL")?;
        conn.pragma_update(None, "foreign_keys", "ON")?;
        conn.execute_batch(SCHEMA)?;
        // Registries from before the `progress` column: add it in place.
        let has_progress: bool = conn.query_row("SELECT COUNT(*) > 0 FROM pragma_table_info('jobs') WHERE name = 'progress'", [], |r| r.get(0))?;
        if !has_progress {
            conn.execute_batch("ALTER TABLE jobs ADD COLUMN progress BLOB")?;
        }
        Ok(Self { conn: Mutex::new(conn) })
    }

    fn conn(&self) -> std::sync::MutexGuard<'_, Connection> {
        self.conn.lock().unwrap_or_else(|p| p.into_inner())
    }

    pub fn insert_job(&self, row: &JobRow) -> Result<(), RegistryError> {
        self.conn().execute(
            "INSERT INTO jobs (id, name, state, reason, spec_json, created_ms, updated_ms) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)",
            params![row.id, row.name, row.state.as_str(), row.reason, row.spec_json, row.created_ms, row.updated_ms],
        )?;
        Ok(())
    }

    pub fn set_state(&self, id: &str, state: JobState, reason: &str) -> Result<(), RegistryError> {
        self.conn().execute("UPDATE jobs SET state = ?2, reason = ?3, updated_ms = ?4 WHERE id = ?1", params![id, state.as_str(), reason, now_ms()])?;
        Ok(())
    }

    pub fn set_progress(&self, id: &str, progress: &Progress, best_eval: Option<f64>) -> Result<(), RegistryError> {
        self.conn().execute(
            "UPDATE jobs SET env_steps = ?2, updates = ?3, best_eval = ?4, updated_ms = ?5, progress = ?6 WHERE id = ?1",
            params![id, progress.env_steps as i64, progress.updates as i64, best_eval, now_ms(), progress.encode_to_vec()],
        )?;
        Ok(())
    }

    pub fn job(&self, id: &str) -> Result<Option<JobRow>, RegistryError> {
        let conn = self.conn();
        let mut stmt = conn.prepare_cached(&format!("{SELECT_JOB} WHERE id = ?1"))?;
        let row = stmt.query_row([id], read_job).optional()?;
        row.map(check_job).transpose()
    }

    pub fn jobs(&self) -> Result<Vec<JobRow>, RegistryError> {
        let conn = self.conn();
        let mut stmt = conn.prepare_cached(&format!("{SELECT_JOB} ORDER BY created_ms, id"))?;
        let rows = stmt.query_map([], read_job)?.collect::<Result<Vec<_>, _>>()?;
        rows.into_iter().map(check_job).collect()
    }

    /// Jobs a previous server process left queued or running.
    pub fn unfinished_jobs(&self) -> Result<Vec<JobRow>, RegistryError> {
        Ok(self.jobs()?.into_iter().filter(|j| !j.state.is_final()).collect())
    }

    pub fn put_artifact(&self, a: &ArtifactRow) -> Result<(), RegistryError> {
        self.conn().execute(
            "INSERT OR REPLACE INTO artifacts (job_id, name, kind, size_bytes, created_ms) VALUES (?1, ?2, ?3, ?4, ?5)",
            params![a.job_id, a.name, a.kind, a.size_bytes as i64, now_ms()],
        )?;
        Ok(())
    }

    pub fn remove_artifact(&self, job_id: &str, name: &str) -> Result<(), RegistryError> {
        self.conn().execute("DELETE FROM artifacts WHERE job_id = ?1 AND name = ?2", params![job_id, name])?;
        Ok(())
    }

    pub fn artifacts(&self, job_id: &str) -> Result<Vec<ArtifactRow>, RegistryError> {
        let conn = self.conn();
        let mut stmt = conn.prepare_cached("SELECT job_id, name, kind, size_bytes FROM artifacts WHERE job_id = ?1 ORDER BY name")?;
        let rows = stmt
            .query_map([job_id], |r| Ok(ArtifactRow { job_id: r.get(0)?, name: r.get(1)?, kind: r.get(2)?, size_bytes: r.get::<_, i64>(3)? as u64 }))?
            .collect::<Result<Vec<_>, _>>()?;
        Ok(rows)
    }

    /// Registers a dataset whose files are already complete on disk.
    pub fn put_dataset(&self, meta: &DatasetMeta) -> Result<(), RegistryError> {
        let json = serde_json::to_string(meta).map_err(|e| RegistryError::Corrupt(meta.id.clone(), e.to_string()))?;
        self.conn().execute("INSERT INTO datasets (id, env, meta_json, created_ms) VALUES (?1, ?2, ?3, ?4)", params![meta.id, meta.env, json, now_ms()])?;
        Ok(())
    }

    pub fn dataset(&self, id: &str) -> Result<Option<DatasetMeta>, RegistryError> {
        let conn = self.conn();
        let json: Option<String> = conn.query_row("SELECT meta_json FROM datasets WHERE id = ?1", [id], |r| r.get(0)).optional()?;
        json.map(|j| serde_json::from_str(&j).map_err(|e| RegistryError::Corrupt(id.to_string(), e.to_string()))).transpose()
    }

    pub fn datasets(&self) -> Result<Vec<DatasetMeta>, RegistryError> {
        let conn = self.conn();
        let mut stmt = conn.prepare_cached("SELECT id, meta_json FROM datasets ORDER BY created_ms, id")?;
        let rows = stmt.query_map([], |r| Ok((r.get::<_, String>(0)?, r.get::<_, String>(1)?)))?.collect::<Result<Vec<_>, _>>()?;
        rows.into_iter().map(|(id, j)| serde_json::from_str(&j).map_err(|e| RegistryError::Corrupt(id, e.to_string()))).collect()
    }

    pub fn worker_seen(&self, worker_id: &str, incarnation: &str, env_count: usize) -> Result<(), RegistryError> {
        let now = now_ms();
        self.conn().execute(
            "INSERT INTO workers (worker_id, incarnation, env_count, first_seen_ms, last_seen_ms) VALUES (?1, ?2, ?3, ?4, ?4)
             ON CONFLICT(worker_id) DO UPDATE SET incarnation = ?2, env_count = ?3, last_seen_ms = ?4",
            params![worker_id, incarnation, env_count as i64, now],
        )?;
        Ok(())
    }
}

const SELECT_JOB: &str = "SELECT id, name, state, reason, spec_json, created_ms, updated_ms, env_steps, updates, best_eval, progress FROM jobs";

type RawJob = (JobRow, String);

fn read_job(r: &rusqlite::Row) -> rusqlite::Result<RawJob> {
    let state: String = r.get(2)?;
    let row = JobRow {
        id: r.get(0)?,
        name: r.get(1)?,
        state: JobState::Queued,
        reason: r.get(3)?,
        spec_json: r.get(4)?,
        created_ms: r.get(5)?,
        updated_ms: r.get(6)?,
        env_steps: r.get::<_, i64>(7)? as u64,
        updates: r.get::<_, i64>(8)? as u64,
        best_eval: r.get(9)?,
        progress: r.get::<_, Option<Vec<u8>>>(10)?.and_then(|b| Progress::decode(b.as_slice()).ok()),
    };
    Ok((row, state))
}

fn check_job((mut row, state): RawJob) -> Result<JobRow, RegistryError> {
    row.state = JobState::parse(&state).ok_or_else(|| RegistryError::Corrupt(row.id.clone(), format!("unknown state `{state}`")))?;
    Ok(row)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn job(id: &str) -> JobRow {
        JobRow {
            id: id.into(),
            name: "n".into(),
            state: JobState::Queued,
            reason: String::new(),
            spec_json: "{}".into(),
            created_ms: 1,
            updated_ms: 1,
            env_steps: 0,
            updates: 0,
            best_eval: None,
            progress: None,
        }
    }

    #[test]
    fn jobs_survive_reopening() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("registry.sqlite");
        {
            let reg = Registry::open(&path).unwrap();
            reg.insert_job(&job("a")).unwrap();
            reg.insert_job(&job("b")).unwrap();
            reg.set_state("a", JobState::Failed, "boom").unwrap();
            reg.set_progress("b", &Progress { env_steps: 10, updates: 5, eval_success_rate: Some(0.5), ..Default::default() }, Some(3.5)).unwrap();
            reg.put_artifact(&ArtifactRow { job_id: "b".into(), name: "spec.toml".into(), kind: "spec".into(), size_bytes: 3 }).unwrap();
        }
        let reg = Registry::open(&path).unwrap();
        let a = reg.job("a").unwrap().unwrap();
        assert_eq!((a.state, a.reason.as_str()), (JobState::Failed, "boom"));
        let b = reg.job("b").unwrap().unwrap();
        assert_eq!((b.env_steps, b.updates, b.best_eval), (10, 5, Some(3.5)));
        assert_eq!(b.progress.and_then(|p| p.eval_success_rate), Some(0.5));
        assert_eq!(reg.unfinished_jobs().unwrap().len(), 1);
        assert_eq!(reg.artifacts("b").unwrap()[0].name, "spec.toml");
        assert!(reg.job("zzz").unwrap().is_none());
    }

    #[test]
    fn a_duplicate_id_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let reg = Registry::open(&dir.path().join("r.sqlite")).unwrap();
        reg.insert_job(&job("a")).unwrap();
        assert!(reg.insert_job(&job("a")).is_err());
        assert_eq!(reg.jobs().unwrap().len(), 1);
    }
}
