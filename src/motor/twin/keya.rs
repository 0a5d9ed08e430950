//! The KEYA dual-channel driver's twin ([`KeyaTwin`]), the USB–CAN adapter in front of it
//! ([`SlcanAdapter`]) and the twin on an in-memory CAN bus ([`TwinCanPort`]); see [`super`].

use std::io;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use super::{TwinCounters, TwinReport, ch_index};
use crate::motor::can::{CanFrame, CanPort, Incoming, PortCounters};
use crate::motor::keya::{
    Channel, Command, DualFaults, Heartbeat, HeartbeatLayout, KeyaError, Query, Reply, SingleFaults, Telemetry,
};
use crate::motor::protocol::KeyaProtocol;
use crate::motor::slcan::{Bitrate, Framer, Message};
use crate::motor::{KEYA_WATCHDOG_MS, MotorConfig, Side, SpeedScale};
use crate::msg::TrackSpeeds;
use crate::time::{Clock, Stamp};

#[derive(Debug, Clone, Copy, Default)]
struct TwinChannel {
    enabled: bool,
    raw_speed: i32,
    injected: u16,
}

/// A KEYA dual-channel driver; see [`super`] for what it models.
#[derive(Debug, Clone)]
pub struct KeyaTwin {
    protocol: KeyaProtocol,
    speed: SpeedScale,
    channels: [TwinChannel; 2],
    last_command: Option<Stamp>,
    next_heartbeat: Stamp,
    heartbeat_period: Duration,
    watchdog: Duration,
    watchdog_tripped: bool,
    silent: bool,
    measured: Option<TrackSpeeds>,
    counters: TwinCounters,
}

impl KeyaTwin {
    pub fn new(config: &MotorConfig) -> KeyaTwin {
        let protocol = KeyaProtocol::from_config(config);
        let heartbeat_period = match protocol.layout {
            HeartbeatLayout::Dual => Duration::from_secs(1),
            HeartbeatLayout::Single => Duration::from_millis(20),
        };
        KeyaTwin {
            protocol,
            speed: SpeedScale::from_config(config),
            channels: [TwinChannel::default(); 2],
            last_command: None,
            next_heartbeat: Stamp::ZERO,
            heartbeat_period,
            watchdog: Duration::from_millis(KEYA_WATCHDOG_MS),
            watchdog_tripped: false,
            silent: false,
            measured: None,
            counters: TwinCounters::default(),
        }
    }

    fn channel(&mut self, ch: Channel) -> &mut TwinChannel {
        let [a, b] = &mut self.channels;
        if ch == Channel::A { a } else { b }
    }

    fn get(&self, ch: Channel) -> TwinChannel {
        self.channels.get(ch_index(ch)).copied().unwrap_or_default()
    }

    /// Makes `side`'s channel report `bits` (in the fault word of the configured layout) and stop,
    /// until [`Self::clear_faults`].
    pub fn inject_fault(&mut self, side: Side, bits: u16) {
        let c = self.channel(self.protocol.channels.channel(side));
        c.injected |= bits;
        c.enabled = false;
        c.raw_speed = 0;
    }

    pub fn clear_faults(&mut self) {
        for c in &mut self.channels {
            c.injected = 0;
        }
    }

    /// A silent twin answers nothing (it still obeys what it hears).
    pub fn set_silent(&mut self, silent: bool) {
        self.silent = silent;
    }

    /// Track speeds to report as measured (from the vehicle model); `None` reports the commanded ones.
    pub fn set_measured(&mut self, tracks: Option<TrackSpeeds>) {
        self.measured = tracks;
    }

    pub fn report(&self) -> TwinReport {
        let side = |s: Side| self.get(self.protocol.channels.channel(s));
        let track = |s: Side| {
            let c = side(s);
            if c.enabled { self.speed.track_mps(s, self.protocol.scale.rpm(c.raw_speed)) } else { 0.0 }
        };
        TwinReport {
            tracks: TrackSpeeds { left_mps: track(Side::Left), right_mps: track(Side::Right) },
            enabled: [side(Side::Left).enabled, side(Side::Right).enabled],
            counters: self.counters,
        }
    }

