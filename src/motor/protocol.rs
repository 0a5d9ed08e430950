//! The machine's [`Protocol`] for each driver: how a [`Step`] becomes KEYA commands or Modbus requests,
//! and what the driver's answers mean as [`Event`]s. Pure, like the codecs it joins to the machine.
//!
//! | step | KEYA (per channel, CAN) | ZLAC8015D (both motors, Modbus) |
//! |---|---|---|
//! | enable | `Enable(A)`, `Enable(B)` | accel, decel, [offline time], mode 3, control 0x08 |
//! | disable | `Disable(A)`, `Disable(B)` | control 0x07 |
//! | speeds | `SetSpeed(A)`, `SetSpeed(B)`: ±full scale = ± rated rpm | one write of 0x2088/0x2089, int16 rpm |
//! | poll | faults every other cycle; speed, current, voltage, temperature between | same rotation |
//! | clear faults | nothing (a re-enable clears the watchdog state) | control 0x06 (clear alarm) |

use std::collections::VecDeque;

use super::can::CanFrame;
use super::keya::{self, Channel, Command, FromDriver, HeartbeatLayout, KeyaError, Query, Reply, SpeedEncoding};
use super::machine::{Event, Heard, Protocol, Step};
use super::zlac8015d::{self as zlac, ModbusError, Registers, Request, Response, control, reg};
use super::{DecodeError, MotorConfig, Side};
use crate::msg::ChannelReport;

/// Motor rpm ↔ the KEYA's command units: ±`full_scale` = ± rated speed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandScale {
    pub rated_rpm: f64,
    pub full_scale: i32,
}

impl CommandScale {
    pub fn raw(&self, rpm: f64) -> i32 {
        let fs = f64::from(self.full_scale);
        let v = (rpm / self.rated_rpm * fs).round();
        if v.is_finite() { v.clamp(-fs, fs) as i32 } else { 0 }
    }

    pub fn rpm(&self, raw: i32) -> f64 {
        f64::from(raw.clamp(-self.full_scale, self.full_scale)) / f64::from(self.full_scale) * self.rated_rpm
    }
}

/// Which channel drives which side.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChannelMap {
    pub left: Channel,
}

impl ChannelMap {
    pub fn channel(self, side: Side) -> Channel {
        match side {
            Side::Left => self.left,
            Side::Right => self.left.other(),
        }
    }

    pub fn side(self, channel: Channel) -> Side {
        if channel == self.left { Side::Left } else { Side::Right }
    }
}

/// What a poll step asks, in turn: the status every other cycle.
const KEYA_ROTATION: [Query; 8] = [
    Query::Faults,
    Query::Speed,
    Query::Faults,
    Query::Current,
    Query::Faults,
    Query::BusVoltage,
    Query::Faults,
    Query::Temperature,
];

/// The KEYA protocol (`keya.rs`) for the machine.
#[derive(Debug, Clone)]
pub struct KeyaProtocol {
    pub node: u8,
    pub encoding: SpeedEncoding,
    pub layout: HeartbeatLayout,
    pub scale: CommandScale,
    pub channels: ChannelMap,
    next_poll: usize,
}

impl KeyaProtocol {
    pub fn from_config(c: &MotorConfig) -> KeyaProtocol {
        KeyaProtocol {
            node: c.node_id,
            encoding: c.keya.speed_encoding,
            layout: c.keya.heartbeat_layout,
            scale: CommandScale {
                rated_rpm: c.rated_rpm,
                full_scale: c.keya.speed_full_scale.min(i32::MAX as u32) as i32,
            },
            channels: ChannelMap { left: c.left_channel },
            next_poll: 0,
        }
    }

    /// The CAN frame of a command.
    pub fn frame(&self, command: Command) -> CanFrame {
        command.to_frame(self.node, self.encoding)
    }

    /// A channel's status word, read the way the configured unit family defines its bits.
    fn report(&self, word: u16) -> ChannelReport {
        let (disabled, faults) = match self.layout {
            HeartbeatLayout::Dual => (keya::DualFaults(word).disabled(), keya::DualFaults(word).faults()),
            HeartbeatLayout::Single => (keya::SingleFaults(word).disabled(), keya::SingleFaults(word).faults()),
        };
        ChannelReport { enabled: Some(!disabled), fault: faults != 0, word }
    }
}

