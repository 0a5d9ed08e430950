//! The links between the machine's requests and a transport: KEYA commands as CAN frames on a
//! [`CanPort`], Modbus requests and responses on a serial byte stream. A link encodes, decodes and
//! pairs a Modbus answer with its request; it decides nothing. Each can reopen its transport after an
//! I/O error (an unplugged USB adapter) with the opener it was given.

use std::collections::VecDeque;
use std::io;
use std::time::{Duration, Instant};

use super::can::{CanFrame, CanPort, Incoming};
use super::keya::{Command, SpeedEncoding};
use super::port::{self, ByteStream};
use super::protocol::Exchange;
use super::zlac8015d::{Direction, Request, Response, RtuFramer};

/// One protocol's messages over one transport.
pub trait Link {
    type Tx;
    type Rx;
    fn send(&mut self, tx: &Self::Tx) -> io::Result<()>;
    fn recv(&mut self, timeout: Duration) -> io::Result<Incoming<Self::Rx>>;
    /// Reopens the transport after an I/O error, where it can.
    fn reopen(&mut self) -> io::Result<()> {
        Ok(())
    }
}

/// Opens the transport again.
pub type Opener<T> = Box<dyn FnMut() -> io::Result<T> + Send>;

/// KEYA commands as CAN frames on a port.
pub struct KeyaLink<P> {
    port: P,
    node: u8,
    encoding: SpeedEncoding,
    opener: Option<Opener<P>>,
}

impl<P: CanPort> KeyaLink<P> {
    pub fn new(port: P, node: u8, encoding: SpeedEncoding) -> KeyaLink<P> {
        KeyaLink { port, node, encoding, opener: None }
    }

    /// Reopens the port with `opener` after an I/O error.
    pub fn reopen_with(mut self, opener: Opener<P>) -> KeyaLink<P> {
        self.opener = Some(opener);
        self
    }

    pub fn port(&self) -> &P {
        &self.port
    }
}

impl<P: CanPort> Link for KeyaLink<P> {
    type Tx = Command;
    type Rx = CanFrame;

    fn send(&mut self, tx: &Command) -> io::Result<()> {
        self.port.send(&tx.to_frame(self.node, self.encoding))
    }

    fn recv(&mut self, timeout: Duration) -> io::Result<Incoming<Self::Rx>> {
        self.port.recv(timeout)
    }

    fn reopen(&mut self) -> io::Result<()> {
        if let Some(open) = self.opener.as_mut() {
            self.port = open()?;
        }
        Ok(())
    }
}

/// Modbus requests and responses on a serial stream; a response is paired with the request it
/// answers.
pub struct ZlacLink<S> {
    stream: S,
    framer: RtuFramer,
    expected: Option<Request>,
    inbox: VecDeque<Incoming<Exchange>>,
    out: Vec<u8>,
    opener: Option<Opener<S>>,
}

impl<S: ByteStream> ZlacLink<S> {
    pub fn new(stream: S) -> ZlacLink<S> {
        ZlacLink {
            stream,
            framer: RtuFramer::new(Direction::Response),
            expected: None,
            inbox: VecDeque::new(),
            out: Vec::with_capacity(64),
            opener: None,
        }
    }

    pub fn reopen_with(mut self, opener: Opener<S>) -> ZlacLink<S> {
        self.opener = Some(opener);
        self
    }
}

impl<S: ByteStream> Link for ZlacLink<S> {
    type Tx = Request;
    type Rx = Exchange;

    fn send(&mut self, request: &Request) -> io::Result<()> {
        // whatever is still buffered belongs to an earlier, timed-out request
        self.framer.reset();
        self.inbox.clear();
        self.expected = Some(*request);
        self.out.clear();
        request.encode(&mut self.out);
        self.stream.write_all(&self.out)?;
        self.stream.flush()
    }

    fn recv(&mut self, timeout: Duration) -> io::Result<Incoming<Exchange>> {
        let deadline = Instant::now() + timeout;
        let mut buf = [0u8; 256];
        loop {
            if let Some(item) = self.inbox.pop_front() {
                return Ok(item);
            }
            let n = port::read_until(&mut self.stream, &mut buf, deadline)?;
            if n == 0 {
                return Ok(Incoming::Timeout);
            }
            let (inbox, expected) = (&mut self.inbox, &mut self.expected);
            self.framer.push(buf.get(..n).unwrap_or(&[]), |frame| {
                let item = match frame.and_then(Response::decode) {
                    Ok(response) => Incoming::Message(Exchange { request: expected.take(), response }),
                    Err(e) => Incoming::Garbage(e.into()),
                };
                if inbox.len() < 64 {
                    inbox.push_back(item);
                }
            });
        }
    }

    fn reopen(&mut self) -> io::Result<()> {
        if let Some(open) = self.opener.as_mut() {
            self.stream = open()?;
            self.framer.reset();
        }
        Ok(())
    }
}
