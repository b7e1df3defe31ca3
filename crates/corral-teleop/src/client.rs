//! The operator loop shared by every interactive client (terminal, web gateway) and the replay
//! client: join through the coordinator, follow the session (and its replacement when a worker
//! dies), run episodes on the operator's commands, answer observations with actions from the
//! operator's input (or from a recording), and hand the UI a [`Frame`] after everything that
//! changes what the operator should see.
//!
//! The UI side is two channels: [`Input`]s in (keys, gamepad, episode commands), [`Frame`]s out
//! (a `watch`: latest wins, so a slow renderer never delays the control loop).
//!
//! Real time: every observation (one per control tick) is answered with the current action, and
//! a change of input is sent at once rather than at the next tick. Lockstep: the worker steps
//! once per action, so the client paces its answers at the control rate (a person cannot drive
//! faster than real time), answering early when the input changes.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use corral_bus::{Bus, BusConfig, Latest, Publisher, Qos, Queue, keys};
use corral_wire::record::{
    ActionKind, ActionSpace, CameraImage, EpisodeOutcome, ImageEncoding, Unclippable,
};
use corral_wire::teleop_to_coordinator::{Assignment, Join, JoinReply};
use corral_wire::teleop_to_worker::{Action, ActionPayload, ControlCommand};
use corral_wire::worker_to_teleop::{Observation, SessionEventKind};
use corral_wire::{Message, unix_now_ns};
use tokio::sync::{mpsc, watch};

use crate::TeleopError;
use crate::auth::SessionAuth;
use crate::input::{Mapper, Mapping, PadState, UiCommand};

/// Settings of an interactive or replay client.
#[derive(Debug, Clone)]
pub struct ClientConfig {
    /// Operator id, as registered with the coordinator.
    pub operator_id: String,
    /// The operator's token.
    pub token: String,
    /// Client kind reported at join: `terminal`, `web`, `replay`, …
    pub client: String,
    /// How to join the bus.
    pub bus: BusConfig,
    /// How long to keep asking for work while none is available.
    pub join_timeout: Duration,
    /// Longest wait for a protocol reply.
    pub reply_timeout: Duration,
    /// Round trips above this (median of the last few) raise the HUD's latency warning.
    pub latency_warning: Duration,
    /// Start the next episode without waiting for the operator's `start`.
    pub auto_start: bool,
    /// Decode each camera frame to RGB for the UI ([`Frame::image_rgb`]); a browser decodes
    /// the PNG itself.
    pub decode_images: bool,
    /// Stop after this many recorded (not discarded) episodes; `None`: until quit or no work.
    pub episodes: Option<u32>,
}

impl ClientConfig {
    /// Defaults: 60 s join timeout, 10 s reply timeout, 100 ms latency warning, the operator
    /// starts each episode, images decoded, until quit.
    pub fn new(operator_id: &str, token: &str, client: &str, bus: BusConfig) -> ClientConfig {
        ClientConfig {
            operator_id: operator_id.to_string(),
            token: token.to_string(),
            client: client.to_string(),
            bus,
            join_timeout: Duration::from_secs(60),
            reply_timeout: Duration::from_secs(10),
            latency_warning: Duration::from_millis(100),
            auto_start: false,
            decode_images: true,
            episodes: None,
        }
    }
}

/// What a UI sends the driver.
#[derive(Debug, Clone, PartialEq)]
pub enum Input {
    /// A key went down (or repeated) or up. `key` is a canonical key name (see
    /// [`crate::input`]). `id`, if given, is echoed in [`Frame::acked_input`] by the first
    /// frame showing the key's effect (ids must increase).
    Key {
        /// Canonical key name.
        key: String,
        /// Down (or auto-repeat) or up.
        down: bool,
        /// Optional increasing id, for measuring input → frame latency.
        id: Option<u64>,
    },
    /// The gamepad's state changed.
    Pad(PadState),
    /// An episode command from a button or menu.
    Command(UiCommand),
    /// Whether key-release events are available (kitty keyboard protocol, browsers); without
    /// them a held key counts as released after a hold timeout.
    ReleaseEvents(bool),
}

/// Where the client is in its session.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Phase {
    /// Asking the coordinator for work.
    #[default]
    Joining,
    /// In a session, no episode running: waiting for the operator's `start`.
    Ready,
    /// An episode is running.
    Running,
    /// The operator paused: motion held, no episode started automatically.
    Paused,
    /// The session is over; the client is leaving.
    Closed,
}

impl Phase {
    /// Lower-case name, as shown in the HUD and sent to browsers.
    pub fn name(self) -> &'static str {
        match self {
            Phase::Joining => "joining",
            Phase::Ready => "ready",
            Phase::Running => "running",
            Phase::Paused => "paused",
            Phase::Closed => "closed",
        }
    }
}

