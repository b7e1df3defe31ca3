//! `corral bench teleop`: the round trip an operator feels, key event → action published →
//! worker steps → observation → frame shown, for the direct Zenoh client (the terminal
//! client's driver) and through the web gateway, next to raw Zenoh ping-pong, all in one run
//! on one loopback router, in lockstep, with the operator answering at once.

use std::time::{Duration, Instant};

use crate::Context;
use clap::Args;
use corral_bus::{Bus, BusConfig};
use corral_coordinator::OperatorEntry;
use corral_gateway::probe::{Event, Probe};
use corral_teleop::client::{ClientConfig, Frame, Input, Phase, drive};
use corral_teleop::input::{Mapping, UiCommand};
use corral_wire::quantile::duration_quantile;
use tokio::sync::{mpsc, watch};
use tokio_util::sync::CancellationToken;

#[derive(Debug, Args)]
pub struct BenchTeleopArgs {
    /// Key → frame round trips to measure for each client.
    #[arg(long, default_value_t = 1000)]
    pub samples: usize,
    /// Task to drive (it has a camera, so frames carry PNG images).
    #[arg(long, default_value = "pendulum-swingup")]
    pub task: String,
    /// The motion key pressed and released, as a canonical key name (the browser sends the
    /// matching `KeyboardEvent.code`).
    #[arg(long, default_value = "right")]
    pub key: String,
}

/// Round trips measured first and dropped (connections and caches warming up).
const WARMUP: usize = 20;
/// A round trip whose frame is within this many steps of an episode's start spans the
/// episode turnover (delivery to the archiver, the next `StartEpisode`): reported apart.
const EPISODE_START_STEPS: u32 = 5;
/// Longest wait for one key's frame.
const SAMPLE_TIMEOUT: Duration = Duration::from_secs(10);

/// One measured round trip: time to the frame, time to the decoded image (web only), the
/// frame's episode step.
#[derive(Debug, Clone, Copy)]
struct Sample {
    frame: Duration,
    decoded: Duration,
    step: u32,
}

