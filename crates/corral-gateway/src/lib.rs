//! The web teleop gateway: serves the operator page and bridges each browser tab to the teleop
//! driver over one WebSocket.
//!
//! Routes:
//! - `GET /`, `/app.js`, `/style.css` — the page: plain HTML, script and style embedded in the
//!   binary, nothing fetched from elsewhere. A login form (operator id and token), then the
//!   camera view, the HUD (instruction, episode timer, session time left, warnings, latency
//!   with a warning above the threshold, success, phase, key legend), keyboard driving with
//!   real key releases, and the browser Gamepad API.
//! - `GET /ws` — the WebSocket. The page's first message logs in; the gateway then runs
//!   [`corral_teleop::client::drive`] for that tab, exactly as the terminal client does, with
//!   the credentials the page sent (the gateway holds none: the coordinator checks them in the
//!   driver's `Join`). Inputs go to the driver through a bounded queue; each new driver frame
//!   goes to the page as one binary message, the camera image's bytes as the worker encoded
//!   them (see [`protocol`]).
//!
//! A tab that closes, loses its connection or sends `quit` ends its session cleanly: the
//! gateway releases every key, sends `Quit`, and waits for the driver's `EndSession`. A page
//! that loses focus releases everything it holds (the dead-man). Messages that are not the
//! protocol's are logged and ignored.
//!
//! ```no_run
//! # async fn demo() -> Result<(), corral_gateway::GatewayError> {
//! let bus = corral_bus::BusConfig::client(vec!["tcp/10.0.0.5:7447".into()]);
//! let config = corral_gateway::GatewayConfig::new(bus, corral_teleop::input::Mapping::builtin());
//! let listener = tokio::net::TcpListener::bind("0.0.0.0:8090").await.map_err(|source| {
//!     corral_gateway::GatewayError::Serve { addr: "0.0.0.0:8090".into(), source }
//! })?;
//! corral_gateway::serve(listener, config, std::future::pending()).await
//! # }
//! ```

mod error;
pub mod probe;
pub mod protocol;

use std::collections::BTreeSet;
use std::future::Future;
use std::sync::Arc;
use std::time::Duration;

use axum::Router;
use axum::extract::State;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::http::{HeaderValue, header};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::get;
use axum::serve::ListenerExt;
use corral_teleop::client::{ClientConfig, Frame, Input, drive};
use corral_teleop::input::{Mapping, PadState, UiCommand, key_from_browser_code};
use tokio::sync::{Semaphore, mpsc, watch};

pub use error::GatewayError;
use protocol::BrowserMessage;

/// Settings of a gateway. Every tab's driver gets the same settings, with the operator id and
/// token its page sent.
#[derive(Debug, Clone)]
pub struct GatewayConfig {
    /// How the drivers join the bus (the router's endpoint).
    pub bus: corral_bus::BusConfig,
    /// Key and gamepad bindings.
    pub mapping: Mapping,
    /// How long a driver keeps asking for work while none is available.
    pub join_timeout: Duration,
    /// Longest wait for any single protocol reply or event.
    pub reply_timeout: Duration,
    /// Round-trip latency above which the HUD warns.
    pub latency_warning: Duration,
    /// Start the next episode automatically after one ends.
    pub auto_start: bool,
    /// Tabs driving at once; more are turned away with a message.
    pub max_connections: usize,
    /// How long a new connection may take to log in.
    pub login_timeout: Duration,
}

impl GatewayConfig {
    /// Defaults: 60 s join timeout, 10 s reply timeout, warning above 100 ms, episodes started
    /// by the operator, 64 tabs, 5 min to log in.
    pub fn new(bus: corral_bus::BusConfig, mapping: Mapping) -> GatewayConfig {
        GatewayConfig {
            bus,
            mapping,
            join_timeout: Duration::from_secs(60),
            reply_timeout: Duration::from_secs(10),
            latency_warning: Duration::from_millis(100),
            auto_start: false,
            max_connections: 64,
            login_timeout: Duration::from_secs(300),
        }
    }
}

#[derive(Debug)]
struct Shared {
    config: GatewayConfig,
    /// One permit per tab; all of them back once every session has ended.
    slots: Arc<Semaphore>,
    /// Becomes true at shutdown: every tab ends its session.
    stopping: watch::Receiver<bool>,
}

/// Inputs queued from one tab to its driver; a full queue holds the tab's reader back (nothing
/// dropped: a lost key release would keep the robot moving).
const INPUT_QUEUE: usize = 64;