/// Everything the HUD shows.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct Hud {
    /// Operator.
    pub operator_id: String,
    /// Session, once assigned.
    pub session_id: Option<String>,
    /// Worker hosting the session.
    pub worker_id: Option<String>,
    /// Task.
    pub task_id: String,
    /// Robot.
    pub embodiment: String,
    /// Language instruction of the current episode (or the assignment's).
    pub instruction: String,
    /// Phase.
    #[serde(serialize_with = "phase_name")]
    pub phase: Phase,
    /// Running (or last) episode.
    pub episode_id: Option<String>,
    /// Index of that episode in the session.
    pub episode_index: u32,
    /// Episodes recorded (not discarded) by this client.
    pub episodes_recorded: u32,
    /// Episode time, seconds (simulated).
    pub episode_time_s: f64,
    /// Step of the last observation.
    pub step: u32,
    /// Seconds left in the session (from the worker's limits), if known.
    pub session_left_s: Option<f64>,
    /// Latest warning from the coordinator or worker (break coming, session ending …).
    pub warning: Option<String>,
    /// Last round trip, action sent → observation reflecting it, milliseconds.
    pub rtt_ms: Option<f64>,
    /// Median of the last 20 round trips, milliseconds.
    pub rtt_p50_ms: Option<f64>,
    /// The median round trip is above the configured threshold.
    pub latency_warning: bool,
    /// Threshold of the latency warning, milliseconds.
    pub latency_threshold_ms: f64,
    /// The task's success condition holds now.
    pub success: bool,
    /// How the last episode ended: `success`, `failure`, `truncated`, `discarded`.
    pub last_outcome: Option<String>,
    /// Whether the session runs in lockstep.
    pub lockstep: bool,
    /// Control rate, Hz.
    pub control_rate_hz: f64,
    /// Key legend: (keys, meaning).
    pub legend: Vec<(String, String)>,
    /// The last action was clipped to the robot's bounds.
    pub clipped: bool,
    /// Motion input is held (dead-man closed).
    pub moving: bool,
    /// Why the client stopped, once it has.
    pub stop_reason: Option<String>,
}

fn phase_name<S: serde::Serializer>(phase: &Phase, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(phase.name())
}

/// What the driver hands the UI.
#[derive(Debug, Clone, Default)]
pub struct Frame {
    /// The HUD.
    pub hud: Hud,
    /// The latest camera frame, as the worker sent it (PNG).
    pub image: Option<CameraImage>,
    /// The same frame decoded to RGB8 (`width`, `height`, pixels), if decoding is on.
    pub image_rgb: Option<(u32, u32, Vec<u8>)>,
    /// The highest [`Input::Key`] id whose effect this frame (or an earlier one) shows.
    pub acked_input: Option<u64>,
    /// Frame counter, increasing.
    pub serial: u64,
}

/// What a driver run did.
#[derive(Debug, Clone, Default)]
pub struct DriveReport {
    /// Sessions joined.
    pub sessions: Vec<String>,
    /// Episodes recorded: (episode id, outcome, steps).
    pub episodes: Vec<(String, EpisodeOutcome, u32)>,
    /// Takes discarded by the operator.
    pub discarded: u32,
    /// Actions sent.
    pub actions_sent: u64,
    /// Round trips measured.
    pub rtt: Vec<Duration>,
    /// Why the driver stopped.
    pub stop_reason: String,
}

/// Joins, retrying while the coordinator says work may come; `None` when it says none will.
pub async fn join(
    bus: &Bus,
    operator_id: &str,
    token: &str,
    client: &str,
    join_timeout: Duration,
    reply_timeout: Duration,
) -> Result<Option<Assignment>, TeleopError> {
    let join = Message::Join(Join {
        operator_id: operator_id.to_string(),
        token: token.to_string(),
        client: client.into(),
        software_version: corral_wire::SOFTWARE_VERSION.into(),
    });
    let deadline = Instant::now() + join_timeout;
    let mut last = String::from("coordinator not reachable");
    while Instant::now() < deadline {
        match bus
            .query(&keys::coordinator_join(operator_id), &join, reply_timeout)
            .await
        {
            Ok(Message::JoinReply(JoinReply::Assigned(a))) => return Ok(Some(a)),
            Ok(Message::JoinReply(JoinReply::Refused { reason })) => {
                return Err(TeleopError::Refused(reason));
            }
            Ok(Message::JoinReply(JoinReply::NoWork { retry: false, .. })) => return Ok(None),
            Ok(Message::JoinReply(JoinReply::NoWork {
                reason,
                retry: true,
            })) => last = reason,
            Ok(other) => last = format!("unexpected reply {}", other.kind()),
            Err(e) => last = e.to_string(),
        }
        tokio::time::sleep(Duration::from_millis(250)).await;
    }
    Err(TeleopError::Protocol(format!(
        "no assignment within {join_timeout:?}: {last}"
    )))
}

