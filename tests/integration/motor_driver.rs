//! `motor::driver::open` as the daemon calls it: devices that are missing give errors naming them, a
//! dry run needs no device, and a USB adapter that is unplugged and plugged back (a pseudo-terminal
//! behind a stable symlink, as udev provides) is reopened without restarting the daemon.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use orchard_nav::motor::driver::{self, MotorDrive};
use orchard_nav::motor::sim;
use orchard_nav::motor::{DriverKind, MotorConfig, Transport};
use orchard_nav::msg::DrivePhase;
use orchard_nav::msg::TrackSpeeds;
use orchard_nav::time::{Clock, SystemClock};
use std::sync::Arc;
use std::time::{Duration, Instant};

fn clock() -> Arc<dyn Clock> {
    Arc::new(SystemClock::new())
}

#[test]
fn a_missing_serial_port_is_an_error_naming_it() {
    for driver in [DriverKind::Keya, DriverKind::Zlac8015d] {
        let config = MotorConfig { driver, port: "/nonexistent/orchard-can".into(), ..MotorConfig::default() };
        let msg = driver::open(&config, clock()).err().unwrap().to_string();
        assert!(msg.starts_with("cannot open the motor serial port `/nonexistent/orchard-can`: "), "{msg}");
    }
}

#[test]
fn a_missing_can_interface_is_an_error_naming_it() {
    // this sandbox has no AF_CAN sockets at all; on a vehicle without can7 the kernel says ENODEV
    let config =
        MotorConfig { transport: Transport::Socketcan, can_interface: "can7".into(), ..MotorConfig::default() };
    let msg = driver::open(&config, clock()).err().unwrap().to_string();
    assert!(msg.starts_with("cannot open the motor CAN interface `can7`: "), "{msg}");
}

#[test]
fn a_dry_run_opens_no_device_and_fails_safe() {
    for driver in [DriverKind::Keya, DriverKind::Zlac8015d] {
        let clock = clock();
        let config = MotorConfig { driver, dry_run: true, port: "/nonexistent".into(), ..MotorConfig::default() };
        let mut drive = driver::open(&config, clock.clone()).unwrap();
        let start = Instant::now();
        while start.elapsed() < Duration::from_millis(500) {
            drive.set_command(TrackSpeeds { left_mps: 0.3, right_mps: 0.3 }, clock.now());
            drive.turn(Duration::from_millis(5));
        }
        let s = drive.status();
        assert_eq!((s.phase, s.commanded), (DrivePhase::CommLost, TrackSpeeds::ZERO), "{driver:?}");
        assert!(s.counters.frames_sent > 10);
        assert_eq!(s.counters.io_errors, 0);
    }
}

#[test]
fn the_driver_reopens_its_adapter_after_it_is_unplugged_and_plugged_back() {
    let clock = clock();
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("orchard-can");
    let twin = sim::spawn_keya_pty(&MotorConfig::default(), clock.clone()).unwrap();
    std::os::unix::fs::symlink(twin.path(), &link).unwrap();
    let config = MotorConfig { port: link.to_str().unwrap().to_owned(), ..MotorConfig::default() };
    let mut drive = driver::open(&config, clock.clone()).unwrap();
    let forward = TrackSpeeds { left_mps: 0.2, right_mps: 0.2 };
    let turn_until = |drive: &mut Box<dyn MotorDrive>, limit: Duration, done: &dyn Fn(&dyn MotorDrive) -> bool| {
        let start = Instant::now();
        while start.elapsed() < limit {
            drive.set_command(forward, clock.now());
            drive.turn(Duration::from_millis(5));
            if done(drive.as_ref()) {
                return true;
            }
        }
        false
    };
    assert!(turn_until(&mut drive, Duration::from_secs(5), &|d| d.status().phase == DrivePhase::Running));

    // unplugged: the pseudo-terminal goes away, reads and writes fail
    twin.stop().unwrap();
    assert!(turn_until(&mut drive, Duration::from_secs(3), &|d| d.status().phase == DrivePhase::CommLost));
    assert!(turn_until(&mut drive, Duration::from_secs(3), &|d| d.status().counters.io_errors > 0));

    // plugged back: a new device behind the same name
    let twin = sim::spawn_keya_pty(&MotorConfig::default(), clock.clone()).unwrap();
    std::fs::remove_file(&link).unwrap();
    std::os::unix::fs::symlink(twin.path(), &link).unwrap();
    let start = Instant::now();
    let back = turn_until(&mut drive, Duration::from_secs(8), &|_| {
        (twin.with(|t| t.report()).tracks.left_mps - 0.2).abs() < 1e-3
    });
    assert!(back, "not driving again: {:?}", drive.status());
    println!("reconnected and driving {} ms after the adapter came back", start.elapsed().as_millis());
    let s = drive.shutdown();
    assert_eq!(s.phase, DrivePhase::Stopped);
    assert_eq!(twin.with(|t| t.report()).enabled, [false, false]);
}
