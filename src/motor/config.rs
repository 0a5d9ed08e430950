//! `[motor]`: the drive, its transport, the conversion from track speed to command, and the timeouts
//! that make the motor path fail safe. Driver-specific keys sit in `[motor.keya]` and
//! `[motor.zlac8015d]`, the safety timeouts in `[motor.safety]`.

use serde::{Deserialize, Serialize};

use super::keya::{Channel, HeartbeatLayout, SpeedEncoding};
use crate::validate::{Invalid, check, check_with, in_range};

/// The KEYA driver's own watchdog: it stops and needs re-enabling after this long without a command.
pub const KEYA_WATCHDOG_MS: u64 = 1000;

/// Which motor driver is on the other end.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DriverKind {
    /// KEYA KYDBL4875-2E (CAN, `motor::keya`).
    Keya,
    /// ZLTECH ZLAC8015D (Modbus RTU over RS-485, `motor::zlac8015d`).
    Zlac8015d,
}

/// How the KEYA CAN frames reach the bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Transport {
    /// A USB–CAN adapter on a serial port speaking SLCAN (`port`).
    Slcan,
    /// A Linux SocketCAN interface (`can_interface`).
    Socketcan,
}

/// The side whose motor turns the other way for the same forward track speed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MirroredSide {
    Left,
    Right,
    None,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MotorConfig {
    pub driver: DriverKind,
    pub transport: Transport,
    /// Serial device: the SLCAN adapter (KEYA) or the RS-485 adapter (ZLAC8015D).
    pub port: String,
    /// Baud rate of `port` (USB CDC SLCAN adapters ignore it; the ZLAC8015D runs 115200).
    pub serial_baud: u32,
    /// SocketCAN interface when `transport = "socketcan"`.
    pub can_interface: String,
    /// CAN bit rate the SLCAN adapter is opened at (SocketCAN: set with `ip link`).
    pub can_bitrate_kbps: u32,
    /// KEYA CAN node address, or ZLAC8015D Modbus slave id.
    pub node_id: u8,
    /// Log the frames that would be sent instead of opening the port.
    pub dry_run: bool,
    /// Driver channel of the left track (the other one drives the right track).
    pub left_channel: Channel,
    pub mirrored_side: MirroredSide,
    pub sprocket_radius_m: f64,
    /// Motor revolutions per sprocket revolution.
    pub gear_ratio: f64,
    /// Motor speed at full scale.
    pub rated_rpm: f64,
    /// Period of the speed commands to both channels.
    pub send_period_ms: u64,
    /// How long one request waits for its answer before the next is sent.
    pub reply_timeout_ms: u64,
    pub keya: KeyaConfig,
    pub zlac8015d: ZlacConfig,
    pub safety: SafetyConfig,
}

impl Default for MotorConfig {
    fn default() -> Self {
        MotorConfig {
            driver: DriverKind::Keya,
            transport: Transport::Slcan,
            port: "/dev/orchard-can".into(),
            serial_baud: 115_200,
            can_interface: "can0".into(),
            can_bitrate_kbps: 500,
            node_id: 1,
            dry_run: false,
            left_channel: Channel::A,
            mirrored_side: MirroredSide::Right,
            sprocket_radius_m: 0.1,
            gear_ratio: 30.0,
            rated_rpm: 3000.0,
            send_period_ms: 50,
            reply_timeout_ms: 15,
            keya: KeyaConfig::default(),
            zlac8015d: ZlacConfig::default(),
            safety: SafetyConfig::default(),
        }
    }
}

/// `[motor.keya]`: what is not yet confirmed about the KEYA protocol (`docs/specs/motor.md` §1.4–1.5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct KeyaConfig {
    pub speed_encoding: SpeedEncoding,
    /// Command value that means rated speed (10000 dual-channel manual, 1000 older KY170).
    pub speed_full_scale: u32,
    pub heartbeat_layout: HeartbeatLayout,
}

impl Default for KeyaConfig {
    fn default() -> Self {
        KeyaConfig {
            speed_encoding: SpeedEncoding::Be32,
            speed_full_scale: 10_000,
            heartbeat_layout: HeartbeatLayout::Dual,
        }
    }
}

