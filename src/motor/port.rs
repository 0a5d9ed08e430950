//! Thin byte and frame transports: SLCAN over any byte stream (a serial port, a pseudo-terminal, a
//! test buffer), the dry-run logger, and the serial-port opener. Each carries on after bad input:
//! undecodable lines are counted and handed up as [`Incoming::Garbage`]; only I/O errors are `Err`.

use serialport::SerialPort;
use std::collections::VecDeque;
use std::io::{self, Read, Write};
use std::time::{Duration, Instant};

use super::DecodeError;
use super::can::{CanFrame, CanPort, Incoming, PortCounters};
use super::slcan::{Bitrate, Framer, Message};

/// Frames or errors held back when one read brings more than one.
const INBOX: usize = 64;

/// A byte stream whose reads can be bounded in time (a serial port; a test double).
pub trait ByteStream: Read + Write {
    /// Bounds the next reads to `timeout`; streams that never block may ignore it.
    fn set_read_timeout(&mut self, timeout: Duration) -> io::Result<()>;
}

impl ByteStream for dyn SerialPort {
    fn set_read_timeout(&mut self, timeout: Duration) -> io::Result<()> {
        self.set_timeout(timeout).map_err(io::Error::from)
    }
}

impl ByteStream for serialport::TTYPort {
    fn set_read_timeout(&mut self, timeout: Duration) -> io::Result<()> {
        self.set_timeout(timeout).map_err(io::Error::from)
    }
}

impl<T: ByteStream + ?Sized> ByteStream for Box<T> {
    fn set_read_timeout(&mut self, timeout: Duration) -> io::Result<()> {
        (**self).set_read_timeout(timeout)
    }
}

/// Opens a serial device (or pseudo-terminal) raw, 8N1, at `baud`.
pub fn open_serial(path: &str, baud: u32) -> io::Result<Box<dyn SerialPort>> {
    serialport::new(path, baud).timeout(Duration::from_millis(10)).open().map_err(io::Error::from)
}

/// Reads what arrives within `deadline` into `buf`; `Ok(0)` means nothing came.
pub(crate) fn read_until<S: ByteStream + ?Sized>(
    stream: &mut S,
    buf: &mut [u8],
    deadline: Instant,
) -> io::Result<usize> {
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return Ok(0);
        }
        stream.set_read_timeout(left.max(Duration::from_millis(1)))?;
        match stream.read(buf) {
            Ok(0) => std::thread::sleep(left.min(Duration::from_millis(1))),
            Ok(n) => return Ok(n),
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::TimedOut | io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted
                ) => {}
            Err(e) => return Err(e),
        }
    }
}

/// SLCAN over a byte stream: the USB–CAN adapter.
#[derive(Debug)]
pub struct SlcanPort<S> {
    stream: S,
    framer: Framer,
    inbox: VecDeque<Incoming<CanFrame>>,
    out: Vec<u8>,
    counters: PortCounters,
}

impl<S: ByteStream> SlcanPort<S> {
    pub fn new(stream: S) -> SlcanPort<S> {
        SlcanPort {
            stream,
            framer: Framer::new(),
            inbox: VecDeque::new(),
            out: Vec::with_capacity(64),
            counters: PortCounters::default(),
        }
    }

    /// Closes the channel (in case it was left open), sets the bit rate and opens it. The adapter's
    /// answers arrive later and are read (and refusals counted) like any other line.
    pub fn open(&mut self, bitrate: Bitrate) -> io::Result<()> {
        self.write(&[Message::Close, Message::SetBitrate(bitrate), Message::Open])
    }

    pub fn close(&mut self) -> io::Result<()> {
        self.write(&[Message::Close])
    }

    pub fn into_inner(self) -> S {
        self.stream
    }

    fn write(&mut self, messages: &[Message]) -> io::Result<()> {
        self.out.clear();
        for m in messages {
            m.encode(&mut self.out);
        }
        self.stream.write_all(&self.out)?;
        self.stream.flush()
    }

    fn take_line(&mut self, message: Result<Message, super::slcan::SlcanError>) {
        let item = match message {
            Ok(Message::Frame { frame, .. }) => {
                self.counters.frames_received += 1;
                Incoming::Message(frame)
            }
            Ok(Message::Refused) => {
                self.counters.adapter_errors += 1;
                tracing::warn!("SLCAN adapter refused a command");
                Incoming::Garbage(DecodeError::Slcan(super::slcan::SlcanError::Refused))
            }
            // answers to our commands, and lines only an adapter receives
            Ok(_) => return,
            Err(e) => {
                self.counters.decode_errors += 1;
                tracing::debug!(%e, "undecodable SLCAN line");
                Incoming::Garbage(e.into())
            }
        };
        if self.inbox.len() >= INBOX {
            self.inbox.pop_front();
        }
        self.inbox.push_back(item);
    }
}

impl<S: ByteStream> CanPort for SlcanPort<S> {
    fn send(&mut self, frame: &CanFrame) -> io::Result<()> {
        self.write(&[Message::Frame { frame: *frame, timestamp_ms: None }])?;
        self.counters.frames_sent += 1;
        Ok(())
    }

    fn recv(&mut self, timeout: Duration) -> io::Result<Incoming<CanFrame>> {
        let deadline = Instant::now() + timeout;
        let mut buf = [0u8; 256];
        loop {
            if let Some(item) = self.inbox.pop_front() {
                return Ok(item);
            }
            let n = read_until(&mut self.stream, &mut buf, deadline)?;
            if n == 0 {
                return Ok(Incoming::Timeout);
            }
            let mut lines = Vec::new();
            self.framer.push(buf.get(..n).unwrap_or(&[]), |m| lines.push(m));
            for line in lines {
                self.take_line(line);
            }
        }
    }

