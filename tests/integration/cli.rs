//! The binary end to end: each subcommand on real input, its outputs and its exit status.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_orchard-nav"))
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn run_with_stdin(args: &[&str], stdin: &str) -> Output {
    let mut child =
        bin().args(args).stdin(Stdio::piped()).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    child.stdin.take().unwrap().write_all(stdin.as_bytes()).unwrap();
    child.wait_with_output().unwrap()
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

#[test]
fn check_config_prints_the_shipped_config_and_exits_0() {
    let out = bin().arg("check-config").arg(root().join("config.toml")).output().unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stdout = text(&out.stdout);
    assert!(stdout.contains("valid") && stdout.contains("[control]") && stdout.contains("period_ms = 250"), "{stdout}");
}

#[test]
fn check_config_names_the_error_and_exits_2() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("bad.toml");
    std::fs::write(&file, "[control]\nperiod_ms = 5\n").unwrap();
    let out = bin().arg("check-config").arg(&file).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let stderr = text(&out.stderr);
    assert!(
        stderr.contains("bad.toml:2:13: `control.period_ms`: found 5, expected an integer in 20..=1000"),
        "{stderr}"
    );
}

#[test]
fn geo_forward_agrees_with_proj_on_points_it_has_never_seen() {
    let input = std::fs::read_to_string(root().join("fixtures/geo/random_latlon.csv")).unwrap();
    let reference = std::fs::read_to_string(root().join("fixtures/geo/random_proj.csv")).unwrap();
    let out = run_with_stdin(&["geo", "forward"], &input);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let ours = text(&out.stdout);
    assert_eq!(ours.lines().next(), Some("zone,northing,easting"));
    assert_eq!(ours.lines().count(), reference.lines().count());
    let mut worst: f64 = 0.0;
    for (a, b) in ours.lines().zip(reference.lines()).skip(1) {
        let a: Vec<f64> = a.split(',').map(|f| f.parse().unwrap()).collect();
        let b: Vec<f64> = b.split(',').map(|f| f.parse().unwrap()).collect();
        assert_eq!(a[0], b[0], "zone");
        worst = worst.max((a[1] - b[1]).hypot(a[2] - b[2]));
    }
    assert!(worst < 1e-3, "{worst} m from PROJ");
    eprintln!("geo forward vs PROJ on 2,000 unseen points: worst {worst:.2e} m");
}

#[test]
fn geo_inverse_reads_back_what_forward_wrote() {
    let fwd = run_with_stdin(&["geo", "forward", "--zone", "20"], "lat,lon\n40.0,120.9\n-33.5,117.25\n");
    assert!(fwd.status.success());
    let inv = run_with_stdin(&["geo", "inverse"], &text(&fwd.stdout));
    assert!(inv.status.success(), "{}", text(&inv.stderr));
    let rows: Vec<Vec<f64>> =
        text(&inv.stdout).lines().skip(1).map(|l| l.split(',').map(|f| f.parse().unwrap()).collect()).collect();
    assert!((rows[0][0] - 40.0).abs() < 1e-9 && (rows[0][1] - 120.9).abs() < 1e-9);
    assert!((rows[1][0] + 33.5).abs() < 1e-9 && (rows[1][1] - 117.25).abs() < 1e-9);
    // nine decimals or more
    assert!(text(&inv.stdout).lines().nth(1).unwrap().split(',').all(|f| f.split('.').nth(1).unwrap().len() >= 9));
}

#[test]
fn geo_forward_stops_at_a_bad_row_with_its_line_number_and_exits_3() {
    let out = run_with_stdin(&["geo", "forward"], "lat,lon\n40,117\n41,117\nforty,117\n42,117\n");
    assert_eq!(out.status.code(), Some(3));
    assert!(text(&out.stderr).contains("<stdin>:4: field `lat`: found `forty`"), "{}", text(&out.stderr));
    let stdout = text(&out.stdout);
    assert_eq!(stdout.lines().count(), 3, "header and the two good rows only: {stdout}");
    assert!(stdout.ends_with('\n'));
}

