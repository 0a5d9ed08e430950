//! A classic CAN 2.0 frame and the [`CanPort`] every CAN transport implements. The SLCAN codec and
//! the log-line reader ([`super::can_log`]) build on this file; it uses neither.
//!
//! The frame is our own small value type rather than the `socketcan` crate's: the KEYA codec, the
//! SLCAN codec, the twin and the tests must not depend on a Linux socket type, and the frame's
//! invariants (an 11-bit or 29-bit identifier, at most 8 data bytes) are checked once, in its
//! constructors, so every consumer can trust them.
//!
//! Transports deliver [`Incoming`] values: a frame, a typed decoding failure (counted by the driver,
//! never fatal), or nothing before the timeout. Only I/O errors are `Err`.

#![deny(clippy::indexing_slicing)]

use std::fmt;
use std::io;
use std::time::Duration;

use super::DecodeError;

/// Largest 11-bit (CAN 2.0A) identifier.
pub const MAX_STANDARD_ID: u16 = 0x7FF;
/// Largest 29-bit (CAN 2.0B) identifier.
pub const MAX_EXTENDED_ID: u32 = 0x1FFF_FFFF;

/// A frame that could not be built.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum CanError {
    #[error("CAN identifier {id:#x} does not fit in {bits} bits")]
    IdOutOfRange { id: u32, bits: u8 },
    #[error("a classic CAN frame carries at most 8 data bytes, not {0}")]
    TooLong(usize),
    #[error("CAN error frame (class {0:#x})")]
    ErrorFrame(u32),
}

/// An 11-bit standard or 29-bit extended identifier.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum CanId {
    Standard(u16),
    Extended(u32),
}

impl CanId {
    pub fn standard(id: u16) -> Result<CanId, CanError> {
        if id <= MAX_STANDARD_ID {
            Ok(CanId::Standard(id))
        } else {
            Err(CanError::IdOutOfRange { id: id.into(), bits: 11 })
        }
    }

    pub fn extended(id: u32) -> Result<CanId, CanError> {
        if id <= MAX_EXTENDED_ID { Ok(CanId::Extended(id)) } else { Err(CanError::IdOutOfRange { id, bits: 29 }) }
    }

    /// The identifier's value, without any flag.
    pub fn raw(self) -> u32 {
        match self {
            CanId::Standard(id) => id.into(),
            CanId::Extended(id) => id,
        }
    }

    pub fn is_extended(self) -> bool {
        matches!(self, CanId::Extended(_))
    }
}

/// A classic CAN data frame (or remote request) with at most 8 data bytes.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct CanFrame {
    id: CanId,
    len: u8,
    data: [u8; 8],
    remote: bool,
}

impl CanFrame {
    pub fn new(id: CanId, data: &[u8]) -> Result<CanFrame, CanError> {
        let mut bytes = [0u8; 8];
        bytes.get_mut(..data.len()).ok_or(CanError::TooLong(data.len()))?.copy_from_slice(data);
        Ok(CanFrame { id, len: data.len() as u8, data: bytes, remote: false })
    }

    /// A data frame of exactly eight bytes (every KEYA frame), which cannot fail.
    pub fn with8(id: CanId, data: [u8; 8]) -> CanFrame {
        CanFrame { id, len: 8, data, remote: false }
    }

    /// A remote transmission request for `dlc` bytes.
    pub fn remote(id: CanId, dlc: u8) -> Result<CanFrame, CanError> {
        if dlc > 8 {
            return Err(CanError::TooLong(dlc.into()));
        }
        Ok(CanFrame { id, len: dlc, data: [0; 8], remote: true })
    }

    pub fn id(&self) -> CanId {
        self.id
    }

    /// The data bytes (empty for a remote request).
    pub fn data(&self) -> &[u8] {
        if self.remote { &[] } else { self.data.get(..usize::from(self.len)).unwrap_or(&[]) }
    }

    /// The data length code: the number of data bytes, or those requested by a remote frame.
    pub fn dlc(&self) -> u8 {
        self.len
    }

