//! `corral teleop`: the scripted operator (`--bot`), the terminal client (the default: a person
//! at a keyboard, optionally a gamepad) and the replay client (`--replay EPISODE --dataset DIR`,
//! a recorded episode's commands streamed as an operator would, for demos and load tests).

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{Context, bail};
use corral_teleop::client::{ClientConfig, DriveReport, Frame, Input, drive_replay};
use corral_teleop::terminal::{TerminalOptions, TerminalReport, run_terminal};
use corral_teleop::{Mapping, UiCommand};
use corral_wire::record::EpisodeOutcome;
use corral_wire::teleop_to_worker::ActionPayload;
use tokio::sync::{mpsc, watch};

use crate::args::Command;
use crate::config::{self, FileConfig};
use crate::role_args::TeleopArgs;

/// How long a replay waits for its session to end after Ctrl-C before giving up on it.
const QUIT_GRACE: Duration = Duration::from_secs(5);

/// Runs whichever client the arguments ask for.
pub async fn run(args: TeleopArgs, file: &FileConfig) -> anyhow::Result<()> {
    if args.bot {
        let cfg = config::bot(&args, file)?;
        let report = corral_bot::run_bot(cfg, crate::shutdown_signal())
            .await
            .context("teleop bot")?;
        println!("{}", crate::up::bot_line(&report));
        return Ok(());
    }
    if let Some(episode) = &args.replay {
        return replay(&args, episode, file).await;
    }
    terminal(&args, file).await
}

/// Where the terminal client's log goes: a file, since the screen belongs to the HUD. `None`
/// for every other command (they log to stderr).
pub fn log_file(command: &Command) -> Option<PathBuf> {
    match command {
        Command::Teleop(a) => terminal_log(a),
        _ => None,
    }
}

fn terminal_log(a: &TeleopArgs) -> Option<PathBuf> {
    (!a.bot && a.replay.is_none()).then(|| {
        a.log
            .clone()
            .unwrap_or_else(|| std::env::temp_dir().join("corral-teleop.log"))
    })
}

/// The driver's settings from flags over the `[teleop]` section.
fn client_config(args: &TeleopArgs, file: &FileConfig, kind: &str) -> anyhow::Result<ClientConfig> {
    let t = &file.teleop;
    let Some(operator) = args.operator.clone().or_else(|| t.operator.clone()) else {
        bail!("--operator NAME is required");
    };
    let Some(token) = args.token.clone().or_else(|| t.token.clone()) else {
        bail!("a token is required: --token, CORRAL_TOKEN or [teleop] token");
    };
    let bus = config::bus_as(&args.bus, file, config::client_default(), &operator)?;
    let mut cfg = ClientConfig::new(&operator, &token, kind, bus);
    cfg.latency_warning = Duration::from_millis(args.latency_warning_ms);
    cfg.auto_start = args.auto_start;
    cfg.episodes = args.episodes;
    Ok(cfg)
}

/// The built-in mapping, with `--mapping FILE` layered on top.
fn mapping(path: Option<&Path>) -> anyhow::Result<Mapping> {
    let builtin = Mapping::builtin();
    let Some(path) = path else {
        return Ok(builtin);
    };
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("while reading the mapping {}", path.display()))?;
    builtin
        .overlay(&text, &path.display().to_string())
        .context("in the mapping")
}

async fn terminal(args: &TeleopArgs, file: &FileConfig) -> anyhow::Result<()> {
    if !std::io::stdin().is_terminal() || !std::io::stdout().is_terminal() {
        bail!(
            "the terminal client needs a terminal on stdin and stdout (for scripted runs use \
             --bot or --replay)"
        );
    }
    let cfg = client_config(args, file, "terminal")?;
    let mapping = mapping(args.mapping.as_deref())?;
    let options = TerminalOptions {
        gamepad: args.gamepad,
        max_fps: args.max_fps,
    };
    let report = run_terminal(cfg, mapping, options)
        .await
        .context("terminal client")?;
    println!("{}", terminal_line(&report));
    if let Some(log) = terminal_log(args) {
        println!("log: {}", log.display());
    }
    Ok(())
}

fn ms(d: Option<Duration>) -> String {
    d.map_or("-".into(), |d| format!("{:.1} ms", d.as_secs_f64() * 1e3))
}

fn percentiles(samples: &[Duration]) -> (Option<Duration>, Option<Duration>) {
    let mut sorted = samples.to_vec();
    sorted.sort();
    (
        corral_wire::quantile::duration_quantile(&sorted, 0.5),
        corral_wire::quantile::duration_quantile(&sorted, 0.99),
    )
}

fn outcomes(report: &DriveReport) -> String {
    let count = |o: EpisodeOutcome| report.episodes.iter().filter(|e| e.1 == o).count();
    format!(
        "{} successful, {} failed, {} truncated",
        count(EpisodeOutcome::Success),
        count(EpisodeOutcome::Failure),
        count(EpisodeOutcome::Truncated)
    )
}