impl Protocol for KeyaProtocol {
    type Tx = Command;
    type Rx = CanFrame;

    fn plan(&mut self, step: Step, out: &mut VecDeque<Command>) {
        let ch = |side| self.channels.channel(side);
        match step {
            Step::Enable { left, right } => {
                for (side, wanted) in [(Side::Left, left), (Side::Right, right)] {
                    if wanted {
                        out.push_back(Command::Enable(ch(side)));
                    }
                }
            }
            Step::Disable => {
                out.push_back(Command::Disable(ch(Side::Left)));
                out.push_back(Command::Disable(ch(Side::Right)));
            }
            Step::Speeds { left_rpm, right_rpm } => {
                out.push_back(Command::SetSpeed(ch(Side::Left), self.scale.raw(left_rpm)));
                out.push_back(Command::SetSpeed(ch(Side::Right), self.scale.raw(right_rpm)));
            }
            Step::Poll => {
                let q = KEYA_ROTATION.get(self.next_poll % KEYA_ROTATION.len()).copied().unwrap_or(Query::Faults);
                self.next_poll = self.next_poll.wrapping_add(1);
                out.push_back(Command::Query(q));
            }
            Step::PollStatus => out.push_back(Command::Query(Query::Faults)),
            Step::ClearFaults => {}
        }
    }

    fn interpret(&self, frame: &CanFrame, inflight: Option<&Command>, events: &mut Vec<Event>) -> Heard {
        let side = |ch| self.channels.side(ch);
        let message = match FromDriver::from_frame(frame, self.node, self.layout) {
            Ok(m) => m,
            Err(KeyaError::ForeignId { .. } | KeyaError::StandardId(_)) => return Heard::Foreign,
            Err(e) => return Heard::Invalid(e.into()),
        };
        let reply = match message {
            FromDriver::Heartbeat(keya::Heartbeat::Dual { a_speed_rpm, b_speed_rpm, .. }) => {
                events.push(Event::MeasuredRpm(side(Channel::A), a_speed_rpm.into()));
                events.push(Event::MeasuredRpm(side(Channel::B), b_speed_rpm.into()));
                return Heard::Heartbeat;
            }
            FromDriver::Heartbeat(keya::Heartbeat::Single { speed, current, faults, .. }) => {
                let a = side(Channel::A);
                let report =
                    ChannelReport { enabled: Some(!faults.disabled()), fault: faults.faults() != 0, word: faults.0 };
                events.push(Event::Report(a, report));
                events.push(Event::MeasuredRpm(a, speed.into()));
                events.push(Event::CurrentRaw(a, current as u16));
                return Heard::Heartbeat;
            }
            FromDriver::Reply(r) => r,
        };
        let answers = inflight.is_some_and(|c| {
            c.index() == reply.index()
                && match reply {
                    Reply::WriteAck { .. } => !matches!(c, Command::Query(_)),
                    Reply::Value { .. } => matches!(c, Command::Query(_)),
                    Reply::Abort { .. } => true,
                }
        });
        match reply {
            Reply::WriteAck { .. } if answers => match inflight {
                Some(Command::Enable(ch)) => events.push(Event::Enabled(side(*ch))),
                Some(Command::Disable(ch)) => events.push(Event::Disabled(side(*ch))),
                _ => {}
            },
            Reply::WriteAck { .. } => {}
            Reply::Value { .. } => match reply.telemetry(self.encoding) {
                Some(keya::Telemetry::Faults { a, b }) => {
                    events.push(Event::Report(side(Channel::A), self.report(a.0)));
                    events.push(Event::Report(side(Channel::B), self.report(b.0)));
                }
                Some(keya::Telemetry::Speeds { a_rpm, b_rpm }) => {
                    events.push(Event::MeasuredRpm(side(Channel::A), a_rpm.into()));
                    events.push(Event::MeasuredRpm(side(Channel::B), b_rpm.into()));
                }
                Some(keya::Telemetry::Currents { a, b }) => {
                    events.push(Event::CurrentRaw(side(Channel::A), a));
                    events.push(Event::CurrentRaw(side(Channel::B), b));
                }
                Some(keya::Telemetry::BusVoltage { raw }) => events.push(Event::BusVoltageRaw(raw)),
                Some(keya::Telemetry::Temperatures { raw }) => {
                    events.push(Event::TemperatureRaw(u32::from_be_bytes(raw)))
                }
                Some(keya::Telemetry::Position { .. } | keya::Telemetry::Version(_)) | None => {}
            },
            Reply::Abort { code, .. } => events.push(Event::Rejected(code)),
        }
        if answers { Heard::Answer } else { Heard::Unsolicited }
    }

