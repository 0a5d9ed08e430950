//! What a hostile user feeds the commands, item by item of the hardening issue: each test failed
//! before its fix. Exit status: 0 done, 1 failed while running, 2 bad usage or configuration, 3 bad
//! input data (`cli::Exit`, the README's table).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::OnceLock;

/// The binary under test: this build's, or another's named by `ORCHARD_NAV_BIN` (to show which of
/// these tests an earlier build fails).
fn bin() -> Command {
    Command::new(std::env::var_os("ORCHARD_NAV_BIN").unwrap_or_else(|| env!("CARGO_BIN_EXE_orchard-nav").into()))
}

fn run(args: &[&str]) -> Output {
    bin().args(args).output().unwrap()
}

fn run_with_stdin(args: &[&str], stdin: &[u8]) -> Output {
    let mut child =
        bin().args(args).stdin(Stdio::piped()).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    let mut input = child.stdin.take().unwrap();
    let bytes = stdin.to_vec();
    let writer = std::thread::spawn(move || {
        let _ = input.write_all(&bytes);
    });
    let out = child.wait_with_output().unwrap();
    writer.join().unwrap();
    out
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// The exit status, with stderr shown when it is not the one expected.
#[track_caller]
fn assert_exit(o: &Output, code: i32) {
    assert_eq!(o.status.code(), Some(code), "stdout: {}\nstderr: {}", text(&o.stdout), text(&o.stderr));
}

/// Three seconds of the paper scenario, recorded once for the tests that need a capture.
fn recording() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("orchard-hostile-{}", std::process::id()));
        let o = bin().args(["simulate", "--duration", "3", "--out"]).arg(&dir).output().unwrap();
        assert_exit(&o, 0);
        dir
    })
}

// ---- 2. an output equal to an input ----

#[test]
fn an_output_equal_to_an_input_is_refused_before_anything_is_opened() {
    let tmp = tempfile::tempdir().unwrap();
    let pcap = tmp.path().join("x.pcap");
    std::fs::copy(recording().join("lidar.pcap"), &pcap).unwrap();
    let before = std::fs::read(&pcap).unwrap();
    let link = tmp.path().join("link.pcap");
    std::os::unix::fs::symlink(&pcap, &link).unwrap();
    let p = pcap.to_str().unwrap();
    let dotted = format!("{}/./x.pcap", tmp.path().display());
    for (out, log) in [(p, None), (link.to_str().unwrap(), None), (dotted.as_str(), None), ("o.tum", Some(p))] {
        let mut args = vec!["odometry", "--pcap", p, "--out", out];
        if let Some(l) = log {
            args.extend(["--log", l]);
        }
        let o = run(&args);
        assert_exit(&o, 2);
        assert!(text(&o.stderr).contains("is the input"), "{}", text(&o.stderr));
        assert_eq!(std::fs::read(&pcap).unwrap(), before, "the capture was touched");
    }
    let same = tmp.path().join("same.tum");
    let o = run(&["odometry", "--pcap", p, "--out", same.to_str().unwrap(), "--log", same.to_str().unwrap()]);
    assert_exit(&o, 2);
    assert!(text(&o.stderr).contains("two outputs cannot share it"), "{}", text(&o.stderr));
    assert!(!same.exists());
}

