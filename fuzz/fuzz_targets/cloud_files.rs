//! The point-cloud readers (PLY, PCD, `x y z` text) on arbitrary bytes: never a panic; the first
//! byte picks the format's magic so that every parser sees garbage after a plausible start.
#![no_main]

use libfuzzer_sys::fuzz_target;
use orchard_nav::odometry::cloud_io::parse_cloud;

fuzz_target!(|data: &[u8]| {
    let Some((pick, rest)) = data.split_first() else { return };
    let prefix: &[u8] = match pick % 3 {
        0 => b"ply\n",
        1 => b"VERSION 0.7\n",
        _ => b"",
    };
    let mut bytes = prefix.to_vec();
    bytes.extend_from_slice(rest);
    if let Ok(points) = parse_cloud(&bytes, "fuzz") {
        assert!(points.len() <= bytes.len());
    }
});
