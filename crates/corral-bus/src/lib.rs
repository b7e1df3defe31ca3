//! The Zenoh bus: the only crate of corral that touches zenoh.
//!
//! It turns a [`BusConfig`] (mode, explicit endpoints, scouting) into a Zenoh session, and offers
//! typed helpers over [`corral_wire::Message`]: publishers whose QoS is chosen per kind of traffic
//! ([`Qos`]), latest-value and queued subscribers, queries and queryables, and liveliness tokens
//! for presence. Malformed bytes on any key are counted, logged once per key, and dropped: a bad
//! peer can never stop a role.
//!
//! ```no_run
//! # async fn demo() -> Result<(), corral_bus::BusError> {
//! use corral_bus::{Bus, BusConfig, Qos, keys};
//! let bus = Bus::open(&BusConfig::client(vec!["tcp/127.0.0.1:7447".into()])).await?;
//! let events = bus.publisher(&keys::session_event("alice", "s1"), Qos::Reliable).await?;
//! # Ok(()) }
//! ```
//!
//! Zenoh needs a multi-threaded tokio runtime: it panics on `current_thread`.

pub mod bench;
mod config;
mod error;
pub mod keyfile;
pub mod keys;
pub mod security;

use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use corral_wire::{Message, decode, encode};
use tokio::sync::watch;
use zenoh::handlers::FifoChannelHandler;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::SampleKind;

pub use config::{BusConfig, Mode, free_tcp_endpoint};
pub use error::BusError;
pub use security::{Identities, TlsConfig};

/// How a publisher treats its traffic.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Qos {
    /// Teleop actions and observations: latest wins. Congestion control Drop, express (no
    /// batching), priority InteractiveHigh. A late sample is worth less than the next one.
    Teleop,
    /// Events and anything that must arrive: congestion control Block, reliable, priority Data.
    /// (Zenoh's Drop silently discards large messages even without congestion, so nothing that
    /// must arrive is ever sent with it.)
    Reliable,
}

/// A message with the key it arrived on and the local wall clock at arrival.
#[derive(Debug, Clone)]
pub struct Received {
    /// Key expression the sample was published on.
    pub key: String,
    /// The decoded message.
    pub message: Message,
    /// Local wall clock when the sample was decoded, ns since the Unix epoch.
    pub received_ns: u64,
}

/// Counts malformed input per key and logs the first occurrence of each.
#[derive(Debug, Default)]
pub struct BadInput {
    total: AtomicU64,
    per_key: Mutex<HashMap<String, u64>>,
}

impl BadInput {
    fn record(&self, key: &str, err: &dyn std::fmt::Display) {
        self.total.fetch_add(1, Ordering::Relaxed);
        let Ok(mut map) = self.per_key.lock() else {
            return;
        };
        let n = map.entry(key.to_string()).or_insert(0);
        *n += 1;
        if *n == 1 {
            tracing::warn!(key, error = %err, "dropping malformed message (logged once per key)");
        }
    }

    /// Malformed messages dropped so far, over every key.
    pub fn total(&self) -> u64 {
        self.total.load(Ordering::Relaxed)
    }
}

/// The error of a failed declaration (publisher, subscriber, queryable, token, query).
fn declare_error<'k>(
    what: &'static str,
    key: &'k str,
) -> impl FnOnce(zenoh::Error) -> BusError + 'k {
    move |e| BusError::Declare {
        what,
        key: key.to_string(),
        detail: e.to_string(),
    }
}

/// Decodes a sample into a [`Received`] stamped with the local clock; malformed bytes are
/// counted (and logged once per key) and give `None`.
fn decode_sample(bad: &BadInput, sample: &zenoh::sample::Sample) -> Option<Received> {
    let key = sample.key_expr().as_str();
    match decode(&sample.payload().to_bytes()) {
        Ok(message) => Some(Received {
            key: key.to_string(),
            message,
            received_ns: corral_wire::unix_now_ns(),
        }),
        Err(e) => {
            bad.record(key, &e);
            None
        }
    }
}

/// A Zenoh session with corral's typed helpers. Cheap to clone.
#[derive(Clone)]
pub struct Bus {
    session: zenoh::Session,
    bad_input: Arc<BadInput>,
}

impl std::fmt::Debug for Bus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Bus")
            .field("zid", &self.session.zid().to_string())
            .finish()
    }
}

