//! The shipped configuration, and a table of bad ones with the message each must give.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use orchard_nav::config::Config;
use std::path::Path;

fn shipped() -> String {
    std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("config.toml")).unwrap()
}

#[test]
fn the_shipped_config_parses_and_spells_out_the_defaults() {
    let c = Config::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("config.toml")).unwrap();
    assert_eq!(c, Config::default());
}

#[test]
fn the_shipped_config_documents_every_key_it_sets() {
    // each `key = value` line follows a comment line
    let text = shipped();
    let lines: Vec<&str> = text.lines().collect();
    for (i, line) in lines.iter().enumerate() {
        let is_key = !line.starts_with('#') && !line.starts_with('[') && line.contains(" = ");
        if is_key {
            assert!(lines[i - 1].starts_with('#'), "config.toml:{}: `{line}` has no comment above it", i + 1);
        }
    }
}

/// Replaces the line that starts with `key =` in the shipped file by `line`.
fn with(key: &str, line: &str) -> String {
    let text = shipped();
    let prefix = format!("{key} =");
    assert!(text.lines().any(|l| l.starts_with(&prefix)), "no key {key}");
    text.lines().map(|l| if l.starts_with(&prefix) { line } else { l }).collect::<Vec<_>>().join("\n")
}

fn error(text: &str) -> String {
    Config::from_toml(text, Path::new("vehicle.toml")).unwrap_err().to_string()
}

fn line_of(text: &str, needle: &str) -> usize {
    text.lines().position(|l| l.starts_with(needle)).unwrap() + 1
}

