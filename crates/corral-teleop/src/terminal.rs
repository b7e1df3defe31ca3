//! The terminal client (`corral teleop --operator NAME`): the camera view as truecolor
//! half-blocks and a HUD, drawn with ratatui on crossterm; keys (and optionally a gamepad) drive
//! the robot through [`crate::client::drive`]. Needs nothing but a terminal with 24-bit colour:
//! no mouse, no graphics protocol, so it works over SSH and in tmux.
//!
//! Three threads keep input, drawing and the control loop apart:
//! - the input thread reads terminal events and forwards keys to the driver at once;
//! - the render thread draws whenever the driver publishes a new [`Frame`] (a `watch`: a slow
//!   terminal skips frames, it never delays the driver) or the terminal is resized;
//! - the driver runs on the async runtime.
//!
//! Key releases: the client asks for the kitty keyboard protocol, but a key counts as released
//! by the mapping's hold timeout (the dead-man over auto-repeat) until the terminal has
//! actually reported a release; only then is the driver told ([`Input::ReleaseEvents`]).
//! Terminals that accept the protocol's flags yet never report releases (tmux) stay safe.
//!
//! The terminal is restored on every way out: quit, error, a panic on any thread (panic hook),
//! Ctrl-C (twice: the first asks the driver to end the session), SIGTERM or SIGHUP (an SSH
//! connection dropping).

mod hud;
mod image;
mod keys;
mod tty;

use std::collections::VecDeque;
use std::io::{self, BufWriter, Stdout};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use ratatui::Terminal;
use ratatui::backend::CrosstermBackend;
use ratatui::crossterm::event::{self, Event};
use tokio::sync::{Notify, mpsc, watch};

use crate::TeleopError;
use crate::client::{ClientConfig, DriveReport, Frame, Hud, Input, drive};
use crate::input::{Mapping, UiCommand};

pub use hud::{Local, draw};
pub use image::HalfBlocks;
pub use keys::{KeyAction, key_action, key_name};
pub use tty::{TtyGuard, restore};

/// Inputs waiting for the driver; a full queue makes the input thread wait (keys are never
/// dropped: a lost release would keep the robot moving until the hold timeout).
const INPUT_QUEUE: usize = 256;
/// Key presses waiting for the frame that shows them (older ones are forgotten).
const PENDING_PRESSES: usize = 1024;
/// How long to wait for the driver to end the session after SIGTERM/SIGHUP or a terminal
/// failure before giving up on it.
const QUIT_GRACE: Duration = Duration::from_secs(5);

/// Options of the terminal client beyond the driver's.
#[derive(Debug, Clone)]
pub struct TerminalOptions {
    /// Read a gamepad too.
    pub gamepad: bool,
    /// Upper bound on redraws per second (each full frame is tens of kilobytes of escape
    /// codes; over SSH that matters).
    pub max_fps: u32,
}

impl Default for TerminalOptions {
    /// No gamepad, 60 frames per second at most.
    fn default() -> Self {
        TerminalOptions {
            gamepad: false,
            max_fps: 60,
        }
    }
}

/// What a terminal session did.
#[derive(Debug)]
pub struct TerminalReport {
    /// The driver's report.
    pub drive: DriveReport,
    /// Key press → first drawn frame showing its effect, per acknowledged press.
    pub key_to_frame: Vec<Duration>,
    /// Whether the terminal reported key releases.
    pub release_events: bool,
    /// The HUD as last drawn.
    pub last_hud: Hud,
}

