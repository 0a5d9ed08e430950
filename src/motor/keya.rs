//! The KEYA CAN protocol of the KYDBL4875-2E dual-channel driver (and its single-channel KY170
//! cousin). Pure: [`CanFrame`] in, typed messages out, and back; both directions, so the driver and
//! the twin share it. Sources and open points: `docs/specs/motor.md` §1.2–1.6.
//!
//! Three 29-bit identifiers per node `n` (factory default 1): the CANopen SDO and heartbeat COB-IDs
//! shifted into 29-bit space.
//!
//! | id | direction | content |
//! |---|---|---|
//! | `0x0600_0000 + n` | host → driver | [`Command`] |
//! | `0x0580_0000 + n` | driver → host | [`Reply`] |
//! | `0x0700_0000 + n` | driver → host | [`Heartbeat`] |
//!
//! Every frame carries 8 bytes in a CANopen expedited-SDO layout:
//!
//! ```text
//!  byte   0          1        2        3          4    5    6    7
//!        +----------+--------+--------+----------+----+----+----+----+
//!        | command  | index  | index  | subindex |        value      |
//!        | specifier| low    | high   | / channel|                   |
//!        +----------+--------+--------+----------+----+----+----+----+
//!   0x23 write (host)  0x40 read (host)  0x60 answer (driver)  0x80 abort (CANopen; not documented)
//! ```
//!
//! | object | meaning | value |
//! |---|---|---|
//! | `0x2000:ch` | set speed | int32, ±[`speed_full_scale`] = ± rated speed, in a [`SpeedEncoding`] |
//! | `0x2001:ch` / `0x2002:ch` | set torque / position | int32 |
//! | `0x200C:ch` / `0x200D:ch` | disable / enable the channel | 0 |
//! | `0x2100:1` current, `0x2103:1` speed, `0x2104:2` position, `0x210D:2` bus voltage, `0x210F:1` temperature, `0x2112:1` faults, `0x1101:0x11` version | [`Query`] | reply `60 ii ii ss A_hi A_lo B_hi B_lo` |
//!
//! A write is answered `60 ii 20 00 00 00 00 00` — subindex 0, not the channel — so the driver
//! serialises its requests (one outstanding at a time) and matches answers by index.
//!
//! [`speed_full_scale`]: crate::motor::config::KeyaConfig::speed_full_scale

#![deny(clippy::indexing_slicing)]

use serde::{Deserialize, Serialize};
use std::fmt;

use super::can::{CanFrame, CanId};

pub const COMMAND_BASE: u32 = 0x0600_0000;
pub const REPLY_BASE: u32 = 0x0580_0000;
pub const HEARTBEAT_BASE: u32 = 0x0700_0000;

const WRITE: u8 = 0x23;
const READ: u8 = 0x40;
const ANSWER: u8 = 0x60;
const ABORT: u8 = 0x80;
/// Standard CANopen expedited upload answer of 4 bytes (KEYA uses [`ANSWER`] instead).
const UPLOAD_4: u8 = 0x43;

const SET_SPEED: u16 = 0x2000;
const SET_TORQUE: u16 = 0x2001;
const SET_POSITION: u16 = 0x2002;
const DISABLE: u16 = 0x200C;
const ENABLE: u16 = 0x200D;

/// A frame that is not a KEYA message of the expected node and direction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum KeyaError {
    #[error("11-bit identifier {0:#05x}; KEYA frames use 29-bit identifiers")]
    StandardId(u16),
    #[error("identifier {id:#010x} is not a KEYA identifier of node {node} in this direction")]
    ForeignId { id: u32, node: u8 },
    #[error("remote request on a KEYA identifier")]
    RemoteFrame,
    #[error("KEYA frame of {0} data bytes; expected 8")]
    BadLength(usize),
    #[error("unknown SDO command specifier {0:#04x}")]
    UnknownSpecifier(u8),
    #[error("unknown KEYA object {index:#06x}:{subindex:#04x}")]
    UnknownObject { index: u16, subindex: u8 },
    #[error("channel (subindex) {0}; expected 1 (A) or 2 (B)")]
    BadChannel(u8),
}

/// A channel of the dual driver: A is subindex 1, B subindex 2.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Channel {
    A,
    B,
}

impl Channel {
    pub fn subindex(self) -> u8 {
        match self {
            Channel::A => 1,
            Channel::B => 2,
        }
    }

    pub fn from_subindex(sub: u8) -> Result<Channel, KeyaError> {
        match sub {
            1 => Ok(Channel::A),
            2 => Ok(Channel::B),
            other => Err(KeyaError::BadChannel(other)),
        }
    }

