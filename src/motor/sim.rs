//! The motor driver's twin served to the daemon: the serving loops that move bytes between a stream
//! (the master side of a pseudo-terminal, a CAN port) and a twin of [`super::twin`], and
//! [`spawn_keya_pty`] / [`spawn_zlac_pty`], which run one on a thread of its own behind a fresh
//! pseudo-terminal that the daemon opens as its USB–CAN adapter or RS-485 port (`orchard-nav
//! sim-vehicle`, the tests). The twins decide; this file only moves their bytes, on the clock it is
//! given, and drops what a host leaves unread.

use std::io;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::MotorConfig;
use super::can::{CanPort, Incoming};
use super::port::{ByteStream, read_until};
use super::slcan::{self, Bitrate};
use super::twin::{KeyaTwin, SlcanAdapter, ZlacTwin};
use crate::time::{Clock, Stamp};

/// How long a write to the host may wait for room before the rest of the answer is dropped.
const WRITE_WAIT: Duration = Duration::from_millis(5);

/// Writes what the host has room for within [`WRITE_WAIT`]; returns the bytes that did not fit. A
/// host that does not read must not stop the twin: a real adapter drops what its host leaves unread.
fn write_or_drop<S: ByteStream>(stream: &mut S, mut bytes: &[u8]) -> io::Result<usize> {
    let deadline = Instant::now() + WRITE_WAIT;
    while !bytes.is_empty() {
        match stream.write(bytes) {
            Ok(0) => break,
            Ok(n) => bytes = bytes.get(n..).unwrap_or_default(),
            Err(e) if matches!(e.kind(), io::ErrorKind::TimedOut | io::ErrorKind::WouldBlock) => {}
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            // the host's end closed: nobody to answer
            Err(e) if e.raw_os_error() == Some(nix::libc::EIO) => break,
            Err(e) => return Err(e),
        }
        if Instant::now() >= deadline {
            break;
        }
    }
    Ok(bytes.len())
}

/// Reads `stream` in 5 ms slices until `stop`; each slice's bytes (maybe none) and the time go to
/// `step`, and what it writes into the buffer goes back on the stream, as far as the host reads it
/// (the rest is handed to `dropped`).
fn serve_byte_stream<S: ByteStream>(
    mut stream: S,
    clock: &dyn Clock,
    stop: &AtomicBool,
    mut step: impl FnMut(Stamp, &[u8], &mut Vec<u8>),
    mut dropped: impl FnMut(usize),
) -> io::Result<()> {
    let mut buf = [0u8; 512];
    let mut out = Vec::with_capacity(512);
    while !stop.load(Ordering::Acquire) {
        let n = match read_until(&mut stream, &mut buf, Instant::now() + Duration::from_millis(5)) {
            Ok(n) => n,
            // the daemon closed its end of the pseudo-terminal: wait for it to open again
            Err(e) if e.raw_os_error() == Some(nix::libc::EIO) => {
                std::thread::sleep(Duration::from_millis(5));
                0
            }
            Err(e) => return Err(e),
        };
        out.clear();
        step(clock.now(), buf.get(..n).unwrap_or(&[]), &mut out);
        if !out.is_empty() {
            let left = write_or_drop(&mut stream, &out)?;
            if left > 0 {
                dropped(left);
            }
        }
    }
    Ok(())
}

/// Serves a KEYA twin behind an SLCAN adapter on `stream` until `stop`.
pub fn serve_keya_slcan<S: ByteStream>(
    stream: S,
    twin: &Mutex<KeyaTwin>,
    adapter: &mut SlcanAdapter,
    clock: &dyn Clock,
    stop: &AtomicBool,
) -> io::Result<()> {
    serve_byte_stream(
        stream,
        clock,
        stop,
        |now, bytes, out| {
            let mut t = lock(twin);
            adapter.on_bytes(now, bytes, &mut t, out);
            adapter.tick(now, &mut t, out);
        },
        |n| lock(twin).note_dropped(n),
    )
}

/// Serves a KEYA twin on a CAN port (SocketCAN) until `stop`.
pub fn serve_keya_can<P: CanPort>(
    mut port: P,
    twin: &Mutex<KeyaTwin>,
    clock: &dyn Clock,
    stop: &AtomicBool,
) -> io::Result<()> {
    let mut out = Vec::new();
    while !stop.load(Ordering::Acquire) {
        out.clear();
        let got = port.recv(Duration::from_millis(5))?;
        {
            let mut t = lock(twin);
            let now = clock.now();
            if let Incoming::Message(frame) = got {
                t.on_frame(now, &frame, &mut out);
            }
            t.tick(now, &mut out);
        }
        for frame in &out {
            port.send(frame)?;
        }
    }
    Ok(())
}