impl Bus {
    /// Opens a Zenoh session as configured.
    pub async fn open(config: &BusConfig) -> Result<Bus, BusError> {
        let (zconfig, exposed) = config.to_zenoh_and_exposed()?;
        if !exposed.is_empty() {
            tracing::warn!(
                endpoints = %exposed.join(", "),
                "insecure: these links are neither authenticated nor encrypted; anyone on \
                 their network can read and forge every message (use tls/ endpoints)"
            );
        }
        let session = zenoh::open(zconfig).await.map_err(|e| BusError::Open {
            detail: e.to_string(),
        })?;
        Ok(Bus {
            session,
            bad_input: Arc::new(BadInput::default()),
        })
    }

    /// Malformed-input counters of this session.
    pub fn bad_input(&self) -> &BadInput {
        &self.bad_input
    }

    /// Zenoh id of the session, for logs.
    pub fn id(&self) -> String {
        self.session.zid().to_string()
    }

    /// Declares a publisher with the QoS of its traffic kind.
    pub async fn publisher(&self, key: &str, qos: Qos) -> Result<Publisher, BusError> {
        let builder = self.session.declare_publisher(key.to_string());
        let builder = match qos {
            Qos::Teleop => builder
                .congestion_control(CongestionControl::Drop)
                .priority(Priority::InteractiveHigh)
                .express(true),
            Qos::Reliable => builder
                .congestion_control(CongestionControl::Block)
                // Reliable is Zenoh's default reliability (the setter is unstable API).
                .priority(Priority::Data),
        };
        let inner = builder.await.map_err(declare_error("publisher", key))?;
        Ok(Publisher {
            inner,
            key: key.to_string(),
        })
    }

    /// Subscribes keeping only the latest message (a ring of one). Older unread messages are
    /// overwritten: the right behaviour for actions and observations.
    pub async fn subscribe_latest(&self, key: &str) -> Result<Latest, BusError> {
        self.subscribe_latest_capped(key, u32::MAX).await
    }

    /// [`Bus::subscribe_latest`], taking at most `per_second` samples in each second: the rest
    /// are dropped before they are even decoded (counted in [`Latest::dropped`]), so a sender
    /// flooding the key costs the receiver almost nothing.
    pub async fn subscribe_latest_capped(
        &self,
        key: &str,
        per_second: u32,
    ) -> Result<Latest, BusError> {
        let (tx, rx) = watch::channel::<Option<Received>>(None);
        let bad = self.bad_input.clone();
        let dropped = Arc::new(AtomicU64::new(0));
        let dropped_in_callback = dropped.clone();
        let arrived = Arc::new(AtomicU64::new(0));
        let arrived_in_callback = arrived.clone();
        let window = Mutex::new((std::time::Instant::now(), 0u32));
        let subscriber = self
            .session
            .declare_subscriber(key.to_string())
            .callback(move |sample| {
                arrived_in_callback.fetch_add(1, Ordering::Relaxed);
                if per_second != u32::MAX {
                    let Ok(mut w) = window.lock() else { return };
                    let now = std::time::Instant::now();
                    if now.duration_since(w.0) >= Duration::from_secs(1) {
                        *w = (now, 0);
                    }
                    if w.1 >= per_second {
                        dropped_in_callback.fetch_add(1, Ordering::Relaxed);
                        return;
                    }
                    w.1 += 1;
                }
                if let Some(received) = decode_sample(&bad, &sample) {
                    // send_replace never fails, even with no receiver left.
                    tx.send_replace(Some(received));
                }
            })
            .await
            .map_err(declare_error("subscriber", key))?;
        Ok(Latest {
            rx,
            dropped,
            arrived,
            _subscriber: subscriber,
        })
    }

    /// Subscribes with a bounded FIFO of `capacity` messages. When it is full, Zenoh's receive
    /// path waits (backpressure reaches `Qos::Reliable` publishers); nothing is dropped. Use for
    /// traffic where every message matters and the consumer keeps up (events).
    pub async fn subscribe_queue(&self, key: &str, capacity: usize) -> Result<Queue, BusError> {
        let inner = self
            .session
            .declare_subscriber(key.to_string())
            .with(zenoh::handlers::FifoChannel::new(capacity.max(1)))
            .await
            .map_err(declare_error("subscriber", key))?;
        Ok(Queue {
            inner,
            bad_input: self.bad_input.clone(),
        })
    }

    /// Sends a query and returns the first reply that decodes.
    pub async fn query(
        &self,
        key: &str,
        message: &Message,
        timeout: Duration,
    ) -> Result<Message, BusError> {
        self.query_bytes(key, encode(message)?, timeout).await
    }

