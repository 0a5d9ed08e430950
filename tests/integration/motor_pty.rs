//! End to end through a pseudo-terminal: the daemon's driver opens the slave side of a pty as its
//! USB–CAN adapter (serialport, SLCAN, the KEYA codec), the twin serves the master side on its own
//! thread (the same codecs, answering like the driver), both on the system clock. This is what
//! `orchard-nav sim-vehicle` and the simulator do. Timeouts are generous: the machine is shared.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use orchard_nav::motor::can::{CanPort, Incoming};
use orchard_nav::motor::driver::{self, Driver, MotorDrive};
use orchard_nav::motor::keya::DualFaults;
use orchard_nav::motor::link::KeyaLink;
use orchard_nav::motor::machine::{DriveMachine, Timing};
use orchard_nav::motor::port::{DryRunPort, SlcanPort};
use orchard_nav::motor::protocol::KeyaProtocol;
use orchard_nav::motor::sim;
use orchard_nav::motor::twin::{KeyaTwin, TwinReport};
use orchard_nav::motor::zlac8015d::ZlacFaults;
use orchard_nav::motor::{DriverKind, MotorConfig, Side, SpeedScale};
use orchard_nav::msg::DrivePhase;
use orchard_nav::msg::TrackSpeeds;
use orchard_nav::time::{Clock, SystemClock};
use std::io::Write;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

const FORWARD: TrackSpeeds = TrackSpeeds { left_mps: 0.4, right_mps: 0.25 };

fn clock() -> Arc<dyn Clock> {
    Arc::new(SystemClock::new())
}

fn close(a: TrackSpeeds, b: TrackSpeeds, tol: f64) -> bool {
    (a.left_mps - b.left_mps).abs() < tol && (a.right_mps - b.right_mps).abs() < tol
}

/// Turns the drive, with a fresh command every turn when `command` is set, until `done` or `limit`;
/// returns how long it took.
fn turn_until(
    drive: &mut dyn MotorDrive,
    clock: &dyn Clock,
    command: Option<TrackSpeeds>,
    limit: Duration,
    mut done: impl FnMut(&dyn MotorDrive) -> bool,
) -> Option<Duration> {
    let start = Instant::now();
    while start.elapsed() < limit {
        if let Some(c) = command {
            drive.set_command(c, clock.now());
        }
        drive.turn(Duration::from_millis(5));
        if done(drive) {
            return Some(start.elapsed());
        }
    }
    None
}

fn keya_config(path: &str) -> MotorConfig {
    MotorConfig { port: path.to_owned(), ..MotorConfig::default() }
}

