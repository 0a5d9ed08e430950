//! The track motor driver: the KEYA CAN protocol of the KYDBL4875-2E and the ZLTECH ZLAC8015D's
//! Modbus RTU, the SLCAN and SocketCAN transports, the driver adapter that fails safe, and the twin
//! the simulator drives the vehicle with.
//!
//! ```text
//!  TrackSpeeds ──► DriveMachine<P> (pure: time, command, answers → requests, Status)
//!   (m/s, 4 Hz)        │  P = KeyaProtocol | ZlacProtocol        ▲
//!                      ▼                                         │
//!                 driver::Driver (thin: I/O, clock, stop on Drop)
//!                      │ link::KeyaLink<CanPort> | link::ZlacLink<serial>
//!                      ▼
//!     SlcanPort (serial, default) · SocketCanPort (can0) · dry-run logger · RS-485 serial
//!                      │
//!                      ▼   (a pseudo-terminal in tests and `sim-vehicle`)
//!                 twin::KeyaTwin / twin::ZlacTwin: the same codecs, answering like the driver
//! ```
//!
//! The codecs ([`can`], [`slcan`], [`can_log`], [`keya`], [`zlac8015d`]) are pure and bounded:
//! `&[u8]` or a frame in, a typed value or a typed error out, for both directions, so the driver and
//! its twin share them. Every decision — when to send, what to send, when a command is stale, a
//! channel faulted, the link lost — lives in [`machine::DriveMachine`], which takes time as an input
//! and is tested on a manual clock; [`driver`] only moves bytes. The twins ([`twin`]) are pure as
//! well; [`sim`] only serves them on a pseudo-terminal. Motor speeds cross the codecs as motor rpm;
//! [`SpeedScale`] is the one place where track m/s become motor rpm and back (sprocket radius, gear
//! ratio, mirrored side).

pub mod can;
pub mod can_log;
mod config;
pub mod driver;
pub mod keya;
pub mod link;
pub mod machine;
pub mod port;
pub mod protocol;
pub mod sim;
pub mod slcan;
pub mod socketcan;
pub mod twin;
pub mod zlac8015d;

pub use config::{
    DriverKind, KEYA_WATCHDOG_MS, KeyaConfig, MirroredSide, MotorConfig, SafetyConfig, Transport, ZlacConfig,
};

use serde::Serialize;

/// One CAN log line (candump, cansend or SLCAN notation) as text: the frame and what it means in the
/// KEYA protocol of `config` (node, speed encoding, heartbeat layout), for `orchard-nav inspect`.
/// `Ok(None)` for blank and comment lines; a frame that is not KEYA is shown with the reason.
pub fn describe_log_line(line: &str, config: &MotorConfig) -> Result<Option<String>, can_log::LogLineError> {
    let Some(record) = can_log::parse_log_line(line)? else { return Ok(None) };
    let meaning = match keya::Message::from_frame(
        &record.frame,
        config.node_id,
        config.keya.speed_encoding,
        config.keya.heartbeat_layout,
    ) {
        Ok(m) => m.to_string(),
        Err(e) => format!("not KEYA: {e}"),
    };
    let time = record.time_s.map(|t| format!("{t:.6} ")).unwrap_or_default();
    Ok(Some(format!("{time}{}  {meaning}", record.frame)))
}

/// A track of the chassis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
pub enum Side {
    Left,
    Right,
}

impl Side {
    pub const BOTH: [Side; 2] = [Side::Left, Side::Right];

    /// 0 for left, 1 for right: the index of per-side arrays.
    pub fn index(self) -> usize {
        match self {
            Side::Left => 0,
            Side::Right => 1,
        }
    }
}