    /// Sends a query with a payload as it is (foreign clients, malformed-input tests) and
    /// returns the first reply that decodes.
    pub async fn query_bytes(
        &self,
        key: &str,
        bytes: Vec<u8>,
        timeout: Duration,
    ) -> Result<Message, BusError> {
        self.query_to(
            key,
            bytes,
            timeout,
            zenoh::query::QueryTarget::default(),
            |_| Ok(()),
        )
        .await
    }

    /// Sends a query (already encoded) to every matching queryable (not only the best-matching one) and returns
    /// the first decoded reply that `accept` takes, or, if none does, the last decoded reply:
    /// for answers that prove themselves (signed commit receipts), so that an impostor's
    /// queryable can neither answer in the real one's place nor hide it. Replies `accept`
    /// refuses are logged once per key.
    pub async fn query_accepting(
        &self,
        key: &str,
        payload: Vec<u8>,
        timeout: Duration,
        accept: impl FnMut(&Message) -> Result<(), String>,
    ) -> Result<Message, BusError> {
        self.query_to(
            key,
            payload,
            timeout,
            zenoh::query::QueryTarget::All,
            accept,
        )
        .await
    }

    /// The one query loop: sends `payload` to `target` and returns the first decoded reply
    /// `accept` takes, else the last decoded one, else the last error.
    async fn query_to(
        &self,
        key: &str,
        payload: Vec<u8>,
        timeout: Duration,
        target: zenoh::query::QueryTarget,
        mut accept: impl FnMut(&Message) -> Result<(), String>,
    ) -> Result<Message, BusError> {
        let replies = self
            .session
            .get(key.to_string())
            .payload(payload)
            .target(target)
            .congestion_control(CongestionControl::Block)
            .timeout(timeout)
            .await
            .map_err(declare_error("query", key))?;
        let mut unaccepted = None;
        let mut last_bad = None;
        while let Ok(reply) = replies.recv_async().await {
            match reply.into_result() {
                Ok(sample) => match decode(&sample.payload().to_bytes()) {
                    Ok(message) => match accept(&message) {
                        Ok(()) => return Ok(message),
                        Err(why) => {
                            self.bad_input.record(key, &why);
                            unaccepted = Some(message);
                        }
                    },
                    Err(e) => {
                        self.bad_input.record(key, &e);
                        last_bad = Some(e.to_string());
                    }
                },
                Err(err) => {
                    last_bad = Some(format!(
                        "error reply: {}",
                        String::from_utf8_lossy(&err.payload().to_bytes())
                    ));
                }
            }
        }
        match (unaccepted, last_bad) {
            (Some(message), _) => Ok(message),
            (None, Some(detail)) => Err(BusError::BadReply {
                key: key.to_string(),
                detail,
            }),
            (None, None) => Err(BusError::NoReply {
                key: key.to_string(),
                timeout_ms: u64::try_from(timeout.as_millis()).unwrap_or(u64::MAX),
            }),
        }
    }

    /// Declares a queryable: requests arrive in a bounded FIFO of `capacity` (when full, Zenoh
    /// holds further queries back — backpressure, nothing dropped).
    pub async fn queryable(&self, key: &str, capacity: usize) -> Result<Queryable, BusError> {
        let inner = self
            .session
            .declare_queryable(key.to_string())
            .with(zenoh::handlers::FifoChannel::new(capacity.max(1)))
            .await
            .map_err(declare_error("queryable", key))?;
        Ok(Queryable {
            inner,
            key: key.to_string(),
            bad_input: self.bad_input.clone(),
        })
    }

    /// Declares a liveliness token: others see this key alive until the token (or the
    /// session, or the process) goes away.
    pub async fn alive(&self, key: &str) -> Result<AliveToken, BusError> {
        let token = self
            .session
            .liveliness()
            .declare_token(key.to_string())
            .await
            .map_err(declare_error("liveliness token", key))?;
        Ok(AliveToken { _token: token })
    }

    /// Watches liveliness tokens matching `key_expr`, including those alive already.
    pub async fn watch_alive(&self, key_expr: &str) -> Result<AliveWatch, BusError> {
        let inner = self
            .session
            .liveliness()
            .declare_subscriber(key_expr.to_string())
            .history(true)
            .with(zenoh::handlers::FifoChannel::new(1024))
            .await
            .map_err(declare_error("liveliness subscriber", key_expr))?;
        Ok(AliveWatch { inner })
    }