#[test]
fn a_failed_run_leaves_no_half_file() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("poses.tum");
    std::fs::write(&out, "the old poses\n").unwrap();
    // a capture with no LiDAR packet at all: the run fails, the old file stands
    let bad = tmp.path().join("empty.pcap");
    let mut bytes = std::fs::read(recording().join("lidar.pcap")).unwrap();
    bytes.truncate(24);
    std::fs::write(&bad, &bytes).unwrap();
    let o = run(&["odometry", "--pcap", bad.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_exit(&o, 3);
    assert_eq!(std::fs::read_to_string(&out).unwrap(), "the old poses\n");
    assert_eq!(std::fs::read_dir(tmp.path()).unwrap().count(), 2, "no temporary file is left behind");
}

// ---- 3. numbers that no command should take ----

#[test]
fn absurd_numbers_are_refused_with_exit_2_never_a_panic() {
    let cases: &[&[&str]] = &[
        &["sim-vehicle", "--duration", "inf"],
        &["sim-vehicle", "--duration", "1e300"],
        &["sim-vehicle", "--duration", "nan"],
        &["sim-vehicle", "--duration", "-5"],
        &["sim-vehicle", "--duration", "0"],
        &["simulate", "--out", "x", "--duration", "nan"],
        &["control", "track", "--out", "x", "--max-duration", "0"],
        &["control", "track", "--out", "x", "--max-duration", "-5"],
        &["control", "track", "--out", "x", "--max-duration", "nan"],
        &["control", "step-response", "--out", "x", "--duration", "inf"],
        &["control", "track", "--out", "x", "--slip-left", "0.95"],
        &["align", "a.ply", "b.ply", "--threads", "0"],
        &["align", "a.ply", "b.ply", "--voxel", "-1"],
        &["odometry", "--pcap", "a.pcap", "--out", "o.tum", "--threads", "0"],
        &["odometry", "--pcap", "a.pcap", "--out", "o.tum", "--max-scans", "0"],
        &["evaluate", "a.tum", "b.tum", "--segment", "nan"],
        &["geo", "forward", "--zone", "61"],
        &["run", "--max-duration", "nan"],
        &["run", "--max-duration", "-1"],
        &["replay", "rec", "--out", "x", "--speed", "inf"],
        &["replay", "rec", "--out", "x", "--odometer-latency-ms", "1e9"],
        &["doctor", "--seconds", "-1"],
        &["experiment", "--out", "x", "--duration", "nan"],
        &["experiment", "--out", "x", "--jobs", "0"],
    ];
    // an orchard of sensible rows, spacing and start, with one absurd number each
    let orchard = ["route", "orchard", "--spacing", "3.5", "--start", "40,116"];
    let absurd_orchards: [&[&str]; 4] = [
        &["--rows", "5", "--length", "1e7", "--bearing", "0"],
        &["--lanes", "0", "--length", "90", "--bearing", "0"],
        &["--rows", "5", "--length", "90", "--bearing", "0", "--turn-radius", "1e5"],
        &["--rows", "5", "--length", "90", "--bearing", "nan"],
    ];
    let cases: Vec<Vec<&str>> =
        cases.iter().map(|c| c.to_vec()).chain(absurd_orchards.iter().map(|a| [&orchard[..], a].concat())).collect();
    for args in &cases {
        let o = run(args);
        assert_exit(&o, 2);
        assert!(!text(&o.stderr).contains("panicked"), "{args:?}: {}", text(&o.stderr));
    }
    // a huge number is quoted as it was written, not in 301 digits
    let o = run(&["sim-vehicle", "--duration", "1e300"]);
    assert!(text(&o.stderr).contains("found 1e300, expected seconds"), "{}", text(&o.stderr));
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("c.toml");
    for toml in ["[path]\ncruise_speed_mps = 1e300\n", "[control]\nkp_lateral_mps_per_m = 1e300\n"] {
        std::fs::write(&config, toml).unwrap();
        let o = run(&["--config", config.to_str().unwrap(), "check-config"]);
        assert!(text(&o.stderr).contains("found 1e300"), "{toml}: {}", text(&o.stderr));
    }
}

// ---- 5. geometry bounded by what an orchard is, checked before generating ----

/// `route orchard` with these rows, spacing, row length, start and bearing, and the configuration
/// `config` (or none).
fn route_orchard(config: Option<&str>, rows: &str, spacing: &str, length: &str, start: &str, bearing: &str) -> Output {
    let mut args: Vec<&str> = config.map_or(vec![], |c| vec!["--config", c]);
    args.extend(["route", "orchard", "--rows", rows, "--spacing", spacing, "--length", length]);
    args.extend(["--start", start, "--bearing", bearing]);
    run(&args)
}

#[test]
fn an_orchard_of_absurd_size_is_refused_at_once() {
    // refused by the argument's own parser, before anything is generated: nothing on stdout
    for spacing in ["1e7", "1e5", "0", "nan"] {
        let o = route_orchard(None, "5", spacing, "95", "40,116", "0");
        assert_exit(&o, 2);
        assert!(o.stdout.is_empty());
        assert!(
            text(&o.stderr).contains("'--spacing <SPACING>'") && text(&o.stderr).contains("[0.5, 20]"),
            "{}",
            text(&o.stderr)
        );
    }
    assert_exit(&route_orchard(None, "5", "-3.5", "95", "40,116", "0"), 2);
    assert_exit(&route_orchard(None, "5000", "3.5", "95", "40,116", "0"), 2);
    // --rows counts tree rows: the paper's 5 rows are 4 lanes
    let o = route_orchard(None, "5", "3.5", "95", "40.1786,116.4497", "12");
    assert_exit(&o, 0);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["properties"]["passes"], 4);
}

// ---- 7, 9. the projection's domain; each cause said once ----

#[test]
fn points_outside_the_projection_are_refused_and_the_reason_is_said_once() {
    let o = run_with_stdin(&["geo", "inverse"], b"20,1e12,500000\n");
    assert_exit(&o, 3);
    assert!(text(&o.stderr).contains("beyond the pole"), "{}", text(&o.stderr));
    assert_eq!(text(&o.stdout), "lat,lon\n", "no latitude invented");
    for lon in ["181", "1e300", "-1e6"] {
        let o = run_with_stdin(&["geo", "forward"], format!("40,{lon}\n").as_bytes());
        assert_exit(&o, 3);
        assert!(text(&o.stderr).contains("is outside [-180°, 180°]"), "{lon}: {}", text(&o.stderr));
    }
    let o = run_with_stdin(&["geo", "forward"], b"lat,lon\n91,116\n");
    assert_exit(&o, 3);
    let stderr = text(&o.stderr);
    assert_eq!(stderr.matches("latitude 91° is outside").count(), 1, "{stderr}");
}

// ---- 4, 6. input of any size: bounded lines, short quotes ----

#[test]
fn a_huge_line_or_field_is_an_error_at_its_line_with_a_short_quote() {
    let zeros = vec![0u8; 50 << 20];
    let o = run_with_stdin(&["geo", "forward"], &zeros);
    assert_exit(&o, 3);
    assert!(text(&o.stderr).contains("line 1: longer than"), "{}", text(&o.stderr));
    let mut row = b"40,".to_vec();
    row.extend(std::iter::repeat_n(b'7', 3000));
    row.extend_from_slice(b"x\n");
    let o = run_with_stdin(&["geo", "forward"], &row);
    assert_exit(&o, 3);
    assert!(o.stderr.len() < 400, "{} bytes on stderr", o.stderr.len());
    let tmp = tempfile::tempdir().unwrap();
    let route = tmp.path().join("r.csv");
    std::fs::write(&route, format!("lat,lon\n40,{}\n", "y".repeat(1_000_000))).unwrap();
    let o = run(&["control", "track", "--route", route.to_str().unwrap(), "--out", tmp.path().to_str().unwrap()]);
    assert_exit(&o, 3);
    assert!(o.stderr.len() < 400, "{} bytes on stderr: {}", o.stderr.len(), text(&o.stderr));
}

