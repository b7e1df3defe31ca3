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
//! A line may carry `[task.randomization]` and `[task.cameras]` tables: the simulator's
//! [`corral_sim::EnvOptions`] in TOML (how episodes vary: lighting, clutter, start poses, camera
//! jitter; what the cameras produce: size, depth). They are parsed into typed options at load
//! (an unknown key or a bad value is an error naming its line and key) and sent to the worker
//! with every session it opens, which builds its environment from them and records them in
//! every episode's `env_config`.
//!
//! Validation happens on load; each error names the line of the `[[task]]` entry and the rule
//! it breaks. A file's lines are also checked against the simulator
//! ([`Plan::check_simulator`]): the task must run on the embodiment, and `control_rate_hz` must
//! be the environment's own rate. Rules that need the registry (enough operators for
//! `min_operators` and `max_share`) are checked by [`Plan::check_operators`] when the
//! coordinator starts.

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
    /// Recovery demonstrations wanted (the operator is driven off course mid-episode and
    /// recovers). Recorded and shown only: the coordinator does not ask for or count them yet
    /// (scripted operators produce them with `--recovery`).
    pub recovery_episodes: u32,
    /// How the simulator varies this line's episodes and what its cameras produce, from the
    /// `[task.randomization]` and `[task.cameras]` tables (defaults where absent).
    pub options: corral_sim::EnvOptions,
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
            options: corral_sim::EnvOptions::default(),
            control_rate_hz,
            line: 0,
        }
    }

    /// The line's simulator options as the JSON workers take (`OpenSession::env_options`,
    /// parsed there with [`corral_sim::EnvOptions::from_json`]).
    pub fn env_options_json(&self) -> String {
        self.options.to_json()
    }

    /// The simulator configuration of this line's sessions.
    pub fn env_config(&self) -> corral_sim::EnvConfig {
        corral_sim::EnvConfig {
            task_id: self.task_id.clone(),
            embodiment: self.embodiment.clone(),
            options: self.options.clone(),
        }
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
    /// Typed here, so an unknown key or a wrong type is a parse error pointing at its line.
    #[serde(default)]
    randomization: Option<toml::Spanned<corral_sim::Randomization>>,
    #[serde(default)]
    cameras: Option<toml::Spanned<corral_sim::CameraOptions>>,
    control_rate_hz: f64,
}

fn one() -> u32 {
    1
}

fn default_share() -> f64 {
    DEFAULT_MAX_SHARE
}

/// A simulator error as a plan message (its own text names the key).
fn sim_reason(e: &corral_sim::SimError) -> String {
    match e {
        corral_sim::SimError::InvalidConfig { reason } => reason.clone(),
        other => other.to_string(),
    }
}

