//! What an in-process run collects: the task mix, the plan spread over it, and the scripted
//! operators' profiles (`corral up`, the benchmarks).

use corral_bot::{OperatorProfile, Proficiency, Style};
use corral_coordinator::{Plan, PlanCount, PlanRow};

use crate::StackError;

/// What `up` collects when no `--task`/`--tasks` is given: the two classic-control tasks,
/// quick enough for CI in a debug build.
pub const DEFAULT_TASKS: [&str; 2] = [corral_sim::PENDULUM_SWINGUP, corral_sim::CARTPOLE_BALANCE];

/// The `(task, embodiment)` pairs named by `--task` and `--tasks`: `TASK` (its default robot),
/// `TASK:EMBODIMENT`, or `all` (every task on every embodiment the simulator lists). Nothing
/// named: [`DEFAULT_TASKS`]. Duplicates are dropped; unknown pairs are errors.
pub fn task_mix(names: &[String]) -> Result<Vec<(String, String)>, StackError> {
    let names: Vec<String> = if names.is_empty() {
        DEFAULT_TASKS.iter().map(|s| s.to_string()).collect()
    } else {
        names.to_vec()
    };
    let mut out: Vec<(String, String)> = Vec::new();
    let mut push = |pair: (String, String)| {
        if !out.contains(&pair) {
            out.push(pair);
        }
    };
    for name in names.iter().map(|n| n.trim()).filter(|n| !n.is_empty()) {
        if name == "all" {
            for task in corral_sim::tasks() {
                for e in corral_sim::embodiments_for(task).unwrap_or_default() {
                    push((task.to_string(), e));
                }
            }
            continue;
        }
        let (task, embodiment) = match name.split_once(':') {
            Some((t, e)) => (t.to_string(), e.to_string()),
            None => (name.to_string(), String::new()),
        };
        let Some(supported) = corral_sim::embodiments_for(&task) else {
            return Err(StackError::UnknownTask {
                task,
                known: corral_sim::tasks().join(", "),
            });
        };
        let embodiment = if embodiment.is_empty() {
            supported.first().cloned().unwrap_or_default()
        } else if supported.contains(&embodiment) {
            embodiment
        } else {
            return Err(StackError::UnsupportedEmbodiment {
                task,
                embodiment,
                supported: supported.join(", "),
            });
        };
        push((task, embodiment));
    }
    if out.is_empty() {
        return Err(StackError::NoTask);
    }
    Ok(out)
}

/// The profile of embedded operator `i` (0-based): a spread of skill and style, as people
/// differ — better/gentle, okay/aggressive, worse/nominal, then again.
pub fn profile_for(i: usize) -> OperatorProfile {
    let (proficiency, style) = [
        (Proficiency::Better, Style::Gentle),
        (Proficiency::Okay, Style::Aggressive),
        (Proficiency::Worse, Style::Nominal),
    ][i % 3];
    OperatorProfile {
        style,
        proficiency,
        // People lag their screen a little; the less skilled a little more.
        reaction_delay: [0, 1, 1][i % 3],
        recovery: false,
    }
}

/// The profiles of `--profiles`: `PROFICIENCY[:STYLE]` each, the default spread when empty.
/// Reaction delays are the default spread's (a little for everyone but the most skilled).
pub fn parse_profiles(specs: &[String]) -> Result<Vec<OperatorProfile>, StackError> {
    if specs.is_empty() {
        return Ok((0..3).map(profile_for).collect());
    }
    let mut out = Vec::with_capacity(specs.len());
    for spec in specs {
        let spec = spec.trim();
        let (p, s) = spec.split_once(':').unwrap_or((spec, "nominal"));
        let proficiency = Proficiency::ALL
            .into_iter()
            .find(|x| x.as_str() == p)
            .ok_or_else(|| StackError::Profile {
                what: "proficiency",
                value: p.to_string(),
                spec: spec.to_string(),
                known: "worse, okay, better or expert",
            })?;
        let style = Style::ALL
            .into_iter()
            .find(|x| x.as_str() == s)
            .ok_or_else(|| StackError::Profile {
                what: "style",
                value: s.to_string(),
                spec: spec.to_string(),
                known: "gentle, nominal or aggressive",
            })?;
        out.push(OperatorProfile {
            style,
            proficiency,
            reaction_delay: u32::from(!matches!(
                proficiency,
                Proficiency::Better | Proficiency::Expert
            )),
            recovery: false,
        });
    }
    Ok(out)
}

