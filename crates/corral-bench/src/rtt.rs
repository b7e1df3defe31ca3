//! `corral bench rtt`: corral's teleop round trip against raw Zenoh, measured in one run on the
//! same router, so the ratio is what corral adds.

use std::time::Duration;

use crate::Context;
use corral_bot::BotConfig;
use corral_bus::{Bus, BusConfig};
use corral_coordinator::OperatorEntry;
use corral_wire::Message;
use corral_wire::quantile::duration_quantile;
use corral_wire::teleop_to_worker::Action;
use corral_wire::worker_to_teleop::Observation;

/// Steps at the start of an episode reported apart: the previous episode is being delivered to
/// the archiver then, on the same two cores.
const EPISODE_START_STEPS: u32 = 5;

/// `corral bench rtt`: each of `tasks` (every task when empty) in turn, `samples` round trips
/// each.
pub async fn run(samples: usize, tasks: Vec<String>) -> crate::Result<()> {
    let tasks: Vec<String> = if tasks.is_empty() {
        corral_sim::tasks().iter().map(|t| t.to_string()).collect()
    } else {
        tasks
    };
    for task in &tasks {
        rtt(samples, task).await?;
    }
    Ok(())
}

/// What authentication costs per message, measured on `action` (an action of the task):
/// sealing it (the client), verifying it (the worker), and checking a session grant (the
/// worker, once per session). Medians over `n` runs each, µs.
fn auth_cost(action: &Message, n: usize) -> crate::Result<(f64, f64, f64)> {
    use corral_wire::auth;
    let key = [7u8; 32];
    let median = |mut v: Vec<Duration>| {
        v.sort();
        duration_quantile(&v, 0.5).map_or(f64::NAN, |d| d.as_secs_f64() * 1e6)
    };
    let mut sealed = action.clone();
    let mut seal = Vec::with_capacity(n);
    let mut verify = Vec::with_capacity(n);
    for _ in 0..n {
        let t = std::time::Instant::now();
        let bytes = auth::seal(&mut sealed, &key)?;
        seal.push(t.elapsed());
        // The worker's side: decode is done anyway; the cost is the check.
        let received = corral_wire::decode(&bytes)?;
        let t = std::time::Instant::now();
        auth::verify(&received, &key)?;
        verify.push(t.elapsed());
    }
    let signer = auth::SigningKey::from_seed([1; 32]);
    let grant = signer.sign_grant(auth::SessionGrant {
        operator_id: "bench".into(),
        proficiency: "better".into(),
        session_id: "s1765728000000-1".into(),
        worker_id: "bench-worker".into(),
        task_id: "pendulum-swingup".into(),
        embodiment: "pendulum".into(),
        seed_base: 1,
        max_episodes: 4,
        lockstep: true,
        control_rate_hz: 20.0,
        limits: corral_wire::coordinator_to_worker::SessionLimits::NONE,
        env_options_hash: auth::hash(b""),
        capability_hash: auth::hash(&key),
        event_key_hash: auth::hash(&key),
        archiver_key: signer.public(),
        worker_key: signer.public(),
        issued_at_ns: 0,
        expires_at_ns: u64::MAX,
    })?;
    let mut check = Vec::with_capacity(n / 10 + 1);
    for _ in 0..n / 10 + 1 {
        let t = std::time::Instant::now();
        grant.verify(&signer.public())?;
        check.push(t.elapsed());
    }
    Ok((median(seal), median(verify), median(check)))
}

/// Encoded sizes of one action and one observation of `task`, as the worker would send them.
pub(crate) fn payload_sizes(task: &str) -> crate::Result<(usize, usize)> {
    let (action, obs) = sample_messages(task)?;
    Ok((
        corral_wire::encode(&action)?.len(),
        corral_wire::encode(&obs)?.len(),
    ))
}

/// One action and one observation of `task`, as client and worker would send them.
fn sample_messages(task: &str) -> crate::Result<(Message, Message)> {
    let mut env = corral_sim::make_env(task)?;
    let observed = env.reset(1);
    let spec = env.spec().clone();
    let image = match spec.cameras.first() {
        Some(cam) => Some(env.render(cam)?),
        None => None,
    };
    let mut bot =
        corral_sim::scripted::ScriptedOperator::expert(&corral_sim::EnvConfig::new(task), 1)?;
    let action = Message::Action(Action {
        session_id: "s1765728000000-1".into(),
        episode_id: "s1765728000000-1-e000".into(),
        operator_id: "bench".into(),
        seq: 1,
        sent_at_ns: corral_wire::unix_now_ns(),
        payload: bot.act(&observed),
        mac: [0; 32],
    });
    let obs = Message::Observation(Observation {
        session_id: "s1765728000000-1".into(),
        episode_id: "s1765728000000-1-e000".into(),
        step: 1,
        last_action_seq: Some(1),
        episode_time_s: observed.sim_time_s,
        worker_wall_ns: corral_wire::unix_now_ns(),
        state: observed.state,
        gripper: observed.gripper,
        image,
        reward: 0.0,
        success: false,
        done: false,
        objects: observed.objects,
    });
    Ok((action, obs))
}

