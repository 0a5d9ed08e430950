//! `orchard-nav run` against the live twins of `sim-vehicle` (GNSS on a pseudo-terminal, LiDAR on
//! UDP, the motor driver on a pseudo-terminal), in real time: the safety stops, and (ignored by
//! default: two minutes) the whole drive of a lane and a U-turn.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::{BufRead, BufReader};
use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_orchard-nav");

fn scenario_file(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/scenarios").join(name)
}

fn free_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// One live rig at a time: each runs a real-time simulation and a daemon, and two side by side on
/// a 2-core machine starve each other's control loops (a fault test then measures the machine).
static LIVE: std::sync::Mutex<()> = std::sync::Mutex::new(());

struct Rig {
    _one_at_a_time: std::sync::MutexGuard<'static, ()>,
    sim: Child,
    dir: tempfile::TempDir,
    config: PathBuf,
    motor: String,
}

impl Drop for Rig {
    fn drop(&mut self) {
        let _ = self.sim.kill();
        let _ = self.sim.wait();
    }
}

/// Starts sim-vehicle and writes the daemon's configuration for its devices.
fn rig() -> Rig {
    rig_with(&[])
}

/// sim-vehicle with `faults` (`--fault` values), its GNSS receiver behind a link that follows it
/// when it is plugged back in.
fn rig_with(faults: &[&str]) -> Rig {
    rig_on(&scenario_file("lane-and-turn.toml"), faults)
}

/// [`rig_with`] on another scenario.
fn rig_on(scenario: &Path, faults: &[&str]) -> Rig {
    let one_at_a_time = LIVE.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("gnss");
    let (msop, difop) = (free_port(), free_port());
    let mut sim = Command::new(BIN)
        .args(["sim-vehicle", "--scenario"])
        .arg(scenario)
        .args(["--msop", &format!("127.0.0.1:{msop}"), "--difop", &format!("127.0.0.1:{difop}")])
        .arg("--truth-out")
        .arg(dir.path().join("truth.csv"))
        .arg("--route-out")
        .arg(dir.path().join("route.geojson"))
        .args(["--duration", "600"])
        .arg("--gnss-link")
        .arg(&link)
        .args(faults.iter().flat_map(|f| ["--fault", f]))
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(sim.stdout.take().unwrap()).lines();
    let (mut gnss, mut motor) = (String::new(), String::new());
    for line in lines.by_ref() {
        let line = line.unwrap();
        if line.contains("GNSS receiver") {
            gnss = line.split_whitespace().last().unwrap().to_owned();
        }
        if line.contains("motor driver") {
            motor = line.split_whitespace().rev().nth(3).unwrap().to_owned();
        }
        if line.contains("stop with") {
            break;
        }
    }
    // keep reading its output so that it never blocks on a full pipe
    std::thread::spawn(move || for _ in lines {});
    assert!(gnss == link.display().to_string() && motor.starts_with("/dev/"), "{gnss} {motor}");
    let config = dir.path().join("config.toml");
    std::fs::write(
        &config,
        format!(
            "[gnss]\nport = \"{gnss}\"\n[motor]\nport = \"{motor}\"\n[lidar]\nsource_address = \"127.0.0.1\"\nmsop_port = {msop}\ndifop_port = {difop}\n"
        ),
    )
    .unwrap();
    Rig { _one_at_a_time: one_at_a_time, sim, dir, config, motor }
}

