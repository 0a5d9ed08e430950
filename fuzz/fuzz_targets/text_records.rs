//! The text and record readers of recordings: `imu.csv`, TUM trajectories, the raw-bytes recording
//! (`gnss.raw`) and the recording manifest, on arbitrary bytes: a value or a typed error with its
//! line, never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use orchard_nav::eval::tum;
use orchard_nav::record::{ImuCsvReader, Manifest, RawReader};

fuzz_target!(|data: &[u8]| {
    let Some((pick, rest)) = data.split_first() else { return };
    match pick % 4 {
        0 => {
            let mut bytes = orchard_nav::record::IMU_CSV_HEADER.as_bytes().to_vec();
            bytes.push(b'\n');
            bytes.extend_from_slice(rest);
            if let Ok(reader) = ImuCsvReader::new(bytes.as_slice()) {
                for s in reader {
                    if s.is_err() {
                        break;
                    }
                }
            }
        }
        1 => {
            let _ = tum::read(rest, "fuzz.tum");
        }
        2 => {
            let mut bytes = b"ORCHARD-RAW 1\n{\"device\":\"gnss\"}\n".to_vec();
            bytes.extend_from_slice(rest);
            if let Ok(reader) = RawReader::new(bytes.as_slice()) {
                for r in reader {
                    if r.is_err() {
                        break;
                    }
                }
            }
        }
        _ => {
            if let Ok(text) = std::str::from_utf8(rest) {
                let _ = Manifest::from_json(text);
            }
        }
    }
});
