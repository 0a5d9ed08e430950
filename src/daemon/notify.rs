//! Notifications to the service manager (the `sd_notify` protocol): one datagram per state change,
//! `KEY=value` text, sent to the unix socket that `NOTIFY_SOCKET` names.
//!
//! The daemon builds one [`Notifier`] at start ([`Notifier::from_env`]; the environment is read
//! there and only there) and shares it (`&self` methods; it is `Send + Sync`). It sends:
//!
//! - `READY=1` ([`Notifier::ready`]) once the devices answer and the frame is set,
//! - `STATUS=…` ([`Notifier::status`]) one line of what it is doing, shown by `systemctl status`,
//! - `WATCHDOG=1` ([`Notifier::watchdog`]) from the control tick while the loop is healthy, at least
//!   every [`Notifier::watchdog_interval`],
//! - `STOPPING=1` ([`Notifier::stopping`]) when it begins to shut down.
//!
//! Outside systemd (no `NOTIFY_SOCKET`) every method does nothing. Sending never blocks (the socket
//! is non-blocking: a full queue is an error like any other) and never panics; a failed send is
//! logged as a warning the first time and at debug level after that, and changes nothing else — a
//! daemon that cannot reach its service manager goes on driving, and a missed `WATCHDOG=1` is the
//! service manager's to act on.
//!
//! The variables are not removed from the environment (that is `unsafe` in edition 2024, and the
//! daemon starts no child processes that could mistake them for their own).

use std::ffi::OsStr;
use std::os::unix::ffi::OsStrExt;
use std::os::unix::net::{SocketAddr, UnixDatagram};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// The service manager's notification socket, or nothing (every method a no-op).
#[derive(Debug)]
pub struct Notifier {
    link: Option<Link>,
    watchdog_timeout: Option<Duration>,
    /// A failed send has been logged as a warning.
    warned: AtomicBool,
}

#[derive(Debug)]
struct Link {
    socket: UnixDatagram,
    addr: SocketAddr,
    /// The address as given, for log lines.
    name: String,
}

impl Notifier {
    /// The notifier the service manager asked for: `NOTIFY_SOCKET` (a path, or `@name` for an
    /// abstract socket), `WATCHDOG_USEC` and `WATCHDOG_PID`. Without `NOTIFY_SOCKET`, a no-op.
    pub fn from_env() -> Self {
        Self::from_vars(
            std::env::var_os("NOTIFY_SOCKET").as_deref(),
            std::env::var_os("WATCHDOG_USEC").as_deref(),
            std::env::var_os("WATCHDOG_PID").as_deref(),
            std::process::id(),
        )
    }

    /// A notifier that sends nothing.
    pub fn disabled() -> Self {
        Notifier { link: None, watchdog_timeout: None, warned: AtomicBool::new(false) }
    }

    /// A notifier sending to the socket at `path` (tests, or a supervisor of one's own), without a
    /// watchdog unless [`Notifier::with_watchdog`] sets one.
    pub fn to_socket(path: impl AsRef<Path>) -> Self {
        let path = path.as_ref();
        let name = path.display().to_string();
        match SocketAddr::from_pathname(path) {
            Ok(addr) => Self::with_link(addr, name, None),
            Err(e) => {
                tracing::warn!("service notifications: bad socket path {name}: {e}; not sending any");
                Self::disabled()
            }
        }
    }

    /// The same notifier, with the watchdog timeout the service manager would have passed.
    pub fn with_watchdog(mut self, timeout: Duration) -> Self {
        self.watchdog_timeout = Some(timeout).filter(|t| !t.is_zero() && self.link.is_some());
        self
    }

    /// [`Notifier::from_env`] on the values given: the environment is process-global, so this is
    /// what the tests call.
    fn from_vars(
        socket: Option<&OsStr>,
        watchdog_usec: Option<&OsStr>,
        watchdog_pid: Option<&OsStr>,
        own_pid: u32,
    ) -> Self {
        let Some(socket) = socket.filter(|s| !s.is_empty()) else {
            return Self::disabled();
        };
        let watchdog_timeout = parse_watchdog(watchdog_usec, watchdog_pid, own_pid);
        let name = socket.to_string_lossy().into_owned();
        let addr = match socket.as_bytes() {
            [b'@', abstract_name @ ..] => abstract_addr(abstract_name),
            [b'/', ..] => SocketAddr::from_pathname(Path::new(socket)),
            _ => Err(std::io::Error::new(
                std::io::ErrorKind::Unsupported,
                "neither an absolute path nor an abstract @name",
            )),
        };
        match addr {
            Ok(addr) => Self::with_link(addr, name, watchdog_timeout),
            Err(e) => {
                tracing::warn!("service notifications: NOTIFY_SOCKET={name}: {e}; not sending any");
                Self::disabled()
            }
        }
    }

