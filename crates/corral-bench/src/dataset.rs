//! `corral bench dataset`: how fast the dataset takes, merges and scans episodes, each figure
//! next to a baseline measured in the same run on the same machine and the same bytes.
//!
//! * **ingest**: episodes with one 96×96 RGB frame per step, rendered by the pendulum simulator
//!   (real PNG compressibility), committed one by one through `DatasetWriter::commit` (durable:
//!   fsync + manifest per commit, as the archiver does it), against a raw sequential write of the
//!   same number of bytes with one fsync per episode, and against a naive JSON file per episode
//!   (frames decoded, as number arrays) on a few episodes.
//! * **merge**: `corral_dataset::merge::merge` of the two halves of the ingested data, against
//!   `std::fs::copy` of the same shard files.
//! * **scan**: the validation gate and statistics over every episode (a full read), against the
//!   PyPI `mcap` reader iterating the same files' messages in Python.
//! * **verify**: `corral dataset verify` of every episode's provenance (signatures, tags, content
//!   hash; each episode is committed with the provenance the archiver stores), against the
//!   read + gate part of the scan (what `corral dataset validate` does).
//!
//! Everything is written under a temporary directory that is removed at the end.

use std::fs::File;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use crate::Context;
use corral_dataset::{DatasetWriter, WriterOptions};
use corral_wire::record::{
    CameraImage, EpisodeMeta, EpisodeOutcome, ImageEncoding, RobotState, Step, StepTimes,
};
use corral_wire::teleop_to_worker::ActionPayload;
use corral_wire::worker_to_archiver::EpisodeRecord;

/// Targets the summary checks.
const TARGET_INGEST_STEPS_PER_S: f64 = 20_000.0;
const TARGET_BYTES_PER_STEP: f64 = 7_000.0;
const TARGET_MERGE_VS_COPY: f64 = 0.5;
const TARGET_SCAN_VS_PYTHON: f64 = 10.0;
const TARGET_VERIFY_VS_VALIDATE: f64 = 0.5;
/// The naive JSON-per-episode design this format replaced, for context.
const NAIVE_REFERENCE: &str = "~44 steps/s at ~145 KB/step";
/// Episodes the naive baseline writes (it is ~30× larger per step, so a few suffice).
const NAIVE_EPISODES: usize = 4;

/// One line of the final summary.
struct Row {
    figure: String,
    value: String,
    target: String,
    verdict: &'static str,
}

/// The bench's site keys: coordinator seed 1, worker 2, archiver 3.
fn bench_key(seed: u8) -> corral_wire::auth::SigningKey {
    corral_wire::auth::SigningKey::from_seed([seed; 32])
}

/// The `provenance` tag the archiver would store for `episode`: a grant of its session for its
/// tags, the worker's statement, the worker's key list and the receipt.
fn bench_provenance(episode: &EpisodeRecord) -> crate::Result<String> {
    use corral_wire::auth::{CommitReceipt, SessionGrant, parse_key};
    use corral_wire::provenance::{EpisodeStatement, WorkerKey, WorkerKeyList, episode_index};
    let m = &episode.meta;
    let (coordinator, worker, archiver) = (bench_key(1), bench_key(2), bench_key(3));
    let index = episode_index(&m.session_id, &m.episode_id)
        .with_context(|| format!("{} is not an episode id of {}", m.episode_id, m.session_id))?;
    let grant = coordinator.sign_grant(SessionGrant {
        operator_id: m.operator_id.clone(),
        proficiency: m.proficiency.clone(),
        session_id: m.session_id.clone(),
        worker_id: m.worker_id.clone(),
        task_id: m.task_id.clone(),
        embodiment: m.embodiment.clone(),
        seed_base: m.seed.wrapping_sub(u64::from(index)),
        max_episodes: index + 1,
        lockstep: m.lockstep,
        control_rate_hz: m.control_rate_hz,
        limits: corral_wire::coordinator_to_worker::SessionLimits::NONE,
        env_options_hash: [0; 32],
        capability_hash: [0; 32],
        event_key_hash: [0; 32],
        archiver_key: archiver.public(),
        worker_key: worker.public(),
        issued_at_ns: m.started_at_ns,
        expires_at_ns: m.started_at_ns,
    })?;
    let hash = parse_key(&corral_dataset::content_hash(episode)).context("content hash")?;
    let provenance = corral_dataset::provenance::Provenance {
        statement: worker.sign_statement(EpisodeStatement {
            episode_id: m.episode_id.clone(),
            episode_index: index,
            worker_id: m.worker_id.clone(),
            content_hash: hash,
            grant,
            signed_at_ns: m.ended_at_ns,
        })?,
        worker_keys: coordinator.sign_statement(WorkerKeyList {
            issued_at_ns: m.started_at_ns,
            keys: vec![WorkerKey {
                worker_id: m.worker_id.clone(),
                key: worker.public(),
                valid_from_ns: 0,
                valid_until_ns: None,
                bound_by: "bench".into(),
            }],
        })?,
        rotations: vec![],
        receipt: archiver.sign_receipt(CommitReceipt::of(m, hash, false, m.ended_at_ns))?,
    };
    Ok(provenance.to_tag())
}

