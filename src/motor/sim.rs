//! The motor driver's twin: a KEYA dual-channel driver behind an SLCAN adapter (or on a SocketCAN
//! bus), and a ZLAC8015D on Modbus, each decoding the same frames with the same codecs as the driver
//! adapter and answering as the real unit does. The simulator drives its vehicle model with the track
//! speeds the twin reports; `orchard-nav sim-vehicle` exposes the twin on a pseudo-terminal that the
//! daemon opens as its USB–CAN adapter or RS-485 port.
//!
//! The cores ([`KeyaTwin`], [`ZlacTwin`]) are pure: frames or bytes and a time in, answers out. The
//! serving loops below move bytes between a stream and a core; [`spawn_keya_pty`] and
//! [`spawn_zlac_pty`] run one on a thread, on the master side of a fresh pseudo-terminal.
//!
//! Behaviour modelled (`docs/specs/motor.md` §1.3–1.7): acknowledgements and query replies, heartbeats (1 Hz
//! dual layout, 20 ms single), the 1000 ms command watchdog that disables the channels until they are
//! re-enabled, injected faults (the channel stops and reports the bits until cleared), silence (no
//! answer at all, to simulate a communication loss), and for the ZLAC8015D the latched alarm that
//! "clear alarm" resets and the optional communication-offline time.

use serde::Serialize;
use std::io;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::can::{CanFrame, CanPort, Incoming, PortCounters};
use super::keya::{
    Channel, Command, DualFaults, Heartbeat, HeartbeatLayout, KeyaError, Query, Reply, SingleFaults, Telemetry,
};
use super::port::{ByteStream, read_until};
use super::protocol::{ChannelMap, KeyaProtocol, ZlacProtocol};
use super::slcan::{self, Bitrate, Framer, Message};
use super::zlac8015d::{self as zlac, Direction, Registers, Request, Response, RtuFramer, control, reg};
use super::{KEYA_WATCHDOG_MS, MotorConfig, Side, SpeedScale};
use crate::msg::TrackSpeeds;
use crate::time::{Clock, Stamp};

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

#[derive(Debug, Clone, Copy, Default)]
struct TwinChannel {
    enabled: bool,
    raw_speed: i32,
    injected: u16,
}

/// A KEYA dual-channel driver; see the module docs.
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

