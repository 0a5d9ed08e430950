//! Modbus RTU as the ZLTECH ZLAC8015D dual-channel driver speaks it over RS-485, 115200 8N1 (the
//! other common driver of agricultural robots, `docs/specs/motor.md` §1.7). Pure: bytes in, typed frames out,
//! and back, for both the master (driver adapter) and the slave (twin).
//!
//! Three function codes, 16-bit big-endian registers, and the CRC-16/MODBUS (reflected polynomial
//! 0xA001, initial 0xFFFF) appended low byte first:
//!
//! ```text
//!  request  03 read holding      slave 03 addr_hi addr_lo count_hi count_lo crc_lo crc_hi            8 bytes
//!  response 03                   slave 03 n v0_hi v0_lo … crc_lo crc_hi                             5 + n, n = 2·count
//!  request  06 write single      slave 06 addr_hi addr_lo value_hi value_lo crc_lo crc_hi            8 bytes
//!  response 06                   (echo of the request)                                               8 bytes
//!  request  10 write multiple    slave 10 addr_hi addr_lo count_hi count_lo n v0_hi v0_lo … crc      9 + n
//!  response 10                   slave 10 addr_hi addr_lo count_hi count_lo crc_lo crc_hi            8 bytes
//!  exception                     slave (function | 0x80) code crc_lo crc_hi                         5 bytes
//! ```
//!
//! RTU marks frame ends by 3.5 characters of silence, which a user-space reader cannot see. For these
//! function codes a frame's length follows from its first bytes, so [`RtuFramer`] cuts frames by
//! length and checks each CRC. A bad CRC or an unknown function code drops one byte and tries again,
//! which resynchronises a corrupted stream within one frame.

#![deny(clippy::indexing_slicing)]

use std::fmt;

/// The longest RTU frame.
pub const MAX_FRAME: usize = 256;
/// The most registers one read may ask for.
pub const MAX_READ: u16 = 125;
/// The most registers one write-multiple may carry.
pub const MAX_WRITE: u16 = 123;
/// The most registers a decoded frame holds. Frames of up to [`MAX_READ`] registers are framed (so a
/// long frame does not break synchronisation) but decode to [`ModbusError::TooManyRegisters`]: the
/// ZLAC8015D conversation never needs more than four.
pub const MAX_REGISTERS: usize = 16;

pub const READ_HOLDING: u8 = 0x03;
pub const WRITE_SINGLE: u8 = 0x06;
pub const WRITE_MULTIPLE: u8 = 0x10;

/// ZLAC8015D holding registers (`docs/specs/motor.md` §1.7; L = left motor, R = right).
pub mod reg {
    /// Communication-offline time, ms (documented for the ZLAC8015 over CANopen; unverified here).
    pub const OFFLINE_TIME: u16 = 0x2000;
    pub const MODE: u16 = 0x200D;
    pub const CONTROL: u16 = 0x200E;
    pub const ACCEL_L: u16 = 0x2080;
    pub const DECEL_L: u16 = 0x2082;
    /// Target velocity L, R: int16 rpm.
    pub const TARGET_RPM_L: u16 = 0x2088;
    pub const BUS_VOLTAGE: u16 = 0x20A1;
    pub const MOTOR_TEMPERATURE: u16 = 0x20A4;
    /// Fault code L, R.
    pub const FAULT_L: u16 = 0x20A5;
    /// Actual speed L, R: int16 in 0.1 rpm.
    pub const ACTUAL_SPEED_L: u16 = 0x20AB;
    pub const DRIVER_TEMPERATURE: u16 = 0x20B0;
}

/// Values of [`reg::CONTROL`].
pub mod control {
    pub const EMERGENCY_STOP: u16 = 0x05;
    pub const CLEAR_ALARM: u16 = 0x06;
    pub const STOP: u16 = 0x07;
    pub const ENABLE: u16 = 0x08;
}

/// [`reg::MODE`] value of velocity mode.
pub const MODE_VELOCITY: u16 = 3;

