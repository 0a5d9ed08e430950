//! The GNSS serial reader through its real serial code, on a pseudo-terminal: a recorded log written
//! into the master end comes out as fixes; unplugging the adapter (closing the master) and plugging
//! a new one in (the udev-style symlink now points at a new terminal) is survived and counted.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use nix::pty::openpty;
use orchard_nav::gnss::GnssConfig;
use orchard_nav::gnss::reader::{ReaderStats, SerialOpener, run};
use orchard_nav::msg::{FixQuality, GnssFix, STATUS_GBAS_FIX};
use orchard_nav::time::SystemClock;
use std::fs::File;
use std::io::Write;
use std::os::fd::OwnedFd;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// A new pseudo-terminal; the symlink `link` points at its slave end. Returns the master end as a
/// file and the slave end (held open so that the terminal survives until the test drops it).
fn plug(link: &Path) -> (File, OwnedFd) {
    let pty = openpty(None, None).unwrap();
    let slave_path = nix::unistd::ttyname(&pty.slave).unwrap();
    let _ = std::fs::remove_file(link);
    std::os::unix::fs::symlink(&slave_path, link).unwrap();
    (File::from(pty.master), pty.slave)
}

fn wait_for(what: &str, timeout: Duration, mut cond: impl FnMut() -> bool) {
    let start = Instant::now();
    while !cond() {
        assert!(start.elapsed() < timeout, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(10));
    }
}

#[test]
fn a_recorded_log_through_a_pseudo_terminal_becomes_fixes_and_unplugging_is_survived() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("orchard-gnss");
    let (mut master, slave) = plug(&link);

    let config = GnssConfig { port: link.display().to_string(), reconnect_period_ms: 100, ..GnssConfig::default() };
    let stop = Arc::new(AtomicBool::new(false));
    let stats = Arc::new(ReaderStats::default());
    let fixes: Arc<Mutex<Vec<GnssFix>>> = Arc::default();
    let reader = {
        let (config, stop, stats, fixes) = (config.clone(), stop.clone(), stats.clone(), fixes.clone());
        std::thread::spawn(move || {
            let clock = SystemClock::new();
            run(SerialOpener::from_config(&config), &config, &clock, &stop, &stats, |f| fixes.lock().unwrap().push(f));
        })
    };
    wait_for("the port to open", Duration::from_secs(5), || stats.opens.load(Ordering::Relaxed) == 1);

    let log = std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/gnss/nmea.log")).unwrap();
    for chunk in log.chunks(97) {
        master.write_all(chunk).unwrap();
    }
    master.flush().unwrap();
    wait_for("120 fixes", Duration::from_secs(10), || fixes.lock().unwrap().len() == 120);
    {
        let fixes = fixes.lock().unwrap();
        assert!(fixes.iter().all(|f| f.quality == FixQuality::RtkFixed && f.status == STATUS_GBAS_FIX));
        let first = fixes[0].position.unwrap();
        assert!((first.lat_deg - (48.0 + 46.400_866_6 / 60.0)).abs() < 1e-12);
        // stamped at receive time, in order
        assert!(fixes.windows(2).all(|w| w[0].stamp <= w[1].stamp));
    }
    assert_eq!(stats.bytes.load(Ordering::Relaxed), log.len() as u64);
    assert_eq!(stats.decode_errors.load(Ordering::Relaxed), 0);

    // unplug: the terminal goes away, the reader notices and keeps trying
    drop(master);
    drop(slave);
    wait_for("the read error", Duration::from_secs(5), || {
        stats.read_errors.load(Ordering::Relaxed) + stats.open_failures.load(Ordering::Relaxed) > 0
    });
    std::thread::sleep(Duration::from_millis(300));
    assert!(!reader.is_finished(), "the reader must never end on its own");

    // plug a new adapter in under the same name
    let (mut master, _slave) = plug(&link);
    wait_for("the reconnect", Duration::from_secs(5), || stats.reconnects.load(Ordering::Relaxed) >= 1);
    let line = log.split(|b| *b == b'\n').take(4).flat_map(|l| l.iter().copied().chain([b'\n'])).collect::<Vec<_>>();
    master.write_all(&line).unwrap();
    wait_for("fixes after the reconnect", Duration::from_secs(5), || fixes.lock().unwrap().len() >= 122);

    stop.store(true, Ordering::Relaxed);
    let start = Instant::now();
    reader.join().unwrap();
    assert!(start.elapsed() < Duration::from_secs(2), "stop must end the reader promptly");
}
