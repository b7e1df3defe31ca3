//! Every way bytes can fail to be a message is reported as the documented error, and no input
//! makes `decode` panic or allocate more than a small multiple of its own length.

use corral_wire::{MAX_MESSAGE_BYTES, PROTOCOL_VERSION, WireError, decode, encode};
use proptest::prelude::*;

use crate::strategies::message;

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// The contract of `map_decode`: cutting a valid message anywhere gives `MissingHeader` (no
    /// complete header) or `Truncated`, never `Malformed`.
    #[test]
    fn every_strict_prefix_is_truncated(message in message()) {
        let bytes = encode(&message).unwrap();
        for cut in 0..bytes.len() {
            match decode(&bytes[..cut]) {
                Err(WireError::MissingHeader { len }) => prop_assert!(cut < 2 && len == cut),
                Err(WireError::Truncated { .. }) => prop_assert!(cut >= 2),
                other => prop_assert!(
                    false,
                    "prefix {cut}/{} of {}: {other:?}", bytes.len(), message.kind()
                ),
            }
        }
    }

    #[test]
    fn trailing_bytes_are_rejected(
        message in message(),
        extra in proptest::collection::vec(any::<u8>(), 1..16),
    ) {
        let mut bytes = encode(&message).unwrap();
        let used = bytes.len();
        bytes.extend_from_slice(&extra);
        prop_assert_eq!(
            decode(&bytes),
            Err(WireError::TrailingBytes { used, extra: extra.len() })
        );
    }

    #[test]
    fn other_versions_are_rejected(message in message(), version in any::<u16>()) {
        prop_assume!(version != PROTOCOL_VERSION);
        let mut bytes = encode(&message).unwrap();
        bytes[..2].copy_from_slice(&version.to_le_bytes());
        prop_assert_eq!(
            decode(&bytes),
            Err(WireError::UnknownVersion { found: version, supported: PROTOCOL_VERSION })
        );
    }

    /// Pure noise: almost always rejected at the header.
    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
        let _ = decode(&bytes);
    }

    /// Noise behind a valid header reaches the body decoder: every variant tag, lengths, tags
    /// of options and enums.
    #[test]
    fn random_bodies_never_panic(
        tag in 0u32..20,
        body in proptest::collection::vec(any::<u8>(), 0..512),
    ) {
        let mut bytes = PROTOCOL_VERSION.to_le_bytes().to_vec();
        bytes.extend_from_slice(&tag.to_le_bytes());
        bytes.extend_from_slice(&body);
        let _ = decode(&bytes);
    }
}

#[test]
fn short_input_is_missing_header() {
    assert_eq!(decode(&[]), Err(WireError::MissingHeader { len: 0 }));
    assert_eq!(decode(&[1]), Err(WireError::MissingHeader { len: 1 }));
    assert!(matches!(decode(&[3, 0]), Err(WireError::Truncated { .. })));
}

#[test]
fn oversize_input_is_refused_before_decoding() {
    let bytes = vec![0u8; MAX_MESSAGE_BYTES + 1];
    assert_eq!(
        decode(&bytes),
        Err(WireError::Oversize {
            len: MAX_MESSAGE_BYTES + 1,
            limit: MAX_MESSAGE_BYTES
        })
    );
}

#[test]
fn bad_tags_and_values_are_malformed() {
    let header = PROTOCOL_VERSION.to_le_bytes();
    let with = |rest: &[u8]| [&header[..], rest].concat();
    // Message tag 19 does not exist (18, `SignedEpisode`, is the last).
    assert!(matches!(
        decode(&with(&19u32.to_le_bytes())),
        Err(WireError::Malformed { .. })
    ));
    // SessionEventKind tag 6 does not exist (5, `Limits`, is the last).
    let mut event = 3u32.to_le_bytes().to_vec();
    event.extend_from_slice(&0u64.to_le_bytes()); // session_id ""
    event.extend_from_slice(&0u64.to_le_bytes()); // at_ns
    event.extend_from_slice(&6u32.to_le_bytes());
    assert!(matches!(
        decode(&with(&event)),
        Err(WireError::Malformed { .. })
    ));
    // Refused { reason } with invalid UTF-8.
    let mut refused = 14u32.to_le_bytes().to_vec();
    refused.extend_from_slice(&2u64.to_le_bytes());
    refused.extend_from_slice(&[0xff, 0xfe]);
    assert!(matches!(
        decode(&with(&refused)),
        Err(WireError::Malformed { .. })
    ));
    // JoinReply::NoWork { reason: "", retry: 2 }: a bool must be 0 or 1.
    let mut no_work = 5u32.to_le_bytes().to_vec();
    no_work.extend_from_slice(&2u32.to_le_bytes());
    no_work.extend_from_slice(&0u64.to_le_bytes());
    no_work.push(2);
    assert!(matches!(
        decode(&with(&no_work)),
        Err(WireError::Malformed { .. })
    ));
    no_work.pop();
    no_work.push(1);
    assert!(decode(&with(&no_work)).is_ok());
}

/// `Refused { reason }` whose string length prefix is `claim`.
fn forged_refused(claim: u64) -> Vec<u8> {
    let mut bytes = PROTOCOL_VERSION.to_le_bytes().to_vec();
    bytes.extend_from_slice(&14u32.to_le_bytes());
    bytes.extend_from_slice(&claim.to_le_bytes());
    bytes.extend_from_slice(b"short");
    bytes
}

const FORGED_CLAIMS: [u64; 5] = [
    1 << 60,
    u64::MAX,
    MAX_MESSAGE_BYTES as u64,
    200 << 20,
    (64 << 10) + 1,
];

#[test]
fn forged_lengths_are_truncated() {
    for claim in FORGED_CLAIMS {
        assert!(
            matches!(
                decode(&forged_refused(claim)),
                Err(WireError::Truncated { .. })
            ),
            "claim {claim}"
        );
    }
}

/// Reads the process's peak virtual memory, in KiB.
#[cfg(target_os = "linux")]
fn vm_peak_kib() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    let line = status.lines().find(|l| l.starts_with("VmPeak:")).unwrap();
    line.split_whitespace().nth(1).unwrap().parse().unwrap()
}

const PROBE_ENV: &str = "CORRAL_WIRE_ALLOCATION_PROBE";

/// A forged length must not make `decode` allocate what it claims. Peak memory is process-wide
/// and other tests allocate hundreds of MiB (`oversize_input_is_refused_before_decoding`), so
/// the measurement runs in a child process that runs only `allocation_probe`.
#[cfg(target_os = "linux")]
#[test]
fn forged_lengths_do_not_allocate() {
    let output = std::process::Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "rejection::allocation_probe", "--nocapture"])
        .env(PROBE_ENV, "1")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success(),
        "probe failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
    assert!(stdout.contains("1 passed"), "probe did not run:\n{stdout}");
}

/// Child half of `forged_lengths_do_not_allocate`; does nothing unless the parent set the
/// environment variable.
#[cfg(target_os = "linux")]
#[test]
fn allocation_probe() {
    if std::env::var_os(PROBE_ENV).is_none() {
        return;
    }
    for claim in FORGED_CLAIMS {
        let bytes = forged_refused(claim);
        let before = vm_peak_kib();
        let result = decode(&bytes);
        let grown = vm_peak_kib() - before;
        assert!(result.is_err());
        // 64 KiB is the smallest limit bucket; the rest is slack for the allocator.
        assert!(grown < 4 * 1024, "claim {claim}: peak grew by {grown} KiB");
    }
}