/// A Modbus frame that does not decode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ModbusError {
    #[error("Modbus CRC {found:#06x}, computed {computed:#06x}")]
    BadCrc { found: u16, computed: u16 },
    #[error("Modbus frame of {len} bytes; expected {expected}")]
    BadLength { len: usize, expected: usize },
    #[error("unsupported Modbus function code {0:#04x}")]
    UnknownFunction(u8),
    #[error("Modbus register count {0} out of range")]
    BadCount(u16),
    #[error("Modbus byte count {byte_count} does not fit {count} registers")]
    BadByteCount { byte_count: u8, count: u16 },
    #[error("Modbus frame of {0} registers; this codec holds at most {MAX_REGISTERS}")]
    TooManyRegisters(usize),
    #[error("Modbus response does not answer the function {function:#04x} request in flight")]
    NotTheAnswer { function: u8 },
}

/// CRC-16/MODBUS.
pub fn crc16(bytes: &[u8]) -> u16 {
    let mut crc = 0xFFFFu16;
    for &b in bytes {
        crc ^= u16::from(b);
        for _ in 0..8 {
            crc = if crc & 1 != 0 { (crc >> 1) ^ 0xA001 } else { crc >> 1 };
        }
    }
    crc
}

/// Up to [`MAX_REGISTERS`] register values, without allocating.
#[derive(Clone, Copy)]
pub struct Registers {
    len: u8,
    values: [u16; MAX_REGISTERS],
}

impl Registers {
    pub fn new(values: &[u16]) -> Result<Registers, ModbusError> {
        let mut r = Registers { len: 0, values: [0; MAX_REGISTERS] };
        r.values.get_mut(..values.len()).ok_or(ModbusError::TooManyRegisters(values.len()))?.copy_from_slice(values);
        r.len = values.len() as u8;
        Ok(r)
    }

    pub fn as_slice(&self) -> &[u16] {
        self.values.get(..usize::from(self.len)).unwrap_or(&[])
    }

    pub fn len(&self) -> u16 {
        self.len.into()
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Reads big-endian registers from `bytes` (an even number of them).
    fn from_be(bytes: &[u8]) -> Result<Registers, ModbusError> {
        if bytes.len() > 2 * MAX_REGISTERS {
            return Err(ModbusError::TooManyRegisters(bytes.len() / 2));
        }
        let mut r = Registers { len: 0, values: [0; MAX_REGISTERS] };
        for (slot, pair) in r.values.iter_mut().zip(bytes.chunks_exact(2)) {
            if let [hi, lo] = *pair {
                *slot = u16::from_be_bytes([hi, lo]);
                r.len += 1;
            }
        }
        if usize::from(r.len) * 2 != bytes.len() {
            return Err(ModbusError::BadCount((bytes.len() / 2) as u16));
        }
        Ok(r)
    }
}

impl PartialEq for Registers {
    fn eq(&self, other: &Registers) -> bool {
        self.as_slice() == other.as_slice()
    }
}

impl Eq for Registers {}

impl fmt::Debug for Registers {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "[")?;
        for (i, v) in self.as_slice().iter().enumerate() {
            write!(f, "{}{v:#06x}", if i == 0 { "" } else { ", " })?;
        }
        write!(f, "]")
    }
}

/// Master → slave.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Request {
    ReadHolding { slave: u8, address: u16, count: u16 },
    WriteSingle { slave: u8, address: u16, value: u16 },
    WriteMultiple { slave: u8, address: u16, values: Registers },
}

/// Slave → master.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Response {
    ReadHolding { slave: u8, values: Registers },
    WriteSingle { slave: u8, address: u16, value: u16 },
    WriteMultiple { slave: u8, address: u16, count: u16 },
    Exception { slave: u8, function: u8, code: u8 },
}

fn push_u16(out: &mut Vec<u8>, v: u16) {
    out.extend_from_slice(&v.to_be_bytes());
}

