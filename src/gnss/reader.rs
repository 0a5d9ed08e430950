//! The receiver's serial adapter: open the port, read, stamp each chunk at receive time (the port as
//! a [`ByteSource`], [`SerialSource`]), decode, hand each fix to the caller. On a read error or an
//! unplugged adapter it logs, waits `reconnect_period_ms`, reopens, and counts; it returns only when
//! told to stop.
//!
//! Generic over [`PortOpener`] so that tests open a pseudo-terminal through the same serial code.
//! When an epoch is complete is the decoder's decision ([`GnssDecoder::poll`], time as input): the
//! reader reads with a short timeout and hands the decoder the time after every read, so the last
//! fix of a burst leaves `epoch_gap_ms` after its last byte, as it does when a recording is replayed.

use std::io::{ErrorKind, Read};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use super::config::{GnssConfig, Parity};
use super::decoder::GnssDecoder;
use super::source::{ByteSource, Chunk, feed_chunk};
use crate::msg::GnssFix;
use crate::record::RecordError;
use crate::time::Clock;

/// Opens the byte source, again after each failure.
pub trait PortOpener {
    type Port: Read;
    fn open(&mut self) -> std::io::Result<Self::Port>;
    /// What to call it in logs.
    fn name(&self) -> String;
}

/// A serial port (or pseudo-terminal) by path, 8 data bits, 1 stop bit.
#[derive(Debug, Clone)]
pub struct SerialOpener {
    pub path: String,
    pub baud: u32,
    pub parity: Parity,
    /// Read timeout: how late the decoder may learn that the line has gone quiet.
    pub read_timeout: Duration,
}

impl SerialOpener {
    pub fn from_config(c: &GnssConfig) -> Self {
        // half the quiet gap: a flush is at most that late
        let read_timeout = Duration::from_millis((c.epoch_gap_ms / 2).max(2));
        SerialOpener { path: c.port.clone(), baud: c.baud, parity: c.parity, read_timeout }
    }
}

impl PortOpener for SerialOpener {
    type Port = Box<dyn serialport::SerialPort>;

    fn open(&mut self) -> std::io::Result<Self::Port> {
        let parity = match self.parity {
            Parity::None => serialport::Parity::None,
            Parity::Even => serialport::Parity::Even,
            Parity::Odd => serialport::Parity::Odd,
        };
        serialport::new(&self.path, self.baud)
            .data_bits(serialport::DataBits::Eight)
            .stop_bits(serialport::StopBits::One)
            .flow_control(serialport::FlowControl::None)
            .parity(parity)
            .timeout(self.read_timeout)
            .open()
            .map_err(std::io::Error::from)
    }

    fn name(&self) -> String {
        self.path.clone()
    }
}

/// Counters, readable from other threads while the reader runs.
#[derive(Debug, Default)]
pub struct ReaderStats {
    pub bytes: AtomicU64,
    pub fixes: AtomicU64,
    pub opens: AtomicU64,
    pub open_failures: AtomicU64,
    pub read_errors: AtomicU64,
    /// Times the port was reopened after having been open.
    pub reconnects: AtomicU64,
    /// Frames rejected by the framer or the parsers.
    pub decode_errors: AtomicU64,
}

/// Sleeps `total` in short steps, returning early when `stop` is set.
fn nap(total: Duration, stop: &AtomicBool) {
    let step = Duration::from_millis(20);
    let mut left = total;
    while !stop.load(Ordering::Relaxed) && !left.is_zero() {
        let d = left.min(step);
        std::thread::sleep(d);
        left = left.saturating_sub(d);
    }
}

/// The port as a [`ByteSource`]: bytes stamped at receive, a quiet line when a read times out, the
/// end of a stream when the port fails or is unplugged — after which it waits
/// `reconnect_period_ms` and opens the port again. Its stream never ends for good until `stop`.
pub struct SerialSource<'a, O: PortOpener> {
    opener: O,
    port: Option<O::Port>,
    reconnect: Duration,
    clock: &'a dyn Clock,
    stop: &'a AtomicBool,
    stats: &'a ReaderStats,
    was_open: bool,
    buf: Vec<u8>,
}