#[test]
fn route_orchard_writes_a_geojson_the_tracker_reads_and_drives() {
    let out = bin()
        .args(["route", "orchard", "--rows", "4", "--spacing", "3.5", "--length", "30", "--start", "40.1786,116.4497"])
        .args(["--bearing", "-8", "--turn-radius", "1.75"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    let geojson: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let props = &geojson["properties"];
    let expected = 3.0 * 30.0 + 2.0 * std::f64::consts::PI * 1.75;
    let sections: Vec<String> = geojson["features"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| format!("{}{}", f["properties"]["section"].as_str().unwrap(), f["properties"]["index"]))
        .collect();
    assert_eq!(sections, ["lane0", "turn0", "lane1", "turn1", "lane2"], "one feature per lane and turn");
    assert!((props["length_m"].as_f64().unwrap() - expected).abs() < 0.01, "{props}");
    let first = &geojson["features"][0]["geometry"]["coordinates"][0];
    assert!((first[0].as_f64().unwrap() - 116.4497).abs() < 1e-9, "lon first: {first}");

    let dir = tempfile::tempdir().unwrap();
    let route = dir.path().join("route.geojson");
    std::fs::write(&route, &out.stdout).unwrap();
    let out = bin().args(["control", "track", "--route"]).arg(&route).arg("--out").arg(dir.path()).output().unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["summary"]["final_mode"], "arrived");
    assert!(summary["summary"]["lateral_m"]["max_abs"].as_f64().unwrap() < 0.35);
    for f in ["track.csv", "track.svg"] {
        assert!(dir.path().join(f).metadata().unwrap().len() > 1000, "{f}");
    }
}

#[test]
fn route_orchard_refuses_a_turn_wider_than_the_rows() {
    let out = bin()
        .args(["route", "orchard", "--rows", "3", "--spacing", "3.5", "--length", "30", "--start", "40,116"])
        .args(["--bearing", "0", "--turn-radius", "2"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("turn radius 2 m does not fit"), "{}", text(&out.stderr));
    assert!(out.stdout.is_empty());
}

fn step_response(dir: &Path, extra: &[&str]) -> serde_json::Value {
    let out =
        bin().args(["control", "step-response", "--offset", "0.1", "--out"]).arg(dir).args(extra).output().unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(text(&out.stdout).contains("rise (10–90 %)"));
    serde_json::from_slice(&std::fs::read(dir.join("summary.json")).unwrap()).unwrap()
}

#[test]
fn control_step_response_writes_csv_plot_and_the_figures() {
    let dir = tempfile::tempdir().unwrap();
    // the default (robust) gains, then the tuned ones that meet the paper's 1 s rise
    let s = step_response(dir.path(), &[]);
    let f = &s["figures"]["lateral"];
    assert!(f["rise_time_s"].as_f64().unwrap() <= 1.6);
    assert!(f["settling_time_s"].as_f64().unwrap() <= 2.0);
    assert_eq!(s["setup"]["preset"], "robust");
    let tuned = step_response(dir.path(), &["--preset", "tuned"]);
    assert!(tuned["figures"]["lateral"]["rise_time_s"].as_f64().unwrap() <= 1.0);
    let csv = std::fs::read_to_string(dir.path().join("step_response.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 41, "10 s at 4 Hz and the start");
    let svg = std::fs::read_to_string(dir.path().join("step_response.svg")).unwrap();
    assert!(svg.contains("Lateral deviation") && svg.contains("Heading deviation"));
    // the paper preset is slower
    let paper = step_response(dir.path(), &["--preset", "paper"]);
    assert!(paper["figures"]["lateral"]["rise_time_s"].as_f64().unwrap() > 2.0);
    assert_eq!(paper["setup"]["preset"], "paper");
}

#[test]
fn the_built_in_demo_drives_the_paper_orchard() {
    let dir = tempfile::tempdir().unwrap();
    let out = bin().args(["control", "track", "--out"]).arg(dir.path()).output().unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stdout = text(&out.stdout);
    assert!(stdout.contains("the paper's orchard (built in): ") && stdout.contains(" of 376.5 m"), "{stdout}");
    assert!(stdout.contains("(arrived)"), "{stdout}");
    assert!(stdout.contains("lateral deviation max"), "{stdout}");
}

#[test]
fn a_bad_route_file_names_its_line_and_exits_3() {
    let dir = tempfile::tempdir().unwrap();
    let route = dir.path().join("r.csv");
    std::fs::write(&route, "lat,lon\n40.0,116.0\n40.0,east\n").unwrap();
    let out = bin().args(["control", "track", "--route"]).arg(&route).arg("--out").arg(dir.path()).output().unwrap();
    assert_eq!(out.status.code(), Some(3));
    assert!(text(&out.stderr).contains("r.csv:3: field `lon`: found `east`"), "{}", text(&out.stderr));
}

#[test]
fn every_subcommand_explains_itself() {
    for args in [
        vec!["--help"],
        vec!["check-config", "--help"],
        vec!["geo", "forward", "--help"],
        vec!["geo", "inverse", "--help"],
        vec!["route", "orchard", "--help"],
        vec!["control", "step-response", "--help"],
        vec!["control", "track", "--help"],
    ] {
        let out = bin().args(&args).output().unwrap();
        assert!(out.status.success(), "{args:?}");
        assert!(text(&out.stdout).len() > 200, "{args:?}: {}", text(&out.stdout));
    }
    let out = bin().arg("no-such-command").output().unwrap();
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn inspect_summarises_a_gnss_log_as_json_with_counts_and_errors() {
    let out = bin()
        .args(["inspect", "--json"])
        .arg(root().join("fixtures/gnss/gpgga-gprmc-bestpos.tcp-payload.txt"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["format"], "NMEA+NovAtel");
    assert_eq!(v["counts"]["BESTPOSA"], 40);
    assert_eq!(v["counts"]["GGA"], 40);
    assert_eq!(v["errors"], serde_json::json!({}));
    assert_eq!(v["timeline"][0]["quality"], "single");
}

#[test]
fn inspect_dump_writes_one_json_fix_per_line() {
    let out = bin().args(["inspect", "--dump"]).arg(root().join("fixtures/gnss/nmea.log")).output().unwrap();
    assert!(out.status.success());
    let lines: Vec<serde_json::Value> = text(&out.stdout).lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 120);
    assert!(lines.iter().all(|f| f["quality"] == "rtk_fixed" && f["status"] == 2));
    assert!(text(&out.stderr).contains("fix quality timeline"));
}

#[test]
fn inspect_of_a_file_with_nothing_decodable_exits_3() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("noise.bin");
    std::fs::write(&f, [0u8, 1, 2, 3, 250, 251]).unwrap();
    let out = bin().arg("inspect").arg(&f).output().unwrap();
    assert_eq!(out.status.code(), Some(3));
}

#[test]
fn inspect_summarises_a_lidar_capture_and_dumps_its_scans_as_ply() {
    let pcap = root().join("fixtures/lidar/helios16p/helios16p_derived.pcap");
    let out = bin().args(["inspect", "--json"]).arg(&pcap).output().unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["format"], "pcap");
    assert_eq!(v["counts"]["MSOP"], 750);
    assert_eq!(v["counts"]["DIFOP"], 1);
    assert_eq!(v["errors"], serde_json::json!({}));

    let dir = tempfile::tempdir().unwrap();
    let out = bin().args(["inspect", "--dump", "--scans-out"]).arg(dir.path()).arg(&pcap).output().unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    let mut plys: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().path()).collect();
    plys.sort();
    assert_eq!(plys.len(), v["scans"].as_array().unwrap().len());
    let head = std::fs::read(&plys[1]).unwrap();
    assert!(head.starts_with(b"ply\nformat binary_little_endian 1.0\n"));
    let points = v["scans"][1]["points"].as_u64().unwrap();
    assert!(String::from_utf8_lossy(&head[..400]).contains(&format!("element vertex {points}")));
}

#[test]
fn inspect_dump_of_a_capture_needs_a_folder() {
    let pcap = root().join("fixtures/lidar/vlp16-dual/vlp16_dual_derived.pcap");
    let out = bin().args(["inspect", "--dump"]).arg(&pcap).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("--scans-out"));
}

/// The one table of exit codes: the README's, the `--help` text's, and a command that ends with each.
#[test]
fn the_exit_codes_are_the_readmes_and_every_one_happens() {
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    let rows: Vec<(i32, String)> = readme
        .lines()
        .skip_while(|l| !l.starts_with("| exit status |"))
        .skip(2)
        .take_while(|l| l.starts_with('|'))
        .map(|l| {
            let cells: Vec<&str> = l.trim_matches('|').split('|').map(str::trim).collect();
            (cells[0].parse().unwrap(), cells[1].to_owned())
        })
        .collect();
    let codes: Vec<i32> = rows.iter().map(|r| r.0).collect();
    assert_eq!(codes, [0, 1, 2, 3], "{rows:?}");
    let help = text(&bin().arg("--help").output().unwrap().stdout);
    for (code, meaning) in &rows[1..] {
        assert!(
            help.contains(&format!("{code} {meaning}"))
                || help.contains(&format!("{code} {}", meaning.replace("failed", "failure"))),
            "--help lacks `{code} {meaning}`: {help}"
        );
    }
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().to_str().unwrap();
    assert_eq!(
        bin().args(["check-config", root().join("config.toml").to_str().unwrap()]).output().unwrap().status.code(),
        Some(0)
    );
    assert_eq!(
        bin().args(["control", "track", "--out", out, "--max-duration", "5"]).output().unwrap().status.code(),
        Some(1)
    );
    assert_eq!(
        bin().args(["control", "track", "--out", out, "--max-duration", "-5"]).output().unwrap().status.code(),
        Some(2)
    );
    assert_eq!(run_with_stdin(&["geo", "forward"], "40,abc\n").status.code(), Some(3));
}
