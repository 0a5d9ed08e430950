//! `[lidar]`: the sensor model and its UDP ports.

use serde::{Deserialize, Serialize};

use crate::config::{Invalid, check};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LidarConfig {
    /// UDP port of the MSOP (point data) packets.
    pub msop_port: u16,
    /// UDP port of the DIFOP (device information) packets.
    pub difop_port: u16,
}

impl Default for LidarConfig {
    fn default() -> Self {
        LidarConfig { msop_port: 6699, difop_port: 7788 }
    }
}

impl LidarConfig {
    pub(crate) fn validate(&self, e: &mut Vec<Invalid>) {
        check(e, self.msop_port != 0, "lidar.msop_port", self.msop_port, "a UDP port 1..=65535".into());
        check(e, self.difop_port != 0, "lidar.difop_port", self.difop_port, "a UDP port 1..=65535".into());
    }
}
