//! One operator session on a worker: episodes one after another, each a control loop.
//!
//! Every episode runs on a freshly built environment (the first on the one [`open`] built), so
//! an episode is a function of its recorded `env_config`, seed and commanded actions alone:
//! `corral replay` rebuilds it from exactly those. Each step records every frame the
//! environment produces ([`corral_sim::Env::frames`]: each camera's RGB frame and, when
//! configured, its depth frame); the operator's observation carries the first camera's RGB
//! frame only.

use std::time::Duration;

use corral_bus::{Bus, Latest, Publisher, Qos, Queryable, Received, Request, keys};
use corral_sim::Env;
use corral_wire::auth::{self, Key32};
use corral_wire::coordinator_to_worker::OpenSession;
use corral_wire::record::{
    CameraImage, ClipOutcome, EpisodeMeta, EpisodeOutcome, Step, StepTimes, Unclippable,
};
use corral_wire::teleop_to_worker::{Action, ActionPayload, ControlCommand};
use corral_wire::worker_to_archiver::EpisodeRecord;
use corral_wire::worker_to_teleop::{Observation, SessionEvent, SessionEventKind};
use corral_wire::{Message, unix_now_ns};
use tokio::sync::mpsc;
use tokio::time::MissedTickBehavior;
use tokio_util::sync::CancellationToken;

use crate::WorkerError;

/// Actions a session takes in one second; the rest are dropped undecoded (a flood costs the
/// worker little). Far above any control rate, and above a lockstep client's pace at a 0.1 ms
/// round trip (the fastest measured round trip is about 0.3 ms).
pub(crate) const MAX_ACTIONS_PER_S: u32 = 10_000;

/// In lockstep, how long without an accepted action before the last observation is sent again
/// (observations travel with Drop and may, rarely, be lost; the operator would wait forever).
const LOCKSTEP_RESEND: Duration = Duration::from_millis(300);

/// Why a session ends at its time limit.
const SESSION_LIMIT_REACHED: &str = "session time limit reached";
/// Why an episode is cut when the grace period after the limit is over.
const GRACE_OVER: &str = "session time limit reached and the grace period is over";

/// A tokio instant for a wall-clock time (ns since the Unix epoch); far in the future for
/// `u64::MAX` ("no limit"), now for times already past.
fn instant_at(wall_ns: u64) -> tokio::time::Instant {
    let now = unix_now_ns();
    let wait = Duration::from_nanos(wall_ns.saturating_sub(now));
    // tokio instants overflow far in the future; a year is "never" for a session.
    tokio::time::Instant::now() + wait.min(Duration::from_secs(365 * 24 * 3600))
}

/// Tells the operator the session's time limits (if it has any).
async fn announce_limits(
    events: &Events,
    sid: &str,
    limits: corral_wire::coordinator_to_worker::SessionLimits,
) {
    if limits.ends_at_ns != u64::MAX {
        event(
            events,
            sid,
            SessionEventKind::Limits {
                ends_at_ns: limits.ends_at_ns,
                grace_s: limits.grace_s,
            },
        )
        .await;
    }
}

async fn warn_operator(
    events: &Events,
    sid: &str,
    limits: corral_wire::coordinator_to_worker::SessionLimits,
) {
    let left_s = limits.ends_at_ns.saturating_sub(unix_now_ns()) as f64 / 1e9;
    event(
        events,
        sid,
        SessionEventKind::Warning {
            message: format!(
                "session ends in {:.0} s; take a break after this episode",
                left_s
            ),
        },
    )
    .await;
}

pub(crate) struct SessionContext {
    pub bus: Bus,
    pub worker_id: String,
    pub open: OpenSession,
    pub upload: mpsc::Sender<crate::uploader::Handoff>,
    pub stats: std::sync::Arc<crate::uploader::UploadStats>,
    pub actions: std::sync::Arc<ActionStats>,
    pub cancel: CancellationToken,
    /// How long the operator's presence may be gone before the session is closed.
    pub abandon_grace: Duration,
    /// Set when the coordinator asks to close the session after its running episode.
    pub stop_after: std::sync::Arc<StopAfter>,
}

/// A request to end a session at its next episode boundary, with its reason.
#[derive(Debug, Default)]
pub(crate) struct StopAfter {
    reason: std::sync::Mutex<Option<String>>,
    notify: tokio::sync::Notify,
}

impl StopAfter {
    pub(crate) fn request(&self, reason: &str) {
        if let Ok(mut r) = self.reason.lock() {
            r.get_or_insert_with(|| reason.to_string());
        }
        self.notify.notify_one();
    }

    fn requested(&self) -> Option<String> {
        self.reason.lock().ok().and_then(|r| r.clone())
    }
}

/// The worker's action counters, summed over its sessions (reported in
/// [`crate::WorkerReport`]).
#[derive(Debug, Default)]
pub(crate) struct ActionStats {
    /// Actions that never reached physics (stale, wrong episode, invalid, foreign).
    pub rejected: std::sync::atomic::AtomicU64,
    /// Accepted actions with a value outside the bounds, applied clipped to them.
    pub clipped: std::sync::atomic::AtomicU64,
    /// Actions beyond a session's [`MAX_ACTIONS_PER_S`], dropped undecoded.
    pub capped: std::sync::atomic::AtomicU64,
    /// Action samples that reached the sessions at all (before the cap).
    pub arrived: std::sync::atomic::AtomicU64,
}

