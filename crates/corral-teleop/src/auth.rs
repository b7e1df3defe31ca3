//! The operator's side of a session's capability: every action and control request a client
//! sends is sealed with it (`corral_wire::auth`), control requests carry their own increasing
//! sequence number, and a `Reassigned` event's capability is opened with the old one.

use std::sync::atomic::{AtomicU64, Ordering};

use corral_wire::Message;
use corral_wire::auth::{self, Key32};
use corral_wire::teleop_to_coordinator::Assignment;
use corral_wire::teleop_to_worker::{Action, ControlCommand, SessionControl};

use crate::TeleopError;

/// What a client holds for one session: the capability from its `JoinReply` and the control
/// sequence counter. Shared by `&`: the counter is atomic.
#[derive(Debug)]
pub struct SessionAuth {
    capability: Key32,
    control_seq: AtomicU64,
}

impl SessionAuth {
    /// For the session of `assignment`.
    pub fn new(assignment: &Assignment) -> SessionAuth {
        SessionAuth {
            capability: assignment.capability,
            control_seq: AtomicU64::new(0),
        }
    }

    /// A control request, sealed and framed.
    pub fn control(
        &self,
        session_id: &str,
        operator_id: &str,
        command: ControlCommand,
    ) -> Result<Vec<u8>, TeleopError> {
        let seq = self.control_seq.fetch_add(1, Ordering::Relaxed) + 1;
        let mut message = Message::SessionControl(SessionControl {
            session_id: session_id.to_string(),
            operator_id: operator_id.to_string(),
            command,
            seq,
            mac: [0; 32],
        });
        self.seal(&mut message)
    }

    /// An action, sealed and framed.
    pub fn action(&self, action: Action) -> Result<Vec<u8>, TeleopError> {
        self.seal(&mut Message::Action(action))
    }

    fn seal(&self, message: &mut Message) -> Result<Vec<u8>, TeleopError> {
        auth::seal(message, &self.capability)
            .map_err(|e| TeleopError::Protocol(format!("cannot seal a {}: {e}", message.kind())))
    }
}

/// The new session of a `Reassigned` event received on `old`'s events, with its capability
/// opened (it travels sealed with `old`'s).
pub fn reassigned(old: &Assignment, mut new: Assignment) -> Assignment {
    new.capability = auth::seal_capability(&old.capability, &new.session_id, &new.capability);
    new
}