/// Appends the CRC of `out[start..]`.
fn seal(out: &mut Vec<u8>, start: usize) {
    let crc = crc16(out.get(start..).unwrap_or(&[]));
    out.extend_from_slice(&crc.to_le_bytes());
}

/// The body of a frame (without CRC) after checking its length and CRC.
fn open(frame: &[u8], expected: usize) -> Result<&[u8], ModbusError> {
    if frame.len() != expected {
        return Err(ModbusError::BadLength { len: frame.len(), expected });
    }
    let (body, crc) = frame
        .split_at_checked(expected.saturating_sub(2))
        .ok_or(ModbusError::BadLength { len: frame.len(), expected })?;
    let found = match *crc {
        [lo, hi] => u16::from_le_bytes([lo, hi]),
        _ => return Err(ModbusError::BadLength { len: frame.len(), expected }),
    };
    let computed = crc16(body);
    if found != computed {
        return Err(ModbusError::BadCrc { found, computed });
    }
    Ok(body)
}

fn be(hi: u8, lo: u8) -> u16 {
    u16::from_be_bytes([hi, lo])
}

impl Request {
    pub fn slave(&self) -> u8 {
        match *self {
            Request::ReadHolding { slave, .. }
            | Request::WriteSingle { slave, .. }
            | Request::WriteMultiple { slave, .. } => slave,
        }
    }

    pub fn function(&self) -> u8 {
        match self {
            Request::ReadHolding { .. } => READ_HOLDING,
            Request::WriteSingle { .. } => WRITE_SINGLE,
            Request::WriteMultiple { .. } => WRITE_MULTIPLE,
        }
    }

    /// Appends the frame with its CRC.
    pub fn encode(&self, out: &mut Vec<u8>) {
        let start = out.len();
        out.extend_from_slice(&[self.slave(), self.function()]);
        match *self {
            Request::ReadHolding { address, count, .. } => {
                push_u16(out, address);
                push_u16(out, count);
            }
            Request::WriteSingle { address, value, .. } => {
                push_u16(out, address);
                push_u16(out, value);
            }
            Request::WriteMultiple { address, values, .. } => {
                push_u16(out, address);
                push_u16(out, values.len());
                out.push((2 * values.len()) as u8);
                for &v in values.as_slice() {
                    push_u16(out, v);
                }
            }
        }
        seal(out, start);
    }

    /// Decodes one whole frame (CRC included).
    pub fn decode(frame: &[u8]) -> Result<Request, ModbusError> {
        let len =
            frame_len(frame, Direction::Request)?.ok_or(ModbusError::BadLength { len: frame.len(), expected: 8 })?;
        let body = open(frame, len)?;
        match *body {
            [slave, READ_HOLDING, a0, a1, c0, c1] => {
                let count = be(c0, c1);
                if count == 0 || count > MAX_READ {
                    return Err(ModbusError::BadCount(count));
                }
                Ok(Request::ReadHolding { slave, address: be(a0, a1), count })
            }
            [slave, WRITE_SINGLE, a0, a1, v0, v1] => {
                Ok(Request::WriteSingle { slave, address: be(a0, a1), value: be(v0, v1) })
            }
            [slave, WRITE_MULTIPLE, a0, a1, _, _, _, ref data @ ..] => {
                Ok(Request::WriteMultiple { slave, address: be(a0, a1), values: Registers::from_be(data)? })
            }
            _ => Err(ModbusError::BadLength { len: frame.len(), expected: len }),
        }
    }

    /// The length of a normal (not exception) response.
    pub fn response_len(&self) -> usize {
        match self {
            Request::ReadHolding { count, .. } => 5 + 2 * usize::from(*count),
            Request::WriteSingle { .. } | Request::WriteMultiple { .. } => 8,
        }
    }
}

impl Response {
    pub fn slave(&self) -> u8 {
        match *self {
            Response::ReadHolding { slave, .. }
            | Response::WriteSingle { slave, .. }
            | Response::WriteMultiple { slave, .. }
            | Response::Exception { slave, .. } => slave,
        }
    }