pub async fn run(args: BenchTeleopArgs) -> crate::Result<()> {
    let samples = args.samples.max(10);
    let code = browser_code(&args.key)
        .with_context(|| format!("--key {:?}: no browser key code for it", args.key))?;
    let (action_bytes, obs_bytes) = crate::rtt::payload_sizes(&args.task)?;
    let endpoint = corral_bus::free_tcp_endpoint()?;
    let router = Bus::open(&BusConfig::router(vec![endpoint.clone()])).await?;
    let client = || BusConfig::client(vec![endpoint.clone()]);
    println!(
        "corral bench teleop: task {}, lockstep, key {:?} ({code}) pressed and released, action {action_bytes} B, observation {obs_bytes} B, {samples} samples each, one local router",
        args.task, args.key
    );

    // 1. Raw Zenoh ping-pong at the same payload sizes and QoS: what the network alone costs.
    let a = Bus::open(&client()).await?;
    let b = Bus::open(&client()).await?;
    let mut raw =
        corral_bus::bench::raw_ping_pong(&a, &b, action_bytes, obs_bytes, samples + WARMUP)
            .await
            .context("raw zenoh ping-pong")?;
    raw.drain(..WARMUP);
    a.close().await;
    b.close().await;

    // The system: archiver, coordinator (lockstep, no session limits), one worker.
    let dir = std::env::temp_dir().join(format!("corral-bench-teleop-{}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("while creating {}", dir.display()))?;
    let plan = corral_stack::plan_for(
        &corral_stack::task_mix(std::slice::from_ref(&args.task))?,
        1_000_000,
    )?;
    let mut options = corral_stack::StackOptions::new(dir.clone(), plan);
    options.operators = ["direct", "terminal", "web"]
        .iter()
        .map(|id| OperatorEntry::with_token(id, "bench", "better"))
        .collect::<Result<Vec<_>, _>>()?;
    options.episodes_per_session = 1000;
    options.lockstep = true;
    options.limits = corral_coordinator::LimitsConfig::UNLIMITED;
    options.workers = vec!["bench-worker".into()];
    options.capacity = 2;
    options.connect = Some(endpoint.clone());
    let stack = corral_stack::Stack::start(options).await?;
    let mapping = Mapping::builtin();

    let failed = stack.failed();
    let measured = async {
        // 2. The direct Zenoh client: an Input::Key into the driver → … → its Frame.
        let direct = direct_client(client(), &mapping, &args.key, samples, None)
            .await
            .context("direct client")?;
        // 2b. The terminal client: the same, with frames decoded by the driver and drawn (HUD
        // and half-block image) into a ratatui test buffer of a 120×40 terminal.
        let mut screen = ratatui::Terminal::new(ratatui::backend::TestBackend::new(120, 40))
            .context("a test terminal")?;
        let terminal = direct_client(client(), &mapping, &args.key, samples, Some(&mut screen))
            .await
            .context("terminal client")?;
        // 3. The web gateway: key JSON over a WebSocket → gateway → driver → … → the binary
        // frame received, then its PNG decoded, as a browser tab would.
        let web = web_client(client(), &mapping, code, samples)
            .await
            .context("web gateway")?;
        Ok::<_, crate::BenchError>((direct, terminal, web))
    };
    // A role failing stops the stack; `stop` returns its error.
    let measured = tokio::select! {
        measured = measured => Some(measured),
        () = failed => None,
    };

    let stopped = stack.stop().await;
    router.close().await;
    let _ = std::fs::remove_dir_all(&dir);
    stopped?;
    let (direct, terminal, web) = measured.ok_or(crate::BenchError::Invalid(
        "the stack stopped before the measurement ended".into(),
    ))??;

    let us = |v: &[Duration], q: f64| {
        duration_quantile(v, q).map_or(f64::NAN, |d| d.as_secs_f64() * 1e6)
    };
    let row = |name: &str, v: &mut Vec<Duration>| {
        v.sort();
        println!(
            "{name:<44} {:>9.0} {:>9.0} {:>9.0} {:>7}",
            us(v, 0.5),
            us(v, 0.9),
            us(v, 0.99),
            v.len()
        );
        us(v, 0.5)
    };
    let steady = |s: &[Sample], decoded: bool| -> Vec<Duration> {
        s.iter()
            .filter(|s| s.step > EPISODE_START_STEPS)
            .map(|s| if decoded { s.decoded } else { s.frame })
            .collect()
    };
    let turnover = |s: &[Sample]| s.iter().filter(|s| s.step <= EPISODE_START_STEPS).count();
    println!(
        "{:<44} {:>9} {:>9} {:>9} {:>7}",
        "", "p50 µs", "p90 µs", "p99 µs", "n"
    );
    let raw50 = row("raw zenoh ping-pong", &mut raw);
    let direct50 = row(
        "direct client: key → action → step → Frame",
        &mut steady(&direct, false),
    );
    row(
        "terminal: key → … → Frame → drawn (TestBackend)",
        &mut steady(&terminal, true),
    );
    let web50 = row(
        "web gateway: key JSON → … → binary frame",
        &mut steady(&web, false),
    );
    row(
        "web gateway: … → binary frame → PNG decoded",
        &mut steady(&web, true),
    );
    println!(
        "  (round trips answered within the first {EPISODE_START_STEPS} steps of an episode span the episode turnover and are left out: direct {}, terminal {}, web {})",
        turnover(&direct),
        turnover(&terminal),
        turnover(&web)
    );
    println!("direct client / raw zenoh at p50: {:.2}×", direct50 / raw50);
    let added = web50 - direct50;
    println!(
        "gateway adds at p50: {added:.0} µs over the direct client (target ≤ 1000 µs): {}",
        if added <= 1000.0 { "met" } else { "MISSED" }
    );
    Ok(())
}

/// The browser's `KeyboardEvent.code` for a canonical key name (the inverse of
/// `key_from_browser_code`, for the keys a benchmark presses).
fn browser_code(key: &str) -> Option<String> {
    let code = match key {
        "up" => "ArrowUp".to_string(),
        "down" => "ArrowDown".to_string(),
        "left" => "ArrowLeft".to_string(),
        "right" => "ArrowRight".to_string(),
        "space" => "Space".to_string(),
        k if k.len() == 1 && k.as_bytes()[0].is_ascii_lowercase() => {
            format!("Key{}", k.to_ascii_uppercase())
        }
        k if k.len() == 1 && k.as_bytes()[0].is_ascii_digit() => format!("Digit{k}"),
        _ => return None,
    };
    (corral_teleop::input::key_from_browser_code(&code).as_deref() == Some(key)).then_some(code)
}

fn config(operator: &str, bus: BusConfig, decode_images: bool) -> ClientConfig {
    let mut cfg = ClientConfig::new(operator, "bench", "bench", bus);
    cfg.auto_start = true;
    cfg.decode_images = decode_images;
    cfg
}

/// Without `screen`: frames are not decoded, the same driver work as the gateway's, so the
/// difference between this row and the gateway's is the gateway. With `screen`: the terminal
/// client, frames decoded and each acknowledged one drawn.
async fn direct_client(
    bus: BusConfig,
    mapping: &Mapping,
    key: &str,
    samples: usize,
    mut screen: Option<&mut ratatui::Terminal<ratatui::backend::TestBackend>>,
) -> crate::Result<Vec<Sample>> {
    let (inputs, inputs_rx) = mpsc::channel(64);
    let (frames_tx, mut frames) = watch::channel(Frame::default());
    inputs.send(Input::ReleaseEvents(true)).await?;
    let (operator, decode) = if screen.is_some() {
        ("terminal", true)
    } else {
        ("direct", false)
    };
    let local = corral_teleop::terminal::Local {
        release_events: true,
        ..Default::default()
    };
    let driver = tokio::spawn(drive(
        config(operator, bus, decode),
        mapping.clone(),
        inputs_rx,
        frames_tx,
    ));
    tokio::time::timeout(
        Duration::from_secs(60),
        frames.wait_for(|f| f.hud.phase == Phase::Running && f.hud.step >= 1),
    )
    .await
    .context("no running episode within 60 s")?
    .context("the driver stopped before its first episode")?;
    let mut out = Vec::with_capacity(samples + WARMUP);
    for i in 0..(samples + WARMUP) as u64 {
        let id = i + 1;
        let t0 = Instant::now();
        inputs
            .send(Input::Key {
                key: key.to_string(),
                down: i % 2 == 0,
                id: Some(id),
            })
            .await?;
        let frame = tokio::time::timeout(
            SAMPLE_TIMEOUT,
            frames.wait_for(|f| f.acked_input.is_some_and(|a| a >= id)),
        )
        .await
        .with_context(|| format!("no frame acknowledged key {id} within {SAMPLE_TIMEOUT:?}"))?
        .context("the driver stopped")?
        // The terminal's render thread draws its own copy, never holding the driver's.
        .clone();
        let received = t0.elapsed();
        if let Some(screen) = screen.as_deref_mut() {
            screen
                .draw(|f| corral_teleop::terminal::draw(f, &frame, &local))
                .context("drawing the frame")?;
        }
        out.push(Sample {
            frame: received,
            decoded: t0.elapsed(),
            step: frame.hud.step,
        });
    }
    let _ = inputs.send(Input::Command(UiCommand::Quit)).await;
    drop(inputs);
    let report = driver.await.context("the driver panicked")??;
    tracing::debug!(?report.stop_reason, "direct client done");
    out.drain(..WARMUP);
    Ok(out)
}

async fn web_client(
    bus: BusConfig,
    mapping: &Mapping,
    code: String,
    samples: usize,
) -> crate::Result<Vec<Sample>> {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
    let addr = listener.local_addr()?;
    let mut cfg = corral_gateway::GatewayConfig::new(bus, mapping.clone());
    cfg.auto_start = true;
    let stop = CancellationToken::new();
    let gateway = tokio::spawn(corral_gateway::serve(
        listener,
        cfg,
        stop.clone().cancelled_owned(),
    ));
    let measured = async {
        let mut probe = Probe::connect(&format!("ws://{addr}/ws")).await?;
        probe.login("web", "bench").await?;
        let deadline = Instant::now() + Duration::from_secs(60);
        loop {
            if Instant::now() > deadline {
                bail!("no running episode within 60 s");
            }
            match probe.next().await? {
                Event::Frame { head, .. }
                    if head["hud"]["phase"] == "running"
                        && head["hud"]["step"].as_u64().unwrap_or(0) >= 1 =>
                {
                    break;
                }
                Event::Frame { .. } => {}
                Event::Notice { kind, message } => bail!("gateway {kind}: {message}"),
                Event::Closed => bail!("the gateway closed the connection"),
            }
        }
        let mut out = Vec::with_capacity(samples + WARMUP);
        for i in 0..(samples + WARMUP) as u64 {
            let id = i + 1;
            let t0 = Instant::now();
            probe.key(&code, i % 2 == 0, id).await?;
            let sample = tokio::time::timeout(SAMPLE_TIMEOUT, async {
                loop {
                    match probe.next().await? {
                        Event::Frame { head, image } => {
                            if head["acked"].as_u64().is_some_and(|a| a >= id) {
                                let frame = t0.elapsed();
                                decode_png(&image)?;
                                return Ok::<_, crate::BenchError>(Sample {
                                    frame,
                                    decoded: t0.elapsed(),
                                    step: head["hud"]["step"].as_u64().unwrap_or(0) as u32,
                                });
                            }
                        }
                        Event::Notice { kind, message } => bail!("gateway {kind}: {message}"),
                        Event::Closed => bail!("the gateway closed the connection"),
                    }
                }
            })
            .await
            .with_context(|| {
                format!("no frame acknowledged key {id} within {SAMPLE_TIMEOUT:?}")
            })??;
            out.push(sample);
        }
        probe.command("quit").await?;
        // The gateway ends the session and says so.
        while !matches!(probe.next().await?, Event::Notice { .. } | Event::Closed) {}
        out.drain(..WARMUP);
        Ok::<_, crate::BenchError>(out)
    }
    .await;
    stop.cancel();
    gateway.await.context("the gateway panicked")??;
    measured
}

/// Decodes a PNG to its pixels, as the browser does before drawing.
fn decode_png(bytes: &[u8]) -> crate::Result<()> {
    if bytes.is_empty() {
        bail!("the frame carries no image");
    }
    let mut reader = png::Decoder::new(std::io::Cursor::new(bytes))
        .read_info()
        .context("frame PNG header")?;
    let size = reader.output_buffer_size().context("frame PNG too large")?;
    let mut buf = vec![0; size];
    reader.next_frame(&mut buf).context("frame PNG data")?;
    std::hint::black_box(&buf);
    Ok(())
}