/// The plan `up` collects: `operators × episodes` spread evenly over the tasks.
///
/// Unlike a plan file, it counts every committed episode (successful or not: `PlanCount::Committed`)
/// and has no diversity rules (`min_operators` 1, `max_share` 1). Each scripted operator is
/// asked for exactly `--episodes`, so `--operators N --episodes E` must yield exactly `N × E`
/// episodes; counting successes would need an unknown number of extra takes, and a share cap
/// could leave some operator's quota unfillable.
pub fn plan_for(tasks: &[(String, String)], total: u32) -> Result<Plan, StackError> {
    if tasks.is_empty() {
        return Err(StackError::NoTask);
    }
    let n = tasks.len() as u32;
    let mut out = Vec::new();
    for (i, (task, embodiment)) in tasks.iter().enumerate() {
        let env = corral_sim::build_env(&corral_sim::EnvConfig::on(task, embodiment)).map_err(
            |source| StackError::Env {
                task: task.clone(),
                embodiment: embodiment.clone(),
                source: Box::new(source),
            },
        )?;
        let spec = env.spec();
        // The first `total % n` tasks take one more.
        let target = total / n + u32::from((i as u32) < total % n);
        if target > 0 {
            out.push(PlanRow::simple(
                &spec.task_id,
                &spec.embodiment,
                target,
                spec.control_rate_hz,
            ));
        }
    }
    Ok(Plan {
        count: PlanCount::Committed,
        rows: out,
        origin: "corral up".into(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use corral_coordinator::PlanFile;

    #[test]
    fn the_plan_spreads_the_total_over_tasks() {
        let tasks = task_mix(&[]).unwrap();
        assert_eq!(
            tasks,
            vec![
                ("pendulum-swingup".to_string(), "pendulum".to_string()),
                ("cartpole-balance".to_string(), "cartpole".to_string()),
            ]
        );
        let plan = plan_for(&tasks, 7).unwrap();
        let targets: Vec<u32> = plan.rows.iter().map(|t| t.target).collect();
        assert_eq!(plan.count, PlanCount::Committed);
        plan.validate().unwrap();
        assert_eq!(targets, vec![4, 3]);
        assert_eq!(plan.rows[1].control_rate_hz, 50.0);
        assert!(plan_for(&[("nope".to_string(), String::new())], 3).is_err());
    }

    #[test]
    fn the_task_mix_parses_lists_embodiments_and_all() {
        let mix = task_mix(&[
            "cartpole-balance:cartpole".into(),
            "pendulum-swingup".into(),
        ])
        .unwrap();
        assert_eq!(mix[0], ("cartpole-balance".into(), "cartpole".into()));
        assert_eq!(mix[1], ("pendulum-swingup".into(), "pendulum".into()));
        // `all` is every registered pair, once each.
        let all = task_mix(&["all".into(), "pendulum-swingup".into()]).unwrap();
        let want: usize = corral_sim::tasks()
            .iter()
            .map(|t| corral_sim::embodiments_for(t).unwrap().len())
            .sum();
        assert_eq!(all.len(), want);
        assert!(plan_for(&all, 2 * want as u32).is_ok());
        let e = task_mix(&["pendulum-swingup:cartpole".into()]).unwrap_err();
        assert!(e.to_string().contains("does not run on"), "{e}");
        assert!(task_mix(&["juggling".into()]).is_err());
    }

    #[test]
    fn operators_get_a_spread_of_profiles() {
        let p: Vec<OperatorProfile> = (0..3).map(profile_for).collect();
        assert_eq!(
            p.iter().map(|p| p.proficiency).collect::<Vec<_>>(),
            vec![Proficiency::Better, Proficiency::Okay, Proficiency::Worse]
        );
        assert_eq!(p[0].style, Style::Gentle);
        assert_eq!(p[1].style, Style::Aggressive);
        assert_eq!(profile_for(3), p[0]);
        assert_eq!(parse_profiles(&[]).unwrap(), p);
        let two = parse_profiles(&["better:gentle".into(), " okay ".into()]).unwrap();
        assert_eq!(
            (two[0].proficiency, two[0].style, two[0].reaction_delay),
            (Proficiency::Better, Style::Gentle, 0)
        );
        assert_eq!(
            (two[1].proficiency, two[1].style, two[1].reaction_delay),
            (Proficiency::Okay, Style::Nominal, 1)
        );
        let err = parse_profiles(&["great:gentle".into()])
            .unwrap_err()
            .to_string();
        assert!(err.contains("unknown proficiency `great`"), "{err}");
        let err = parse_profiles(&["better:wild".into()])
            .unwrap_err()
            .to_string();
        assert!(err.contains("unknown style `wild`"), "{err}");
    }
}