fn verdict(pass: bool) -> &'static str {
    if pass { "pass" } else { "MISS" }
}

fn mb_per_s(bytes: u64, elapsed: Duration) -> f64 {
    // Display only.
    #[allow(clippy::cast_precision_loss)]
    let mb = bytes as f64 / 1e6;
    mb / elapsed.as_secs_f64().max(1e-9)
}

fn per_s(count: usize, elapsed: Duration) -> f64 {
    // Display only.
    #[allow(clippy::cast_precision_loss)]
    let n = count as f64;
    n / elapsed.as_secs_f64().max(1e-9)
}

fn dir_bytes(dir: &Path) -> crate::Result<u64> {
    let mut total = 0;
    for entry in
        std::fs::read_dir(dir).with_context(|| format!("while listing {}", dir.display()))?
    {
        let entry = entry.with_context(|| format!("while listing {}", dir.display()))?;
        total += entry.metadata().map(|m| m.len()).unwrap_or(0);
    }
    Ok(total)
}

fn shard_files(dir: &Path) -> crate::Result<Vec<PathBuf>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("while listing {}", dir.display()))?
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    files.sort();
    Ok(files)
}

/// Simulates one pendulum episode of `steps` steps under a smooth torque, with the front camera
/// rendered on every step. Resets (new seed) if the simulator ends the episode early.
fn simulate(index: usize, steps: usize) -> crate::Result<EpisodeRecord> {
    let task = corral_sim::PENDULUM_SWINGUP;
    let mut env = corral_sim::make_env(task).context("while creating the simulator")?;
    let spec = env.spec().clone();
    let camera = spec
        .cameras
        .first()
        .cloned()
        .unwrap_or_else(|| "front".into());
    let mut seed = index as u64;
    let mut observed = env.reset(seed);
    let start_ns: u64 = 1_765_000_000_000_000_000 + index as u64 * 60_000_000_000;
    // Display/synthetic clock: 1 / rate seconds per step.
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
    let period_ns = (1e9 / spec.control_rate_hz) as u64;
    let session = format!("bench{index:05}");
    let episode_id = format!("{session}-e000");
    let high = spec.action_space.high.first().copied().unwrap_or(1.0);
    let mut out = Vec::with_capacity(steps);
    for i in 0..steps {
        let frame = env.render(&camera).context("while rendering")?;
        // Index arithmetic far below 2^53.
        #[allow(clippy::cast_precision_loss)]
        let t = i as f64 / spec.control_rate_hz;
        let torque = high * 0.9 * (t * 2.1 + index as f64).sin();
        let action = ActionPayload::JointEfforts(vec![torque]);
        let result = env.step(Some(&action)).context("while stepping")?;
        let wall = start_ns + i as u64 * period_ns;
        out.push(Step {
            episode_id: episode_id.clone(),
            task_id: task.into(),
            index: u32::try_from(i).context("too many steps")?,
            times: StepTimes {
                // Continuous across the simulator's own resets (the pendulum stops at 200
                // steps), so the episode stays one valid episode of any length.
                #[allow(clippy::cast_precision_loss)]
                sim_time_s: (i + 1) as f64 / spec.control_rate_hz,
                worker_wall_ns: wall,
                operator_sent_ns: Some(wall.saturating_sub(4_000_000)),
                worker_received_ns: Some(wall.saturating_sub(1_000_000)),
            },
            state: RobotState {
                joint_positions: observed.state.joint_positions.clone(),
                joint_velocities: observed.state.joint_velocities.clone(),
                ee_pose: observed.state.ee_pose,
            },
            gripper: observed.gripper,
            action_commanded: Some(action),
            action_seq: Some(i as u64 + 1),
            action_executed: result.executed.clone(),
            reward: result.reward,
            success: result.success,
            images: vec![frame],
            objects: observed.objects.clone(),
        });
        observed = if result.done() {
            seed += 1_000_003;
            env.reset(seed)
        } else {
            result.observed
        };
    }
    let length = u32::try_from(steps).context("too many steps")?;
    Ok(EpisodeRecord {
        meta: EpisodeMeta {
            episode_id,
            task_id: task.into(),
            operator_id: format!("op-{}", index % 7),
            proficiency: "better".into(),
            embodiment: spec.embodiment.clone(),
            instruction: spec.instruction.clone(),
            control_rate_hz: spec.control_rate_hz,
            seed: index as u64,
            success: false,
            outcome: EpisodeOutcome::Truncated,
            length,
            started_at_ns: start_ns,
            ended_at_ns: start_ns + steps as u64 * period_ns,
            session_id: session,
            worker_id: "bench-worker".into(),
            software_version: corral_wire::SOFTWARE_VERSION.into(),
            joint_names: spec.joint_names.clone(),
            action_space: spec.action_space.clone(),
            env_config: String::new(),
            lockstep: false,
        },
        steps: out,
    })
}