/// What happened to a session's actions that were not applied as sent, counted and logged once
/// per kind.
#[derive(Debug, Default)]
struct Rejections {
    stale: u64,
    /// A sequence number more than [`auth::MAX_SEQ_JUMP`] ahead of the last applied.
    far_ahead: u64,
    /// No valid MAC: not from the session's operator.
    forged: u64,
    wrong_episode: u64,
    invalid: u64,
    foreign: u64,
    /// Not a rejection: accepted, but applied clipped to the action space's bounds.
    clipped: u64,
}

impl Rejections {
    fn note(&mut self, session: &str, kind: &'static str, detail: &str) {
        let counter = match kind {
            "stale" => &mut self.stale,
            "far_ahead" => &mut self.far_ahead,
            "forged" => &mut self.forged,
            "wrong_episode" => &mut self.wrong_episode,
            "invalid" => &mut self.invalid,
            _ => &mut self.foreign,
        };
        *counter += 1;
        if *counter == 1 {
            tracing::warn!(
                session,
                kind,
                detail,
                "rejecting action (logged once per kind)"
            );
        }
    }

    fn note_clipped(&mut self, session: &str, detail: &str) {
        self.clipped += 1;
        if self.clipped == 1 {
            tracing::info!(
                session,
                detail,
                "clipping action to the action space's bounds (logged once)"
            );
        }
    }

    fn rejected(&self) -> u64 {
        self.stale + self.far_ahead + self.forged + self.wrong_episode + self.invalid + self.foreign
    }
}

struct Channels {
    actions: Latest,
    control: Queryable,
    /// Checks every control request's MAC and sequence number.
    door: Door,
    obs: Publisher,
    events: Events,
}

/// A session's event publisher, which seals every event with the session's event key.
struct Events {
    publisher: Publisher,
    key: Key32,
}

/// The session's door for control requests: only its operator (who holds the capability) gets
/// in, each request once.
struct Door {
    capability: Key32,
    last_seq: Option<u64>,
    /// Requests turned away (bad MAC, replayed or far-ahead seq), logged once.
    refused: u64,
}

impl Door {
    fn check(&mut self, sid: &str, message: &Message) -> Result<(), String> {
        let why = match message {
            Message::SessionControl(c) => {
                if !cfg!(feature = "negative-control-no-verification")
                    && auth::verify(message, &self.capability).is_err()
                {
                    Some("bad MAC: not signed with this session's capability".to_string())
                } else if !auth::seq_acceptable(self.last_seq, c.seq) {
                    Some(format!(
                        "control seq {} refused (last accepted {:?}; each control needs a new seq, at most {} ahead)",
                        c.seq,
                        self.last_seq,
                        auth::MAX_SEQ_JUMP
                    ))
                } else {
                    None
                }
            }
            _ => None,
        };
        match why {
            None => {
                if let Message::SessionControl(c) = message {
                    self.last_seq = Some(c.seq);
                }
                Ok(())
            }
            Some(why) => {
                self.refused += 1;
                if self.refused == 1 {
                    tracing::warn!(
                        session = sid,
                        why,
                        "refusing a control request (logged once per session)"
                    );
                }
                Err(why)
            }
        }
    }
}

enum EpisodeEnd {
    /// Finished normally (success, failure or truncation).
    Finished(Box<EpisodeRecord>),
    /// Thrown away by the operator (re-record) or cut by shutdown / close.
    Aborted { reason: String, steps: u32 },
}

/// A session whose bus declarations are in place: once this exists, the operator can reach
/// it, so the worker only confirms `OpenSession` after [`open`] succeeded.
pub(crate) struct Prepared {
    ctx: SessionContext,
    env: Box<dyn Env>,
    ch: Channels,
}

/// Builds the simulator and declares the session's keys.
pub(crate) async fn open(ctx: SessionContext) -> Result<Prepared, WorkerError> {
    let sid = ctx.open.assignment.session_id.clone();
    let op = ctx.open.assignment.operator_id.clone();
    let env = corral_sim::build_env(&env_config(&ctx.open)?)?;
    let ch = Channels {
        actions: ctx
            .bus
            .subscribe_latest_capped(&keys::session_action(&op, &sid), MAX_ACTIONS_PER_S)
            .await?,
        control: ctx
            .bus
            .queryable(&keys::session_control(&op, &sid), 8)
            .await?,
        obs: ctx
            .bus
            .publisher(&keys::session_obs(&op, &sid), Qos::Teleop)
            .await?,
        events: Events {
            publisher: ctx
                .bus
                .publisher(&keys::session_event(&op, &sid), Qos::Reliable)
                .await?,
            key: ctx.open.event_key,
        },
        door: Door {
            capability: ctx.open.assignment.capability,
            last_seq: None,
            refused: 0,
        },
    };
    Ok(Prepared { ctx, env, ch })
}

