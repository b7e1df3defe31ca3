//! The collection plan: what to collect, how much, and from how many different people. The
//! one type the coordinator assigns from and `corral dataset audit` measures a dataset against.
//!
//! A plan file (see `config/plan.toml`) has one `[[task]]` line per (task, embodiment):
//!
//! ```
//! let plan = corral_plan::Plan::parse(r#"
//! [[task]]
//! task_id = "pendulum-swingup"
//! embodiment = "pendulum"
//! target = 10            # successful episodes
//! min_operators = 3
//! max_share = 0.4
//! control_rate_hz = 20.0
//! "#, "<doc>").unwrap();
//! assert_eq!(plan.rows[0].cap_per_operator(), 4);
//! assert_eq!(plan.rows[0].line, 2);
//! ```
//!
//! A line may carry `[task.randomization]` and `[task.cameras]` tables: the simulator's
//! options in TOML (how episodes vary: lighting, clutter, start poses, camera jitter; what the
//! cameras produce: size, depth). This crate knows nothing of the simulator: it keeps each
//! table as written ([`OptionsTable`], with the line of every key), and the caller that does
//! names the types they must parse as ([`Plan::parse_as`]: an unknown key or a wrong type is
//! then an error naming its line and key) and checks their values. The coordinator does
//! (`corral_coordinator::PlanFile`), and sends the tables to the worker with every session it
//! opens ([`PlanRow::env_options_json`]).
//!
//! Each error names the line of the `[[task]]` entry and the rule it breaks. Rules that need
//! only the plan are [`Plan::check_rules`]; those that need the number of registered
//! operators (enough of them for `min_operators` and `max_share`) [`Plan::check_operators`].

mod error;

use std::collections::HashSet;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

pub use error::PlanError;

/// Default largest share of a plan line one operator may collect (against one person's style
/// dominating a task).
pub const DEFAULT_MAX_SHARE: f64 = 0.4;

/// What counts towards a line's target.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PlanCount {
    /// Committed, successful episodes (the default).
    #[default]
    Successes,
    /// Every committed, non-aborted episode, successful or not. `corral up` uses this so that
    /// `--operators N --episodes E` yields exactly `N × E` episodes.
    Committed,
}

/// One line of the plan: a (task, embodiment) pair and its rules.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanRow {
    /// Task id, e.g. `pendulum-swingup`.
    pub task_id: String,
    /// Robot that performs it, e.g. `pendulum`.
    pub embodiment: String,
    /// Episodes wanted (successful ones, unless the plan counts every committed episode).
    pub target: u32,
    /// Distinct operators that must contribute.
    pub min_operators: u32,
    /// Largest share of `target` one operator may collect, in (0, 1].
    pub max_share: f64,
    /// Recovery demonstrations wanted (the operator is driven off course mid-episode and
    /// recovers). Recorded and shown only: the coordinator does not ask for or count them yet
    /// (scripted operators produce them with `--recovery`).
    pub recovery_episodes: u32,
    /// How the simulator varies this line's episodes and what its cameras produce, from the
    /// `[task.randomization]` and `[task.cameras]` tables as written (defaults where absent).
    pub options: PlanOptions,
    /// Control rate, Hz (the task's own).
    pub control_rate_hz: f64,
    /// Line of the entry in its file (1-based; 0 for plans built in code).
    pub line: usize,
}

/// A line's `[task.randomization]` and `[task.cameras]` tables, as written.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PlanOptions {
    /// `[task.randomization]`.
    pub randomization: Option<OptionsTable>,
    /// `[task.cameras]`.
    pub cameras: Option<OptionsTable>,
}

/// One options table of a plan line, with where its keys are written.
#[derive(Debug, Clone, PartialEq)]
pub struct OptionsTable {
    /// The keys and values as written.
    pub table: toml::Table,
    /// Line of the table's header (1-based).
    pub line: usize,
    /// Each key written in the table and its line.
    key_lines: Vec<(String, usize)>,
}

impl OptionsTable {
    /// The line of the key a message names (`randomization.light_intensity: …` → the
    /// `light_intensity = …` line of this table); the table's own line when the key is not
    /// written there.
    pub fn line_of(&self, reason: &str) -> usize {
        let key = reason
            .split(':')
            .next()
            .and_then(|k| k.rsplit('.').next())
            .unwrap_or_default()
            .trim();
        if key.is_empty() {
            return self.line;
        }
        self.key_lines
            .iter()
            .find(|(k, _)| k == key)
            .map_or(self.line, |(_, line)| *line)
    }