/// `[motor.zlac8015d]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ZlacConfig {
    pub accel_ms: u16,
    pub decel_ms: u16,
    /// Written to the driver's communication-offline register at start; 0 leaves it as it is.
    pub offline_timeout_ms: u16,
}

impl Default for ZlacConfig {
    fn default() -> Self {
        ZlacConfig { accel_ms: 500, decel_ms: 500, offline_timeout_ms: 0 }
    }
}

/// `[motor.safety]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetyConfig {
    /// A track-speed command older than this is replaced by zero.
    pub command_timeout_ms: u64,
    /// No answer or heartbeat for this long is a communication loss.
    pub comm_loss_timeout_ms: u64,
    /// After a fault, the driver must report clean for this long before it is re-enabled.
    pub fault_clear_ms: u64,
    /// Longest wait for the stop sequence (zero, disable) to be answered at shutdown.
    pub shutdown_timeout_ms: u64,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        SafetyConfig {
            command_timeout_ms: 600,
            comm_loss_timeout_ms: 300,
            fault_clear_ms: 1000,
            shutdown_timeout_ms: 200,
        }
    }
}

impl MotorConfig {
    /// The largest track speed the drive can command (rated motor speed through the gear).
    pub fn max_track_speed_mps(&self) -> f64 {
        self.rated_rpm / self.gear_ratio / 60.0 * std::f64::consts::TAU * self.sprocket_radius_m
    }