/// Runs a session until its episode limit, the operator ending it, or cancellation.
pub(crate) async fn run(prepared: Prepared) -> Result<(), WorkerError> {
    let Prepared {
        ctx,
        mut env,
        mut ch,
    } = prepared;
    let a = &ctx.open.assignment;
    let sid = a.session_id.clone();
    tracing::info!(session = %sid, operator = %a.operator_id, task = %a.task_id, "session open");
    let abandoned = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let watcher = tokio::spawn(watch_operator(
        ctx.bus.clone(),
        a.operator_id.clone(),
        sid.clone(),
        ctx.abandon_grace,
        ctx.cancel.clone(),
        abandoned.clone(),
    ));
    let mut rejections = Rejections::default();
    let mut last_seq: Option<u64> = None;
    let mut index: u32 = 0;
    let provenance = std::sync::Arc::new(crate::uploader::SessionProvenance::of(&ctx.open));
    let limits = ctx.open.limits;
    announce_limits(&ch.events, &sid, limits).await;
    let mut warned = false;
    // Whether `env` has run an episode since it was built.
    let mut used = false;
    let close_reason = loop {
        if index >= a.max_episodes {
            break format!("episode limit of {} reached", a.max_episodes);
        }
        if let Some(reason) = ctx.stop_after.requested() {
            break format!("closed by the coordinator: {reason}");
        }
        // Between episodes: wait for the operator, the warning time, or the session's end.
        let request = tokio::select! {
            () = ctx.cancel.cancelled() => break "session closed by the worker".to_string(),
            () = ctx.stop_after.notify.notified() => continue,
            () = tokio::time::sleep_until(instant_at(limits.ends_at_ns)) => {
                break SESSION_LIMIT_REACHED.to_string();
            }
            () = tokio::time::sleep_until(instant_at(limits.warn_at_ns)), if !warned => {
                warned = true;
                warn_operator(&ch.events, &sid, limits).await;
                continue;
            }
            r = ch.control.recv() => r,
        };
        let Some(request) = request else {
            break "bus closed".to_string();
        };
        match command_of(&request, &sid, &mut ch.door) {
            Ok(ControlCommand::StartEpisode) if unix_now_ns() >= limits.ends_at_ns => {
                reply(request, refused(SESSION_LIMIT_REACHED)).await;
                break SESSION_LIMIT_REACHED.to_string();
            }
            Ok(ControlCommand::StartEpisode) => {
                reply(request, Message::Ack).await;
                // Again before every episode: a client that subscribed to the events only
                // after its JoinReply missed the one sent when the session opened.
                announce_limits(&ch.events, &sid, limits).await;
            }
            Ok(ControlCommand::EndSession) => {
                reply(request, Message::Ack).await;
                break "ended by the operator".to_string();
            }
            Ok(ControlCommand::Discard | ControlCommand::EndEpisode) => {
                reply(request, refused("no episode is running")).await;
                continue;
            }
            Err(reason) => {
                reply(request, refused(&reason)).await;
                continue;
            }
        }
        if used {
            // Built once already at `open`, so the configuration is known to be good.
            env = corral_sim::build_env(&env_config(&ctx.open)?)?;
        }
        used = true;
        let (end, end_session) = run_episode(
            &ctx,
            env.as_mut(),
            &mut ch,
            index,
            &mut last_seq,
            &mut rejections,
            &mut warned,
        )
        .await?;
        match end {
            EpisodeEnd::Finished(record) => {
                index += 1;
                let ended = SessionEventKind::EpisodeEnded {
                    episode_id: record.meta.episode_id.clone(),
                    outcome: record.meta.outcome,
                    steps: record.meta.length,
                };
                let (spooled_tx, spooled_rx) = tokio::sync::oneshot::channel();
                let handoff = crate::uploader::Handoff {
                    record: *record,
                    index: index - 1,
                    provenance: provenance.clone(),
                    spooled: spooled_tx,
                };
                // Waits if the spool is full: backpressure, never loss.
                if ctx.upload.send(handoff).await.is_err() {
                    break "worker shutting down".to_string();
                }
                // The operator hears that the episode ended only once it is durable in the
                // spool, so an announced episode survives the worker dying right after.
                if spooled_rx.await.is_err() {
                    tracing::error!(session = %sid, "the episode was not spooled");
                }
                ctx.stats
                    .queued
                    .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                event(&ch.events, &sid, ended).await;
            }
            EpisodeEnd::Aborted { reason, steps } => {
                tracing::info!(session = %sid, reason = %reason, steps, "episode aborted, not recorded");
                if reason == GRACE_OVER {
                    break GRACE_OVER.to_string();
                }
            }
        }
        if end_session {
            break "ended by the operator".to_string();
        }
        if unix_now_ns() >= limits.ends_at_ns {
            break SESSION_LIMIT_REACHED.to_string();
        }
        if ctx.cancel.is_cancelled() {
            break "session closed by the worker".to_string();
        }
    };
    watcher.abort();
    let close_reason = if abandoned.load(std::sync::atomic::Ordering::Relaxed) {
        format!(
            "the operator was gone for {} s; the session is closed (a running episode is discarded)",
            ctx.abandon_grace.as_secs()
        )
    } else {
        close_reason
    };
    event(
        &ch.events,
        &sid,
        SessionEventKind::SessionClosed {
            reason: close_reason.clone(),
            episodes_recorded: index,
        },
    )
    .await;
    let flooded = ch.actions.dropped();
    let arrived = ch.actions.arrived();
    tracing::info!(session = %sid, reason = %close_reason, ?rejections, flooded, "session closed");
    // For a while, control requests still get an answer instead of silence.
    let Channels { control, .. } = ch;
    tokio::spawn(answer_closed(control, close_reason));
    use std::sync::atomic::Ordering::Relaxed;
    ctx.actions
        .rejected
        .fetch_add(rejections.rejected(), Relaxed);
    ctx.actions.clipped.fetch_add(rejections.clipped, Relaxed);
    ctx.actions.capped.fetch_add(flooded, Relaxed);
    ctx.actions.arrived.fetch_add(arrived, Relaxed);
    Ok(())
}