/// Sends a session control command and waits for the worker's answer.
pub async fn control(
    bus: &Bus,
    operator_id: &str,
    sid: &str,
    auth: &SessionAuth,
    command: ControlCommand,
    reply_timeout: Duration,
) -> Result<(), TeleopError> {
    let bytes = auth.control(sid, operator_id, command.clone())?;
    match bus
        .query_bytes(
            &keys::session_control(operator_id, sid),
            bytes,
            reply_timeout,
        )
        .await?
    {
        Message::Ack => Ok(()),
        Message::Refused { reason } => Err(TeleopError::Protocol(format!(
            "{command:?} refused: {reason}"
        ))),
        other => Err(TeleopError::Protocol(format!(
            "unexpected reply {} to {command:?}",
            other.kind()
        ))),
    }
}

/// Where actions come from.
enum Source {
    /// A person: keys and gamepad through the mapper.
    Human(Box<Mapper>),
    /// A recorded episode: observation `k` is answered with action `k`; `loops` more
    /// episodes to go after the current one.
    Replay {
        actions: Vec<ActionPayload>,
        loops: u32,
    },
}

/// Runs the operator loop until `Quit`, the configured number of episodes, no more work, or
/// the input channel closing (the UI went away).
pub async fn drive(
    config: ClientConfig,
    mapping: Mapping,
    inputs: mpsc::Receiver<Input>,
    frames: watch::Sender<Frame>,
) -> Result<DriveReport, TeleopError> {
    run(config, SourceKind::Human(Box::new(mapping)), inputs, frames).await
}

/// Like [`drive`], but the actions are a recorded episode's, streamed as an operator would
/// send them: the answer to observation `k` is `actions[k]` (the last one repeats if the
/// episode runs longer). Episodes start automatically; `loops` episodes are driven in all.
/// `inputs` carries only commands (`Quit`); closing it ends the session like a quit. A session
/// whose action space differs from the recording's (kind or size) is left at once with an error.
pub async fn drive_replay(
    config: ClientConfig,
    actions: Vec<ActionPayload>,
    loops: u32,
    inputs: mpsc::Receiver<Input>,
    frames: watch::Sender<Frame>,
) -> Result<DriveReport, TeleopError> {
    if actions.is_empty() {
        return Err(TeleopError::Protocol(
            "the recording has no actions to replay".into(),
        ));
    }
    let mut config = config;
    config.auto_start = true;
    config.episodes = Some(loops.max(1));
    run(
        config,
        SourceKind::Replay(actions, loops.max(1)),
        inputs,
        frames,
    )
    .await
}

/// Why a recording cannot be replayed in `space`: kind or size differ.
pub fn replay_mismatch(actions: &[ActionPayload], space: &ActionSpace) -> Option<String> {
    let first = actions.first()?;
    let same_kind = match space.kind {
        ActionKind::Discrete { .. } => matches!(first, ActionPayload::Discrete(_)),
        kind => first.kind() == kind,
    };
    let size = first.values().len();
    let expected = space.low.len();
    if !same_kind || (!matches!(first, ActionPayload::Discrete(_)) && size != expected) {
        return Some(format!(
            "the recorded actions are {:?} of size {size}, the assigned robot takes {:?} of size {expected}",
            first.kind(),
            space.kind
        ));
    }
    None
}

enum SourceKind {
    Human(Box<Mapping>),
    Replay(Vec<ActionPayload>, u32),
}

/// How a session ended.
enum SessionEnd {
    Closed,
    Quit,
    Reassigned(Box<Assignment>),
}

struct Driver {
    config: ClientConfig,
    kind: SourceKind,
    frames: watch::Sender<Frame>,
    frame: Frame,
    report: DriveReport,
    seq: u64,
    rtt_window: VecDeque<Duration>,
    release_events: Option<bool>,
    quit: bool,
    inputs_closed: bool,
}

async fn run(
    config: ClientConfig,
    kind: SourceKind,
    mut inputs: mpsc::Receiver<Input>,
    frames: watch::Sender<Frame>,
) -> Result<DriveReport, TeleopError> {
    let bus = Bus::open(&config.bus).await?;
    let alive = bus.alive(&keys::alive_operator(&config.operator_id)).await;
    let mut driver = Driver {
        frame: Frame {
            hud: Hud {
                operator_id: config.operator_id.clone(),
                latency_threshold_ms: ms(config.latency_warning),
                ..Hud::default()
            },
            ..Frame::default()
        },
        config,
        kind,
        frames,
        report: DriveReport::default(),
        seq: 0,
        rtt_window: VecDeque::new(),
        release_events: None,
        quit: false,
        inputs_closed: false,
    };
    let result = match alive {
        Ok(_token) => driver.collect(&bus, &mut inputs).await,
        Err(e) => Err(e.into()),
    };
    bus.close().await;
    let reason = match &result {
        Ok(()) => driver.report.stop_reason.clone(),
        Err(e) => e.to_string(),
    };
    driver.frame.hud.phase = Phase::Closed;
    driver.frame.hud.stop_reason = Some(reason);
    driver.publish();
    result.map(|()| driver.report)
}

