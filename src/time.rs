//! Time as an input, on one axis per run.
//!
//! **The rule.** A [`Stamp`] is monotonic nanoseconds on the run's clock, assigned once at the I/O
//! boundary: when a chunk of serial bytes, a datagram or an IMU sample is received (the simulator
//! stamps what its twins send with the time the vehicle's adapters would). Nothing downstream
//! re-stamps; the pure core never reads a clock. Each run has one [`TimeBase`]: the UTC time of
//! stamp 0 (live: read from the system's real-time clock when the monotonic clock starts; simulated:
//! the scenario's `start_unix_s`; replayed: the recording's). Recordings store stamps, and their
//! folder's `recording.json` stores the time base once; a format that must carry UTC (pcap capture
//! times, TUM poses) carries time base + stamp exactly, and its reader subtracts the time base. So a
//! recording's GNSS fixes, IMU samples and scans line up on one axis with no offset per file. Times
//! *inside* the sensors' messages (GNSS epochs, the LiDAR's PPS clock) are measurements, compared
//! with stamps through the time base, never used as stamps.
//!
//! One [`Clock`] trait: the system clock on the vehicle, a [`ManualClock`] for tests, replay and
//! simulation (deterministic, and as fast as the CPU allows).

use serde::{Deserialize, Serialize};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// Monotonic time in nanoseconds since an arbitrary origin (the clock's start).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default, Serialize, Deserialize)]
pub struct Stamp(pub u64);

impl Stamp {
    pub const ZERO: Stamp = Stamp(0);

    pub fn from_secs_f64(s: f64) -> Stamp {
        if s.is_finite() && s > 0.0 { Stamp((s * 1e9).round().min(u64::MAX as f64) as u64) } else { Stamp(0) }
    }

    pub fn from_millis(ms: u64) -> Stamp {
        Stamp(ms.saturating_mul(1_000_000))
    }

    pub fn as_nanos(self) -> u64 {
        self.0
    }

    pub fn as_secs_f64(self) -> f64 {
        self.0 as f64 * 1e-9
    }

    /// `self − earlier`, zero if `earlier` is later.
    pub fn saturating_since(self, earlier: Stamp) -> Duration {
        Duration::from_nanos(self.0.saturating_sub(earlier.0))
    }

    pub fn saturating_add(self, d: Duration) -> Stamp {
        Stamp(self.0.saturating_add(u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)))
    }
}

/// The UTC anchor of a run: the real-time clock's reading at stamp 0, in nanoseconds since 1970.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct TimeBase {
    pub unix_ns_at_zero: u64,
}

/// Latest UTC a time base accepts (2500-01-01): beyond it a value is a unit error, not a date.
const MAX_UNIX_NS: u64 = 16_725_225_600_000_000_000;

impl TimeBase {
    /// The time base with stamp 0 at `unix_s` (seconds since 1970), if that is a date from 1970 to
    /// 2500 (nanoseconds rounded).
    pub fn from_unix_s(unix_s: f64) -> Option<TimeBase> {
        if !(unix_s.is_finite() && unix_s >= 0.0) {
            return None;
        }
        let whole = unix_s.floor();
        let nanos = ((unix_s - whole) * 1e9).round() as u64;
        let ns = (whole as u64).checked_mul(1_000_000_000)?.checked_add(nanos)?;
        (ns <= MAX_UNIX_NS).then_some(TimeBase { unix_ns_at_zero: ns })
    }

    /// UTC of `stamp`, ns since 1970.
    pub fn unix_ns(&self, stamp: Stamp) -> u64 {
        self.unix_ns_at_zero.saturating_add(stamp.as_nanos())
    }

    /// UTC of `stamp`, seconds since 1970 (TUM's time column).
    pub fn unix_s(&self, stamp: Stamp) -> f64 {
        self.unix_ns_at_zero as f64 * 1e-9 + stamp.as_secs_f64()
    }

    /// The stamp of a UTC time, `None` before stamp 0.
    pub fn stamp_of_unix_ns(&self, unix_ns: u64) -> Option<Stamp> {
        unix_ns.checked_sub(self.unix_ns_at_zero).map(Stamp)
    }

    /// The stamp of a measurement received at `received` whose sentence dates it at `time_of_day_ns`
    /// (UTC, ns since midnight): `received` less the latency the two times give, when that is a
    /// latency (0 to 1 s; anything else is a clock problem, and `None`).
    pub fn date_by_time_of_day(&self, received: Stamp, time_of_day_ns: u64) -> Option<Stamp> {
        const DAY_NS: u64 = 86_400_000_000_000;
        let received_tod = self.unix_ns(received) % DAY_NS;
        let latency_ns = (received_tod + DAY_NS - time_of_day_ns % DAY_NS) % DAY_NS;
        (latency_ns < 1_000_000_000).then(|| Stamp(received.as_nanos().saturating_sub(latency_ns)))
    }

