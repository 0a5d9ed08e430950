//! Cloud files by path (the readers of `cloud_io` take bytes).

use std::path::Path;

use super::cloud_io::{CloudReadError, CloudReadErrorKind, parse_cloud};

/// Reads a cloud, choosing the format by content: `ply` magic, a PCD header, otherwise `x y z` text.
pub fn read_cloud(path: &Path) -> Result<Vec<[f64; 3]>, CloudReadError> {
    let name = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| CloudReadError {
        file: name.clone(),
        line: None,
        field: None,
        kind: CloudReadErrorKind::Io(e.to_string()),
    })?;
    parse_cloud(&bytes, &name)
}