impl<'a, O: PortOpener> SerialSource<'a, O> {
    pub fn new(
        opener: O,
        config: &GnssConfig,
        clock: &'a dyn Clock,
        stop: &'a AtomicBool,
        stats: &'a ReaderStats,
    ) -> SerialSource<'a, O> {
        SerialSource {
            opener,
            port: None,
            reconnect: Duration::from_millis(config.reconnect_period_ms),
            clock,
            stop,
            stats,
            was_open: false,
            buf: vec![0u8; 4096],
        }
    }

    fn open(&mut self) -> Option<()> {
        if self.port.is_some() {
            return Some(());
        }
        match self.opener.open() {
            Ok(p) => {
                self.stats.opens.fetch_add(1, Ordering::Relaxed);
                if self.was_open {
                    self.stats.reconnects.fetch_add(1, Ordering::Relaxed);
                }
                self.was_open = true;
                tracing::info!("GNSS receiver {}: open", self.opener.name());
                self.port = Some(p);
                Some(())
            }
            Err(e) => {
                if self.stats.open_failures.fetch_add(1, Ordering::Relaxed).is_multiple_of(20) {
                    let (name, r) = (self.opener.name(), self.reconnect);
                    tracing::warn!("GNSS receiver {name}: cannot open: {e}; retrying every {r:?}");
                }
                nap(self.reconnect, self.stop);
                None
            }
        }
    }

    /// The port closed: the stream ends here, and the port is reopened after the reconnect period.
    fn close(&mut self) -> Chunk {
        self.port = None;
        let end = Chunk::End(self.clock.now());
        nap(self.reconnect, self.stop);
        end
    }
}

impl<O: PortOpener> ByteSource for SerialSource<'_, O> {
    fn next_chunk(&mut self) -> Result<Chunk, RecordError> {
        if self.stop.load(Ordering::Relaxed) || self.open().is_none() {
            return Ok(Chunk::Quiet(self.clock.now()));
        }
        let Some(port) = self.port.as_mut() else { return Ok(Chunk::Quiet(self.clock.now())) };
        Ok(match port.read(&mut self.buf) {
            Ok(0) => {
                tracing::warn!("GNSS receiver {}: end of stream", self.opener.name());
                self.close()
            }
            Ok(n) => {
                self.stats.bytes.fetch_add(n as u64, Ordering::Relaxed);
                Chunk::Bytes(self.clock.now(), self.buf.get(..n).unwrap_or_default().to_vec())
            }
            Err(e) if e.kind() == ErrorKind::TimedOut || e.kind() == ErrorKind::WouldBlock => {
                Chunk::Quiet(self.clock.now())
            }
            Err(e) if e.kind() == ErrorKind::Interrupted => Chunk::Quiet(self.clock.now()),
            Err(e) => {
                self.stats.read_errors.fetch_add(1, Ordering::Relaxed);
                tracing::warn!("GNSS receiver {}: read error: {e}; reopening", self.opener.name());
                self.close()
            }
        })
    }
}

/// Runs until `stop` is set. Each fix goes to `on_fix` as soon as its epoch completes.
pub fn run<O: PortOpener>(
    opener: O,
    config: &GnssConfig,
    clock: &dyn Clock,
    stop: &AtomicBool,
    stats: &Arc<ReaderStats>,
    mut on_fix: impl FnMut(GnssFix),
) {
    let mut decoder = GnssDecoder::new(config);
    let mut source = SerialSource::new(opener, config, clock, stop, stats);
    let mut emit = |f: GnssFix| {
        stats.fixes.fetch_add(1, Ordering::Relaxed);
        on_fix(f)
    };
    while !stop.load(Ordering::Relaxed) {
        // the serial source's errors are counted and survived, never returned
        if let Ok(chunk) = source.next_chunk() {
            feed_chunk(&mut decoder, &chunk, &mut emit);
        }
        stats.decode_errors.store(decoder.counts.error_total(), Ordering::Relaxed);
    }
    feed_chunk(&mut decoder, &Chunk::End(clock.now()), &mut emit);
}