    /// The table starting at byte `start` of `text`: the keys written on the lines after its
    /// header, up to the next header.
    fn new(table: toml::Table, text: &str, start: usize) -> OptionsTable {
        let header = line_of(text, start);
        let key_lines = text
            .lines()
            .enumerate()
            .skip(header) // the lines after the header (`header` is 1-based)
            .take_while(|(_, l)| !l.trim_start().starts_with('['))
            .filter_map(|(i, l)| {
                let (key, _) = l.split_once('=')?;
                Some((key.trim().to_owned(), i + 1))
            })
            .collect();
        OptionsTable {
            table,
            line: header,
            key_lines,
        }
    }
}

impl PlanRow {
    /// A line built in code: no diversity rules (one operator may collect all of it).
    pub fn simple(task_id: &str, embodiment: &str, target: u32, control_rate_hz: f64) -> PlanRow {
        PlanRow {
            task_id: task_id.to_string(),
            embodiment: embodiment.to_string(),
            target,
            min_operators: 1,
            max_share: 1.0,
            recovery_episodes: 0,
            options: PlanOptions::default(),
            control_rate_hz,
            line: 0,
        }
    }

    /// The line's simulator options as the JSON workers take (`OpenSession::env_options`:
    /// `{"randomization": {…}, "cameras": {…}}` with the tables as written; the simulator fills
    /// in the defaults of what is absent).
    pub fn env_options_json(&self) -> String {
        let mut options = serde_json::Map::new();
        for (name, table) in [
            ("randomization", &self.options.randomization),
            ("cameras", &self.options.cameras),
        ] {
            if let Some(t) = table
                && let Ok(value) = serde_json::to_value(&t.table)
            {
                options.insert(name.to_owned(), value);
            }
        }
        serde_json::Value::Object(options).to_string()
    }

    /// Most episodes one operator may contribute: `floor(max_share × target)`.
    pub fn cap_per_operator(&self) -> u32 {
        // A tiny epsilon so that 0.4 × 10 is 4, not 3.9999.
        ((self.max_share * f64::from(self.target)) + 1e-9).floor() as u32
    }
}

/// The collection plan.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Plan {
    /// What counts towards targets.
    pub count: PlanCount,
    /// The lines, in file order (ties in deficit go to the earlier line).
    pub rows: Vec<PlanRow>,
    /// Where it came from, for error messages.
    pub origin: String,
}

/// A line of the simple, inline plan form (`[[coordinator.plan.tasks]]` in `corral.toml`):
/// every committed episode counts and there are no diversity rules.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanTask {
    /// Task id.
    pub task_id: String,
    /// Robot.
    pub embodiment: String,
    /// Committed episodes wanted.
    pub target_episodes: u32,
    /// Control rate, Hz.
    pub control_rate_hz: f64,
}

/// The simple, inline plan form.
#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimplePlan {
    /// Lines.
    pub tasks: Vec<PlanTask>,
}

impl From<SimplePlan> for Plan {
    fn from(p: SimplePlan) -> Plan {
        Plan {
            count: PlanCount::Committed,
            rows: p
                .tasks
                .iter()
                .map(|t| {
                    PlanRow::simple(
                        &t.task_id,
                        &t.embodiment,
                        t.target_episodes,
                        t.control_rate_hz,
                    )
                })
                .collect(),
            origin: "<inline>".into(),
        }
    }
}

/// The file, with the options tables parsed as `R` and `C`.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FileRaw<R, C> {
    #[serde(default)]
    count: PlanCount,
    #[serde(default = "Vec::new")]
    task: Vec<toml::Spanned<RowRaw<R, C>>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RowRaw<R, C> {
    task_id: String,
    embodiment: String,
    target: u32,
    #[serde(default = "one")]
    min_operators: u32,
    #[serde(default = "default_share")]
    max_share: f64,
    #[serde(default)]
    recovery_episodes: u32,
    /// Typed by the caller, so an unknown key or a wrong type is a parse error pointing at its
    /// line.
    #[serde(default = "none")]
    randomization: Option<toml::Spanned<R>>,
    #[serde(default = "none")]
    cameras: Option<toml::Spanned<C>>,
    control_rate_hz: f64,
}

fn one() -> u32 {
    1
}

fn default_share() -> f64 {
    DEFAULT_MAX_SHARE
}

fn none<T>() -> Option<T> {
    None
}

fn line_of(text: &str, offset: usize) -> usize {
    text.as_bytes()[..offset.min(text.len())]
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
        + 1
}

impl Plan {
    /// Parses plan text, keeping the options tables as written; `origin` names it in errors.
    /// The rules are checked by [`Plan::check_rules`].
    pub fn parse(text: &str, origin: &str) -> Result<Plan, PlanError> {
        Plan::parse_as::<toml::Table, toml::Table>(text, origin)
    }