fn ch_index(ch: Channel) -> usize {
    match ch {
        Channel::A => 0,
        Channel::B => 1,
    }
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

/// A ZLAC8015D: a Modbus slave with the registers of `docs/specs/motor.md` §1.7; see the module docs.
#[derive(Debug, Clone)]
pub struct ZlacTwin {
    protocol: ZlacProtocol,
    speed: SpeedScale,
    framer: RtuFramer,
    mode: u16,
    enabled: bool,
    /// Target rpm of the L and R motors.
    target: [i16; 2],
    accel_decel: [u16; 4],
    offline_ms: u16,
    /// Fault conditions present now (injected), and the alarm latched from them.
    condition: [u16; 2],
    latched: [u16; 2],
    last_request: Option<Stamp>,
    silent: bool,
    measured: Option<TrackSpeeds>,
    counters: TwinCounters,
}

impl ZlacTwin {
    pub fn new(config: &MotorConfig) -> ZlacTwin {
        ZlacTwin {
            protocol: ZlacProtocol::from_config(config),
            speed: SpeedScale::from_config(config),
            framer: RtuFramer::new(Direction::Request),
            mode: 0,
            enabled: false,
            target: [0; 2],
            accel_decel: [0; 4],
            offline_ms: 0,
            condition: [0; 2],
            latched: [0; 2],
            last_request: None,
            silent: false,
            measured: None,
            counters: TwinCounters::default(),
        }
    }

    fn map(&self) -> ChannelMap {
        self.protocol.channels
    }

    /// Index (0 = L, 1 = R) of `side`'s motor.
    fn motor(&self, side: Side) -> usize {
        ch_index(self.map().channel(side))
    }

    /// Makes `side`'s motor report fault `bits` (a [`zlac::ZlacFaults`] code) and stop; the alarm
    /// stays latched until the condition is cleared and the host writes "clear alarm".
    pub fn inject_fault(&mut self, side: Side, bits: u16) {
        let i = self.motor(side);
        if let (Some(c), Some(l)) = (self.condition.get_mut(i), self.latched.get_mut(i)) {
            *c |= bits;
            *l |= bits;
        }
        self.enabled = false;
    }

    pub fn clear_faults(&mut self) {
        self.condition = [0; 2];
    }

    pub fn set_silent(&mut self, silent: bool) {
        self.silent = silent;
    }

    pub fn set_measured(&mut self, tracks: Option<TrackSpeeds>) {
        self.measured = tracks;
    }

    pub fn report(&self) -> TwinReport {
        let running = self.enabled && self.mode == zlac::MODE_VELOCITY;
        let track = |side: Side| {
            let rpm = self.target.get(self.motor(side)).copied().unwrap_or(0);
            if running { self.speed.track_mps(side, rpm.into()) } else { 0.0 }
        };
        TwinReport {
            tracks: TrackSpeeds { left_mps: track(Side::Left), right_mps: track(Side::Right) },
            enabled: [self.enabled, self.enabled],
            counters: self.counters,
        }
    }

    /// Actual speed of motor `i` in 0.1 rpm.
    fn actual_decirpm(&self, i: usize) -> u16 {
        let side = self.map().side(if i == 0 { Channel::A } else { Channel::B });
        let rpm = match self.measured {
            Some(t) => self.speed.motor_rpm(side, if side == Side::Left { t.left_mps } else { t.right_mps }).0,
            None if self.enabled && self.mode == zlac::MODE_VELOCITY => {
                f64::from(self.target.get(i).copied().unwrap_or(0))
            }
            None => 0.0,
        };
        ((rpm * 10.0).round().clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16) as u16
    }

    fn read(&self, address: u16) -> u16 {
        let pair = |v: [u16; 2], base: u16| v.get(usize::from(address - base)).copied().unwrap_or(0);
        match address {
            reg::OFFLINE_TIME => self.offline_ms,
            reg::MODE => self.mode,
            a @ 0x2080..=0x2083 => self.accel_decel.get(usize::from(a - 0x2080)).copied().unwrap_or(0),
            0x2088 | 0x2089 => pair(self.target.map(|t| t as u16), reg::TARGET_RPM_L),
            reg::BUS_VOLTAGE => 4800,
            0x20A2 => u16::from(self.enabled),
            reg::MOTOR_TEMPERATURE | reg::DRIVER_TEMPERATURE => 30,
            0x20A5 | 0x20A6 => pair(self.latched, reg::FAULT_L),
            0x20AB | 0x20AC => self.actual_decirpm(usize::from(address - reg::ACTUAL_SPEED_L)),
            _ => 0,
        }
    }

    /// Writes a register; `false` for an address the driver does not have (exception 2).
    fn write(&mut self, address: u16, value: u16) -> bool {
        match address {
            reg::OFFLINE_TIME => self.offline_ms = value,
            reg::MODE => self.mode = value,
            reg::CONTROL => match value {
                control::ENABLE => self.enabled = self.latched == [0, 0],
                control::STOP | control::EMERGENCY_STOP => {
                    self.enabled = false;
                    self.target = [0; 2];
                }
                control::CLEAR_ALARM => self.latched = self.condition,
                _ => {}
            },
            a @ 0x2080..=0x2083 => {
                if let Some(slot) = self.accel_decel.get_mut(usize::from(a - 0x2080)) {
                    *slot = value;
                }
            }
            a @ (0x2088 | 0x2089) => {
                if let Some(slot) = self.target.get_mut(usize::from(a - reg::TARGET_RPM_L)) {
                    *slot = value as i16;
                }
            }
            _ => return false,
        }
        true
    }

    fn respond(&mut self, request: &Request) -> Response {
        let slave = request.slave();
        let exception = |function, code| Response::Exception { slave, function, code };
        match *request {
            Request::ReadHolding { address, count, .. } => {
                let values: Vec<u16> = (0..count).map(|i| self.read(address.wrapping_add(i))).collect();
                match Registers::new(&values) {
                    Ok(values) => Response::ReadHolding { slave, values },
                    Err(_) => exception(zlac::READ_HOLDING, 3),
                }
            }
            Request::WriteSingle { address, value, .. } => {
                if self.write(address, value) {
                    Response::WriteSingle { slave, address, value }
                } else {
                    exception(zlac::WRITE_SINGLE, 2)
                }
            }
            Request::WriteMultiple { address, values, .. } => {
                let ok =
                    values.as_slice().iter().enumerate().all(|(i, &v)| self.write(address.wrapping_add(i as u16), v));
                if ok {
                    Response::WriteMultiple { slave, address, count: values.len() }
                } else {
                    exception(zlac::WRITE_MULTIPLE, 2)
                }
            }
        }
    }

    /// Bytes from the master at `now`; response frames go to `out`.
    pub fn on_bytes(&mut self, now: Stamp, bytes: &[u8], out: &mut Vec<u8>) {
        let mut requests = Vec::new();
        let mut errors = 0;
        self.framer.push(bytes, |f| match f.map(Request::decode) {
            Ok(Ok(r)) => requests.push(r),
            _ => errors += 1,
        });
        self.counters.decode_errors += errors;
        for request in requests {
            if request.slave() != self.protocol.slave {
                self.counters.ignored += 1;
                continue;
            }
            self.counters.requests += 1;
            self.last_request = Some(now);
            let response = self.respond(&request);
            if !self.silent {
                response.encode(out);
                self.counters.replies_sent += 1;
            }
        }
    }

    /// Time passing: latch present faults, and the communication-offline stop.
    /// The communication-offline watchdog at `now` (see [`KeyaTwin::watchdog`]).
    pub fn watchdog(&mut self, now: Stamp) {
        self.tick(now);
    }

    /// Counts answers the host never read.
    pub fn note_dropped(&mut self, bytes: usize) {
        self.counters.output_dropped_bytes += bytes as u64;
    }

    pub fn tick(&mut self, now: Stamp) {
        for (l, c) in self.latched.iter_mut().zip(self.condition) {
            *l |= c;
        }
        if self.latched != [0, 0] {
            self.enabled = false;
        }
        let offline = Duration::from_millis(self.offline_ms.into());
        if self.offline_ms > 0 && self.enabled && self.last_request.is_none_or(|t| now.saturating_since(t) > offline) {
            tracing::info!("ZLAC twin: no request for {offline:?}, stopping");
            self.enabled = false;
            self.target = [0; 2];
            self.counters.watchdog_trips += 1;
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

/// How long a write to the host may wait for room before the rest of the answer is dropped.
const WRITE_WAIT: Duration = Duration::from_millis(5);

/// Writes what the host has room for within [`WRITE_WAIT`]; returns the bytes that did not fit. A
/// host that does not read must not stop the twin: a real adapter drops what its host leaves unread.
fn write_or_drop<S: ByteStream>(stream: &mut S, mut bytes: &[u8]) -> io::Result<usize> {
    let deadline = Instant::now() + WRITE_WAIT;
    while !bytes.is_empty() {
        match stream.write(bytes) {
            Ok(0) => break,
            Ok(n) => bytes = bytes.get(n..).unwrap_or_default(),
            Err(e) if matches!(e.kind(), io::ErrorKind::TimedOut | io::ErrorKind::WouldBlock) => {}
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            // the host's end closed: nobody to answer
            Err(e) if e.raw_os_error() == Some(nix::libc::EIO) => break,
            Err(e) => return Err(e),
        }
        if Instant::now() >= deadline {
            break;
        }
    }
    Ok(bytes.len())
}

/// Reads `stream` in 5 ms slices until `stop`; each slice's bytes (maybe none) and the time go to
/// `step`, and what it writes into the buffer goes back on the stream, as far as the host reads it
/// (the rest is handed to `dropped`).
fn serve_byte_stream<S: ByteStream>(
    mut stream: S,
    clock: &dyn Clock,
    stop: &AtomicBool,
    mut step: impl FnMut(Stamp, &[u8], &mut Vec<u8>),
    mut dropped: impl FnMut(usize),
) -> io::Result<()> {
    let mut buf = [0u8; 512];
    let mut out = Vec::with_capacity(512);
    while !stop.load(Ordering::Acquire) {
        let n = match read_until(&mut stream, &mut buf, Instant::now() + Duration::from_millis(5)) {
            Ok(n) => n,
            // the daemon closed its end of the pseudo-terminal: wait for it to open again
            Err(e) if e.raw_os_error() == Some(nix::libc::EIO) => {
                std::thread::sleep(Duration::from_millis(5));
                0
            }
            Err(e) => return Err(e),
        };
        out.clear();
        step(clock.now(), buf.get(..n).unwrap_or(&[]), &mut out);
        if !out.is_empty() {
            let left = write_or_drop(&mut stream, &out)?;
            if left > 0 {
                dropped(left);
            }
        }
    }
    Ok(())
}

/// Serves a KEYA twin behind an SLCAN adapter on `stream` until `stop`.
pub fn serve_keya_slcan<S: ByteStream>(
    stream: S,
    twin: &Mutex<KeyaTwin>,
    adapter: &mut SlcanAdapter,
    clock: &dyn Clock,
    stop: &AtomicBool,
) -> io::Result<()> {
    serve_byte_stream(
        stream,
        clock,
        stop,
        |now, bytes, out| {
            let mut t = lock(twin);
            adapter.on_bytes(now, bytes, &mut t, out);
            adapter.tick(now, &mut t, out);
        },
        |n| lock(twin).note_dropped(n),
    )
}

/// Serves a KEYA twin on a CAN port (SocketCAN) until `stop`.
pub fn serve_keya_can<P: CanPort>(
    mut port: P,
    twin: &Mutex<KeyaTwin>,
    clock: &dyn Clock,
    stop: &AtomicBool,
) -> io::Result<()> {
    let mut out = Vec::new();
    while !stop.load(Ordering::Acquire) {
        out.clear();
        let got = port.recv(Duration::from_millis(5))?;
        {
            let mut t = lock(twin);
            let now = clock.now();
            if let Incoming::Message(frame) = got {
                t.on_frame(now, &frame, &mut out);
            }
            t.tick(now, &mut out);
        }
        for frame in &out {
            port.send(frame)?;
        }
    }
    Ok(())
}

/// Serves a ZLAC8015D twin on `stream` until `stop`.
pub fn serve_zlac<S: ByteStream>(
    stream: S,
    twin: &Mutex<ZlacTwin>,
    clock: &dyn Clock,
    stop: &AtomicBool,
) -> io::Result<()> {
    serve_byte_stream(
        stream,
        clock,
        stop,
        |now, bytes, out| {
            let mut t = lock(twin);
            t.on_bytes(now, bytes, out);
            t.tick(now);
        },
        |n| lock(twin).note_dropped(n),
    )
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// A twin running on its own thread on the master side of a pseudo-terminal.
pub struct TwinHandle<T> {
    twin: Arc<Mutex<T>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<io::Result<()>>>,
    path: String,
    /// Held open so that the master never sees a hang-up while the daemon reopens the port.
    _slave: serialport::TTYPort,
}

impl<T> TwinHandle<T> {
    /// The device path to give the daemon as its `[motor] port`.
    pub fn path(&self) -> &str {
        &self.path
    }

    /// Runs `f` on the twin (inject a fault, fall silent, read the report).
    pub fn with<R>(&self, f: impl FnOnce(&mut T) -> R) -> R {
        f(&mut lock(&self.twin))
    }

    /// `Ok` while the twin's I/O thread runs; once it has ended (an I/O error, a panic), the reason.
    pub fn check(&mut self) -> io::Result<()> {
        if self.thread.as_ref().is_some_and(|t| !t.is_finished()) {
            return Ok(());
        }
        let why = match self.thread.take().map(JoinHandle::join) {
            Some(Ok(Ok(()))) => "it stopped".to_owned(),
            Some(Ok(Err(e))) => e.to_string(),
            Some(Err(_)) => "it panicked".to_owned(),
            None => "it had ended before".to_owned(),
        };
        Err(io::Error::other(format!("the motor twin's I/O thread has ended: {why}")))
    }

    /// Stops the thread and returns how it ended.
    pub fn stop(mut self) -> io::Result<()> {
        self.halt()
    }

    fn halt(&mut self) -> io::Result<()> {
        self.stop.store(true, Ordering::Release);
        match self.thread.take().map(JoinHandle::join) {
            Some(Ok(result)) => result,
            Some(Err(_)) => Err(io::Error::other("motor twin thread panicked")),
            None => Ok(()),
        }
    }
}

impl<T> Drop for TwinHandle<T> {
    fn drop(&mut self) {
        let _ = self.halt();
    }
}

fn pty() -> io::Result<(serialport::TTYPort, serialport::TTYPort, String)> {
    let (master, slave) = serialport::TTYPort::pair().map_err(io::Error::from)?;
    let path =
        serialport::SerialPort::name(&slave).ok_or_else(|| io::Error::other("pseudo-terminal without a name"))?;
    Ok((master, slave, path))
}

/// Starts a KEYA twin behind an SLCAN adapter on a new pseudo-terminal; the adapter's bus runs at
/// `[motor] can_bitrate_kbps`.
pub fn spawn_keya_pty(config: &MotorConfig, clock: Arc<dyn Clock>) -> io::Result<TwinHandle<KeyaTwin>> {
    let (master, slave, path) = pty()?;
    let twin = Arc::new(Mutex::new(KeyaTwin::new(config)));
    let stop = Arc::new(AtomicBool::new(false));
    let bus = slcan::Bitrate::from_kbps(config.can_bitrate_kbps).unwrap_or(Bitrate::K500);
    let (t, s) = (twin.clone(), stop.clone());
    let thread = std::thread::Builder::new().name("motor-twin".into()).spawn(move || {
        let mut adapter = SlcanAdapter::new(bus);
        serve_keya_slcan(master, &t, &mut adapter, clock.as_ref(), &s)
    })?;
    Ok(TwinHandle { twin, stop, thread: Some(thread), path, _slave: slave })
}

/// Starts a ZLAC8015D twin on a new pseudo-terminal.
pub fn spawn_zlac_pty(config: &MotorConfig, clock: Arc<dyn Clock>) -> io::Result<TwinHandle<ZlacTwin>> {
    let (master, slave, path) = pty()?;
    let twin = Arc::new(Mutex::new(ZlacTwin::new(config)));
    let stop = Arc::new(AtomicBool::new(false));
    let (t, s) = (twin.clone(), stop.clone());
    let thread = std::thread::Builder::new()
        .name("motor-twin".into())
        .spawn(move || serve_zlac(master, &t, clock.as_ref(), &s))?;
    Ok(TwinHandle { twin, stop, thread: Some(thread), path, _slave: slave })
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
    fn a_twin_whose_io_thread_ended_says_so_and_why() {
        // the live loop asks every step and ends the run with this error (sim::live::run_live)
        let (_master, slave, path) = pty().unwrap();
        let thread = std::thread::spawn(|| Err(io::Error::other("write to the host failed")));
        let mut handle = TwinHandle {
            twin: Arc::new(Mutex::new(KeyaTwin::new(&MotorConfig::default()))),
            stop: Arc::new(AtomicBool::new(false)),
            thread: Some(thread),
            path,
            _slave: slave,
        };
        while handle.thread.as_ref().is_some_and(|t| !t.is_finished()) {
            std::thread::yield_now();
        }
        let e = handle.check().unwrap_err().to_string();
        assert!(e.contains("I/O thread has ended") && e.contains("write to the host failed"), "{e}");
        assert!(handle.check().is_err(), "and stays ended");
    }

    #[test]
    fn a_zlac_alarm_stays_latched_until_cleared_after_the_condition_ends() {
        let config = MotorConfig { driver: crate::motor::DriverKind::Zlac8015d, ..MotorConfig::default() };
        let mut twin = ZlacTwin::new(&config);
        let enable = Request::WriteSingle { slave: 1, address: reg::CONTROL, value: control::ENABLE };
        let clear = Request::WriteSingle { slave: 1, address: reg::CONTROL, value: control::CLEAR_ALARM };
        let mut frame = Vec::new();
        let mut out = Vec::new();
        twin.inject_fault(Side::Left, zlac::ZlacFaults::OVER_CURRENT);
        enable.encode(&mut frame);
        twin.on_bytes(Stamp::ZERO, &frame, &mut out);
        assert!(!twin.report().enabled[0], "no enable while the alarm is latched");
        twin.clear_faults();
        frame.clear();
        clear.encode(&mut frame);
        enable.encode(&mut frame);
        twin.on_bytes(Stamp::ZERO, &frame, &mut out);
        assert!(twin.report().enabled[0]);
        assert_eq!(twin.report().counters.replies_sent, 3);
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
