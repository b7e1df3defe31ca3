//! `corral bench export`: export throughput to LeRobot v3.0 and robomimic, in frames per
//! second, next to the baseline every export starts with: reading the same source dataset with
//! `DatasetReader` (every episode rebuilt, camera frames included), measured in the same run.
//!
//! The source is a given dataset (`--dataset`) or a synthetic one written to a temporary
//! directory: a 7-joint arm with end-effector pose, gripper, one object and one 64×64 RGB PNG
//! camera frame per step. Everything written is removed at the end.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use crate::Context;
use clap::Args;
use corral_dataset::{DatasetReader, DatasetWriter, WriterOptions};
use corral_export::{LeRobotOptions, RobomimicOptions, export_lerobot, export_robomimic};
use corral_wire::record::{
    ActionKind, ActionSpace, CameraImage, EpisodeMeta, EpisodeOutcome, GripperState, ImageEncoding,
    ObjectState, Pose, RobotState, Step, StepTimes,
};
use corral_wire::teleop_to_worker::ActionPayload;
use corral_wire::worker_to_archiver::EpisodeRecord;

/// `corral bench export`.
#[derive(Debug, Args)]
pub struct ExportBenchArgs {
    /// Benchmark on this dataset (one embodiment, or give --embodiment) instead of a synthetic
    /// one.
    #[arg(long)]
    pub dataset: Option<PathBuf>,
    /// Embodiment to export from --dataset.
    #[arg(long)]
    pub embodiment: Option<String>,
    /// Synthetic episodes.
    #[arg(long, default_value_t = 20)]
    pub episodes: usize,
    /// Steps per synthetic episode.
    #[arg(long, default_value_t = 200)]
    pub steps_per_episode: usize,
}

/// Runs the benchmark and prints the table.
pub fn run(args: ExportBenchArgs) -> crate::Result<()> {
    let tmp = std::env::temp_dir().join(format!(
        "corral-bench-export-{}-{}",
        std::process::id(),
        corral_wire::unix_now_ns()
    ));
    std::fs::create_dir_all(&tmp).with_context(|| format!("while creating {}", tmp.display()))?;
    let result = run_in(&tmp, &args);
    let _ = std::fs::remove_dir_all(&tmp);
    result
}

fn run_in(tmp: &Path, args: &ExportBenchArgs) -> crate::Result<()> {
    let source = match &args.dataset {
        Some(d) => d.clone(),
        None => {
            crate::ensure!(
                args.episodes >= 1 && args.steps_per_episode >= 1,
                "--episodes and --steps-per-episode must be at least 1"
            );
            let dir = tmp.join("source");
            write_synthetic(&dir, args.episodes, args.steps_per_episode)?;
            dir
        }
    };
    let mut options = LeRobotOptions::default();
    options.source.embodiment.clone_from(&args.embodiment);

    // Baseline: read every episode the export will read.
    let start = Instant::now();
    let reader = DatasetReader::open(&source)
        .with_context(|| format!("while opening {}", source.display()))?;
    let mut frames = 0u64;
    for meta in reader.episodes() {
        if args
            .embodiment
            .as_ref()
            .is_some_and(|e| *e != meta.embodiment)
        {
            continue;
        }
        let episode = reader
            .read_episode(&meta.episode_id)
            .with_context(|| format!("while reading {}", meta.episode_id))?;
        frames += episode.steps.len() as u64;
    }
    let read = start.elapsed();
    drop(reader);

    let start = Instant::now();
    let lerobot = export_lerobot(&source, &tmp.join("lerobot"), &options)
        .context("while exporting to LeRobot")?;
    let lerobot_time = start.elapsed();

    let start = Instant::now();
    let robomimic = export_robomimic(
        &source,
        &tmp.join("robomimic"),
        &RobomimicOptions {
            source: options.source.clone(),
        },
    )
    .context("while exporting to robomimic")?;
    let robomimic_time = start.elapsed();

    println!(
        "corral bench export: {} ({frames} frames)",
        match &args.dataset {
            Some(d) => d.display().to_string(),
            None => format!(
                "synthetic, {} episodes × {} steps, 7 joints, one 64×64 RGB frame per step",
                args.episodes, args.steps_per_episode
            ),
        }
    );
    println!(
        "  {:<34} {:>9} {:>10} {:>12} {:>10}",
        "", "frames", "seconds", "frames/s", "vs read"
    );
    let rate = |n: u64, d: Duration| n as f64 / d.as_secs_f64().max(1e-9);
    let read_rate = rate(frames, read);
    for (name, n, d) in [
        ("read (DatasetReader, baseline)", frames, read),
        ("export lerobot v3.0", lerobot.frames, lerobot_time),
        ("export robomimic hdf5", robomimic.frames, robomimic_time),
    ] {
        let r = rate(n, d);
        println!(
            "  {name:<34} {n:>9} {:>10.3} {r:>12.0} {:>9.2}×",
            d.as_secs_f64(),
            r / read_rate
        );
    }
    Ok(())
}