/// Serves the page and the WebSocket on `listener` until `shutdown` resolves; then ends every
/// tab's session (each driver sends `EndSession`) and returns once they have ended. Taking a
/// bound listener lets the caller pick the address (tests bind `127.0.0.1:0`).
///
/// # Errors
/// Only what accepting connections on `listener` fails with.
pub async fn serve(
    listener: tokio::net::TcpListener,
    config: GatewayConfig,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<(), GatewayError> {
    let addr = listener
        .local_addr()
        .map(|a| a.to_string())
        .unwrap_or_else(|_| "?".into());
    tracing::info!(%addr, "teleop page at http://{addr}/");
    let (stop_tx, stopping) = watch::channel(false);
    let max = config.max_connections.max(1);
    let shared = Arc::new(Shared {
        config,
        slots: Arc::new(Semaphore::new(max)),
        stopping,
    });
    // Keys and frames are tiny and latency is the point: no Nagle.
    let listener = listener.tap_io(|tcp| {
        if let Err(e) = tcp.set_nodelay(true) {
            tracing::debug!("cannot set TCP_NODELAY: {e}");
        }
    });
    let stop_after = async move {
        shutdown.await;
        let _ = stop_tx.send(true);
    };
    let served = axum::serve(listener, router(shared.clone()))
        .with_graceful_shutdown(stop_after)
        .await;
    // Upgraded connections outlive the HTTP server: wait for their sessions to end.
    let wait = shared.config.reply_timeout * 2 + Duration::from_secs(1);
    if tokio::time::timeout(wait, shared.slots.acquire_many(max as u32))
        .await
        .is_err()
    {
        tracing::warn!("some teleop sessions did not end within {wait:?} of shutdown");
    }
    served.map_err(|source| GatewayError::Serve { addr, source })
}

fn router(shared: Arc<Shared>) -> Router {
    Router::new()
        .route("/", get(page))
        .route("/app.js", get(script))
        .route("/style.css", get(style))
        .route("/ws", get(upgrade))
        .with_state(shared)
}

const PAGE: &str = include_str!("../web/index.html");
const SCRIPT: &str = include_str!("../web/app.js");
const STYLE: &str = include_str!("../web/style.css");

/// The page may run only its own script and style, draw images it made itself, and talk only
/// to this server.
const CSP: &str = "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' blob:; \
                   connect-src 'self'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'";

fn asset(content_type: &'static str, body: &'static str) -> Response {
    (
        [
            (header::CONTENT_TYPE, content_type),
            (header::CACHE_CONTROL, "no-cache"),
            (header::CONTENT_SECURITY_POLICY, CSP),
            (header::X_CONTENT_TYPE_OPTIONS, "nosniff"),
        ],
        body,
    )
        .into_response()
}

async fn page() -> Response {
    let mut response = Html(PAGE).into_response();
    let headers = response.headers_mut();
    headers.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    headers.insert(
        header::CONTENT_SECURITY_POLICY,
        HeaderValue::from_static(CSP),
    );
    headers.insert(
        header::X_CONTENT_TYPE_OPTIONS,
        HeaderValue::from_static("nosniff"),
    );
    response
}

async fn script() -> Response {
    asset("text/javascript; charset=utf-8", SCRIPT)
}

async fn style() -> Response {
    asset("text/css; charset=utf-8", STYLE)
}

async fn upgrade(State(shared): State<Arc<Shared>>, ws: WebSocketUpgrade) -> Response {
    ws.max_message_size(protocol::MAX_MESSAGE_BYTES)
        .max_frame_size(protocol::MAX_MESSAGE_BYTES)
        .on_failed_upgrade(|e| tracing::debug!("websocket upgrade failed: {e}"))
        .on_upgrade(move |socket| connection(socket, shared))
}

/// Sends a text message `{"t": kind, "message": message}`; errors mean the tab is gone.
async fn notice(socket: &mut WebSocket, kind: &str, message: &str) {
    let text = serde_json::json!({ "t": kind, "message": message }).to_string();
    let _ = socket.send(Message::Text(text.into())).await;
}

/// One tab: log in, then drive until either side ends.
async fn connection(mut socket: WebSocket, shared: Arc<Shared>) {
    let Ok(_slot) = shared.slots.clone().try_acquire_owned() else {
        notice(
            &mut socket,
            "error",
            "this gateway is full; try again later",
        )
        .await;
        return;
    };
    let mut stopping = shared.stopping.clone();
    let login = tokio::select! {
        l = tokio::time::timeout(shared.config.login_timeout, login(&mut socket)) => l,
        () = stopped(&mut stopping) => return,
    };
    let (operator_id, token) = match login {
        Ok(Some(credentials)) => credentials,
        Ok(None) => return,
        Err(_) => {
            notice(&mut socket, "error", "no login in time").await;
            return;
        }
    };
    tracing::info!(operator = %operator_id, "web operator connected");
    let c = &shared.config;
    let mut config = ClientConfig::new(&operator_id, &token, "web", c.bus.clone());
    config.join_timeout = c.join_timeout;
    config.reply_timeout = c.reply_timeout;
    config.latency_warning = c.latency_warning;
    config.auto_start = c.auto_start;
    // The browser decodes the PNG itself.
    config.decode_images = false;
    let (inputs, inputs_rx) = mpsc::channel(INPUT_QUEUE);
    // Browsers report every key release: no hold timeout.
    let _ = inputs.try_send(Input::ReleaseEvents(true));
    let (frames_tx, frames) = watch::channel(Frame::default());
    let driver = tokio::spawn(drive(config, c.mapping.clone(), inputs_rx, frames_tx));
    let mut tab = Tab {
        socket,
        inputs,
        frames,
        held: BTreeSet::new(),
        operator_id,
    };
    let ended = tab
        .run(driver, &mut stopping, shared.config.reply_timeout)
        .await;
    match ended {
        Ok(()) => notice(&mut tab.socket, "end", "the session is over").await,
        Err(why) => notice(&mut tab.socket, "error", &why).await,
    }
    let _ = tab.socket.send(Message::Close(None)).await;
    tracing::info!(operator = %tab.operator_id, "web operator disconnected");
}

/// Resolves once the gateway is stopping (or can no longer be told to).
async fn stopped(stopping: &mut watch::Receiver<bool>) {
    // The guard `wait_for` returns is dropped here, never held across an await.
    let _ = stopping.wait_for(|s| *s).await;
}

/// Waits for the login message; `None` if the tab went away first.
async fn login(socket: &mut WebSocket) -> Option<(String, String)> {
    loop {
        match socket.recv().await? {
            Ok(Message::Text(text)) => match protocol::parse(&text) {
                Ok(BrowserMessage::Login { operator, token }) => {
                    return Some((operator.trim().to_string(), token));
                }
                Ok(other) => tracing::debug!("ignoring {other:?} before login"),
                Err(e) => {
                    tracing::info!("{e}");
                    notice(socket, "error", &e.to_string()).await;
                }
            },
            Ok(Message::Close(_)) | Err(_) => return None,
            Ok(_) => {}
        }
    }
}

/// One logged-in tab and its driver.
struct Tab {
    socket: WebSocket,
    inputs: mpsc::Sender<Input>,
    frames: watch::Receiver<Frame>,
    /// Canonical key names held down, released on focus loss and disconnect.
    held: BTreeSet<String>,
    operator_id: String,
}

type Driven = Result<
    Result<corral_teleop::client::DriveReport, corral_teleop::TeleopError>,
    tokio::task::JoinError,
>;

/// Why a tab stopped.
enum Stop {
    /// The page closed, lost its connection, or the gateway is stopping.
    TabGone,
    /// The driver no longer takes inputs or sends frames: it is finishing.
    DriverDone,
    /// The driver finished.
    Finished(Driven),
}

impl Tab {
    /// Forwards inputs and frames until the driver ends or the tab goes; returns the driver's
    /// outcome as a message for the page (`Err`) or `Ok` for a clean end.
    async fn run(
        &mut self,
        mut driver: tokio::task::JoinHandle<
            Result<corral_teleop::client::DriveReport, corral_teleop::TeleopError>,
        >,
        stopping: &mut watch::Receiver<bool>,
        reply_timeout: Duration,
    ) -> Result<(), String> {
        let stop = loop {
            tokio::select! {
                changed = self.frames.changed() => {
                    if changed.is_err() {
                        break Stop::DriverDone;
                    }
                    let bytes = {
                        let frame = self.frames.borrow_and_update();
                        protocol::encode_frame(&frame)
                    };
                    if self.socket.send(Message::Binary(bytes.into())).await.is_err() {
                        break Stop::TabGone;
                    }
                }
                message = self.socket.recv() => match message {
                    Some(Ok(Message::Text(text))) => {
                        if !self.handle(&text).await {
                            break Stop::DriverDone;
                        }
                    }
                    Some(Ok(Message::Binary(_))) => tracing::debug!(operator = %self.operator_id, "ignoring a binary message"),
                    Some(Ok(Message::Ping(_) | Message::Pong(_))) => {}
                    Some(Ok(Message::Close(_)) | Err(_)) | None => break Stop::TabGone,
                },
                () = stopped(stopping) => break Stop::TabGone,
                joined = &mut driver => break Stop::Finished(joined),
            }
        };
        if matches!(stop, Stop::TabGone) {
            // Dead-man first, then end the session; the driver sends EndSession.
            self.release_all().await;
            let _ = self.inputs.send(Input::Command(UiCommand::Quit)).await;
        }
        let wait = reply_timeout * 2 + Duration::from_secs(1);
        let outcome = match stop {
            Stop::Finished(joined) => joined,
            Stop::TabGone | Stop::DriverDone => {
                match tokio::time::timeout(wait, &mut driver).await {
                    Ok(joined) => joined,
                    Err(_) => {
                        tracing::warn!(operator = %self.operator_id, "the driver did not end within {wait:?}; stopping it");
                        driver.abort();
                        return Err("the session did not end in time".into());
                    }
                }
            }
        };
        match outcome {
            Ok(Ok(report)) => {
                tracing::info!(operator = %self.operator_id, ?report, "session ended");
                // The last frame, if the driver's end raced the select above.
                if self.frames.has_changed().unwrap_or(false) {
                    let bytes = {
                        let frame = self.frames.borrow_and_update();
                        protocol::encode_frame(&frame)
                    };
                    let _ = self.socket.send(Message::Binary(bytes.into())).await;
                }
                Ok(())
            }
            Ok(Err(e)) => {
                tracing::info!(operator = %self.operator_id, "driver: {e}");
                Err(e.to_string())
            }
            Err(e) => {
                tracing::warn!(operator = %self.operator_id, "driver task failed: {e}");
                Err("the gateway's driver failed".into())
            }
        }
    }

    /// Handles one text message; false once the driver no longer takes inputs.
    async fn handle(&mut self, text: &str) -> bool {
        let inputs = match protocol::parse(text) {
            Ok(message) => self.inputs_for(message),
            Err(e) => {
                tracing::info!(operator = %self.operator_id, "{e}");
                return true;
            }
        };
        for input in inputs {
            if self.inputs.send(input).await.is_err() {
                return false;
            }
        }
        true
    }

    fn inputs_for(&mut self, message: BrowserMessage) -> Vec<Input> {
        match message {
            BrowserMessage::Key { key, down, id } => {
                let Some(name) = key_from_browser_code(&key) else {
                    tracing::debug!(operator = %self.operator_id, code = %key, "key without a name");
                    return Vec::new();
                };
                if down {
                    self.held.insert(name.clone());
                } else {
                    self.held.remove(&name);
                }
                vec![Input::Key {
                    key: name,
                    down,
                    id,
                }]
            }
            BrowserMessage::Pad { axes, buttons } => match protocol::pad_state(&axes, &buttons) {
                Ok(pad) => vec![Input::Pad(pad)],
                Err(e) => {
                    tracing::info!(operator = %self.operator_id, "{e}");
                    Vec::new()
                }
            },
            BrowserMessage::Cmd { cmd } => match protocol::command(&cmd) {
                Ok(command) => vec![Input::Command(command)],
                Err(e) => {
                    tracing::info!(operator = %self.operator_id, "{e}");
                    Vec::new()
                }
            },
            BrowserMessage::Release => self.releases(),
            BrowserMessage::Login { .. } => {
                tracing::debug!(operator = %self.operator_id, "ignoring a second login");
                Vec::new()
            }
        }
    }

    /// Key-ups for everything held and a neutral pad.
    fn releases(&mut self) -> Vec<Input> {
        let mut out: Vec<Input> = std::mem::take(&mut self.held)
            .into_iter()
            .map(|key| Input::Key {
                key,
                down: false,
                id: None,
            })
            .collect();
        out.push(Input::Pad(PadState::default()));
        out
    }

    async fn release_all(&mut self) {
        for input in self.releases() {
            if self.inputs.send(input).await.is_err() {
                return;
            }
        }
    }
}

impl std::fmt::Debug for Tab {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Tab")
            .field("operator_id", &self.operator_id)
            .field("held", &self.held)
            .finish_non_exhaustive()
    }
}