#[test]
fn bad_configs_name_file_line_column_key_found_and_expected() {
    let cases: &[(&str, &str, &str)] = &[
        ("period_ms", "period_ms = 0", "`control.period_ms`: found 0, expected an integer in 20..=1000"),
        (
            "period_ms",
            "period_ms = \"fast\"",
            "`control.period_ms`: found string \"fast\", expected a whole number ≥ 0",
        ),
        ("period_ms", "perod_ms = 250", "`control.perod_ms`: unknown field `perod_ms`, expected one of"),
        (
            "track_centre_distance_m",
            "track_centre_distance_m = -0.6",
            "`vehicle.track_centre_distance_m`: found -0.6, expected a number in (0.1, 5]",
        ),
        ("zone", "zone = 0", "`geo.zone`: found integer `0`, expected \"auto\" or a zone number 1..=60"),
        ("zone", "zone = \"north\"", "`geo.zone`: found string \"north\", expected \"auto\" or a zone number"),
        (
            "cruise_speed_mps",
            "cruise_speed_mps = 1.5",
            "`path.cruise_speed_mps`: found 1.5, expected at most vehicle.max_track_speed_mps = 1",
        ),
        (
            "search_window_m",
            "search_window_m = 0.3",
            "`path.search_window_m`: found 0.3, expected at least twice the distance driven in one control period",
        ),
        (
            "max_steer_mps",
            "max_steer_mps = 2.5",
            "`control.max_steer_mps`: found 2.5, expected at most 2 × vehicle.max_track_speed_mps = 2",
        ),
        (
            "pivot_exit_heading_deg",
            "pivot_exit_heading_deg = 60.0",
            "`control.pivot_exit_heading_deg`: found 60, expected a number in (0, control.pivot_enter_heading_deg = 50)",
        ),
        (
            "preset",
            "preset = \"fast\"",
            "`control.preset`: unknown variant `fast`, expected one of `tuned`, `robust`, `paper`",
        ),
        (
            "max_approach_angle_deg",
            "max_approach_angle_deg = 120.0",
            "`control.max_approach_angle_deg`: found 120, expected a number in (0, 90]",
        ),
        ("max_line_len", "max_line_len = 40", "`gnss.max_line_len`: found 40, expected a length in 90..=4096 bytes"),
        (
            "receiver",
            "receiver = \"ublox\"",
            "`gnss.receiver`: unknown variant `ublox`, expected one of `auto`, `nmea`, `novatel`, `fpd`, `chc`",
        ),
        ("4B", "4B = \"rtk\"", "`gnss.fpd_status.4B`: unknown variant `rtk`, expected one of `no_fix`"),
        (
            "command_timeout_ms",
            "command_timeout_ms = 400",
            "`motor.safety.command_timeout_ms`: found 400, expected at least twice control.period_ms = 250 ms",
        ),
        (
            "curvature_feedforward",
            "curvature_feedforward = 1",
            "`control.curvature_feedforward`: found integer `1`, expected a boolean",
        ),
        ("voxel_m", "voxel_m = 0.0", "`odometry.voxel_m`: found 0, expected a number in (0, 10]"),
        ("neighbors", "neighbors = 2", "`odometry.neighbors`: found 2, expected an integer in 5..=100"),
        (
            "max_correspondence_m",
            "max_correspondence_m = -1.0",
            "`odometry.max_correspondence_m`: found -1, expected a number in (0, 100]",
        ),
        ("max_iterations", "max_iterations = 0", "`odometry.max_iterations`: found 0, expected an integer in 1..=1000"),
        (
            "rotation_eps_deg",
            "rotation_eps_deg = 20.0",
            "`odometry.rotation_eps_deg`: found 20, expected a number in (0, 10]",
        ),
        (
            "translation_eps_m",
            "translation_eps_m = 0.0",
            "`odometry.translation_eps_m`: found 0, expected a number in (0, 1]",
        ),
        ("threads", "threads = 0", "`odometry.threads`: found 0, expected an integer in 1..=16"),
        (
            "robust_kernel",
            "robust_kernel = \"tukey\"",
            "`odometry.robust_kernel`: unknown variant `tukey`, expected one of `none`, `huber`, `cauchy`",
        ),
        (
            "robust_kernel_width",
            "robust_kernel_width = -2.0",
            "`odometry.robust_kernel_width`: found -2, expected a number in (0, 1000]",
        ),
        (
            "keyframe_angle_deg",
            "keyframe_angle_deg = 200.0",
            "`odometry.keyframe_angle_deg`: found 200, expected a number in (0, 180]",
        ),
        (
            "ground",
            "ground = \"flat\"",
            "`odometry.ground`: unknown variant `flat`, expected one of `keep`, `remove`, `sparse`, `split`",
        ),
        (
            "local_map_keyframes",
            "local_map_keyframes = 0",
            "`odometry.local_map_keyframes`: found 0, expected an integer in 1..=100",
        ),
        (
            "degeneracy_ratio",
            "degeneracy_ratio = 2.0",
            "`odometry.degeneracy_ratio`: found 2, expected a number in (0, 1]",
        ),
    ];
    for (key, line, expected) in cases {
        let text = with(key, line);
        let msg = error(&text);
        let at = line_of(&text, line);
        let prefix = format!("vehicle.toml:{at}:");
        assert!(msg.starts_with(&prefix), "{line}: `{msg}` should start with `{prefix}`");
        assert!(msg.contains(expected), "{line}: `{msg}` should contain `{expected}`");
    }
}

#[test]
fn an_unknown_section_and_a_syntax_error_are_located() {
    let msg = error("[vehicle]\ntrack_centre_distance_m = 0.6\n[motors]\nx = 1\n");
    assert!(msg.starts_with("vehicle.toml:3:"), "{msg}");
    assert!(msg.contains("unknown field `motors`"), "{msg}");
    let msg = error("[control]\nperiod_ms = = 250\n");
    assert!(msg.starts_with("vehicle.toml:2:"), "{msg}");
}

#[test]
fn a_value_left_to_its_default_still_names_the_key_it_conflicts_with() {
    // the steering bound is left at its default 1.2 m/s, the file lowers the speed limit under it:
    // the error points at the line the file did set
    let msg = error("[vehicle]\nmax_track_speed_mps = 0.4\n");
    assert_eq!(
        msg,
        "vehicle.toml:2:23: `control.max_steer_mps`: found 1.2, expected at most 2 × vehicle.max_track_speed_mps = 0.8 \
         (u = v_left − v_right)"
    );
}

#[test]
fn a_missing_file_is_an_error_naming_it() {
    let msg = Config::load(Path::new("no/such/config.toml")).unwrap_err().to_string();
    assert!(msg.starts_with("no/such/config.toml: cannot read:"), "{msg}");
}
