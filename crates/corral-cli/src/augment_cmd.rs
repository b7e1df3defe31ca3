//! `corral dataset augment`: arguments, the progress bar and the summary. The transforms and
//! the provenance tags are `corral_dataset::augment`'s; this module only wires them to the
//! terminal.

use std::io::Write as _;
use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use corral_dataset::WriterOptions;
use corral_dataset::augment::{AugmentRequest, SPEC_FORMS, Transform, augment_dataset_with};

/// `corral dataset augment SRC -o DST --transform SPEC [--transform SPEC …] [--copies N]
/// [--seed S] [--no-originals] [--json]`.
#[derive(Debug, Args)]
pub struct AugmentArgs {
    /// Input dataset directory or shard file.
    pub path: PathBuf,
    /// Output dataset directory (must not exist or be empty).
    #[arg(short, long)]
    pub output: PathBuf,
    /// A transform, applied in the order given (repeatable): obs-noise:STD, action-noise:STD,
    /// subsample:K (K >= 2), image-noise:STD (intensity levels), crop:FRACTION (in [0, 1)).
    #[arg(long = "transform", value_name = "SPEC", required = true, value_parser = parse_transform)]
    pub transforms: Vec<Transform>,
    /// Augmented copies of each episode; copy c uses seed S + c.
    #[arg(long, default_value_t = 1)]
    pub copies: u32,
    /// Seed of the first copy; the same seed gives the same dataset, bit for bit.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Write only the augmented copies, not the original episodes.
    #[arg(long)]
    pub no_originals: bool,
    /// The site key that signs each copy's derivation record (0600; made on first use).
    /// Default: $CORRAL_SITE_KEY, else ~/.config/corral/site.key. Its public key:
    /// `corral keys show site`.
    #[arg(long)]
    pub site_key: Option<PathBuf>,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

fn parse_transform(spec: &str) -> Result<Transform, String> {
    Transform::parse(spec).map_err(|e| format!("{e} (accepted: {SPEC_FORMS})"))
}

/// `corral dataset augment`.
pub fn run(args: AugmentArgs) -> anyhow::Result<()> {
    let site_key = args
        .site_key
        .clone()
        .unwrap_or_else(crate::keys_cmd::default_site_key);
    let (signer, created) = corral_bus::keyfile::load_or_create_signing_key(&site_key)
        .with_context(|| format!("while loading the site key {}", site_key.display()))?;
    if created {
        eprintln!(
            "made the site key {} (public key {}); back it up",
            site_key.display(),
            corral_wire::auth::hex(&signer.public())
        );
    }
    let request = AugmentRequest {
        transforms: args.transforms,
        copies: args.copies,
        seed: args.seed,
        keep_originals: !args.no_originals,
        signer: Some(signer),
    };
    let bar = indicatif::ProgressBar::new(0);
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "{msg} [{bar:30}] {bytes}/{total_bytes} ({bytes_per_sec}, {eta})",
    ) {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_message("augmenting");
    let summary = augment_dataset_with(
        &args.path,
        &args.output,
        &request,
        WriterOptions::default(),
        &mut |p| {
            bar.set_length(p.total);
            bar.set_position(p.done);
        },
    )
    .with_context(|| format!("while augmenting {}", args.path.display()))?;
    bar.finish_and_clear();
    let text = if args.json {
        serde_json::to_string_pretty(&summary).context("while encoding JSON")?
    } else {
        let mut lines = vec![format!(
            "{}: {} episodes ({} originals + {} augmented copies, {} quarantined), {} bytes",
            summary.output.display(),
            summary.episodes,
            summary.originals,
            summary.augmented.len(),
            summary.quarantined,
            summary.bytes
        )];
        lines.push(format!(
            "  {} × {} of {} source episodes, seeds {}..={}",
            summary.copies,
            summary.augmentation,
            summary
                .considered
                .saturating_sub(summary.already_augmented.len() as u64),
            summary.seed,
            summary
                .seed
                .wrapping_add(u64::from(summary.copies.saturating_sub(1)))
        ));
        if !summary.already_augmented.is_empty() {
            lines.push(format!(
                "  {} input episodes were already augmented: {}, not augmented again",
                summary.already_augmented.len(),
                if request.keep_originals {
                    "copied through"
                } else {
                    "left out (--no-originals)"
                }
            ));
        }
        lines.join("\n")
    };
    match writeln!(std::io::stdout().lock(), "{text}") {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        r => r.context("while writing to stdout"),
    }
}

#[cfg(test)]
mod tests {
    use corral_dataset::augment::is_augmented;
    use corral_dataset::{DatasetReader, DatasetWriter};
    use corral_wire::record::{
        ActionKind, ActionSpace, EpisodeMeta, EpisodeOutcome, RobotState, Step, StepTimes,
    };
    use corral_wire::teleop_to_worker::ActionPayload;
    use corral_wire::worker_to_archiver::EpisodeRecord;

    use super::*;

