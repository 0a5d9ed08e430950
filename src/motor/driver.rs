//! The motor driver adapter: executes what [`DriveMachine`] decides over a [`Link`] (KEYA frames on a
//! [`CanPort`], Modbus frames on a serial stream, `link.rs`), with the system clock. Thin on purpose: every
//! decision is in the machine; this file only moves bytes, counts I/O errors, reopens a lost port, and
//! stops the drive on [`Driver::shutdown`] and on `Drop`.
//!
//! The application builds one with [`open`] from `[motor]` and calls [`run`] on its own thread (or
//! [`MotorDrive::turn`] from its loop), feeding the latest [`TrackSpeeds`] of the path tracker.

use std::io;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use super::can::{CanPort, Incoming};
use super::link::{KeyaLink, Link, ZlacLink};
use super::machine::{DriveMachine, Protocol, Timing};
use super::port::{self, ByteStream, DryRunPort, DryRunStream, SlcanPort};
use super::protocol::{KeyaProtocol, ZlacProtocol};
use super::slcan::Bitrate;
use super::{DriverKind, MotorConfig, SpeedScale, Transport};
use crate::msg::MotorStatus;
use crate::msg::TrackSpeeds;
use crate::time::{Clock, Stamp};

/// How often a lost port is reopened.
const REOPEN_PERIOD: Duration = Duration::from_secs(1);

/// Turns the stop sequence may take besides its timeout: a few requests, each answered or timed out.
const MAX_SHUTDOWN_TURNS: u32 = 64;

/// The machine and its link; see the module docs.
pub struct Driver<P: Protocol, L: Link<Tx = P::Tx, Rx = P::Rx>> {
    machine: DriveMachine<P>,
    link: L,
    clock: Arc<dyn Clock>,
    shutdown_timeout: Duration,
    last_reopen: Option<Stamp>,
    io_log: IoLog,
}

/// I/O errors are logged at most this often.
const IO_LOG_PERIOD: Duration = Duration::from_secs(1);

/// When an I/O error was last logged, and how many came since.
#[derive(Debug, Default)]
struct IoLog {
    last: Option<Stamp>,
    unreported: u64,
}

impl<P: Protocol, L: Link<Tx = P::Tx, Rx = P::Rx>> Driver<P, L> {
    pub fn new(machine: DriveMachine<P>, link: L, clock: Arc<dyn Clock>, shutdown_timeout: Duration) -> Driver<P, L> {
        Driver { machine, link, clock, shutdown_timeout, last_reopen: None, io_log: IoLog::default() }
    }

    pub fn link(&self) -> &L {
        &self.link
    }

    fn io_error(&mut self, what: &str, e: &io::Error) {
        self.machine.io_error();
        let now = self.clock.now();
        // a dead adapter fails every turn: said once a second, with the count, not hundreds of times
        if self.io_log.last.is_none_or(|t| now.saturating_since(t) >= IO_LOG_PERIOD) {
            let more = std::mem::take(&mut self.io_log.unreported);
            if more > 0 {
                tracing::warn!(%e, "motor link: {what} failed ({more} more I/O errors since the last report)");
            } else {
                tracing::warn!(%e, "motor link: {what} failed");
            }
            self.io_log.last = Some(now);
        } else {
            self.io_log.unreported += 1;
        }
        if self.last_reopen.is_none_or(|t| now.saturating_since(t) >= REOPEN_PERIOD) {
            self.last_reopen = Some(now);
            match self.link.reopen() {
                Ok(()) => tracing::info!("motor link reopened"),
                Err(e) => tracing::warn!(%e, "motor link: reopening failed"),
            }
        }
    }

    fn send_due(&mut self) {
        while let Some(tx) = self.machine.poll(self.clock.now()) {
            if let Err(e) = self.link.send(&tx) {
                self.io_error("send", &e);
            }
        }
    }

    /// Sends what is due, then waits for one message until the machine's next deadline (at most
    /// `max_wait`).
    pub fn turn(&mut self, max_wait: Duration) {
        self.send_due();
        let wait = self.machine.next_deadline().saturating_since(self.clock.now()).min(max_wait);
        match self.link.recv(wait) {
            Ok(Incoming::Message(rx)) => self.machine.handle(self.clock.now(), &rx),
            Ok(Incoming::Garbage(e)) => self.machine.garbage(e),
            Ok(Incoming::Timeout) => {}
            Err(e) => {
                self.io_error("receive", &e);
                std::thread::sleep(wait.min(Duration::from_millis(10)));
            }
        }
    }

    /// Zero, disable, and wait (at most `[motor.safety] shutdown_timeout_ms` on the driver's clock)
    /// for the answers. On a clock that does not move while it waits (a manual clock, with a link
    /// that answers at once or never), the wait also ends after a bounded number of turns.
    pub fn shutdown(&mut self) -> MotorStatus {
        self.machine.shutdown();
        let until = self.clock.now().saturating_add(self.shutdown_timeout);
        let mut turns = 0u32;
        while !self.machine.is_stopped() && self.clock.now() < until && turns < MAX_SHUTDOWN_TURNS {
            self.turn(until.saturating_since(self.clock.now()));
            turns += 1;
        }
        if !self.machine.is_stopped() {
            tracing::warn!("motor driver did not confirm the stop in time; sending it unanswered");
            self.send_stop_blindly();
        }
        self.machine.status()
    }

    fn send_stop_blindly(&mut self) {
        for tx in self.machine.stop_sequence() {
            if self.link.send(&tx).is_err() {
                self.machine.io_error();
            }
        }
    }
}

