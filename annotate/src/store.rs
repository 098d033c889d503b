//! The corpus store: `ROOT/corpus.sqlite` (WAL mode) beside the images. Every edit is one
//! transaction that also appends to the event log, so a crash or a kill never loses a saved
//! label and never leaves half an edit; two processes can edit at once (SQLite's locking,
//! with a busy timeout).

use crate::label::{Label, ReviewState};
use rusqlite::{params, Connection, OptionalExtension};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

#[derive(Debug, thiserror::Error)]
pub enum CorpusError {
    #[error("{path}: {source}")]
    Sqlite { path: String, source: rusqlite::Error },
    #[error("{0}")]
    Io(#[from] std::io::Error),
    #[error("{0}")]
    Invalid(String),
}

pub type Result<T> = std::result::Result<T, CorpusError>;

/// The database file inside a corpus root.
pub const DB_FILE: &str = "corpus.sqlite";

/// Schema migrations, applied in order; `PRAGMA user_version` holds how many have run.
const MIGRATIONS: [&str; 2] = [
    // v1: images, annotations, the event log.
    "CREATE TABLE images (
        id INTEGER PRIMARY KEY,
        hash TEXT NOT NULL UNIQUE,
        path TEXT NOT NULL,
        width INTEGER NOT NULL,
        height INTEGER NOT NULL,
        bytes INTEGER NOT NULL,
        source TEXT NOT NULL CHECK (source IN ('rendered', 'imported')),
        scene TEXT,
        added_at REAL NOT NULL,
        state TEXT NOT NULL DEFAULT 'todo',
        reject_reason TEXT,
        reviewer TEXT
    );
    CREATE TABLE annotations (
        id INTEGER PRIMARY KEY,
        image_id INTEGER NOT NULL REFERENCES images(id),
        annotator TEXT NOT NULL,
        label TEXT NOT NULL,
        prefilled INTEGER NOT NULL DEFAULT 0,
        updated_at REAL NOT NULL,
        UNIQUE (image_id, annotator)
    );
    CREATE TABLE events (
        id INTEGER PRIMARY KEY,
        at REAL NOT NULL,
        image_id INTEGER,
        actor TEXT NOT NULL,
        kind TEXT NOT NULL,
        payload TEXT NOT NULL
    );",
    // v2: what the filters and the grid ask for often.
    "CREATE INDEX images_state ON images(state);
     CREATE INDEX images_source ON images(source);
     CREATE INDEX annotations_image ON annotations(image_id);
     CREATE INDEX events_image ON events(image_id);",
];

pub const SCHEMA_VERSION: i64 = MIGRATIONS.len() as i64;

/// The annotator name of rendered images' oracle labels (pre-filled drafts, never human).
pub const ORACLE: &str = "oracle";

/// One image as the grid and the exports see it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImageRow {
    pub id: i64,
    pub hash: String,
    /// Relative to the corpus root.
    pub path: String,
    pub width: u32,
    pub height: u32,
    pub bytes: u64,
    pub source: String,
    pub scene: Option<String>,
    pub state: ReviewState,
    pub reject_reason: Option<String>,
    pub reviewer: Option<String>,
}

/// A label with who wrote it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AnnotationRow {
    pub image_id: i64,
    pub annotator: String,
    pub label: Label,
    pub prefilled: bool,
    pub updated_at: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EventRow {
    pub id: i64,
    pub at: f64,
    pub image_id: Option<i64>,
    pub actor: String,
    pub kind: String,
    pub payload: serde_json::Value,
}

/// Which images to list.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ImageFilter {
    pub state: Option<ReviewState>,
    pub source: Option<String>,
    /// A substring of the scene metadata (e.g. a scene name).
    pub scene: Option<String>,
    /// A substring of any label's sentence or tuple fields.
    pub label: Option<String>,
}

/// A new image to add.
#[derive(Debug, Clone)]
pub struct NewImage {
    pub hash: String,
    pub path: String,
    pub width: u32,
    pub height: u32,
    pub bytes: u64,
    pub source: &'static str,
    pub scene: Option<serde_json::Value>,
}

pub struct Corpus {
    pub root: PathBuf,
    conn: Connection,
}

fn now() -> f64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0)
}

impl Corpus {
    /// Opens (or creates) the corpus at `root`, migrating its schema to the current version.
    pub fn open(root: &Path) -> Result<Self> {
        std::fs::create_dir_all(root)?;
        let db = root.join(DB_FILE);
        let err = |source| CorpusError::Sqlite { path: db.display().to_string(), source };
        let conn = Connection::open(&db).map_err(err)?;
        conn.busy_timeout(std::time::Duration::from_secs(10)).map_err(err)?;
        conn.pragma_update(None, "journal_mode", "WAL").map_err(err)?;
        // FULL: a committed edit survives a power cut too, not just a killed process.
        conn.pragma_update(None, "synchronous", "FULL").map_err(err)?;
        conn.pragma_update(None, "foreign_keys", "ON").map_err(err)?;
        let mut c = Self { root: root.to_path_buf(), conn };
        c.migrate()?;
        Ok(c)
    }