/// Any decoding failure of the motor path, as counted by the driver and the twin.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    #[error(transparent)]
    Slcan(#[from] slcan::SlcanError),
    #[error(transparent)]
    Keya(#[from] keya::KeyaError),
    #[error(transparent)]
    Modbus(#[from] zlac8015d::ModbusError),
    #[error(transparent)]
    Can(#[from] can::CanError),
}

/// Track speed (m/s, forward positive) ↔ motor speed (rpm, as the motor turns).
///
/// `rpm = v / (2π r) · 60 · gear`, negated on the mirrored side, and bounded by the rated speed (the
/// full scale of the command).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpeedScale {
    rpm_per_mps: f64,
    rated_rpm: f64,
    signs: [f64; 2],
}

impl SpeedScale {
    pub fn new(sprocket_radius_m: f64, gear_ratio: f64, rated_rpm: f64, mirrored: MirroredSide) -> SpeedScale {
        let signs = match mirrored {
            MirroredSide::Left => [-1.0, 1.0],
            MirroredSide::Right => [1.0, -1.0],
            MirroredSide::None => [1.0, 1.0],
        };
        SpeedScale { rpm_per_mps: gear_ratio * 60.0 / (std::f64::consts::TAU * sprocket_radius_m), rated_rpm, signs }
    }

    pub fn from_config(c: &MotorConfig) -> SpeedScale {
        SpeedScale::new(c.sprocket_radius_m, c.gear_ratio, c.rated_rpm, c.mirrored_side)
    }

    pub fn rated_rpm(&self) -> f64 {
        self.rated_rpm
    }

    /// The motor speed for a track speed, and whether it had to be bounded to the rated speed. A
    /// non-finite speed gives 0.
    pub fn motor_rpm(&self, side: Side, track_mps: f64) -> (f64, bool) {
        if !track_mps.is_finite() {
            return (0.0, false);
        }
        let sign = self.signs.get(side.index()).copied().unwrap_or(1.0);
        let rpm = sign * track_mps * self.rpm_per_mps;
        let bounded = rpm.clamp(-self.rated_rpm, self.rated_rpm);
        (bounded, bounded != rpm)
    }

    /// The track speed of a motor speed (the inverse of [`Self::motor_rpm`] within the bound).
    pub fn track_mps(&self, side: Side, motor_rpm: f64) -> f64 {
        let sign = self.signs.get(side.index()).copied().unwrap_or(1.0);
        sign * motor_rpm / self.rpm_per_mps
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_candump_line_is_described_in_keya_terms() {
        let c = MotorConfig::default();
        let d = |l| describe_log_line(l, &c).unwrap().unwrap();
        assert_eq!(d("(1.5) can0 06000001#2300200100000000"), "1.500000 06000001#2300200100000000  speed A = 0");
        assert_eq!(
            d("T0580000186012210100110811"),
            "05800001#6012210100110811  faults A: disabled, under-voltage; B: disabled, under-voltage, rotor-position sensor"
        );
        assert_eq!(d("123#00"), "123#00  not KEYA: 11-bit identifier 0x123; KEYA frames use 29-bit identifiers");
        assert_eq!(describe_log_line("# comment", &c), Ok(None));
        assert!(describe_log_line("garbage", &c).is_err());
    }

    #[test]
    fn the_mirrored_side_turns_the_other_way_for_forward() {
        let s = SpeedScale::new(0.1, 30.0, 3000.0, MirroredSide::Right);
        let (l, _) = s.motor_rpm(Side::Left, 0.5);
        let (r, _) = s.motor_rpm(Side::Right, 0.5);
        assert!((l - 0.5 / (std::f64::consts::TAU * 0.1) * 60.0 * 30.0).abs() < 1e-9);
        assert_eq!(r, -l);
        assert!((s.track_mps(Side::Right, r) - 0.5).abs() < 1e-12);
    }

    #[test]
    fn speeds_beyond_rated_are_bounded_and_flagged() {
        let s = SpeedScale::new(0.1, 30.0, 3000.0, MirroredSide::None);
        assert_eq!(s.motor_rpm(Side::Left, 5.0), (3000.0, true));
        assert_eq!(s.motor_rpm(Side::Left, -5.0), (-3000.0, true));
        assert_eq!(s.motor_rpm(Side::Left, f64::NAN), (0.0, false));
        assert_eq!(s.motor_rpm(Side::Left, f64::INFINITY), (0.0, false));
    }
}
