//! `recording.json`: what a recording folder holds and the one [`TimeBase`] of its streams.
//!
//! ```json
//! {"format":"orchard-nav recording","version":1,"time_base":{"unix_ns_at_zero":1715679000000000000},
//!  "source":"orchard-nav simulate (paper, seed 1)","streams":{"gnss":"gnss.raw","imu":"imu.csv","lidar":"lidar.pcap"}}
//! ```
//!
//! Every stamp in the folder's streams is on the run's axis (see [`time`](crate::time)): `gnss.raw`
//! and `imu.csv` store stamps, `lidar.pcap` stores time base + stamp as its capture times. A folder
//! written before the manifest existed takes its time base from the `start_unix_s` of its `gnss.raw`
//! header, which was the same number.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::{RawReader, RecordError};
use crate::time::TimeBase;

/// The manifest's file name.
pub const MANIFEST: &str = "recording.json";
const FORMAT: &str = "orchard-nav recording";
const VERSION: u32 = 1;
/// Longest manifest read (it is a few hundred bytes).
const MAX_MANIFEST_LEN: u64 = 64 * 1024;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub format: String,
    pub version: u32,
    pub time_base: TimeBase,
    /// Who wrote it.
    pub source: String,
    /// Stream name (`lidar`, `gnss`, `imu`) → file name in the folder.
    pub streams: BTreeMap<String, String>,
}

impl Manifest {
    pub fn new(time_base: TimeBase, source: impl Into<String>, streams: &[(&str, &str)]) -> Manifest {
        Manifest {
            format: FORMAT.into(),
            version: VERSION,
            time_base,
            source: source.into(),
            streams: streams.iter().map(|(k, v)| ((*k).to_owned(), (*v).to_owned())).collect(),
        }
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string(self).unwrap_or_default() + "\n"
    }

    pub fn from_json(text: &str) -> Result<Manifest, RecordError> {
        let m: Manifest = serde_json::from_str(text).map_err(|e| RecordError::Manifest(e.to_string()))?;
        if m.format != FORMAT {
            return Err(RecordError::Manifest(format!("format `{}` is not `{FORMAT}`", m.format)));
        }
        if m.version != VERSION {
            return Err(RecordError::Manifest(format!("version {}: this build reads version {VERSION}", m.version)));
        }
        Ok(m)
    }
}

/// A recording folder.
#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    pub dir: PathBuf,
    pub manifest: Manifest,
}

impl Recording {
    /// Reads the folder's manifest, or derives it from `gnss.raw`'s header in a folder without one.
    pub fn open(dir: &Path) -> Result<Recording, RecordError> {
        let path = dir.join(MANIFEST);
        let manifest = match std::fs::metadata(&path) {
            Ok(meta) if meta.len() > MAX_MANIFEST_LEN => {
                return Err(RecordError::Manifest(format!("{} bytes, more than {MAX_MANIFEST_LEN}", meta.len())));
            }
            Ok(_) => Manifest::from_json(&std::fs::read_to_string(&path)?)?,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Self::derived(dir)?,
            Err(e) => return Err(e.into()),
        };
        Ok(Recording { dir: dir.to_owned(), manifest })
    }

    fn derived(dir: &Path) -> Result<Manifest, RecordError> {
        let raw = RawReader::new(std::io::BufReader::new(std::fs::File::open(dir.join("gnss.raw"))?))?;
        let start = raw.header().start_unix_s.ok_or_else(|| {
            RecordError::Manifest(format!("no {MANIFEST}, and gnss.raw's header has no start_unix_s"))
        })?;
        let base = TimeBase::from_unix_s(start)
            .ok_or_else(|| RecordError::Manifest(format!("gnss.raw's start_unix_s {start} is not a date")))?;
        let streams: Vec<(&str, &str)> = [("lidar", "lidar.pcap"), ("gnss", "gnss.raw"), ("imu", "imu.csv")]
            .into_iter()
            .filter(|(_, f)| dir.join(f).exists())
            .collect();
        Ok(Manifest::new(base, raw.header().source.clone().unwrap_or_default(), &streams))
    }

    pub fn time_base(&self) -> TimeBase {
        self.manifest.time_base
    }

    /// The file of stream `name`, if the recording has it.
    pub fn stream(&self, name: &str) -> Option<PathBuf> {
        self.manifest.streams.get(name).map(|f| self.dir.join(f))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_manifest_reads_back_and_refuses_other_formats_and_versions() {
        let m = Manifest::new(TimeBase { unix_ns_at_zero: 7 }, "test", &[("gnss", "gnss.raw")]);
        assert_eq!(Manifest::from_json(&m.to_json()).unwrap(), m);
        assert!(Manifest::from_json(&m.to_json().replace("\"version\":1", "\"version\":2")).is_err());
        assert!(Manifest::from_json(&m.to_json().replace("orchard-nav recording", "x")).is_err());
        assert!(Manifest::from_json("{").is_err());
    }
}