/// The summary printed once the terminal is restored.
fn terminal_line(r: &TerminalReport) -> String {
    let d = &r.drive;
    let (p50, p99) = percentiles(&d.rtt);
    let (k50, k99) = percentiles(&r.key_to_frame);
    format!(
        "{}: {} episodes recorded ({}), {} discarded, {} actions sent in {} session(s); \
         round trip p50 {} p99 {}; key → frame p50 {} p99 {}; key releases {}; stopped: {}",
        r.last_hud.operator_id,
        d.episodes.len(),
        outcomes(d),
        d.discarded,
        d.actions_sent,
        d.sessions.len(),
        ms(p50),
        ms(p99),
        ms(k50),
        ms(k99),
        if r.release_events {
            "reported"
        } else {
            "not reported (hold timeout)"
        },
        d.stop_reason
    )
}

/// The commands a recorded episode sent, one per step: what step `k` applied is what answers
/// observation `k`. Steps a real-time session recorded before the operator's first action
/// arrived have no command to send and are skipped.
pub fn recorded_actions<'a>(
    commanded: impl IntoIterator<Item = Option<&'a ActionPayload>>,
) -> Vec<ActionPayload> {
    let mut actions = Vec::new();
    let mut last: Option<&ActionPayload> = None;
    for command in commanded {
        last = command.or(last);
        if let Some(a) = last {
            actions.push(a.clone());
        }
    }
    actions
}

async fn replay(args: &TeleopArgs, episode: &str, file: &FileConfig) -> anyhow::Result<()> {
    let Some(dir) = &args.dataset else {
        bail!("--replay needs --dataset DIR");
    };
    let reader = corral_dataset::DatasetReader::open(dir)
        .with_context(|| format!("while opening {}", dir.display()))?;
    let record = reader
        .read_episode(episode)
        .with_context(|| format!("while reading episode {episode}"))?;
    let actions = recorded_actions(record.steps.iter().map(|s| s.action_commanded.as_ref()));
    if actions.is_empty() {
        bail!("episode {episode} recorded no commanded action to replay");
    }
    let meta = &record.meta;
    println!(
        "replaying {episode}: {} on {}, {} actions, {} time(s)",
        meta.task_id,
        meta.embodiment,
        actions.len(),
        args.loops
    );
    let cfg = client_config(args, file, "replay")?;
    let operator = cfg.operator_id.clone();
    let (inputs, inputs_rx) = mpsc::channel::<Input>(8);
    let (frames, frames_rx) = watch::channel(Frame::default());
    let watcher = tokio::spawn(watch_replay(
        frames_rx,
        meta.task_id.clone(),
        meta.embodiment.clone(),
    ));
    let driver = drive_replay(cfg, actions, args.loops, inputs_rx, frames);
    tokio::pin!(driver);
    let result = tokio::select! {
        r = &mut driver => r,
        () = crate::shutdown_signal() => {
            let _ = inputs.try_send(Input::Command(UiCommand::Quit));
            match tokio::time::timeout(QUIT_GRACE, &mut driver).await {
                Ok(r) => r,
                Err(_) => bail!("interrupted; the session did not end within {QUIT_GRACE:?}"),
            }
        }
    };
    let _ = watcher.await;
    let report = result.context("replay client")?;
    let (p50, p99) = percentiles(&report.rtt);
    let steps: u32 = report.episodes.iter().map(|e| e.2).sum();
    println!(
        "replayed {episode} as {}: {} episodes ({}; {steps} steps recorded), {} actions sent in \
         {} session(s); round trip p50 {} p99 {}; stopped: {}",
        operator,
        report.episodes.len(),
        outcomes(&report),
        report.actions_sent,
        report.sessions.len(),
        ms(p50),
        ms(p99),
        report.stop_reason
    );
    for (id, outcome, steps) in &report.episodes {
        println!("  {id}: {outcome:?}, {steps} steps");
    }
    Ok(())
}

/// Prints what the operator would see that matters for a replay: a task or robot different
/// from the recording's (warned once per assignment), and each episode's end.
async fn watch_replay(mut frames: watch::Receiver<Frame>, task: String, embodiment: String) {
    let mut warned_for: Option<(String, String)> = None;
    let mut recorded = 0;
    while frames.changed().await.is_ok() {
        let hud = frames.borrow_and_update().hud.clone();
        let assigned = (hud.task_id.clone(), hud.embodiment.clone());
        if !hud.task_id.is_empty()
            && (hud.task_id != task || hud.embodiment != embodiment)
            && warned_for.as_ref() != Some(&assigned)
        {
            eprintln!(
                "warning: assigned {} on {}, but the recording is {task} on {embodiment}: \
                 the actions are replayed in a different world",
                hud.task_id, hud.embodiment
            );
            warned_for = Some(assigned);
        }
        if hud.episodes_recorded > recorded {
            recorded = hud.episodes_recorded;
            if let (Some(id), Some(outcome)) = (&hud.episode_id, &hud.last_outcome) {
                println!("episode {id} ended: {outcome}");
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::recorded_actions;
    use corral_wire::teleop_to_worker::ActionPayload;

    #[test]
    fn leading_steps_without_a_command_are_skipped_and_gaps_hold_the_last() {
        let u = |x: f64| ActionPayload::JointEfforts(vec![x]);
        let (one, two) = (u(1.0), u(2.0));
        let got = recorded_actions([None, Some(&one), None, Some(&two)]);
        assert_eq!(got, vec![u(1.0), u(1.0), u(2.0)]);
        assert!(recorded_actions([None, None]).is_empty());
    }
}
