use thiserror::Error;

/// Errors of the bus.
#[derive(Debug, Error)]
pub enum BusError {
    /// The Zenoh configuration was rejected (bad endpoint, bad key, bad file).
    #[error("invalid zenoh configuration ({what}): {detail}")]
    Config { what: String, detail: String },
    /// Opening the Zenoh session failed (e.g. the listen port is taken).
    #[error("cannot open zenoh session: {detail}")]
    Open { detail: String },
    /// Declaring a publisher, subscriber, queryable or token failed.
    #[error("cannot declare {what} on `{key}`: {detail}")]
    Declare {
        what: &'static str,
        key: String,
        detail: String,
    },
    /// Publishing failed.
    #[error("cannot publish on `{key}`: {detail}")]
    Publish { key: String, detail: String },
    /// A message could not be encoded.
    #[error(transparent)]
    Wire(#[from] corral_wire::WireError),
    /// A query got no reply in time (nobody answers the key, or too slowly).
    #[error("no reply on `{key}` within {timeout_ms} ms")]
    NoReply { key: String, timeout_ms: u64 },
    /// The replier answered with an error or with bytes that do not decode.
    #[error("bad reply on `{key}`: {detail}")]
    BadReply { key: String, detail: String },
    /// The session is closed.
    #[error("bus closed")]
    Closed,
}
