//! `corral bench sim`: session density — how many concurrent sessions one worker process
//! sustains at the control rate, each with one 96 × 96 RGB camera, with fewer than 0.1 % of
//! its ticks missing their deadline.
//!
//! Sessions are scheduled the way the worker schedules them (`corral-worker`'s `session.rs`):
//! each is a task on this process's multi-threaded tokio runtime (one thread per core), ticking
//! with `tokio::time::interval` (missed ticks skipped), and on every tick it asks an expert
//! scripted operator for a command, steps the environment (physics), renders the camera
//! (render: rasterising and PNG compression, as `Env::render` does both), and builds and
//! wire-encodes the observation the worker would publish plus the step record it would keep
//! (encode). At an episode's end it builds a fresh environment and resets it, as the worker
//! does (reported apart, per episode boundary; it counts in that tick's work). No network is
//! involved: what is measured is the simulation host alone. Session
//! start times are spread evenly over one period, as real sessions start at arbitrary times.
//!
//! **Deadline miss.** Tick `k` of a session is due at `t0 + k·P` (`P` = 1 / rate). A tick
//! misses its deadline when it starts more than one period after it was due
//! (`start − due > P`), or when its work takes longer than one period (`work > P`); a tick the
//! interval skipped because the session fell behind (it never ran) is a miss too. The miss rate
//! is misses / ticks due, over the measured window (after a warm-up of
//! [`WARMUP`]).
//!
//! The session count ramps up by doubling until the miss rate reaches 0.1 % (or
//! `--max-sessions`), then bisects between the last count that held and the first that did
//! not. A count that misses is measured once more before it counts as failed, and both runs are
//! printed: at 0.1 % a single stall of the whole process for two periods (another process
//! taking the cores for 40 ms) fails any count, and a shared machine has such stalls; a count
//! the host really cannot sustain fails both times. The largest count that held is compared
//! with the target of 100 sessions per worker.

use std::time::Duration;

use crate::Context;
use corral_sim::scripted::ScriptedOperator;
use corral_sim::{CameraOptions, EnvConfig, EnvOptions};
use corral_wire::Message;
use corral_wire::record::{Step, StepTimes};
use corral_wire::worker_to_teleop::Observation;
use tokio::time::{Instant, MissedTickBehavior};

/// Arguments of `corral bench sim`.
#[derive(Debug, clap::Args)]
pub struct SimArgs {
    /// Task to simulate. Default: `lift` on `franka` if the simulator has it, else the
    /// pendulum swing-up.
    #[arg(long)]
    pub task: Option<String>,
    /// Embodiment. Default: the task's default robot.
    #[arg(long)]
    pub embodiment: Option<String>,
    /// Control rate, Hz. Default: the environment's own.
    #[arg(long)]
    pub rate: Option<f64>,
    /// Measured seconds per session count (after the warm-up).
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    /// Most sessions to try.
    #[arg(long, default_value_t = 400)]
    pub max_sessions: usize,
}

/// Ticks before the measured window, per session.
pub const WARMUP: Duration = Duration::from_millis(500);
/// Largest miss rate a session count may have to count as sustained.
pub const MAX_MISS_RATE: f64 = 0.001;
/// Sessions per worker the design aims for.
pub const TARGET_SESSIONS: usize = 100;

/// Per-tick costs of one phase, µs.
#[derive(Debug, Clone, Copy, Default)]
struct Cost {
    mean: f64,
    p99: f64,
}

fn cost(mut v: Vec<u32>) -> Cost {
    if v.is_empty() {
        return Cost::default();
    }
    v.sort_unstable();
    let mean = v.iter().map(|&x| f64::from(x)).sum::<f64>() / v.len() as f64;
    let rank = ((0.99 * v.len() as f64).ceil() as usize).clamp(1, v.len());
    Cost {
        mean,
        p99: f64::from(v[rank - 1]),
    }
}

/// What one session measured over the window.
#[derive(Debug, Default)]
struct SessionStats {
    /// Ticks due in the window.
    due: u64,
    /// Ticks that ran in the window.
    ran: u64,
    /// Ran but started more than one period late.
    late: u64,
    /// Ran but took longer than one period.
    overrun: u64,
    /// Ran and was late, overran, or both.
    missed: u64,
    /// Per-tick µs.
    physics: Vec<u32>,
    render: Vec<u32>,
    encode: Vec<u32>,
    /// Per episode boundary: rebuilding and resetting the environment, µs (the worker builds a
    /// fresh environment for every episode).
    reset: Vec<u32>,
}