    pub fn other(self) -> Channel {
        match self {
            Channel::A => Channel::B,
            Channel::B => Channel::A,
        }
    }
}

/// Byte order of the 32-bit value of a speed (torque, position) command (`docs/specs/motor.md` §1.4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SpeedEncoding {
    /// Big-endian int32: +1000 = `00 00 03 E8` (LKBLS481502 dual-channel manual; "new model" KY170).
    Be32,
    /// Low 16-bit word first, each word big-endian: +1000 = `03 E8 00 00` (older KY170).
    WordSwapped,
    /// Little-endian int32, plain CANopen: +1000 = `E8 03 00 00` (unverified).
    Le32,
}

impl SpeedEncoding {
    pub fn encode(self, v: i32) -> [u8; 4] {
        let [b0, b1, b2, b3] = v.to_be_bytes();
        match self {
            SpeedEncoding::Be32 => [b0, b1, b2, b3],
            SpeedEncoding::WordSwapped => [b2, b3, b0, b1],
            SpeedEncoding::Le32 => [b3, b2, b1, b0],
        }
    }

    pub fn decode(self, [d0, d1, d2, d3]: [u8; 4]) -> i32 {
        match self {
            SpeedEncoding::Be32 => i32::from_be_bytes([d0, d1, d2, d3]),
            SpeedEncoding::WordSwapped => i32::from_be_bytes([d2, d3, d0, d1]),
            SpeedEncoding::Le32 => i32::from_le_bytes([d0, d1, d2, d3]),
        }
    }
}

/// What a heartbeat carries: the dual-channel layout or the single-channel KY170 one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HeartbeatLayout {
    /// `A_speed B_speed A_angle B_angle`, each big-endian 16 bit, 1 Hz (LKBLS481502).
    Dual,
    /// `angle speed current faults`, each big-endian 16 bit, every 20 ms (KY170).
    Single,
}

/// Read requests (CANopen upload), each with the object it reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
pub enum Query {
    Current,
    Speed,
    Position,
    BusVoltage,
    Temperature,
    Faults,
    Version,
}

impl Query {
    pub const ALL: [Query; 7] = [
        Query::Current,
        Query::Speed,
        Query::Position,
        Query::BusVoltage,
        Query::Temperature,
        Query::Faults,
        Query::Version,
    ];

    /// (index, subindex) of the object read.
    pub fn object(self) -> (u16, u8) {
        match self {
            Query::Current => (0x2100, 1),
            Query::Speed => (0x2103, 1),
            Query::Position => (0x2104, 2),
            Query::BusVoltage => (0x210D, 2),
            Query::Temperature => (0x210F, 1),
            Query::Faults => (0x2112, 1),
            Query::Version => (0x1101, 0x11),
        }
    }

    /// The query reading object `index` (the subindex is not checked: replies echo it loosely).
    pub fn from_index(index: u16) -> Option<Query> {
        Query::ALL.into_iter().find(|q| q.object().0 == index)
    }
}

/// Host → driver.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Command {
    Enable(Channel),
    Disable(Channel),
    /// Speed in units of the full scale (±10 000 = ± rated speed by default).
    SetSpeed(Channel, i32),
    SetTorque(Channel, i32),
    SetPosition(Channel, i32),
    Query(Query),
}

fn sdo(specifier: u8, index: u16, subindex: u8, value: [u8; 4]) -> [u8; 8] {
    let [lo, hi] = index.to_le_bytes();
    let [v0, v1, v2, v3] = value;
    [specifier, lo, hi, subindex, v0, v1, v2, v3]
}

/// The eight data bytes of a frame on `base + node`, or why not.
fn payload(frame: &CanFrame, base: u32, node: u8) -> Result<[u8; 8], KeyaError> {
    let id = match frame.id() {
        CanId::Standard(id) => return Err(KeyaError::StandardId(id)),
        CanId::Extended(id) => id,
    };
    if id != base + u32::from(node) {
        return Err(KeyaError::ForeignId { id, node });
    }
    if frame.is_remote() {
        return Err(KeyaError::RemoteFrame);
    }
    frame.data8().ok_or(KeyaError::BadLength(frame.data().len()))
}

fn ext(base: u32, node: u8) -> CanId {
    CanId::Extended(base + u32::from(node))
}

