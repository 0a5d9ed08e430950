//! Route files by path (the rest of `control` takes text and values).

use std::io::Read;
use std::path::Path;

use super::waypoints::{GeoRoute, WaypointError};

/// Longest route file read: 64 MiB is a million waypoints.
pub const MAX_ROUTE_BYTES: u64 = 64 << 20;

impl GeoRoute {
    /// Reads a route file (`-`: standard input); the format follows the extension (`.csv`, otherwise
    /// GeoJSON; from standard input, by its first character).
    pub fn load(path: &Path) -> Result<GeoRoute, WaypointError> {
        let file = path.display().to_string();
        let io = |source| WaypointError::Io { file: file.clone(), source };
        let mut bytes = Vec::new();
        let read = if path == Path::new("-") {
            std::io::stdin().lock().take(MAX_ROUTE_BYTES + 1).read_to_end(&mut bytes)
        } else {
            std::fs::File::open(path).and_then(|f| f.take(MAX_ROUTE_BYTES + 1).read_to_end(&mut bytes))
        };
        read.map_err(io)?;
        if bytes.len() as u64 > MAX_ROUTE_BYTES {
            return Err(io(std::io::Error::other(format!("more than {MAX_ROUTE_BYTES} bytes: not a route"))));
        }
        let text = String::from_utf8(bytes).map_err(|e| {
            io(std::io::Error::other(format!("not UTF-8 text (at byte {})", e.utf8_error().valid_up_to())))
        })?;
        let is_csv = if path == Path::new("-") {
            !text.trim_start().starts_with('{')
        } else {
            path.extension().is_some_and(|e| e.eq_ignore_ascii_case("csv"))
        };
        if is_csv { GeoRoute::from_csv(&text, &file) } else { GeoRoute::from_geojson(&text, &file) }
    }
}