/// Serves a ZLAC8015D twin on `stream` until `stop`.
pub fn serve_zlac<S: ByteStream>(
    stream: S,
    twin: &Mutex<ZlacTwin>,
    clock: &dyn Clock,
    stop: &AtomicBool,
) -> io::Result<()> {
    serve_byte_stream(
        stream,
        clock,
        stop,
        |now, bytes, out| {
            let mut t = lock(twin);
            t.on_bytes(now, bytes, out);
            t.tick(now);
        },
        |n| lock(twin).note_dropped(n),
    )
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// A twin running on its own thread on the master side of a pseudo-terminal.
pub struct TwinHandle<T> {
    twin: Arc<Mutex<T>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<io::Result<()>>>,
    path: String,
    /// Held open so that the master never sees a hang-up while the daemon reopens the port.
    _slave: serialport::TTYPort,
}

impl<T> TwinHandle<T> {
    /// The device path to give the daemon as its `[motor] port`.
    pub fn path(&self) -> &str {
        &self.path
    }

    /// Runs `f` on the twin (inject a fault, fall silent, read the report).
    pub fn with<R>(&self, f: impl FnOnce(&mut T) -> R) -> R {
        f(&mut lock(&self.twin))
    }

    /// `Ok` while the twin's I/O thread runs; once it has ended (an I/O error, a panic), the reason.
    pub fn check(&mut self) -> io::Result<()> {
        if self.thread.as_ref().is_some_and(|t| !t.is_finished()) {
            return Ok(());
        }
        let why = match self.thread.take().map(JoinHandle::join) {
            Some(Ok(Ok(()))) => "it stopped".to_owned(),
            Some(Ok(Err(e))) => e.to_string(),
            Some(Err(_)) => "it panicked".to_owned(),
            None => "it had ended before".to_owned(),
        };
        Err(io::Error::other(format!("the motor twin's I/O thread has ended: {why}")))
    }

    /// Stops the thread and returns how it ended.
    pub fn stop(mut self) -> io::Result<()> {
        self.halt()
    }

    fn halt(&mut self) -> io::Result<()> {
        self.stop.store(true, Ordering::Release);
        match self.thread.take().map(JoinHandle::join) {
            Some(Ok(result)) => result,
            Some(Err(_)) => Err(io::Error::other("motor twin thread panicked")),
            None => Ok(()),
        }
    }
}

impl<T> Drop for TwinHandle<T> {
    fn drop(&mut self) {
        let _ = self.halt();
    }
}

fn pty() -> io::Result<(serialport::TTYPort, serialport::TTYPort, String)> {
    let (master, slave) = serialport::TTYPort::pair().map_err(io::Error::from)?;
    let path =
        serialport::SerialPort::name(&slave).ok_or_else(|| io::Error::other("pseudo-terminal without a name"))?;
    Ok((master, slave, path))
}

/// Starts a KEYA twin behind an SLCAN adapter on a new pseudo-terminal; the adapter's bus runs at
/// `[motor] can_bitrate_kbps`.
pub fn spawn_keya_pty(config: &MotorConfig, clock: Arc<dyn Clock>) -> io::Result<TwinHandle<KeyaTwin>> {
    let (master, slave, path) = pty()?;
    let twin = Arc::new(Mutex::new(KeyaTwin::new(config)));
    let stop = Arc::new(AtomicBool::new(false));
    let bus = slcan::Bitrate::from_kbps(config.can_bitrate_kbps).unwrap_or(Bitrate::K500);
    let (t, s) = (twin.clone(), stop.clone());
    let thread = std::thread::Builder::new().name("motor-twin".into()).spawn(move || {
        let mut adapter = SlcanAdapter::new(bus);
        serve_keya_slcan(master, &t, &mut adapter, clock.as_ref(), &s)
    })?;
    Ok(TwinHandle { twin, stop, thread: Some(thread), path, _slave: slave })
}

/// Starts a ZLAC8015D twin on a new pseudo-terminal.
pub fn spawn_zlac_pty(config: &MotorConfig, clock: Arc<dyn Clock>) -> io::Result<TwinHandle<ZlacTwin>> {
    let (master, slave, path) = pty()?;
    let twin = Arc::new(Mutex::new(ZlacTwin::new(config)));
    let stop = Arc::new(AtomicBool::new(false));
    let (t, s) = (twin.clone(), stop.clone());
    let thread = std::thread::Builder::new()
        .name("motor-twin".into())
        .spawn(move || serve_zlac(master, &t, clock.as_ref(), &s))?;
    Ok(TwinHandle { twin, stop, thread: Some(thread), path, _slave: slave })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_twin_whose_io_thread_ended_says_so_and_why() {
        // the live loop asks every step and ends the run with this error (sim::live::run_live)
        let (_master, slave, path) = pty().unwrap();
        let thread = std::thread::spawn(|| Err(io::Error::other("write to the host failed")));
        let mut handle = TwinHandle {
            twin: Arc::new(Mutex::new(KeyaTwin::new(&MotorConfig::default()))),
            stop: Arc::new(AtomicBool::new(false)),
            thread: Some(thread),
            path,
            _slave: slave,
        };
        while handle.thread.as_ref().is_some_and(|t| !t.is_finished()) {
            std::thread::yield_now();
        }
        let e = handle.check().unwrap_err().to_string();
        assert!(e.contains("I/O thread has ended") && e.contains("write to the host failed"), "{e}");
        assert!(handle.check().is_err(), "and stays ended");
    }
}