impl Command {
    /// The object index this command writes or reads (what its answer carries).
    pub fn index(self) -> u16 {
        match self {
            Command::Enable(_) => ENABLE,
            Command::Disable(_) => DISABLE,
            Command::SetSpeed(..) => SET_SPEED,
            Command::SetTorque(..) => SET_TORQUE,
            Command::SetPosition(..) => SET_POSITION,
            Command::Query(q) => q.object().0,
        }
    }

    pub fn to_frame(self, node: u8, encoding: SpeedEncoding) -> CanFrame {
        let data = match self {
            Command::Enable(ch) => sdo(WRITE, ENABLE, ch.subindex(), [0; 4]),
            Command::Disable(ch) => sdo(WRITE, DISABLE, ch.subindex(), [0; 4]),
            Command::SetSpeed(ch, v) => sdo(WRITE, SET_SPEED, ch.subindex(), encoding.encode(v)),
            Command::SetTorque(ch, v) => sdo(WRITE, SET_TORQUE, ch.subindex(), encoding.encode(v)),
            Command::SetPosition(ch, v) => sdo(WRITE, SET_POSITION, ch.subindex(), encoding.encode(v)),
            Command::Query(q) => {
                let (index, sub) = q.object();
                sdo(READ, index, sub, [0; 4])
            }
        };
        CanFrame::with8(ext(COMMAND_BASE, node), data)
    }

    /// Decodes a host command addressed to `node` (what the twin receives).
    pub fn from_frame(frame: &CanFrame, node: u8, encoding: SpeedEncoding) -> Result<Command, KeyaError> {
        let [spec, lo, hi, sub, v0, v1, v2, v3] = payload(frame, COMMAND_BASE, node)?;
        let index = u16::from_le_bytes([lo, hi]);
        let value = encoding.decode([v0, v1, v2, v3]);
        match (spec, index) {
            (WRITE, ENABLE) => Ok(Command::Enable(Channel::from_subindex(sub)?)),
            (WRITE, DISABLE) => Ok(Command::Disable(Channel::from_subindex(sub)?)),
            (WRITE, SET_SPEED) => Ok(Command::SetSpeed(Channel::from_subindex(sub)?, value)),
            (WRITE, SET_TORQUE) => Ok(Command::SetTorque(Channel::from_subindex(sub)?, value)),
            (WRITE, SET_POSITION) => Ok(Command::SetPosition(Channel::from_subindex(sub)?, value)),
            (WRITE, _) => Err(KeyaError::UnknownObject { index, subindex: sub }),
            (READ, _) => {
                Query::from_index(index).map(Command::Query).ok_or(KeyaError::UnknownObject { index, subindex: sub })
            }
            (other, _) => Err(KeyaError::UnknownSpecifier(other)),
        }
    }
}

impl fmt::Display for Command {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Command::Enable(ch) => write!(f, "enable {ch:?}"),
            Command::Disable(ch) => write!(f, "disable {ch:?}"),
            Command::SetSpeed(ch, v) => write!(f, "speed {ch:?} = {v}"),
            Command::SetTorque(ch, v) => write!(f, "torque {ch:?} = {v}"),
            Command::SetPosition(ch, v) => write!(f, "position {ch:?} = {v}"),
            Command::Query(q) => write!(f, "query {q:?}"),
        }
    }
}

/// Driver → host on `0x0580_0000 + node`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Reply {
    /// `60 ii 20 00 …`: the write to object `0x20ii` was done.
    WriteAck { index: u16 },
    /// `60 ii ii ss d0 d1 d2 d3`: the value of a read object (KEYA's form; also read from the standard
    /// CANopen `43`/`47`/`4B`/`4F` answers, and written as `43` for a `0x20xx` object, where `60` would
    /// mean a write acknowledgement).
    Value { index: u16, subindex: u8, data: [u8; 4] },
    /// `80 ii ii ss c0 c1 c2 c3`: CANopen SDO abort with its little-endian abort code.
    Abort { index: u16, subindex: u8, code: u32 },
}

impl Reply {
    pub fn index(self) -> u16 {
        match self {
            Reply::WriteAck { index } | Reply::Value { index, .. } | Reply::Abort { index, .. } => index,
        }
    }

    pub fn to_frame(self, node: u8) -> CanFrame {
        let data = match self {
            Reply::WriteAck { index } => sdo(ANSWER, index, 0, [0; 4]),
            // KEYA's 0x60 would read as a write acknowledgement for a 0x20xx object: such a value is
            // written as the standard CANopen 4-byte upload answer
            Reply::Value { index, subindex, data } if index >> 8 == 0x20 => sdo(UPLOAD_4, index, subindex, data),
            Reply::Value { index, subindex, data } => sdo(ANSWER, index, subindex, data),
            Reply::Abort { index, subindex, code } => sdo(ABORT, index, subindex, code.to_le_bytes()),
        };
        CanFrame::with8(ext(REPLY_BASE, node), data)
    }

