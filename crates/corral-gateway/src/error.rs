use thiserror::Error;

/// Errors of the web gateway.
#[derive(Debug, Error)]
pub enum GatewayError {
    /// The listening socket failed.
    #[error("while serving HTTP on {addr}: {source}")]
    Serve {
        /// Address served.
        addr: String,
        /// What failed.
        source: std::io::Error,
    },
    /// A message from a browser was not one of the protocol's (the connection logs it and goes
    /// on).
    #[error("bad message from the browser: {0}")]
    BadMessage(String),
    /// The WebSocket client (tests, `bench teleop`) could not talk to the gateway.
    #[error("websocket: {0}")]
    WebSocket(String),
    /// A frame from the gateway did not follow the frame layout.
    #[error("bad frame from the gateway: {0}")]
    BadFrame(String),
    /// The teleop driver failed.
    #[error(transparent)]
    Teleop(#[from] corral_teleop::TeleopError),
}