    pub fn validate(&self, e: &mut Vec<Invalid>) {
        check(e, !self.port.is_empty(), "motor.port", "\"\"", "a serial device path".into());
        check(
            e,
            (1200..=4_000_000).contains(&self.serial_baud),
            "motor.serial_baud",
            self.serial_baud,
            "a baud rate in 1200..=4000000".into(),
        );
        check_with(
            e,
            !(self.driver == DriverKind::Zlac8015d && self.transport == Transport::Socketcan),
            ("motor.transport", "motor.driver"),
            "\"socketcan\"",
            "\"slcan\" (the ZLAC8015D speaks Modbus RTU on `port`; `transport` applies to the KEYA driver)".into(),
        );
        check(
            e,
            !self.can_interface.is_empty() && self.can_interface.len() <= 15,
            "motor.can_interface",
            format!("{:?}", self.can_interface),
            "an interface name of 1 to 15 characters".into(),
        );
        check(
            e,
            super::slcan::Bitrate::from_kbps(self.can_bitrate_kbps).is_some(),
            "motor.can_bitrate_kbps",
            self.can_bitrate_kbps,
            "one of 10, 20, 50, 100, 125, 250, 500, 800, 1000".into(),
        );
        let (node_max, what) = match self.driver {
            DriverKind::Keya => (127, "a CAN node address in 1..=127"),
            DriverKind::Zlac8015d => (247, "a Modbus slave id in 1..=247"),
        };
        check_with(
            e,
            (1..=node_max).contains(&self.node_id),
            ("motor.node_id", "motor.driver"),
            self.node_id,
            what.into(),
        );
        in_range(e, "motor.sprocket_radius_m", self.sprocket_radius_m, 0.0, 1.0);
        in_range(e, "motor.gear_ratio", self.gear_ratio, 0.0, 1000.0);
        in_range(e, "motor.rated_rpm", self.rated_rpm, 0.0, 30_000.0);
        check(
            e,
            (10..=KEYA_WATCHDOG_MS / 4).contains(&self.send_period_ms),
            "motor.send_period_ms",
            self.send_period_ms,
            format!(
                "an integer in 10..={} (a quarter of the KEYA's {KEYA_WATCHDOG_MS} ms watchdog)",
                KEYA_WATCHDOG_MS / 4
            ),
        );
        // a cycle sends three requests (two speeds and a query); unanswered, they must fit in one period
        let most = self.send_period_ms / 3;
        check_with(
            e,
            (1..=most.max(1)).contains(&self.reply_timeout_ms),
            ("motor.reply_timeout_ms", "motor.send_period_ms"),
            self.reply_timeout_ms,
            format!("an integer in 1..={} (a third of motor.send_period_ms = {})", most.max(1), self.send_period_ms),
        );

        let k = &self.keya;
        check(
            e,
            (1..=i32::MAX as u32).contains(&k.speed_full_scale),
            "motor.keya.speed_full_scale",
            k.speed_full_scale,
            "an integer in 1..=2147483647".into(),
        );

        let z = &self.zlac8015d;
        for (key, v) in [
            ("motor.zlac8015d.accel_ms", z.accel_ms),
            ("motor.zlac8015d.decel_ms", z.decel_ms),
            ("motor.zlac8015d.offline_timeout_ms", z.offline_timeout_ms),
        ] {
            check(e, v <= 32_767, key, v, "an integer in 0..=32767".into());
        }

        let s = &self.safety;
        check_with(
            e,
            (self.send_period_ms..=5000).contains(&s.command_timeout_ms),
            ("motor.safety.command_timeout_ms", "motor.send_period_ms"),
            s.command_timeout_ms,
            format!(
                "an integer in {}..=5000 (at least motor.send_period_ms; keep it above twice [control] period_ms)",
                self.send_period_ms
            ),
        );
        check_with(
            e,
            (2 * self.send_period_ms..=10_000).contains(&s.comm_loss_timeout_ms),
            ("motor.safety.comm_loss_timeout_ms", "motor.send_period_ms"),
            s.comm_loss_timeout_ms,
            format!("an integer in {}..=10000 (at least twice motor.send_period_ms)", 2 * self.send_period_ms),
        );
        check(
            e,
            s.fault_clear_ms <= 60_000,
            "motor.safety.fault_clear_ms",
            s.fault_clear_ms,
            "an integer in 0..=60000".into(),
        );
        check(
            e,
            (10..=5000).contains(&s.shutdown_timeout_ms),
            "motor.safety.shutdown_timeout_ms",
            s.shutdown_timeout_ms,
            "an integer in 10..=5000".into(),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn errors(c: &MotorConfig) -> Vec<String> {
        let mut e = Vec::new();
        c.validate(&mut e);
        e.into_iter().map(|i| i.key.into_owned()).collect()
    }

    #[test]
    fn the_default_drive_reaches_about_one_metre_per_second() {
        let c = MotorConfig::default();
        assert!(errors(&c).is_empty());
        // 3000 rpm / 30 = 100 rpm at the sprocket, 2π · 0.1 m per turn: π/3 m/s
        assert!((c.max_track_speed_mps() - std::f64::consts::FRAC_PI_3).abs() < 1e-12, "{}", c.max_track_speed_mps());
    }

    #[test]
    fn a_send_period_near_the_watchdog_is_refused() {
        let c = MotorConfig { send_period_ms: 600, ..MotorConfig::default() };
        assert!(errors(&c).iter().any(|k| k == "motor.send_period_ms"));
    }

    #[test]
    fn replies_must_fit_in_the_send_period() {
        let c = MotorConfig { reply_timeout_ms: 17, ..MotorConfig::default() };
        assert_eq!(errors(&c), vec!["motor.reply_timeout_ms"]);
    }

    #[test]
    fn socketcan_is_for_the_keya_driver_only() {
        let c =
            MotorConfig { driver: DriverKind::Zlac8015d, transport: Transport::Socketcan, ..MotorConfig::default() };
        assert_eq!(errors(&c), vec!["motor.transport"]);
        let c = MotorConfig { driver: DriverKind::Zlac8015d, node_id: 200, ..MotorConfig::default() };
        assert!(errors(&c).is_empty());
        let c = MotorConfig { node_id: 200, ..MotorConfig::default() };
        assert_eq!(errors(&c), vec!["motor.node_id"]);
    }

    #[test]
    fn safety_timeouts_are_bounded_by_the_send_period() {
        let mut c = MotorConfig::default();
        c.safety.comm_loss_timeout_ms = 60;
        c.safety.command_timeout_ms = 20;
        assert_eq!(errors(&c), vec!["motor.safety.command_timeout_ms", "motor.safety.comm_loss_timeout_ms"]);
    }
}