fn command_of(request: &Request, sid: &str, door: &mut Door) -> Result<ControlCommand, String> {
    door.check(sid, &request.message)?;
    match &request.message {
        Message::SessionControl(c) if c.session_id == sid => Ok(c.command.clone()),
        Message::SessionControl(c) => Err(format!(
            "control for session `{}` sent to `{sid}`",
            c.session_id
        )),
        other => Err(format!("session control does not accept {}", other.kind())),
    }
}

/// How long a closed session's control key keeps answering `Refused`.
const CLOSED_LINGER: Duration = Duration::from_secs(30);

async fn answer_closed(control: Queryable, reason: String) {
    let until = tokio::time::Instant::now() + CLOSED_LINGER;
    let why = format!("the session is closed: {reason}");
    loop {
        tokio::select! {
            () = tokio::time::sleep_until(until) => return,
            r = control.recv() => match r {
                Some(request) => reply(request, refused(&why)).await,
                None => return,
            },
        }
    }
}

/// Cancels the session once its operator's presence token has been gone for `grace` (also when
/// it never appeared): an abandoned session frees its slot instead of waiting for its limit.
async fn watch_operator(
    bus: Bus,
    operator: String,
    sid: String,
    grace: Duration,
    cancel: CancellationToken,
    abandoned: std::sync::Arc<std::sync::atomic::AtomicBool>,
) {
    let watch = match bus.watch_alive(&keys::alive_operator(&operator)).await {
        Ok(w) => w,
        Err(e) => {
            tracing::warn!(session = %sid, error = %e, "cannot watch the operator's presence; the session closes only at its limit");
            return;
        }
    };
    let mut present = false;
    loop {
        let presence = if present {
            watch.recv().await
        } else {
            match tokio::time::timeout(grace, watch.recv()).await {
                Ok(p) => p,
                Err(_) => {
                    tracing::warn!(session = %sid, operator = %operator, grace_s = grace.as_secs(), "operator gone; closing the session");
                    abandoned.store(true, std::sync::atomic::Ordering::Relaxed);
                    cancel.cancel();
                    return;
                }
            }
        };
        match presence {
            Some(corral_bus::Presence::Joined(_)) => present = true,
            Some(corral_bus::Presence::Left(_)) => present = false,
            None => return,
        }
    }
}

fn refused(reason: &str) -> Message {
    Message::Refused {
        reason: reason.to_string(),
    }
}

async fn reply(request: Request, message: Message) {
    if let Err(e) = request.reply(&message).await {
        tracing::warn!(error = %e, "control reply not sent");
    }
}

async fn event(events: &Events, sid: &str, kind: SessionEventKind) {
    let mut message = Message::SessionEvent(SessionEvent {
        session_id: sid.to_string(),
        at_ns: unix_now_ns(),
        kind,
        mac: [0; 32],
    });
    let sealed = match auth::seal(&mut message, &events.key) {
        Ok(bytes) => bytes,
        Err(e) => {
            tracing::warn!(session = sid, error = %e, "session event not sealed");
            return;
        }
    };
    if let Err(e) = events.publisher.put_bytes(sealed).await {
        tracing::warn!(session = sid, error = %e, "session event not sent");
    }
}

/// The action being applied, with its arrival time.
#[derive(Debug)]
struct Current {
    /// As received: recorded as the step's `action_commanded`.
    action: Action,
    /// What physics gets: `action.payload` clipped to the action space's bounds.
    applied: ActionPayload,
    received_ns: u64,
}

/// Checks an incoming action; returns it if it may drive the robot.
///
/// Rejected (never applied, and its `seq` not taken as the last applied): anything but an
/// `Action`, an action for another session or episode, a `seq` not above the last applied one
/// (stale or reordered), and, after clipping to the bounds, anything [`corral_sim::validate_action`]
/// refuses (non-finite values, wrong kind or size, a discrete choice out of range). A finite
/// value outside the bounds is clipped and the action applied.
fn accept(
    received: Received,
    sid: &str,
    episode_id: &str,
    space: &corral_wire::record::ActionSpace,
    capability: &Key32,
    last_seq: &mut Option<u64>,
    rejections: &mut Rejections,
) -> Option<Current> {
    if !matches!(received.message, Message::Action(_)) {
        rejections.note(sid, "foreign", received.message.kind());
        return None;
    }
    if !cfg!(feature = "negative-control-no-verification")
        && auth::verify(&received.message, capability).is_err()
    {
        rejections.note(
            sid,
            "forged",
            "bad MAC: not signed with this session's capability",
        );
        return None;
    }
    let Message::Action(action) = received.message else {
        return None;
    };
    if action.session_id != sid {
        rejections.note(sid, "foreign", &action.session_id);
        return None;
    }
    if action.episode_id != episode_id {
        rejections.note(sid, "wrong_episode", &action.episode_id);
        return None;
    }
    if last_seq.is_some_and(|last| action.seq <= last) {
        rejections.note(sid, "stale", &format!("seq {}", action.seq));
        return None;
    }
    if !auth::seq_acceptable(*last_seq, action.seq) {
        rejections.note(
            sid,
            "far_ahead",
            &format!(
                "seq {} is more than {} above the last applied {:?}",
                action.seq,
                auth::MAX_SEQ_JUMP,
                last_seq
            ),
        );
        return None;
    }
    // The one clipping rule, with NaN/±∞ and out-of-range choices kept for validation to
    // reject: a network action is never silently mapped to something it did not say.
    let clip = space.clip(&action.payload, Unclippable::Keep);
    let (applied, clipped) = (clip.action, clip.outcome == ClipOutcome::Clipped);
    if let Err(e) = corral_sim::validate_action(space, &applied) {
        rejections.note(sid, "invalid", &e.to_string());
        return None;
    }
    if clipped {
        rejections.note_clipped(sid, &format!("seq {}", action.seq));
    }
    *last_seq = Some(action.seq);
    Some(Current {
        action,
        applied,
        received_ns: received.received_ns,
    })
}