/// Decodes an RGB8 PNG to its raw bytes.
fn decode_png(data: &[u8]) -> crate::Result<Vec<u8>> {
    let mut reader = png::Decoder::new(std::io::Cursor::new(data))
        .read_info()
        .context("while decoding a frame")?;
    let size = reader
        .output_buffer_size()
        .context("frame too large to decode")?;
    let mut buf = vec![0; size];
    let info = reader
        .next_frame(&mut buf)
        .context("while decoding a frame")?;
    buf.truncate(info.buffer_size());
    Ok(buf)
}

/// The naive design: one JSON file per episode, frames decoded to raw RGB and written as number
/// arrays; fsync per file. Returns (steps, bytes, time).
fn naive_json(dir: &Path, episodes: &[EpisodeRecord]) -> crate::Result<(usize, u64, Duration)> {
    std::fs::create_dir_all(dir).with_context(|| format!("while creating {}", dir.display()))?;
    // Decoding is the naive design's own input preparation (frames arrive raw there): not timed.
    let mut raw = Vec::with_capacity(episodes.len());
    for e in episodes {
        let mut e = e.clone();
        for s in &mut e.steps {
            for image in &mut s.images {
                image.data = decode_png(&image.data)?;
                image.encoding = ImageEncoding::RawRgb8;
            }
        }
        raw.push(e);
    }
    let (mut steps, mut bytes, mut elapsed) = (0, 0, Duration::ZERO);
    for e in &raw {
        let start = Instant::now();
        let json = serde_json::to_vec(e).context("while encoding JSON")?;
        let path = dir.join(format!("{}.json", e.meta.episode_id));
        let mut f =
            File::create(&path).with_context(|| format!("while creating {}", path.display()))?;
        f.write_all(&json)
            .and_then(|()| f.sync_all())
            .with_context(|| format!("while writing {}", path.display()))?;
        elapsed += start.elapsed();
        steps += e.steps.len();
        bytes += json.len() as u64;
    }
    Ok((steps, bytes, elapsed))
}

