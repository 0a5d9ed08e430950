//! `sim-vehicle` end to end, as the daemon will meet it: the GNSS receiver's pseudo-terminal is read
//! through serialport and decoded by the receiver's parser, the LiDAR's datagrams arrive on UDP and
//! decode as RS-LiDAR-16 packets, and the daemon's own motor driver (KEYA over SLCAN on the second
//! pseudo-terminal) makes the vehicle move. Real time on a shared machine: bounds are generous.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use orchard_nav::gnss::{GnssConfig, GnssDecoder};
use orchard_nav::lidar::rs16::{Difop, Msop};
use orchard_nav::motor::driver;
use orchard_nav::motor::{MotorConfig, port::open_serial};
use orchard_nav::msg::FixQuality;
use orchard_nav::msg::TrackSpeeds;
use orchard_nav::sim::live::{Endpoints, LiveProgress, run_live};
use orchard_nav::sim::scenario::Scenario;
use orchard_nav::time::{Clock, Stamp, SystemClock};
use std::io::Read;
use std::net::UdpSocket;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

#[test]
fn the_live_vehicle_talks_on_its_ports_and_moves_when_commanded() {
    let msop_socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    let difop_socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    msop_socket.set_read_timeout(Some(Duration::from_millis(200))).unwrap();
    difop_socket.set_read_timeout(Some(Duration::from_millis(200))).unwrap();
    let (msop, difop) = (msop_socket.local_addr().unwrap(), difop_socket.local_addr().unwrap());
    let stop = Arc::new(AtomicBool::new(false));
    let (ready_tx, ready_rx) = std::sync::mpsc::channel::<Endpoints>();
    let live = {
        let stop = stop.clone();
        std::thread::spawn(move || {
            let s = Scenario::default();
            let progress = LiveProgress::default();
            run_live(&s, &MotorConfig::default(), msop, difop, None, &Default::default(), &stop, &progress, &mut |e| {
                ready_tx.send(e.clone()).unwrap()
            })
        })
    };
    let endpoints = ready_rx.recv_timeout(Duration::from_secs(60)).expect("sim-vehicle never became ready");

    // GNSS: two seconds of the receiver's bytes decode to RTK-fixed epochs
    let mut gnss = open_serial(&endpoints.gnss_tty, 115_200).unwrap();
    let mut decoder = GnssDecoder::new(&GnssConfig::default());
    let mut fixes = Vec::new();
    let mut buf = [0u8; 512];
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(2) {
        match gnss.read(&mut buf) {
            Ok(n) => decoder.feed(Stamp::ZERO, &buf[..n], &mut |_| {}, &mut |f| fixes.push(f)),
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
            Err(e) => panic!("reading {}: {e}", endpoints.gnss_tty),
        }
    }
    // 10 Hz on the simulated clock, which slows down when a loaded machine cannot keep up
    assert!(fixes.len() >= 5, "{} fixes in 2 s from {} bytes", fixes.len(), decoder.counts.bytes);
    assert!(fixes.iter().all(|f| f.quality == FixQuality::RtkFixed && f.position.is_some()));
    assert!(decoder.counts.errors.is_empty(), "{:?}", decoder.counts.errors);

    // LiDAR: MSOPs and a DIFOP, each a valid packet
    let mut packet = [0u8; 2048];
    let mut msops = 0;
    let start = Instant::now();
    while msops < 50 && start.elapsed() < Duration::from_secs(5) {
        if let Ok(n) = msop_socket.recv(&mut packet) {
            Msop::parse(&packet[..n]).unwrap();
            msops += 1;
        }
    }
    assert_eq!(msops, 50);
    let mut difops = 0;
    let start = Instant::now();
    while difops == 0 && start.elapsed() < Duration::from_secs(3) {
        if let Ok(n) = difop_socket.recv(&mut packet) {
            Difop::parse(&packet[..n]).unwrap();
            difops += 1;
        }
    }
    assert_eq!(difops, 1, "no DIFOP within 3 s");

    // motor: the daemon's driver commands 0.3 m/s on both tracks for two seconds, then shuts down
    let clock: Arc<dyn Clock> = Arc::new(SystemClock::new());
    let config = MotorConfig { port: endpoints.motor_tty.clone(), ..MotorConfig::default() };
    let mut drive = driver::open(&config, clock.clone()).unwrap();
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(2) {
        drive.set_command(TrackSpeeds { left_mps: 0.3, right_mps: 0.3 }, clock.now());
        drive.turn(Duration::from_millis(5));
    }
    drive.shutdown();
    std::thread::sleep(Duration::from_millis(300));
    stop.store(true, Ordering::Relaxed);
    let summary = live.join().unwrap().unwrap();
    // up to 2 s at 0.3 m/s, less the time to enable and the motors' lag
    assert!(summary.driven_m > 0.2 && summary.driven_m < 0.7, "driven {:.3} m", summary.driven_m);
    println!("{summary:?}");
    assert!(summary.gnss_epochs >= 30 && summary.lidar_packets > 2000, "{summary:?}");
}

