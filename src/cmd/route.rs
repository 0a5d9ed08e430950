//! `orchard-nav route orchard`: a serpentine route through parallel rows, as GeoJSON on stdout.

use serde_json::json;
use std::io::Write;

use orchard_nav::config::Config;
use orchard_nav::control::orchard::{OrchardLayout, Side};

use crate::cli::{Exit, Failure, RouteCommand, SideArg, Status};

/// The route in `[geo] zone` (auto: the start's zone).
pub fn run(cmd: RouteCommand, config: &Config) -> Result<(), Failure> {
    let RouteCommand::Orchard { rows, lanes, spacing, length, start, bearing, turn_radius, side } = cmd;
    // tree rows bound the lanes: n rows, n − 1 lanes between them
    let passes = lanes.or(rows.map(|r| r.saturating_sub(1))).unwrap_or(1);
    let layout = OrchardLayout {
        passes,
        spacing_m: spacing,
        length_m: length,
        start,
        bearing_deg: bearing,
        turn_radius_m: turn_radius.unwrap_or(spacing / 2.0),
        side: match side {
            SideArg::Right => Side::Right,
            SideArg::Left => Side::Left,
        },
    };
    let (geo, length_m) = layout.serpentine(config.geo.zone.0).status(Exit::Usage)?;
    let properties = json!({
        "name": "orchard serpentine",
        "passes": layout.passes,
        "spacing_m": layout.spacing_m,
        "row_length_m": layout.length_m,
        "bearing_deg": layout.bearing_deg,
        "turn_radius_m": layout.turn_radius_m,
        "side": layout.side,
        "length_m": (length_m * 1000.0).round() / 1000.0,
    });
    let mut out = std::io::stdout().lock();
    out.write_all(geo.to_geojson(properties).as_bytes()).status(Exit::Failed)?;
    tracing::info!(
        "{} passes, {} turns, {:.1} m, {} waypoints",
        layout.passes,
        layout.passes.saturating_sub(1),
        length_m,
        geo.waypoints.len()
    );
    Ok(())
}