#[test]
fn the_daemon_drives_the_keya_twin_over_slcan_through_a_pseudo_terminal() {
    let clock = clock();
    let twin = sim::spawn_keya_pty(&MotorConfig::default(), clock.clone()).unwrap();
    let config = keya_config(twin.path());
    let mut drive = driver::open(&config, clock.clone()).unwrap();
    let report = || twin.with(|t| t.report());

    // enable, then the commanded speeds reach the twin, mirror, gear and radius undone
    let moving = turn_until(drive.as_mut(), clock.as_ref(), Some(FORWARD), Duration::from_secs(5), |_| {
        close(report().tracks, FORWARD, 2e-4)
    });
    let moving = moving.expect("the twin never reported the commanded speeds");
    println!("pty/SLCAN: enabled and moving {} ms after opening the port", moving.as_millis());
    let s = drive.status();
    assert_eq!(s.phase, DrivePhase::Running);
    assert_eq!(report().enabled, [true, true]);
    turn_until(drive.as_mut(), clock.as_ref(), Some(FORWARD), Duration::from_millis(500), |_| false);
    let s = drive.status();
    assert!(s.counters.replies > 10 && s.counters.decode_errors == 0, "{:?}", s.counters);
    assert!(s.telemetry.track_mps[0].is_some_and(|v| (v - FORWARD.left_mps).abs() < 0.01), "{:?}", s.telemetry);

    // a fault on the right channel stops both tracks
    twin.with(|t| t.inject_fault(Side::Right, DualFaults::UNDER_VOLTAGE));
    let t = turn_until(drive.as_mut(), clock.as_ref(), Some(FORWARD), Duration::from_secs(2), |d| {
        d.status().phase == DrivePhase::Faulted && report().enabled == [false, false]
    });
    println!("pty/SLCAN: fault seen and both channels disabled in {} ms", t.expect("no fault").as_millis());
    assert_eq!(report().tracks, TrackSpeeds::ZERO);

    // cleared: re-enabled after a second of clean reports
    twin.with(|t| t.clear_faults());
    let t = turn_until(drive.as_mut(), clock.as_ref(), Some(FORWARD), Duration::from_secs(5), |_| {
        close(report().tracks, FORWARD, 2e-4)
    });
    println!("pty/SLCAN: re-enabled {} ms after the fault cleared", t.expect("not re-enabled").as_millis());

    // the twin falls silent: a communication loss, zero and disable sent blindly (and heard)
    twin.with(|t| t.set_silent(true));
    let t = turn_until(drive.as_mut(), clock.as_ref(), Some(FORWARD), Duration::from_secs(3), |d| {
        d.status().phase == DrivePhase::CommLost
    });
    println!("pty/SLCAN: communication loss detected in {} ms", t.expect("no comm loss").as_millis());
    turn_until(drive.as_mut(), clock.as_ref(), Some(FORWARD), Duration::from_secs(2), |_| {
        report().tracks == TrackSpeeds::ZERO
    })
    .expect("the twin kept moving");
    twin.with(|t| t.set_silent(false));
    turn_until(drive.as_mut(), clock.as_ref(), Some(FORWARD), Duration::from_secs(5), |_| {
        close(report().tracks, FORWARD, 2e-4)
    })
    .expect("no recovery after the comm loss");

    // shutdown: zero, disable, confirmed
    let last = drive.shutdown();
    assert_eq!(last.phase, DrivePhase::Stopped);
    assert_eq!(report().enabled, [false, false]);
    assert_eq!(report().tracks, TrackSpeeds::ZERO);
    let c = last.counters;
    assert_eq!((c.faults_seen, c.comm_losses, c.reenables), (1, 1, 2), "{c:?}");
    assert_eq!(report().counters.watchdog_trips, 0, "the twin's watchdog never had to act");
    twin.stop().unwrap();
}

#[test]
fn dropping_the_driver_stops_the_twin() {
    let clock = clock();
    let twin = sim::spawn_keya_pty(&MotorConfig::default(), clock.clone()).unwrap();
    let mut drive = driver::open(&keya_config(twin.path()), clock.clone()).unwrap();
    turn_until(drive.as_mut(), clock.as_ref(), Some(FORWARD), Duration::from_secs(5), |_| {
        twin.with(|t| t.report()).tracks != TrackSpeeds::ZERO
    })
    .expect("never moved");
    drop(drive);
    let start = Instant::now();
    let mut r: TwinReport = twin.with(|t| t.report());
    while r.enabled != [false, false] && start.elapsed() < Duration::from_secs(2) {
        std::thread::sleep(Duration::from_millis(5));
        r = twin.with(|t| t.report());
    }
    println!("pty/SLCAN: Drop stopped the twin in {} ms", start.elapsed().as_millis());
    assert_eq!((r.enabled, r.tracks), ([false, false], TrackSpeeds::ZERO));
    assert_eq!(r.counters.watchdog_trips, 0, "stopped by Drop, not by the watchdog");
}

#[test]
fn a_stale_command_stops_the_tracks_over_the_pty() {
    let clock = clock();
    let twin = sim::spawn_keya_pty(&MotorConfig::default(), clock.clone()).unwrap();
    let mut drive = driver::open(&keya_config(twin.path()), clock.clone()).unwrap();
    turn_until(drive.as_mut(), clock.as_ref(), Some(FORWARD), Duration::from_secs(5), |_| {
        close(twin.with(|t| t.report()).tracks, FORWARD, 2e-4)
    })
    .expect("never moved");
    let stale = turn_until(drive.as_mut(), clock.as_ref(), None, Duration::from_secs(3), |_| {
        twin.with(|t| t.report()).tracks == TrackSpeeds::ZERO
    })
    .expect("kept moving on a stale command");
    println!("pty/SLCAN: tracks at zero {} ms after the last command (timeout 600 ms)", stale.as_millis());
    assert!(stale >= Duration::from_millis(550), "{stale:?}");
    assert_eq!(twin.with(|t| t.report()).enabled, [true, true], "held, not disabled");
    assert_eq!(drive.status().counters.stale_commands, 1);
}