/// The hostile host of the hardening issue: it enables the drive and commands 0.3 m/s, floods the
/// driver with a megabyte of status queries, and never reads an answer; then it falls silent. The
/// twin's I/O thread must survive (answers nobody reads are dropped) and the driver's 1 s watchdog,
/// run by the simulation loop itself, must stop the vehicle.
#[test]
fn a_host_that_never_reads_cannot_make_the_vehicle_run_away() {
    use orchard_nav::motor::can::CanPort;
    use orchard_nav::motor::keya::{Channel, Command, Query};
    use orchard_nav::motor::port::SlcanPort;
    use orchard_nav::motor::slcan::Bitrate;
    let stop = Arc::new(AtomicBool::new(false));
    let progress = Arc::new(LiveProgress::default());
    let (ready_tx, ready_rx) = std::sync::mpsc::channel::<Endpoints>();
    let live = {
        let (stop, progress) = (stop.clone(), progress.clone());
        std::thread::spawn(move || {
            let s = Scenario::default();
            let (msop, difop) = ("127.0.0.1:9".parse().unwrap(), "127.0.0.1:9".parse().unwrap());
            run_live(&s, &MotorConfig::default(), msop, difop, None, &Default::default(), &stop, &progress, &mut |e| {
                ready_tx.send(e.clone()).unwrap()
            })
        })
    };
    let endpoints = ready_rx.recv_timeout(Duration::from_secs(60)).expect("sim-vehicle never became ready");
    let config = MotorConfig::default();
    let frame = |c: Command| c.to_frame(config.node_id, config.keya.speed_encoding);
    let mut port = SlcanPort::new(open_serial(&endpoints.motor_tty, 115_200).unwrap());
    port.open(Bitrate::K500).unwrap();
    let start = Instant::now();
    let mut burst_sent = 0usize;
    // three seconds at least, and until the whole megabyte is written (the pty takes it at the pace
    // the twin reads it: a few seconds)
    while (start.elapsed() < Duration::from_secs(3) || burst_sent < 1_000_000)
        && start.elapsed() < Duration::from_secs(60)
    {
        for c in [Command::Enable(Channel::A), Command::Enable(Channel::B)] {
            let _ = port.send(&frame(c));
        }
        // 0.3 m/s is ~860 rpm of 3000 rated: 2865 of ±10 000; the right side is mirrored
        let _ = port.send(&frame(Command::SetSpeed(Channel::A, 2865)));
        let _ = port.send(&frame(Command::SetSpeed(Channel::B, -2865)));
        // the first second commands alone, then the flood begins
        if start.elapsed() > Duration::from_secs(1) && burst_sent < 1_000_000 {
            for _ in 0..2000 {
                if port.send(&frame(Command::Query(Query::Faults))).is_ok() {
                    burst_sent += 27;
                }
            }
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let moved = progress.driven_m();
    assert!(moved > 0.2, "the drive never moved: {moved:.3} m");
    assert!(!live.is_finished(), "the live loop ended while the host was writing");
    // silence: within the watchdog's second (and the motors' lag) the vehicle must stop
    std::thread::sleep(Duration::from_millis(1800));
    let at_stop = progress.driven_m();
    std::thread::sleep(Duration::from_millis(1000));
    let later = progress.driven_m();
    assert!(at_stop - moved < 0.6, "drove on {:.3} m after the commands stopped", at_stop - moved);
    assert!(later - at_stop < 0.005, "still moving: {:.4} m in the last second", later - at_stop);
    assert!(!live.is_finished(), "the live loop ended");
    stop.store(true, Ordering::Relaxed);
    let summary = live.join().unwrap().unwrap();
    println!("{summary:?}, burst {burst_sent} bytes");
    assert!(burst_sent >= 1_000_000, "the burst was not sent: {burst_sent} bytes");
    assert!(summary.motor_answers_dropped_bytes > 0, "no answer was left unread: {summary:?}");
}