    /// Parses plan text as [`Plan::parse`] does, with every `[task.randomization]` table also
    /// parsed as `R` and every `[task.cameras]` table as `C`: a key they do not know or a value
    /// of the wrong type is an error naming its line.
    pub fn parse_as<R: DeserializeOwned, C: DeserializeOwned>(
        text: &str,
        origin: &str,
    ) -> Result<Plan, PlanError> {
        let err = |line: usize, message: String| PlanError::Invalid {
            origin: origin.to_string(),
            line,
            message,
        };
        let parse_error = |e: toml::de::Error| {
            let line = e.span().map_or(0, |s| line_of(text, s.start));
            err(line, e.message().trim().to_string())
        };
        // Typed first, for its errors; then as written, to keep.
        toml::from_str::<FileRaw<R, C>>(text).map_err(parse_error)?;
        let raw: FileRaw<toml::Table, toml::Table> = toml::from_str(text).map_err(parse_error)?;
        let table = |t: Option<toml::Spanned<toml::Table>>| {
            t.map(|t| {
                let start = t.span().start;
                OptionsTable::new(t.into_inner(), text, start)
            })
        };
        let rows = raw
            .task
            .into_iter()
            .map(|s| {
                let line = line_of(text, s.span().start);
                let r = s.into_inner();
                PlanRow {
                    task_id: r.task_id,
                    embodiment: r.embodiment,
                    target: r.target,
                    min_operators: r.min_operators,
                    max_share: r.max_share,
                    recovery_episodes: r.recovery_episodes,
                    options: PlanOptions {
                        randomization: table(r.randomization),
                        cameras: table(r.cameras),
                    },
                    control_rate_hz: r.control_rate_hz,
                    line,
                }
            })
            .collect();
        Ok(Plan {
            count: raw.count,
            rows,
            origin: origin.to_string(),
        })
    }

    /// An error about `row`, naming its line, task and embodiment.
    pub fn error(&self, row: &PlanRow, message: String) -> PlanError {
        PlanError::Invalid {
            origin: self.origin.clone(),
            line: row.line,
            message: format!("task `{}` on `{}`: {message}", row.task_id, row.embodiment),
        }
    }

    /// Checks every rule that needs only the plan itself; `valid_id` is the rule task and
    /// embodiment ids must follow (they become parts of the bus's keys, whose rule it is).
    pub fn check_rules(&self, valid_id: impl Fn(&str) -> bool) -> Result<(), PlanError> {
        if self.rows.is_empty() {
            return Err(PlanError::Invalid {
                origin: self.origin.clone(),
                line: 0,
                message: "the plan has no [[task]] lines".into(),
            });
        }
        let mut seen = HashSet::new();
        for r in &self.rows {
            let bad = |m: String| Err(self.error(r, m));
            for (what, id) in [("task_id", &r.task_id), ("embodiment", &r.embodiment)] {
                if !valid_id(id) {
                    return bad(format!("{what} must be letters, digits, `-`, `_`, `.`"));
                }
            }
            if !seen.insert((r.task_id.as_str(), r.embodiment.as_str())) {
                return bad("listed twice (one line per task and embodiment)".into());
            }
            if r.target == 0 {
                return bad("target must be at least 1".into());
            }
            if r.min_operators == 0 {
                return bad("min_operators must be at least 1".into());
            }
            if !(r.max_share.is_finite() && r.max_share > 0.0 && r.max_share <= 1.0) {
                return bad(format!("max_share must be in (0, 1], got {}", r.max_share));
            }
            if r.cap_per_operator() == 0 {
                return bad(format!(
                    "max_share × target = {} × {} < 1: no operator may collect even one episode",
                    r.max_share, r.target
                ));
            }
            if r.min_operators > r.target {
                return bad(format!(
                    "min_operators ({}) exceeds the target ({}): every operator must contribute an episode",
                    r.min_operators, r.target
                ));
            }
            if r.recovery_episodes > r.target {
                return bad(format!(
                    "recovery_episodes ({}) exceeds the target ({})",
                    r.recovery_episodes, r.target
                ));
            }
            if !(r.control_rate_hz.is_finite() && r.control_rate_hz > 0.0) {
                return bad("control_rate_hz must be positive".into());
            }
        }
        Ok(())
    }

    /// Checks the rules that need the number of registered operators: enough of them for
    /// `min_operators`, and `max_share × operators ≥ 1` (with whole episodes:
    /// `operators × floor(max_share × target) ≥ target`).
    pub fn check_operators(&self, operators: usize) -> Result<(), PlanError> {
        let n = operators as u64;
        for r in &self.rows {
            if u64::from(r.min_operators) > n {
                return Err(self.error(
                    r,
                    format!(
                        "min_operators is {} but only {n} operators are registered",
                        r.min_operators
                    ),
                ));
            }
            let most = n * u64::from(r.cap_per_operator());
            if most < u64::from(r.target) {
                return Err(self.error(
                    r,
                    format!(
                        "impossible: max_share × operators = {} × {n} < 1 — at most {} episodes per operator, {most} in all, for a target of {}",
                        r.max_share,
                        r.cap_per_operator(),
                        r.target
                    ),
                ));
            }
        }
        Ok(())
    }
}