// ---- 11. control track ----

#[test]
fn zero_slip_can_be_asked_for() {
    let tmp = tempfile::tempdir().unwrap();
    let o =
        run(&["control", "track", "--out", tmp.path().to_str().unwrap(), "--slip-left", "0", "--max-duration", "20"]);
    // 20 s is not the whole orchard: the run ends unfinished (1), but with the slip asked for
    assert_exit(&o, 1);
    let s: serde_json::Value =
        serde_json::from_slice(&std::fs::read(tmp.path().join("summary.json")).unwrap()).unwrap();
    assert_eq!(
        s["setup"]["slip"],
        serde_json::json!({"left": 0.0, "right": 0.0, "noise_std": 0.0, "side_std_mps": 0.0})
    );
}

// ---- 13, 14. exit codes and imu.csv ----

#[test]
fn inspect_exit_codes_say_what_was_wrong() {
    let tmp = tempfile::tempdir().unwrap();
    // a capture of packets with a bad MSOP magic: nothing decodable
    let mut bad = std::fs::read(recording().join("lidar.pcap")).unwrap();
    let magic = [0x55u8, 0xAA, 0x05, 0x0A, 0x5A, 0xA5, 0x50, 0xA0];
    let mut i = 0;
    while let Some(at) = bad[i..].windows(8).position(|w| w == magic) {
        bad[i + at] = 0;
        i += at + 8;
    }
    let file = tmp.path().join("bad.pcap");
    std::fs::write(&file, &bad).unwrap();
    assert_exit(&run(&["inspect", file.to_str().unwrap()]), 3);
    // an imu.csv with only its header, with a trailing blank line, without its header
    let header = "stamp_ns,gyro_x_radps,gyro_y_radps,gyro_z_radps,accel_x_mps2,accel_y_mps2,accel_z_mps2";
    let imu = tmp.path().join("imu.csv");
    std::fs::write(&imu, format!("{header}\n")).unwrap();
    assert_exit(&run(&["inspect", imu.to_str().unwrap()]), 3);
    std::fs::write(&imu, format!("{header}\n10000000,0,0,0,0,0,9.8\n\n")).unwrap();
    assert_exit(&run(&["inspect", imu.to_str().unwrap()]), 0);
    std::fs::write(&imu, "10000000,0,0,0,0,0,9.8\n").unwrap();
    let o = run(&["inspect", imu.to_str().unwrap()]);
    assert_exit(&o, 3);
    assert!(text(&o.stderr).contains("the header is missing"), "{}", text(&o.stderr));
    std::fs::write(&imu, format!("{header}\n10000000,0,0,x,0,0,9.8\n")).unwrap();
    let o = run(&["inspect", imu.to_str().unwrap(), "--json"]);
    assert_exit(&o, 3);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(v["format"] == "imu.csv" && v["counts"].is_object() && v["errors"]["bad row"].is_object(), "{v}");
    assert!(v["errors"]["bad row"]["first_message"].as_str().unwrap().contains("gyro_z_radps"), "{v}");
    // a folder: usage
    let o = run(&["inspect", recording().to_str().unwrap()]);
    assert_exit(&o, 2);
    assert!(text(&o.stderr).contains("is a folder"), "{}", text(&o.stderr));
    let o =
        run(&["odometry", "--scans-dir", imu.to_str().unwrap(), "--out", tmp.path().join("o.tum").to_str().unwrap()]);
    assert_exit(&o, 2);
}

// ---- 8. capture records named, the complete part kept ----

#[test]
fn a_capture_cut_mid_packet_names_the_record_and_byte_and_keeps_what_came_before() {
    let tmp = tempfile::tempdir().unwrap();
    let full = std::fs::read(recording().join("lidar.pcap")).unwrap();
    let cut = tmp.path().join("cut.pcap");
    std::fs::write(&cut, &full[..full.len() * 2 / 3 + 500]).unwrap();
    let o = run(&["inspect", cut.to_str().unwrap()]);
    assert_exit(&o, 3);
    let stderr = text(&o.stderr);
    assert!(stderr.contains("record ") && stderr.contains(" at byte ") && stderr.contains("cut short"), "{stderr}");
    assert_eq!(stderr.matches("cut short").count(), 1, "{stderr}");
    assert!(text(&o.stdout).contains("scans: "), "the report of the part before the cut: {}", text(&o.stdout));
    let poses = tmp.path().join("p.tum");
    let o = run(&["odometry", "--pcap", cut.to_str().unwrap(), "--out", poses.to_str().unwrap()]);
    assert_exit(&o, 3);
    assert!(std::fs::read_to_string(&poses).unwrap().lines().count() > 10, "the poses before the cut are kept");
    assert_eq!(text(&o.stderr).matches("cut short").count(), 1, "{}", text(&o.stderr));
}

// ---- 16. odometry says what it did ----

