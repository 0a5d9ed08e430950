//! Lock-free hand-overs between the daemon's threads: the latest track-speed command (the control
//! tick writes, the motor thread reads) and a heartbeat (a thread says it is alive).
//!
//! The command slot is a sequence lock over three atomics: one writer, any readers, no `Mutex` on
//! the path from a packet to a motor command, and a reader never sees half of a command.

use std::sync::atomic::{AtomicU64, Ordering};

use crate::msg::TrackSpeeds;
use crate::time::Stamp;

/// The latest command and the time it was computed.
#[derive(Debug, Default)]
pub struct CommandSlot {
    seq: AtomicU64,
    left: AtomicU64,
    right: AtomicU64,
    stamp: AtomicU64,
}

impl CommandSlot {
    /// Publishes a command (one writer at a time).
    pub fn put(&self, speeds: TrackSpeeds, stamp: Stamp) {
        let s = self.seq.load(Ordering::Relaxed);
        self.seq.store(s.wrapping_add(1), Ordering::Relaxed);
        std::sync::atomic::fence(Ordering::Release);
        self.left.store(speeds.left_mps.to_bits(), Ordering::Relaxed);
        self.right.store(speeds.right_mps.to_bits(), Ordering::Relaxed);
        self.stamp.store(stamp.as_nanos(), Ordering::Relaxed);
        self.seq.store(s.wrapping_add(2), Ordering::Release);
    }

    /// The latest command with its sequence number (0: none yet); `None` while a write is under way
    /// (try again on the next turn).
    pub fn get(&self) -> Option<(u64, TrackSpeeds, Stamp)> {
        let before = self.seq.load(Ordering::Acquire);
        if before % 2 == 1 {
            return None;
        }
        let left = f64::from_bits(self.left.load(Ordering::Relaxed));
        let right = f64::from_bits(self.right.load(Ordering::Relaxed));
        let stamp = Stamp(self.stamp.load(Ordering::Relaxed));
        std::sync::atomic::fence(Ordering::Acquire);
        let after = self.seq.load(Ordering::Relaxed);
        (before == after).then_some((before / 2, TrackSpeeds { left_mps: left, right_mps: right }, stamp))
    }
}

/// A thread's last sign of life, in clock nanoseconds (0: none yet).
#[derive(Debug, Default)]
pub struct Heartbeat(AtomicU64);

impl Heartbeat {
    pub fn beat(&self, now: Stamp) {
        self.0.store(now.as_nanos().max(1), Ordering::Release);
    }

    /// Seconds since the last beat at `now`; `None` before the first.
    pub fn age_s(&self, now: Stamp) -> Option<f64> {
        match self.0.load(Ordering::Acquire) {
            0 => None,
            t => Some(now.saturating_since(Stamp(t)).as_secs_f64()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    #[test]
    fn a_reader_sees_whole_commands_only() {
        let slot = Arc::new(CommandSlot::default());
        assert_eq!(slot.get().map(|g| g.0), Some(0));
        let writer = {
            let slot = slot.clone();
            std::thread::spawn(move || {
                for i in 1..=20_000u64 {
                    let v = i as f64;
                    slot.put(TrackSpeeds { left_mps: v, right_mps: -v }, Stamp(i));
                }
            })
        };
        let mut seen = 0;
        while !writer.is_finished() || seen < 20_000 {
            if let Some((seq, c, t)) = slot.get() {
                if seq == 0 {
                    continue;
                }
                assert_eq!(c.left_mps, -c.right_mps);
                assert_eq!(c.left_mps as u64, t.as_nanos());
                seen = t.as_nanos();
            }
        }
        assert!(writer.join().is_ok());
        assert_eq!(slot.get().map(|g| g.0), Some(20_000));
    }

    #[test]
    fn a_heartbeat_ages() {
        let h = Heartbeat::default();
        assert_eq!(h.age_s(Stamp::from_millis(5)), None);
        h.beat(Stamp::from_millis(1000));
        assert_eq!(h.age_s(Stamp::from_millis(1500)), Some(0.5));
    }
}