/// The line of the key a simulator message names (`randomization.light_intensity: …` →
/// the `light_intensity = …` line of the table starting at byte `table_start`); the table's
/// own line when the key is not written there.
fn key_line(text: &str, table_start: usize, reason: &str) -> usize {
    let header = line_of(text, table_start);
    let key = reason
        .split(':')
        .next()
        .and_then(|k| k.rsplit('.').next())
        .unwrap_or_default()
        .trim();
    if key.is_empty() {
        return header;
    }
    text.lines()
        .enumerate()
        .skip(header) // the lines after the header (`header` is 1-based)
        .take_while(|(_, l)| !l.trim_start().starts_with('['))
        .find(|(_, l)| {
            l.trim_start()
                .strip_prefix(key)
                .is_some_and(|rest| rest.trim_start().starts_with('='))
        })
        .map_or(header, |(i, _)| i + 1)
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
        let mut rows = Vec::new();
        for s in raw.task {
            let line = line_of(text, s.span().start);
            let r = s.into_inner();
            let mut options = corral_sim::EnvOptions::default();
            if let Some(t) = r.randomization {
                let start = t.span().start;
                options.randomization = t.into_inner();
                options.randomization.validate().map_err(|e| {
                    let reason = sim_reason(&e);
                    err(key_line(text, start, &reason), reason)
                })?;
            }
            if let Some(t) = r.cameras {
                let start = t.span().start;
                options.cameras = t.into_inner();
                options.cameras.validate().map_err(|e| {
                    let reason = sim_reason(&e);
                    err(key_line(text, start, &reason), reason)
                })?;
            }
            rows.push(PlanRow {
                task_id: r.task_id,
                embodiment: r.embodiment,
                target: r.target,
                min_operators: r.min_operators,
                max_share: r.max_share,
                recovery_episodes: r.recovery_episodes,
                options,
                control_rate_hz: r.control_rate_hz,
                line,
            });
        }
        let plan = Plan {
            count: raw.count,
            rows,
            origin: origin.to_string(),
        };
        plan.validate()?;
        plan.check_simulator()?;
        Ok(plan)
    }

    /// Checks every line against the simulator: the task exists and runs on the line's
    /// embodiment, the options build an environment, and `control_rate_hz` is that
    /// environment's own rate (each line's environment is built once to read its spec).
    pub fn check_simulator(&self) -> Result<(), CoordinatorError> {
        for r in &self.rows {
            let Some(supported) = corral_sim::embodiments_for(&r.task_id) else {
                return Err(self.error(
                    r,
                    format!(
                        "unknown task; the simulator has {}",
                        corral_sim::tasks().join(", ")
                    ),
                ));
            };
            if !supported.contains(&r.embodiment) {
                return Err(self.error(
                    r,
                    format!(
                        "the task does not run on this embodiment; it runs on {}",
                        supported.join(", ")
                    ),
                ));
            }
            let env = corral_sim::build_env(&r.env_config())
                .map_err(|e| self.error(r, sim_reason(&e)))?;
            let rate = env.spec().control_rate_hz;
            if (r.control_rate_hz - rate).abs() > 1e-9 * rate.abs().max(1.0) {
                return Err(self.error(
                    r,
                    format!(
                        "control_rate_hz is {} but the environment runs at {rate} Hz",
                        r.control_rate_hz
                    ),
                ));
            }
        }
        Ok(())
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

    const ROW: &str = "[[task]]\ntask_id = \"pendulum-swingup\"\nembodiment = \"pendulum\"\ntarget = 10\ncontrol_rate_hz = 20.0\n";
    /// A second line that differs from [`ROW`] in its (task, embodiment).
    fn other_row() -> String {
        ROW.replace("pendulum-swingup", "cartpole-balance")
            .replace("\"pendulum\"", "\"cartpole\"")
            .replace("20.0", "50.0")
    }

    #[test]
    fn the_shipped_plan_parses_with_defaults() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/plan.toml");
        let plan = Plan::load(&path).unwrap();
        assert!(!plan.rows.is_empty());
        assert_eq!(plan.count, PlanCount::Successes);
        plan.check_operators(5).unwrap();
        // Every line runs on the simulator as written: task, robot, rate and options.
        plan.check_simulator().unwrap();
        assert!(plan.rows.iter().any(|r| r.options.cameras.depth));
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
        let two = format!("count = \"successes\"\n\n{ROW}\n{}", other_row());
        let p = Plan::from_toml(&two, "t").unwrap();
        assert_eq!(p.rows[1].line, 9);
        let zero = format!("{ROW}\n{}", other_row().replace("10", "0"));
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
        assert!(err(&ROW.replace("20.0", "25.0")).contains("runs at 20 Hz"));
        let e = err(&ROW.replace("\"pendulum\"", "\"cartpole\""));
        assert!(e.contains("line 1") && e.contains("does not run on"), "{e}");
        let e = err(&ROW.replace("pendulum-swingup", "juggling"));
        assert!(e.contains("unknown task"), "{e}");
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
    fn randomization_and_cameras_become_typed_options() {
        let text = format!(
            "{ROW}\n[task.randomization]\nlight_intensity = [0.8, 1.1]\ndistractors = [1, 2]\n\n[task.cameras]\nwidth = 64\ndepth = true\n"
        );
        let p = Plan::from_toml(&text, "t").unwrap();
        let o = &p.rows[0].options;
        assert_eq!(o.randomization.light_intensity, [0.8, 1.1]);
        assert_eq!(o.randomization.distractors, [1, 2]);
        // Keys not written keep their defaults.
        assert_eq!(
            o.randomization.camera_jitter_m,
            corral_sim::Randomization::default().camera_jitter_m
        );
        assert_eq!(
            (o.cameras.width, o.cameras.height, o.cameras.depth),
            (64, 96, true)
        );
        // What the worker receives parses back to the same options.
        let back = corral_sim::EnvOptions::from_json(&p.rows[0].env_options_json()).unwrap();
        assert_eq!(&back, o);
        // No tables: the simulator's defaults.
        let plain = Plan::from_toml(ROW, "t").unwrap();
        assert_eq!(plain.rows[0].options, corral_sim::EnvOptions::default());
        assert_eq!(
            corral_sim::EnvOptions::from_json(&plain.rows[0].env_options_json()).unwrap(),
            corral_sim::EnvOptions::default()
        );
    }

    #[test]
    fn bad_options_name_the_line_and_the_key() {
        // Unknown key: the parse error points at its own line.
        let e = err(&format!(
            "{ROW}[task.randomization]\nmass_scale = [0.8, 1.2]\n"
        ));
        assert!(e.contains("line 7") && e.contains("mass_scale"), "{e}");
        let e = err(&format!("{ROW}[task.cameras]\nwidth = 64\nfov = 1.0\n"));
        assert!(e.contains("line 8") && e.contains("fov"), "{e}");
        // Wrong type.
        let e = err(&format!("{ROW}[task.cameras]\ndepth = \"yes\"\n"));
        assert!(e.contains("line 7"), "{e}");
        // Out of range: the table's line and the key.
        let e = err(&format!(
            "{ROW}\n[task.randomization]\nlight_intensity = [1.5, 0.5]\n"
        ));
        assert!(
            e.contains("line 8") && e.contains("randomization.light_intensity"),
            "{e}"
        );
        let e = err(&format!("{ROW}[task.cameras]\ndepth = true\nwidth = 4\n"));
        assert!(e.contains("line 8") && e.contains("cameras.width"), "{e}");
    }
}
