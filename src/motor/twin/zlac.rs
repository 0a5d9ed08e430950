//! The ZLAC8015D's twin ([`ZlacTwin`]); see [`super`].

use std::time::Duration;

use super::{TwinCounters, TwinReport, ch_index};
use crate::motor::keya::Channel;
use crate::motor::protocol::{ChannelMap, ZlacProtocol};
use crate::motor::zlac8015d::{self as zlac, Direction, Registers, Request, Response, RtuFramer, control, reg};
use crate::motor::{MotorConfig, Side, SpeedScale};
use crate::msg::TrackSpeeds;
use crate::time::Stamp;

/// A ZLAC8015D: a Modbus slave with the registers of `docs/specs/motor.md` §1.7; see [`super`].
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

    /// The communication-offline watchdog at `now` (see [`super::KeyaTwin::watchdog`]).
    pub fn watchdog(&mut self, now: Stamp) {
        self.tick(now);
    }

    /// Counts answers the host never read.
    pub fn note_dropped(&mut self, bytes: usize) {
        self.counters.output_dropped_bytes += bytes as u64;
    }

    /// Time passing: latch present faults, and the communication-offline stop.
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

#[cfg(test)]
mod tests {
    use super::*;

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
}
