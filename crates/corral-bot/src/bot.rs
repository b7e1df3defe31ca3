//! The scripted operator.

use std::future::Future;
use std::time::{Duration, Instant};

use corral_bus::{Bus, BusConfig, Latest, Publisher, Qos, Queue, keys};
use corral_sim::scripted::{OperatorProfile, ScriptedOperator};
use corral_sim::{EnvConfig, Observed};
use corral_wire::record::EpisodeOutcome;
use corral_wire::teleop_to_coordinator::Assignment;
use corral_wire::teleop_to_worker::{Action, ControlCommand};
use corral_wire::worker_to_teleop::SessionEventKind;
use corral_wire::{Message, unix_now_ns};

use corral_teleop::TeleopError;

use crate::BotError;

/// Settings of a scripted operator.
#[derive(Debug, Clone)]
pub struct BotConfig {
    /// Operator id, as registered with the coordinator.
    pub operator_id: String,
    /// The operator's token.
    pub token: String,
    /// How to join the bus.
    pub bus: BusConfig,
    /// How the scripted operator drives: style, proficiency, reaction delay, recovery.
    pub profile: OperatorProfile,
    /// Seed of the bot's own noise.
    pub seed: u64,
    /// Stop after this many recorded episodes (the bot re-joins for new sessions until then);
    /// `None`: until the coordinator has no more work.
    pub episodes: Option<u32>,
    /// How long to keep asking for work while none is available.
    pub join_timeout: Duration,
    /// Longest wait for any single protocol reply or event.
    pub reply_timeout: Duration,
}

impl BotConfig {
    /// Defaults: the expert profile, seed 0, until no work, 60 s join timeout, 10 s reply
    /// timeout.
    pub fn new(operator_id: &str, token: &str, bus: BusConfig) -> BotConfig {
        BotConfig {
            operator_id: operator_id.to_string(),
            token: token.to_string(),
            bus,
            profile: OperatorProfile::expert(),
            seed: 0,
            episodes: None,
            join_timeout: Duration::from_secs(60),
            reply_timeout: Duration::from_secs(10),
        }
    }
}

/// One episode the bot drove.
#[derive(Debug, Clone, PartialEq)]
pub struct BotEpisode {
    /// Episode id.
    pub episode_id: String,
    /// Task.
    pub task_id: String,
    /// How it ended.
    pub outcome: EpisodeOutcome,
    /// Steps the worker recorded.
    pub steps: u32,
}

/// What the bot did and measured.
#[derive(Debug, Clone, Default)]
pub struct BotReport {
    /// Operator id.
    pub operator_id: String,
    /// Sessions joined.
    pub sessions: Vec<String>,
    /// Episodes driven to their end.
    pub episodes: Vec<BotEpisode>,
    /// Round trips: action published → observation reflecting it received, in the order
    /// measured. In lockstep
    /// this is the teleop round trip itself; in real time it includes the wait for the
    /// worker's next control tick.
    pub rtt: Vec<Duration>,
    /// For each entry of `rtt`, the episode step it was measured at (the observation's step).
    pub rtt_steps: Vec<u32>,
    /// Whether the sessions ran in lockstep.
    pub lockstep: bool,
    /// Why the bot stopped.
    pub stop_reason: String,
}

/// Answer a repeated observation only if our last answer to that step is at least this old.
const RESEND_AFTER: Duration = Duration::from_millis(200);

struct SessionBus {
    auth: corral_teleop::auth::SessionAuth,
    obs: Latest,
    events: Queue,
    actions: Publisher,
}