impl Driver {
    fn publish(&mut self) {
        self.frame.serial += 1;
        self.frames.send_replace(self.frame.clone());
    }

    fn done(&self) -> bool {
        self.quit
            || self.inputs_closed
            || self
                .config
                .episodes
                .is_some_and(|n| self.report.episodes.len() as u32 >= n)
    }

    async fn collect(
        &mut self,
        bus: &Bus,
        inputs: &mut mpsc::Receiver<Input>,
    ) -> Result<(), TeleopError> {
        loop {
            if self.done() {
                self.report.stop_reason = if self.quit {
                    "quit".into()
                } else if self.inputs_closed {
                    "client closed".into()
                } else {
                    "episodes done".into()
                };
                return Ok(());
            }
            self.frame.hud.phase = Phase::Joining;
            self.publish();
            let joined = tokio::select! {
                joined = join(bus, &self.config.operator_id, &self.config.token, &self.config.client,
                              self.config.join_timeout, self.config.reply_timeout) => joined?,
                quit = wait_quit(inputs, &mut self.release_events) => {
                    if quit { self.quit = true } else { self.inputs_closed = true }
                    continue;
                }
            };
            let Some(mut assignment) = joined else {
                self.report.stop_reason = "no more work".into();
                return Ok(());
            };
            loop {
                self.report.sessions.push(assignment.session_id.clone());
                match self.session(bus, &assignment, inputs).await? {
                    SessionEnd::Closed => break,
                    SessionEnd::Quit => {
                        self.quit = true;
                        break;
                    }
                    SessionEnd::Reassigned(next) => {
                        tracing::info!(from = %assignment.session_id, to = %next.session_id, "reassigned");
                        self.frame.hud.warning = Some(format!(
                            "worker {} lost; moved to worker {}",
                            assignment.worker_id, next.worker_id
                        ));
                        assignment = *next;
                    }
                }
            }
        }
    }

    async fn session(
        &mut self,
        bus: &Bus,
        a: &Assignment,
        inputs: &mut mpsc::Receiver<Input>,
    ) -> Result<SessionEnd, TeleopError> {
        let sid = a.session_id.clone();
        let auth = std::sync::Arc::new(SessionAuth::new(a));
        // Sequence numbers count from 1 in each session (the worker refuses far jumps).
        self.seq = 0;
        let mut obs: Latest = bus
            .subscribe_latest(&keys::session_obs(&a.operator_id, &sid))
            .await?;
        let mut events: Queue = bus
            .subscribe_queue(&keys::session_event(&a.operator_id, &sid), 256)
            .await?;
        let actions: Publisher = bus
            .publisher(&keys::session_action(&a.operator_id, &sid), Qos::Teleop)
            .await?;
        let mut source = match &self.kind {
            SourceKind::Human(mapping) => {
                let mut mapper =
                    Mapper::new(mapping, &a.embodiment, &a.action_space, a.control_rate_hz)?;
                if let Some(available) = self.release_events {
                    mapper.set_release_events(available);
                }
                self.frame.hud.legend = mapper.legend();
                Source::Human(Box::new(mapper))
            }
            SourceKind::Replay(actions, loops) => {
                if let Some(reason) = replay_mismatch(actions, &a.action_space) {
                    let _ = control(
                        bus,
                        &self.config.operator_id,
                        &sid,
                        &auth,
                        ControlCommand::EndSession,
                        self.config.reply_timeout,
                    )
                    .await;
                    return Err(TeleopError::Refused(format!(
                        "cannot replay on {} / {}: {reason}",
                        a.task_id, a.embodiment
                    )));
                }
                Source::Replay {
                    actions: actions.clone(),
                    loops: *loops,
                }
            }
        };
        {
            let hud = &mut self.frame.hud;
            hud.session_id = Some(sid.clone());
            hud.worker_id = Some(a.worker_id.clone());
            hud.task_id = a.task_id.clone();
            hud.embodiment = a.embodiment.clone();
            hud.instruction = a.instruction.clone();
            hud.lockstep = a.lockstep;
            hud.control_rate_hz = a.control_rate_hz;
            hud.phase = Phase::Ready;
            hud.episode_id = None;
            hud.success = false;
        }
        self.publish();
        let period = Duration::from_secs_f64(1.0 / a.control_rate_hz.max(1e-3));
        let mut s = SessionState {
            auth: auth.clone(),
            sid,
            episode: None,
            started_in_session: 0,
            ends_at_ns: None,
            restart_after_discard: false,
            pending: None,
            last_answer: None,
            answered_step: None,
            in_flight: None,
            input_marks: VecDeque::new(),
            closing: false,
            closing_since: None,
        };
        if self.config.auto_start {
            self.start(bus, a, &mut s).await?;
        }
        loop {
            let pace_at = s.pending.as_ref().map(|_| {
                s.last_answer
                    .map_or_else(tokio::time::Instant::now, |t| (t + period).into())
            });
            tokio::select! {
                biased;
                event = events.recv() => {
                    let Some(event) = event else { return Err(TeleopError::Protocol("bus closed".into())) };
                    let Message::SessionEvent(ev) = event.message else { continue };
                    if let Some(end) = self.on_event(bus, a, &mut s, &mut source, ev.kind).await? {
                        return Ok(end);
                    }
                }
                input = inputs.recv(), if !self.inputs_closed => {
                    match input {
                        None => {
                            self.inputs_closed = true;
                            self.leave(bus, a, &mut s).await?;
                        }
                        Some(input) => self.on_input(bus, a, &mut s, &mut source, &actions, input).await?,
                    }
                }
                o = obs.changed() => {
                    let Some(o) = o else { return Err(TeleopError::Protocol("bus closed".into())) };
                    let Message::Observation(o) = o.message else { continue };
                    self.on_observation(a, &mut s, &mut source, &actions, o).await?;
                }
                () = sleep_until(pace_at), if pace_at.is_some() => {
                    if let Some(o) = s.pending.take() {
                        self.answer(a, &mut s, &mut source, &actions, &o).await?;
                    }
                }
                () = tokio::time::sleep(Duration::from_millis(500)) => {
                    if s.closing_since.is_some_and(|t| t.elapsed() > self.config.reply_timeout) {
                        // Left, and the worker never confirmed: it is gone.
                        return Ok(if self.quit { SessionEnd::Quit } else { SessionEnd::Closed });
                    }
                    // Keep the session timer moving while nothing else happens.
                    self.refresh_session_left(&s);
                    self.publish();
                }
            }
        }
    }