    fn supersedable(&self, tx: &Command) -> bool {
        matches!(tx, Command::SetSpeed(..) | Command::Query(_))
    }

    fn status_confirms_enable(&self) -> bool {
        true
    }
}

/// A Modbus response with the request it answers (the one in flight when it was framed), as the
/// ZLAC8015D link delivers it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Exchange {
    pub request: Option<Request>,
    pub response: Response,
}

/// The ZLAC8015D protocol (`zlac8015d.rs`) for the machine. Its "L" motor is channel A.
#[derive(Debug, Clone)]
pub struct ZlacProtocol {
    pub slave: u8,
    pub rated_rpm: f64,
    pub accel_ms: u16,
    pub decel_ms: u16,
    pub offline_timeout_ms: u16,
    pub channels: ChannelMap,
    next_poll: usize,
}

/// (first register, count) of the poll rotation: faults every other cycle.
const ZLAC_ROTATION: [(u16, u16); 6] = [
    (reg::FAULT_L, 2),
    (reg::ACTUAL_SPEED_L, 2),
    (reg::FAULT_L, 2),
    (reg::BUS_VOLTAGE, 1),
    (reg::FAULT_L, 2),
    (reg::MOTOR_TEMPERATURE, 1),
];

impl ZlacProtocol {
    pub fn from_config(c: &MotorConfig) -> ZlacProtocol {
        ZlacProtocol {
            slave: c.node_id,
            rated_rpm: c.rated_rpm,
            accel_ms: c.zlac8015d.accel_ms,
            decel_ms: c.zlac8015d.decel_ms,
            offline_timeout_ms: c.zlac8015d.offline_timeout_ms,
            channels: ChannelMap { left: c.left_channel },
            next_poll: 0,
        }
    }

    /// int16 rpm, bounded to the rated speed.
    pub fn raw_rpm(&self, rpm: f64) -> u16 {
        let bound = self.rated_rpm.min(f64::from(i16::MAX));
        let v = rpm.round();
        (if v.is_finite() { v.clamp(-bound, bound) as i16 } else { 0 }) as u16
    }

    fn write(&self, address: u16, value: u16) -> Request {
        Request::WriteSingle { slave: self.slave, address, value }
    }

    fn write2(&self, address: u16, l: u16, r: u16) -> Option<Request> {
        Some(Request::WriteMultiple { slave: self.slave, address, values: Registers::new(&[l, r]).ok()? })
    }

    fn read(&self, address: u16, count: u16) -> Request {
        Request::ReadHolding { slave: self.slave, address, count }
    }

    /// The sides of the driver's (L, R) registers.
    fn sides(&self) -> [Side; 2] {
        [self.channels.side(Channel::A), self.channels.side(Channel::B)]
    }
}

impl Protocol for ZlacProtocol {
    type Tx = Request;
    type Rx = Exchange;

    fn plan(&mut self, step: Step, out: &mut VecDeque<Request>) {
        match step {
            Step::Enable { left, right } => {
                if !(left || right) {
                    return;
                }
                out.extend(self.write2(reg::ACCEL_L, self.accel_ms, self.accel_ms));
                out.extend(self.write2(reg::DECEL_L, self.decel_ms, self.decel_ms));
                if self.offline_timeout_ms > 0 {
                    out.push_back(self.write(reg::OFFLINE_TIME, self.offline_timeout_ms));
                }
                out.push_back(self.write(reg::MODE, zlac::MODE_VELOCITY));
                out.push_back(self.write(reg::CONTROL, control::ENABLE));
            }
            Step::Disable => out.push_back(self.write(reg::CONTROL, control::STOP)),
            Step::Speeds { left_rpm, right_rpm } => {
                let [l_side, _] = self.sides();
                let (l, r) = if l_side == Side::Left { (left_rpm, right_rpm) } else { (right_rpm, left_rpm) };
                out.extend(self.write2(reg::TARGET_RPM_L, self.raw_rpm(l), self.raw_rpm(r)));
            }
            Step::Poll => {
                let (address, count) =
                    ZLAC_ROTATION.get(self.next_poll % ZLAC_ROTATION.len()).copied().unwrap_or((reg::FAULT_L, 2));
                self.next_poll = self.next_poll.wrapping_add(1);
                out.push_back(self.read(address, count));
            }
            Step::PollStatus => out.push_back(self.read(reg::FAULT_L, 2)),
            Step::ClearFaults => out.push_back(self.write(reg::CONTROL, control::CLEAR_ALARM)),
        }
    }