/// What woke the control loop.
enum Wake {
    Tick,
    /// Time to warn the operator that the session ends soon.
    Warn,
    /// The session's time and grace period are over: the episode is cut.
    GraceOver,
    /// Lockstep only: no action for a while; the last observation may have been lost.
    Resend,
    Action(Option<Received>),
    Control(Option<Request>),
    Cancelled,
}

/// Runs one episode: starts it, then takes a step on every wake (the clock, or in lockstep an
/// accepted action) until the task, the operator, the session's time or the bus ends it.
/// Returns how it ended and whether the operator asked to end the session after it.
async fn run_episode(
    ctx: &SessionContext,
    env: &mut dyn Env,
    ch: &mut Channels,
    index: u32,
    last_seq: &mut Option<u64>,
    rejections: &mut Rejections,
    warned: &mut bool,
) -> Result<(EpisodeEnd, bool), WorkerError> {
    let limits = ctx.open.limits;
    let hard_stop = instant_at(
        limits
            .ends_at_ns
            .saturating_add((limits.grace_s.max(0.0) * 1e9) as u64),
    );
    let mut episode = Episode::start(ctx, env, ch, index).await;
    // Actions still in the slot from the previous episode carry its id and are rejected by
    // `accept`; an action for this episode may already be here (the operator answers the
    // first observation quickly), so the slot is not cleared.
    let mut ticker = control_ticker(ctx.open.assignment.control_rate_hz).await;
    loop {
        match next_wake(ctx, ch, &mut ticker, hard_stop, *warned).await {
            Wake::Warn => {
                *warned = true;
                warn_operator(&ch.events, episode.sid, limits).await;
                continue;
            }
            Wake::GraceOver => return Ok(episode.abort(ch, GRACE_OVER, Announce::Yes).await),
            Wake::Cancelled => return Ok(episode.abort(ch, "session closed", Announce::No).await),
            Wake::Control(None) | Wake::Action(None) => {
                return Ok(episode.abort(ch, "bus closed", Announce::No).await);
            }
            Wake::Control(Some(request)) => {
                if let Some(end) = episode.on_control(request, ch).await {
                    return Ok(end);
                }
                continue;
            }
            Wake::Resend => {
                publish_obs(&ch.obs, episode.last_obs.clone()).await;
                continue;
            }
            Wake::Action(Some(received)) => {
                if !episode.accept(received, last_seq, rejections) {
                    continue; // lockstep: only an accepted action advances the clock
                }
            }
            Wake::Tick => {
                if let Some(received) = ch.actions.take() {
                    episode.accept(received, last_seq, rejections);
                }
            }
        }
        if let Some(end) = episode.step(env, ch).await? {
            return Ok(end);
        }
    }
}

/// The control-rate clock of an episode, its first (immediate) tick taken.
async fn control_ticker(control_rate_hz: f64) -> tokio::time::Interval {
    let period = Duration::from_secs_f64(1.0 / control_rate_hz);
    let mut ticker = tokio::time::interval(period);
    ticker.set_missed_tick_behavior(MissedTickBehavior::Skip);
    ticker.tick().await; // the first tick completes at once
    ticker
}

/// Waits for what triggers the next step: the clock, or (lockstep) a fresh action; or for what
/// interrupts the episode.
async fn next_wake(
    ctx: &SessionContext,
    ch: &mut Channels,
    ticker: &mut tokio::time::Interval,
    hard_stop: tokio::time::Instant,
    warned: bool,
) -> Wake {
    let lockstep = ctx.open.assignment.lockstep;
    tokio::select! {
        biased;
        () = ctx.cancel.cancelled() => Wake::Cancelled,
        r = ch.control.recv() => Wake::Control(r),
        r = ch.actions.changed(), if lockstep => Wake::Action(r),
        _ = ticker.tick(), if !lockstep => Wake::Tick,
        () = tokio::time::sleep(LOCKSTEP_RESEND), if lockstep => Wake::Resend,
        () = tokio::time::sleep_until(hard_stop) => Wake::GraceOver,
        () = tokio::time::sleep_until(instant_at(ctx.open.limits.warn_at_ns)), if !warned => Wake::Warn,
    }
}

