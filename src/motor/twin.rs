//! The motor driver's twin: a KEYA dual-channel driver behind an SLCAN adapter (or on a CAN bus), and
//! a ZLAC8015D on Modbus, each decoding the same frames with the same codecs as the driver adapter and
//! answering as the real unit does. The simulator drives its vehicle model with the track speeds the
//! twin reports.
//!
//! Pure state machines: frames or bytes and a time in, answers and state out — [`KeyaTwin`] (with
//! the [`SlcanAdapter`] in front of it, and [`TwinCanPort`], the twin on an in-memory bus for a
//! simulation on a manual clock) and [`ZlacTwin`]. Moving their bytes over a pseudo-terminal or a
//! socket, on a thread, is [`super::sim`]'s.
//!
//! Behaviour modelled (`docs/specs/motor.md` §1.3–1.7): acknowledgements and query replies, heartbeats (1 Hz
//! dual layout, 20 ms single), the 1000 ms command watchdog that disables the channels until they are
//! re-enabled, injected faults (the channel stops and reports the bits until cleared), silence (no
//! answer at all, to simulate a communication loss), and for the ZLAC8015D the latched alarm that
//! "clear alarm" resets and the optional communication-offline time.

mod keya;
mod zlac;

pub use keya::{KeyaTwin, SlcanAdapter, TwinCanPort};
pub use zlac::ZlacTwin;

use serde::Serialize;

use super::keya::Channel;
use crate::msg::TrackSpeeds;

/// What the twin's motors are told to do.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TwinReport {
    /// The commanded track speeds (m/s, forward positive), sign, gear and radius undone; zero on a
    /// disabled channel.
    pub tracks: TrackSpeeds,
    /// Whether the channel of each side (left, right) is enabled.
    pub enabled: [bool; 2],
    pub counters: TwinCounters,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct TwinCounters {
    /// Requests addressed to the twin and decoded.
    pub requests: u64,
    pub replies_sent: u64,
    pub heartbeats_sent: u64,
    /// Frames or bytes addressed to the twin that did not decode.
    pub decode_errors: u64,
    /// Frames for other nodes.
    pub ignored: u64,
    pub watchdog_trips: u64,
    /// Bytes of answers thrown away because the host did not read them (its buffer was full).
    pub output_dropped_bytes: u64,
}

/// The index (0, 1) of a channel in the twins' per-channel arrays.
fn ch_index(ch: Channel) -> usize {
    match ch {
        Channel::A => 0,
        Channel::B => 1,
    }
}