    fn interpret(&self, ex: &Exchange, inflight: Option<&Request>, events: &mut Vec<Event>) -> Heard {
        if ex.response.slave() != self.slave {
            return Heard::Foreign;
        }
        let Some(request) = ex.request else { return Heard::Unsolicited };
        if !ex.response.answers(&request) {
            return Heard::Invalid(DecodeError::Modbus(ModbusError::NotTheAnswer { function: request.function() }));
        }
        let [l_side, r_side] = self.sides();
        match (request, ex.response) {
            (_, Response::Exception { code, .. }) => events.push(Event::Rejected(code.into())),
            (Request::WriteSingle { address: reg::CONTROL, value, .. }, _) if value == control::ENABLE => {
                events.extend([Event::Enabled(l_side), Event::Enabled(r_side)]);
            }
            (Request::WriteSingle { address: reg::CONTROL, value, .. }, _) if value == control::STOP => {
                events.extend([Event::Disabled(l_side), Event::Disabled(r_side)]);
            }
            (Request::ReadHolding { address, .. }, Response::ReadHolding { values, .. }) => {
                match (address, values.as_slice()) {
                    (reg::FAULT_L, &[l, r]) => {
                        for (side, word) in [(l_side, l), (r_side, r)] {
                            events.push(Event::Report(side, ChannelReport { enabled: None, fault: word != 0, word }));
                        }
                    }
                    (reg::ACTUAL_SPEED_L, &[l, r]) => {
                        events.push(Event::MeasuredRpm(l_side, f64::from(l as i16) / 10.0));
                        events.push(Event::MeasuredRpm(r_side, f64::from(r as i16) / 10.0));
                    }
                    (reg::BUS_VOLTAGE, &[v]) => events.push(Event::BusVoltageRaw(v)),
                    (reg::MOTOR_TEMPERATURE, &[t]) => events.push(Event::TemperatureRaw(t.into())),
                    _ => {}
                }
            }
            _ => {}
        }
        if inflight == Some(&request) { Heard::Answer } else { Heard::Unsolicited }
    }

