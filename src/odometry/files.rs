//! Cloud files by path (the readers of `cloud_io` take bytes).

use std::io::Read;
use std::path::Path;

use super::cloud_io::{CloudReadError, CloudReadErrorKind, parse_cloud};

/// Largest cloud file read: 512 MiB is some 40 million points as binary floats, beyond any scan.
pub const MAX_CLOUD_BYTES: u64 = 512 << 20;

/// Reads a cloud, choosing the format by content: `ply` magic, a PCD header, otherwise `x y z` text.
pub fn read_cloud(path: &Path) -> Result<Vec<[f64; 3]>, CloudReadError> {
    let name = path.display().to_string();
    let err = |message: String| CloudReadError {
        file: name.clone(),
        line: None,
        field: None,
        kind: CloudReadErrorKind::Io(message),
    };
    let mut bytes = Vec::new();
    std::fs::File::open(path)
        .and_then(|f| f.take(MAX_CLOUD_BYTES + 1).read_to_end(&mut bytes))
        .map_err(|e| err(e.to_string()))?;
    if bytes.len() as u64 > MAX_CLOUD_BYTES {
        return Err(err(format!("more than {MAX_CLOUD_BYTES} bytes: not a scan")));
    }
    parse_cloud(&bytes, &name)
}