    pub fn from_frame(frame: &CanFrame, node: u8) -> Result<Reply, KeyaError> {
        let [spec, lo, hi, sub, d0, d1, d2, d3] = payload(frame, REPLY_BASE, node)?;
        let index = u16::from_le_bytes([lo, hi]);
        match spec {
            ANSWER if hi == 0x20 => Ok(Reply::WriteAck { index }),
            // KEYA answers reads with 0x60; standard CANopen expedited-upload answers are accepted too
            ANSWER | UPLOAD_4 | 0x47 | 0x4B | 0x4F => Ok(Reply::Value { index, subindex: sub, data: [d0, d1, d2, d3] }),
            ABORT => Ok(Reply::Abort { index, subindex: sub, code: u32::from_le_bytes([d0, d1, d2, d3]) }),
            other => Err(KeyaError::UnknownSpecifier(other)),
        }
    }

    /// The decoded value of a query reply.
    pub fn telemetry(self, encoding: SpeedEncoding) -> Option<Telemetry> {
        let Reply::Value { index, data, .. } = self else { return None };
        let [d0, d1, d2, d3] = data;
        let a = u16::from_be_bytes([d0, d1]);
        let b = u16::from_be_bytes([d2, d3]);
        Some(match Query::from_index(index)? {
            Query::Current => Telemetry::Currents { a, b },
            Query::Speed => Telemetry::Speeds { a_rpm: a as i16, b_rpm: b as i16 },
            Query::Position => Telemetry::Position { counts: encoding.decode(data) },
            Query::BusVoltage => Telemetry::BusVoltage { raw: a },
            Query::Temperature => Telemetry::Temperatures { raw: data },
            Query::Faults => Telemetry::Faults { a: DualFaults(a), b: DualFaults(b) },
            Query::Version => Telemetry::Version(u32::from_be_bytes(data)),
        })
    }
}

/// The value of a query reply. Only the layout of faults and (by analogy) speeds and currents is
/// documented; voltage and temperature stay raw until measured on the bench (`docs/specs/motor.md` §1.5).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
pub enum Telemetry {
    /// Motor currents of A and B ("A" per the manual; scale unverified).
    Currents {
        a: u16,
        b: u16,
    },
    /// Speeds of A and B, rpm.
    Speeds {
        a_rpm: i16,
        b_rpm: i16,
    },
    Position {
        counts: i32,
    },
    /// Bytes 4–5 of the reply (V per the manual summary; Roboteq's object is in 0.1 V).
    BusVoltage {
        raw: u16,
    },
    /// Driver / A / B temperatures, layout undocumented.
    Temperatures {
        raw: [u8; 4],
    },
    Faults {
        a: DualFaults,
        b: DualFaults,
    },
    Version(u32),
}

impl Telemetry {
    pub fn query(self) -> Query {
        match self {
            Telemetry::Currents { .. } => Query::Current,
            Telemetry::Speeds { .. } => Query::Speed,
            Telemetry::Position { .. } => Query::Position,
            Telemetry::BusVoltage { .. } => Query::BusVoltage,
            Telemetry::Temperatures { .. } => Query::Temperature,
            Telemetry::Faults { .. } => Query::Faults,
            Telemetry::Version(_) => Query::Version,
        }
    }

    /// The reply that carries this value (what the twin sends).
    pub fn to_reply(self, encoding: SpeedEncoding) -> Reply {
        let pair = |a: u16, b: u16| {
            let [a0, a1] = a.to_be_bytes();
            let [b0, b1] = b.to_be_bytes();
            [a0, a1, b0, b1]
        };
        let data = match self {
            Telemetry::Currents { a, b } => pair(a, b),
            Telemetry::Speeds { a_rpm, b_rpm } => pair(a_rpm as u16, b_rpm as u16),
            Telemetry::Position { counts } => encoding.encode(counts),
            Telemetry::BusVoltage { raw } => pair(raw, 0),
            Telemetry::Temperatures { raw } => raw,
            Telemetry::Faults { a, b } => pair(a.0, b.0),
            Telemetry::Version(v) => v.to_be_bytes(),
        };
        let (index, subindex) = self.query().object();
        Reply::Value { index, subindex, data }
    }
}