    /// A notifier on `addr`; without a socket to send from, a no-op (and no watchdog).
    fn with_link(addr: SocketAddr, name: String, watchdog_timeout: Option<Duration>) -> Self {
        let link = UnixDatagram::unbound().and_then(|socket| {
            socket.set_nonblocking(true)?;
            Ok(socket)
        });
        match link {
            Ok(socket) => {
                Notifier { link: Some(Link { socket, addr, name }), watchdog_timeout, warned: AtomicBool::new(false) }
            }
            Err(e) => {
                tracing::warn!("service notifications: cannot create a socket: {e}; not sending any");
                Self::disabled()
            }
        }
    }

    /// There is a socket to send to (the process runs under a service manager that listens).
    pub fn is_enabled(&self) -> bool {
        self.link.is_some()
    }

    /// `READY=1`: start-up is complete.
    pub fn ready(&self) {
        self.send("READY=1");
    }

    /// `STATUS=text`, one line: line breaks become spaces.
    pub fn status(&self, text: &str) {
        if self.link.is_none() {
            return;
        }
        let line: Vec<&str> = text.split(['\n', '\r']).filter(|part| !part.is_empty()).collect();
        self.send(&format!("STATUS={}", line.join(" ")));
    }

    /// `WATCHDOG=1`: the daemon is alive and well.
    pub fn watchdog(&self) {
        self.send("WATCHDOG=1");
    }

    /// `STOPPING=1`: shutdown has begun.
    pub fn stopping(&self) {
        self.send("STOPPING=1");
    }

    /// The watchdog timeout the service manager enforces (`WATCHDOG_USEC`, when meant for this
    /// process and there is a socket to ping), if any.
    pub fn watchdog_timeout(&self) -> Option<Duration> {
        self.watchdog_timeout
    }

    /// How often to send `WATCHDOG=1` at the latest: half the timeout, the usual period. `None`
    /// when there is no watchdog.
    pub fn watchdog_interval(&self) -> Option<Duration> {
        self.watchdog_timeout.map(|t| t / 2)
    }

    fn send(&self, message: &str) {
        let Some(link) = &self.link else { return };
        if let Err(e) = link.socket.send_to_addr(message.as_bytes(), &link.addr) {
            if self.warned.swap(true, Ordering::Relaxed) {
                tracing::debug!("service notification {message:?} to {}: {e}", link.name);
            } else {
                tracing::warn!(
                    "service notification {message:?} to {}: {e} (further failures are logged at debug level)",
                    link.name
                );
            }
        }
    }
}

/// `WATCHDOG_USEC` when `WATCHDOG_PID` is unset or this process's: a positive number of
/// microseconds (sd_watchdog_enabled(3)).
fn parse_watchdog(usec: Option<&OsStr>, pid: Option<&OsStr>, own_pid: u32) -> Option<Duration> {
    let usec = usec?.to_str();
    let Some(usec) = usec.and_then(|u| u.trim().parse::<u64>().ok()).filter(|&u| u > 0) else {
        tracing::warn!("service notifications: WATCHDOG_USEC={usec:?} is not a positive number; no watchdog");
        return None;
    };
    if let Some(pid) = pid {
        match pid.to_str().and_then(|p| p.trim().parse::<u32>().ok()) {
            Some(p) if p == own_pid => {}
            Some(_) => return None, // the watchdog is another process's
            None => {
                tracing::warn!("service notifications: WATCHDOG_PID={pid:?} is not a process id; no watchdog");
                return None;
            }
        }
    }
    Some(Duration::from_micros(usec))
}

#[cfg(target_os = "linux")]
fn abstract_addr(name: &[u8]) -> std::io::Result<SocketAddr> {
    use std::os::linux::net::SocketAddrExt;
    SocketAddr::from_abstract_name(name)
}