    fn counters(&self) -> PortCounters {
        self.counters
    }
}

/// The dry run: logs every frame it would send, in cansend notation, to `tracing` (info) and to `log`;
/// receives nothing (so the driver soon reports a communication loss, as it would on a dead bus).
pub struct DryRunPort<W> {
    log: W,
    counters: PortCounters,
}

impl<W: Write> DryRunPort<W> {
    pub fn new(log: W) -> DryRunPort<W> {
        DryRunPort { log, counters: PortCounters::default() }
    }

    pub fn into_inner(self) -> W {
        self.log
    }
}

impl<W: Write> CanPort for DryRunPort<W> {
    fn send(&mut self, frame: &CanFrame) -> io::Result<()> {
        tracing::info!(%frame, "dry run: would send");
        writeln!(self.log, "{frame}")?;
        self.counters.frames_sent += 1;
        Ok(())
    }

    fn recv(&mut self, timeout: Duration) -> io::Result<Incoming<CanFrame>> {
        std::thread::sleep(timeout.min(Duration::from_millis(100)));
        Ok(Incoming::Timeout)
    }

    fn counters(&self) -> PortCounters {
        self.counters
    }
}

/// The dry run of a byte protocol (Modbus): logs what would be written as hex, reads nothing.
pub struct DryRunStream<W> {
    log: W,
    timeout: Duration,
}

impl<W: Write> DryRunStream<W> {
    pub fn new(log: W) -> DryRunStream<W> {
        DryRunStream { log, timeout: Duration::from_millis(10) }
    }
}

impl<W: Write> Read for DryRunStream<W> {
    fn read(&mut self, _: &mut [u8]) -> io::Result<usize> {
        std::thread::sleep(self.timeout.min(Duration::from_millis(100)));
        Err(io::ErrorKind::TimedOut.into())
    }
}

impl<W: Write> Write for DryRunStream<W> {
    fn write(&mut self, bytes: &[u8]) -> io::Result<usize> {
        let hex: Vec<String> = bytes.iter().map(|b| format!("{b:02X}")).collect();
        tracing::info!(bytes = %hex.join(" "), "dry run: would send");
        writeln!(self.log, "{}", hex.join(" "))?;
        Ok(bytes.len())
    }

    fn flush(&mut self) -> io::Result<()> {
        self.log.flush()
    }
}

impl<W: Write> ByteStream for DryRunStream<W> {
    fn set_read_timeout(&mut self, timeout: Duration) -> io::Result<()> {
        self.timeout = timeout;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motor::can::CanId;
    use std::io::Cursor;

    /// Reads from a fixed buffer, writes into another.
    struct Loop {
        input: Cursor<Vec<u8>>,
        output: Vec<u8>,
    }

    impl Read for Loop {
        fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
            self.input.read(buf)
        }
    }
    impl Write for Loop {
        fn write(&mut self, b: &[u8]) -> io::Result<usize> {
            self.output.write(b)
        }
        fn flush(&mut self) -> io::Result<()> {
            Ok(())
        }
    }
    impl ByteStream for Loop {
        fn set_read_timeout(&mut self, _: Duration) -> io::Result<()> {
            Ok(())
        }
    }

    fn port(input: &[u8]) -> SlcanPort<Loop> {
        SlcanPort::new(Loop { input: Cursor::new(input.to_vec()), output: Vec::new() })
    }

    #[test]
    fn opening_closes_sets_the_bit_rate_and_opens() {
        let mut p = port(b"");
        p.open(Bitrate::K250).unwrap();
        assert_eq!(p.into_inner().output, b"C\rS5\rO\r");
    }

    #[test]
    fn received_lines_become_frames_and_garbage_is_counted() {
        let mut p = port(b"\r\rZ\rT0580000180001200000000000\rXYZ\r\x07T05800001\r");
        let t = Duration::from_millis(5);
        let frame = CanFrame::new(CanId::Extended(0x0580_0001), &[0, 0x01, 0x20, 0, 0, 0, 0, 0]).unwrap();
        assert_eq!(p.recv(t).unwrap(), Incoming::Message(frame));
        assert!(matches!(p.recv(t).unwrap(), Incoming::Garbage(DecodeError::Slcan(_))));
        assert!(matches!(
            p.recv(t).unwrap(),
            Incoming::Garbage(DecodeError::Slcan(super::super::slcan::SlcanError::Refused))
        ));
        assert!(matches!(p.recv(t).unwrap(), Incoming::Garbage(_)));
        assert_eq!(p.recv(t).unwrap(), Incoming::Timeout);
        let c = p.counters();
        assert_eq!((c.frames_received, c.decode_errors, c.adapter_errors), (1, 2, 1));
    }

    #[test]
    fn the_dry_run_logs_each_frame_in_cansend_notation() {
        let mut p = DryRunPort::new(Vec::new());
        let frame = CanFrame::new(CanId::Extended(0x0600_0001), &[0x23, 0x0C, 0x20, 1, 0, 0, 0, 0]).unwrap();
        p.send(&frame).unwrap();
        assert_eq!(p.recv(Duration::from_millis(1)).unwrap(), Incoming::Timeout);
        assert_eq!(String::from_utf8(p.into_inner()).unwrap(), "06000001#230C200100000000\n");
    }
}