    fn err(&self, source: rusqlite::Error) -> CorpusError {
        CorpusError::Sqlite { path: self.root.join(DB_FILE).display().to_string(), source }
    }

    fn migrate(&mut self) -> Result<()> {
        let v: i64 = self.conn.query_row("PRAGMA user_version", [], |r| r.get(0)).map_err(|e| self.err(e))?;
        if v > SCHEMA_VERSION {
            return Err(CorpusError::Invalid(format!(
                "{}: schema version {v} is newer than this studio's ({SCHEMA_VERSION}); update the studio",
                self.root.join(DB_FILE).display()
            )));
        }
        for (i, sql) in MIGRATIONS.iter().enumerate().skip(v as usize) {
            let tx = self.conn.transaction().map_err(|e| CorpusError::Sqlite { path: DB_FILE.into(), source: e })?;
            tx.execute_batch(sql).map_err(|e| CorpusError::Sqlite { path: DB_FILE.into(), source: e })?;
            tx.pragma_update(None, "user_version", (i + 1) as i64).map_err(|e| CorpusError::Sqlite { path: DB_FILE.into(), source: e })?;
            tx.commit().map_err(|e| CorpusError::Sqlite { path: DB_FILE.into(), source: e })?;
        }
        Ok(())
    }

    pub fn schema_version(&self) -> Result<i64> {
        self.conn.query_row("PRAGMA user_version", [], |r| r.get(0)).map_err(|e| self.err(e))
    }

    /// Runs `f` in one immediate transaction (the write lock is taken up front, so two
    /// writers queue instead of failing half-way).
    fn write<T>(&mut self, f: impl FnOnce(&rusqlite::Transaction) -> rusqlite::Result<T>) -> Result<T> {
        let path = self.root.join(DB_FILE).display().to_string();
        let tx = self.conn.transaction_with_behavior(rusqlite::TransactionBehavior::Immediate).map_err(|e| CorpusError::Sqlite { path: path.clone(), source: e })?;
        let v = f(&tx).map_err(|e| CorpusError::Sqlite { path: path.clone(), source: e })?;
        tx.commit().map_err(|e| CorpusError::Sqlite { path, source: e })?;
        Ok(v)
    }

    fn log(tx: &rusqlite::Transaction, image: Option<i64>, actor: &str, kind: &str, payload: serde_json::Value) -> rusqlite::Result<()> {
        tx.execute("INSERT INTO events (at, image_id, actor, kind, payload) VALUES (?1, ?2, ?3, ?4, ?5)", params![now(), image, actor, kind, payload.to_string()])?;
        Ok(())
    }

    /// Adds an image unless one with the same content hash is there; returns its id and
    /// whether it was new.
    pub fn add_image(&mut self, img: &NewImage, actor: &str) -> Result<(i64, bool)> {
        self.write(|tx| {
            if let Some(id) = tx.query_row("SELECT id FROM images WHERE hash = ?1", [&img.hash], |r| r.get(0)).optional()? {
                return Ok((id, false));
            }
            tx.execute(
                "INSERT INTO images (hash, path, width, height, bytes, source, scene, added_at) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8)",
                params![img.hash, img.path, img.width, img.height, img.bytes as i64, img.source, img.scene.as_ref().map(|s| s.to_string()), now()],
            )?;
            let id = tx.last_insert_rowid();
            Self::log(tx, Some(id), actor, "import", serde_json::json!({"path": img.path, "hash": img.hash, "source": img.source}))?;
            Ok((id, true))
        })
    }

    fn row(r: &rusqlite::Row) -> rusqlite::Result<ImageRow> {
        let state: String = r.get(9)?;
        Ok(ImageRow {
            id: r.get(0)?,
            hash: r.get(1)?,
            path: r.get(2)?,
            width: r.get(3)?,
            height: r.get(4)?,
            bytes: r.get::<_, i64>(5)? as u64,
            source: r.get(6)?,
            scene: r.get(7)?,
            state: ReviewState::parse(&state).unwrap_or(ReviewState::Todo),
            reject_reason: r.get(10)?,
            reviewer: r.get(11)?,
        })
    }

    const COLUMNS: &'static str = "id, hash, path, width, height, bytes, source, scene, added_at, state, reject_reason, reviewer";

    pub fn image(&self, id: i64) -> Result<Option<ImageRow>> {
        self.conn.query_row(&format!("SELECT {} FROM images WHERE id = ?1", Self::COLUMNS), [id], Self::row).optional().map_err(|e| self.err(e))
    }