#[test]
fn odometry_says_what_it_skipped_and_reports_the_stream() {
    let tmp = tempfile::tempdir().unwrap();
    let poses = tmp.path().join("p.tum");
    let pcap = recording().join("lidar.pcap");
    let o = run(&[
        "odometry",
        "--pcap",
        pcap.to_str().unwrap(),
        "--out",
        poses.to_str().unwrap(),
        "--skip",
        "5",
        "--max-scans",
        "10",
    ]);
    assert_exit(&o, 0);
    let out = text(&o.stdout);
    assert!(out.contains("10 poses from 10 scans after skipping 5"), "{out}");
    assert!(out.contains("capture: ") && out.contains(" lost, ") && out.contains(" duplicate"), "{out}");
}

// ---- 17. sim-vehicle ----

#[test]
fn sim_vehicle_refuses_unusable_destinations() {
    for addr in ["[::1]:6699", "255.255.255.255:6699", "127.0.0.1:0", "0.0.0.0:6699", "224.0.0.1:6699"] {
        let o = run(&["sim-vehicle", "--msop", addr, "--duration", "1"]);
        assert_exit(&o, 2);
    }
}

#[test]
fn sim_vehicle_counts_its_duration_from_the_drive_and_stops_on_sighup_with_its_summary() {
    let o = run(&["sim-vehicle", "--duration", "2", "--msop", "127.0.0.1:9", "--difop", "127.0.0.1:9"]);
    assert_exit(&o, 0);
    assert!(text(&o.stdout).contains("stopped after 2.0 s"), "{}", text(&o.stdout));
    let mut child = bin()
        .args(["sim-vehicle", "--msop", "127.0.0.1:9", "--difop", "127.0.0.1:9"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdout = std::io::BufReader::new(child.stdout.take().unwrap());
    let mut line = String::new();
    while std::io::BufRead::read_line(&mut stdout, &mut line).unwrap() > 0 && !line.contains("stop with Ctrl-C") {}
    std::thread::sleep(std::time::Duration::from_millis(300));
    assert!(Command::new("kill").args(["-HUP", &child.id().to_string()]).status().unwrap().success());
    let mut rest = String::new();
    std::io::Read::read_to_string(&mut stdout, &mut rest).unwrap();
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(0), "{rest}");
    assert!(rest.contains("stopped after"), "{rest}");
}

// ---- 18. configuration messages ----

#[test]
fn configuration_errors_name_the_key_and_the_place_in_the_files_words() {
    let tmp = tempfile::tempdir().unwrap();
    let check = |name: &str, bytes: &[u8], expect: &[&str]| {
        let f = tmp.path().join(name);
        std::fs::write(&f, bytes).unwrap();
        let o = run(&["check-config", f.to_str().unwrap()]);
        assert_exit(&o, 2);
        let e = text(&o.stderr);
        for x in expect {
            assert!(e.contains(x), "{name}: `{x}` not in {e}");
        }
        for rust in ["u64", "i128", "struct", "f64", "expected nothing"] {
            assert!(!e.contains(rust), "{name}: a Rust word in {e}");
        }
    };
    check("dup.toml", b"[control]\nperiod_ms = 250\nperiod_ms = 300\n", &[":3:1:", "`control.period_ms`", "duplicate"]);
    check("nul.toml", b"[control]\nperiod_ms = 2\x0050\n", &[":2:14:", "control character (U+0000)"]);
    check("latin1.toml", b"[control]\n# caf\xe9\nperiod_ms = 250\n", &[":2:6:", "not UTF-8"]);
    check("big.toml", b"[control]\nperiod_ms = 99999999999999999999\n", &[":2:13:", "a whole number"]);
    check("table.toml", b"vehicle = 5\n", &["`vehicle`", "expected a table"]);
    check("angles.toml", b"[lidar]\nangles_file = \"/nonexistent/angles.csv\"\n", &[":2:", "`lidar.angles_file`"]);
    check("threads.toml", b"[odometry]\nthreads = 0\n", &["`odometry.threads`"]);
}

// ---- 15. duplicated and shuffled packets ----

/// The recording's capture with its records rearranged: `order` gives the source record of each.
fn rearranged_capture(dir: &Path, name: &str, order: impl Fn(usize) -> Vec<usize>) -> PathBuf {
    let bytes = std::fs::read(recording().join("lidar.pcap")).unwrap();
    let (header, mut rest) = bytes.split_at(24);
    let mut records = Vec::new();
    while rest.len() >= 16 {
        let len = u32::from_le_bytes(rest[8..12].try_into().unwrap()) as usize;
        records.push(&rest[..16 + len]);
        rest = &rest[16 + len..];
    }
    let mut out = header.to_vec();
    for i in order(records.len()) {
        out.extend_from_slice(records[i]);
    }
    let path = dir.join(name);
    std::fs::write(&path, out).unwrap();
    path
}

#[test]
fn duplicated_or_shuffled_packets_are_counted_once_and_lose_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let report = |p: &Path| -> serde_json::Value {
        let o = run(&["inspect", p.to_str().unwrap(), "--json"]);
        assert_exit(&o, 0);
        serde_json::from_slice(&o.stdout).unwrap()
    };
    let plain = report(&recording().join("lidar.pcap"));
    let twice = rearranged_capture(tmp.path(), "twice.pcap", |n| (0..n).flat_map(|i| [i, i]).collect());
    let t = report(&twice);
    assert_eq!(t["points"], plain["points"], "duplicates give their points once");
    assert_eq!(
        t["scan_counts"]["duplicate_packets"].as_u64().unwrap(),
        plain["records"].as_u64().unwrap() - t["device_info_packets"].as_u64().unwrap() / 2,
        "{}",
        t["scan_counts"]
    );
    // a fixed shuffle of every record
    let shuffled = rearranged_capture(tmp.path(), "shuffled.pcap", |n| (0..n).map(|k| (k * 7919) % n).collect());
    let s = report(&shuffled);
    let lost = s["scan_counts"]["lost_packets"].as_u64().unwrap();
    assert!(lost < 5, "{lost} lost of {} records", s["records"]);
    assert_eq!(s["scan_counts"]["duplicate_packets"], 0);
    assert_eq!(s["records"], plain["records"]);
    // neighbours swapped, as a network reorders them: each swap counted, nothing lost, every point kept
    let swapped = rearranged_capture(tmp.path(), "swapped.pcap", |n| (0..n).map(|k| (k ^ 1).min(n - 1)).collect());
    let w = report(&swapped);
    let reordered = w["scan_counts"]["reordered_packets"].as_u64().unwrap();
    assert!(reordered > 1000, "{}", w["scan_counts"]);
    assert_eq!(w["scan_counts"]["lost_packets"], 0, "{}", w["scan_counts"]);
    assert_eq!(w["scan_counts"]["duplicate_packets"], 0, "{}", w["scan_counts"]);
}