/// One session count's result.
#[derive(Debug)]
struct Trial {
    sessions: usize,
    ticks_due: u64,
    misses: u64,
    late: u64,
    overrun: u64,
    skipped: u64,
    physics: Cost,
    render: Cost,
    encode: Cost,
    reset: Cost,
    /// Longest episode-boundary rebuild + reset, µs.
    reset_max: u32,
    /// Episode boundaries in the window.
    reset_n: usize,
    total_mean: f64,
}

impl Trial {
    fn miss_rate(&self) -> f64 {
        self.misses as f64 / self.ticks_due.max(1) as f64
    }

    fn held(&self) -> bool {
        self.miss_rate() < MAX_MISS_RATE
    }
}

fn us(d: Duration) -> u32 {
    u32::try_from(d.as_micros()).unwrap_or(u32::MAX)
}

/// The environment the benchmark runs, with one 96 × 96 RGB camera.
fn bench_config(args: &SimArgs) -> crate::Result<EnvConfig> {
    let (task, embodiment) = match (&args.task, &args.embodiment) {
        (Some(t), e) => (t.clone(), e.clone().unwrap_or_default()),
        (None, Some(_)) => bail!("--embodiment needs --task"),
        (None, None) => {
            let lift = corral_sim::embodiments_for("lift")
                .is_some_and(|e| e.iter().any(|e| e == "franka"))
                && corral_sim::expert_for(&EnvConfig::on("lift", "franka")).is_ok();
            if lift {
                ("lift".to_string(), "franka".to_string())
            } else {
                (corral_sim::PENDULUM_SWINGUP.to_string(), String::new())
            }
        }
    };
    Ok(EnvConfig {
        task_id: task,
        embodiment,
        options: EnvOptions {
            cameras: CameraOptions {
                width: 96,
                height: 96,
                depth: false,
            },
            ..EnvOptions::default()
        },
    })
}

/// One session: ticks from `start` until `end` (due times), measured from `measure_from`.
/// `env` and `op` are built before the clock starts, as a worker builds a session's
/// environment before it confirms the session.
async fn session(
    config: EnvConfig,
    (mut env, mut op): (Box<dyn corral_sim::Env>, ScriptedOperator),
    seed: u64,
    period: Duration,
    start: Instant,
    measure_from: Instant,
    end: Instant,
) -> crate::Result<SessionStats> {
    let camera = env
        .spec()
        .cameras
        .first()
        .cloned()
        .context("the environment has no camera")?;
    let mut episode = seed;
    op.reset(episode);
    let mut observed = env.reset(episode);
    let mut stats = SessionStats::default();
    let mut ticker = tokio::time::interval_at(start, period);
    ticker.set_missed_tick_behavior(MissedTickBehavior::Skip);
    let mut step_index = 0u32;
    loop {
        let due = ticker.tick().await;
        if due >= end {
            break;
        }
        let started = Instant::now();
        let t0 = std::time::Instant::now();
        let action = op.act(&observed);
        let result = env.step(Some(&action))?;
        let t1 = std::time::Instant::now();
        let image = env.render(&camera)?;
        let t2 = std::time::Instant::now();
        let obs = Observation {
            session_id: "bench".into(),
            episode_id: "bench-e000".into(),
            step: step_index + 1,
            last_action_seq: Some(u64::from(step_index)),
            episode_time_s: result.observed.sim_time_s,
            worker_wall_ns: corral_wire::unix_now_ns(),
            state: result.observed.state.clone(),
            gripper: result.observed.gripper,
            image: Some(image.clone()),
            reward: result.reward,
            success: result.success,
            done: result.done(),
            objects: result.observed.objects.clone(),
        };
        let bytes = corral_wire::encode(&Message::Observation(obs))?;
        let step = Step {
            episode_id: "bench-e000".into(),
            task_id: config.task_id.clone(),
            index: step_index,
            times: StepTimes {
                sim_time_s: result.observed.sim_time_s,
                worker_wall_ns: corral_wire::unix_now_ns(),
                operator_sent_ns: None,
                worker_received_ns: None,
            },
            state: observed.state.clone(),
            gripper: observed.gripper,
            action_commanded: Some(action),
            action_seq: Some(u64::from(step_index)),
            action_executed: result.executed.clone(),
            reward: result.reward,
            success: result.success,
            images: vec![image],
            objects: observed.objects.clone(),
        };
        std::hint::black_box((&bytes, &step));
        let t3 = std::time::Instant::now();
        step_index += 1;
        let mut reset = None;
        if result.done() {
            // As the worker does between episodes: a fresh environment, reset with the next
            // seed (on the runtime thread, like everything else of a session).
            let r0 = std::time::Instant::now();
            episode += 1;
            env = corral_sim::build_env(&config)?;
            op.reset(episode);
            observed = env.reset(episode);
            step_index = 0;
            reset = Some(us(r0.elapsed()));
        } else {
            observed = result.observed;
        }
        if due >= measure_from {
            stats.ran += 1;
            let late = started.saturating_duration_since(due) > period;
            let overran = t3 - t0 > period;
            stats.late += u64::from(late);
            stats.overrun += u64::from(overran);
            stats.missed += u64::from(late || overran);
            stats.physics.push(us(t1 - t0));
            stats.render.push(us(t2 - t1));
            stats.encode.push(us(t3 - t2));
            stats.reset.extend(reset);
        }
        // Let the other sessions run even when this one is behind (the interval returns at
        // once then).
        tokio::task::yield_now().await;
    }
    // Ticks due in the window: those at or after `measure_from` and before `end`.
    let first = measure_from.saturating_duration_since(start);
    let k_first = first.as_nanos().div_ceil(period.as_nanos().max(1));
    let k_end = end
        .saturating_duration_since(start)
        .as_nanos()
        .div_ceil(period.as_nanos().max(1));
    stats.due = u64::try_from(k_end.saturating_sub(k_first)).unwrap_or(u64::MAX);
    Ok(stats)
}

