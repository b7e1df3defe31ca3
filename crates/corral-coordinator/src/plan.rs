//! The collection plan: what to collect, how much, and from how many different people.
//!
//! A plan file (see `config/plan.toml`) has one `[[task]]` line per (task, embodiment):
//!
//! ```
//! let plan = corral_coordinator::Plan::from_toml(r#"
//! [[task]]
//! task_id = "pendulum-swingup"
//! embodiment = "pendulum"
//! target = 10            # successful episodes
//! min_operators = 3
//! max_share = 0.4
//! control_rate_hz = 20.0
//! "#, "<doc>").unwrap();
//! assert_eq!(plan.rows[0].cap_per_operator(), 4);
//! ```
//!
//! Validation happens on load; each error names the line of the `[[task]]` entry and the rule
//! it breaks. Rules that need the registry (enough operators for `min_operators` and
//! `max_share`) are checked by [`Plan::check_operators`] when the coordinator starts.

use std::collections::HashSet;
use std::path::Path;

use serde::Deserialize;

use crate::CoordinatorError;

/// Default largest share of a plan line one operator may collect (against one person's style
/// dominating a task).
pub const DEFAULT_MAX_SHARE: f64 = 0.4;

/// What counts towards a line's target.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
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
    /// Recovery demonstrations wanted (the simulator perturbs the scene mid-episode). Recorded
    /// and shown only: the simulator cannot perturb scenes yet, so none are produced or counted.
    pub recovery_episodes: u32,
    /// Randomisation settings, passed through as written. Not yet applied by the simulator.
    pub randomization: toml::Table,
    /// Control rate, Hz (the task's own).
    pub control_rate_hz: f64,
    /// Line of the entry in its file (1-based; 0 for plans built in code).
    pub line: usize,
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
            randomization: toml::Table::new(),
            control_rate_hz,
            line: 0,
        }
    }

    /// The line's simulator options as the JSON workers take (`OpenSession::env_options`):
    /// `{"randomization": {…}}` from the `[task.randomization]` table; empty when there is none.
    pub fn env_options_json(&self) -> String {
        if self.randomization.is_empty() {
            return String::new();
        }
        let mut options = serde_json::Map::new();
        options.insert(
            "randomization".to_owned(),
            serde_json::to_value(&self.randomization).unwrap_or_default(),
        );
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

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FileRaw {
    #[serde(default)]
    count: PlanCount,
    #[serde(default)]
    task: Vec<toml::Spanned<RowRaw>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RowRaw {
    task_id: String,
    embodiment: String,
    target: u32,
    #[serde(default = "one")]
    min_operators: u32,
    #[serde(default = "default_share")]
    max_share: f64,
    #[serde(default)]
    recovery_episodes: u32,
    #[serde(default)]
    randomization: toml::Table,
    control_rate_hz: f64,
}

fn one() -> u32 {
    1
}

fn default_share() -> f64 {
    DEFAULT_MAX_SHARE
}

fn line_of(text: &str, offset: usize) -> usize {
    text.as_bytes()[..offset.min(text.len())]
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
        + 1
}

impl Plan {
    /// Reads and validates a plan file.
    pub fn load(path: &Path) -> Result<Plan, CoordinatorError> {
        let text = std::fs::read_to_string(path).map_err(|source| CoordinatorError::PlanRead {
            path: path.to_path_buf(),
            source,
        })?;
        Plan::from_toml(&text, &path.display().to_string())
    }

    /// Parses and validates plan text; `origin` names it in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Plan, CoordinatorError> {
        let err = |line: usize, message: String| CoordinatorError::Plan {
            origin: origin.to_string(),
            line,
            message,
        };
        let raw: FileRaw = toml::from_str(text).map_err(|e| {
            let line = e.span().map_or(0, |s| line_of(text, s.start));
            err(line, e.message().trim().to_string())
        })?;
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
                    randomization: r.randomization,
                    control_rate_hz: r.control_rate_hz,
                    line,
                }
            })
            .collect();
        let plan = Plan {
            count: raw.count,
            rows,
            origin: origin.to_string(),
        };
        plan.validate()?;
        Ok(plan)
    }

    fn error(&self, row: &PlanRow, message: String) -> CoordinatorError {
        CoordinatorError::Plan {
            origin: self.origin.clone(),
            line: row.line,
            message: format!("task `{}` on `{}`: {message}", row.task_id, row.embodiment),
        }
    }

    /// Checks every rule that needs only the plan itself.
    pub fn validate(&self) -> Result<(), CoordinatorError> {
        if self.rows.is_empty() {
            return Err(CoordinatorError::Plan {
                origin: self.origin.clone(),
                line: 0,
                message: "the plan has no [[task]] lines".into(),
            });
        }
        let mut seen = HashSet::new();
        for r in &self.rows {
            let bad = |m: String| Err(self.error(r, m));
            for (what, id) in [("task_id", &r.task_id), ("embodiment", &r.embodiment)] {
                if !corral_bus::keys::is_valid_id(id) {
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
    pub fn check_operators(&self, operators: usize) -> Result<(), CoordinatorError> {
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

#[cfg(test)]
mod tests {
    use super::*;

    fn err(text: &str) -> String {
        Plan::from_toml(text, "t.toml").unwrap_err().to_string()
    }

    const ROW: &str = "[[task]]\ntask_id = \"p\"\nembodiment = \"pendulum\"\ntarget = 10\ncontrol_rate_hz = 20.0\n";

    #[test]
    fn the_shipped_plan_parses_with_defaults() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/plan.toml");
        let plan = Plan::load(&path).unwrap();
        assert!(!plan.rows.is_empty());
        assert_eq!(plan.count, PlanCount::Successes);
        plan.check_operators(5).unwrap();
        let p = Plan::from_toml(ROW, "t").unwrap();
        let r = &p.rows[0];
        assert_eq!(
            (r.min_operators, r.max_share, r.recovery_episodes),
            (1, 0.4, 0)
        );
        assert_eq!(r.cap_per_operator(), 4);
        assert_eq!(r.line, 1);
    }

    #[test]
    fn bad_plans_are_refused_naming_the_line_and_rule() {
        let two = format!(
            "count = \"successes\"\n\n{ROW}\n{}",
            ROW.replace("\"p\"", "\"q\"")
        );
        let p = Plan::from_toml(&two, "t").unwrap();
        assert_eq!(p.rows[1].line, 9);
        let zero = format!(
            "{ROW}\n{}",
            ROW.replace("\"p\"", "\"q\"").replace("10", "0")
        );
        let e = err(&zero);
        assert!(
            e.contains("line 7") && e.contains("target must be at least 1"),
            "{e}"
        );
        let unknown = ROW.replace("target = 10", "target = 10\ntargte = 3");
        let e = err(&unknown);
        assert!(e.contains("line 5") && e.contains("targte"), "{e}");
        let share = ROW.replace("target = 10", "target = 2\nmax_share = 0.4");
        let e = err(&share);
        assert!(
            e.contains("line 1") && e.contains("max_share × target"),
            "{e}"
        );
        let dup = format!("{ROW}{ROW}");
        assert!(err(&dup).contains("listed twice"));
        assert!(err(&ROW.replace("10", "10\nmax_share = 1.5")).contains("(0, 1]"));
        assert!(err(&ROW.replace("10", "3\nmin_operators = 4")).contains("min_operators"));
        assert!(err(&ROW.replace("20.0", "-1.0")).contains("control_rate_hz"));
        assert!(err("count = \"all\"\n").contains("line 1"));
        assert!(err("").contains("no [[task]]"));
    }

    #[test]
    fn the_registry_must_be_able_to_meet_every_line() {
        let p = Plan::from_toml(&ROW.replace("10", "10\nmin_operators = 3"), "t").unwrap();
        // cap 4 per operator: 2 operators give at most 8 < 10.
        let e = p.check_operators(2).unwrap_err().to_string();
        assert!(e.contains("min_operators is 3"), "{e}");
        let p = Plan::from_toml(ROW, "t").unwrap();
        let e = p.check_operators(2).unwrap_err().to_string();
        assert!(e.contains("impossible") && e.contains("line 1"), "{e}");
        p.check_operators(3).unwrap();
    }

    #[test]
    fn randomization_is_passed_through() {
        let p = Plan::from_toml(
            &format!("{ROW}[task.randomization]\nmass_scale = [0.8, 1.2]\n"),
            "t",
        )
        .unwrap();
        assert!(p.rows[0].randomization.contains_key("mass_scale"));
    }
}