/// Whether an aborted episode is announced (`EpisodeEnded` with outcome `Aborted`) before the
/// session moves on: yes when the operator is still there to hear it (grace over, discarded),
/// no when the session itself is going away (closed, bus gone).
#[derive(Clone, Copy, PartialEq, Eq)]
enum Announce {
    Yes,
    No,
}

/// Every frame of the tick: every camera, depth included. The first is the first camera's RGB
/// frame, the one the operator sees.
fn render(env: &mut dyn Env) -> Vec<CameraImage> {
    match env.frames() {
        Ok(frames) => frames,
        Err(e) => {
            tracing::warn!(error = %e, "camera frames not rendered");
            Vec::new()
        }
    }
}

/// One episode in progress: what it started from and what it has recorded so far.
struct Episode<'a> {
    ctx: &'a SessionContext,
    sid: &'a str,
    id: String,
    seed: u64,
    spec: corral_sim::EnvSpec,
    config_json: String,
    started_at_ns: u64,
    /// The action being applied.
    current: Option<Current>,
    steps: Vec<Step>,
    /// The state before the next step.
    observed: corral_sim::Observed,
    /// The frames of `observed`, recorded with the next step.
    frames: Vec<CameraImage>,
    /// The last observation sent (sent again in lockstep when no action comes).
    last_obs: Observation,
    /// Whether the task's success condition held after the last step taken.
    last_success: bool,
    /// The operator asked to end the session after this episode.
    end_session: bool,
}

