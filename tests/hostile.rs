//! What a hostile user feeds the commands, item by item of the hardening issue: each test failed
//! before its fix. Exit status: 0 done, 1 failed while running, 2 bad usage or configuration, 3 bad
//! input data (`cli::Exit`, the README's table).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::OnceLock;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_orchard-nav"))
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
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