    fn supersedable(&self, tx: &Request) -> bool {
        matches!(tx, Request::ReadHolding { .. } | Request::WriteMultiple { address: reg::TARGET_RPM_L, .. })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motor::keya::DualFaults;

    #[test]
    fn rated_speed_is_the_full_scale_and_beyond_is_bounded() {
        let s = CommandScale { rated_rpm: 3000.0, full_scale: 10_000 };
        assert_eq!(s.raw(300.0), 1000);
        assert_eq!(s.raw(-300.0), -1000);
        assert_eq!(s.raw(4000.0), 10_000);
        assert_eq!(s.raw(f64::NAN), 0);
        assert_eq!(s.rpm(-1000), -300.0);
        assert_eq!(s.rpm(i32::MIN), -3000.0);
    }

    #[test]
    fn the_right_channel_is_the_other_one() {
        let m = ChannelMap { left: Channel::B };
        assert_eq!((m.channel(Side::Left), m.channel(Side::Right)), (Channel::B, Channel::A));
        assert_eq!((m.side(Channel::A), m.side(Channel::B)), (Side::Right, Side::Left));
    }

    #[test]
    fn a_keya_ack_answers_only_the_write_in_flight() {
        let p = KeyaProtocol::from_config(&MotorConfig::default());
        let ack = Reply::WriteAck { index: 0x200D }.to_frame(1);
        let mut ev = Vec::new();
        assert_eq!(p.interpret(&ack, Some(&Command::Enable(Channel::B)), &mut ev), Heard::Answer);
        assert_eq!(ev, vec![Event::Enabled(Side::Right)]);
        ev.clear();
        assert_eq!(p.interpret(&ack, Some(&Command::Disable(Channel::B)), &mut ev), Heard::Unsolicited);
        assert_eq!(p.interpret(&ack, None, &mut ev), Heard::Unsolicited);
        assert!(ev.is_empty());
        let other_node = Reply::WriteAck { index: 0x200D }.to_frame(2);
        assert_eq!(p.interpret(&other_node, None, &mut ev), Heard::Foreign);
    }

    #[test]
    fn a_keya_fault_reply_reports_both_sides() {
        let p = KeyaProtocol::from_config(&MotorConfig::default());
        let reply =
            keya::Telemetry::Faults { a: DualFaults(0x0001), b: DualFaults(0x0811) }.to_reply(SpeedEncoding::Be32);
        let mut ev = Vec::new();
        assert_eq!(p.interpret(&reply.to_frame(1), Some(&Command::Query(Query::Faults)), &mut ev), Heard::Answer);
        assert_eq!(
            ev,
            vec![
                Event::Report(Side::Left, ChannelReport { enabled: Some(false), fault: false, word: 0x0001 }),
                Event::Report(Side::Right, ChannelReport { enabled: Some(false), fault: true, word: 0x0811 }),
            ]
        );
    }

    #[test]
    fn regression_a_single_channel_units_fault_query_reads_can_disconnected_as_a_state() {
        // found by the watchdog test: read with the dual bits, 0x4001 looked like a fault and the
        // drive stayed faulted after every watchdog trip
        let config = MotorConfig {
            keya: crate::motor::KeyaConfig { heartbeat_layout: HeartbeatLayout::Single, ..Default::default() },
            ..MotorConfig::default()
        };
        let p = KeyaProtocol::from_config(&config);
        let reply =
            keya::Telemetry::Faults { a: DualFaults(0x4001), b: DualFaults(0x4041) }.to_reply(SpeedEncoding::Be32);
        let mut ev = Vec::new();
        p.interpret(&reply.to_frame(1), None, &mut ev);
        assert_eq!(
            ev[0],
            Event::Report(Side::Left, ChannelReport { enabled: Some(false), fault: false, word: 0x4001 })
        );
        assert_eq!(
            ev[1],
            Event::Report(Side::Right, ChannelReport { enabled: Some(false), fault: true, word: 0x4041 })
        );
    }

    #[test]
    fn zlac_speeds_are_one_write_of_both_registers() {
        let mut p = ZlacProtocol::from_config(&MotorConfig {
            driver: crate::motor::DriverKind::Zlac8015d,
            ..MotorConfig::default()
        });
        let mut out = VecDeque::new();
        p.plan(Step::Speeds { left_rpm: 100.4, right_rpm: -100.0 }, &mut out);
        let want = Request::WriteMultiple {
            slave: 1,
            address: reg::TARGET_RPM_L,
            values: Registers::new(&[100, 0xFF9C]).unwrap(),
        };
        assert_eq!(out, VecDeque::from([want]));
        assert_eq!(p.raw_rpm(1e9), 3000);
    }

    #[test]
    fn a_zlac_response_to_another_request_is_invalid() {
        let p = ZlacProtocol::from_config(&MotorConfig::default());
        let read = Request::ReadHolding { slave: 1, address: reg::FAULT_L, count: 2 };
        let wrong = Response::ReadHolding { slave: 1, values: Registers::new(&[0]).unwrap() };
        let mut ev = Vec::new();
        assert!(matches!(
            p.interpret(&Exchange { request: Some(read), response: wrong }, Some(&read), &mut ev),
            Heard::Invalid(DecodeError::Modbus(ModbusError::NotTheAnswer { function: 3 }))
        ));
        let faults = Response::ReadHolding { slave: 1, values: Registers::new(&[0, 4]).unwrap() };
        assert_eq!(
            p.interpret(&Exchange { request: Some(read), response: faults }, Some(&read), &mut ev),
            Heard::Answer
        );
        assert_eq!(ev[1], Event::Report(Side::Right, ChannelReport { enabled: None, fault: true, word: 4 }));
    }
}