    /// The normal response to `request` (what a slave that did it sends).
    pub fn to(request: &Request, values: Registers) -> Response {
        match *request {
            Request::ReadHolding { slave, .. } => Response::ReadHolding { slave, values },
            Request::WriteSingle { slave, address, value } => Response::WriteSingle { slave, address, value },
            Request::WriteMultiple { slave, address, values } => {
                Response::WriteMultiple { slave, address, count: values.len() }
            }
        }
    }

    pub fn encode(&self, out: &mut Vec<u8>) {
        let start = out.len();
        match *self {
            Response::ReadHolding { slave, values } => {
                out.extend_from_slice(&[slave, READ_HOLDING, (2 * values.len()) as u8]);
                for &v in values.as_slice() {
                    push_u16(out, v);
                }
            }
            Response::WriteSingle { slave, address, value } => {
                out.extend_from_slice(&[slave, WRITE_SINGLE]);
                push_u16(out, address);
                push_u16(out, value);
            }
            Response::WriteMultiple { slave, address, count } => {
                out.extend_from_slice(&[slave, WRITE_MULTIPLE]);
                push_u16(out, address);
                push_u16(out, count);
            }
            Response::Exception { slave, function, code } => out.extend_from_slice(&[slave, function | 0x80, code]),
        }
        seal(out, start);
    }

    pub fn decode(frame: &[u8]) -> Result<Response, ModbusError> {
        let len =
            frame_len(frame, Direction::Response)?.ok_or(ModbusError::BadLength { len: frame.len(), expected: 5 })?;
        let body = open(frame, len)?;
        match *body {
            [slave, function, code] if function & 0x80 != 0 => {
                Ok(Response::Exception { slave, function: function & 0x7F, code })
            }
            [slave, READ_HOLDING, _, ref data @ ..] => {
                Ok(Response::ReadHolding { slave, values: Registers::from_be(data)? })
            }
            [slave, WRITE_SINGLE, a0, a1, v0, v1] => {
                Ok(Response::WriteSingle { slave, address: be(a0, a1), value: be(v0, v1) })
            }
            [slave, WRITE_MULTIPLE, a0, a1, c0, c1] => {
                Ok(Response::WriteMultiple { slave, address: be(a0, a1), count: be(c0, c1) })
            }
            _ => Err(ModbusError::BadLength { len: frame.len(), expected: len }),
        }
    }

    /// Whether this is the answer (normal or exception) to `request`.
    pub fn answers(&self, request: &Request) -> bool {
        match (*self, *request) {
            (Response::Exception { slave, function, .. }, r) => slave == r.slave() && function == r.function(),
            (Response::ReadHolding { slave, values }, Request::ReadHolding { slave: s, count, .. }) => {
                slave == s && values.len() == count
            }
            (
                Response::WriteSingle { slave, address, value },
                Request::WriteSingle { slave: s, address: a, value: v },
            ) => (slave, address, value) == (s, a, v),
            (
                Response::WriteMultiple { slave, address, count },
                Request::WriteMultiple { slave: s, address: a, values },
            ) => (slave, address, count) == (s, a, values.len()),
            _ => false,
        }
    }
}

/// Which side sent the bytes: the framing of function 0x03 and 0x10 differs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    Request,
    Response,
}

