//! The LiDAR's file adapters: a capture file by path, a whole capture inspected, the angle file
//! of `[lidar]`. Everything else in `lidar` takes bytes, readers or datagrams.

use std::io::BufReader;
use std::path::Path;

use super::inspect::{Inspector, LidarReport, inspect_capture};
use super::pcap::{CaptureError, Packets};
use super::pipeline::PcapSource;
use super::{LidarConfig, LidarModel};
use crate::msg::Scan;

impl Packets<BufReader<std::fs::File>> {
    pub fn open(path: &Path) -> Result<Self, CaptureError> {
        Packets::new(BufReader::new(std::fs::File::open(path)?))
    }
}

/// Inspects a whole capture file, handing each scan to `on_scan`. A capture inside a recording
/// folder is read on the recording's time base.
pub fn inspect_file(
    path: &std::path::Path,
    config: &LidarConfig,
    model: Option<LidarModel>,
    mut on_scan: impl FnMut(&Scan),
) -> Result<LidarReport, CaptureError> {
    let mut inspector = Inspector::new(config, model).map_err(CaptureError::Format)?;
    let base = path
        .parent()
        .and_then(|dir| crate::record::Recording::open(dir).ok())
        .filter(|r| r.stream("lidar").is_some_and(|p| p.file_name() == path.file_name()))
        .map(|r| r.time_base());
    let source = PcapSource::new(Packets::open(path)?, base);
    inspect_capture(source, &mut inspector, &mut on_scan)
}

/// Reading `angles_file` when the configuration is loaded.
impl LidarConfig {
    /// Reads and parses `angles_file` into `angles_cdeg` (nothing when it is empty); the error says
    /// why, for the key `lidar.angles_file`.
    pub fn read_angles_file(&mut self) -> Result<(), String> {
        if self.angles_file.is_empty() {
            self.angles_cdeg = None;
            return Ok(());
        }
        if self.model == LidarModel::Vlp16 {
            return Err("an angle file applies to RoboSense models only".into());
        }
        let text = std::fs::read_to_string(&self.angles_file)
            .map_err(|e| format!("cannot read `{}`: {e}", self.angles_file))?;
        let angles = super::helios16p::parse_angle_csv(&text).map_err(|e| format!("`{}`: {e}", self.angles_file))?;
        self.angles_cdeg = Some(angles);
        Ok(())
    }
}