/// Driver → host on `0x0700_0000 + node`, unasked.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
pub enum Heartbeat {
    /// Speeds (rpm) and electrical angles of both channels.
    Dual { a_speed_rpm: i16, b_speed_rpm: i16, a_angle: u16, b_angle: u16 },
    /// Cumulative angle, speed, current and the fault word of a single-channel motor.
    Single { angle: u16, speed: i16, current: i16, faults: SingleFaults },
}

impl Heartbeat {
    pub fn to_frame(self, node: u8) -> CanFrame {
        let words = match self {
            Heartbeat::Dual { a_speed_rpm, b_speed_rpm, a_angle, b_angle } => {
                [a_speed_rpm as u16, b_speed_rpm as u16, a_angle, b_angle]
            }
            Heartbeat::Single { angle, speed, current, faults } => [angle, speed as u16, current as u16, faults.0],
        };
        let [[a0, a1], [b0, b1], [c0, c1], [d0, d1]] = words.map(u16::to_be_bytes);
        CanFrame::with8(ext(HEARTBEAT_BASE, node), [a0, a1, b0, b1, c0, c1, d0, d1])
    }

    pub fn from_frame(frame: &CanFrame, node: u8, layout: HeartbeatLayout) -> Result<Heartbeat, KeyaError> {
        let [a0, a1, b0, b1, c0, c1, d0, d1] = payload(frame, HEARTBEAT_BASE, node)?;
        let [w0, w1, w2, w3] = [[a0, a1], [b0, b1], [c0, c1], [d0, d1]].map(u16::from_be_bytes);
        Ok(match layout {
            HeartbeatLayout::Dual => {
                Heartbeat::Dual { a_speed_rpm: w0 as i16, b_speed_rpm: w1 as i16, a_angle: w2, b_angle: w3 }
            }
            HeartbeatLayout::Single => {
                Heartbeat::Single { angle: w0, speed: w1 as i16, current: w2 as i16, faults: SingleFaults(w3) }
            }
        })
    }
}

/// Any driver → host message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FromDriver {
    Reply(Reply),
    Heartbeat(Heartbeat),
}

impl FromDriver {
    pub fn from_frame(frame: &CanFrame, node: u8, layout: HeartbeatLayout) -> Result<FromDriver, KeyaError> {
        match frame.id() {
            CanId::Extended(id) if id == HEARTBEAT_BASE + u32::from(node) => {
                Heartbeat::from_frame(frame, node, layout).map(FromDriver::Heartbeat)
            }
            _ => Reply::from_frame(frame, node).map(FromDriver::Reply),
        }
    }
}

/// Any KEYA message of `node`, either direction: for logs and `orchard-nav inspect`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Message {
    Command(Command),
    Reply(Reply),
    Heartbeat(Heartbeat),
}

impl Message {
    pub fn from_frame(
        frame: &CanFrame,
        node: u8,
        encoding: SpeedEncoding,
        layout: HeartbeatLayout,
    ) -> Result<Message, KeyaError> {
        match frame.id() {
            CanId::Extended(id) if id == COMMAND_BASE + u32::from(node) => {
                Command::from_frame(frame, node, encoding).map(Message::Command)
            }
            _ => FromDriver::from_frame(frame, node, layout).map(|m| match m {
                FromDriver::Reply(r) => Message::Reply(r),
                FromDriver::Heartbeat(h) => Message::Heartbeat(h),
            }),
        }
    }
}

impl fmt::Display for Reply {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Reply::WriteAck { index } => write!(f, "ack of write to {index:#06x}"),
            Reply::Value { index, subindex, data } => {
                match self.telemetry(SpeedEncoding::Be32) {
                    Some(Telemetry::Faults { a, b }) => write!(f, "faults A: {a}; B: {b}"),
                    Some(Telemetry::Speeds { a_rpm, b_rpm }) => write!(f, "speed A {a_rpm} rpm, B {b_rpm} rpm"),
                    Some(Telemetry::Currents { a, b }) => write!(f, "current A {a}, B {b}"),
                    Some(Telemetry::BusVoltage { raw }) => write!(f, "bus voltage {raw}"),
                    Some(Telemetry::Version(v)) => write!(f, "software version {v}"),
                    // temperature layout and position byte order are not documented: show the bytes
                    _ => write!(f, "value of {index:#06x}:{subindex:#04x} = {data:02X?}"),
                }
            }
            Reply::Abort { index, subindex, code } => {
                write!(f, "abort of {index:#06x}:{subindex:#04x}, code {code:#010x}")
            }
        }
    }
}