    fn refresh_session_left(&mut self, s: &SessionState) {
        self.frame.hud.session_left_s = s
            .ends_at_ns
            .map(|end| (end as f64 - unix_now_ns() as f64) / 1e9);
    }

    async fn start(
        &mut self,
        bus: &Bus,
        a: &Assignment,
        s: &mut SessionState,
    ) -> Result<(), TeleopError> {
        if s.episode.is_some() || s.closing || s.started_in_session >= a.max_episodes {
            return Ok(());
        }
        match control(
            bus,
            &self.config.operator_id,
            &s.sid,
            &s.auth,
            ControlCommand::StartEpisode,
            self.config.reply_timeout,
        )
        .await
        {
            Ok(()) => {
                s.started_in_session += 1;
                Ok(())
            }
            Err(TeleopError::Protocol(reason)) => {
                // Refused (e.g. the session's time is up): the worker closes the session next.
                self.frame.hud.warning = Some(reason);
                self.publish();
                Ok(())
            }
            Err(e) => Err(e),
        }
    }

    async fn leave(
        &mut self,
        bus: &Bus,
        _a: &Assignment,
        s: &mut SessionState,
    ) -> Result<(), TeleopError> {
        if s.closing {
            return Ok(());
        }
        s.closing = true;
        if s.episode.is_some() {
            // Quitting mid-take throws the take away.
            let _ = control(
                bus,
                &self.config.operator_id,
                &s.sid,
                &s.auth,
                ControlCommand::Discard,
                self.config.reply_timeout,
            )
            .await;
        }
        s.closing_since = Some(Instant::now());
        if let Err(e) = control(
            bus,
            &self.config.operator_id,
            &s.sid,
            &s.auth,
            ControlCommand::EndSession,
            self.config.reply_timeout,
        )
        .await
        {
            // Refused or unanswered: the session is closing or closed already (its
            // SessionClosed event is on its way, or the worker is gone).
            tracing::debug!(session = %s.sid, error = %e, "EndSession not acknowledged");
        }
        Ok(())
    }

