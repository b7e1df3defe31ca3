//! A minimal Rust client of the page protocol, speaking to the gateway exactly as the page does:
//! used by the tests and by `corral bench teleop` to measure what the gateway adds.
//!
//! ```no_run
//! # async fn demo() -> Result<(), corral_gateway::GatewayError> {
//! use corral_gateway::probe::{Probe, Event};
//! let mut probe = Probe::connect("ws://127.0.0.1:8090/ws").await?;
//! probe.login("alice", "alice-token").await?;
//! probe.command("start").await?;
//! while let Event::Frame { head, image } = probe.next().await? {
//!     println!("{} {} bytes", head["hud"]["phase"], image.len());
//! }
//! # Ok(()) }
//! ```

use futures_util::{SinkExt, StreamExt};
use serde_json::json;
use tokio::net::TcpStream;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::{MaybeTlsStream, WebSocketStream};

use crate::GatewayError;

/// What the gateway sent.
#[derive(Debug, Clone)]
pub enum Event {
    /// A frame: its JSON head and the image bytes as the worker encoded them.
    Frame {
        /// `hud`, `acked`, `serial`, `image`.
        head: serde_json::Value,
        /// Image bytes (empty without a camera).
        image: Vec<u8>,
    },
    /// A text notice: `kind` is `error` or `end`.
    Notice {
        /// `error` or `end`.
        kind: String,
        /// Shown to the operator.
        message: String,
    },
    /// The gateway closed the connection.
    Closed,
}

/// One WebSocket connection to a gateway.
#[derive(Debug)]
pub struct Probe {
    ws: WebSocketStream<MaybeTlsStream<TcpStream>>,
}

fn ws_error(e: impl std::fmt::Display) -> GatewayError {
    GatewayError::WebSocket(e.to_string())
}

impl Probe {
    /// Connects to `url`, e.g. `ws://127.0.0.1:8090/ws` (Nagle off, as browsers do).
    pub async fn connect(url: &str) -> Result<Probe, GatewayError> {
        let (ws, _) = tokio_tungstenite::connect_async_with_config(url, None, true)
            .await
            .map_err(|e| GatewayError::WebSocket(format!("connecting to {url}: {e}")))?;
        Ok(Probe { ws })
    }

    /// Sends one text message as is.
    pub async fn send_text(&mut self, text: String) -> Result<(), GatewayError> {
        self.ws
            .send(Message::Text(text.into()))
            .await
            .map_err(ws_error)
    }

    /// Logs in.
    pub async fn login(&mut self, operator: &str, token: &str) -> Result<(), GatewayError> {
        self.send_text(json!({"t": "login", "operator": operator, "token": token}).to_string())
            .await
    }

    /// A key (`KeyboardEvent.code`) went down or up.
    pub async fn key(&mut self, code: &str, down: bool, id: u64) -> Result<(), GatewayError> {
        self.send_text(json!({"t": "key", "key": code, "down": down, "id": id}).to_string())
            .await
    }

    /// An episode command by its page name (`start`, `next`, `quit`, …).
    pub async fn command(&mut self, cmd: &str) -> Result<(), GatewayError> {
        self.send_text(json!({"t": "cmd", "cmd": cmd}).to_string())
            .await
    }

    /// The next frame or notice (pings and pongs skipped).
    pub async fn next(&mut self) -> Result<Event, GatewayError> {
        loop {
            let Some(message) = self.ws.next().await else {
                return Ok(Event::Closed);
            };
            match message.map_err(ws_error)? {
                Message::Binary(bytes) => {
                    let (head, image) = crate::protocol::decode_frame(&bytes)?;
                    return Ok(Event::Frame {
                        head,
                        image: image.to_vec(),
                    });
                }
                Message::Text(text) => {
                    let v: serde_json::Value = serde_json::from_str(&text)
                        .map_err(|e| GatewayError::BadFrame(format!("notice {text:?}: {e}")))?;
                    return Ok(Event::Notice {
                        kind: v["t"].as_str().unwrap_or_default().to_string(),
                        message: v["message"].as_str().unwrap_or_default().to_string(),
                    });
                }
                Message::Close(_) => return Ok(Event::Closed),
                Message::Ping(_) | Message::Pong(_) | Message::Frame(_) => {}
            }
        }
    }

    /// Closes the connection (the gateway ends the session).
    pub async fn close(mut self) -> Result<(), GatewayError> {
        self.ws.close(None).await.map_err(ws_error)
    }
}
