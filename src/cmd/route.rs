//! `orchard-nav route orchard`: a serpentine route through parallel rows, as GeoJSON on stdout.

use clap::{Subcommand, ValueEnum};
use serde_json::json;
use std::io::Write;
use std::path::Path;

use orchard_nav::config::Config;
use orchard_nav::control::orchard::{OrchardLayout, Side};
use orchard_nav::geo::GeoPoint;

use super::common::{Command, load_config};
use super::parse::{count, excerpt, number};
use crate::exit::{Exit, Failure, Status};

/// Generate routes.
#[derive(Debug, Subcommand)]
pub enum RouteCommand {
    /// A serpentine route through the lanes between parallel tree rows, joined by headland U-turns,
    /// as GeoJSON on stdout: one Feature per lane and turn.
    ///
    /// Example (the paper's orchard: 5 rows, 4 lanes): orchard-nav route orchard --rows 5 --spacing 3.5
    /// --length 90 --start 40.1786,116.4497 --bearing 12 > route.geojson
    Orchard {
        /// Number of tree rows (2..=201): the route drives the lanes between them, one fewer.
        #[arg(long, value_parser = tree_rows, required_unless_present = "lanes", conflicts_with = "lanes")]
        rows: Option<usize>,
        /// Number of lanes to drive (1..=200), instead of --rows.
        #[arg(long, value_parser = lanes)]
        lanes: Option<usize>,
        /// Distance between neighbouring rows (m, 0.5..=20).
        #[arg(long, value_parser = row_spacing_m)]
        spacing: f64,
        /// Length of each lane (m, 1..=2000).
        #[arg(long, value_parser = row_length_m)]
        length: f64,
        /// Start of the first pass, LAT,LON in degrees.
        #[arg(long, value_parser = parse_lat_lon, value_name = "LAT,LON", allow_hyphen_values = true)]
        start: GeoPoint,
        /// Direction of the first lane, degrees clockwise from true north.
        #[arg(long, allow_hyphen_values = true, value_parser = bearing_deg)]
        bearing: f64,
        /// Radius of the headland turns (m, at most half the spacing); 0 for pivot turns on the spot.
        /// Default: half the spacing.
        #[arg(long, value_parser = turn_radius_m)]
        turn_radius: Option<f64>,
        /// Side of the first pass on which the following passes lie, looking along the bearing.
        #[arg(long, value_enum, default_value_t = SideArg::Right)]
        side: SideArg,
    },
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum SideArg {
    Right,
    Left,
}

/// Tree rows of an orchard route: 2 (one lane) to 201.
fn tree_rows(s: &str) -> Result<usize, String> {
    count(s, 2, 201).map(|v| v as usize)
}

fn lanes(s: &str) -> Result<usize, String> {
    count(s, 1, 200).map(|v| v as usize)
}

/// Distance between rows: what an orchard's rows are (0.5 m to 20 m).
fn row_spacing_m(s: &str) -> Result<f64, String> {
    number(s, 0.5, 20.0, "metres")
}

/// Length of a row: 1 m to 2 km.
fn row_length_m(s: &str) -> Result<f64, String> {
    number(s, 1.0, 2000.0, "metres")
}

fn turn_radius_m(s: &str) -> Result<f64, String> {
    number(s, 0.0, 10.0, "metres")
}

fn bearing_deg(s: &str) -> Result<f64, String> {
    number(s, -360.0, 360.0, "degrees")
}

fn parse_lat_lon(s: &str) -> Result<GeoPoint, String> {
    let (lat, lon) = s.split_once(',').ok_or_else(|| format!("found `{}`, expected LAT,LON", excerpt(s)))?;
    let lat: f64 = lat.trim().parse().map_err(|_| format!("latitude `{}` is not a number", excerpt(lat)))?;
    let lon: f64 = lon.trim().parse().map_err(|_| format!("longitude `{}` is not a number", excerpt(lon)))?;
    if !(lat.abs() <= 90.0 && lon.abs() <= 180.0) {
        return Err(format!("{lat},{lon} is not a latitude,longitude in degrees"));
    }
    Ok(GeoPoint::new(lat, lon))
}

/// The route in `[geo] zone` (auto: the start's zone).
impl Command for RouteCommand {
    fn run(self, config: Option<&Path>) -> Result<(), Failure> {
        run(self, &load_config(config)?)
    }
}

fn run(cmd: RouteCommand, config: &Config) -> Result<(), Failure> {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lat_lon_arguments_are_checked() {
        assert_eq!(parse_lat_lon("40.1,116.2").unwrap(), GeoPoint::new(40.1, 116.2));
        assert!(parse_lat_lon("40.1").is_err());
        assert!(parse_lat_lon("95,116").is_err());
        assert!(parse_lat_lon("a,b").is_err());
    }
}