    fn fault_word(&self, ch: Channel) -> u16 {
        let c = self.get(ch);
        let disabled = if c.enabled { 0 } else { DualFaults::DISABLED };
        match self.protocol.layout {
            HeartbeatLayout::Dual => disabled | c.injected,
            HeartbeatLayout::Single => {
                let can = if self.watchdog_tripped { SingleFaults::CAN_DISCONNECTED } else { 0 };
                disabled | can | c.injected
            }
        }
    }

    /// The motor speed of a channel in rpm: measured if set, else commanded.
    fn actual_rpm(&self, ch: Channel) -> f64 {
        let side = self.protocol.channels.side(ch);
        match self.measured {
            Some(t) => {
                let mps = if side == Side::Left { t.left_mps } else { t.right_mps };
                self.speed.motor_rpm(side, mps).0
            }
            None => {
                let c = self.get(ch);
                if c.enabled { self.protocol.scale.rpm(c.raw_speed) } else { 0.0 }
            }
        }
    }

    fn rpm16(rpm: f64) -> i16 {
        rpm.round().clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16
    }

    /// A frame from the bus at `now`; answers go to `out`.
    pub fn on_frame(&mut self, now: Stamp, frame: &CanFrame, out: &mut Vec<CanFrame>) {
        let command = match Command::from_frame(frame, self.protocol.node, self.protocol.encoding) {
            Ok(c) => c,
            Err(KeyaError::ForeignId { .. } | KeyaError::StandardId(_)) => {
                self.counters.ignored += 1;
                return;
            }
            Err(_) => {
                self.counters.decode_errors += 1;
                return;
            }
        };
        self.counters.requests += 1;
        self.last_command = Some(now);
        let full_scale = self.protocol.scale.full_scale;
        let reply = match command {
            Command::Enable(ch) => {
                let c = self.channel(ch);
                if c.injected == 0 {
                    c.enabled = true;
                    c.raw_speed = 0;
                }
                if self.channels.iter().all(|c| c.enabled) {
                    self.watchdog_tripped = false;
                }
                Reply::WriteAck { index: command.index() }
            }
            Command::Disable(ch) => {
                let c = self.channel(ch);
                c.enabled = false;
                c.raw_speed = 0;
                Reply::WriteAck { index: command.index() }
            }
            Command::SetSpeed(ch, v) => {
                let c = self.channel(ch);
                if c.enabled {
                    c.raw_speed = v.clamp(-full_scale, full_scale);
                }
                Reply::WriteAck { index: command.index() }
            }
            Command::SetTorque(..) | Command::SetPosition(..) => Reply::WriteAck { index: command.index() },
            Command::Query(q) => self.answer(q).to_reply(self.protocol.encoding),
        };
        if !self.silent {
            out.push(reply.to_frame(self.protocol.node));
            self.counters.replies_sent += 1;
        }
    }

    fn answer(&self, q: Query) -> Telemetry {
        match q {
            Query::Faults => Telemetry::Faults {
                a: DualFaults(self.fault_word(Channel::A)),
                b: DualFaults(self.fault_word(Channel::B)),
            },
            Query::Speed => Telemetry::Speeds {
                a_rpm: Self::rpm16(self.actual_rpm(Channel::A)),
                b_rpm: Self::rpm16(self.actual_rpm(Channel::B)),
            },
            Query::Current => Telemetry::Currents { a: 0, b: 0 },
            Query::BusVoltage => Telemetry::BusVoltage { raw: 48 },
            Query::Temperature => Telemetry::Temperatures { raw: [30, 30, 30, 0] },
            Query::Position => Telemetry::Position { counts: 0 },
            Query::Version => Telemetry::Version(20_210_915),
        }
    }

