//! Session limits, for operators' health: a maximum stretch of continuous collection, a
//! mandatory break after it, a daily cap, a warning before the end, and a grace period for the
//! episode running at the end.
//!
//! *Continuous collection* is a chain of sessions separated by gaps shorter than the break: an
//! operator may end a session and join again at once, and the new session ends when the stretch
//! reaches `max_session_s`. A gap of at least `break_s` starts a new stretch. After a full
//! stretch the operator must rest `break_s` before joining again. The daily cap counts the time
//! spent in sessions since 00:00 UTC. All of it is computed from the session history (which the
//! coordinator keeps in its SQLite store) and the time of an injected [`crate::Clock`], so a
//! restart keeps every limit and tests never wait.

use corral_wire::coordinator_to_worker::SessionLimits;
use serde::Deserialize;

use crate::clock::s_to_ns;

const DAY_NS: u64 = 86_400 * 1_000_000_000;

/// Configured limits, seconds.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LimitsConfig {
    /// Longest stretch of continuous collection, s (default 30 min).
    pub max_session_s: f64,
    /// Mandatory break after a full stretch, s (default 10 min).
    pub break_s: f64,
    /// Most time in sessions per UTC day, s (default 4 h).
    pub daily_cap_s: f64,
    /// Warn the operator this long before the session ends, s (default 5 min).
    pub warn_before_s: f64,
    /// The episode running when the session ends may take this much longer, s (default 60 s).
    pub grace_s: f64,
}

impl Default for LimitsConfig {
    fn default() -> LimitsConfig {
        LimitsConfig {
            max_session_s: 30.0 * 60.0,
            break_s: 10.0 * 60.0,
            daily_cap_s: 4.0 * 3600.0,
            warn_before_s: 5.0 * 60.0,
            grace_s: 60.0,
        }
    }
}

impl LimitsConfig {
    /// No practical limit (benchmarks, `corral up`'s short runs still use the defaults).
    pub const UNLIMITED: LimitsConfig = LimitsConfig {
        max_session_s: 1e12,
        break_s: 0.0,
        daily_cap_s: 1e12,
        warn_before_s: 0.0,
        grace_s: 60.0,
    };

    /// Checks the values.
    pub fn validate(&self) -> Result<(), String> {
        for (name, v) in [
            ("max_session_s", self.max_session_s),
            ("break_s", self.break_s),
            ("daily_cap_s", self.daily_cap_s),
            ("warn_before_s", self.warn_before_s),
            ("grace_s", self.grace_s),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!(
                    "limits.{name} must be a non-negative number of seconds"
                ));
            }
        }
        if self.max_session_s <= 0.0 || self.daily_cap_s <= 0.0 {
            return Err("limits.max_session_s and limits.daily_cap_s must be positive".into());
        }
        Ok(())
    }
}

/// One session of an operator: `[start, end)`, `end` `None` while open.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Interval {
    pub(crate) start_ns: u64,
    pub(crate) end_ns: Option<u64>,
}

/// Whether an operator may start a session now.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Admission {
    /// Yes, under these limits.
    Allowed(SessionLimits),
    /// No: the mandatory break ends at `until_ns`.
    OnBreak { until_ns: u64 },
    /// No: today's cap is used up; the next UTC day starts at `until_ns`.
    DailyCap { until_ns: u64 },
}

/// Time spent in sessions since the start of today (UTC), ns.
pub(crate) fn today_ns(history: &[Interval], now: u64) -> u64 {
    let day_start = now - now % DAY_NS;
    history
        .iter()
        .map(|i| {
            let end = i.end_ns.unwrap_or(now).min(now);
            end.saturating_sub(i.start_ns.max(day_start))
        })
        .sum()
}

/// Start of the current stretch of continuous collection, if one is running or recent (the
/// last session ended less than a break ago). `history` is in start order.
fn stretch(cfg: &LimitsConfig, history: &[Interval], now: u64) -> Option<(u64, u64)> {
    let brk = s_to_ns(cfg.break_s);
    let last = history.last()?;
    let last_end = last.end_ns.unwrap_or(now);
    if last.end_ns.is_some() && now.saturating_sub(last_end) >= brk {
        return None;
    }
    let mut start = last.start_ns;
    for pair in history.windows(2).rev() {
        let gap = pair[1]
            .start_ns
            .saturating_sub(pair[0].end_ns.unwrap_or(pair[1].start_ns));
        if gap >= brk {
            break;
        }
        start = pair[0].start_ns;
    }
    Some((start, last_end))
}

/// Whether an operator with `history` (closed sessions, in start order) may start a session at
/// `now`, and if so its limits.
pub(crate) fn admit(cfg: &LimitsConfig, history: &[Interval], now: u64) -> Admission {
    let max = s_to_ns(cfg.max_session_s);
    let mut ends_at = now.saturating_add(max);
    if let Some((start, last_end)) = stretch(cfg, history, now) {
        if last_end.saturating_sub(start) >= max {
            return Admission::OnBreak {
                until_ns: last_end.saturating_add(s_to_ns(cfg.break_s)),
            };
        }
        ends_at = start.saturating_add(max);
    }
    let cap = s_to_ns(cfg.daily_cap_s);
    let today = today_ns(history, now);
    if today >= cap {
        return Admission::DailyCap {
            until_ns: now - now % DAY_NS + DAY_NS,
        };
    }
    ends_at = ends_at.min(now.saturating_add(cap - today));
    Admission::Allowed(SessionLimits {
        ends_at_ns: ends_at,
        grace_s: cfg.grace_s,
        warn_at_ns: ends_at.saturating_sub(s_to_ns(cfg.warn_before_s)).max(now),
    })
}