impl fmt::Display for Heartbeat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Heartbeat::Dual { a_speed_rpm, b_speed_rpm, a_angle, b_angle } => {
                write!(f, "heartbeat: A {a_speed_rpm} rpm (angle {a_angle}), B {b_speed_rpm} rpm (angle {b_angle})")
            }
            Heartbeat::Single { angle, speed, current, faults } => {
                write!(f, "heartbeat: angle {angle}, speed {speed}, current {current}, faults: {faults}")
            }
        }
    }
}

impl fmt::Display for Message {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Message::Command(c) => c.fmt(f),
            Message::Reply(r) => r.fmt(f),
            Message::Heartbeat(h) => h.fmt(f),
        }
    }
}

/// Writes the names of the set bits of `word`, a hex value for a bit without a name.
fn write_bits(f: &mut fmt::Formatter<'_>, word: u16, names: &[(u16, &str)]) -> fmt::Result {
    if word == 0 {
        return write!(f, "none");
    }
    let mut first = true;
    for bit in (0..16).map(|i| 1u16 << i).filter(|b| word & b != 0) {
        if !first {
            write!(f, ", ")?;
        }
        first = false;
        match names.iter().find(|(b, _)| *b == bit) {
            Some((_, name)) => write!(f, "{name}")?,
            None => write!(f, "{bit:#06x}")?,
        }
    }
    Ok(())
}

/// The fault word of a channel of the dual driver (reply to [`Query::Faults`]). The manual numbers
/// bits from 1 at the right: bit 1 disabled, bit 5 under-voltage, bit 12 rotor-position sensor; the
/// others are undocumented and count as faults.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize)]
pub struct DualFaults(pub u16);

impl DualFaults {
    pub const DISABLED: u16 = 1 << 0;
    pub const UNDER_VOLTAGE: u16 = 1 << 4;
    pub const ROTOR_SENSOR: u16 = 1 << 11;
    const NAMES: [(u16, &'static str); 3] = [
        (Self::DISABLED, "disabled"),
        (Self::UNDER_VOLTAGE, "under-voltage"),
        (Self::ROTOR_SENSOR, "rotor-position sensor"),
    ];

    pub fn disabled(self) -> bool {
        self.0 & Self::DISABLED != 0
    }

    /// The bits that are faults (everything but "disabled").
    pub fn faults(self) -> u16 {
        self.0 & !Self::DISABLED
    }
}

impl fmt::Display for DualFaults {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write_bits(f, self.0, &Self::NAMES)
    }
}

/// The fault word of a KY170 heartbeat: byte 6 high, byte 7 low. "Disabled" and "CAN disconnected"
/// (the 1000 ms watchdog) are states that a re-enable clears; every other bit is a fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize)]
pub struct SingleFaults(pub u16);

impl SingleFaults {
    pub const DISABLED: u16 = 1 << 0;
    pub const OVER_VOLTAGE: u16 = 1 << 1;
    pub const HARDWARE_PROTECTION: u16 = 1 << 2;
    pub const EEPROM: u16 = 1 << 3;
    pub const UNDER_VOLTAGE: u16 = 1 << 4;
    pub const OVER_CURRENT: u16 = 1 << 6;
    pub const MODE_FAILURE: u16 = 1 << 7;
    pub const MISSING_PHASE: u16 = 1 << 8;
    pub const STALL: u16 = 1 << 9;
    pub const HALL: u16 = 1 << 11;
    pub const CURRENT_SENSING: u16 = 1 << 12;
    pub const RS232_DISCONNECTED: u16 = 1 << 13;
    pub const CAN_DISCONNECTED: u16 = 1 << 14;
    pub const STALLED: u16 = 1 << 15;
    const STATES: u16 = Self::DISABLED | Self::CAN_DISCONNECTED;
    const NAMES: [(u16, &'static str); 14] = [
        (Self::DISABLED, "disabled"),
        (Self::OVER_VOLTAGE, "over-voltage"),
        (Self::HARDWARE_PROTECTION, "hardware protection"),
        (Self::EEPROM, "EEPROM"),
        (Self::UNDER_VOLTAGE, "under-voltage"),
        (Self::OVER_CURRENT, "over-current"),
        (Self::MODE_FAILURE, "mode failure"),
        (Self::MISSING_PHASE, "missing phase"),
        (Self::STALL, "motor stall"),
        (Self::HALL, "Hall sensor"),
        (Self::CURRENT_SENSING, "current sensing"),
        (Self::RS232_DISCONNECTED, "RS-232 disconnected"),
        (Self::CAN_DISCONNECTED, "CAN disconnected"),
        (Self::STALLED, "motor stalled"),
    ];

    pub fn disabled(self) -> bool {
        self.0 & Self::DISABLED != 0
    }

    pub fn faults(self) -> u16 {
        self.0 & !Self::STATES
    }
}

impl fmt::Display for SingleFaults {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write_bits(f, self.0, &Self::NAMES)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(id: u32, data: [u8; 8]) -> CanFrame {
        CanFrame::with8(CanId::Extended(id), data)
    }