#[test]
fn a_bus_at_another_bit_rate_never_moves_and_is_a_comm_loss() {
    let clock = clock();
    let twin_config = MotorConfig { can_bitrate_kbps: 250, ..MotorConfig::default() };
    let twin = sim::spawn_keya_pty(&twin_config, clock.clone()).unwrap();
    let mut drive = driver::open(&keya_config(twin.path()), clock.clone()).unwrap();
    let lost = turn_until(drive.as_mut(), clock.as_ref(), Some(FORWARD), Duration::from_secs(3), |d| {
        d.status().phase == DrivePhase::CommLost
    });
    assert!(lost.is_some());
    turn_until(drive.as_mut(), clock.as_ref(), Some(FORWARD), Duration::from_millis(500), |_| false);
    assert_eq!(twin.with(|t| t.report()).counters.requests, 0);
    assert_eq!(twin.with(|t| t.report()).tracks, TrackSpeeds::ZERO);
}

#[test]
fn the_daemon_drives_the_zlac_twin_over_modbus_through_a_pseudo_terminal() {
    let clock = clock();
    let base = MotorConfig { driver: DriverKind::Zlac8015d, ..MotorConfig::default() };
    let twin = sim::spawn_zlac_pty(&base, clock.clone()).unwrap();
    let config = MotorConfig { port: twin.path().to_owned(), ..base };
    let mut drive = driver::open(&config, clock.clone()).unwrap();
    let report = || twin.with(|t| t.report());
    let t = turn_until(drive.as_mut(), clock.as_ref(), Some(FORWARD), Duration::from_secs(5), |_| {
        close(report().tracks, FORWARD, 4e-4)
    });
    println!("pty/Modbus: moving {} ms after opening the port", t.expect("never moved").as_millis());
    twin.with(|t| t.inject_fault(Side::Left, ZlacFaults::HALL));
    turn_until(drive.as_mut(), clock.as_ref(), Some(FORWARD), Duration::from_secs(2), |d| {
        d.status().phase == DrivePhase::Faulted
    })
    .expect("no fault");
    assert_eq!(report().tracks, TrackSpeeds::ZERO);
    twin.with(|t| t.clear_faults());
    turn_until(drive.as_mut(), clock.as_ref(), Some(FORWARD), Duration::from_secs(6), |_| {
        close(report().tracks, FORWARD, 4e-4)
    })
    .expect("not re-enabled after the alarm cleared");
    let last = drive.shutdown();
    assert_eq!(last.phase, DrivePhase::Stopped);
    assert_eq!(report().tracks, TrackSpeeds::ZERO);
    // on a loaded machine an answer can come after its timeout and then fails to match the next
    // request; without late answers there is nothing to misread
    let c = last.counters;
    assert!(c.decode_errors == 0 || c.reply_timeouts > 0, "{c:?}");
    println!(
        "pty/Modbus: {} requests, {} answers, {} timeouts, {} decode errors",
        c.frames_sent, c.replies, c.reply_timeouts, c.decode_errors
    );
}

#[test]
fn slcan_garbage_on_the_serial_line_is_counted_and_the_next_frame_still_arrives() {
    let (mut master, slave) = serialport::TTYPort::pair().unwrap();
    let mut port = SlcanPort::new(slave);
    master.write_all(b"T0580000\xff\xfe\rhello\r\x07").unwrap();
    master.write_all(&[b'T'; 200]).unwrap();
    master.write_all(b"\rT058000018600D200000000000\r").unwrap();
    master.flush().unwrap();
    let mut got = Vec::new();
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(2) {
        match port.recv(Duration::from_millis(20)).unwrap() {
            Incoming::Timeout if got.iter().any(|g| matches!(g, Incoming::Message(_))) => break,
            Incoming::Timeout => {}
            other => got.push(other),
        }
    }
    let garbage = got.iter().filter(|g| matches!(g, Incoming::Garbage(_))).count();
    assert_eq!(garbage, 4, "{got:?}");
    let Some(Incoming::Message(frame)) = got.last() else { panic!("{got:?}") };
    assert_eq!(frame.data(), &[0x60, 0x0D, 0x20, 0, 0, 0, 0, 0]);
    let c = port.counters();
    assert_eq!((c.frames_received, c.decode_errors, c.adapter_errors), (1, 3, 1));
}

/// A `Write` whose bytes the test can read while the driver owns it.
#[derive(Clone, Default)]
struct Shared(Arc<Mutex<Vec<u8>>>);