/// The length of the frame at the start of `buf`, `Ok(None)` if more bytes are needed to tell.
pub fn frame_len(buf: &[u8], direction: Direction) -> Result<Option<usize>, ModbusError> {
    let Some(&function) = buf.get(1) else { return Ok(None) };
    let len = match (direction, function) {
        (Direction::Request, READ_HOLDING | WRITE_SINGLE) => 8,
        (Direction::Request, WRITE_MULTIPLE) => {
            let (Some(&c0), Some(&c1), Some(&n)) = (buf.get(4), buf.get(5), buf.get(6)) else { return Ok(None) };
            let count = be(c0, c1);
            if count == 0 || count > MAX_WRITE {
                return Err(ModbusError::BadCount(count));
            }
            if usize::from(n) != 2 * usize::from(count) {
                return Err(ModbusError::BadByteCount { byte_count: n, count });
            }
            9 + usize::from(n)
        }
        (Direction::Response, f) if f & 0x80 != 0 => 5,
        (Direction::Response, READ_HOLDING) => {
            let Some(&n) = buf.get(2) else { return Ok(None) };
            if n == 0 || n % 2 != 0 || u16::from(n) > 2 * MAX_READ {
                return Err(ModbusError::BadByteCount { byte_count: n, count: u16::from(n) / 2 });
            }
            5 + usize::from(n)
        }
        (Direction::Response, WRITE_SINGLE | WRITE_MULTIPLE) => 8,
        (_, other) => return Err(ModbusError::UnknownFunction(other)),
    };
    Ok(Some(len))
}

/// Cuts a byte stream into CRC-checked frames; see the module docs.
///
/// The buffer holds two frames' worth: dropping a byte to resynchronise only moves a start offset,
/// and the held bytes (less than one frame) are moved to the front at most once per frame's worth of
/// input, so a noisy line costs constant time per byte.
#[derive(Debug, Clone)]
pub struct RtuFramer {
    buf: [u8; 2 * MAX_FRAME],
    start: usize,
    end: usize,
    direction: Direction,
}

impl RtuFramer {
    pub fn new(direction: Direction) -> RtuFramer {
        RtuFramer { buf: [0; 2 * MAX_FRAME], start: 0, end: 0, direction }
    }

    /// Forgets buffered bytes (the master does before each request, dropping a late answer).
    pub fn reset(&mut self) {
        self.start = 0;
        self.end = 0;
    }

    /// Bytes held back, waiting for the rest of a frame (always fewer than [`MAX_FRAME`]).
    pub fn pending(&self) -> usize {
        self.end - self.start
    }

    /// Feeds bytes; `sink` receives each whole frame (CRC checked) or error, in order.
    pub fn push(&mut self, mut bytes: &[u8], mut sink: impl FnMut(Result<&[u8], ModbusError>)) {
        while !bytes.is_empty() {
            if self.end == self.buf.len() {
                self.buf.copy_within(self.start..self.end, 0);
                self.end -= self.start;
                self.start = 0;
            }
            let room = self.buf.len() - self.end;
            let (now, later) = bytes.split_at(room.min(bytes.len()));
            if let Some(dst) = self.buf.get_mut(self.end..self.end + now.len()) {
                dst.copy_from_slice(now);
            }
            self.end += now.len();
            bytes = later;
            self.drain(&mut sink);
        }
    }

    fn drain(&mut self, sink: &mut impl FnMut(Result<&[u8], ModbusError>)) {
        loop {
            let held = self.buf.get(self.start..self.end).unwrap_or(&[]);
            let consumed = match frame_len(held, self.direction) {
                Ok(None) => break,
                Ok(Some(n)) if n > held.len() => break,
                Ok(Some(n)) => {
                    let frame = held.get(..n).unwrap_or(&[]);
                    match open(frame, n) {
                        Ok(_) => {
                            sink(Ok(frame));
                            n
                        }
                        Err(e) => {
                            sink(Err(e));
                            1
                        }
                    }
                }
                Err(e) => {
                    sink(Err(e));
                    1
                }
            };
            self.start += consumed;
        }
        if self.start == self.end {
            self.reset();
        }
    }
}

/// A fault-code register of one motor ([`reg::FAULT_L`], `FAULT_L + 1`); any bit is a fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize)]
pub struct ZlacFaults(pub u16);