    #[test]
    fn the_documented_speed_examples_encode_in_each_layout() {
        assert_eq!(SpeedEncoding::Be32.encode(1000), [0x00, 0x00, 0x03, 0xE8]);
        assert_eq!(SpeedEncoding::Be32.encode(-1000), [0xFF, 0xFF, 0xFC, 0x18]);
        assert_eq!(SpeedEncoding::Be32.encode(-10000), [0xFF, 0xFF, 0xD8, 0xF0]);
        assert_eq!(SpeedEncoding::WordSwapped.encode(-1000), [0xFC, 0x18, 0xFF, 0xFF]);
        assert_eq!(SpeedEncoding::WordSwapped.encode(500), [0x01, 0xF4, 0x00, 0x00]);
        assert_eq!(SpeedEncoding::Le32.encode(100), [0x64, 0, 0, 0]);
        for enc in [SpeedEncoding::Be32, SpeedEncoding::WordSwapped, SpeedEncoding::Le32] {
            for v in [i32::MIN, -10000, -1, 0, 1, 9995, i32::MAX] {
                assert_eq!(enc.decode(enc.encode(v)), v, "{enc:?} {v}");
            }
        }
    }

    #[test]
    fn commands_match_the_manual_bytes() {
        let enc = SpeedEncoding::Be32;
        assert_eq!(Command::Enable(Channel::B).to_frame(1, enc), frame(0x0600_0001, [0x23, 0x0D, 0x20, 2, 0, 0, 0, 0]));
        assert_eq!(
            Command::SetSpeed(Channel::A, -1000).to_frame(1, enc),
            frame(0x0600_0001, [0x23, 0x00, 0x20, 1, 0xFF, 0xFF, 0xFC, 0x18])
        );
        assert_eq!(
            Command::Query(Query::Version).to_frame(3, enc),
            frame(0x0600_0003, [0x40, 0x01, 0x11, 0x11, 0, 0, 0, 0])
        );
    }

    #[test]
    fn the_documented_fault_reply_decodes_to_named_bits() {
        let r = Reply::from_frame(&frame(0x0580_0001, [0x60, 0x12, 0x21, 0x01, 0x00, 0x11, 0x08, 0x11]), 1).unwrap();
        let Some(Telemetry::Faults { a, b }) = r.telemetry(SpeedEncoding::Be32) else { panic!("{r:?}") };
        assert_eq!((a.0, b.0), (0x0011, 0x0811));
        assert!(a.disabled() && b.disabled());
        assert_eq!(a.faults(), DualFaults::UNDER_VOLTAGE);
        assert_eq!(b.to_string(), "disabled, under-voltage, rotor-position sensor");
        assert_eq!(DualFaults(0x0041).to_string(), "disabled, 0x0040");
        assert_eq!(DualFaults(0).to_string(), "none");
    }

    #[test]
    fn a_write_ack_is_told_from_a_value_by_its_index() {
        let ack = Reply::from_frame(&frame(0x0580_0001, [0x60, 0x0D, 0x20, 0, 0, 0, 0, 0]), 1).unwrap();
        assert_eq!(ack, Reply::WriteAck { index: 0x200D });
        let abort = Reply::from_frame(&frame(0x0580_0001, [0x80, 0x00, 0x20, 1, 0x11, 0x00, 0x09, 0x06]), 1).unwrap();
        assert_eq!(abort, Reply::Abort { index: 0x2000, subindex: 1, code: 0x0609_0011 });
    }

    #[test]
    fn regression_a_standard_upload_answer_of_a_0x20xx_object_re_encodes_as_a_value() {
        // found by fuzzing: `4F 00 20 00 …` decoded as a value, was re-encoded with 0x60 and read back
        // as the acknowledgement of a write
        let answer = frame(0x0580_0001, [0x4F, 0x00, 0x20, 0x00, 0, 0, 0, 0]);
        let value = Reply::from_frame(&answer, 1).unwrap();
        assert_eq!(value, Reply::Value { index: 0x2000, subindex: 0, data: [0; 4] });
        assert_eq!(Reply::from_frame(&value.to_frame(1), 1), Ok(value));
        assert_eq!(value.to_frame(1).data()[0], 0x43);
    }