async fn trial(
    config: &EnvConfig,
    sessions: usize,
    period: Duration,
    seconds: f64,
) -> crate::Result<Trial> {
    // Every session's environment and operator first, before the clock starts.
    let mut built = Vec::with_capacity(sessions);
    for i in 0..sessions {
        built.push((
            corral_sim::build_env(config)?,
            ScriptedOperator::expert(config, i as u64 + 1)?,
        ));
    }
    let t0 = Instant::now() + Duration::from_millis(50);
    let measure_from = t0 + WARMUP;
    let end = measure_from + Duration::from_secs_f64(seconds);
    let mut handles = Vec::with_capacity(sessions);
    for (i, pair) in built.into_iter().enumerate() {
        // Starts spread evenly over one period.
        let offset = period.mul_f64(i as f64 / sessions as f64);
        handles.push(tokio::spawn(session(
            config.clone(),
            pair,
            i as u64 + 1,
            period,
            t0 + offset,
            measure_from,
            end,
        )));
    }
    let mut all = SessionStats::default();
    for h in handles {
        let s = h.await.context("session task")??;
        all.due += s.due;
        all.ran += s.ran;
        all.late += s.late;
        all.overrun += s.overrun;
        all.missed += s.missed;
        all.physics.extend(s.physics);
        all.render.extend(s.render);
        all.encode.extend(s.encode);
        all.reset.extend(s.reset);
    }
    let skipped = all.due.saturating_sub(all.ran);
    // Ticks, not reasons: a tick both late and overrunning is one miss.
    let misses = all.missed + skipped;
    let totals: Vec<f64> = all
        .physics
        .iter()
        .zip(&all.render)
        .zip(&all.encode)
        .map(|((a, b), c)| f64::from(*a) + f64::from(*b) + f64::from(*c))
        .collect();
    let total_mean = totals.iter().sum::<f64>() / totals.len().max(1) as f64;
    Ok(Trial {
        sessions,
        ticks_due: all.due,
        misses,
        late: all.late,
        overrun: all.overrun,
        skipped,
        physics: cost(all.physics),
        render: cost(all.render),
        encode: cost(all.encode),
        reset_max: all.reset.iter().copied().max().unwrap_or(0),
        reset_n: all.reset.len(),
        reset: cost(all.reset),
        total_mean,
    })
}

fn print_header() {
    println!(
        "{:>8} {:>9} {:>7} {:>6} {:>7} {:>7} {:>9} {:>17} {:>17} {:>17} {:>28}",
        "sessions",
        "ticks",
        "misses",
        "late",
        "overrun",
        "skipped",
        "miss %",
        "physics µs mean/p99",
        "render µs mean/p99",
        "encode µs mean/p99",
        "episode reset µs mean/max"
    );
}

