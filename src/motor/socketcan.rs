//! Linux SocketCAN as a [`CanPort`] (`transport = "socketcan"`, interface `can0`). The interface's
//! bit rate is the system's business (`ip link set can0 type can bitrate 500000 && ip link set can0
//! up`); this adapter only moves frames. Error frames the kernel delivers count as decode errors.

use socketcan::{EmbeddedFrame, ExtendedId, Frame as _, Id, Socket, StandardId};
use std::io;
use std::time::Duration;

use super::DecodeError;
use super::can::{CanError, CanFrame, CanId, CanPort, Incoming, PortCounters};

/// A raw CAN socket bound to one interface.
pub struct SocketCanPort {
    socket: socketcan::CanSocket,
    counters: PortCounters,
}

impl SocketCanPort {
    pub fn open(interface: &str) -> io::Result<SocketCanPort> {
        let socket = socketcan::CanSocket::open(interface)?;
        Ok(SocketCanPort { socket, counters: PortCounters::default() })
    }
}

fn to_socketcan(frame: &CanFrame) -> io::Result<socketcan::CanFrame> {
    let id: Id = match frame.id() {
        CanId::Standard(id) => StandardId::new(id).map(Id::Standard),
        CanId::Extended(id) => ExtendedId::new(id).map(Id::Extended),
    }
    .ok_or_else(|| io::Error::new(io::ErrorKind::InvalidInput, "CAN identifier out of range"))?;
    let built = if frame.is_remote() {
        socketcan::CanFrame::new_remote(id, frame.dlc().into())
    } else {
        socketcan::CanFrame::new(id, frame.data())
    };
    built.ok_or_else(|| io::Error::new(io::ErrorKind::InvalidInput, "CAN frame does not fit"))
}

/// Our frame of a kernel frame; an error frame is a [`CanError::ErrorFrame`].
pub fn from_socketcan(frame: &socketcan::CanFrame) -> Result<CanFrame, CanError> {
    if let socketcan::CanFrame::Error(e) = frame {
        return Err(CanError::ErrorFrame(e.raw_id()));
    }
    let id =
        if frame.is_extended() { CanId::extended(frame.raw_id())? } else { CanId::standard(frame.raw_id() as u16)? };
    if frame.is_remote_frame() { CanFrame::remote(id, frame.dlc() as u8) } else { CanFrame::new(id, frame.data()) }
}

impl CanPort for SocketCanPort {
    fn send(&mut self, frame: &CanFrame) -> io::Result<()> {
        self.socket.write_frame(&to_socketcan(frame)?)?;
        self.counters.frames_sent += 1;
        Ok(())
    }

    fn recv(&mut self, timeout: Duration) -> io::Result<Incoming<CanFrame>> {
        match self.socket.read_frame_timeout(timeout) {
            Ok(frame) => match from_socketcan(&frame) {
                Ok(f) => {
                    self.counters.frames_received += 1;
                    Ok(Incoming::Message(f))
                }
                Err(e) => {
                    self.counters.decode_errors += 1;
                    Ok(Incoming::Garbage(DecodeError::Can(e)))
                }
            },
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::TimedOut | io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted
                ) =>
            {
                Ok(Incoming::Timeout)
            }
            Err(e) => Err(e),
        }
    }

    fn counters(&self) -> PortCounters {
        self.counters
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_cross_to_the_kernel_type_and_back() {
        let frames = [
            CanFrame::new(CanId::Extended(0x0600_0001), &[0x23, 0x0D, 0x20, 1, 0, 0, 0, 0]).unwrap(),
            CanFrame::new(CanId::Standard(0x7FF), &[]).unwrap(),
            CanFrame::remote(CanId::Extended(0x1FFF_FFFF), 8).unwrap(),
            CanFrame::remote(CanId::Standard(0x12), 0).unwrap(),
        ];
        for f in frames {
            assert_eq!(from_socketcan(&to_socketcan(&f).unwrap()).unwrap(), f);
        }
    }

    #[test]
    fn an_interface_that_does_not_exist_is_an_io_error() {
        // ENODEV from the kernel (or EAFNOSUPPORT where CAN sockets are missing): an error, not a panic
        let e = SocketCanPort::open("nosuchcan9").err().unwrap();
        assert!(e.raw_os_error().is_some(), "{e:?}");
    }
}