    #[test]
    fn a_single_channel_heartbeat_carries_its_fault_word() {
        let hb = Heartbeat::from_frame(
            &frame(0x0700_0001, [0xA7, 0xCE, 0xFF, 0xC4, 0xFF, 0xFF, 0x00, 0x00]),
            1,
            HeartbeatLayout::Single,
        )
        .unwrap();
        assert_eq!(hb, Heartbeat::Single { angle: 0xA7CE, speed: -60, current: -1, faults: SingleFaults(0) });
        let tripped = SingleFaults(0x4001);
        assert!(tripped.disabled());
        assert_eq!(tripped.faults(), 0, "disabled + CAN disconnected is a state");
        assert_eq!(SingleFaults(0x4041).faults(), SingleFaults::OVER_CURRENT);
    }

    #[test]
    fn frames_of_other_nodes_and_shapes_are_typed_errors() {
        let other_node = frame(0x0580_0002, [0x60, 0x0D, 0x20, 0, 0, 0, 0, 0]);
        assert_eq!(Reply::from_frame(&other_node, 1), Err(KeyaError::ForeignId { id: 0x0580_0002, node: 1 }));
        let short = CanFrame::new(CanId::Extended(0x0580_0001), &[0x60, 0x0D]).unwrap();
        assert_eq!(Reply::from_frame(&short, 1), Err(KeyaError::BadLength(2)));
        let std = CanFrame::new(CanId::Standard(0x581), &[0; 8]).unwrap();
        assert_eq!(Reply::from_frame(&std, 1), Err(KeyaError::StandardId(0x581)));
        let rtr = CanFrame::remote(CanId::Extended(0x0580_0001), 8).unwrap();
        assert_eq!(Reply::from_frame(&rtr, 1), Err(KeyaError::RemoteFrame));
        let bad_ch = frame(0x0600_0001, [0x23, 0x0D, 0x20, 3, 0, 0, 0, 0]);
        assert_eq!(Command::from_frame(&bad_ch, 1, SpeedEncoding::Be32), Err(KeyaError::BadChannel(3)));
        let unknown = frame(0x0600_0001, [0x40, 0x99, 0x21, 1, 0, 0, 0, 0]);
        assert_eq!(
            Command::from_frame(&unknown, 1, SpeedEncoding::Be32),
            Err(KeyaError::UnknownObject { index: 0x2199, subindex: 1 })
        );
        let spec = frame(0x0580_0001, [0x00; 8]);
        assert_eq!(Reply::from_frame(&spec, 1), Err(KeyaError::UnknownSpecifier(0)));
    }

    #[test]
    fn messages_read_as_text_for_logs_and_inspect() {
        let fault =
            Reply::from_frame(&frame(0x0580_0001, [0x60, 0x12, 0x21, 0x01, 0x00, 0x11, 0x08, 0x11]), 1).unwrap();
        assert_eq!(
            Message::Reply(fault).to_string(),
            "faults A: disabled, under-voltage; B: disabled, under-voltage, rotor-position sensor"
        );
        assert_eq!(Message::Command(Command::SetSpeed(Channel::B, -1000)).to_string(), "speed B = -1000");
        assert_eq!(Reply::WriteAck { index: 0x200D }.to_string(), "ack of write to 0x200d");
        let temp = Telemetry::Temperatures { raw: [30, 31, 32, 0] }.to_reply(SpeedEncoding::Be32);
        assert_eq!(temp.to_string(), "value of 0x210f:0x01 = [1E, 1F, 20, 00]");
        let hb = Heartbeat::Single { angle: 1, speed: -60, current: 2, faults: SingleFaults(0x4001) };
        assert_eq!(hb.to_string(), "heartbeat: angle 1, speed -60, current 2, faults: disabled, CAN disconnected");
    }

    #[test]
    fn messages_are_classified_by_identifier() {
        let enc = SpeedEncoding::Be32;
        let layout = HeartbeatLayout::Dual;
        let m = |f: CanFrame| Message::from_frame(&f, 1, enc, layout).unwrap();
        assert_eq!(m(Command::Disable(Channel::A).to_frame(1, enc)), Message::Command(Command::Disable(Channel::A)));
        assert_eq!(m(Reply::WriteAck { index: 0x200C }.to_frame(1)), Message::Reply(Reply::WriteAck { index: 0x200C }));
        let hb = Heartbeat::Dual { a_speed_rpm: -5, b_speed_rpm: 7, a_angle: 1, b_angle: 2 };
        assert_eq!(m(hb.to_frame(1)), Message::Heartbeat(hb));
    }
}