    async fn on_event(
        &mut self,
        bus: &Bus,
        a: &Assignment,
        s: &mut SessionState,
        source: &mut Source,
        kind: SessionEventKind,
    ) -> Result<Option<SessionEnd>, TeleopError> {
        match kind {
            SessionEventKind::EpisodeStarted {
                episode_id,
                instruction,
                index,
                ..
            } => {
                s.episode = Some(episode_id.clone());
                s.pending = None;
                s.answered_step = None;
                s.in_flight = None;
                let hud = &mut self.frame.hud;
                hud.episode_id = Some(episode_id);
                hud.instruction = instruction;
                hud.episode_index = index;
                hud.episode_time_s = 0.0;
                hud.step = 0;
                hud.success = false;
                if hud.phase != Phase::Paused {
                    hud.phase = Phase::Running;
                }
                if let Source::Human(m) = source {
                    m.release_all();
                }
            }
            SessionEventKind::EpisodeEnded {
                episode_id,
                outcome,
                steps,
            } => {
                if s.episode.as_deref() != Some(episode_id.as_str()) {
                    return Ok(None);
                }
                s.episode = None;
                s.pending = None;
                let name = match outcome {
                    EpisodeOutcome::Success => "success",
                    EpisodeOutcome::Failure => "failure",
                    EpisodeOutcome::Truncated => "truncated",
                    EpisodeOutcome::Aborted => "discarded",
                };
                self.frame.hud.last_outcome = Some(name.into());
                if outcome == EpisodeOutcome::Aborted {
                    // The worker does not count a discarded take against the session's episodes.
                    s.started_in_session = s.started_in_session.saturating_sub(1);
                    self.report.discarded += 1;
                } else {
                    self.report.episodes.push((episode_id, outcome, steps));
                    self.frame.hud.episodes_recorded += 1;
                }
                if self.frame.hud.phase == Phase::Running {
                    self.frame.hud.phase = Phase::Ready;
                }
                let restart = std::mem::take(&mut s.restart_after_discard);
                if let Source::Replay { loops, .. } = source {
                    *loops = loops.saturating_sub(1);
                }
                if self.done() {
                    self.leave(bus, a, s).await?;
                } else if restart
                    || (self.config.auto_start && self.frame.hud.phase != Phase::Paused)
                {
                    self.publish();
                    self.start(bus, a, s).await?;
                }
            }
            SessionEventKind::Warning { message } => self.frame.hud.warning = Some(message),
            SessionEventKind::Limits { ends_at_ns, .. } => {
                s.ends_at_ns = Some(ends_at_ns);
                self.refresh_session_left(s);
            }
            SessionEventKind::SessionClosed { reason, .. } => {
                tracing::info!(session = %s.sid, reason = %reason, "session closed");
                self.frame.hud.warning = Some(format!("session closed: {reason}"));
                self.frame.hud.phase = Phase::Ready;
                self.publish();
                return Ok(Some(if self.quit {
                    SessionEnd::Quit
                } else {
                    SessionEnd::Closed
                }));
            }
            SessionEventKind::Reassigned { assignment } => {
                return Ok(Some(SessionEnd::Reassigned(Box::new(
                    crate::auth::reassigned(a, assignment),
                ))));
            }
        }
        self.publish();
        Ok(None)
    }

    async fn on_input(
        &mut self,
        bus: &Bus,
        a: &Assignment,
        s: &mut SessionState,
        source: &mut Source,
        actions: &Publisher,
        input: Input,
    ) -> Result<(), TeleopError> {
        let Source::Human(mapper) = source else {
            // A replay takes commands only.
            if let Input::Command(c) = input {
                self.command(bus, a, s, source, c).await?;
            }
            return Ok(());
        };
        let now = Instant::now();
        let mut commands = Vec::new();
        let mut motion = false;
        match input {
            Input::Key { key, down, id } => {
                match mapper.key(&key, down, now) {
                    Some(c) => commands.push(c),
                    None => motion = true,
                }
                if let Some(id) = id {
                    // The next action sent carries this input's effect.
                    s.input_marks.push_back((self.seq + 1, id));
                }
            }
            Input::Pad(pad) => {
                commands.extend(mapper.pad(&pad, now));
                motion = true;
            }
            Input::Command(UiCommand::ToggleGripper) => {
                mapper.toggle_gripper();
                motion = true;
            }
            Input::Command(c) => commands.push(c),
            Input::ReleaseEvents(available) => {
                self.release_events = Some(available);
                mapper.set_release_events(available);
            }
        }
        for command in commands {
            if command == UiCommand::ToggleGripper {
                // Already applied by the mapper: send it like motion.
                motion = true;
                continue;
            }
            self.command(bus, a, s, source, command).await?;
        }
        if self.quit {
            return Ok(());
        }
        if motion && s.episode.is_some() && self.frame.hud.phase == Phase::Running {
            if a.lockstep {
                // The worker waits for us: answer the pending observation now.
                if let Some(o) = s.pending.take() {
                    self.answer(a, s, source, actions, &o).await?;
                }
            } else if let Some(episode) = s.episode.clone() {
                self.send(a, s, source, actions, &episode).await?;
            }
        }
        Ok(())
    }

    async fn command(
        &mut self,
        bus: &Bus,
        a: &Assignment,
        s: &mut SessionState,
        source: &mut Source,
        command: UiCommand,
    ) -> Result<(), TeleopError> {
        match command {
            UiCommand::Start => {
                if self.frame.hud.phase == Phase::Paused {
                    self.frame.hud.phase = if s.episode.is_some() {
                        Phase::Running
                    } else {
                        Phase::Ready
                    };
                }
                self.start(bus, a, s).await?;
            }
            UiCommand::Discard => {
                if s.episode.is_some() {
                    s.restart_after_discard = true;
                    self.control_or_warn(bus, s, ControlCommand::Discard)
                        .await?;
                }
            }
            UiCommand::Next => {
                if s.episode.is_some() {
                    self.control_or_warn(bus, s, ControlCommand::EndEpisode)
                        .await?;
                } else {
                    self.start(bus, a, s).await?;
                }
            }
            UiCommand::Pause => {
                self.frame.hud.phase = match self.frame.hud.phase {
                    Phase::Paused if s.episode.is_some() => Phase::Running,
                    Phase::Paused => Phase::Ready,
                    _ => Phase::Paused,
                };
                if let Source::Human(m) = source {
                    m.release_all();
                }
            }
            UiCommand::Quit => {
                self.quit = true;
                self.leave(bus, a, s).await?;
            }
            UiCommand::ToggleGripper => {}
        }
        self.publish();
        Ok(())
    }