/// Runs the terminal client until the operator quits, the driver stops (no more work, the
/// configured episodes) or a signal ends it. The terminal is restored before this returns.
pub async fn run_terminal(
    config: ClientConfig,
    mapping: Mapping,
    options: TerminalOptions,
) -> Result<TerminalReport, TeleopError> {
    let guard = TtyGuard::enter().map_err(TeleopError::Terminal)?;
    // A terminal may accept the kitty protocol's flags and still never report a release (tmux
    // does): trusting the claim would keep a tapped key held forever. So keys are released by
    // their hold window until the first real release arrives (see `input_loop`).
    let release_events = false;
    let backend = CrosstermBackend::new(BufWriter::with_capacity(1 << 16, io::stdout()));
    let terminal = Terminal::new(backend).map_err(TeleopError::Terminal)?;

    let (inputs, inputs_rx) = mpsc::channel::<Input>(INPUT_QUEUE);
    let (frames, frames_rx) = watch::channel(Frame {
        hud: Hud {
            operator_id: config.operator_id.clone(),
            ..Hud::default()
        },
        ..Frame::default()
    });
    // Sent before any key, so the driver's first mapper already knows.
    inputs
        .send(Input::ReleaseEvents(release_events))
        .await
        .map_err(|_| TeleopError::Protocol("the driver is gone".into()))?;

    let gamepad = if options.gamepad {
        Some(start_gamepad(inputs.clone())?)
    } else {
        None
    };
    let shared = Arc::new(Shared {
        stop: AtomicBool::new(false),
        redraw: Notify::new(),
        abort: Notify::new(),
        presses: Mutex::new(VecDeque::new()),
        failure: Mutex::new(None),
        last_hud: Mutex::new(Hud::default()),
        releases_seen: AtomicBool::new(false),
    });
    let input_thread = spawn_thread("teleop-input", {
        let shared = shared.clone();
        let inputs = inputs.clone();
        move || input_loop(&inputs, &shared)
    })?;
    let local = Local {
        release_events,
        gamepad: options.gamepad,
        key_to_frame_ms: None,
    };
    let render_thread = spawn_thread("teleop-render", {
        let shared = shared.clone();
        let handle = tokio::runtime::Handle::current();
        let min_interval = Duration::from_secs_f64(1.0 / f64::from(options.max_fps.max(1)));
        move || render_loop(terminal, frames_rx, &shared, local, &handle, min_interval)
    })?;
    let driver = drive(config, mapping, inputs_rx, frames);
    tokio::pin!(driver);
    let result = tokio::select! {
        r = &mut driver => r,
        () = shared.abort.notified() => {
            if shared.has_failed() {
                // The terminal is gone (an SSH connection dropped): still end the session.
                quit_within_grace(&inputs, &mut driver).await
            } else {
                Err(TeleopError::Protocol("interrupted".into()))
            }
        }
        () = wait_signal() => quit_within_grace(&inputs, &mut driver).await,
    };
    shared.stop.store(true, Ordering::SeqCst);
    shared.redraw.notify_one();
    drop(gamepad);
    let key_to_frame = render_thread.join().unwrap_or_default();
    let _ = input_thread.join();
    drop(guard);
    let failure = shared.failure();
    let drive = result?;
    if let Some(e) = failure {
        return Err(e);
    }
    let last_hud = shared
        .last_hud
        .lock()
        .map(|h| h.clone())
        .unwrap_or_default();
    Ok(TerminalReport {
        drive,
        key_to_frame,
        release_events: shared.releases_seen.load(Ordering::SeqCst),
        last_hud,
    })
}

/// State the three threads share.
struct Shared {
    /// The client is shutting down: threads exit.
    stop: AtomicBool,
    /// Wakes the render thread (resize, stop).
    redraw: Notify,
    /// Ends the client without waiting for the driver (second Ctrl-C, terminal failure).
    abort: Notify,
    /// Key presses not yet shown: (input id, when pressed).
    presses: Mutex<VecDeque<(u64, Instant)>>,
    /// The first terminal error, if any.
    failure: Mutex<Option<io::Error>>,
    /// HUD of the last frame drawn.
    last_hud: Mutex<Hud>,
    /// A key release has been reported: the terminal really speaks the kitty protocol.
    releases_seen: AtomicBool,
}

impl Shared {
    fn fail(&self, e: io::Error) {
        if let Ok(mut f) = self.failure.lock() {
            f.get_or_insert(e);
        }
        self.abort.notify_one();
    }

    fn has_failed(&self) -> bool {
        self.failure.lock().is_ok_and(|f| f.is_some())
    }

    fn failure(&self) -> Option<TeleopError> {
        self.failure
            .lock()
            .ok()
            .and_then(|mut f| f.take())
            .map(TeleopError::Terminal)
    }
}

fn spawn_thread<T: Send + 'static>(
    name: &str,
    f: impl FnOnce() -> T + Send + 'static,
) -> Result<JoinHandle<T>, TeleopError> {
    std::thread::Builder::new()
        .name(name.into())
        .spawn(f)
        .map_err(TeleopError::Terminal)
}

/// Reads terminal events until stopped; keys go to the driver as they come.
fn input_loop(inputs: &mpsc::Sender<Input>, shared: &Shared) {
    let mut next_id: u64 = 0;
    let mut interrupts = 0u32;
    while !shared.stop.load(Ordering::SeqCst) {
        match event::poll(Duration::from_millis(50)) {
            Ok(false) => continue,
            Ok(true) => {}
            Err(e) => return shared.fail(e),
        }
        let event = match event::read() {
            Ok(e) => e,
            Err(e) => return shared.fail(e),
        };
        let input = match event {
            Event::Key(key) => match key_action(&key) {
                Some(KeyAction::Key { key, down }) => {
                    if !down && !shared.releases_seen.swap(true, Ordering::SeqCst) {
                        // From now on a key is held until its release, not its hold window.
                        if inputs.blocking_send(Input::ReleaseEvents(true)).is_err() {
                            return;
                        }
                        shared.redraw.notify_one();
                    }
                    let id = down.then(|| {
                        next_id += 1;
                        if let Ok(mut p) = shared.presses.lock() {
                            if p.len() >= PENDING_PRESSES {
                                p.pop_front();
                            }
                            p.push_back((next_id, Instant::now()));
                        }
                        next_id
                    });
                    Input::Key { key, down, id }
                }
                Some(KeyAction::Interrupt) => {
                    interrupts += 1;
                    if interrupts > 1 {
                        shared.abort.notify_one();
                        return;
                    }
                    Input::Command(UiCommand::Quit)
                }
                None => continue,
            },
            Event::Resize(..) => {
                shared.redraw.notify_one();
                continue;
            }
            _ => continue,
        };
        if inputs.blocking_send(input).is_err() {
            return; // the driver has stopped
        }
    }
}