    pub fn is_remote(&self) -> bool {
        self.remote
    }

    /// The eight data bytes, if the frame is a data frame of length 8.
    pub fn data8(&self) -> Option<[u8; 8]> {
        (!self.remote && self.len == 8).then_some(self.data)
    }
}

/// cansend / `candump -L` notation: `06000001#230D200100000000`, `123#R`.
impl fmt::Display for CanFrame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.id {
            CanId::Standard(id) => write!(f, "{id:03X}#")?,
            CanId::Extended(id) => write!(f, "{id:08X}#")?,
        }
        if self.remote {
            return if self.len == 0 { write!(f, "R") } else { write!(f, "R{}", self.len) };
        }
        for b in self.data() {
            write!(f, "{b:02X}")?;
        }
        Ok(())
    }
}

impl fmt::Debug for CanFrame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "CanFrame({self})")
    }
}

/// What a transport delivered within its timeout.
#[derive(Debug, Clone, PartialEq)]
pub enum Incoming<T> {
    /// A well-formed message.
    Message(T),
    /// Bytes or a frame that could not be decoded; the transport has resynchronised.
    Garbage(DecodeError),
    /// Nothing arrived before the timeout.
    Timeout,
}

/// Byte and frame counts of a transport.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct PortCounters {
    pub frames_sent: u64,
    pub frames_received: u64,
    /// Lines or frames that did not decode.
    pub decode_errors: u64,
    /// Commands the adapter refused (SLCAN BEL).
    pub adapter_errors: u64,
}

/// A CAN bus as the driver and the twin see it: SLCAN over a serial port, SocketCAN, or the dry-run
/// logger.
pub trait CanPort {
    /// Queues one frame for transmission.
    fn send(&mut self, frame: &CanFrame) -> io::Result<()>;
    /// Waits at most `timeout` for one received frame.
    fn recv(&mut self, timeout: Duration) -> io::Result<Incoming<CanFrame>>;
    fn counters(&self) -> PortCounters;
}

impl<P: CanPort + ?Sized> CanPort for Box<P> {
    fn send(&mut self, frame: &CanFrame) -> io::Result<()> {
        (**self).send(frame)
    }
    fn recv(&mut self, timeout: Duration) -> io::Result<Incoming<CanFrame>> {
        (**self).recv(timeout)
    }
    fn counters(&self) -> PortCounters {
        (**self).counters()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ext(id: u32, data: &[u8]) -> CanFrame {
        CanFrame::new(CanId::extended(id).unwrap(), data).unwrap()
    }

    #[test]
    fn identifiers_outside_their_width_are_refused() {
        assert_eq!(CanId::standard(0x800), Err(CanError::IdOutOfRange { id: 0x800, bits: 11 }));
        assert_eq!(CanId::extended(0x2000_0000), Err(CanError::IdOutOfRange { id: 0x2000_0000, bits: 29 }));
        assert!(CanId::extended(MAX_EXTENDED_ID).is_ok());
    }

    #[test]
    fn a_frame_holds_at_most_eight_bytes() {
        assert_eq!(CanFrame::new(CanId::Standard(1), &[0; 9]), Err(CanError::TooLong(9)));
        assert_eq!(CanFrame::remote(CanId::Standard(1), 9), Err(CanError::TooLong(9)));
        let f = ext(0x0600_0001, &[1, 2, 3]);
        assert_eq!(f.data(), &[1, 2, 3]);
        assert_eq!(f.data8(), None);
    }

    #[test]
    fn frames_print_in_cansend_notation() {
        assert_eq!(ext(0x0600_0001, &[0x23, 0x0D, 0x20, 1, 0, 0, 0, 0]).to_string(), "06000001#230D200100000000");
        assert_eq!(CanFrame::remote(CanId::Standard(0x123), 0).unwrap().to_string(), "123#R");
        assert_eq!(CanFrame::new(CanId::Standard(0x7), &[]).unwrap().to_string(), "007#");
    }
}
