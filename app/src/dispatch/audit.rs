//! The audit log: an append-only SQLite table (triggers refuse updates and deletes) of every
//! transition of every dispatch flow: who, when, the plan hash, the preview summary, the
//! decision and what the robot answered.

use rusqlite::{params, Connection};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AuditEntry {
    pub id: i64,
    pub at: f64,
    pub flow: String,
    pub actor: String,
    /// proposed, previewed, edited, approved, rejected, dispatched, start-check, done, failed, stopped, refused
    pub event: String,
    pub plan_hash: String,
    pub detail: serde_json::Value,
}

const SCHEMA: &str = "CREATE TABLE IF NOT EXISTS audit (
        id INTEGER PRIMARY KEY,
        at REAL NOT NULL,
        flow TEXT NOT NULL,
        actor TEXT NOT NULL,
        event TEXT NOT NULL,
        plan_hash TEXT NOT NULL,
        detail TEXT NOT NULL
    );
    CREATE TRIGGER IF NOT EXISTS audit_no_update BEFORE UPDATE ON audit BEGIN SELECT RAISE(ABORT, 'the audit log is append-only'); END;
    CREATE TRIGGER IF NOT EXISTS audit_no_delete BEFORE DELETE ON audit BEGIN SELECT RAISE(ABORT, 'the audit log is append-only'); END;";

pub struct AuditLog {
    pub path: PathBuf,
    conn: Connection,
}

fn now() -> f64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0)
}

impl AuditLog {
    pub fn open(path: &Path) -> anyhow::Result<Self> {
        if let Some(d) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(d)?;
        }
        let conn = Connection::open(path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        conn.busy_timeout(std::time::Duration::from_secs(10))?;
        conn.pragma_update(None, "journal_mode", "WAL")?;
        conn.pragma_update(None, "synchronous", "FULL")?;
        conn.execute_batch(SCHEMA)?;
        Ok(Self { path: path.to_path_buf(), conn })
    }

    /// An audit log in memory (tests, dry runs).
    pub fn memory() -> anyhow::Result<Self> {
        let conn = Connection::open_in_memory()?;
        conn.execute_batch(SCHEMA)?;
        Ok(Self { path: PathBuf::from(":memory:"), conn })
    }

    pub fn append(&self, flow: &str, actor: &str, event: &str, plan_hash: &str, detail: serde_json::Value) -> anyhow::Result<()> {
        self.conn
            .execute("INSERT INTO audit (at, flow, actor, event, plan_hash, detail) VALUES (?1, ?2, ?3, ?4, ?5, ?6)", params![now(), flow, actor, event, plan_hash, detail.to_string()])
            .map_err(|e| anyhow::anyhow!("{}: cannot write the audit log: {e}", self.path.display()))?;
        Ok(())
    }

    /// Every entry (of one flow, or all), oldest first.
    pub fn entries(&self, flow: Option<&str>) -> anyhow::Result<Vec<AuditEntry>> {
        let mut st = self.conn.prepare("SELECT id, at, flow, actor, event, plan_hash, detail FROM audit WHERE (?1 IS NULL OR flow = ?1) ORDER BY id")?;
        let rows = st.query_map([flow], |r| {
            let d: String = r.get(6)?;
            Ok(AuditEntry { id: r.get(0)?, at: r.get(1)?, flow: r.get(2)?, actor: r.get(3)?, event: r.get(4)?, plan_hash: r.get(5)?, detail: serde_json::from_str(&d).unwrap_or_default() })
        })?;
        Ok(rows.collect::<Result<Vec<_>, _>>()?)
    }

    /// Raw access for tests that check the log refuses to be rewritten.
    pub fn connection(&self) -> &Connection {
        &self.conn
    }
}

/// One line per entry, for people.
pub fn print_trail(entries: &[AuditEntry]) {
    for e in entries {
        println!("{:>4}  {:.3}  flow {}  {:<10}  {:<12}  plan {}  {}", e.id, e.at, e.flow, e.actor, e.event, &e.plan_hash[..e.plan_hash.len().min(12)], e.detail);
    }
}
