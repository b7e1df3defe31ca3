//! Durable coordinator state in SQLite: sessions (each one an assignment: operator, worker,
//! task, limits, how it ended) and every reported episode with its verdict. Plan progress and
//! operators' session history are derived from these two tables (`plan_progress` is a view), so
//! they cannot disagree with them.
//!
//! Every change is one transaction, committed before the coordinator answers the message that
//! caused it (WAL journal, `synchronous = FULL`): after `kill -9` and a restart the counts are
//! exactly those acknowledged.

use std::path::Path;

use rusqlite::{Connection, OptionalExtension, params};

use crate::CoordinatorError;

const SCHEMA_VERSION: i64 = 1;

const SCHEMA: &str = "
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value INTEGER NOT NULL);
CREATE TABLE IF NOT EXISTS sessions (
    session_id   TEXT PRIMARY KEY,
    operator_id  TEXT NOT NULL,
    worker_id    TEXT NOT NULL,
    task_id      TEXT NOT NULL,
    embodiment   TEXT NOT NULL,
    max_episodes INTEGER NOT NULL,
    opened_at_ns INTEGER NOT NULL,
    ends_at_ns   INTEGER NOT NULL,
    closed_at_ns INTEGER,
    -- open | closed (by its worker) | cut (coordinator restarted) | lost (worker died)
    state        TEXT NOT NULL,
    reason       TEXT
);
CREATE INDEX IF NOT EXISTS sessions_by_operator ON sessions (operator_id, opened_at_ns);
CREATE TABLE IF NOT EXISTS episodes (
    episode_id  TEXT PRIMARY KEY,
    session_id  TEXT NOT NULL,
    task_id     TEXT NOT NULL,
    embodiment  TEXT NOT NULL,
    operator_id TEXT NOT NULL,
    success     INTEGER NOT NULL,
    -- counted | rejected (not committed, or an aborted outcome) | aborted (by the coordinator:
    -- its worker died while it ran; never counted, whatever arrives later)
    state       TEXT NOT NULL,
    at_ns       INTEGER NOT NULL
);
CREATE VIEW IF NOT EXISTS plan_progress AS
    SELECT task_id, embodiment, COUNT(*) AS committed, SUM(success) AS successes,
           COUNT(DISTINCT operator_id) AS operators
    FROM episodes WHERE state = 'counted' GROUP BY task_id, embodiment;
";

/// How a session ended, as stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum SessionEnd {
    Closed,
    Cut,
    Lost,
}

impl SessionEnd {
    fn as_str(self) -> &'static str {
        match self {
            SessionEnd::Closed => "closed",
            SessionEnd::Cut => "cut",
            SessionEnd::Lost => "lost",
        }
    }
}

/// A stored session.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct SessionRow {
    pub(crate) session_id: String,
    pub(crate) operator_id: String,
    pub(crate) worker_id: String,
    pub(crate) task_id: String,
    pub(crate) embodiment: String,
    pub(crate) max_episodes: u32,
    pub(crate) opened_at_ns: u64,
    pub(crate) ends_at_ns: u64,
    pub(crate) closed_at_ns: Option<u64>,
    pub(crate) open: bool,
}

/// Verdict on a reported episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum EpisodeVerdict {
    Counted,
    Rejected,
    Aborted,
}

impl EpisodeVerdict {
    fn as_str(self) -> &'static str {
        match self {
            EpisodeVerdict::Counted => "counted",
            EpisodeVerdict::Rejected => "rejected",
            EpisodeVerdict::Aborted => "aborted",
        }
    }

    fn parse(s: &str) -> Option<EpisodeVerdict> {
        Some(match s {
            "counted" => EpisodeVerdict::Counted,
            "rejected" => EpisodeVerdict::Rejected,
            "aborted" => EpisodeVerdict::Aborted,
            _ => return None,
        })
    }
}

/// A stored episode.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct EpisodeRow {
    pub(crate) episode_id: String,
    pub(crate) session_id: String,
    pub(crate) task_id: String,
    pub(crate) embodiment: String,
    pub(crate) operator_id: String,
    pub(crate) success: bool,
    pub(crate) verdict: EpisodeVerdict,
    pub(crate) at_ns: u64,
}

/// Stored ns; SQLite integers are i64 (enough until 2262), "no limit" saturates.
fn to_db(ns: u64) -> i64 {
    i64::try_from(ns).unwrap_or(i64::MAX)
}

fn from_db(v: i64) -> u64 {
    u64::try_from(v).unwrap_or(0)
}

/// The SQLite store.
#[derive(Debug)]
pub(crate) struct Store {
    conn: Connection,
    path: String,
}