impl Write for Shared {
    fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(b);
        Ok(b.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

#[test]
fn the_dry_run_logs_what_it_would_send_and_stops_on_drop() {
    let clock = clock();
    let config = MotorConfig { dry_run: true, ..MotorConfig::default() };
    let log = Shared::default();
    let machine = DriveMachine::new(
        KeyaProtocol::from_config(&config),
        Timing::from_config(&config),
        SpeedScale::from_config(&config),
        clock.now(),
    );
    let link = KeyaLink::new(DryRunPort::new(log.clone()), 1, config.keya.speed_encoding);
    let mut drive = Driver::new(machine, link, clock.clone(), Duration::from_millis(50));
    turn_until(&mut drive, clock.as_ref(), Some(FORWARD), Duration::from_millis(500), |_| false);
    assert_eq!(drive.status().phase, DrivePhase::CommLost, "nobody answers a dry run");
    drop(drive);
    let text = String::from_utf8(log.0.lock().unwrap().clone()).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines[0], "06000001#230D200100000000", "enable A first");
    assert_eq!(lines[1], "06000001#230D200200000000", "then enable B");
    assert!(lines.iter().all(|l| !l.starts_with("06000001#23002001") || l.ends_with("00000000")), "never a speed");
    assert_eq!(
        &lines[lines.len() - 4..],
        [
            "06000001#2300200100000000",
            "06000001#2300200200000000",
            "06000001#230C200100000000",
            "06000001#230C200200000000"
        ],
        "Drop sends zero then disable"
    );
}

#[test]
fn the_twin_also_serves_a_can_port_as_it_would_on_socketcan() {
    // two SLCAN hosts on the two ends of a pty are a two-node bus: each one's `T…` lines are the
    // other's received frames (and each ignores the other's adapter commands)
    let clock = clock();
    let config = MotorConfig::default();
    let (master, slave) = serialport::TTYPort::pair().unwrap();
    let twin = Arc::new(Mutex::new(KeyaTwin::new(&config)));
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let server = {
        let (twin, stop, clock) = (twin.clone(), stop.clone(), clock.clone());
        std::thread::spawn(move || sim::serve_keya_can(SlcanPort::new(master), &twin, clock.as_ref(), &stop))
    };
    let machine = DriveMachine::new(
        KeyaProtocol::from_config(&config),
        Timing::from_config(&config),
        SpeedScale::from_config(&config),
        clock.now(),
    );
    let link = KeyaLink::new(SlcanPort::new(slave), config.node_id, config.keya.speed_encoding);
    let mut drive = Driver::new(machine, link, clock.clone(), Duration::from_millis(200));
    let moving = turn_until(&mut drive, clock.as_ref(), Some(FORWARD), Duration::from_secs(5), |_| {
        close(twin.lock().unwrap().report().tracks, FORWARD, 2e-4)
    });
    assert!(moving.is_some(), "{:?}", drive.status());
    assert_eq!(drive.shutdown().phase, DrivePhase::Stopped);
    assert_eq!(twin.lock().unwrap().report().enabled, [false, false]);
    stop.store(true, std::sync::atomic::Ordering::Release);
    server.join().unwrap().unwrap();
}

#[test]
fn run_drives_on_its_own_thread_until_stopped_then_shuts_down() {
    let clock = clock();
    let twin = sim::spawn_keya_pty(&MotorConfig::default(), clock.clone()).unwrap();
    let config = keya_config(twin.path());
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    // the latest-value slot the control tick would write into
    let slot: Arc<Mutex<Option<(TrackSpeeds, orchard_nav::time::Stamp)>>> = Arc::new(Mutex::new(None));
    let worker = {
        let (stop, slot, clock) = (stop.clone(), slot.clone(), clock.clone());
        std::thread::spawn(move || {
            let mut drive = driver::open(&config, clock).unwrap();
            driver::run(drive.as_mut(), &mut || *slot.lock().unwrap(), &stop)
        })
    };
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(5) && !close(twin.with(|t| t.report()).tracks, FORWARD, 2e-4) {
        *slot.lock().unwrap() = Some((FORWARD, clock.now()));
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(close(twin.with(|t| t.report()).tracks, FORWARD, 2e-4));
    stop.store(true, std::sync::atomic::Ordering::Release);
    let last = worker.join().unwrap();
    assert_eq!(last.phase, DrivePhase::Stopped);
    assert_eq!(twin.with(|t| t.report()).enabled, [false, false]);
}
