//! Raw Zenoh ping-pong, the baseline of `corral bench rtt`: two sessions, no corral codec, no
//! simulation — what the network stack alone costs. Lives here because only this crate touches
//! zenoh.

use std::sync::Arc;
use std::time::{Duration, Instant};

use zenoh::qos::{CongestionControl, Priority};

use crate::{Bus, BusError};

/// Measures `samples` round trips: `a` publishes `ping_bytes` on `bench/ping`, `b` echoes
/// `pong_bytes` on `bench/pong`; both with the teleop QoS (Drop, express, InteractiveHigh), the
/// same as corral's actions and observations. Returns the round trips in the order measured.
pub async fn raw_ping_pong(
    a: &Bus,
    b: &Bus,
    ping_bytes: usize,
    pong_bytes: usize,
    samples: usize,
) -> Result<Vec<Duration>, BusError> {
    let ping_key = "corral/v1/bench/ping";
    let pong_key = "corral/v1/bench/pong";
    let pong_pub = Arc::new(
        b.session
            .declare_publisher(pong_key)
            .congestion_control(CongestionControl::Drop)
            .priority(Priority::InteractiveHigh)
            .express(true)
            .await
            .map_err(crate::declare_error("publisher", pong_key))?,
    );
    let pong_payload = vec![0x5au8; pong_bytes];
    let echo = pong_pub.clone();
    let _echo_sub = b
        .session
        .declare_subscriber(ping_key)
        .callback(move |_sample| {
            use zenoh::Wait;
            if let Err(e) = echo.put(pong_payload.clone()).wait() {
                tracing::debug!(error = %e, "pong not sent");
            }
        })
        .await
        .map_err(crate::declare_error("subscriber", ping_key))?;
    let ping_pub = a
        .session
        .declare_publisher(ping_key)
        .congestion_control(CongestionControl::Drop)
        .priority(Priority::InteractiveHigh)
        .express(true)
        .await
        .map_err(crate::declare_error("publisher", ping_key))?;
    let pongs = a
        .session
        .declare_subscriber(pong_key)
        .with(zenoh::handlers::FifoChannel::new(16))
        .await
        .map_err(crate::declare_error("subscriber", pong_key))?;
    // Let declarations propagate through the router before measuring.
    tokio::time::sleep(Duration::from_millis(300)).await;
    let ping_payload = vec![0xa5u8; ping_bytes];
    let mut out = Vec::with_capacity(samples);
    let mut lost = 0usize;
    while out.len() < samples {
        let start = Instant::now();
        ping_pub
            .put(ping_payload.clone())
            .await
            .map_err(|e| BusError::Publish {
                key: ping_key.into(),
                detail: e.to_string(),
            })?;
        match tokio::time::timeout(Duration::from_secs(1), pongs.recv_async()).await {
            Ok(Ok(_)) => out.push(start.elapsed()),
            Ok(Err(_)) => return Err(BusError::Closed),
            Err(_) => {
                lost += 1;
                if lost > samples / 10 + 10 {
                    return Err(BusError::NoReply {
                        key: pong_key.into(),
                        timeout_ms: 1000,
                    });
                }
            }
        }
    }
    Ok(out)
}
