//! A gateway on 127.0.0.1:0 in front of a `LocalStack`, and what the tests read back.

use std::net::SocketAddr;
use std::path::Path;
use std::time::Duration;

use corral_bus::Bus;
use corral_gateway::GatewayConfig;
use corral_gateway::probe::{Event, Probe};
use corral_test_support::{LocalStack, StackOptions, within};
use corral_wire::Message;
use corral_wire::coordinator_to_client::Status;
use corral_wire::worker_to_archiver::EpisodeRecord;
use tokio::sync::oneshot;
use tokio::task::JoinHandle;

/// A gateway serving on a loopback port; stop it with [`Gateway::stop`].
pub struct Gateway {
    pub addr: SocketAddr,
    stop: oneshot::Sender<()>,
    task: JoinHandle<Result<(), corral_gateway::GatewayError>>,
}

impl Gateway {
    pub async fn start(config: GatewayConfig) -> Gateway {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let (stop, stopped) = oneshot::channel::<()>();
        let task = tokio::spawn(corral_gateway::serve(listener, config, async {
            let _ = stopped.await;
        }));
        Gateway { addr, stop, task }
    }

    pub fn ws_url(&self) -> String {
        format!("ws://{}/ws", self.addr)
    }

    pub async fn stop(self) {
        let _ = self.stop.send(());
        within(40, "gateway shutdown", self.task)
            .await
            .unwrap()
            .unwrap();
    }
}

/// One pendulum line of `episodes` episodes, one episode per session, so a session ends with
/// its episode and the plan is then complete.
pub fn stack_options(dir: &Path, episodes: u32) -> StackOptions {
    let mut options = StackOptions::new(dir);
    options.plan = vec![("pendulum-swingup".into(), "pendulum".into(), episodes, 20.0)];
    options.episodes_per_session = 1;
    options
}

/// The gateway's config for `stack`: short timeouts, so a failing test fails fast.
pub fn gateway_config(stack: &LocalStack) -> GatewayConfig {
    let mut config = GatewayConfig::new(stack.client(), corral_teleop::input::Mapping::builtin());
    config.join_timeout = Duration::from_secs(15);
    config.reply_timeout = Duration::from_secs(10);
    config
}

/// The next frame's JSON head, skipping nothing; panics on a notice or a close.
pub async fn frame(probe: &mut Probe) -> (serde_json::Value, Vec<u8>) {
    match within(20, "a frame", probe.next()).await.unwrap() {
        Event::Frame { head, image } => (head, image),
        other => panic!("expected a frame, got {other:?}"),
    }
}

/// Reads frames until one satisfies `pred`; returns it.
pub async fn frame_where(
    probe: &mut Probe,
    what: &str,
    pred: impl Fn(&serde_json::Value) -> bool,
) -> serde_json::Value {
    within(60, what, async {
        loop {
            let (head, _) = frame(probe).await;
            if pred(&head) {
                return head;
            }
        }
    })
    .await
}

/// The next notice, skipping frames.
pub async fn notice(probe: &mut Probe) -> (String, String) {
    within(60, "a notice", async {
        loop {
            match probe.next().await.unwrap() {
                Event::Notice { kind, message } => return (kind, message),
                Event::Frame { .. } => {}
                Event::Closed => panic!("closed without a notice"),
            }
        }
    })
    .await
}

/// The coordinator's status.
pub async fn status(stack: &LocalStack) -> Status {
    let bus = Bus::open(&stack.client()).await.unwrap();
    let reply = bus
        .query(
            corral_bus::keys::COORDINATOR_STATUS,
            &Message::StatusRequest,
            Duration::from_secs(5),
        )
        .await
        .unwrap();
    bus.close().await;
    match reply {
        Message::Status(s) => *s,
        other => panic!("status request answered with {}", other.kind()),
    }
}

/// Every episode of the dataset in `dir`, whole.
pub fn episodes(dir: &Path) -> Vec<EpisodeRecord> {
    let reader = corral_dataset::DatasetReader::open(dir).unwrap();
    reader
        .episodes()
        .iter()
        .map(|m| reader.read_episode(&m.episode_id).unwrap())
        .collect()
}

/// How many steps of `record` were driven with a nonzero effort (the keys' effect).
pub fn pushed_steps(record: &EpisodeRecord) -> usize {
    record
        .steps
        .iter()
        .filter(|s| s.action_executed.iter().any(|a| a.abs() > 1e-9))
        .count()
}