#[cfg(not(target_os = "linux"))]
fn abstract_addr(_name: &[u8]) -> std::io::Result<SocketAddr> {
    Err(std::io::Error::new(std::io::ErrorKind::Unsupported, "abstract sockets are Linux only"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::mpsc;

    /// A socket standing in for the service manager's, in a fresh directory.
    fn manager() -> (tempfile::TempDir, std::path::PathBuf, UnixDatagram) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("notify");
        let socket = UnixDatagram::bind(&path).unwrap();
        socket.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        (dir, path, socket)
    }

    fn next(socket: &UnixDatagram) -> String {
        let mut buf = [0u8; 4096];
        let n = socket.recv(&mut buf).unwrap();
        String::from_utf8(buf[..n].to_vec()).unwrap()
    }

    fn os(s: &str) -> Option<&OsStr> {
        Some(OsStr::new(s))
    }

    #[test]
    fn each_method_sends_its_datagram() {
        let (_dir, path, manager) = manager();
        let n = Notifier::to_socket(&path);
        assert!(n.is_enabled());
        n.ready();
        assert_eq!(next(&manager), "READY=1");
        n.status("following row 3, RTK fixed, pose from fused");
        assert_eq!(next(&manager), "STATUS=following row 3, RTK fixed, pose from fused");
        n.watchdog();
        assert_eq!(next(&manager), "WATCHDOG=1");
        n.stopping();
        assert_eq!(next(&manager), "STOPPING=1");
    }

    #[test]
    fn status_is_one_line() {
        let (_dir, path, manager) = manager();
        let n = Notifier::to_socket(&path);
        n.status("waiting for\nRTK fixed\r\n(float)\n");
        assert_eq!(next(&manager), "STATUS=waiting for RTK fixed (float)");
        n.status("");
        assert_eq!(next(&manager), "STATUS=");
    }

    #[test]
    fn notify_socket_as_a_path_and_as_an_abstract_name() {
        let (_dir, path, manager) = manager();
        let n = Notifier::from_vars(Some(path.as_os_str()), None, None, 1);
        n.ready();
        assert_eq!(next(&manager), "READY=1");

        let name = format!("orchard-nav-notify-test-{}", std::process::id());
        let addr = abstract_addr(name.as_bytes()).unwrap();
        let manager = UnixDatagram::bind_addr(&addr).unwrap();
        manager.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        let n = Notifier::from_vars(os(&format!("@{name}")), None, None, 1);
        assert!(n.is_enabled());
        n.watchdog();
        assert_eq!(next(&manager), "WATCHDOG=1");
    }

    #[test]
    fn without_a_usable_socket_it_is_a_no_op() {
        for socket in [None, os(""), os("relative/notify"), os("vsock:2:1234")] {
            let n = Notifier::from_vars(socket, None, None, 1);
            assert!(!n.is_enabled(), "{socket:?}");
            n.ready();
            n.status("x");
            n.watchdog();
            n.stopping();
            assert_eq!(n.watchdog_interval(), None);
            assert!(!n.warned.load(Ordering::Relaxed), "a no-op notifier has nothing to warn about");
        }
        assert!(!Notifier::disabled().is_enabled());
    }

    #[test]
    fn a_missing_socket_is_warned_about_once_and_never_panics() {
        let dir = tempfile::tempdir().unwrap();
        let n = Notifier::to_socket(dir.path().join("nobody-listens"));
        assert!(n.is_enabled());
        n.ready();
        assert!(n.warned.load(Ordering::Relaxed));
        for _ in 0..3 {
            n.watchdog();
        }
        assert!(n.warned.load(Ordering::Relaxed));
    }

    #[test]
    fn a_manager_that_does_not_read_never_blocks_the_sender() {
        let (_dir, path, manager) = manager();
        let n = Notifier::to_socket(&path);
        let (done_tx, done_rx) = mpsc::channel();
        let sender = std::thread::spawn(move || {
            // far more than the receive queue holds
            for _ in 0..10_000 {
                n.watchdog();
            }
            done_tx.send(n.warned.load(Ordering::Relaxed)).unwrap();
        });
        let warned = done_rx.recv_timeout(Duration::from_secs(10)).expect("sending blocked");
        sender.join().unwrap();
        assert!(warned, "the full queue was noticed");
        assert_eq!(next(&manager), "WATCHDOG=1", "the first datagrams arrived");
    }

    #[test]
    fn the_watchdog_interval_is_half_the_timeout_for_this_process_only() {
        let parse = |usec: Option<&str>, pid: Option<&str>| {
            let socket = os("/run/orchard-nav-test/notify"); // parsed, never sent to
            Notifier::from_vars(socket, usec.map(OsStr::new), pid.map(OsStr::new), 4242).watchdog_interval()
        };
        assert_eq!(parse(Some("2000000"), None), Some(Duration::from_secs(1)));
        assert_eq!(parse(Some("2000000"), Some("4242")), Some(Duration::from_secs(1)));
        assert_eq!(parse(Some("500001"), None), Some(Duration::from_nanos(250_000_500)));
        assert_eq!(parse(Some("2000000"), Some("17")), None, "another process's watchdog");
        assert_eq!(parse(Some("2000000"), Some("main")), None);
        assert_eq!(parse(Some("0"), None), None);
        assert_eq!(parse(Some("-1"), None), None);
        assert_eq!(parse(Some("2s"), None), None);
        assert_eq!(parse(None, Some("4242")), None);
        assert_eq!(parse(None, None), None);

        let n = Notifier::from_vars(os("/run/orchard-nav-test/notify"), os("3000000"), None, 1);
        assert_eq!(n.watchdog_timeout(), Some(Duration::from_secs(3)));
        let n = Notifier::from_vars(None, os("3000000"), None, 1);
        assert_eq!(n.watchdog_timeout(), None, "no socket, nothing to ping");

        let (_dir, path, _manager) = manager();
        let n = Notifier::to_socket(&path).with_watchdog(Duration::from_secs(2));
        assert_eq!(n.watchdog_interval(), Some(Duration::from_secs(1)));
        assert_eq!(Notifier::to_socket(&path).with_watchdog(Duration::ZERO).watchdog_interval(), None);
    }
}