/// Runs a scripted operator until its episodes are done, the coordinator has no more work, or
/// `shutdown` resolves.
pub async fn run_bot(
    config: BotConfig,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<BotReport, BotError> {
    let bus = Bus::open(&config.bus).await?;
    let _alive = bus
        .alive(&keys::alive_operator(&config.operator_id))
        .await?;
    let mut report = BotReport {
        operator_id: config.operator_id.clone(),
        ..BotReport::default()
    };
    tokio::pin!(shutdown);
    let result = tokio::select! {
        r = collect(&bus, &config, &mut report) => r,
        () = &mut shutdown => { report.stop_reason = "shutdown".into(); Ok(()) }
    };
    bus.close().await;
    result.map(|()| report)
}

async fn collect(bus: &Bus, config: &BotConfig, report: &mut BotReport) -> Result<(), BotError> {
    let mut seq: u64 = 0;
    loop {
        if config
            .episodes
            .is_some_and(|n| report.episodes.len() as u32 >= n)
        {
            report.stop_reason = "episodes done".into();
            return Ok(());
        }
        let Some(assignment) = join(bus, config).await? else {
            report.stop_reason = "no more work".into();
            return Ok(());
        };
        report.sessions.push(assignment.session_id.clone());
        report.lockstep = assignment.lockstep;
        drive_session(bus, config, assignment, &mut seq, report).await?;
    }
}

/// Joins, retrying while the coordinator says work may come; `None` when it says none will.
async fn join(bus: &Bus, config: &BotConfig) -> Result<Option<Assignment>, TeleopError> {
    corral_teleop::client::join(
        bus,
        &config.operator_id,
        &config.token,
        "bot",
        config.join_timeout,
        config.reply_timeout,
    )
    .await
}

/// How a session ended for the bot.
enum SessionEnd {
    /// Closed by the worker (episode limit, time limit, operator's end) or by us.
    Closed,
    /// The worker died; the coordinator moved us to this new session.
    Reassigned(Box<Assignment>),
}

/// How an episode ended for the bot.
enum EpisodeEnd {
    /// The worker reported its end.
    Ended(EpisodeOutcome, u32),
    /// The session closed under it (time limit).
    SessionClosed,
    /// The worker died; continue in this new session.
    Reassigned(Box<Assignment>),
}

async fn drive_session(
    bus: &Bus,
    config: &BotConfig,
    first: Assignment,
    seq: &mut u64,
    report: &mut BotReport,
) -> Result<(), BotError> {
    let mut current = first;
    loop {
        match drive_one_session(bus, config, &current, seq, report).await? {
            SessionEnd::Closed => return Ok(()),
            SessionEnd::Reassigned(next) => {
                tracing::info!(from = %current.session_id, to = %next.session_id, worker = %next.worker_id, "reassigned");
                report.sessions.push(next.session_id.clone());
                // Its capability travels sealed with the old session's.
                current = corral_teleop::auth::reassigned(&current, *next);
            }
        }
    }
}

async fn drive_one_session(
    bus: &Bus,
    config: &BotConfig,
    a: &Assignment,
    seq: &mut u64,
    report: &mut BotReport,
) -> Result<SessionEnd, BotError> {
    let sid = &a.session_id;
    // Sequence numbers count from 1 in each session (the worker refuses far jumps).
    *seq = 0;
    // Subscribe before asking for anything, so no event can be missed.
    let mut sb = SessionBus {
        auth: corral_teleop::auth::SessionAuth::new(a),
        obs: bus
            .subscribe_latest(&keys::session_obs(&a.operator_id, sid))
            .await?,
        events: bus
            .subscribe_queue(&keys::session_event(&a.operator_id, sid), 256)
            .await?,
        actions: bus
            .publisher(&keys::session_action(&a.operator_id, sid), Qos::Teleop)
            .await?,
    };
    let mut policy = ScriptedOperator::new(
        &EnvConfig::on(&a.task_id, &a.embodiment),
        config.seed ^ fnv(sid),
        &config.profile,
    )?;
    let mut started = 0u32;
    loop {
        if started >= a.max_episodes {
            break;
        }
        if config
            .episodes
            .is_some_and(|n| report.episodes.len() as u32 >= n)
        {
            if let Err(e) = control(bus, config, sid, &sb.auth, ControlCommand::EndSession).await {
                // Closed meanwhile (episode limit, worker gone): nothing left to end.
                tracing::debug!(session = %sid, error = %e, "EndSession not acknowledged");
                return Ok(after_silence(&mut sb.events, config.reply_timeout).await?);
            }
            break;
        }
        match control(bus, config, sid, &sb.auth, ControlCommand::StartEpisode).await {
            Ok(()) => {}
            // A worker refuses new episodes once the session's time is up; it closes the
            // session next.
            Err(TeleopError::Protocol(reason)) if reason.contains("limit") => {
                tracing::info!(session = %sid, reason = %reason, "no more episodes in this session");
                break;
            }
            // The worker closed the session just before (a coordinator that restarted asked it
            // to, or its limit): its SessionClosed or Reassigned event is on its way.
            Err(TeleopError::Protocol(reason)) if reason.contains("the session is closed") => {
                tracing::info!(session = %sid, reason = %reason, "session closed before StartEpisode");
                return Ok(after_silence(&mut sb.events, config.reply_timeout).await?);
            }
            // No answer: the worker died (the coordinator moves us; its Reassigned event is
            // on its way) or closed the session meanwhile.
            Err(TeleopError::Bus(e)) => {
                tracing::info!(session = %sid, error = %e, "no answer to StartEpisode");
                return Ok(after_silence(&mut sb.events, config.reply_timeout).await?);
            }
            Err(e) => return Err(e.into()),
        }
        started += 1;
        let episode_id = loop {
            match wait_event(&mut sb.events, config.reply_timeout).await? {
                SessionEventKind::EpisodeStarted {
                    episode_id, seed, ..
                } => {
                    // The operator's draws for this episode depend on its seed alone.
                    policy.reset(seed);
                    break episode_id;
                }
                SessionEventKind::SessionClosed { reason, .. } => {
                    tracing::info!(session = %sid, reason = %reason, "session closed");
                    return Ok(SessionEnd::Closed);
                }
                SessionEventKind::Reassigned { assignment } => {
                    return Ok(SessionEnd::Reassigned(Box::new(assignment)));
                }
                _ => {}
            }
        };
        match drive_episode(config, a, &mut sb, &mut policy, &episode_id, seq, report).await? {
            EpisodeEnd::Ended(outcome, steps) => {
                tracing::debug!(episode = %episode_id, ?outcome, steps, "episode done");
                if outcome != EpisodeOutcome::Aborted {
                    report.episodes.push(BotEpisode {
                        episode_id,
                        task_id: a.task_id.clone(),
                        outcome,
                        steps,
                    });
                }
            }
            EpisodeEnd::SessionClosed => return Ok(SessionEnd::Closed),
            EpisodeEnd::Reassigned(next) => return Ok(SessionEnd::Reassigned(next)),
        }
    }
    // The worker closes the session after its last episode (or after our EndSession).
    loop {
        match wait_event(&mut sb.events, config.reply_timeout).await? {
            SessionEventKind::SessionClosed { .. } => return Ok(SessionEnd::Closed),
            SessionEventKind::Reassigned { assignment } => {
                return Ok(SessionEnd::Reassigned(Box::new(assignment)));
            }
            _ => {}
        }
    }
}

async fn drive_episode(
    config: &BotConfig,
    a: &Assignment,
    sb: &mut SessionBus,
    policy: &mut ScriptedOperator,
    episode_id: &str,
    seq: &mut u64,
    report: &mut BotReport,
) -> Result<EpisodeEnd, BotError> {
    let mut in_flight: Option<(u64, Instant)> = None;
    let mut acted: Option<(u32, Instant)> = None;
    loop {
        tokio::select! {
            biased;
            event = sb.events.recv() => {
                let Some(event) = event else { return Err(TeleopError::Protocol("bus closed".into()).into()) };
                if let Message::SessionEvent(ev) = event.message {
                    match ev.kind {
                        SessionEventKind::EpisodeEnded { episode_id: ended, outcome, steps } if ended == episode_id => {
                            return Ok(EpisodeEnd::Ended(outcome, steps));
                        }
                        SessionEventKind::SessionClosed { reason, .. } => {
                            tracing::info!(session = %a.session_id, reason = %reason, "session closed mid-episode");
                            return Ok(EpisodeEnd::SessionClosed);
                        }
                        SessionEventKind::Reassigned { assignment } => {
                            return Ok(EpisodeEnd::Reassigned(Box::new(assignment)));
                        }
                        SessionEventKind::Warning { message } => {
                            tracing::info!(session = %a.session_id, "{message}");
                        }
                        _ => {}
                    }
                }
            }
            obs = sb.obs.changed() => {
                let Some(obs) = obs else { return Err(TeleopError::Protocol("bus closed".into()).into()) };
                let Message::Observation(obs) = obs.message else { continue };
                if obs.episode_id != episode_id {
                    continue;
                }
                if let (Some((sent_seq, at)), Some(applied)) = (in_flight, obs.last_action_seq)
                    && applied >= sent_seq
                {
                    report.rtt.push(at.elapsed());
                    report.rtt_steps.push(obs.step);
                    in_flight = None;
                }
                if obs.done {
                    continue; // the EpisodeEnded event follows
                }
                // A repeated observation means the worker is still waiting at a step this bot
                // already answered: the action was lost, answer again (with a new sequence
                // number, as any new action). A duplicate that merely crossed our action in
                // flight is ignored.
                if let Some((step, at)) = acted
                    && (obs.step < step || (obs.step == step && at.elapsed() < RESEND_AFTER))
                {
                    continue;
                }
                acted = Some((obs.step, Instant::now()));
                *seq += 1;
                let action = Action {
                    session_id: a.session_id.clone(),
                    episode_id: episode_id.to_string(),
                    operator_id: config.operator_id.clone(),
                    seq: *seq,
                    sent_at_ns: unix_now_ns(),
                    payload: policy.act(&observed(&obs)),
                    mac: [0; 32],
                };
                if in_flight.is_none() {
                    in_flight = Some((*seq, Instant::now()));
                }
                sb.actions.put_bytes(sb.auth.action(action)?).await?;
            }
            () = tokio::time::sleep(config.reply_timeout) => {
                return Err(TeleopError::Protocol(format!("no observation or event for {:?} in episode {episode_id}", config.reply_timeout)).into());
            }
        }
    }
}

async fn control(
    bus: &Bus,
    config: &BotConfig,
    sid: &str,
    auth: &corral_teleop::auth::SessionAuth,
    command: ControlCommand,
) -> Result<(), TeleopError> {
    corral_teleop::client::control(
        bus,
        &config.operator_id,
        sid,
        auth,
        command,
        config.reply_timeout,
    )
    .await
}

/// After a control went unanswered: the session's fate arrives as an event (`Reassigned`,
/// `SessionClosed`), or the session is gone without one.
async fn after_silence(events: &mut Queue, timeout: Duration) -> Result<SessionEnd, TeleopError> {
    let deadline = Instant::now() + 2 * timeout;
    while Instant::now() < deadline {
        match wait_event(events, deadline.saturating_duration_since(Instant::now())).await {
            Ok(SessionEventKind::Reassigned { assignment }) => {
                return Ok(SessionEnd::Reassigned(Box::new(assignment)));
            }
            Ok(SessionEventKind::SessionClosed { .. }) | Err(_) => return Ok(SessionEnd::Closed),
            Ok(_) => {}
        }
    }
    Ok(SessionEnd::Closed)
}

async fn wait_event(
    events: &mut Queue,
    timeout: Duration,
) -> Result<SessionEventKind, TeleopError> {
    loop {
        let received = tokio::time::timeout(timeout, events.recv())
            .await
            .map_err(|_| TeleopError::Protocol(format!("no session event within {timeout:?}")))?
            .ok_or_else(|| TeleopError::Protocol("bus closed".into()))?;
        if let Message::SessionEvent(ev) = received.message {
            return Ok(ev.kind);
        }
    }
}

/// What the robot senses, as the operator reads it from an observation.
fn observed(obs: &corral_wire::worker_to_teleop::Observation) -> Observed {
    Observed {
        state: obs.state.clone(),
        gripper: obs.gripper,
        objects: obs.objects.clone(),
        sim_time_s: obs.episode_time_s,
    }
}

fn fnv(s: &str) -> u64 {
    s.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3)
    })
}