    /// The driver's 1 s command watchdog at `now`: no host frame for longer disables the channels.
    /// The simulation loop calls it on every step, whatever happens to the thread that moves the
    /// twin's bytes, so the vehicle stops even if that thread is stuck or dead.
    pub fn watchdog(&mut self, now: Stamp) {
        let quiet = self.last_command.is_none_or(|t| now.saturating_since(t) > self.watchdog);
        if quiet && self.channels.iter().any(|c| c.enabled) {
            tracing::info!("motor twin: no command for {:?}, watchdog disables the channels", self.watchdog);
            for c in &mut self.channels {
                c.enabled = false;
                c.raw_speed = 0;
            }
            self.watchdog_tripped = true;
            self.counters.watchdog_trips += 1;
        }
    }

    /// Counts answers the host never read.
    pub fn note_dropped(&mut self, bytes: usize) {
        self.counters.output_dropped_bytes += bytes as u64;
    }

    /// Time passing: the watchdog, and heartbeats into `out`.
    pub fn tick(&mut self, now: Stamp, out: &mut Vec<CanFrame>) {
        self.watchdog(now);
        if now >= self.next_heartbeat {
            self.next_heartbeat = now.saturating_add(self.heartbeat_period);
            let hb = match self.protocol.layout {
                HeartbeatLayout::Dual => Heartbeat::Dual {
                    a_speed_rpm: Self::rpm16(self.actual_rpm(Channel::A)),
                    b_speed_rpm: Self::rpm16(self.actual_rpm(Channel::B)),
                    a_angle: 0,
                    b_angle: 0,
                },
                HeartbeatLayout::Single => Heartbeat::Single {
                    angle: 0,
                    speed: Self::rpm16(self.actual_rpm(Channel::A)),
                    current: 0,
                    faults: SingleFaults(self.fault_word(Channel::A)),
                },
            };
            if !self.silent {
                out.push(hb.to_frame(self.protocol.node));
                self.counters.heartbeats_sent += 1;
            }
        }
    }
}

/// The USB–CAN adapter in front of the twin: the SLCAN commands it obeys and the bit rate of the bus.
#[derive(Debug, Clone)]
pub struct SlcanAdapter {
    framer: Framer,
    open: bool,
    bitrate: Option<Bitrate>,
    /// The bit rate the driver on the bus runs at: frames only cross when the adapter matches it.
    pub bus_bitrate: Bitrate,
}

impl SlcanAdapter {
    pub fn new(bus_bitrate: Bitrate) -> SlcanAdapter {
        SlcanAdapter { framer: Framer::new(), open: false, bitrate: None, bus_bitrate }
    }

    fn on_bus(&self) -> bool {
        self.open && self.bitrate == Some(self.bus_bitrate)
    }

    /// Bytes from the host: the adapter's answers and the twin's frames go to `out` as SLCAN lines.
    pub fn on_bytes(&mut self, now: Stamp, bytes: &[u8], twin: &mut KeyaTwin, out: &mut Vec<u8>) {
        let mut lines = Vec::new();
        self.framer.push(bytes, |m| lines.push(m));
        let mut frames = Vec::new();
        for line in lines {
            let answer = match line {
                Ok(Message::Frame { frame, .. }) if self.open => {
                    if self.on_bus() {
                        twin.on_frame(now, &frame, &mut frames);
                    }
                    Message::Transmitted { extended: frame.id().is_extended() }
                }
                Ok(Message::SetBitrate(rate)) if !self.open => {
                    self.bitrate = Some(rate);
                    Message::Ok
                }
                Ok(Message::Open | Message::ListenOnly) if !self.open && self.bitrate.is_some() => {
                    self.open = true;
                    Message::Ok
                }
                Ok(Message::Close) => {
                    self.open = false;
                    Message::Ok
                }
                Ok(Message::Timestamps(_) | Message::Status(None) | Message::Ok) => Message::Ok,
                Ok(Message::Version(None)) => Message::Version(Some(*b"1013")),
                _ => Message::Refused,
            };
            answer.encode(out);
        }
        Self::lines(&frames, out);
    }