/// Writes `total` bytes sequentially in `chunks` equal parts, one fsync after each.
fn raw_write(path: &Path, total: u64, chunks: usize) -> crate::Result<Duration> {
    let chunk = usize::try_from(total / chunks.max(1) as u64)
        .unwrap_or(usize::MAX)
        .max(1);
    let buf: Vec<u8> = (0..chunk)
        .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
        .collect();
    let start = Instant::now();
    let mut f = File::create(path).with_context(|| format!("while creating {}", path.display()))?;
    let mut written = 0u64;
    while written < total {
        let n = (total - written).min(chunk as u64) as usize;
        f.write_all(&buf[..n])
            .and_then(|()| f.sync_data())
            .with_context(|| format!("while writing {}", path.display()))?;
        written += n as u64;
    }
    Ok(start.elapsed())
}

/// The PyPI `mcap` reader over `files`: (messages, seconds inside Python), or why it was
/// skipped.
fn python_scan(files: &[PathBuf]) -> Result<(u64, f64), String> {
    const SCRIPT: &str = r"import sys, time
from mcap.reader import make_reader
n = 0
t = time.perf_counter()
for p in sys.argv[1:]:
    with open(p, 'rb') as f:
        for _ in make_reader(f).iter_messages(log_time_order=False):
            n += 1
print(n, time.perf_counter() - t)
";
    let output = Command::new("python3")
        .arg("-c")
        .arg(SCRIPT)
        .args(files)
        .output()
        .map_err(|e| format!("python3 not runnable: {e}"))?;
    if !output.status.success() {
        let err = String::from_utf8_lossy(&output.stderr);
        let last = err.lines().last().unwrap_or("").to_owned();
        return Err(format!(
            "python3 mcap reader failed ({last}); install it with `python3 -m pip install 'mcap>=1.2,<2'`"
        ));
    }
    let text = String::from_utf8_lossy(&output.stdout);
    let mut parts = text.split_whitespace();
    let n = parts.next().and_then(|s| s.parse().ok());
    let t = parts.next().and_then(|s| s.parse().ok());
    match (n, t) {
        (Some(n), Some(t)) => Ok((n, t)),
        _ => Err(format!("unexpected output from python3: {text:?}")),
    }
}

/// Runs every part and prints the figures and the summary.
pub fn run(episodes: usize, steps_per_episode: usize) -> crate::Result<()> {
    crate::ensure!(
        episodes >= 2,
        "--episodes must be at least 2 (merge needs two datasets)"
    );
    crate::ensure!(
        steps_per_episode >= 1,
        "--steps-per-episode must be at least 1"
    );
    let tmp = std::env::temp_dir().join(format!(
        "corral-bench-dataset-{}-{}",
        std::process::id(),
        corral_wire::unix_now_ns()
    ));
    std::fs::create_dir_all(&tmp).with_context(|| format!("while creating {}", tmp.display()))?;
    let result = run_in(&tmp, episodes, steps_per_episode);
    let _ = std::fs::remove_dir_all(&tmp);
    result
}