    async fn control_or_warn(
        &mut self,
        bus: &Bus,
        s: &SessionState,
        command: ControlCommand,
    ) -> Result<(), TeleopError> {
        match control(
            bus,
            &self.config.operator_id,
            &s.sid,
            &s.auth,
            command,
            self.config.reply_timeout,
        )
        .await
        {
            Ok(()) => Ok(()),
            Err(TeleopError::Protocol(reason)) => {
                self.frame.hud.warning = Some(reason);
                Ok(())
            }
            Err(e) => Err(e),
        }
    }

    async fn on_observation(
        &mut self,
        a: &Assignment,
        s: &mut SessionState,
        source: &mut Source,
        actions: &Publisher,
        o: Observation,
    ) -> Result<(), TeleopError> {
        if s.episode.as_deref() != Some(o.episode_id.as_str()) {
            return Ok(());
        }
        if let Some(applied) = o.last_action_seq {
            if let Some((sent, at)) = s.in_flight
                && applied >= sent
            {
                let rtt = at.elapsed();
                self.report.rtt.push(rtt);
                self.rtt_window.push_back(rtt);
                if self.rtt_window.len() > 20 {
                    self.rtt_window.pop_front();
                }
                s.in_flight = None;
                let mut sorted: Vec<Duration> = self.rtt_window.iter().copied().collect();
                sorted.sort();
                let p50 = corral_wire::quantile::duration_quantile(&sorted, 0.5);
                self.frame.hud.rtt_ms = Some(ms(rtt));
                self.frame.hud.rtt_p50_ms = p50.map(ms);
                self.frame.hud.latency_warning =
                    p50.is_some_and(|p| p > self.config.latency_warning);
            }
            while let Some(&(seq, id)) = s.input_marks.front() {
                if seq > applied {
                    break;
                }
                self.frame.acked_input = Some(id);
                s.input_marks.pop_front();
            }
        }
        if let Source::Human(m) = source {
            if o.step == 0 {
                m.reset(&o.state);
            } else {
                m.observe(&o.state);
            }
        }
        {
            let hud = &mut self.frame.hud;
            hud.step = o.step;
            hud.episode_time_s = o.episode_time_s;
            hud.success = o.success;
        }
        self.refresh_session_left(s);
        if let Some(image) = &o.image {
            if self.config.decode_images {
                self.frame.image_rgb = decode_rgb(image);
            }
            self.frame.image = Some(image.clone());
        }
        self.publish();
        if o.done {
            return Ok(()); // EpisodeEnded follows
        }
        if a.lockstep {
            // Answer each step once, and a repeated step (a lost action) again after a while.
            if let Some((step, at)) = s.answered_step
                && (o.step < step || (o.step == step && at.elapsed() < RESEND_AFTER))
            {
                return Ok(());
            }
            if matches!(source, Source::Replay { .. }) {
                return self.answer(a, s, source, actions, &o).await;
            }
            s.pending = Some(Box::new(o));
            Ok(())
        } else {
            self.answer(a, s, source, actions, &o).await
        }
    }

    async fn answer(
        &mut self,
        a: &Assignment,
        s: &mut SessionState,
        source: &mut Source,
        actions: &Publisher,
        o: &Observation,
    ) -> Result<(), TeleopError> {
        let Some(episode) = s.episode.clone() else {
            return Ok(());
        };
        if o.episode_id != episode {
            return Ok(());
        }
        s.answered_step = Some((o.step, Instant::now()));
        s.last_answer = Some(Instant::now());
        let step = o.step as usize;
        if let Source::Replay {
            actions: recorded, ..
        } = source
        {
            let payload = recorded
                .get(step)
                .or_else(|| recorded.last())
                .cloned()
                .ok_or_else(|| TeleopError::Protocol("nothing to replay".into()))?;
            return self
                .publish_action(a, s, actions, &episode, payload, false)
                .await;
        }
        self.send(a, s, source, actions, &episode).await
    }