    /// Time passing on the twin; its heartbeats go to `out` if the adapter is on the bus.
    pub fn tick(&mut self, now: Stamp, twin: &mut KeyaTwin, out: &mut Vec<u8>) {
        let mut frames = Vec::new();
        twin.tick(now, &mut frames);
        if self.on_bus() {
            Self::lines(&frames, out);
        }
    }

    fn lines(frames: &[CanFrame], out: &mut Vec<u8>) {
        for &frame in frames {
            Message::Frame { frame, timestamp_ms: None }.encode(out);
        }
    }
}

/// The twin on an in-memory CAN bus, for a simulation on a manual clock: a frame the host sends
/// reaches the twin at once, the twin's answers (and its heartbeats, as time passes) wait in the port
/// until the host receives them. `recv` never waits: time is the clock's, moved by the simulation.
/// The same driver adapter (`driver::Driver` over `link::KeyaLink`) runs on it as on a serial SLCAN
/// adapter or SocketCAN.
pub struct TwinCanPort {
    twin: Arc<Mutex<KeyaTwin>>,
    clock: Arc<dyn Clock>,
    inbox: std::collections::VecDeque<CanFrame>,
    out: Vec<CanFrame>,
    counters: PortCounters,
}

/// Answers waiting beyond this many are dropped (a host that never reads cannot grow the port).
const TWIN_PORT_INBOX: usize = 256;

impl TwinCanPort {
    pub fn new(twin: Arc<Mutex<KeyaTwin>>, clock: Arc<dyn Clock>) -> TwinCanPort {
        TwinCanPort {
            twin,
            clock,
            inbox: std::collections::VecDeque::new(),
            out: Vec::new(),
            counters: PortCounters::default(),
        }
    }

    fn take_out(&mut self) {
        for f in self.out.drain(..) {
            if self.inbox.len() >= TWIN_PORT_INBOX {
                self.inbox.pop_front();
            }
            self.inbox.push_back(f);
        }
    }
}

impl CanPort for TwinCanPort {
    fn send(&mut self, frame: &CanFrame) -> io::Result<()> {
        lock(&self.twin).on_frame(self.clock.now(), frame, &mut self.out);
        self.take_out();
        self.counters.frames_sent += 1;
        Ok(())
    }

    fn recv(&mut self, _timeout: Duration) -> io::Result<Incoming<CanFrame>> {
        lock(&self.twin).tick(self.clock.now(), &mut self.out);
        self.take_out();
        Ok(match self.inbox.pop_front() {
            Some(f) => {
                self.counters.frames_received += 1;
                Incoming::Message(f)
            }
            None => Incoming::Timeout,
        })
    }

    fn counters(&self) -> PortCounters {
        self.counters
    }
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cmd(c: Command) -> CanFrame {
        c.to_frame(1, crate::motor::keya::SpeedEncoding::Be32)
    }

    #[test]
    fn the_twin_reports_the_commanded_track_speeds_with_the_mirror_undone() {
        let mut twin = KeyaTwin::new(&MotorConfig::default());
        let mut out = Vec::new();
        let t = Stamp::from_millis(1);
        for c in [Command::Enable(Channel::A), Command::Enable(Channel::B)] {
            twin.on_frame(t, &cmd(c), &mut out);
        }
        // 0.5 m/s on r = 0.1 m, gear 30 is 1432.4 rpm: 4775 of 10000 at 3000 rpm rated; right mirrored
        twin.on_frame(t, &cmd(Command::SetSpeed(Channel::A, 4775)), &mut out);
        twin.on_frame(t, &cmd(Command::SetSpeed(Channel::B, -4775)), &mut out);
        let r = twin.report();
        assert_eq!(r.enabled, [true, true]);
        assert!((r.tracks.left_mps - 0.5).abs() < 1e-3 && (r.tracks.right_mps - 0.5).abs() < 1e-3, "{r:?}");
        assert_eq!(out.len(), 4, "every write is acknowledged");
        assert_eq!(out[0], Reply::WriteAck { index: 0x200D }.to_frame(1));
    }

