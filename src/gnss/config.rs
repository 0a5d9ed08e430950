//! `[gnss]`: the receiver's serial port and formats.

use serde::{Deserialize, Serialize};

use crate::config::{Invalid, check};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GnssConfig {
    /// Serial device of the receiver.
    pub port: String,
    /// Baud rate of the receiver's output port.
    pub baud: u32,
}

impl Default for GnssConfig {
    fn default() -> Self {
        GnssConfig { port: "/dev/orchard-gnss".into(), baud: 115_200 }
    }
}

impl GnssConfig {
    pub(crate) fn validate(&self, e: &mut Vec<Invalid>) {
        check(e, !self.port.is_empty(), "gnss.port", "\"\"", "a serial device path".into());
        check(
            e,
            (1200..=4_000_000).contains(&self.baud),
            "gnss.baud",
            self.baud,
            "a baud rate in 1200..=4000000".into(),
        );
    }
}