/// Human form of a duration in ns, e.g. `9 min 12 s`.
pub(crate) fn human(ns: u64) -> String {
    let s = ns.div_ceil(1_000_000_000);
    match (s / 3600, (s % 3600) / 60, s % 60) {
        (0, 0, s) => format!("{s} s"),
        (0, m, s) => format!("{m} min {s} s"),
        (h, m, _) => format!("{h} h {m} min"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;
    const MIN: u64 = 60 * S;
    /// Some day at 08:00 UTC.
    const T0: u64 = 20_000 * DAY_NS + 8 * 3600 * S;

    fn closed(start: u64, end: u64) -> Interval {
        Interval {
            start_ns: start,
            end_ns: Some(end),
        }
    }

    fn allowed(a: Admission) -> SessionLimits {
        match a {
            Admission::Allowed(l) => l,
            other => panic!("not allowed: {other:?}"),
        }
    }

    #[test]
    fn a_fresh_operator_gets_a_full_session_with_a_warning_five_minutes_before() {
        let l = allowed(admit(&LimitsConfig::default(), &[], T0));
        assert_eq!(l.ends_at_ns, T0 + 30 * MIN);
        assert_eq!(l.warn_at_ns, T0 + 25 * MIN);
        assert_eq!(l.grace_s, 60.0);
    }

    #[test]
    fn rejoining_at_once_continues_the_stretch_and_a_full_one_forces_the_break() {
        let cfg = LimitsConfig::default();
        // 20 min, then a 2-minute gap: the stretch continues, 10 min are left.
        let h = [closed(T0, T0 + 20 * MIN)];
        let l = allowed(admit(&cfg, &h, T0 + 22 * MIN));
        assert_eq!(l.ends_at_ns, T0 + 30 * MIN);
        // The full 30 min used: a break until 10 min after the end.
        let h = [
            closed(T0, T0 + 20 * MIN),
            closed(T0 + 22 * MIN, T0 + 30 * MIN),
        ];
        assert_eq!(
            admit(&cfg, &h, T0 + 31 * MIN),
            Admission::OnBreak {
                until_ns: T0 + 40 * MIN
            }
        );
        assert_eq!(
            admit(&cfg, &h, T0 + 40 * MIN - 1),
            Admission::OnBreak {
                until_ns: T0 + 40 * MIN
            }
        );
        // After the break, a full session again.
        let l = allowed(admit(&cfg, &h, T0 + 40 * MIN));
        assert_eq!(l.ends_at_ns, T0 + 70 * MIN);
        // A gap of a full break in the middle starts a new stretch.
        let h = [
            closed(T0, T0 + 25 * MIN),
            closed(T0 + 35 * MIN, T0 + 40 * MIN),
        ];
        let l = allowed(admit(&cfg, &h, T0 + 41 * MIN));
        assert_eq!(l.ends_at_ns, T0 + 65 * MIN);
    }

    #[test]
    fn the_daily_cap_shortens_the_last_session_and_then_refuses_until_midnight() {
        let cfg = LimitsConfig {
            daily_cap_s: 3600.0,
            ..LimitsConfig::default()
        };
        // Two 25-minute stretches with breaks: 50 min today, 10 min left.
        let h = [
            closed(T0, T0 + 25 * MIN),
            closed(T0 + 40 * MIN, T0 + 65 * MIN),
        ];
        let l = allowed(admit(&cfg, &h, T0 + 80 * MIN));
        assert_eq!(l.ends_at_ns, T0 + 90 * MIN);
        assert_eq!(l.warn_at_ns, T0 + 85 * MIN);
        let h = [
            closed(T0, T0 + 25 * MIN),
            closed(T0 + 40 * MIN, T0 + 65 * MIN),
            closed(T0 + 80 * MIN, T0 + 90 * MIN),
        ];
        let midnight = T0 - 8 * 3600 * S + DAY_NS;
        assert_eq!(
            admit(&cfg, &h, T0 + 120 * MIN),
            Admission::DailyCap { until_ns: midnight }
        );
        // Yesterday's time does not count today.
        let l = allowed(admit(&cfg, &h, midnight + MIN));
        assert_eq!(l.ends_at_ns, midnight + 31 * MIN);
        assert_eq!(today_ns(&h, midnight + MIN), 0);
    }

    #[test]
    fn durations_read_like_people_say_them() {
        assert_eq!(human(5 * S), "5 s");
        assert_eq!(human(9 * MIN + 12 * S), "9 min 12 s");
        assert_eq!(human(3 * 3600 * S + 5 * MIN), "3 h 5 min");
        assert!(LimitsConfig::default().validate().is_ok());
        assert!(
            LimitsConfig {
                grace_s: -1.0,
                ..LimitsConfig::default()
            }
            .validate()
            .is_err()
        );
    }
}