    /// Images matching `f`, in the order they were added.
    pub fn images(&self, f: &ImageFilter) -> Result<Vec<ImageRow>> {
        let mut sql = format!("SELECT {} FROM images i WHERE 1=1", Self::COLUMNS);
        let mut args: Vec<String> = vec![];
        if let Some(s) = f.state {
            args.push(s.as_str().into());
            sql += &format!(" AND state = ?{}", args.len());
        }
        if let Some(s) = &f.source {
            args.push(s.clone());
            sql += &format!(" AND source = ?{}", args.len());
        }
        if let Some(s) = &f.scene {
            args.push(format!("%{s}%"));
            sql += &format!(" AND scene LIKE ?{}", args.len());
        }
        if let Some(s) = &f.label {
            args.push(format!("%{s}%"));
            sql += &format!(" AND EXISTS (SELECT 1 FROM annotations a WHERE a.image_id = i.id AND a.label LIKE ?{})", args.len());
        }
        sql += " ORDER BY id";
        let mut st = self.conn.prepare(&sql).map_err(|e| self.err(e))?;
        let rows = st.query_map(rusqlite::params_from_iter(args.iter()), Self::row).map_err(|e| self.err(e))?;
        rows.collect::<rusqlite::Result<Vec<_>>>().map_err(|e| self.err(e))
    }

    /// Saves `annotator`'s label of an image (an edit makes the image a draft again, except
    /// an accepted one, which must be reopened first). One transaction with its event.
    pub fn save_label(&mut self, image: i64, annotator: &str, label: &Label, prefilled: bool) -> Result<()> {
        if annotator.trim().is_empty() {
            return Err(CorpusError::Invalid("an annotator name is required".into()));
        }
        let state = self.image(image)?.ok_or_else(|| CorpusError::Invalid(format!("no image {image}")))?.state;
        if state == ReviewState::Accepted {
            return Err(CorpusError::Invalid(format!("image {image} is accepted; reopen it before editing its label")));
        }
        let json = serde_json::to_string(label).expect("a label serializes");
        self.write(|tx| {
            let prev: Option<String> = tx.query_row("SELECT label FROM annotations WHERE image_id = ?1 AND annotator = ?2", params![image, annotator], |r| r.get(0)).optional()?;
            tx.execute(
                "INSERT INTO annotations (image_id, annotator, label, prefilled, updated_at) VALUES (?1, ?2, ?3, ?4, ?5)
                 ON CONFLICT (image_id, annotator) DO UPDATE SET label = excluded.label, prefilled = excluded.prefilled, updated_at = excluded.updated_at",
                params![image, annotator, json, prefilled as i64, now()],
            )?;
            tx.execute("UPDATE images SET state = 'draft', reject_reason = NULL WHERE id = ?1 AND state IN ('todo', 'draft', 'submitted', 'rejected')", [image])?;
            let prev: Option<serde_json::Value> = prev.and_then(|p| serde_json::from_str(&p).ok());
            Self::log(tx, Some(image), annotator, "label", serde_json::json!({"label": label, "previous": prev, "prefilled": prefilled}))?;
            Ok(())
        })
    }

    /// Moves an image to `to` (submit, accept, reject with a reason, reopen); refuses moves
    /// the review workflow does not allow and reviews by the label's own author.
    pub fn set_state(&mut self, image: i64, to: ReviewState, actor: &str, reason: Option<&str>) -> Result<()> {
        let row = self.image(image)?.ok_or_else(|| CorpusError::Invalid(format!("no image {image}")))?;
        if !row.state.can_move_to(to) {
            return Err(CorpusError::Invalid(format!("image {image} is {}; it cannot become {to}", row.state)));
        }
        if to == ReviewState::Submitted && row.state == ReviewState::Draft {
            let label = self.human_label(image)?.ok_or_else(|| CorpusError::Invalid(format!("image {image} has no human label to submit (a pre-filled draft must be confirmed by a person)")))?;
            let problems = label.label.problems();
            if !problems.is_empty() {
                return Err(CorpusError::Invalid(format!("image {image} cannot be submitted: {}", problems.join("; "))));
            }
        }
        if matches!(to, ReviewState::Accepted | ReviewState::Rejected) {
            let authors = self.annotations(image)?.into_iter().filter(|a| !a.prefilled).map(|a| a.annotator).collect::<Vec<_>>();
            if authors.iter().any(|a| a == actor) {
                return Err(CorpusError::Invalid(format!("{actor} labelled image {image}; another person must review it")));
            }
        }
        if to == ReviewState::Rejected && reason.map(|r| r.trim().is_empty()).unwrap_or(true) {
            return Err(CorpusError::Invalid("a rejection needs a reason".into()));
        }
        let from = row.state;
        self.write(|tx| {
            let reviewer = matches!(to, ReviewState::Accepted | ReviewState::Rejected).then_some(actor);
            tx.execute("UPDATE images SET state = ?1, reject_reason = ?2, reviewer = COALESCE(?3, reviewer) WHERE id = ?4", params![to.as_str(), reason, reviewer, image])?;
            Self::log(tx, Some(image), actor, "state", serde_json::json!({"from": from, "to": to, "reason": reason}))?;
            Ok(())
        })
    }