    /// Closes the session: tokens disappear, declarations are undone.
    pub async fn close(&self) {
        if let Err(e) = self.session.close().await {
            tracing::debug!(error = %e, "closing zenoh session");
        }
    }
}

/// Sends each message of `queue` as a query on `key`, in order, retrying each (backoff up to 2 s)
/// until the answer is `Ack`: for reports whose receiver may be restarting and that are safe to
/// repeat. Ends when the queue's senders are gone and it is empty.
pub async fn deliver_until_acked(
    bus: Bus,
    key: String,
    mut queue: tokio::sync::mpsc::Receiver<Message>,
) {
    while let Some(message) = queue.recv().await {
        let mut backoff = Duration::from_millis(100);
        loop {
            match bus.query(&key, &message, Duration::from_secs(1)).await {
                Ok(Message::Ack) => break,
                Ok(other) => {
                    tracing::warn!(key = %key, reply = other.kind(), "unexpected reply; will retry")
                }
                Err(e) => tracing::debug!(key = %key, error = %e, "not reachable; will retry"),
            }
            tokio::time::sleep(backoff).await;
            backoff = (backoff * 2).min(Duration::from_secs(2));
        }
    }
}

/// A typed publisher.
#[derive(Debug)]
pub struct Publisher {
    inner: zenoh::pubsub::Publisher<'static>,
    key: String,
}

impl Publisher {
    /// Encodes and publishes a message.
    pub async fn put(&self, message: &Message) -> Result<(), BusError> {
        let bytes = encode(message)?;
        self.put_bytes(bytes).await
    }

    /// Publishes bytes as they are (benchmarks and foreign-client tests).
    pub async fn put_bytes(&self, bytes: Vec<u8>) -> Result<(), BusError> {
        self.inner.put(bytes).await.map_err(|e| BusError::Publish {
            key: self.key.clone(),
            detail: e.to_string(),
        })
    }

    /// Key expression of the publisher.
    pub fn key(&self) -> &str {
        &self.key
    }
}

/// Latest-value subscription: [`Latest::changed`] waits for a message newer than the last one
/// seen, [`Latest::take`] returns it if there is one.
#[derive(Debug)]
pub struct Latest {
    rx: watch::Receiver<Option<Received>>,
    dropped: Arc<AtomicU64>,
    arrived: Arc<AtomicU64>,
    _subscriber: zenoh::pubsub::Subscriber<()>,
}

impl Latest {
    /// Samples that reached this subscriber, dropped by the cap or not.
    pub fn arrived(&self) -> u64 {
        self.arrived.load(Ordering::Relaxed)
    }

    /// Samples dropped by the cap of [`Bus::subscribe_latest_capped`].
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// The newest message not yet seen, without waiting.
    pub fn take(&mut self) -> Option<Received> {
        match self.rx.has_changed() {
            Ok(true) => self.rx.borrow_and_update().clone(),
            _ => None,
        }
    }

    /// Waits for a message not yet seen and returns it. `None` if the subscription is gone.
    pub async fn changed(&mut self) -> Option<Received> {
        loop {
            if self.rx.changed().await.is_err() {
                return None;
            }
            if let Some(received) = self.rx.borrow_and_update().clone() {
                return Some(received);
            }
        }
    }
}

/// Queued subscription with a stated bound; see [`Bus::subscribe_queue`].
#[derive(Debug)]
pub struct Queue {
    inner: zenoh::pubsub::Subscriber<FifoChannelHandler<zenoh::sample::Sample>>,
    bad_input: Arc<BadInput>,
}

impl Queue {
    /// Next message that decodes (malformed ones are counted and skipped); `None` once the
    /// session is closed.
    pub async fn recv(&mut self) -> Option<Received> {
        loop {
            let sample = self.inner.recv_async().await.ok()?;
            if let Some(received) = self.decode(&sample) {
                return Some(received);
            }
        }
    }

    /// Next queued message, without waiting.
    pub fn try_recv(&mut self) -> Option<Received> {
        loop {
            let sample = self.inner.try_recv().ok()??;
            if let Some(received) = self.decode(&sample) {
                return Some(received);
            }
        }
    }

    fn decode(&self, sample: &zenoh::sample::Sample) -> Option<Received> {
        decode_sample(&self.bad_input, sample)
    }
}

/// A queryable; see [`Bus::queryable`].
#[derive(Debug)]
pub struct Queryable {
    inner: zenoh::query::Queryable<FifoChannelHandler<zenoh::query::Query>>,
    key: String,
    bad_input: Arc<BadInput>,
}