    /// Sends the mapper's current action (neutral while paused).
    async fn send(
        &mut self,
        a: &Assignment,
        s: &mut SessionState,
        source: &mut Source,
        actions: &Publisher,
        episode: &str,
    ) -> Result<(), TeleopError> {
        let Source::Human(mapper) = source else {
            return Ok(());
        };
        let now = Instant::now();
        if self.frame.hud.phase == Phase::Paused {
            mapper.release_all();
        }
        let payload = mapper.action(now);
        self.frame.hud.moving = mapper.any_motion_held(now);
        // The mapper clips to the bounds (and to the joint limits); it says when it did.
        let clipped = mapper.clipped();
        self.publish_action(a, s, actions, episode, payload, clipped)
            .await
    }

    async fn publish_action(
        &mut self,
        a: &Assignment,
        s: &mut SessionState,
        actions: &Publisher,
        episode: &str,
        payload: ActionPayload,
        clipped: bool,
    ) -> Result<(), TeleopError> {
        let clip = a.action_space.clip(&payload, Unclippable::Neutral);
        self.frame.hud.clipped = clip.clipped() || clipped;
        let payload = clip.action;
        self.seq += 1;
        let action = Action {
            session_id: s.sid.clone(),
            episode_id: episode.to_string(),
            operator_id: self.config.operator_id.clone(),
            seq: self.seq,
            sent_at_ns: unix_now_ns(),
            payload,
            mac: [0; 32],
        };
        if s.in_flight.is_none() {
            s.in_flight = Some((self.seq, Instant::now()));
        }
        self.report.actions_sent += 1;
        actions.put_bytes(s.auth.action(action)?).await?;
        Ok(())
    }
}

/// Answer a repeated lockstep observation only if our last answer to that step is this old.
const RESEND_AFTER: Duration = Duration::from_millis(200);

struct SessionState {
    sid: String,
    /// The session's capability and control counter.
    auth: std::sync::Arc<SessionAuth>,
    /// The running episode.
    episode: Option<String>,
    started_in_session: u32,
    ends_at_ns: Option<u64>,
    restart_after_discard: bool,
    /// Lockstep: the observation waiting for its paced answer.
    pending: Option<Box<Observation>>,
    last_answer: Option<Instant>,
    answered_step: Option<(u32, Instant)>,
    /// The oldest action whose round trip is being measured.
    in_flight: Option<(u64, Instant)>,
    /// (sequence number of the first action carrying an input's effect, input id).
    input_marks: VecDeque<(u64, u64)>,
    closing: bool,
    /// When the client asked to end the session.
    closing_since: Option<Instant>,
}

async fn sleep_until(at: Option<tokio::time::Instant>) {
    match at {
        Some(at) => tokio::time::sleep_until(at).await,
        None => std::future::pending().await,
    }
}

/// Waits for `Quit` while joining; `true` on quit, `false` if the UI went away. What the UI
/// says about key releases is kept for the session's mapper (dropping it would leave the
/// mapper assuming releases are reported, and a tapped key held for ever); other inputs mean
/// nothing before a session.
async fn wait_quit(inputs: &mut mpsc::Receiver<Input>, release_events: &mut Option<bool>) -> bool {
    loop {
        match inputs.recv().await {
            None => return false,
            Some(Input::Command(UiCommand::Quit)) => return true,
            Some(Input::ReleaseEvents(available)) => *release_events = Some(available),
            Some(_) => {}
        }
    }
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

/// Decodes a camera frame to RGB8 (`width`, `height`, pixels): 8-bit PNG or raw RGB. `None`
/// for depth frames and for anything malformed (logged at debug level).
pub fn decode_rgb(image: &CameraImage) -> Option<(u32, u32, Vec<u8>)> {
    let (w, h) = (image.width, image.height);
    let px = (w as usize).checked_mul(h as usize)?;
    match image.encoding {
        ImageEncoding::RawRgb8 => {
            (image.data.len() == px.checked_mul(3)?).then(|| (w, h, image.data.clone()))
        }
        ImageEncoding::PngDepthMm16 => None,
        ImageEncoding::PngRgb8 => {
            let decoder = png::Decoder::new(std::io::Cursor::new(&image.data));
            let mut reader = match decoder.read_info() {
                Ok(r) => r,
                Err(e) => {
                    tracing::debug!(camera = %image.camera, error = %e, "undecodable camera frame");
                    return None;
                }
            };
            let mut buf = vec![0; reader.output_buffer_size()?];
            let info = reader.next_frame(&mut buf).ok()?;
            if info.bit_depth != png::BitDepth::Eight {
                return None;
            }
            let (w, h) = (info.width, info.height);
            let px = (w as usize).checked_mul(h as usize)?;
            let rgb = match info.color_type {
                png::ColorType::Rgb => buf.get(..px * 3)?.to_vec(),
                png::ColorType::Rgba => buf
                    .get(..px * 4)?
                    .chunks_exact(4)
                    .flat_map(|p| [p[0], p[1], p[2]])
                    .collect(),
                png::ColorType::Grayscale => {
                    buf.get(..px)?.iter().flat_map(|&g| [g, g, g]).collect()
                }
                _ => return None,
            };
            Some((w, h, rgb))
        }
    }
}
