//! Time for the coordinator's rules. Everything that depends on the time (session limits,
//! breaks, the daily cap, status) asks a [`Clock`], so tests drive time by hand.

use std::fmt::Debug;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

/// A wall clock: nanoseconds since the Unix epoch.
pub trait Clock: Debug + Send + Sync {
    /// Now, ns since the Unix epoch.
    fn now_ns(&self) -> u64;
}

/// The system's wall clock.
#[derive(Debug, Clone, Copy, Default)]
pub struct SystemClock;

impl Clock for SystemClock {
    fn now_ns(&self) -> u64 {
        corral_wire::unix_now_ns()
    }
}

/// A clock that moves only when told to (tests, benchmarks). Clones share the same time.
#[derive(Debug, Clone, Default)]
pub struct ManualClock(Arc<AtomicU64>);

impl ManualClock {
    /// A clock showing `ns`.
    pub fn new(ns: u64) -> ManualClock {
        ManualClock(Arc::new(AtomicU64::new(ns)))
    }

    /// Moves the clock forward by `secs` seconds.
    pub fn advance_s(&self, secs: f64) {
        let ns = (secs.max(0.0) * 1e9) as u64;
        self.0.fetch_add(ns, Ordering::SeqCst);
    }

    /// Sets the clock to `ns`.
    pub fn set_ns(&self, ns: u64) {
        self.0.store(ns, Ordering::SeqCst);
    }
}

impl Clock for ManualClock {
    fn now_ns(&self) -> u64 {
        self.0.load(Ordering::SeqCst)
    }
}

/// Seconds → ns, saturating (limits are configured in seconds).
pub(crate) fn s_to_ns(secs: f64) -> u64 {
    if secs.is_finite() && secs > 0.0 {
        (secs * 1e9).min(u64::MAX as f64) as u64
    } else {
        0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_manual_clock_moves_only_when_told_and_clones_share_it() {
        let c = ManualClock::new(1_000);
        let d = c.clone();
        assert_eq!(c.now_ns(), 1_000);
        d.advance_s(1.5);
        assert_eq!(c.now_ns(), 1_500_001_000);
        c.set_ns(7);
        assert_eq!(d.now_ns(), 7);
        assert!(SystemClock.now_ns() > 1_600_000_000_000_000_000);
    }
}