// ---- 19. VLP-16 firmware quirks ----

#[test]
fn a_vlp16_with_another_factory_byte_and_long_position_headers_decodes_by_the_configured_model() {
    let tmp = tempfile::tempdir().unwrap();
    let src = std::fs::read(
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fixtures/lidar/vlp16-dual/vlp16_dual_derived.pcap"),
    )
    .unwrap();
    let (header, mut rest) = src.split_at(24);
    let mut out = header.to_vec();
    let mut first: Option<Vec<u8>> = None;
    while rest.len() >= 16 {
        let len = u32::from_le_bytes(rest[8..12].try_into().unwrap()) as usize;
        let mut rec = rest[..16 + len].to_vec();
        // the factory byte is the payload's last byte, the frame's last
        let last = rec.len() - 1;
        rec[last] = 0x21;
        first.get_or_insert_with(|| rec.clone());
        out.extend_from_slice(&rec);
        rest = &rest[16 + len..];
    }
    // a position packet: the first record's frame cut to a 512-byte payload, with the IP total
    // length left claiming the data packet's 1206
    let mut pos = first.unwrap();
    let eth_ip_udp = pos.len() - 16 - 1206;
    pos.truncate(16 + eth_ip_udp + 512);
    let frame_len = (pos.len() - 16) as u32;
    pos[8..12].copy_from_slice(&frame_len.to_le_bytes());
    pos[12..16].copy_from_slice(&frame_len.to_le_bytes());
    let udp_len_at = 16 + eth_ip_udp - 4;
    pos[udp_len_at..udp_len_at + 2].copy_from_slice(&(8u16 + 512).to_be_bytes());
    out.extend_from_slice(&pos);
    let pcap = tmp.path().join("vlp.pcap");
    std::fs::write(&pcap, out).unwrap();
    let config = tmp.path().join("vlp.toml");
    std::fs::write(&config, "[lidar]\nmodel = \"vlp16\"\nmsop_port = 2368\n").unwrap();
    let o = run(&["--config", config.to_str().unwrap(), "inspect", pcap.to_str().unwrap(), "--json"]);
    assert_exit(&o, 0);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(v["points"].as_u64().unwrap() > 50_000, "{}", v["points"]);
    assert_eq!(v["counts"]["POSITION"], 1, "{}", v["counts"]);
    assert!(v["errors"].as_object().unwrap().is_empty(), "{}", v["errors"]);
    assert!(text(&o.stderr).contains("factory byte 0x21"), "warned once: {}", text(&o.stderr));
    assert_eq!(text(&o.stderr).matches("factory byte").count(), 1);
}

// ---- 10. --config used or refused ----

#[test]
fn a_configuration_is_used_or_refused_never_ignored() {
    for args in [&["simulate", "--out", "x"][..], &["evaluate", "a.tum", "b.tum"][..]] {
        let mut all = vec!["--config", "/nonexistent/config.toml"];
        all.extend_from_slice(args);
        let o = run(&all);
        assert_exit(&o, 2);
    }
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tmp.path().join("c.toml");
    std::fs::write(&cfg, "[geo]\nzone = 20\n").unwrap();
    let c = cfg.to_str().unwrap();
    assert_exit(&route_orchard(Some("/nonexistent/config.toml"), "3", "3.5", "20", "40,116", "0"), 2);
    // route uses [geo] zone: a point in zone 20 projected into 20, not its own 20 … and 121.5° E into 20 too
    let o = route_orchard(Some(c), "3", "3.5", "20", "40,121.5", "0");
    assert_exit(&o, 0);
    let o2 = route_orchard(None, "3", "3.5", "20", "40,121.5", "0");
    assert_exit(&o2, 0);
    assert_ne!(o.stdout, o2.stdout, "the zone of the configuration changes the route's ground geometry");
}

// ---- 11, 12. routes people could feed ----