    /// Annotations selected by `filter` (a WHERE clause over `params`), oldest edit first.
    fn query_annotations(&self, filter: &str, order: &str, params: impl rusqlite::Params) -> Result<Vec<AnnotationRow>> {
        let sql = format!("SELECT image_id, annotator, label, prefilled, updated_at FROM annotations {filter} ORDER BY {order}");
        let mut st = self.conn.prepare(&sql).map_err(|e| self.err(e))?;
        let rows = st
            .query_map(params, |r| {
                let label: String = r.get(2)?;
                Ok(AnnotationRow {
                    image_id: r.get(0)?,
                    annotator: r.get(1)?,
                    label: serde_json::from_str(&label).unwrap_or_default(),
                    prefilled: r.get::<_, i64>(3)? != 0,
                    updated_at: r.get(4)?,
                })
            })
            .map_err(|e| self.err(e))?;
        rows.collect::<rusqlite::Result<Vec<_>>>().map_err(|e| self.err(e))
    }

    pub fn annotations(&self, image: i64) -> Result<Vec<AnnotationRow>> {
        self.query_annotations("WHERE image_id = ?1", "updated_at", [image])
    }

    /// Every annotation of the corpus (exports, agreement).
    pub fn all_annotations(&self) -> Result<Vec<AnnotationRow>> {
        self.query_annotations("", "image_id, updated_at", [])
    }

    /// The most recent label written by a person (not the oracle's pre-fill).
    pub fn human_label(&self, image: i64) -> Result<Option<AnnotationRow>> {
        Ok(self.annotations(image)?.into_iter().filter(|a| !a.prefilled).last())
    }

    /// The label to show: the latest human one, else the pre-filled draft.
    pub fn current_label(&self, image: i64) -> Result<Option<AnnotationRow>> {
        let all = self.annotations(image)?;
        Ok(all.iter().filter(|a| !a.prefilled).last().cloned().or_else(|| all.last().cloned()))
    }

    pub fn events(&self, image: Option<i64>) -> Result<Vec<EventRow>> {
        let mut st = self
            .conn
            .prepare("SELECT id, at, image_id, actor, kind, payload FROM events WHERE (?1 IS NULL OR image_id = ?1) ORDER BY id")
            .map_err(|e| self.err(e))?;
        let rows = st
            .query_map([image], |r| {
                let p: String = r.get(5)?;
                Ok(EventRow { id: r.get(0)?, at: r.get(1)?, image_id: r.get(2)?, actor: r.get(3)?, kind: r.get(4)?, payload: serde_json::from_str(&p).unwrap_or_default() })
            })
            .map_err(|e| self.err(e))?;
        rows.collect::<rusqlite::Result<Vec<_>>>().map_err(|e| self.err(e))
    }

    /// Images per review state.
    pub fn counts(&self) -> Result<Vec<(ReviewState, usize)>> {
        let mut out = vec![];
        for s in ReviewState::ALL {
            let n: i64 = self.conn.query_row("SELECT COUNT(*) FROM images WHERE state = ?1", [s.as_str()], |r| r.get(0)).map_err(|e| self.err(e))?;
            out.push((s, n as usize));
        }
        Ok(out)
    }

    /// SQLite's own consistency check ("ok" when the file is sound).
    pub fn integrity_check(&self) -> Result<String> {
        self.conn.query_row("PRAGMA integrity_check", [], |r| r.get(0)).map_err(|e| self.err(e))
    }

    /// The absolute path of an image.
    pub fn image_path(&self, row: &ImageRow) -> PathBuf {
        self.root.join(&row.path)
    }
}

/// The split of an image: a seeded hash of its content hash, so it never changes when the
/// corpus grows or is re-exported. 80 / 10 / 10.
pub fn split_of(content_hash: &str, seed: u64) -> &'static str {
    use sha2::Digest;
    let mut h = sha2::Sha256::new();
    h.update(seed.to_le_bytes());
    h.update(content_hash.as_bytes());
    let d = h.finalize();
    let v = u64::from_le_bytes(d[..8].try_into().unwrap()) % 100;
    match v {
        0..=79 => "train",
        80..=89 => "validation",
        _ => "test",
    }
}
