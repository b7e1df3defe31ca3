use thiserror::Error;

/// Why bytes could not be turned into a [`crate::Message`] (or a message into bytes).
#[derive(Debug, Error, PartialEq, Eq)]
pub enum WireError {
    /// Fewer bytes than the two-byte version header.
    #[error("message truncated: {len} bytes, need at least 2 for the version header")]
    MissingHeader { len: usize },
    /// The sender speaks a protocol version this build does not.
    #[error("unsupported protocol version {found} (this build speaks {supported})")]
    UnknownVersion { found: u16, supported: u16 },
    /// Larger than [`crate::MAX_MESSAGE_BYTES`]; refused before any decoding.
    #[error("message of {len} bytes exceeds the limit of {limit} bytes")]
    Oversize { len: usize, limit: usize },
    /// The body ended before the message was complete, or a length prefix claims more bytes
    /// than follow (indistinguishable on the wire; decoding never allocates for such a claim).
    #[error("message truncated: body ended early ({detail})")]
    Truncated { detail: String },
    /// Bytes left over after a complete message: a framing bug or a foreign message.
    #[error("{extra} trailing bytes after a complete message of {used} bytes")]
    TrailingBytes { used: usize, extra: usize },
    /// The body is not a valid message (bad enum tag, bad UTF-8, bad bool, …).
    #[error("malformed message body: {detail}")]
    Malformed { detail: String },
    /// The message could not be encoded (bincode refused it; the size limit is `Oversize`).
    #[error("cannot encode message: {detail}")]
    Encode { detail: String },
}