fn run_in(tmp: &Path, episodes: usize, steps_per_episode: usize) -> crate::Result<()> {
    let total_steps = episodes * steps_per_episode;
    println!(
        "corral bench dataset: {episodes} episodes × {steps_per_episode} steps = {total_steps} steps, \
         one 96×96 RGB frame per step (pendulum simulator, PNG); scratch {}",
        tmp.display()
    );
    let mut rows = Vec::new();

    // --- ingest --------------------------------------------------------------------------
    let halves = [tmp.join("a"), tmp.join("b")];
    let mut writers = [
        DatasetWriter::create_or_open(&halves[0], WriterOptions::default())
            .context("while creating dataset a")?,
        DatasetWriter::create_or_open(&halves[1], WriterOptions::default())
            .context("while creating dataset b")?,
    ];
    let mut commit_time = Duration::ZERO;
    let mut frame_bytes = 0u64;
    let mut naive_sample = Vec::new();
    let mut sim_time = Duration::ZERO;
    for i in 0..episodes {
        let start = Instant::now();
        let episode = simulate(i, steps_per_episode)?;
        sim_time += start.elapsed();
        frame_bytes += episode
            .steps
            .iter()
            .flat_map(|s| &s.images)
            .map(|im: &CameraImage| im.data.len() as u64)
            .sum::<u64>();
        // Signed as a worker and the archiver sign it (not timed: the archiver signs on the
        // bus side).
        let tags = corral_dataset::CommitTags {
            provenance: Some(bench_provenance(&episode)?),
            ..corral_dataset::CommitTags::default()
        };
        let start = Instant::now();
        writers[i % 2]
            .commit_with(&episode, &tags)
            .with_context(|| format!("while committing episode {i}"))?;
        commit_time += start.elapsed();
        if naive_sample.len() < NAIVE_EPISODES {
            naive_sample.push(episode);
        }
    }
    let start = Instant::now();
    for w in writers {
        w.finish().context("while finishing a dataset")?;
    }
    commit_time += start.elapsed();
    let dataset_bytes = dir_bytes(&halves[0])? + dir_bytes(&halves[1])?;
    let ingest_rate = per_s(total_steps, commit_time);
    // Display only.
    #[allow(clippy::cast_precision_loss)]
    let bytes_per_step = dataset_bytes as f64 / total_steps as f64;
    #[allow(clippy::cast_precision_loss)]
    let frame_per_step = frame_bytes as f64 / total_steps as f64;
    println!(
        "\ningest (simulation and rendering, not timed: {:.2} s)",
        sim_time.as_secs_f64()
    );
    println!(
        "  DatasetWriter::commit, durable each   {:>10.0} steps/s  {:>8.1} MB/s  {:>7.0} B/step on disk ({:.0} B/step of it PNG frames)",
        ingest_rate,
        mb_per_s(dataset_bytes, commit_time),
        bytes_per_step,
        frame_per_step
    );
    let raw = raw_write(&tmp.join("raw.bin"), dataset_bytes, episodes)?;
    let _ = std::fs::remove_file(tmp.join("raw.bin"));
    println!(
        "  raw write, same bytes, fsync/episode  {:>10.0} steps/s  {:>8.1} MB/s",
        per_s(total_steps, raw),
        mb_per_s(dataset_bytes, raw)
    );
    let vs_raw = raw.as_secs_f64() / commit_time.as_secs_f64().max(1e-9);
    println!("  commit throughput / raw write         {vs_raw:>10.2}×");
    let (naive_steps, naive_bytes, naive_time) = naive_json(&tmp.join("naive"), &naive_sample)?;
    let naive_rate = per_s(naive_steps, naive_time);
    #[allow(clippy::cast_precision_loss)]
    let naive_per_step = naive_bytes as f64 / naive_steps.max(1) as f64;
    let _ = std::fs::remove_dir_all(tmp.join("naive"));
    println!(
        "  naive JSON per episode ({} episodes)   {:>10.0} steps/s  {:>8.1} MB/s  {:>7.0} B/step",
        naive_sample.len(),
        naive_rate,
        mb_per_s(naive_bytes, naive_time),
        naive_per_step
    );
    println!(
        "  vs naive: {:.1}× the steps/s, {:.1}× fewer bytes per step (reference figure for the old design: {NAIVE_REFERENCE})",
        ingest_rate / naive_rate.max(1e-9),
        naive_per_step / bytes_per_step.max(1e-9)
    );
    rows.push(Row {
        figure: "ingest steps/s".into(),
        value: format!("{ingest_rate:.0}"),
        target: format!("≥ {TARGET_INGEST_STEPS_PER_S:.0}"),
        verdict: verdict(ingest_rate >= TARGET_INGEST_STEPS_PER_S),
    });
    rows.push(Row {
        figure: "bytes per step (lossless)".into(),
        value: format!("{bytes_per_step:.0} B"),
        target: format!("≤ {TARGET_BYTES_PER_STEP:.0} B"),
        verdict: verdict(bytes_per_step <= TARGET_BYTES_PER_STEP),
    });

    // --- merge ---------------------------------------------------------------------------
    // Best of three runs each: the data is small enough that one run is at the mercy of the
    // scheduler.
    let inputs = halves.to_vec();
    let mut merge_time = Duration::MAX;
    let mut merged_bytes = 0;
    let mut summary = None;
    for run in 0..3 {
        let merged = tmp.join(format!("merged-{run}"));
        let start = Instant::now();
        let s =
            corral_dataset::merge::merge(&inputs, &merged, WriterOptions::default(), &mut |_| {})
                .context("while merging")?;
        merge_time = merge_time.min(start.elapsed());
        merged_bytes = dir_bytes(&merged)?;
        let _ = std::fs::remove_dir_all(&merged);
        summary = Some(s);
    }
    let (mut copy_time, mut sync_time, mut copied) = (Duration::MAX, Duration::MAX, 0u64);
    for run in 0..3 {
        let copy_dir = tmp.join(format!("copied-{run}"));
        std::fs::create_dir_all(&copy_dir)
            .with_context(|| format!("while creating {}", copy_dir.display()))?;
        copied = 0;
        let start = Instant::now();
        for (h, half) in halves.iter().enumerate() {
            for file in shard_files(half)? {
                let name = file
                    .file_name()
                    .map(|n| format!("{h}-{}", n.to_string_lossy()))
                    .unwrap_or_default();
                copied += std::fs::copy(&file, copy_dir.join(name))
                    .with_context(|| format!("while copying {}", file.display()))?;
            }
        }
        copy_time = copy_time.min(start.elapsed());
        let start = Instant::now();
        for file in shard_files(&copy_dir)? {
            File::open(&file)
                .and_then(|f| f.sync_all())
                .with_context(|| format!("while syncing {}", file.display()))?;
        }
        sync_time = sync_time.min(start.elapsed());
        let _ = std::fs::remove_dir_all(&copy_dir);
    }
    let merge_mb = mb_per_s(merged_bytes, merge_time);
    let copy_mb = mb_per_s(copied, copy_time);
    let merge_ratio = merge_mb / copy_mb.max(1e-9);
    let merge_vs_synced =
        (copy_time + sync_time).as_secs_f64() / merge_time.as_secs_f64().max(1e-9);
    println!(
        "\nmerge (two datasets of {} episodes each, best of 3)",
        episodes / 2
    );
    if let Some(summary) = &summary {
        println!(
            "  corral_dataset::merge                 {merge_mb:>10.1} MB/s  ({} episodes, {} shards copied whole, {} episodes rewritten, {:.3} s)",
            summary.episodes,
            summary.shards_copied,
            summary.episodes_rewritten,
            merge_time.as_secs_f64()
        );
    }
    println!(
        "  std::fs::copy of each shard           {copy_mb:>10.1} MB/s  ({:.3} s; + fsync of the copies {:.3} s)",
        copy_time.as_secs_f64(),
        sync_time.as_secs_f64()
    );
    println!(
        "  merge / copy                          {merge_ratio:>10.2}×   (merge / copy + fsync: {merge_vs_synced:.2}×)"
    );
    rows.push(Row {
        figure: "merge MB/s vs fs::copy".into(),
        value: format!("{merge_ratio:.2}×"),
        target: format!("≥ {TARGET_MERGE_VS_COPY}×"),
        verdict: verdict(merge_ratio >= TARGET_MERGE_VS_COPY),
    });
    rows.push(Row {
        figure: "merge vs fs::copy + fsync".into(),
        value: format!("{merge_vs_synced:.2}×"),
        target: "context".into(),
        verdict: "-",
    });

    // --- scan ----------------------------------------------------------------------------
    let gate = corral_dataset::validate::GateConfig::default();
    let start = Instant::now();
    let (mut scanned, mut quarantined) = (0usize, 0usize);
    let (mut read_time, mut gate_time) = (Duration::ZERO, Duration::ZERO);
    for half in &halves {
        let reader = corral_dataset::DatasetReader::open(half)
            .with_context(|| format!("while opening {}", half.display()))?;
        for meta in reader.episodes() {
            let t = Instant::now();
            let record = reader
                .read_episode(&meta.episode_id)
                .with_context(|| format!("while reading {}", meta.episode_id))?;
            read_time += t.elapsed();
            let t = Instant::now();
            let report = corral_dataset::validate::check_episode(&record, &gate);
            gate_time += t.elapsed();
            quarantined += usize::from(!report.passed());
            std::hint::black_box(corral_dataset::stats::EpisodeStats::of_steps(&record.steps));
            scanned += 1;
        }
    }
    let scan_time = start.elapsed();
    println!(
        "\nscan (validate + stats of every episode, full read: {:.3} s reading and checking hashes, \
         {:.3} s gate, {:.3} s stats)",
        read_time.as_secs_f64(),
        gate_time.as_secs_f64(),
        scan_time
            .saturating_sub(read_time + gate_time)
            .as_secs_f64()
    );
    println!(
        "  corral (Rust)                         {:>10.0} steps/s  {:>8.1} MB/s  ({scanned} episodes, {quarantined} quarantined, {:.3} s)",
        per_s(total_steps, scan_time),
        mb_per_s(dataset_bytes, scan_time),
        scan_time.as_secs_f64()
    );
    let files: Vec<PathBuf> = halves
        .iter()
        .map(|h| shard_files(h))
        .collect::<crate::Result<Vec<_>>>()?
        .into_iter()
        .flatten()
        .collect();
    match python_scan(&files) {
        Ok((messages, seconds)) => {
            let ratio = seconds / scan_time.as_secs_f64().max(1e-9);
            println!(
                "  PyPI mcap iter_messages (Python)      {:>10.0} steps/s  {:>8.1} MB/s  ({messages} messages, {seconds:.3} s, counting only)",
                per_s(total_steps, Duration::from_secs_f64(seconds.max(1e-9))),
                mb_per_s(dataset_bytes, Duration::from_secs_f64(seconds.max(1e-9)))
            );
            println!("  corral scan / Python iteration        {ratio:>10.2}× faster");
            rows.push(Row {
                figure: "scan vs PyPI mcap".into(),
                value: format!("{ratio:.1}×"),
                target: format!("≥ {TARGET_SCAN_VS_PYTHON}×"),
                verdict: verdict(ratio >= TARGET_SCAN_VS_PYTHON),
            });
        }
        Err(reason) => {
            println!("  PyPI mcap baseline skipped: {reason}");
            rows.push(Row {
                figure: "scan vs PyPI mcap".into(),
                value: "skipped".into(),
                target: format!("≥ {TARGET_SCAN_VS_PYTHON}×"),
                verdict: "n/a",
            });
        }
    }

    // --- verify --------------------------------------------------------------------------
    let anchors = corral_dataset::provenance::Anchors {
        coordinators: vec![corral_wire::provenance::TrustedKey::always(
            bench_key(1).public(),
        )],
        sites: vec![],
    };
    let start = Instant::now();
    let mut verified = 0usize;
    for half in &halves {
        let report = corral_dataset::provenance::verify_dataset(half, &anchors)
            .with_context(|| format!("while verifying {}", half.display()))?;
        if let Some(bad) = report.failed().next() {
            crate::bail!(
                "episode {} fails verification: {:?}",
                bad.episode_id,
                bad.problems
            );
        }
        verified += report.episodes.len();
    }
    let verify_time = start.elapsed();
    let validate_time = read_time + gate_time;
    let verify_ratio = validate_time.as_secs_f64() / verify_time.as_secs_f64().max(1e-9);
    println!("\nverify (provenance of every episode: 4 signatures, tags, content hash)");
    println!(
        "  corral dataset verify                 {:>10.0} steps/s  ({verified} episodes, {:.3} s)",
        per_s(total_steps, verify_time),
        verify_time.as_secs_f64()
    );
    println!(
        "  validate (read + gate, same episodes) {:>10.0} steps/s  ({:.3} s)",
        per_s(total_steps, validate_time),
        validate_time.as_secs_f64()
    );
    println!("  verify / validate                     {verify_ratio:>10.2}×");
    rows.push(Row {
        figure: "verify vs validate".into(),
        value: format!("{verify_ratio:.2}×"),
        target: format!("≥ {TARGET_VERIFY_VS_VALIDATE}×"),
        verdict: verdict(verify_ratio >= TARGET_VERIFY_VS_VALIDATE),
    });

    println!("\nsummary");
    let width = rows
        .iter()
        .map(|r| r.figure.chars().count())
        .max()
        .unwrap_or(0);
    println!(
        "  {:<width$}  {:>10}  {:>10}  result",
        "figure", "value", "target"
    );
    for r in &rows {
        println!(
            "  {:<width$}  {:>10}  {:>10}  {}",
            r.figure, r.value, r.target, r.verdict
        );
    }
    Ok(())
}