    #[test]
    fn the_watchdog_disables_after_a_second_without_commands() {
        let mut twin = KeyaTwin::new(&MotorConfig::default());
        let mut out = Vec::new();
        twin.on_frame(Stamp::ZERO, &cmd(Command::Enable(Channel::A)), &mut out);
        twin.tick(Stamp::from_millis(1000), &mut out);
        assert!(twin.report().enabled[0]);
        twin.tick(Stamp::from_millis(1001), &mut out);
        assert!(!twin.report().enabled[0]);
        assert_eq!(twin.report().counters.watchdog_trips, 1);
    }

    #[test]
    fn status_queries_alone_keep_the_watchdog_fed_as_the_drivers_spec_says() {
        // motor.md §1.3: any frame from the host is a keep-alive, status queries included — so the
        // host must zero a stale command itself (the drive machine does), never rely on the driver
        let mut twin = KeyaTwin::new(&MotorConfig::default());
        let mut out = Vec::new();
        twin.on_frame(Stamp::ZERO, &cmd(Command::Enable(Channel::A)), &mut out);
        twin.on_frame(Stamp::ZERO, &cmd(Command::SetSpeed(Channel::A, 4775)), &mut out);
        for ms in (500..=5000).step_by(500) {
            twin.on_frame(Stamp::from_millis(ms), &cmd(Command::Query(crate::motor::keya::Query::Faults)), &mut out);
            twin.tick(Stamp::from_millis(ms + 400), &mut out);
        }
        let r = twin.report();
        assert!(r.enabled[0] && (r.tracks.left_mps - 0.5).abs() < 1e-3, "5 s of queries alone: {r:?}");
        assert_eq!(r.counters.watchdog_trips, 0);
        twin.tick(Stamp::from_millis(6001), &mut out);
        assert!(!twin.report().enabled[0], "a second of silence still trips it");
    }

    #[test]
    fn the_driver_adapter_runs_the_twin_on_an_in_memory_bus_on_a_manual_clock() {
        use crate::motor::driver::Driver;
        use crate::motor::link::KeyaLink;
        use crate::motor::machine::{DriveMachine, Timing};
        use crate::time::ManualClock;
        let config = MotorConfig::default();
        let clock = ManualClock::new(Stamp::ZERO);
        let shared: Arc<dyn Clock> = Arc::new(clock.clone());
        let twin = Arc::new(Mutex::new(KeyaTwin::new(&config)));
        let port = TwinCanPort::new(twin.clone(), shared.clone());
        let link = KeyaLink::new(port, config.node_id, config.keya.speed_encoding);
        let machine = DriveMachine::new(
            KeyaProtocol::from_config(&config),
            Timing::from_config(&config),
            SpeedScale::from_config(&config),
            Stamp::ZERO,
        );
        let mut driver = Driver::new(machine, link, shared, Duration::from_millis(200));
        use crate::motor::driver::MotorDrive as _;
        let wanted = TrackSpeeds { left_mps: 0.3, right_mps: 0.25 };
        for _ in 0..100 {
            clock.advance(Duration::from_millis(10));
            driver.set_command(wanted, clock.now());
            for _ in 0..8 {
                driver.turn(Duration::ZERO);
            }
        }
        let r = lock(&twin).report();
        assert!((r.tracks.left_mps - 0.3).abs() < 1e-3 && (r.tracks.right_mps - 0.25).abs() < 1e-3, "{r:?}");
        assert_eq!(driver.shutdown().phase, crate::msg::DrivePhase::Stopped);
        assert_eq!(lock(&twin).report().enabled, [false, false]);
    }
}