#[test]
fn a_route_too_fast_or_with_a_gap_is_refused_and_a_route_reads_from_stdin() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().to_str().unwrap();
    let csv = tmp.path().join("fast.csv");
    std::fs::write(&csv, "lat,lon,speed_mps\n40.0,116.0,0.3\n40.0002,116.0,100\n").unwrap();
    let o = run(&["control", "track", "--route", csv.to_str().unwrap(), "--out", out]);
    assert_exit(&o, 3);
    assert!(text(&o.stderr).contains("speed 100 m/s is more than vehicle.max_track_speed_mps"), "{}", text(&o.stderr));
    let gap = tmp.path().join("gap.geojson");
    std::fs::write(&gap, r#"{"type":"MultiLineString","coordinates":[[[116.0,40.0],[116.0,40.0002]],[[116.0,40.0011],[116.0,40.0013]]]}"#).unwrap();
    let o = run(&["control", "track", "--route", gap.to_str().unwrap(), "--out", out]);
    assert_exit(&o, 3);
    assert!(text(&o.stderr).contains("from where the one before it ended"), "{}", text(&o.stderr));
    let o = run_with_stdin(&["control", "track", "--route", "-", "--out", out], b"40.0,116.0\n40.0001,116.0\n");
    assert_exit(&o, 0);
    // the daemon and the replay check a route as `control track` does, before anything moves
    let replay_out = tmp.path().join("replay");
    for args in [
        vec!["run", "--route", csv.to_str().unwrap(), "--max-duration", "1"],
        vec!["run", "--route", gap.to_str().unwrap(), "--max-duration", "1"],
        vec![
            "replay",
            recording().to_str().unwrap(),
            "--out",
            replay_out.to_str().unwrap(),
            "--route",
            csv.to_str().unwrap(),
        ],
    ] {
        let o = run(&args);
        assert_exit(&o, 3);
        let stderr = text(&o.stderr);
        assert!(
            stderr.contains("more than vehicle.max_track_speed_mps")
                || stderr.contains("from where the one before it ended"),
            "{args:?}: {stderr}"
        );
    }
}

// ---- 4. `-` for standard input where a file is read ----

#[test]
fn files_can_come_from_standard_input() {
    let gnss = std::fs::read(recording().join("gnss.raw")).unwrap();
    let o = run_with_stdin(&["inspect", "-", "--json"], &gnss);
    assert_exit(&o, 0);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(v["fixes"].as_u64().unwrap() >= 29, "{}", v["fixes"]);
    let pcap = std::fs::read(recording().join("lidar.pcap")).unwrap();
    let o = run_with_stdin(&["inspect", "-", "--json"], &pcap);
    assert_exit(&o, 0);
    let tmp = tempfile::tempdir().unwrap();
    let poses = tmp.path().join("p.tum");
    let o = run_with_stdin(&["odometry", "--pcap", "-", "--out", poses.to_str().unwrap(), "--max-scans", "5"], &pcap);
    assert_exit(&o, 0);
    let truth = std::fs::read(recording().join("truth.tum")).unwrap();
    let o = run_with_stdin(&["evaluate", "-", recording().join("truth.tum").to_str().unwrap()], &truth);
    assert_exit(&o, 0);
}

// ---- 2. every command: no output is an input, the configuration file included ----

#[test]
fn no_command_writes_over_one_of_its_inputs() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let scenario = d.join("s.toml");
    std::fs::write(&scenario, "name = \"kept\"\n").unwrap();
    let route = d.join("track.csv");
    std::fs::write(&route, "40.0,116.0\n40.0001,116.0\n").unwrap();
    let config = d.join("c.toml");
    std::fs::write(&config, "[control]\npreset = \"robust\"\n").unwrap();
    // a configuration named as a file the command writes into its folder
    let summary = d.join("summary.json");
    std::fs::write(&summary, "[control]\npreset = \"robust\"\n").unwrap();
    let rec = d.join("rec");
    std::fs::create_dir(&rec).unwrap();
    let kept = d.join("rec/decisions.jsonl");
    std::fs::write(&kept, "{}\n").unwrap();
    let (s, r, c, dir) =
        (scenario.to_str().unwrap(), route.to_str().unwrap(), config.to_str().unwrap(), d.to_str().unwrap());
    let pcap = recording().join("lidar.pcap");
    let pcap = pcap.to_str().unwrap();
    let cases: Vec<Vec<&str>> = vec![
        vec!["sim-vehicle", "--scenario", s, "--truth-out", s],
        vec!["sim-vehicle", "--truth-out", r, "--route-out", r],
        vec!["control", "track", "--route", r, "--out", dir],
        vec!["--config", c, "odometry", "--pcap", pcap, "--out", c],
        vec!["--config", summary.to_str().unwrap(), "control", "step-response", "--out", dir],
        vec!["run", "--route", kept.to_str().unwrap(), "--record", rec.to_str().unwrap()],
        vec!["replay", rec.to_str().unwrap(), "--out", rec.to_str().unwrap()],
    ];
    for args in &cases {
        let o = run(args);
        assert_exit(&o, 2);
        let stderr = text(&o.stderr);
        assert!(stderr.contains("is the input") || stderr.contains("cannot share it"), "{args:?}: {stderr}");
    }
    assert_eq!(std::fs::read_to_string(&scenario).unwrap(), "name = \"kept\"\n");
    assert_eq!(std::fs::read_to_string(&route).unwrap(), "40.0,116.0\n40.0001,116.0\n");
    assert_eq!(std::fs::read_to_string(&config).unwrap(), "[control]\npreset = \"robust\"\n");
    assert_eq!(std::fs::read_to_string(&summary).unwrap(), "[control]\npreset = \"robust\"\n");
    assert_eq!(std::fs::read_to_string(&kept).unwrap(), "{}\n");
}

// ---- 13. one table of exit codes: a folder or nothing where a file is wanted is bad usage ----