impl Store {
    /// Opens (creating if needed) the store at `path`, or an in-memory one.
    pub(crate) fn open(path: Option<&Path>) -> Result<Store, CoordinatorError> {
        let name = path.map_or(":memory:".to_string(), |p| p.display().to_string());
        let fail = |doing: &'static str| {
            let name = name.clone();
            move |source| CoordinatorError::Store {
                path: name,
                doing,
                source,
            }
        };
        if let Some(dir) = path
            .and_then(Path::parent)
            .filter(|d| !d.as_os_str().is_empty())
        {
            // A fresh deployment names a state directory that does not exist yet.
            std::fs::create_dir_all(dir).map_err(|e| {
                CoordinatorError::Config(format!(
                    "cannot create the state directory {}: {e}",
                    dir.display()
                ))
            })?;
        }
        let conn = match path {
            Some(p) => Connection::open(p).map_err(fail("opening the database"))?,
            None => Connection::open_in_memory().map_err(fail("opening the database"))?,
        };
        // WAL + FULL: a commit is on disk before it returns; readers never block the writer.
        conn.pragma_update(None, "journal_mode", "WAL")
            .map_err(fail("setting the journal mode"))?;
        conn.pragma_update(None, "synchronous", "FULL")
            .map_err(fail("setting synchronous mode"))?;
        conn.execute_batch(SCHEMA)
            .map_err(fail("creating the schema"))?;
        let version: Option<i64> = conn
            .query_row("SELECT value FROM meta WHERE key = 'schema'", [], |r| {
                r.get(0)
            })
            .optional()
            .map_err(fail("reading the schema version"))?;
        match version {
            None => {
                conn.execute(
                    "INSERT INTO meta (key, value) VALUES ('schema', ?1)",
                    [SCHEMA_VERSION],
                )
                .map_err(fail("writing the schema version"))?;
            }
            Some(SCHEMA_VERSION) => {}
            Some(v) => {
                return Err(CoordinatorError::StoreContent {
                    path: name,
                    message: format!("schema version {v}, this coordinator knows {SCHEMA_VERSION}"),
                });
            }
        }
        Ok(Store { conn, path: name })
    }

    fn err(&self, doing: &'static str) -> impl FnOnce(rusqlite::Error) -> CoordinatorError {
        let path = self.path.clone();
        move |source| CoordinatorError::Store {
            path,
            doing,
            source,
        }
    }

    pub(crate) fn sessions_since(
        &self,
        since_ns: u64,
    ) -> Result<Vec<SessionRow>, CoordinatorError> {
        let mut stmt = self
            .conn
            .prepare_cached(
                "SELECT session_id, operator_id, worker_id, task_id, embodiment, max_episodes,
                        opened_at_ns, ends_at_ns, closed_at_ns, state
                 FROM sessions WHERE state = 'open' OR closed_at_ns >= ?1
                 ORDER BY opened_at_ns, session_id",
            )
            .map_err(self.err("reading sessions"))?;
        let rows = stmt
            .query_map([to_db(since_ns)], |r| {
                Ok(SessionRow {
                    session_id: r.get(0)?,
                    operator_id: r.get(1)?,
                    worker_id: r.get(2)?,
                    task_id: r.get(3)?,
                    embodiment: r.get(4)?,
                    max_episodes: r.get(5)?,
                    opened_at_ns: from_db(r.get(6)?),
                    ends_at_ns: from_db(r.get(7)?),
                    closed_at_ns: r.get::<_, Option<i64>>(8)?.map(from_db),
                    open: r.get::<_, String>(9)? == "open",
                })
            })
            .map_err(self.err("reading sessions"))?;
        rows.collect::<Result<_, _>>()
            .map_err(self.err("reading sessions"))
    }

    pub(crate) fn episodes(&self) -> Result<Vec<EpisodeRow>, CoordinatorError> {
        let mut stmt = self
            .conn
            .prepare_cached(
                "SELECT episode_id, session_id, task_id, embodiment, operator_id, success, state, at_ns
                 FROM episodes",
            )
            .map_err(self.err("reading episodes"))?;
        let rows = stmt
            .query_map([], |r| {
                Ok((
                    EpisodeRow {
                        episode_id: r.get(0)?,
                        session_id: r.get(1)?,
                        task_id: r.get(2)?,
                        embodiment: r.get(3)?,
                        operator_id: r.get(4)?,
                        success: r.get(5)?,
                        verdict: EpisodeVerdict::Rejected,
                        at_ns: from_db(r.get(7)?),
                    },
                    r.get::<_, String>(6)?,
                ))
            })
            .map_err(self.err("reading episodes"))?;
        let mut out = Vec::new();
        for row in rows {
            let (mut e, state) = row.map_err(self.err("reading episodes"))?;
            e.verdict =
                EpisodeVerdict::parse(&state).ok_or_else(|| CoordinatorError::StoreContent {
                    path: self.path.clone(),
                    message: format!("episode `{}` has unknown state `{state}`", e.episode_id),
                })?;
            out.push(e);
        }
        Ok(out)
    }

    pub(crate) fn insert_session(&self, s: &SessionRow) -> Result<(), CoordinatorError> {
        self.conn
            .prepare_cached(
                "INSERT INTO sessions (session_id, operator_id, worker_id, task_id, embodiment,
                     max_episodes, opened_at_ns, ends_at_ns, closed_at_ns, state)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, NULL, 'open')",
            )
            .and_then(|mut st| {
                st.execute(params![
                    s.session_id,
                    s.operator_id,
                    s.worker_id,
                    s.task_id,
                    s.embodiment,
                    s.max_episodes,
                    to_db(s.opened_at_ns),
                    to_db(s.ends_at_ns)
                ])
            })
            .map_err(self.err("recording a session"))?;
        Ok(())
    }

    pub(crate) fn end_session(
        &self,
        session_id: &str,
        end: SessionEnd,
        closed_at_ns: u64,
        reason: &str,
    ) -> Result<(), CoordinatorError> {
        self.conn
            .prepare_cached(
                "UPDATE sessions SET state = ?2, closed_at_ns = ?3, reason = ?4
                 WHERE session_id = ?1 AND state = 'open'",
            )
            .and_then(|mut st| {
                st.execute(params![
                    session_id,
                    end.as_str(),
                    to_db(closed_at_ns),
                    reason
                ])
            })
            .map_err(self.err("ending a session"))?;
        Ok(())
    }

    /// Inserts or replaces the verdict on an episode (a rejected one may become counted).
    pub(crate) fn put_episode(&self, e: &EpisodeRow) -> Result<(), CoordinatorError> {
        self.conn
            .prepare_cached(
                "INSERT INTO episodes (episode_id, session_id, task_id, embodiment, operator_id,
                     success, state, at_ns)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8)
                 ON CONFLICT (episode_id) DO UPDATE SET success = excluded.success,
                     state = excluded.state, at_ns = excluded.at_ns",
            )
            .and_then(|mut st| {
                st.execute(params![
                    e.episode_id,
                    e.session_id,
                    e.task_id,
                    e.embodiment,
                    e.operator_id,
                    e.success,
                    e.verdict.as_str(),
                    to_db(e.at_ns)
                ])
            })
            .map_err(self.err("recording an episode"))?;
        Ok(())
    }

    /// Counted episodes per (task, embodiment), from the `plan_progress` view (tests, checks).
    #[cfg(test)]
    pub(crate) fn plan_progress(&self) -> Vec<(String, String, u32, u32)> {
        let mut stmt = self
            .conn
            .prepare("SELECT task_id, embodiment, committed, successes FROM plan_progress ORDER BY task_id")
            .unwrap();
        stmt.query_map([], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?)))
            .unwrap()
            .collect::<Result<_, _>>()
            .unwrap()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_survive_reopening_the_file_and_verdicts_can_be_upgraded() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("state.db");
        {
            let s = Store::open(Some(&path)).unwrap();
            s.insert_session(&SessionRow {
                session_id: "s1".into(),
                operator_id: "a".into(),
                worker_id: "w".into(),
                task_id: "t".into(),
                embodiment: "e".into(),
                max_episodes: 3,
                opened_at_ns: 5,
                ends_at_ns: u64::MAX,
                closed_at_ns: None,
                open: true,
            })
            .unwrap();
            let mut e = EpisodeRow {
                episode_id: "e1".into(),
                session_id: "s1".into(),
                task_id: "t".into(),
                embodiment: "e".into(),
                operator_id: "a".into(),
                success: true,
                verdict: EpisodeVerdict::Rejected,
                at_ns: 9,
            };
            s.put_episode(&e).unwrap();
            e.verdict = EpisodeVerdict::Counted;
            s.put_episode(&e).unwrap();
        }
        let s = Store::open(Some(&path)).unwrap();
        let sessions = s.sessions_since(0).unwrap();
        assert_eq!(sessions.len(), 1);
        assert!(sessions[0].open);
        assert_eq!(sessions[0].ends_at_ns, i64::MAX as u64);
        let eps = s.episodes().unwrap();
        assert_eq!(eps.len(), 1);
        assert_eq!(eps[0].verdict, EpisodeVerdict::Counted);
        assert_eq!(s.plan_progress(), vec![("t".into(), "e".into(), 1, 1)]);
        s.end_session("s1", SessionEnd::Cut, 7, "restart").unwrap();
        let again = s.sessions_since(0).unwrap();
        assert_eq!((again[0].open, again[0].closed_at_ns), (false, Some(7)));
    }
}