impl ZlacFaults {
    pub const OVER_VOLTAGE: u16 = 0x0001;
    pub const UNDER_VOLTAGE: u16 = 0x0002;
    pub const OVER_CURRENT: u16 = 0x0004;
    pub const OVERLOAD: u16 = 0x0008;
    pub const CURRENT_OUT_OF_TOLERANCE: u16 = 0x0010;
    pub const ENCODER_OUT_OF_TOLERANCE: u16 = 0x0020;
    pub const SPEED_OUT_OF_TOLERANCE: u16 = 0x0040;
    pub const REFERENCE_VOLTAGE: u16 = 0x0080;
    pub const EEPROM: u16 = 0x0100;
    pub const HALL: u16 = 0x0200;
    pub const MOTOR_OVER_TEMPERATURE: u16 = 0x0400;
    const NAMES: [(u16, &'static str); 11] = [
        (Self::OVER_VOLTAGE, "over-voltage"),
        (Self::UNDER_VOLTAGE, "under-voltage"),
        (Self::OVER_CURRENT, "over-current"),
        (Self::OVERLOAD, "overload"),
        (Self::CURRENT_OUT_OF_TOLERANCE, "current out of tolerance"),
        (Self::ENCODER_OUT_OF_TOLERANCE, "encoder out of tolerance"),
        (Self::SPEED_OUT_OF_TOLERANCE, "speed out of tolerance"),
        (Self::REFERENCE_VOLTAGE, "reference voltage"),
        (Self::EEPROM, "EEPROM"),
        (Self::HALL, "Hall sensor"),
        (Self::MOTOR_OVER_TEMPERATURE, "motor over-temperature"),
    ];
}

impl fmt::Display for ZlacFaults {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.0 == 0 {
            return write!(f, "none");
        }
        let mut first = true;
        for bit in (0..16).map(|i| 1u16 << i).filter(|b| self.0 & b != 0) {
            if !first {
                write!(f, ", ")?;
            }
            first = false;
            match Self::NAMES.iter().find(|(b, _)| *b == bit) {
                Some((_, name)) => write!(f, "{name}")?,
                None => write!(f, "{bit:#06x}")?,
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bytes(text: &str) -> Vec<u8> {
        text.split_whitespace().map(|b| u8::from_str_radix(b, 16).unwrap()).collect()
    }

    fn encoded(r: &Request) -> Vec<u8> {
        let mut out = Vec::new();
        r.encode(&mut out);
        out
    }

    #[test]
    fn the_crc_check_value_is_0x4b37() {
        assert_eq!(crc16(b"123456789"), 0x4B37);
    }

    #[test]
    fn the_frames_of_the_spec_are_reproduced() {
        let cases = [
            (Request::WriteSingle { slave: 1, address: reg::MODE, value: MODE_VELOCITY }, "01 06 20 0D 00 03 53 C8"),
            (
                Request::WriteSingle { slave: 1, address: reg::CONTROL, value: control::ENABLE },
                "01 06 20 0E 00 08 E2 0F",
            ),
            (Request::WriteSingle { slave: 1, address: reg::CONTROL, value: control::STOP }, "01 06 20 0E 00 07 A2 0B"),
            (
                Request::WriteMultiple {
                    slave: 1,
                    address: reg::TARGET_RPM_L,
                    values: Registers::new(&[100, (-100i16) as u16]).unwrap(),
                },
                "01 10 20 88 00 02 04 00 64 FF 9C 63 EE",
            ),
            (Request::ReadHolding { slave: 1, address: reg::ACTUAL_SPEED_L, count: 2 }, "01 03 20 AB 00 02 BE 2B"),
            (Request::ReadHolding { slave: 1, address: reg::FAULT_L, count: 2 }, "01 03 20 A5 00 02 DF E8"),
        ];
        for (request, text) in cases {
            assert_eq!(encoded(&request), bytes(text), "{request:?}");
            assert_eq!(Request::decode(&bytes(text)), Ok(request));
        }
    }

    #[test]
    fn a_bad_crc_is_a_typed_error() {
        let mut frame = bytes("01 03 20 AB 00 02 BE 2B");
        frame[7] ^= 1;
        assert!(matches!(Request::decode(&frame), Err(ModbusError::BadCrc { .. })));
    }

    #[test]
    fn truncated_and_unknown_frames_are_typed_errors() {
        assert!(matches!(
            Request::decode(&bytes("01 03 20 AB 00")),
            Err(ModbusError::BadLength { len: 5, expected: 8 })
        ));
        assert_eq!(Request::decode(&bytes("01 2B 0E 01 00")), Err(ModbusError::UnknownFunction(0x2B)));
        assert_eq!(Request::decode(&[1]), Err(ModbusError::BadLength { len: 1, expected: 8 }));
        assert_eq!(frame_len(&bytes("01 10 20 88 00 00 00"), Direction::Request), Err(ModbusError::BadCount(0)));
        assert_eq!(
            frame_len(&bytes("01 10 20 88 00 02 05"), Direction::Request),
            Err(ModbusError::BadByteCount { byte_count: 5, count: 2 })
        );
        assert!(frame_len(&bytes("01 03 03"), Direction::Response).is_err());
    }

    #[test]
    fn responses_answer_only_their_request() {
        let read = Request::ReadHolding { slave: 1, address: reg::FAULT_L, count: 2 };
        let ok = Response::to(&read, Registers::new(&[0, 0x0004]).unwrap());
        let mut frame = Vec::new();
        ok.encode(&mut frame);
        assert_eq!(Response::decode(&frame), Ok(ok));
        assert!(ok.answers(&read));
        assert!(!ok.answers(&Request::ReadHolding { slave: 2, address: reg::FAULT_L, count: 2 }));
        assert!(!ok.answers(&Request::ReadHolding { slave: 1, address: reg::FAULT_L, count: 1 }));
        let exc = Response::Exception { slave: 1, function: READ_HOLDING, code: 2 };
        assert!(exc.answers(&read));
        assert!(!exc.answers(&Request::WriteSingle { slave: 1, address: 0, value: 0 }));
    }

    #[test]
    fn the_framer_finds_frames_after_garbage_and_split_reads() {
        let mut stream = bytes("FF 00 13");
        let resp = Response::WriteSingle { slave: 1, address: reg::CONTROL, value: control::ENABLE };
        let mut frame = Vec::new();
        resp.encode(&mut frame);
        stream.extend_from_slice(&frame);
        stream.extend_from_slice(&frame);
        let mut framer = RtuFramer::new(Direction::Response);
        let mut good = Vec::new();
        let mut errors = 0;
        for chunk in stream.chunks(3) {
            framer.push(chunk, |r| match r {
                Ok(f) => good.push(Response::decode(f).unwrap()),
                Err(_) => errors += 1,
            });
        }
        assert_eq!(good, vec![resp, resp]);
        assert!(errors >= 1, "the garbage is reported");
        assert_eq!(framer.pending(), 0);
    }

    #[test]
    fn a_long_burst_of_line_noise_is_skipped_and_the_next_frame_found() {
        let resp = Response::ReadHolding { slave: 1, values: Registers::new(&[0x1234, 0x5678]).unwrap() };
        let mut stream: Vec<u8> = (0..5000u32).map(|i| (i.wrapping_mul(2_654_435_761) >> 24) as u8 | 0x80).collect();
        resp.encode(&mut stream);
        let mut framer = RtuFramer::new(Direction::Response);
        let (mut good, mut bad) = (Vec::new(), 0);
        for chunk in stream.chunks(64) {
            framer.push(chunk, |r| match r {
                Ok(f) => good.push(Response::decode(f).unwrap()),
                Err(_) => bad += 1,
            });
            assert!(framer.pending() < MAX_FRAME);
        }
        assert_eq!(good, vec![resp]);
        assert!(bad >= 4000, "{bad}");
    }

    #[test]
    fn fault_codes_have_names() {
        assert_eq!(ZlacFaults(0x0204).to_string(), "over-current, Hall sensor");
        assert_eq!(ZlacFaults(0x8000).to_string(), "0x8000");
    }
}