impl<'a> Episode<'a> {
    /// Resets the environment with the episode's seed, announces `EpisodeStarted` and publishes
    /// the first observation.
    async fn start(
        ctx: &'a SessionContext,
        env: &mut dyn Env,
        ch: &Channels,
        index: u32,
    ) -> Episode<'a> {
        let sid = ctx.open.assignment.session_id.as_str();
        let id = format!("{sid}-e{index:03}");
        let seed = ctx.open.seed_base.wrapping_add(u64::from(index));
        let spec = env.spec().clone();
        let config_json = env_config(&ctx.open)
            .map(|c| c.to_json())
            .unwrap_or_default();
        let start = env.reset(seed);
        event(
            &ch.events,
            sid,
            SessionEventKind::EpisodeStarted {
                episode_id: id.clone(),
                instruction: spec.instruction.clone(),
                seed,
                index,
            },
        )
        .await;
        let frames = render(env);
        let started_at_ns = unix_now_ns();
        let last_obs = Observation {
            session_id: sid.to_string(),
            episode_id: id.clone(),
            step: 0,
            last_action_seq: None,
            episode_time_s: start.sim_time_s,
            worker_wall_ns: started_at_ns,
            state: start.state.clone(),
            gripper: start.gripper,
            image: frames.first().cloned(),
            reward: 0.0,
            success: false,
            done: false,
            objects: start.objects.clone(),
        };
        publish_obs(&ch.obs, last_obs.clone()).await;
        Episode {
            ctx,
            sid,
            id,
            seed,
            steps: Vec::with_capacity(spec.max_steps as usize),
            spec,
            config_json,
            started_at_ns,
            current: None,
            observed: start,
            frames,
            last_obs,
            last_success: false,
            end_session: false,
        }
    }

    /// Takes `received` as the action to apply if [`accept`] lets it drive the robot.
    fn accept(
        &mut self,
        received: Received,
        last_seq: &mut Option<u64>,
        rejections: &mut Rejections,
    ) -> bool {
        let a = &self.ctx.open.assignment;
        match accept(
            received,
            self.sid,
            &self.id,
            &self.spec.action_space,
            &a.capability,
            last_seq,
            rejections,
        ) {
            Some(c) => {
                self.current = Some(c);
                true
            }
            None => false,
        }
    }

    /// Answers a control request; the episode's end if the request ends it.
    async fn on_control(
        &mut self,
        request: Request,
        ch: &mut Channels,
    ) -> Option<(EpisodeEnd, bool)> {
        match command_of(&request, self.sid, &mut ch.door) {
            Ok(ControlCommand::Discard) => {
                reply(request, Message::Ack).await;
                return Some(
                    self.abort(ch, "discarded by the operator", Announce::Yes)
                        .await,
                );
            }
            Ok(ControlCommand::EndSession) => {
                self.end_session = true;
                reply(request, Message::Ack).await;
            }
            Ok(ControlCommand::EndEpisode) if self.steps.is_empty() => {
                reply(
                    request,
                    refused("the episode has no step yet; discard it instead"),
                )
                .await;
            }
            Ok(ControlCommand::EndEpisode) => {
                reply(request, Message::Ack).await;
                // The task's verdict at the last step taken.
                let outcome = if self.last_success {
                    EpisodeOutcome::Success
                } else {
                    EpisodeOutcome::Failure
                };
                let success = self.last_success;
                return Some(self.finish(success, outcome));
            }
            Ok(ControlCommand::StartEpisode) => {
                reply(request, refused("an episode is already running")).await;
            }
            Err(reason) => reply(request, refused(&reason)).await,
        }
        None
    }

    /// One control step: physics with the current action, the next observation, the recorded
    /// step; the episode's end if the task ended it.
    async fn step(
        &mut self,
        env: &mut dyn Env,
        ch: &Channels,
    ) -> Result<Option<(EpisodeEnd, bool)>, WorkerError> {
        let current = self.current.as_ref();
        let result = env.step(current.map(|c| &c.applied))?;
        let wall = unix_now_ns();
        let next_frames = render(env);
        let done = result.terminated || result.truncated;
        let step_index = self.steps.len() as u32;
        self.last_obs = Observation {
            session_id: self.sid.to_string(),
            episode_id: self.id.clone(),
            step: step_index + 1,
            last_action_seq: current.map(|c| c.action.seq),
            episode_time_s: result.observed.sim_time_s,
            worker_wall_ns: wall,
            state: result.observed.state.clone(),
            gripper: result.observed.gripper,
            image: next_frames.first().cloned(),
            reward: result.reward,
            success: result.success,
            done,
            objects: result.observed.objects.clone(),
        };
        publish_obs(&ch.obs, self.last_obs.clone()).await;
        let before = std::mem::replace(&mut self.observed, result.observed);
        self.steps.push(Step {
            episode_id: self.id.clone(),
            task_id: self.ctx.open.assignment.task_id.clone(),
            index: step_index,
            times: StepTimes {
                sim_time_s: self.observed.sim_time_s,
                worker_wall_ns: wall,
                operator_sent_ns: current.map(|c| c.action.sent_at_ns),
                worker_received_ns: current.map(|c| c.received_ns),
            },
            state: before.state,
            gripper: before.gripper,
            action_commanded: current.map(|c| c.action.payload.clone()),
            action_seq: current.map(|c| c.action.seq),
            action_executed: result.executed,
            reward: result.reward,
            success: result.success,
            images: std::mem::replace(&mut self.frames, next_frames),
            objects: before.objects,
        });
        self.last_success = result.success;
        if !done {
            return Ok(None);
        }
        let outcome = if result.success {
            EpisodeOutcome::Success
        } else if result.terminated {
            EpisodeOutcome::Failure
        } else {
            EpisodeOutcome::Truncated
        };
        Ok(Some(self.finish(result.success, outcome)))
    }

    /// The one way an episode is thrown away: announced as aborted when `announce` says so,
    /// then returned unrecorded.
    async fn abort(&self, ch: &Channels, reason: &str, announce: Announce) -> (EpisodeEnd, bool) {
        let steps = self.steps.len() as u32;
        if announce == Announce::Yes {
            event(
                &ch.events,
                self.sid,
                SessionEventKind::EpisodeEnded {
                    episode_id: self.id.clone(),
                    outcome: EpisodeOutcome::Aborted,
                    steps,
                },
            )
            .await;
        }
        (
            EpisodeEnd::Aborted {
                reason: reason.into(),
                steps,
            },
            false,
        )
    }

    /// The recorded episode. `EpisodeEnded` is announced by the caller once the episode is in
    /// the spool.
    fn finish(&mut self, success: bool, outcome: EpisodeOutcome) -> (EpisodeEnd, bool) {
        let a = &self.ctx.open.assignment;
        let steps = std::mem::take(&mut self.steps);
        let meta = EpisodeMeta {
            episode_id: self.id.clone(),
            task_id: a.task_id.clone(),
            operator_id: a.operator_id.clone(),
            proficiency: self.ctx.open.proficiency.clone(),
            embodiment: self.spec.embodiment.clone(),
            instruction: self.spec.instruction.clone(),
            control_rate_hz: a.control_rate_hz,
            seed: self.seed,
            success,
            outcome,
            length: steps.len() as u32,
            started_at_ns: self.started_at_ns,
            ended_at_ns: unix_now_ns(),
            session_id: self.sid.to_string(),
            worker_id: self.ctx.worker_id.clone(),
            software_version: corral_wire::SOFTWARE_VERSION.to_string(),
            joint_names: self.spec.joint_names.clone(),
            action_space: self.spec.action_space.clone(),
            env_config: self.config_json.clone(),
            lockstep: a.lockstep,
        };
        (
            EpisodeEnd::Finished(Box::new(EpisodeRecord { meta, steps })),
            self.end_session,
        )
    }
}

async fn publish_obs(obs: &Publisher, observation: Observation) {
    if let Err(e) = obs.put(&Message::Observation(observation)).await {
        tracing::debug!(error = %e, "observation not sent");
    }
}