impl<P: Protocol, L: Link<Tx = P::Tx, Rx = P::Rx>> Drop for Driver<P, L> {
    fn drop(&mut self) {
        if !self.machine.is_stopped() {
            self.send_stop_blindly();
        }
    }
}

/// A driver of either protocol, as the application holds it.
pub trait MotorDrive: Send {
    /// The latest command of the path tracker, stamped when it was computed.
    fn set_command(&mut self, speeds: TrackSpeeds, stamp: Stamp);
    /// One turn of the adapter (see [`Driver::turn`]).
    fn turn(&mut self, max_wait: Duration);
    /// Stops the drive and returns the final status.
    fn shutdown(&mut self) -> MotorStatus;
    fn status(&self) -> MotorStatus;
}

impl<P, L> MotorDrive for Driver<P, L>
where
    P: Protocol + Send,
    P::Tx: Send,
    L: Link<Tx = P::Tx, Rx = P::Rx> + Send,
{
    fn set_command(&mut self, speeds: TrackSpeeds, stamp: Stamp) {
        self.machine.set_command(speeds, stamp);
    }
    fn turn(&mut self, max_wait: Duration) {
        Driver::turn(self, max_wait);
    }
    fn shutdown(&mut self) -> MotorStatus {
        Driver::shutdown(self)
    }
    fn status(&self) -> MotorStatus {
        self.machine.status()
    }
}

/// Runs `drive` until `stop`, reading the latest command from `latest` every turn, then shuts it
/// down and returns its final status.
pub fn run(
    drive: &mut dyn MotorDrive,
    latest: &mut dyn FnMut() -> Option<(TrackSpeeds, Stamp)>,
    stop: &AtomicBool,
) -> MotorStatus {
    while !stop.load(Ordering::Acquire) {
        if let Some((speeds, stamp)) = latest() {
            drive.set_command(speeds, stamp);
        }
        drive.turn(Duration::from_millis(5));
    }
    drive.shutdown()
}

/// A port or device that could not be opened.
#[derive(Debug, thiserror::Error)]
#[error("cannot open the motor {what} `{name}`: {source}")]
pub struct OpenError {
    pub what: &'static str,
    pub name: String,
    #[source]
    pub source: io::Error,
}

fn slcan_port(config: &MotorConfig) -> io::Result<SlcanPort<Box<dyn serialport::SerialPort>>> {
    let mut p = SlcanPort::new(port::open_serial(&config.port, config.serial_baud)?);
    p.open(Bitrate::from_kbps(config.can_bitrate_kbps).unwrap_or(Bitrate::K500))?;
    Ok(p)
}

/// Builds the driver `[motor]` describes: KEYA over SLCAN (default) or SocketCAN, or the ZLAC8015D
/// on a serial port; with `dry_run`, a logger instead: every frame it would send goes to the `tracing`
/// log at info level (cansend notation, or Modbus hex), and nothing answers.
pub fn open(config: &MotorConfig, clock: Arc<dyn Clock>) -> Result<Box<dyn MotorDrive>, OpenError> {
    let timing = Timing::from_config(config);
    let scale = SpeedScale::from_config(config);
    let shutdown = Duration::from_millis(config.safety.shutdown_timeout_ms);
    let now = clock.now();
    fn err<'a>(what: &'static str, name: &'a str) -> impl FnOnce(io::Error) -> OpenError + 'a {
        move |source| OpenError { what, name: name.to_owned(), source }
    }
    Ok(match config.driver {
        DriverKind::Keya => {
            let machine = DriveMachine::new(KeyaProtocol::from_config(config), timing, scale, now);
            let (node, enc) = (config.node_id, config.keya.speed_encoding);
            let port: Box<dyn CanPort + Send> = if config.dry_run {
                Box::new(DryRunPort::new(io::sink()))
            } else {
                match config.transport {
                    Transport::Slcan => Box::new(slcan_port(config).map_err(err("serial port", &config.port))?),
                    Transport::Socketcan => Box::new(
                        super::socketcan::SocketCanPort::open(&config.can_interface)
                            .map_err(err("CAN interface", &config.can_interface))?,
                    ),
                }
            };
            let mut link = KeyaLink::new(port, node, enc);
            if !config.dry_run {
                let c = config.clone();
                link = link.reopen_with(Box::new(move || -> io::Result<Box<dyn CanPort + Send>> {
                    Ok(match c.transport {
                        Transport::Slcan => Box::new(slcan_port(&c)?),
                        Transport::Socketcan => Box::new(super::socketcan::SocketCanPort::open(&c.can_interface)?),
                    })
                }));
            }
            Box::new(Driver::new(machine, link, clock, shutdown))
        }
        DriverKind::Zlac8015d => {
            let machine = DriveMachine::new(ZlacProtocol::from_config(config), timing, scale, now);
            let stream: Box<dyn ByteStream + Send> = if config.dry_run {
                Box::new(DryRunStream::new(io::sink()))
            } else {
                Box::new(port::open_serial(&config.port, config.serial_baud).map_err(err("serial port", &config.port))?)
            };
            let mut link = ZlacLink::new(stream);
            if !config.dry_run {
                let (path, baud) = (config.port.clone(), config.serial_baud);
                link = link.reopen_with(Box::new(move || -> io::Result<Box<dyn ByteStream + Send>> {
                    Ok(Box::new(port::open_serial(&path, baud)?))
                }));
            }
            Box::new(Driver::new(machine, link, clock, shutdown))
        }
    })
}