fn print_trial(t: &Trial) {
    let c = |c: Cost| format!("{:.0}/{:.0}", c.mean, c.p99);
    println!(
        "{:>8} {:>9} {:>7} {:>6} {:>7} {:>7} {:>8.3}% {:>19} {:>18} {:>18} {:>29}",
        t.sessions,
        t.ticks_due,
        t.misses,
        t.late,
        t.overrun,
        t.skipped,
        100.0 * t.miss_rate(),
        c(t.physics),
        c(t.render),
        c(t.encode),
        format!("{:.0}/{} (n {})", t.reset.mean, t.reset_max, t.reset_n)
    );
}

pub async fn run(args: SimArgs) -> crate::Result<()> {
    if !(args.seconds.is_finite() && args.seconds > 0.0) {
        bail!("--seconds must be positive, got {}", args.seconds);
    }
    if args.max_sessions == 0 {
        bail!("--max-sessions must be at least 1");
    }
    let config = bench_config(&args)?;
    let env = corral_sim::build_env(&config).with_context(|| {
        format!(
            "while building {} on {:?}",
            config.task_id, config.embodiment
        )
    })?;
    let spec = env.spec().clone();
    drop(env);
    let rate = args.rate.unwrap_or(spec.control_rate_hz);
    if !(rate.is_finite() && rate > 0.0 && rate <= 10_000.0) {
        bail!("--rate must be in (0, 10000] Hz, got {rate}");
    }
    let period = Duration::from_secs_f64(1.0 / rate);
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    println!(
        "corral bench sim: {} on {}, {rate} Hz (period {:.1} ms), camera `{}` 96×96 RGB PNG, {} s per count after {} ms warm-up, {cores} cores; a miss = a tick started > 1 period late, taking > 1 period, or skipped",
        spec.task_id,
        spec.embodiment,
        period.as_secs_f64() * 1e3,
        spec.cameras.first().map_or("-", String::as_str),
        args.seconds,
        WARMUP.as_millis()
    );
    print_header();
    let mut best: Option<Trial> = None;
    let mut first_bad: Option<usize> = None;
    let mut n = 1usize;
    // One count: a second run when the first misses (see the module docs).
    let measure = |n: usize| {
        let config = config.clone();
        async move {
            let t = trial(&config, n, period, args.seconds).await?;
            print_trial(&t);
            if t.held() {
                return Ok::<_, crate::BenchError>(t);
            }
            let again = trial(&config, n, period, args.seconds).await?;
            print_trial(&again);
            Ok(again)
        }
    };
    // Ramp: double while it holds.
    loop {
        let t = measure(n).await?;
        if t.held() {
            best = Some(t);
            if n >= args.max_sessions {
                break;
            }
            n = (n * 2).min(args.max_sessions);
        } else {
            first_bad = Some(n);
            break;
        }
    }
    // Bisect between the last count that held and the first that did not, to within 5 %.
    if let Some(mut bad) = first_bad {
        let mut good = best.as_ref().map_or(0, |t| t.sessions);
        while bad - good > (good / 20).max(1) {
            let mid = good + (bad - good) / 2;
            let t = measure(mid).await?;
            if t.held() {
                good = mid;
                best = Some(t);
            } else {
                bad = mid;
            }
        }
    }
    match &best {
        Some(t) => {
            let capacity = cores as f64 * 1e6 / (rate * t.total_mean.max(1.0));
            println!(
                "largest session count with miss rate < {:.1} %: {} (target {TARGET_SESSIONS}: {}); per-tick work {:.0} µs mean → CPU bound ≈ {capacity:.0} sessions on {cores} cores{}",
                100.0 * MAX_MISS_RATE,
                t.sessions,
                if t.sessions >= TARGET_SESSIONS {
                    "met"
                } else {
                    "NOT met"
                },
                t.total_mean,
                if t.sessions >= args.max_sessions {
                    " (stopped at --max-sessions)"
                } else {
                    ""
                }
            );
        }
        None => println!(
            "not even one session holds {rate} Hz with miss rate < {:.1} % (target {TARGET_SESSIONS})",
            100.0 * MAX_MISS_RATE
        ),
    }
    Ok(())
}
