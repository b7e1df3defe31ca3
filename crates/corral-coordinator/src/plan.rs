//! The collection plan as the coordinator reads it: [`corral_plan::Plan`] with every check
//! against the simulator.
//!
//! ```
//! use corral_coordinator::{Plan, PlanFile};
//! let plan = Plan::from_toml(r#"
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
//! A line's `[task.randomization]` and `[task.cameras]` tables must parse as the simulator's
//! [`corral_sim::Randomization`] and [`corral_sim::CameraOptions`] (an unknown key or a bad
//! value is an error naming its line and key); the plan keeps them as written, and the worker
//! builds its environment from them and records them in every episode's `env_config`.
//!
//! Validation happens on load; each error names the line of the `[[task]]` entry and the rule
//! it breaks. A file's lines are also checked against the simulator's registry
//! ([`PlanFile::check_simulator`]): the task must run on the embodiment, and `control_rate_hz`
//! must be the embodiment's declared rate. Rules that need the registry (enough operators for
//! `min_operators` and `max_share`) are checked by [`Plan::check_operators`] when the
//! coordinator starts.

use std::path::Path;

use corral_plan::{OptionsTable, Plan, PlanRow};

use crate::CoordinatorError;

/// Reading a plan with every check the coordinator makes (on [`Plan`], which lives in
/// `corral-plan` so that the dataset's audit reads the same type).
pub trait PlanFile: Sized {
    /// Reads and validates a plan file.
    fn load(path: &Path) -> Result<Self, CoordinatorError>;
    /// Parses and validates plan text; `origin` names it in errors.
    fn from_toml(text: &str, origin: &str) -> Result<Self, CoordinatorError>;
    /// Checks every rule that needs only the plan itself ([`Plan::check_rules`] with the
    /// bus's id rule).
    fn validate(&self) -> Result<(), CoordinatorError>;
    /// Checks every line against the simulator's registry: the task exists and runs on the
    /// line's embodiment, the options are valid, and `control_rate_hz` is the embodiment's
    /// declared rate (the one its environments run at). No environment is built.
    fn check_simulator(&self) -> Result<(), CoordinatorError>;
}

impl PlanFile for Plan {
    fn load(path: &Path) -> Result<Plan, CoordinatorError> {
        let text = std::fs::read_to_string(path).map_err(|source| CoordinatorError::PlanRead {
            path: path.to_path_buf(),
            source,
        })?;
        Plan::from_toml(&text, &path.display().to_string())
    }

    fn from_toml(text: &str, origin: &str) -> Result<Plan, CoordinatorError> {
        let plan =
            Plan::parse_as::<corral_sim::Randomization, corral_sim::CameraOptions>(text, origin)?;
        for r in &plan.rows {
            env_options(&plan, r)?;
        }
        PlanFile::validate(&plan)?;
        plan.check_simulator()?;
        Ok(plan)
    }

    fn validate(&self) -> Result<(), CoordinatorError> {
        Ok(self.check_rules(corral_bus::keys::is_valid_id)?)
    }

    fn check_simulator(&self) -> Result<(), CoordinatorError> {
        for r in &self.rows {
            let Some(supported) = corral_sim::embodiments_for(&r.task_id) else {
                return Err(self
                    .error(
                        r,
                        format!(
                            "unknown task; the simulator has {}",
                            corral_sim::tasks().join(", ")
                        ),
                    )
                    .into());
            };
            if !supported.contains(&r.embodiment) {
                return Err(self
                    .error(
                        r,
                        format!(
                            "the task does not run on this embodiment; it runs on {}",
                            supported.join(", ")
                        ),
                    )
                    .into());
            }
            env_options(self, r)?;
            let robot = corral_sim::embodiment::find(&r.embodiment)
                .map_err(|e| self.error(r, sim_reason(&e)))?;
            let rate = robot.declaration.control_rate_hz;
            if (r.control_rate_hz - rate).abs() > 1e-9 * rate.abs().max(1.0) {
                return Err(self
                    .error(
                        r,
                        format!(
                            "control_rate_hz is {} but the environment runs at {rate} Hz",
                            r.control_rate_hz
                        ),
                    )
                    .into());
            }
        }
        Ok(())
    }
}

/// The simulator options of `row` of `plan`: its tables parsed as the simulator's types and
/// checked, each error naming the line of the key it is about.
pub fn env_options(plan: &Plan, row: &PlanRow) -> Result<corral_sim::EnvOptions, CoordinatorError> {
    fn typed<T: serde::de::DeserializeOwned + Default>(
        plan: &Plan,
        table: Option<&OptionsTable>,
        check: impl Fn(&T) -> Result<(), corral_sim::SimError>,
    ) -> Result<T, CoordinatorError> {
        let Some(t) = table else {
            return Ok(T::default());
        };
        let invalid = |line: usize, message: String| CoordinatorError::Plan {
            origin: plan.origin.clone(),
            line,
            message,
        };
        let value: T = t
            .table
            .clone()
            .try_into()
            .map_err(|e: toml::de::Error| invalid(t.line, e.message().trim().to_string()))?;
        check(&value).map_err(|e| {
            let reason = sim_reason(&e);
            invalid(t.line_of(&reason), reason)
        })?;
        Ok(value)
    }
    Ok(corral_sim::EnvOptions {
        randomization: typed(
            plan,
            row.options.randomization.as_ref(),
            corral_sim::Randomization::validate,
        )?,
        cameras: typed(
            plan,
            row.options.cameras.as_ref(),
            corral_sim::CameraOptions::validate,
        )?,
    })
}

/// A simulator error as a plan message (its own text names the key).
fn sim_reason(e: &corral_sim::SimError) -> String {
    match e {
        corral_sim::SimError::InvalidConfig { reason } => reason.clone(),
        other => other.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use corral_plan::PlanCount;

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
        assert!(
            plan.rows
                .iter()
                .any(|r| env_options(&plan, r).unwrap().cameras.depth)
        );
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
        let o = &env_options(&p, &p.rows[0]).unwrap();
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
        assert_eq!(
            env_options(&plain, &plain.rows[0]).unwrap(),
            corral_sim::EnvOptions::default()
        );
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
