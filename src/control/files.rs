//! Route files by path (the rest of `control` takes text and values).

use std::path::Path;

use super::waypoints::{GeoRoute, WaypointError};

impl GeoRoute {
    /// Reads a route file; the format follows the extension (`.csv`, otherwise GeoJSON).
    pub fn load(path: &Path) -> Result<GeoRoute, WaypointError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| WaypointError::Io { file: file.clone(), source })?;
        let is_csv = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("csv"));
        if is_csv { GeoRoute::from_csv(&text, &file) } else { GeoRoute::from_geojson(&text, &file) }
    }
}
