//! `corral up`: the whole system on one machine. A router on a loopback port, then the
//! coordinator, archiver, workers and scripted operators, each a task with its own Zenoh
//! session connected to that router — the same topology as a multi-machine deployment.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use corral_bot::{BotConfig, BotReport, OperatorProfile, Proficiency, Style};
use corral_bus::{Bus, BusConfig};
use corral_coordinator::{CoordinatorConfig, OperatorEntry, Plan, PlanCount, PlanRow, Progress};
use corral_teleop::percentile;
use tokio::sync::watch;
use tokio_util::sync::CancellationToken;

use crate::args::UpArgs;

/// What `up` collects when no `--task`/`--tasks` is given: the two classic-control tasks,
/// quick enough for CI in a debug build.
pub const DEFAULT_TASKS: [&str; 2] = [corral_sim::PENDULUM_SWINGUP, corral_sim::CARTPOLE_BALANCE];

/// The `(task, embodiment)` pairs named by `--task` and `--tasks`: `TASK` (its default robot),
/// `TASK:EMBODIMENT`, or `all` (every task on every embodiment the simulator lists). Nothing
/// named: [`DEFAULT_TASKS`]. Duplicates are dropped; unknown pairs are errors.
pub fn task_mix(names: &[String]) -> anyhow::Result<Vec<(String, String)>> {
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
            bail!(
                "unknown task `{task}`; known: {}",
                corral_sim::tasks().join(", ")
            );
        };
        let embodiment = if embodiment.is_empty() {
            supported.first().cloned().unwrap_or_default()
        } else if supported.contains(&embodiment) {
            embodiment
        } else {
            bail!(
                "task `{task}` does not run on `{embodiment}`; it runs on {}",
                supported.join(", ")
            );
        };
        push((task, embodiment));
    }
    if out.is_empty() {
        bail!("no task to collect");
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
pub fn parse_profiles(specs: &[String]) -> anyhow::Result<Vec<OperatorProfile>> {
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
            .with_context(|| {
                format!("--profiles: unknown proficiency `{p}` in `{spec}` (worse, okay, better or expert)")
            })?;
        let style = Style::ALL
            .into_iter()
            .find(|x| x.as_str() == s)
            .with_context(|| {
                format!(
                    "--profiles: unknown style `{s}` in `{spec}` (gentle, nominal or aggressive)"
                )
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
pub fn plan_for(tasks: &[(String, String)], total: u32) -> anyhow::Result<Plan> {
    if tasks.is_empty() {
        bail!("no task to collect");
    }
    let n = tasks.len() as u32;
    let mut out = Vec::new();
    for (i, (task, embodiment)) in tasks.iter().enumerate() {
        let env = corral_sim::build_env(&corral_sim::EnvConfig::on(task, embodiment))
            .with_context(|| format!("task `{task}` on `{embodiment}`"))?;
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

pub async fn run(args: UpArgs) -> anyhow::Result<()> {
    if args.operators == 0 || args.episodes == 0 || args.workers == 0 || args.capacity == 0 {
        bail!("--operators, --episodes, --workers and --capacity must be at least 1");
    }
    let names: Vec<String> = args.tasks.iter().chain(&args.task_list).cloned().collect();
    let tasks = task_mix(&names)?;
    let profiles = parse_profiles(&args.profiles)?;
    let total = args.operators * args.episodes;
    let plan = plan_for(&tasks, total)?;
    let endpoint = match &args.listen {
        Some(e) => e.clone(),
        None => corral_bus::free_tcp_endpoint().context("while choosing a loopback port")?,
    };
    let started = Instant::now();
    eprintln!(
        "corral up: router on {endpoint}; {} workers × {} slots; {} operators × {} episodes of {}; dataset {}",
        args.workers,
        args.capacity,
        args.operators,
        args.episodes,
        tasks
            .iter()
            .map(|(t, e)| format!("{t}:{e}"))
            .collect::<Vec<_>>()
            .join(", "),
        args.out.display()
    );

    let router = Bus::open(&BusConfig::router(vec![endpoint.clone()]))
        .await
        .with_context(|| format!("while starting the router on {endpoint}"))?;
    let client = || BusConfig::client(vec![endpoint.clone()]);

    // Roles stop in order: operators, workers (which deliver what they still hold and report it),
    // the coordinator (which counts those reports), and last the archiver.
    let stop_bots = CancellationToken::new();
    let stop_workers = CancellationToken::new();
    let stop_roles = CancellationToken::new();
    let stop_archiver = CancellationToken::new();

    // One process: every role pins the others' keys exactly; nothing is trusted on first use.
    let keys = corral_wire::auth::EmbeddedKeys::generate().context("while making keys")?;
    // The run's coordinator key lives only in memory; its public half goes beside the dataset,
    // so the dataset can be verified against it later.
    let keys_file = record_coordinator_key(&args.out, &keys.coordinator.public())?;
    let archiver = tokio::spawn(corral_archiver::run(
        corral_archiver::ArchiverConfig::new(client(), args.out.clone()).embedded(&keys),
        stop_archiver.clone().cancelled_owned(),
    ));

    // Embedded operators: a per-run token each, registered only as its salted hash.
    let mut operators = Vec::new();
    let mut entries = Vec::new();
    let profile_of = |i: usize| profiles[i % profiles.len()];
    for i in 0..args.operators {
        let id = format!("op{}", i + 1);
        let token = random_token(i);
        // The registry's label is the profile's proficiency, so the dataset's tag says how the
        // operator actually drove.
        let proficiency = profile_of(i as usize).proficiency.as_str();
        entries.push(OperatorEntry::with_token(&id, &token, proficiency)?);
        operators.push((id, token));
    }
    let (progress_tx, mut progress_rx) = watch::channel(Progress::default());
    let mut ccfg = CoordinatorConfig::new(client(), entries, plan.clone());
    ccfg.episodes_per_session = args.episodes;
    ccfg.lockstep = args.lockstep;
    ccfg.embedded(&keys);
    let coordinator = tokio::spawn(corral_coordinator::run(
        ccfg,
        stop_roles.clone().cancelled_owned(),
        Some(progress_tx),
    ));

    let mut workers = Vec::new();
    for i in 0..args.workers {
        let mut cfg = corral_worker::WorkerConfig::new(&format!("worker-{}", i + 1), client());
        cfg.capacity = args.capacity;
        cfg.embedded(&keys);
        workers.push(tokio::spawn(corral_worker::run(
            cfg,
            stop_workers.clone().cancelled_owned(),
        )));
    }

    let mut bots = Vec::new();
    for (i, (id, token)) in operators.iter().enumerate() {
        let mut cfg = BotConfig::new(id, token, client());
        cfg.episodes = Some(args.episodes);
        cfg.profile = profile_of(i);
        cfg.seed = i as u64 + 1;
        bots.push(tokio::spawn(corral_bot::run_bot(
            cfg,
            stop_bots.clone().cancelled_owned(),
        )));
    }

    let deadline = Duration::from_secs(args.timeout_s);
    let mut reports = Vec::new();
    let mut failures = Vec::new();
    // Collection ends when the plan is met (the operators are stopped then), or when every
    // operator stopped on its own and what they recorded is counted.
    let plan_met = {
        let mut rx = progress_rx.clone();
        let stop_bots = stop_bots.clone();
        tokio::spawn(async move {
            if rx.wait_for(|p| p.plan_complete).await.is_ok() {
                eprintln!("corral up: the plan is met");
                stop_bots.cancel();
            }
        })
    };
    let collect = async {
        for bot in bots {
            match bot.await {
                Ok(Ok(report)) => reports.push(report),
                Ok(Err(e)) => failures.push(format!("operator: {e}")),
                Err(e) => failures.push(format!("operator task: {e}")),
            }
        }
        // Every recorded episode gets the coordinator's verdict once the archiver has it:
        // counted, or not counted (quarantined by the validation gate, refused).
        let recorded: u32 = reports.iter().map(|r| r.episodes.len() as u32).sum();
        let _ = progress_rx
            .wait_for(|p| p.total_committed() + p.not_counted >= recorded)
            .await;
    };
    // The archiver and the coordinator run until they are stopped: either ending first means it
    // failed (e.g. `--out` is not a dataset), and the whole stack stops with its error at once
    // instead of waiting out the deadline.
    let (mut archiver, mut coordinator) = (archiver, coordinator);
    let early = tokio::select! {
        finished = tokio::time::timeout(deadline, collect) => Err(finished.is_err()),
        ended = &mut archiver => Ok(role_ended("archiver", ended.map(|r| r.map(|_| ())))),
        ended = &mut coordinator => Ok(role_ended("coordinator", ended.map(|r| r.map(|_| ())))),
    };
    plan_met.abort();
    let timed_out = match early {
        Err(timed_out) => timed_out,
        Ok(error) => {
            for stop in [&stop_bots, &stop_workers, &stop_roles, &stop_archiver] {
                stop.cancel();
            }
            // The other roles get a moment to stop; their own errors follow from this one.
            let _ = tokio::time::timeout(Duration::from_secs(5), async {
                for w in workers {
                    let _ = w.await;
                }
                if !archiver.is_finished() {
                    let _ = archiver.await;
                }
                if !coordinator.is_finished() {
                    let _ = coordinator.await;
                }
            })
            .await;
            router.close().await;
            return Err(error);
        }
    };

    stop_bots.cancel();
    stop_workers.cancel();
    let mut worker_lines = Vec::new();
    for (i, w) in workers.into_iter().enumerate() {
        match w.await.context("worker task")? {
            Ok(r) => worker_lines.push(format!(
                "  worker-{}: {} sessions, {} episodes committed, {} undelivered",
                i + 1,
                r.sessions,
                r.episodes_committed,
                r.episodes_undelivered
            )),
            Err(e) => failures.push(format!("worker-{}: {e}", i + 1)),
        }
    }
    stop_roles.cancel();
    let progress = coordinator
        .await
        .context("coordinator task")?
        .context("coordinator")?;
    stop_archiver.cancel();
    let archived = archiver
        .await
        .context("archiver task")?
        .context("archiver")?;
    router.close().await;

    println!(
        "corral up: collected in {:.1} s",
        started.elapsed().as_secs_f64()
    );
    for r in &reports {
        println!("  {}", bot_line(r));
    }
    for l in &worker_lines {
        println!("{l}");
    }
    print_progress(&progress);
    println!(
        "  archiver: {} committed, {} duplicates, {} refused, {} refused for their provenance",
        archived.committed, archived.duplicates, archived.refused, archived.unproven
    );
    println!(
        "  provenance: corral dataset verify {} --coordinator-key {}",
        args.out.display(),
        keys_file.display()
    );
    let reader = corral_dataset::DatasetReader::open(&args.out)
        .with_context(|| format!("while reopening {}", args.out.display()))?;
    println!(
        "{}",
        reader.info().context("while summarising the dataset")?
    );

    if timed_out {
        bail!("collection did not finish within {} s", args.timeout_s);
    }
    if !failures.is_empty() {
        bail!("{} role(s) failed: {}", failures.len(), failures.join("; "));
    }
    Ok(())
}

/// The error of a role that ended before it was stopped: its own error, or that it ended.
fn role_ended<E>(role: &str, ended: Result<Result<(), E>, tokio::task::JoinError>) -> anyhow::Error
where
    E: std::error::Error + Send + Sync + 'static,
{
    match ended {
        Ok(Err(e)) => {
            anyhow::Error::new(e).context(format!("the {role} failed; stopped everything"))
        }
        Ok(Ok(())) => {
            anyhow::anyhow!("the {role} stopped before collection ended; stopped everything")
        }
        Err(e) => {
            anyhow::Error::new(e).context(format!("the {role} task failed; stopped everything"))
        }
    }
}

/// Adds `key` to the keys file beside the dataset `out` (`<out>.coordinator-keys.json`, every
/// run's coordinator key, each trusted at any time) and returns its path.
fn record_coordinator_key(out: &Path, key: &corral_wire::auth::Key32) -> anyhow::Result<PathBuf> {
    use corral_wire::provenance::{KeysFile, TrustedKey};
    let mut name = out.file_name().unwrap_or_default().to_os_string();
    name.push(".coordinator-keys.json");
    let path = out.with_file_name(name);
    let mut file = match std::fs::read_to_string(&path) {
        Ok(text) => serde_json::from_str::<KeysFile>(&text)
            .with_context(|| format!("while reading {}", path.display()))?,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => KeysFile {
            role: "coordinator".into(),
            keys: Vec::new(),
            rotations: Vec::new(),
        },
        Err(e) => return Err(e).with_context(|| format!("while reading {}", path.display())),
    };
    file.keys.push(TrustedKey::always(*key));
    let json = serde_json::to_string_pretty(&file)?;
    corral_bus::keyfile::write_public_file(&path, &format!("{json}\n"))
        .with_context(|| format!("while writing {}", path.display()))?;
    Ok(path)
}

fn print_progress(p: &Progress) {
    let tasks: BTreeMap<_, _> = p.committed.iter().collect();
    for (task, n) in tasks {
        let target = p.targets.get(task).copied().unwrap_or(0);
        let ok = p.successes.get(task).copied().unwrap_or(0);
        println!("  plan {task}: {n}/{target} committed, {ok} successful");
    }
    if p.not_counted > 0 {
        println!(
            "  not counted: {} episode(s) quarantined or refused (see `corral dataset info`)",
            p.not_counted
        );
    }
}

/// One line per operator: episodes, outcomes and measured round trips.
pub fn bot_line(r: &BotReport) -> String {
    let ok = r
        .episodes
        .iter()
        .filter(|e| e.outcome == corral_wire::record::EpisodeOutcome::Success)
        .count();
    let steps: u32 = r.episodes.iter().map(|e| e.steps).sum();
    let mut rtt = r.rtt.clone();
    rtt.sort();
    let fmt =
        |d: Option<Duration>| d.map_or("-".into(), |d| format!("{:.0} µs", d.as_secs_f64() * 1e6));
    let what = if r.lockstep {
        "round trip"
    } else {
        "action→next observation"
    };
    format!(
        "{}: {} episodes ({ok} successful, {steps} steps) in {} session(s); {what} p50 {} p99 {}; {}",
        r.operator_id,
        r.episodes.len(),
        r.sessions.len(),
        fmt(percentile(&rtt, 50.0)),
        fmt(percentile(&rtt, 99.0)),
        r.stop_reason
    )
}

/// A per-run token for an embedded operator (never leaves the process).
fn random_token(i: u32) -> String {
    use std::hash::{BuildHasher, Hasher};
    let mut h = std::collections::hash_map::RandomState::new().build_hasher();
    h.write_u32(i);
    h.write_u64(corral_wire::unix_now_ns());
    format!("{:016x}", h.finish())
}

#[cfg(test)]
mod tests {
    use super::*;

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
