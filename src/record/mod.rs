//! Recordings: what a device sent, byte for byte, with the time each chunk was received, so that
//! `inspect`, the replay and the tests can feed the same decoders the vehicle runs, at the same
//! times.
//!
//! A recording folder holds one file per device, and a manifest:
//! - `recording.json`: the time base of every stamp in the folder and the list of its streams
//!   ([`manifest`]);
//! - `lidar.pcap`: the LiDAR's datagrams, capture time = time base + stamp;
//! - `gnss.raw`: the receiver's serial byte stream in the raw-bytes format ([`raw`]);
//! - `imu.csv`: the IMU's samples, one line each ([`imu_csv`]).
//!
//! # The raw-bytes format, version 1
//!
//! ```text
//! "ORCHARD-RAW 1\n"                      magic line: name, space, version, LF (14 bytes)
//! {"device":"gnss",…}\n                  header: one line of JSON (RawHeader), at most 4096 bytes
//! record*                                until the end of the file
//!
//! record:
//!   0   u64 LE   stamp_ns   receive time of the chunk's last byte, ns on the recorder's monotonic
//!                           clock; never decreasing from one record to the next
//!   8   u32 LE   length     1 ..= 1 MiB
//!   12  [u8]     bytes      exactly as read from the port
//! ```
//!
//! The header says what was recorded (`device`) and, when the recorder knew it, the UTC time of
//! stamp 0 (`start_unix_s`, seconds since 1970), so that receive stamps can be set against the
//! times inside the sentences. A reader ignores header keys it does not know. A file cut short (the
//! recorder killed mid-write) reads up to its last whole record and then reports where it was cut.
//! Little-endian binary records keep a 10 Hz receiver's overhead at 12 bytes an epoch; the text
//! header keeps the file identifiable with `head -2`.

pub mod atomic;
pub mod imu_csv;
pub mod manifest;
pub mod raw;

pub use imu_csv::{IMU_CSV_HEADER, ImuCsvReader, ImuCsvWriter};
pub use manifest::{MANIFEST, Manifest, Recording};
pub use raw::{MAGIC, RawHeader, RawReader, RawRecord, RawWriter, is_raw};

/// What can go wrong reading or writing a recording.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("I/O: {0}")]
    Io(#[from] std::io::Error),
    #[error("not an orchard-nav raw recording (no \"ORCHARD-RAW \" magic line)")]
    BadMagic,
    #[error("raw recording version {0}: this build reads version 1")]
    Version(String),
    #[error("bad header line: {0}")]
    Header(String),
    #[error("record {record} at byte {offset}: the file ends inside it (cut short?)")]
    Truncated { record: u64, offset: u64 },
    #[error("record {record} at byte {offset}: length {length} is not in 1..=1048576")]
    Length { record: u64, offset: u64, length: u32 },
    #[error("record {record} at byte {offset}: stamp {stamp_ns} ns is before the previous one ({previous_ns} ns)")]
    StampWentBack { record: u64, offset: u64, stamp_ns: u64, previous_ns: u64 },
    #[error("bad recording.json: {0}")]
    Manifest(String),
    #[error("imu.csv line {line}: {message}")]
    Csv { line: u64, message: String },
}

/// Smallest, median and largest of a set of values.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Spread {
    pub min: f64,
    pub median: f64,
    pub max: f64,
}

impl Spread {
    pub fn of(mut values: Vec<f64>) -> Option<Spread> {
        values.sort_by(f64::total_cmp);
        Some(Spread { min: *values.first()?, median: *values.get(values.len() / 2)?, max: *values.last()? })
    }
}