fn start_run(rig: &Rig, extra: &[&str]) -> Child {
    Command::new(BIN)
        .arg("--config")
        .arg(&rig.config)
        .arg("run")
        .arg("--route")
        .arg(rig.dir.path().join("route.geojson"))
        .args(extra)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// The latest truth row: (t_s, lateral_m, progress_m).
fn truth(rig: &Rig) -> Vec<(f64, f64, f64)> {
    let text = std::fs::read_to_string(rig.dir.path().join("truth.csv")).unwrap_or_default();
    text.lines()
        .skip(1)
        .filter_map(|l| {
            let f: Vec<f64> = l.split(',').filter_map(|x| x.parse().ok()).collect();
            (f.len() == 6).then(|| (f[0], f[4], f[5]))
        })
        .collect()
}

fn wait_until_moved(rig: &Rig, metres: f64, within: Duration) {
    let start = Instant::now();
    while start.elapsed() < within {
        if truth(rig).last().is_some_and(|r| r.2 >= metres) {
            return;
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    panic!("the vehicle did not drive {metres} m within {within:?}: {:?}", truth(rig).last());
}

/// Progress at the end of the truth, after waiting `settle`, and whether it still moves.
fn standing_after(rig: &Rig, settle: Duration) -> (f64, f64) {
    std::thread::sleep(settle);
    let a = truth(rig).last().map_or(0.0, |r| r.2);
    std::thread::sleep(Duration::from_millis(1500));
    let b = truth(rig).last().map_or(0.0, |r| r.2);
    (a, b)
}

/// Waits for the daemon to end; its exit status and everything it wrote to stderr (read while it
/// runs, so that a full pipe never blocks it).
fn finish(child: Child) -> (std::process::ExitStatus, String) {
    let out = child.wait_with_output().unwrap();
    (out.status, String::from_utf8_lossy(&out.stderr).into_owned())
}

#[test]
fn on_sigterm_the_daemon_stops_the_tracks_confirmed_and_exits_0() {
    let rig = rig();
    let run = start_run(&rig, &[]);
    wait_until_moved(&rig, 0.5, Duration::from_secs(60));
    let asked = Instant::now();
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(run.id() as i32), nix::sys::signal::Signal::SIGTERM).unwrap();
    let (status, log) = finish(run);
    let took = asked.elapsed();
    assert!(status.success(), "{status:?}\n{log}");
    // the driver confirmed the stop: its final phase is `Stopped` with zero commanded
    assert!(log.contains(r#""phase":"Stopped","commanded":{"left_mps":0.0,"right_mps":0.0}"#), "{log}");
    println!("SIGTERM to exit: {took:?}");
    let (a, b) = standing_after(&rig, Duration::from_millis(500));
    assert!((b - a).abs() < 0.005, "the vehicle still moves after the stop: {a} → {b}");
}

#[test]
fn killed_with_sigkill_the_drivers_own_watchdog_stops_the_tracks() {
    let rig = rig();
    let mut run = start_run(&rig, &[]);
    wait_until_moved(&rig, 0.5, Duration::from_secs(60));
    run.kill().unwrap();
    let _ = run.wait();
    // the KEYA's 1 s communication watchdog (the twin's) stops the tracks
    let (a, b) = standing_after(&rig, Duration::from_millis(3000));
    assert!((b - a).abs() < 0.005, "the tracks did not stop after the daemon died: {a} → {b}");
}

#[test]
fn a_motor_driver_that_is_not_there_is_an_error() {
    let rig = rig();
    let config = std::fs::read_to_string(&rig.config).unwrap();
    let bad = rig.dir.path().join("bad.toml");
    let text = config.replace(&format!("port = \"{}\"", rig.motor), "port = \"/nonexistent/can\"");
    assert_ne!(text, config);
    std::fs::write(&bad, text).unwrap();
    let out = Command::new(BIN)
        .arg("--config")
        .arg(&bad)
        .arg("run")
        .arg("--route")
        .arg(rig.dir.path().join("route.geojson"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("/nonexistent/can"), "{err}");
}

#[test]
fn datagrams_from_another_sender_are_dropped_and_a_record_replays_the_same_decisions() {
    let rig = rig();
    let rec = rig.dir.path().join("rec");
    let run = start_run(&rig, &["--record", rec.to_str().unwrap(), "--max-duration", "25"]);
    // a stranger on the MSOP port
    let config = std::fs::read_to_string(&rig.config).unwrap();
    let msop: u16 =
        config.lines().find(|l| l.starts_with("msop_port")).unwrap().split('=').nth(1).unwrap().trim().parse().unwrap();
    std::thread::sleep(Duration::from_secs(3));
    let stranger = UdpSocket::bind("127.0.0.2:0").unwrap();
    for _ in 0..10 {
        let _ = stranger.send_to(&[0u8; 1248], ("127.0.0.1", msop));
    }
    let (status, log) = finish(run);
    assert!(status.success(), "{log}");
    assert!(log.contains(r#""foreign_datagrams":10"#), "{log}");
    // two replays: the same bytes, and the run's decisions
    let replay = |out: &Path| {
        let o = Command::new(BIN)
            .arg("--config")
            .arg(&rig.config)
            .arg("replay")
            .arg(&rec)
            .arg("--out")
            .arg(out)
            .arg("--route")
            .arg(rig.dir.path().join("route.geojson"))
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        (String::from_utf8_lossy(&o.stdout).into_owned(), std::fs::read(out.join("decisions.jsonl")).unwrap())
    };
    let (s1, d1) = replay(&rig.dir.path().join("r1"));
    let (_, d2) = replay(&rig.dir.path().join("r2"));
    assert_eq!(d1, d2, "two replays differ");
    println!("{s1}");
    let recorded = std::fs::read(rec.join("decisions.jsonl")).unwrap();
    let n = recorded.iter().filter(|&&b| b == b'\n').count();
    assert!(n > 50, "{n} decisions recorded");
    assert_eq!(d1, recorded, "the replay does not reproduce the run's decisions:\n{s1}");
}

/// The whole drive (about two minutes in real time): run on a release build with
/// `cargo test --release --test daemon -- --ignored`.
#[test]
#[ignore]
fn the_daemon_drives_a_lane_and_a_u_turn_within_the_open_sky_goal() {
    let rig = rig();
    let run = start_run(&rig, &["--exit-at-end", "--max-duration", "400"]);
    let (status, log) = finish(run);
    assert!(status.success(), "{log}");
    let t = truth(&rig);
    let moving: Vec<&(f64, f64, f64)> = t.iter().filter(|r| r.2 > 0.3).collect();
    let max = moving.iter().map(|r| r.1.abs()).fold(0.0, f64::max);
    let mean = moving.iter().map(|r| r.1.abs()).sum::<f64>() / moving.len().max(1) as f64;
    let last = t.last().unwrap();
    println!("true lateral deviation: max {max:.3} m, mean {mean:.3} m over {:.1} m, {:.0} s", last.2, last.0);
    println!("{}", log.lines().filter(|l| l.contains("stopped:")).collect::<Vec<_>>().join("\n"));
    assert!(log.contains(r#""reason":"arrived""#), "{log}");
    assert!(max < 0.10 && mean < 0.03, "max {max} mean {mean}");
}

fn doctor(config: &Path) -> (bool, String) {
    let out = Command::new(BIN).arg("--config").arg(config).args(["doctor", "--seconds", "2"]).output().unwrap();
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    (out.status.success(), text)
}

#[test]
fn doctor_finds_every_twin_working_and_names_what_is_wrong() {
    let rig = rig();
    let (ok, text) = doctor(&rig.config);
    assert!(ok, "{text}");
    for line in [
        "GNSS receiver (",
        "fix quality: RTK fixed",
        "INS heading present and valid",
        "the packets are RS-LiDAR-16's",
        "both channels enable at zero speed",
        "disabled again, confirmed",
    ] {
        assert!(text.contains(line), "`{line}` missing from:\n{text}");
    }
    assert!(!text.contains("FAIL"), "{text}");
    // the tracks were held, not moved
    let progress = truth(&rig).last().map_or(0.0, |r| r.2);
    assert!(progress < 0.005, "doctor moved the vehicle {progress} m");

    // the LiDAR's packets from an address the configuration does not name, a motor port that is gone
    let config = std::fs::read_to_string(&rig.config).unwrap();
    let text = config
        .replace("source_address = \"127.0.0.1\"", "source_address = \"10.9.8.7\"")
        .replace(&format!("port = \"{}\"", rig.motor), "port = \"/nonexistent/ttyCAN\"");
    let bad = rig.dir.path().join("bad.toml");
    std::fs::write(&bad, text).unwrap();
    let (ok, text) = doctor(&bad);
    assert!(!ok, "{text}");
    assert!(text.contains("source_address is 10.9.8.7") && text.contains("from 127.0.0.1"), "{text}");
    assert!(text.contains("/nonexistent/ttyCAN"), "{text}");
    assert!(text.contains("not ready: LiDAR, motor driver"), "{text}");
}

#[test]
fn doctor_with_no_device_says_what_is_missing_for_each() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("c.toml");
    let (msop, difop) = (free_port(), free_port());
    std::fs::write(
        &config,
        format!("[gnss]\nport = \"/nonexistent/gnss\"\n[motor]\nport = \"/nonexistent/can\"\n[lidar]\nmsop_port = {msop}\ndifop_port = {difop}\n"),
    )
    .unwrap();
    let (ok, text) = doctor(&config);
    assert!(!ok, "{text}");
    assert!(text.contains("cannot open /nonexistent/gnss"), "{text}");
    assert!(text.contains("no datagram in"), "{text}");
    assert!(text.contains("cannot open the motor serial port `/nonexistent/can`"), "{text}");
    assert!(text.contains("not ready: GNSS receiver, LiDAR, motor driver"), "{text}");
}

/// The true lateral deviation a fault may cost at most (m).
const OFF_ROUTE_BOUND_M: f64 = 0.30;

/// Over the truth rows with `from <= t_s <= to`: the progress gained along the route, and the
/// largest true lateral deviation once the vehicle has moved.
fn stretch(t: &[(f64, f64, f64)], from: f64, to: f64) -> (f64, f64) {
    let rows: Vec<&(f64, f64, f64)> = t.iter().filter(|r| r.0 >= from && r.0 <= to).collect();
    let gained = match (rows.first(), rows.last()) {
        (Some(a), Some(b)) => b.2 - a.2,
        _ => 0.0,
    };
    let lateral = rows.iter().filter(|r| r.2 > 0.3).map(|r| r.1.abs()).fold(0.0, f64::max);
    if let Some(worst) = rows.iter().filter(|r| r.2 > 0.3).max_by(|a, b| a.1.abs().total_cmp(&b.1.abs())) {
        println!("largest true lateral deviation {:.3} m at {:.1} s, {:.2} m along", worst.1, worst.0, worst.2);
    }
    (gained, lateral)
}

#[test]
fn the_gnss_receiver_unplugged_and_plugged_back_in_is_reopened_and_the_drive_goes_on() {
    let rig = rig_with(&["gnss-reopen@12+4"]);
    let run = start_run(&rig, &["--max-duration", "30"]);
    let (status, log) = finish(run);
    assert!(status.success(), "{log}");
    assert!(log.contains(r#""gnss_reconnects":1"#), "{log}");
    let t = truth(&rig);
    let (during, _) = stretch(&t, 12.5, 15.5);
    let (after, _) = stretch(&t, 17.0, 27.0);
    let (_, lateral) = stretch(&t, 0.0, 40.0);
    println!("unplugged: {during:.2} m driven on the LiDAR; after: {after:.2} m; lateral max {lateral:.3} m");
    // on LiDAR or standing, as the localizer decides; once the receiver is back, the drive goes on
    // (on a loaded machine the simulation runs behind the wall clock, so only "it moves again")
    assert!(after > 0.2, "the drive did not go on after the receiver came back: {after} m");
    // the off-route bound of the harsh scenario's goal: a debug build on a loaded machine steers
    // late (the release build's full drive is held to the open-sky goal, 0.10 m, below)
    assert!(lateral < OFF_ROUTE_BOUND_M, "true lateral deviation {lateral} m");
}

#[test]
fn with_the_lidar_silent_in_the_open_the_drive_goes_on_on_gnss_alone() {
    let rig = rig_with(&["lidar-off@10+10"]);
    let run = start_run(&rig, &["--max-duration", "30"]);
    let (status, log) = finish(run);
    assert!(status.success(), "{log}");
    let t = truth(&rig);
    let (during, _) = stretch(&t, 11.0, 19.0);
    let (after, _) = stretch(&t, 21.0, 28.0);
    let (_, lateral) = stretch(&t, 0.0, 40.0);
    println!("LiDAR silent: {during:.2} m driven on GNSS; after: {after:.2} m; lateral max {lateral:.3} m");
    assert!(during > 1.5 && after > 1.5, "{during} m during, {after} m after");
    assert!(lateral < OFF_ROUTE_BOUND_M, "true lateral deviation {lateral} m");
}

/// Under the net (RTK lost) with the LiDAR silenced and no gyro (`[imu] source = "none"`), nothing
/// good is left: the pose's uncertainty grows on the tracks alone until the navigator refuses it,
/// and the vehicle stands. (With the receiver's gyro the same dead reckoning holds the yaw, and the
/// uncertainty grows with the distance alone: the stop comes some tens of metres later.)
#[test]
fn with_the_lidar_silent_under_the_net_the_vehicle_stops() {
    // the net spans 3–15 m of the lane: the vehicle is under it, RTK lost, when the LiDAR goes quiet
    let rig = rig_on(&scenario_file("early-net.toml"), &["lidar-off@24+30"]);
    let mut config = std::fs::read_to_string(&rig.config).unwrap();
    config.push_str("[imu]\nsource = \"none\"\n");
    std::fs::write(&rig.config, config).unwrap();
    let run = start_run(&rig, &["--max-duration", "46"]);
    let (status, log) = finish(run);
    assert!(status.success(), "{log}");
    let t = truth(&rig);
    let at = |s: f64| t.iter().find(|r| r.0 >= s).map_or(0.0, |r| r.2);
    let (when_silenced, later) = (at(24.0), at(36.0));
    let (last, _) = stretch(&t, 37.0, 46.0);
    println!("at 24 s {when_silenced:.2} m along; at 36 s {later:.2} m; 37–46 s: {last:.2} m driven");
    assert!((4.0..13.0).contains(&when_silenced), "not under the net: {when_silenced} m");
    assert!(last < 0.05, "still driving {last} m with neither RTK nor the LiDAR");
    // on the tracks alone until it stopped: off the route, but within the harsh goal's bound
    let (_, lateral) = stretch(&t, 0.0, 50.0);
    assert!(lateral < OFF_ROUTE_BOUND_M, "true lateral deviation {lateral} m");
    assert!(log.contains(r#""mode":"holding""#), "{log}");
}

#[test]
fn the_motor_adapter_gone_is_a_stop_and_an_error() {
    let rig = rig_with(&["motor-gone@10"]);
    let started = Instant::now();
    let run = start_run(&rig, &["--max-duration", "60"]);
    let (status, log) = finish(run);
    assert!(!status.success(), "{log}");
    assert!(started.elapsed() < Duration::from_secs(30), "it took {:?} to give up", started.elapsed());
    assert!(log.contains("motor driver") && log.contains(r#""reason":"failed""#), "{log}");
    let floods = log.lines().filter(|l| l.contains("motor link")).count();
    assert!(floods < 20, "{floods} lines about the motor link");
    let (a, b) = standing_after(&rig, Duration::from_millis(500));
    assert!((b - a).abs() < 0.005, "the vehicle still moves: {a} → {b}");
}