/// Draws every new frame (at most one per `min_interval`) and on resize, until stopped;
/// returns the key press → drawn frame latencies it measured.
fn render_loop(
    mut terminal: Terminal<CrosstermBackend<BufWriter<Stdout>>>,
    mut frames: watch::Receiver<Frame>,
    shared: &Shared,
    mut local: Local,
    handle: &tokio::runtime::Handle,
    min_interval: Duration,
) -> Vec<Duration> {
    let mut samples = Vec::new();
    let mut recent: VecDeque<Duration> = VecDeque::new();
    loop {
        let frame = frames.borrow_and_update().clone();
        local.release_events = shared.releases_seen.load(Ordering::SeqCst);
        let drawn_at = Instant::now();
        if let Err(e) = terminal.draw(|f| draw(f, &frame, &local)) {
            shared.fail(e);
            return samples;
        }
        if let Ok(mut h) = shared.last_hud.lock() {
            h.clone_from(&frame.hud);
        }
        if let Some(acked) = frame.acked_input {
            let now = Instant::now();
            if let Ok(mut p) = shared.presses.lock() {
                while let Some(&(id, at)) = p.front() {
                    if id > acked {
                        break;
                    }
                    p.pop_front();
                    let d = now - at;
                    samples.push(d);
                    recent.push_back(d);
                    if recent.len() > 20 {
                        recent.pop_front();
                    }
                }
            }
            let mut sorted: Vec<Duration> = recent.iter().copied().collect();
            sorted.sort();
            local.key_to_frame_ms = corral_wire::quantile::duration_quantile(&sorted, 0.5)
                .map(|d| d.as_secs_f64() * 1e3);
        }
        if shared.stop.load(Ordering::SeqCst) {
            return samples;
        }
        let open = handle.block_on(async {
            tokio::time::sleep_until((drawn_at + min_interval).into()).await;
            tokio::select! {
                r = frames.changed() => r.is_ok(),
                () = shared.redraw.notified() => true,
            }
        });
        if !open {
            // The driver is gone: draw its last frame once more (above), then wait for stop.
            let frame = frames.borrow().clone();
            let _ = terminal.draw(|f| draw(f, &frame, &local));
            handle.block_on(shared.redraw.notified());
            return samples;
        }
    }
}

/// Asks the driver to end the session and gives it [`QUIT_GRACE`] to do so.
async fn quit_within_grace(
    inputs: &mpsc::Sender<Input>,
    driver: &mut (impl Future<Output = Result<DriveReport, TeleopError>> + Unpin),
) -> Result<DriveReport, TeleopError> {
    let _ = inputs.try_send(Input::Command(UiCommand::Quit));
    match tokio::time::timeout(QUIT_GRACE, driver).await {
        Ok(r) => r,
        Err(_) => Err(TeleopError::Protocol(format!(
            "stopped before the session ended (no answer within {QUIT_GRACE:?})"
        ))),
    }
}

/// SIGTERM or SIGHUP (the terminal, e.g. an SSH connection, went away).
#[cfg(unix)]
async fn wait_signal() {
    use tokio::signal::unix::{SignalKind, signal};
    let (Ok(mut term), Ok(mut hup)) = (
        signal(SignalKind::terminate()),
        signal(SignalKind::hangup()),
    ) else {
        return std::future::pending().await;
    };
    tokio::select! {
        _ = term.recv() => {}
        _ = hup.recv() => {}
    }
}

#[cfg(not(unix))]
async fn wait_signal() {
    std::future::pending::<()>().await
}

/// Starts the gamepad thread: every state change goes to the driver.
fn start_gamepad(
    inputs: mpsc::Sender<Input>,
) -> Result<crate::gamepad::GamepadThread, TeleopError> {
    crate::gamepad::spawn(move |pad| {
        // Latest wins: a full queue drops this state, the next one carries it.
        let _ = inputs.try_send(Input::Pad(pad));
    })
}