async fn rtt(samples: usize, task: &str) -> crate::Result<()> {
    let samples = samples.max(10);
    let (action_bytes, obs_bytes) = payload_sizes(task)?;
    let (seal, verify, grant) = auth_cost(&sample_messages(task)?.0, 10_000)?;
    let endpoint = corral_bus::free_tcp_endpoint()?;
    let router = Bus::open(&BusConfig::router(vec![endpoint.clone()])).await?;
    let client = || BusConfig::client(vec![endpoint.clone()]);
    println!(
        "corral bench rtt: task {task}, action {action_bytes} B, observation {obs_bytes} B, {samples} samples each, both through one local router"
    );

    // 1. Raw Zenoh: two sessions, the same payload sizes and QoS, no corral on either side.
    let a = Bus::open(&client()).await?;
    let b = Bus::open(&client()).await?;
    let warmup = (samples / 10).max(20);
    let mut raw =
        corral_bus::bench::raw_ping_pong(&a, &b, action_bytes, obs_bytes, samples + warmup)
            .await
            .context("raw zenoh ping-pong")?;
    raw.drain(..warmup);
    a.close().await;
    b.close().await;

    // 2. corral: a scripted operator in lockstep; each round trip is action published →
    // worker validates and applies it in one physics step, renders, publishes → observation
    // received by the operator.
    let dir = crate::tempdir()?;
    let plan = corral_stack::plan_for(&corral_stack::task_mix(&[task.to_string()])?, 1_000_000)?;
    let mut options = corral_stack::StackOptions::new(dir.clone(), plan);
    options.operators = vec![OperatorEntry::with_token("bench", "bench", "better")?];
    options.episodes_per_session = 4;
    options.lockstep = true;
    // The benchmark re-joins for as long as it needs samples: no fatigue limits.
    options.limits = corral_coordinator::LimitsConfig::UNLIMITED;
    options.workers = vec!["bench-worker".into()];
    options.capacity = 1;
    options.connect = Some(endpoint.clone());
    let stack = corral_stack::Stack::start(options).await?;
    // Episodes end early when the task succeeds: keep collecting until there are enough
    // round trips.
    let mut corral = Vec::new();
    let mut steps = Vec::new();
    let collected = async {
        while corral.len() < samples + warmup {
            let mut bcfg = BotConfig::new("bench", "bench", client());
            bcfg.episodes = Some(4);
            let report = corral_bot::run_bot(bcfg, std::future::pending())
                .await
                .context("bench operator")?;
            corral.extend(report.rtt);
            steps.extend(report.rtt_steps);
        }
        Ok::<_, crate::BenchError>(())
    };
    // A role failing stops the stack; `stop` returns its error.
    let collected = tokio::select! {
        done = collected => done,
        () = stack.failed() => Ok(()),
    };
    // The worker first: it reports its last episodes to the coordinator before that stops.
    let stopped = stack.stop().await;
    router.close().await;
    let _ = std::fs::remove_dir_all(&dir);
    stopped?;
    collected?;

    // The first round trips in time order are the warm-up, as for raw Zenoh.
    corral.drain(..warmup);
    steps.drain(..warmup);
    let mut by_phase: [Vec<Duration>; 2] = [Vec::new(), Vec::new()];
    for (d, s) in corral.iter().zip(&steps).take(samples) {
        by_phase[usize::from(*s > EPISODE_START_STEPS)].push(*d);
    }
    for v in &mut by_phase {
        v.sort();
    }
    corral.truncate(samples);
    raw.truncate(samples);
    corral.sort();
    raw.sort();
    let stat = |v: &[Duration], q: f64| {
        duration_quantile(v, q).map_or(f64::NAN, |d| d.as_secs_f64() * 1e6)
    };
    let (r50, r99, c50, c99) = (
        stat(&raw, 0.5),
        stat(&raw, 0.99),
        stat(&corral, 0.5),
        stat(&corral, 0.99),
    );
    println!("{:<34} {:>10} {:>10} {:>8}", "", "p50 µs", "p99 µs", "n");
    println!(
        "{:<34} {:>10.0} {:>10.0} {:>8}",
        "raw zenoh ping-pong",
        r50,
        r99,
        raw.len()
    );
    println!(
        "{:<34} {:>10.0} {:>10.0} {:>8}",
        "corral action→step→observation",
        c50,
        c99,
        corral.len()
    );
    println!(
        "ratio corral/raw: p50 {:.2}× (target ≤ 1.5×), p99 {:.2}× (target ≤ 2×)",
        c50 / r50,
        c99 / r99
    );
    println!(
        "authentication, measured on this task's action in this run: seal (client) p50 {seal:.2} µs + verify (worker) p50 {verify:.2} µs = {:.2} µs per action (target ≤ 5 µs); session grant check p50 {grant:.1} µs, once per session",
        seal + verify
    );
    println!(
        "  corral by phase: first {EPISODE_START_STEPS} steps of an episode p50 {:.0} p99 {:.0} µs (n {}); later steps p50 {:.0} p99 {:.0} µs (n {})",
        stat(&by_phase[0], 0.5),
        stat(&by_phase[0], 0.99),
        by_phase[0].len(),
        stat(&by_phase[1], 0.5),
        stat(&by_phase[1], 0.99),
        by_phase[1].len(),
    );
    Ok(())
}
