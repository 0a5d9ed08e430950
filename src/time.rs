//! Time as an input. A [`Stamp`] is monotonic nanoseconds, assigned once at the I/O boundary (a packet
//! received, a sentence framed); the pure core never reads a clock. One [`Clock`] trait: the system
//! clock on the vehicle, a [`ManualClock`] for tests, replay and simulation (deterministic, and as
//! fast as the CPU allows).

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
    fn stamps_convert_and_saturate() {
        assert_eq!(Stamp::from_secs_f64(1.5), Stamp(1_500_000_000));
        assert_eq!(Stamp::from_secs_f64(-1.0), Stamp::ZERO);
        assert_eq!(Stamp::from_secs_f64(f64::NAN), Stamp::ZERO);
        assert_eq!(Stamp(5).saturating_since(Stamp(9)), Duration::ZERO);
        assert_eq!(Stamp(u64::MAX).saturating_add(Duration::from_secs(1)), Stamp(u64::MAX));
        assert!((Stamp(2_500_000_000).as_secs_f64() - 2.5).abs() < 1e-12);
    }
}