impl Queryable {
    /// Next request whose payload decodes. Malformed requests are answered with an error
    /// reply, counted and skipped. `None` once the session is closed.
    pub async fn recv(&self) -> Option<Request> {
        loop {
            let query = self.inner.recv_async().await.ok()?;
            let decoded = match query.payload() {
                Some(p) => decode(&p.to_bytes()),
                None => Err(corral_wire::WireError::MissingHeader { len: 0 }),
            };
            match decoded {
                Ok(message) => return Some(Request { query, message }),
                Err(e) => {
                    self.bad_input.record(&self.key, &e);
                    if let Err(reply_err) = query.reply_err(e.to_string()).await {
                        tracing::debug!(error = %reply_err, "error reply not sent");
                    }
                }
            }
        }
    }
}

/// One request to a queryable.
#[derive(Debug)]
pub struct Request {
    query: zenoh::query::Query,
    /// The decoded request.
    pub message: Message,
}

impl Request {
    /// The key expression the query was sent on.
    pub fn key(&self) -> &str {
        self.query.key_expr().as_str()
    }

    /// Replies with a message.
    pub async fn reply(self, message: &Message) -> Result<(), BusError> {
        let key = self.query.key_expr().clone();
        let bytes = encode(message)?;
        self.query
            .reply(key.clone(), bytes)
            .await
            .map_err(|e| BusError::Publish {
                key: key.to_string(),
                detail: e.to_string(),
            })
    }
}

/// A liveliness token; presence ends when it is dropped.
#[derive(Debug)]
pub struct AliveToken {
    _token: zenoh::liveliness::LivelinessToken,
}

/// A change of presence.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Presence {
    /// A token appeared (key of the token).
    Joined(String),
    /// A token went away: dropped, session closed, or the process died.
    Left(String),
}

/// A liveliness watch; see [`Bus::watch_alive`].
#[derive(Debug)]
pub struct AliveWatch {
    inner: zenoh::pubsub::Subscriber<FifoChannelHandler<zenoh::sample::Sample>>,
}

impl AliveWatch {
    /// Next change of presence; `None` once the session is closed.
    pub async fn recv(&self) -> Option<Presence> {
        let sample = self.inner.recv_async().await.ok()?;
        let key = sample.key_expr().as_str().to_string();
        Some(match sample.kind() {
            SampleKind::Put => Presence::Joined(key),
            SampleKind::Delete => Presence::Left(key),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The cap of `subscribe_latest_capped` takes at most its rate in each second and counts the
    /// rest: 2,000 messages sent reliably within a second to a subscriber capped at 100 per
    /// second all arrive, and at least 1,800 of them are dropped undecoded.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_capped_subscriber_takes_its_rate_and_counts_the_rest() {
        let endpoint = free_tcp_endpoint().unwrap();
        let router = Bus::open(&BusConfig::router(vec![endpoint.clone()]))
            .await
            .unwrap();
        let client = BusConfig::client(vec![endpoint]);
        let receiver = Bus::open(&client).await.unwrap();
        let sender = Bus::open(&client).await.unwrap();
        let key = "corral/v1/test/capped";
        let latest = receiver.subscribe_latest_capped(key, 100).await.unwrap();
        let publisher = sender.publisher(key, Qos::Reliable).await.unwrap();
        // The subscriber's declaration reaches the sender first.
        let deadline = std::time::Instant::now() + Duration::from_secs(10);
        while latest.arrived() == 0 {
            assert!(std::time::Instant::now() < deadline, "nothing arrives");
            publisher.put(&Message::Ack).await.unwrap();
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        let before = latest.arrived();
        let started = std::time::Instant::now();
        for _ in 0..2000 {
            publisher.put(&Message::Ack).await.unwrap();
        }
        let sent_in = started.elapsed();
        let deadline = std::time::Instant::now() + Duration::from_secs(10);
        while latest.arrived() < before + 2000 {
            assert!(
                std::time::Instant::now() < deadline,
                "{} arrived",
                latest.arrived()
            );
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        // Within one second at most 100 pass (two windows if the burst straddled one edge).
        let windows = sent_in.as_secs() + 2;
        assert!(
            latest.dropped() >= 2000 - 100 * windows,
            "dropped {} of 2000 sent in {sent_in:?}",
            latest.dropped()
        );
        sender.close().await;
        receiver.close().await;
        router.close().await;
    }
}