fn write_synthetic(dir: &Path, episodes: usize, steps: usize) -> crate::Result<()> {
    let mut writer = DatasetWriter::create_or_open(dir, WriterOptions::default())
        .context("while creating the synthetic dataset")?;
    for e in 0..episodes {
        let episode = synthetic_episode(e, steps)?;
        writer
            .commit(&episode)
            .with_context(|| format!("while committing synthetic episode {e}"))?;
    }
    writer
        .finish()
        .context("while finishing the synthetic dataset")?;
    Ok(())
}

fn png_frame(width: u32, height: u32, phase: usize) -> crate::Result<Vec<u8>> {
    let mut raw = Vec::with_capacity((width * height * 3) as usize);
    for y in 0..height {
        for x in 0..width {
            let v = (x as usize + y as usize + phase) % 256;
            raw.extend([v as u8, (x * 4 % 256) as u8, (y * 4 % 256) as u8]);
        }
    }
    let mut out = Vec::new();
    let mut encoder = png::Encoder::new(&mut out, width, height);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut w = encoder.write_header().context("png header")?;
    w.write_image_data(&raw).context("png data")?;
    w.finish().context("png finish")?;
    Ok(out)
}

fn synthetic_episode(e: usize, steps: usize) -> crate::Result<EpisodeRecord> {
    let id = format!("bench-e{e:04}");
    let task = "reach".to_owned();
    let joints: Vec<String> = (1..=7).map(|j| format!("joint{j}")).collect();
    let t0 = 1_700_000_000_000_000_000u64;
    let mut out = Vec::with_capacity(steps);
    for i in 0..steps {
        let t = i as f64 * 0.02;
        let q: Vec<f64> = (0..7).map(|j| (t + j as f64).sin()).collect();
        out.push(Step {
            episode_id: id.clone(),
            task_id: task.clone(),
            index: i as u32,
            times: StepTimes {
                sim_time_s: t + 0.02,
                worker_wall_ns: t0 + i as u64 * 20_000_000,
                operator_sent_ns: Some(t0 + i as u64 * 20_000_000),
                worker_received_ns: Some(t0 + i as u64 * 20_000_000),
            },
            state: RobotState {
                joint_velocities: q.iter().map(|v| v * 0.5).collect(),
                joint_positions: q,
                ee_pose: Some(Pose {
                    position: [0.4 + 0.01 * t, 0.0, 0.3],
                    orientation: [0.0, 0.0, 0.0, 1.0],
                }),
            },
            gripper: Some(GripperState {
                width_m: 0.04,
                force_n: 0.0,
            }),
            action_commanded: Some(ActionPayload::EndEffectorDelta {
                translation: [0.001, 0.0, -0.001],
                rotation: [0.0, 0.0, 0.01],
                gripper: Some(0.0),
            }),
            action_seq: Some(i as u64 + 1),
            action_executed: vec![0.1; 9],
            reward: -t,
            success: i + 1 == steps,
            images: vec![CameraImage {
                camera: "front".into(),
                width: 64,
                height: 64,
                encoding: ImageEncoding::PngRgb8,
                data: png_frame(64, 64, i + e)?,
            }],
            objects: vec![ObjectState {
                name: "goal".into(),
                pose: Pose {
                    position: [0.5, 0.1, 0.2],
                    orientation: [0.0, 0.0, 0.0, 1.0],
                },
            }],
        });
    }
    Ok(EpisodeRecord {
        meta: EpisodeMeta {
            episode_id: id,
            task_id: task,
            operator_id: format!("op{}", e % 3 + 1),
            proficiency: ["worse", "okay", "better"][e % 3].into(),
            embodiment: "arm7".into(),
            instruction: "Reach the goal".into(),
            control_rate_hz: 50.0,
            seed: e as u64,
            success: true,
            outcome: EpisodeOutcome::Success,
            length: steps as u32,
            started_at_ns: t0,
            ended_at_ns: t0 + steps as u64 * 20_000_000,
            session_id: "bench".into(),
            worker_id: "bench".into(),
            software_version: corral_wire::SOFTWARE_VERSION.into(),
            joint_names: joints,
            action_space: ActionSpace {
                kind: ActionKind::EndEffectorDelta,
                low: vec![-0.01, -0.01, -0.01, -0.05, -0.05, -0.05, 0.0],
                high: vec![0.01, 0.01, 0.01, 0.05, 0.05, 0.05, 1.0],
                names: ["dx", "dy", "dz", "rx", "ry", "rz", "gripper"]
                    .map(String::from)
                    .to_vec(),
            },
            env_config: String::new(),
            lockstep: true,
        },
        steps: out,
    })
}