#[test]
fn a_missing_input_or_a_folder_for_a_file_is_bad_usage_for_every_command() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().to_str().unwrap();
    let missing = tmp.path().join("nothing-here");
    let missing = missing.to_str().unwrap();
    let out = tmp.path().join("o.tum");
    let out = out.to_str().unwrap();
    for input in [dir, missing] {
        for args in [
            vec!["odometry", "--pcap", input, "--out", out],
            vec!["evaluate", input, input],
            vec!["control", "track", "--route", input, "--out", dir],
            vec!["align", input, input],
            vec!["simulate", "--scenario", input, "--out", dir],
            vec!["run", "--route", input],
        ] {
            let o = run(&args);
            assert_exit(&o, 2);
            let stderr = text(&o.stderr);
            assert!(
                stderr.contains("is a folder; give a file") || stderr.contains("no such file"),
                "{args:?}: {stderr}"
            );
        }
    }
    assert_exit(&run(&["inspect", missing]), 2);
    assert_exit(&run(&["replay", missing, "--out", dir]), 2);
    let o = run(&["odometry", "--scans-dir", missing, "--out", out]);
    assert_exit(&o, 2);
}

// ---- 6. bad data quoted short everywhere, numbers as written ----

#[test]
fn long_or_huge_bad_values_are_quoted_short_in_every_reader() {
    let tmp = tempfile::tempdir().unwrap();
    let long = "k".repeat(300_000);
    let config = tmp.path().join("c.toml");
    std::fs::write(&config, format!("[control]\n{long} = 1\n")).unwrap();
    let scenario = tmp.path().join("s.toml");
    std::fs::write(&scenario, format!("[{long}]\nx = 1\n")).unwrap();
    let geojson = tmp.path().join("r.geojson");
    std::fs::write(&geojson, format!(r#"{{"type":"{long}"}}"#)).unwrap();
    let coords = tmp.path().join("c.geojson");
    let many: Vec<String> = (0..50_000).map(|i| i.to_string()).collect();
    std::fs::write(&coords, format!(r#"{{"type":"LineString","coordinates":[[{}]]}}"#, many.join(","))).unwrap();
    let out = tmp.path().to_str().unwrap();
    for (args, code) in [
        (vec!["--config", config.to_str().unwrap(), "check-config"], 2),
        (vec!["simulate", "--scenario", scenario.to_str().unwrap(), "--out", out], 2),
        (vec!["control", "track", "--route", geojson.to_str().unwrap(), "--out", out], 3),
        (vec!["control", "track", "--route", coords.to_str().unwrap(), "--out", out], 3),
    ] {
        let o = run(&args);
        assert_exit(&o, code);
        assert!(o.stderr.len() < 1000, "{args:?}: {} bytes on stderr", o.stderr.len());
    }
    // a number far out of range is shown as written, not in 301 digits
    let o = run_with_stdin(&["geo", "forward"], b"1e300,116\n");
    assert_exit(&o, 3);
    assert!(text(&o.stderr).contains("latitude 1e300°"), "{}", text(&o.stderr));
    let route = tmp.path().join("far.csv");
    std::fs::write(&route, "40.0,1e300\n").unwrap();
    let o = run(&["control", "track", "--route", route.to_str().unwrap(), "--out", out]);
    assert_exit(&o, 3);
    assert!(text(&o.stderr).contains("longitude 1e300 is outside"), "{}", text(&o.stderr));
}

// ---- 7. every kind of point outside the projection, with its reason ----

#[test]
fn northings_beyond_the_pole_and_eastings_outside_the_zone_say_why() {
    for (row, reason) in [
        ("20,10003000,500000", "beyond the pole"),
        ("20,15000000,500000", "beyond the pole"),
        ("20,-15000000,500000", "beyond the pole"),
        ("20,4000000,5000000", "from the central meridian of zone 20"),
        ("20,4000000,nan", "expected a finite number"),
    ] {
        let o = run_with_stdin(&["geo", "inverse"], format!("{row}\n").as_bytes());
        assert_exit(&o, 3);
        let stderr = text(&o.stderr);
        assert_eq!(stderr.matches(reason).count(), 1, "{row}: {stderr}");
    }
}

// ---- 8. a damaged record is named, skipped, and the run ends as bad input ----

/// The recording's capture with the records `damage` picks changed by it: (record index, its bytes
/// after the 16-byte record header).
fn damaged_capture(dir: &Path, name: &str, damage: impl Fn(usize, &mut [u8], &mut [u8])) -> (PathBuf, Vec<u64>) {
    let bytes = std::fs::read(recording().join("lidar.pcap")).unwrap();
    let mut out = bytes[..24].to_vec();
    let mut offsets = Vec::new();
    let mut at = 24;
    let mut i = 0;
    while at + 16 <= bytes.len() {
        let len = u32::from_le_bytes(bytes[at + 8..at + 12].try_into().unwrap()) as usize;
        let mut header = bytes[at..at + 16].to_vec();
        let mut data = bytes[at + 16..at + 16 + len].to_vec();
        offsets.push(out.len() as u64);
        damage(i, &mut header, &mut data);
        out.extend_from_slice(&header);
        out.extend_from_slice(&data);
        at += 16 + len;
        i += 1;
    }
    let path = dir.join(name);
    std::fs::write(&path, out).unwrap();
    (path, offsets)
}

#[test]
fn a_record_with_a_bad_timestamp_is_named_by_record_and_byte_and_the_rest_is_read() {
    let tmp = tempfile::tempdir().unwrap();
    // record 1000 (1-based 1001) claims two seconds' worth of fraction (in µs or ns)
    let (bad, offsets) = damaged_capture(tmp.path(), "bad-ts.pcap", |i, header, _| {
        if i == 1000 {
            header[4..8].copy_from_slice(&2_000_000_000u32.to_le_bytes());
        }
    });
    let o = run(&["inspect", bad.to_str().unwrap()]);
    assert_exit(&o, 3);
    let stderr = text(&o.stderr);
    assert!(stderr.contains(&format!("record 1001 at byte {}", offsets[1000])), "{stderr}");
    assert!(stderr.contains("1 damaged record(s) skipped"), "{stderr}");
    assert!(text(&o.stdout).contains("scans: "), "the report: {}", text(&o.stdout));
    let poses = tmp.path().join("p.tum");
    let o = run(&["odometry", "--pcap", bad.to_str().unwrap(), "--out", poses.to_str().unwrap()]);
    assert_exit(&o, 3);
    assert!(text(&o.stderr).contains(&format!("record 1001 at byte {}", offsets[1000])), "{}", text(&o.stderr));
    assert!(std::fs::read_to_string(&poses).unwrap().lines().count() > 20, "the poses are written");
    // a snap length below the records' lengths: the records are whole, the file is read
    let mut small_snap = std::fs::read(recording().join("lidar.pcap")).unwrap();
    small_snap[16..20].copy_from_slice(&100u32.to_le_bytes());
    let small = tmp.path().join("snap.pcap");
    std::fs::write(&small, &small_snap).unwrap();
    assert_exit(&run(&["inspect", small.to_str().unwrap()]), 0);
    // a file cut inside its header
    let head = tmp.path().join("head.pcap");
    std::fs::write(&head, &small_snap[..10]).unwrap();
    let o = run(&["inspect", head.to_str().unwrap()]);
    assert_exit(&o, 3);
    assert!(text(&o.stderr).contains("ends inside its header"), "{}", text(&o.stderr));
}

// ---- 15. odometry ends as bad input when most scans give no pose ----

#[test]
fn odometry_exits_3_when_most_scans_give_no_registered_pose() {
    let tmp = tempfile::tempdir().unwrap();
    // after the first third of the capture, every MSOP's distances are zero: no return at all
    let (_, offsets) = damaged_capture(tmp.path(), "blank.pcap", |_, _, _| {});
    let third = offsets.len() / 3;
    let (blank, _) = damaged_capture(tmp.path(), "blank.pcap", |i, _, data| {
        // Ethernet + IPv4 + UDP = 42 bytes, then the 1248-byte MSOP: 42-byte header, 12 blocks of 100
        if i > third && data.len() == 42 + 1248 {
            for block in 0..12 {
                for ch in 0..32 {
                    let at = 42 + 42 + block * 100 + 4 + ch * 3;
                    data[at] = 0;
                    data[at + 1] = 0;
                }
            }
        }
    });
    let poses = tmp.path().join("p.tum");
    let o = run(&["odometry", "--pcap", blank.to_str().unwrap(), "--out", poses.to_str().unwrap()]);
    assert_exit(&o, 3);
    assert!(text(&o.stderr).contains("scans gave no registered pose"), "{}", text(&o.stderr));
    assert!(poses.exists(), "the poses it found are written");
}

// ---- 14. a raw recording's own error is among the errors ----

#[test]
fn a_cut_gnss_recording_reports_its_error_among_the_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let raw = std::fs::read(recording().join("gnss.raw")).unwrap();
    let cut = tmp.path().join("gnss.raw");
    std::fs::write(&cut, &raw[..raw.len() - 7]).unwrap();
    let o = run(&["inspect", cut.to_str().unwrap(), "--json"]);
    assert_exit(&o, 3);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(v["errors"]["recording"].is_object(), "{}", v["errors"]);
}

// ---- 4. memory bounded by the work, output streamed ----

#[test]
fn inspect_of_an_endless_input_stays_small() {
    let mut child = bin().args(["inspect", "/dev/zero"]).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap();
    std::thread::sleep(std::time::Duration::from_secs(3));
    let status = std::fs::read_to_string(format!("/proc/{}/status", child.id())).unwrap_or_default();
    let _ = child.kill();
    let _ = child.wait();
    let kb = |key: &str| -> u64 {
        status.lines().find(|l| l.starts_with(key)).and_then(|l| l.split_whitespace().nth(1)?.parse().ok()).unwrap_or(0)
    };
    // it read gigabytes of zeros in those seconds (0.9 GB/s of growth before the fix)
    assert!(kb("VmHWM:") > 0 && kb("VmHWM:") < 64 * 1024, "peak RSS {} kB\n{status}", kb("VmHWM:"));
}

#[test]
fn geo_answers_each_row_while_its_input_is_still_open() {
    let mut child = bin()
        .args(["geo", "forward"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut input = child.stdin.take().unwrap();
    let stdout = child.stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    let reader = std::thread::spawn(move || {
        use std::io::BufRead;
        for line in std::io::BufReader::new(stdout).lines() {
            if tx.send(line.unwrap()).is_err() {
                break;
            }
        }
    });
    input.write_all(b"40.1786,116.4497\n").unwrap();
    input.flush().unwrap();
    let mut got = Vec::new();
    while got.len() < 2 {
        got.push(rx.recv_timeout(std::time::Duration::from_secs(30)).expect("no row came out while stdin was open"));
    }
    assert!(got[1].split(',').count() >= 3, "{got:?}");
    drop(input);
    assert!(child.wait().unwrap().success());
    reader.join().unwrap();
}
