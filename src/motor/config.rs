//! `[motor]`: the drive, its transport, and the conversion from track speed to command.

use serde::{Deserialize, Serialize};

use crate::config::{Invalid, check};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MotorConfig {
    /// Serial device of the USB–CAN (SLCAN) adapter.
    pub port: String,
}

impl Default for MotorConfig {
    fn default() -> Self {
        MotorConfig { port: "/dev/orchard-can".into() }
    }
}

impl MotorConfig {
    pub(crate) fn validate(&self, e: &mut Vec<Invalid>) {
        check(e, !self.port.is_empty(), "motor.port", "\"\"", "a serial device path".into());
    }
}