/// The simulator configuration of a session: its task and robot, with the plan line's options.
pub(crate) fn env_config(
    open: &OpenSession,
) -> Result<corral_sim::EnvConfig, corral_sim::SimError> {
    Ok(corral_sim::EnvConfig {
        task_id: open.assignment.task_id.clone(),
        embodiment: open.assignment.embodiment.clone(),
        options: corral_sim::EnvOptions::from_json(&open.env_options)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use corral_wire::record::{ActionKind, ActionSpace};

    fn space() -> ActionSpace {
        ActionSpace {
            kind: ActionKind::JointEfforts,
            low: vec![-2.0],
            high: vec![2.0],
            names: vec!["hinge".into()],
        }
    }

    const CAP: Key32 = [1; 32];

    fn received(seq: u64, episode_id: &str, torque: f64) -> Received {
        received_with(seq, episode_id, torque, &CAP)
    }

    fn received_with(seq: u64, episode_id: &str, torque: f64, key: &Key32) -> Received {
        let mut message = Message::Action(Action {
            session_id: "s1".into(),
            episode_id: episode_id.into(),
            operator_id: "alice".into(),
            seq,
            sent_at_ns: 1,
            payload: ActionPayload::JointEfforts(vec![torque]),
            mac: [0; 32],
        });
        auth::seal(&mut message, key).unwrap();
        Received {
            key: keys::session_action("alice", "s1"),
            message,
            received_ns: 2,
        }
    }

    #[test]
    fn forged_and_far_ahead_actions_never_reach_physics_nor_move_the_counter() {
        let (mut last, mut rej) = (None, Rejections::default());
        let mut take = |r: Received| {
            accept(r, "s1", "s1-e000", &space(), &CAP, &mut last, &mut rej).map(|c| c.action.seq)
        };
        // Another session's key, or no MAC at all.
        assert_eq!(take(received_with(1, "s1-e000", 0.5, &[2; 32])), None);
        let mut unsealed = received(1, "s1-e000", 0.5);
        if let Message::Action(a) = &mut unsealed.message {
            a.mac = [0; 32];
        }
        assert_eq!(take(unsealed), None);
        // The lock-out attempt: u64::MAX, even correctly sealed, is too far ahead.
        assert_eq!(take(received(u64::MAX, "s1-e000", 0.5)), None);
        assert_eq!(take(received(auth::MAX_SEQ_JUMP + 1, "s1-e000", 0.5)), None);
        // The owner is not locked out.
        assert_eq!(take(received(1, "s1-e000", 0.5)), Some(1));
        assert_eq!(take(received(2 + auth::MAX_SEQ_JUMP, "s1-e000", 0.5)), None);
        assert_eq!(
            take(received(1 + auth::MAX_SEQ_JUMP, "s1-e000", 0.5)),
            Some(1 + auth::MAX_SEQ_JUMP)
        );
        let _ = take;
        assert_eq!((rej.forged, rej.far_ahead), (2, 3));
    }

    /// The control loop steps physics only with what `accept` returns, so an action it turns
    /// down never reaches physics.
    #[test]
    fn stale_and_reordered_sequence_numbers_are_rejected() {
        let (mut last, mut rej) = (None, Rejections::default());
        let mut take = |seq: u64, torque: f64| {
            accept(
                received(seq, "s1-e000", torque),
                "s1",
                "s1-e000",
                &space(),
                &CAP,
                &mut last,
                &mut rej,
            )
            .map(|c| (c.action.seq, c.applied))
        };
        assert_eq!(
            take(5, 0.5),
            Some((5, ActionPayload::JointEfforts(vec![0.5])))
        );
        assert_eq!(take(5, 1.0), None, "a duplicate seq is stale");
        assert_eq!(
            take(3, 1.0),
            None,
            "an older seq arriving late is reordered"
        );
        assert_eq!(take(0, 1.0), None);
        assert_eq!(
            take(9, -0.5),
            Some((9, ActionPayload::JointEfforts(vec![-0.5])))
        );
        assert_eq!(take(6, 1.0), None, "after 9, 6..=9 are all stale");
        assert_eq!(take(9, 1.0), None);
        let _ = take; // ends the closure's borrows
        assert_eq!(
            last,
            Some(9),
            "rejected actions never become the last applied"
        );
        assert_eq!(rej.stale, 5);
        assert_eq!(rej.rejected(), 5);
        assert_eq!(rej.clipped, 0);
    }

    #[test]
    fn out_of_bounds_is_clipped_and_non_finite_rejected() {
        let (mut last, mut rej) = (None, Rejections::default());
        let c = accept(
            received(1, "s1-e000", 7.5),
            "s1",
            "s1-e000",
            &space(),
            &CAP,
            &mut last,
            &mut rej,
        )
        .unwrap();
        // Recorded as sent, applied clipped.
        assert_eq!(c.action.payload, ActionPayload::JointEfforts(vec![7.5]));
        assert_eq!(c.applied, ActionPayload::JointEfforts(vec![2.0]));
        assert_eq!((rej.clipped, rej.rejected()), (1, 0));
        // NaN is rejected, and its seq is not consumed: the next action may reuse it.
        for bad in [f64::NAN, f64::INFINITY] {
            assert!(
                accept(
                    received(2, "s1-e000", bad),
                    "s1",
                    "s1-e000",
                    &space(),
                    &CAP,
                    &mut last,
                    &mut rej
                )
                .is_none()
            );
        }
        assert_eq!((rej.invalid, last), (2, Some(1)));
        // Another episode's action is rejected too.
        assert!(
            accept(
                received(3, "s1-e001", 0.0),
                "s1",
                "s1-e000",
                &space(),
                &CAP,
                &mut last,
                &mut rej
            )
            .is_none()
        );
        assert_eq!(rej.wrong_episode, 1);
        let c = accept(
            received(2, "s1-e000", -1.0),
            "s1",
            "s1-e000",
            &space(),
            &CAP,
            &mut last,
            &mut rej,
        )
        .unwrap();
        assert_eq!(c.applied, ActionPayload::JointEfforts(vec![-1.0]));
        assert_eq!((rej.clipped, rej.rejected(), last), (1, 3, Some(2)));
    }
}