    /// The time base of a live run whose monotonic clock reads `at` now: the real-time clock's
    /// reading, moved back by `at`.
    pub fn live(at: Stamp) -> TimeBase {
        let now_ns = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX));
        TimeBase { unix_ns_at_zero: now_ns.saturating_sub(at.as_nanos()) }
    }
}

/// A source of [`Stamp`]s.
pub trait Clock: Send + Sync {
    fn now(&self) -> Stamp;
}

/// The system's monotonic clock, origin at construction.
#[derive(Debug, Clone)]
pub struct SystemClock {
    origin: Instant,
}

impl SystemClock {
    pub fn new() -> Self {
        SystemClock { origin: Instant::now() }
    }
}

impl Default for SystemClock {
    fn default() -> Self {
        SystemClock::new()
    }
}

impl Clock for SystemClock {
    fn now(&self) -> Stamp {
        Stamp(u64::try_from(self.origin.elapsed().as_nanos()).unwrap_or(u64::MAX))
    }
}

/// A clock that moves only when told to; clones share the same time.
#[derive(Debug, Clone, Default)]
pub struct ManualClock {
    nanos: Arc<AtomicU64>,
}

impl ManualClock {
    pub fn new(start: Stamp) -> Self {
        ManualClock { nanos: Arc::new(AtomicU64::new(start.0)) }
    }

    pub fn set(&self, t: Stamp) {
        self.nanos.store(t.0, Ordering::Release);
    }

    pub fn advance(&self, d: Duration) {
        let step = u64::try_from(d.as_nanos()).unwrap_or(u64::MAX);
        // saturating add without a compare-exchange loop: fetch_update keeps it atomic
        let _ = self.nanos.fetch_update(Ordering::AcqRel, Ordering::Acquire, |n| Some(n.saturating_add(step)));
    }
}

impl Clock for ManualClock {
    fn now(&self) -> Stamp {
        Stamp(self.nanos.load(Ordering::Acquire))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn manual_clock_moves_only_when_told_and_clones_share_it() {
        let c = ManualClock::new(Stamp::from_millis(5));
        let other = c.clone();
        assert_eq!(c.now(), Stamp(5_000_000));
        other.advance(Duration::from_micros(250));
        assert_eq!(c.now(), Stamp(5_250_000));
        c.set(Stamp::ZERO);
        assert_eq!(other.now(), Stamp::ZERO);
    }

    #[test]
    fn system_clock_is_monotonic() {
        let c = SystemClock::new();
        let a = c.now();
        let b = c.now();
        assert!(b >= a);
    }

    #[test]
    fn a_time_base_converts_both_ways_and_refuses_what_is_not_a_date() {
        let b = TimeBase::from_unix_s(1_715_679_000.0).unwrap();
        assert_eq!(b.unix_ns(Stamp(5)), 1_715_679_000_000_000_005);
        assert_eq!(b.stamp_of_unix_ns(1_715_679_000_000_000_005), Some(Stamp(5)));
        assert_eq!(b.stamp_of_unix_ns(1_715_678_999_999_999_999), None);
        assert!((b.unix_s(Stamp::from_millis(250)) - 1_715_679_000.25).abs() < 1e-6);
        assert_eq!(TimeBase::from_unix_s(0.5), Some(TimeBase { unix_ns_at_zero: 500_000_000 }));
        for bad in [-1.0, f64::NAN, f64::INFINITY, 1e12] {
            assert_eq!(TimeBase::from_unix_s(bad), None, "{bad}");
        }
        let live = TimeBase::live(Stamp::from_millis(1000));
        assert!(live.unix_ns_at_zero > 1_700_000_000_000_000_000);
    }

    #[test]
    fn stamps_convert_and_saturate() {
        assert_eq!(Stamp::from_secs_f64(1.5), Stamp(1_500_000_000));
        assert_eq!(Stamp::from_secs_f64(-1.0), Stamp::ZERO);
        assert_eq!(Stamp::from_secs_f64(f64::NAN), Stamp::ZERO);
        assert_eq!(Stamp(5).saturating_since(Stamp(9)), Duration::ZERO);
        assert_eq!(Stamp(u64::MAX).saturating_add(Duration::from_secs(1)), Stamp(u64::MAX));
        assert!((Stamp(2_500_000_000).as_secs_f64() - 2.5).abs() < 1e-12);
    }
}
