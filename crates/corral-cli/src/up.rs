//! `corral up`: the whole system on one machine (`corral_stack::Stack`): collect with scripted
//! operators until the plan is met, then print a summary.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use corral_bot::BotReport;
use corral_coordinator::{OperatorEntry, Progress};
use corral_stack::{BotSpec, Stack, StackOptions, parse_profiles, plan_for, task_mix};
use corral_wire::quantile::duration_quantile;

use crate::role_args::UpArgs;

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

    let keys = corral_wire::auth::EmbeddedKeys::generate().context("while making keys")?;
    // The run's coordinator key lives only in memory; its public half goes beside the dataset,
    // so the dataset can be verified against it later.
    let keys_file = record_coordinator_key(&args.out, &keys.coordinator.public())?;

    // Embedded operators: a per-run token each, registered only as its salted hash.
    let mut options = StackOptions::new(args.out.clone(), plan);
    let profile_of = |i: usize| profiles[i % profiles.len()];
    for i in 0..args.operators {
        let id = format!("op{}", i + 1);
        let token = random_token(i);
        // The registry's label is the profile's proficiency, so the dataset's tag says how the
        // operator actually drove.
        let profile = profile_of(i as usize);
        options.operators.push(OperatorEntry::with_token(
            &id,
            &token,
            profile.proficiency.as_str(),
        )?);
        options.bots.push(BotSpec {
            operator_id: id,
            token,
            profile,
            seed: u64::from(i) + 1,
            episodes: Some(args.episodes),
        });
    }
    options.listen = Some(endpoint);
    options.keys = Some(keys);
    options.episodes_per_session = args.episodes;
    options.lockstep = args.lockstep;
    options.workers = (1..=args.workers).map(|i| format!("worker-{i}")).collect();
    options.capacity = args.capacity;
    let mut stack = Stack::start(options).await?;

    let deadline = Duration::from_secs(args.timeout_s);
    let mut reports = Vec::new();
    let mut failures = Vec::new();
    // Collection ends when the plan is met (the operators are stopped then), or when every
    // operator stopped on its own and what they recorded is counted.
    let plan_met = {
        let mut rx = stack.progress.clone();
        let stop_bots = stack.bots_stop();
        tokio::spawn(async move {
            if rx.wait_for(|p| p.plan_complete).await.is_ok() {
                eprintln!("corral up: the plan is met");
                stop_bots.cancel();
            }
        })
    };
    let mut progress_rx = stack.progress.clone();
    let bots = stack.take_bots();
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
    // Any role of the stack failing stops the whole stack with its error at once (e.g. `--out`
    // is not a dataset, a worker cannot spool) instead of waiting out the deadline; the stop
    // below returns that error.
    let timed_out = tokio::select! {
        finished = tokio::time::timeout(deadline, collect) => finished.is_err(),
        () = stack.failed() => false,
    };
    plan_met.abort();
    let report = stack.stop().await?;

    println!(
        "corral up: collected in {:.1} s",
        started.elapsed().as_secs_f64()
    );
    for r in &reports {
        println!("  {}", bot_line(r));
    }
    for (i, r) in report.workers.iter().enumerate() {
        println!(
            "  worker-{}: {} sessions, {} episodes committed, {} undelivered",
            i + 1,
            r.sessions,
            r.episodes_committed,
            r.episodes_undelivered
        );
    }
    print_progress(&report.progress);
    let archived = &report.archiver;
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
        fmt(duration_quantile(&rtt, 0.5)),
        fmt(duration_quantile(&rtt, 0.99)),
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