    fn parse(args: &[&str]) -> Result<AugmentArgs, String> {
        use clap::FromArgMatches;
        let matches = AugmentArgs::augment_args(clap::Command::new("augment"))
            .try_get_matches_from(["augment"].iter().chain(args))
            .map_err(|e| e.to_string())?;
        AugmentArgs::from_arg_matches(&matches).map_err(|e| e.to_string())
    }

    fn episode(id: &str) -> EpisodeRecord {
        let start: u64 = 1_760_000_000_000_000_000;
        let steps: Vec<Step> = (0..20u32)
            .map(|i| Step {
                episode_id: id.into(),
                task_id: "pendulum-swingup".into(),
                index: i,
                times: StepTimes {
                    sim_time_s: 0.02 * f64::from(i + 1),
                    worker_wall_ns: start + u64::from(i + 1) * 20_000_000,
                    operator_sent_ns: None,
                    worker_received_ns: None,
                },
                state: RobotState {
                    joint_positions: vec![0.1 * f64::from(i)],
                    joint_velocities: vec![0.0],
                    ee_pose: None,
                },
                gripper: None,
                action_commanded: Some(ActionPayload::JointEfforts(vec![1.0])),
                action_seq: Some(u64::from(i) + 1),
                action_executed: vec![1.0],
                reward: 0.0,
                success: false,
                images: vec![],
                objects: vec![],
            })
            .collect();
        EpisodeRecord {
            meta: EpisodeMeta {
                episode_id: id.into(),
                task_id: "pendulum-swingup".into(),
                operator_id: "alice".into(),
                proficiency: String::new(),
                embodiment: "pendulum".into(),
                instruction: "swing up".into(),
                control_rate_hz: 50.0,
                seed: 0,
                success: false,
                outcome: EpisodeOutcome::Truncated,
                length: 20,
                started_at_ns: start,
                ended_at_ns: start + 21 * 20_000_000,
                session_id: "s1".into(),
                worker_id: "w1".into(),
                software_version: "0.1.0".into(),
                joint_names: vec!["hinge".into()],
                action_space: ActionSpace {
                    kind: ActionKind::JointEfforts,
                    low: vec![-2.0],
                    high: vec![2.0],
                    names: vec!["hinge".into()],
                },
                env_config: String::new(),
                lockstep: false,
            },
            steps,
        }
    }

    #[test]
    fn arguments_parse_and_bad_specs_are_refused() {
        let a = parse(&[
            "in",
            "-o",
            "out",
            "--transform",
            "obs-noise:0.01",
            "--transform",
            "subsample:2",
            "--copies",
            "3",
            "--seed",
            "9",
            "--no-originals",
        ])
        .unwrap();
        assert_eq!(
            a.transforms,
            [
                Transform::ObservationNoise { std: 0.01 },
                Transform::TemporalSubsample { every: 2 }
            ]
        );
        assert_eq!((a.copies, a.seed, a.no_originals), (3, 9, true));
        let defaults = parse(&["in", "-o", "out", "--transform", "crop:0.1"]).unwrap();
        assert_eq!(
            (defaults.copies, defaults.seed, defaults.no_originals),
            (1, 0, false)
        );
        let err = parse(&["in", "-o", "out", "--transform", "blur:3"]).unwrap_err();
        assert!(
            err.contains("unknown transform") && err.contains("accepted"),
            "{err}"
        );
        let err = parse(&["in", "-o", "out"]).unwrap_err();
        assert!(err.contains("--transform"), "{err}");
    }

    #[test]
    fn run_writes_originals_and_tagged_copies() {
        let tmp = tempfile::tempdir().unwrap();
        let src = tmp.path().join("src");
        let mut w = DatasetWriter::create_or_open(&src, WriterOptions::default()).unwrap();
        w.commit(&episode("s1-e000")).unwrap();
        w.finish().unwrap();
        let out = tmp.path().join("out");
        let (src_arg, out_arg) = (src.display().to_string(), out.display().to_string());
        let args = parse(&[
            &src_arg,
            "-o",
            &out_arg,
            "--transform",
            "action-noise:0.1",
            "--copies",
            "2",
            "--json",
        ])
        .unwrap();
        run(args).unwrap();
        let reader = DatasetReader::open(&out).unwrap();
        let entries = reader.entries();
        let ids: Vec<&str> = entries.iter().map(|e| e.meta.episode_id.as_str()).collect();
        assert_eq!(
            ids,
            [
                "s1-e000",
                "s1-e000~action-noise:0.1~s0",
                "s1-e000~action-noise:0.1~s1"
            ]
        );
        let flags: Vec<bool> = entries.iter().map(is_augmented).collect();
        assert_eq!(flags, [false, true, true]);
        // The output exists now: a second run refuses to mix datasets.
        let args = parse(&[&src_arg, "-o", &out_arg, "--transform", "subsample:2"]).unwrap();
        let err = format!("{:#}", run(args).unwrap_err());
        assert!(err.contains("not empty"), "{err}");
    }
}
