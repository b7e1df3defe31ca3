//! Every message survives encode → decode, and the encoding is canonical.

use corral_wire::teleop_to_worker::{Action, ActionPayload};
use corral_wire::{Message, PROTOCOL_VERSION, decode, encode};
use proptest::prelude::*;

use crate::strategies::{MESSAGE_KINDS, message};

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn every_message_round_trips(message in message()) {
        let bytes = encode(&message).unwrap();
        prop_assert_eq!(decode(&bytes).unwrap(), message);
    }

    /// The header is the version and the next `u32` is the variant index in declaration order,
    /// as `docs/protocol.md` states.
    #[test]
    fn header_and_tag_are_as_documented(message in message()) {
        let bytes = encode(&message).unwrap();
        prop_assert_eq!(u16::from_le_bytes([bytes[0], bytes[1]]), PROTOCOL_VERSION);
        let tag = u32::from_le_bytes([bytes[2], bytes[3], bytes[4], bytes[5]]);
        prop_assert_eq!(MESSAGE_KINDS[tag as usize], message.kind());
    }

    /// Whatever decodes re-encodes to the same bytes: there is exactly one encoding per value,
    /// so clients in other languages can compare bytes.
    #[test]
    fn mutated_encodings_that_decode_are_canonical(
        message in message(),
        flips in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..4),
    ) {
        let mut bytes = encode(&message).unwrap();
        for (at, value) in flips {
            let i = at.index(bytes.len());
            bytes[i] = value;
        }
        if let Ok(decoded) = decode(&bytes) {
            prop_assert_eq!(encode(&decoded).unwrap(), bytes);
        }
    }

    /// A sealed action or control verifies after the trip, and any changed byte either stops
    /// it decoding or breaks its MAC: what the worker checks is exactly what was sent.
    #[test]
    fn sealed_messages_verify_and_any_change_is_caught(
        action in crate::strategies::action(),
        control in crate::strategies::session_control(),
        key in any::<[u8; 32]>(),
        at in any::<prop::sample::Index>(),
        flip in 1u8..=255,
    ) {
        for mut message in [Message::Action(action), Message::SessionControl(control)] {
            let mut bytes = corral_wire::auth::seal(&mut message, &key).unwrap();
            let received = decode(&bytes).unwrap();
            prop_assert!(corral_wire::auth::verify(&received, &key).is_ok());
            let i = at.index(bytes.len());
            bytes[i] ^= flip;
            if let Ok(changed) = decode(&bytes) {
                prop_assert!(corral_wire::auth::verify(&changed, &key).is_err());
            }
        }
    }
}

/// NaN is not equal to itself, so the generated messages leave it out; its bits must still
/// survive, whatever the payload.
#[test]
fn nan_round_trips_bit_exact() {
    for bits in [
        f64::NAN.to_bits(),
        0x7ff0_0000_0000_0001,
        0xfff8_dead_beef_0000,
    ] {
        let nan = f64::from_bits(bits);
        let message = Message::Action(Action {
            session_id: "s".into(),
            episode_id: "e".into(),
            operator_id: "o".into(),
            seq: 1,
            sent_at_ns: 2,
            payload: ActionPayload::JointEfforts(vec![nan]),
            mac: [0; 32],
        });
        let bytes = encode(&message).unwrap();
        let Message::Action(back) = decode(&bytes).unwrap() else {
            panic!("not an action");
        };
        let ActionPayload::JointEfforts(values) = back.payload else {
            panic!("not efforts");
        };
        assert_eq!(values[0].to_bits(), bits);
        // The value is the last field before the 32-byte MAC.
        assert_eq!(
            bytes[bytes.len() - 40..bytes.len() - 32],
            bits.to_le_bytes()
        );
    }
}

/// The kinds table used by the tests must list every variant exactly once; `Message::kind`
/// must agree with it.
#[test]
fn message_kinds_are_distinct_and_complete() {
    let mut sorted = MESSAGE_KINDS.to_vec();
    sorted.sort_unstable();
    sorted.dedup();
    assert_eq!(sorted.len(), MESSAGE_KINDS.len());
    assert_eq!(Message::Ack.kind(), MESSAGE_KINDS[13]);
    assert_eq!(Message::StatusRequest.kind(), MESSAGE_KINDS[15]);
}

/// The unit variant `StatusRequest` is the header and its tag, nothing else.
#[test]
fn status_request_is_six_bytes() {
    let bytes = encode(&Message::StatusRequest).unwrap();
    assert_eq!(bytes, [3, 0, 15, 0, 0, 0]);
    assert_eq!(decode(&bytes).unwrap(), Message::StatusRequest);
}
