//! Routes as people write them: latitude/longitude waypoints in GeoJSON (RFC 7946: `[lon, lat]`
//! order; a LineString, a MultiLineString, a Feature or a FeatureCollection of them, in order) or
//! CSV (`lat,lon[,speed_mps]`, header optional). Errors name the file and the line (CSV) or the
//! JSON path (GeoJSON) of the offending value.
//!
//! A Feature's properties apply to all its waypoints:
//!
//! | property | value | meaning |
//! |---|---|---|
//! | `speed_mps` | number > 0 | the speed along it |
//! | `section` | `"lane"`, `"turn"` or `"path"` | a lane between two rows, a headland turn, any other path (the default) |
//! | `index` | integer ≥ 0 | which lane (the k-th driven) or turn (from lane k to the next); needed by `lane` and `turn` |
//!
//! The localizer re-anchors at the end of every `lane` (a row end). `route orchard` writes one
//! Feature per lane and turn, so does `simulate` for its scenario's route; a file without sections is
//! one path.

use nalgebra::Point2;
use serde_json::{Value, json};

use super::route::{Route, RouteError, RoutePoint, Section};
use crate::geo::{GeoError, GeoPoint, OdomFrame, ZoneChoice};
use crate::text::{excerpt, shown};

/// One waypoint, with an optional speed and the section of the stretch it starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Waypoint {
    pub geo: GeoPoint,
    pub speed_mps: Option<f64>,
    pub section: Section,
}

/// A route in latitude/longitude.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct GeoRoute {
    pub waypoints: Vec<Waypoint>,
    /// Where each line of a GeoJSON file after the first begins: its first waypoint's index and the
    /// line's JSON path. Between two lines the route jumps; [`GeoRoute::to_route`] refuses a jump
    /// longer than it is allowed.
    pub joins: Vec<(usize, String)>,
}

#[derive(Debug, thiserror::Error)]
pub enum WaypointError {
    #[error("{file}: {source}")]
    Io { file: String, source: std::io::Error },
    #[error("{file}:{line}: field `{field}`: {message}")]
    Csv { file: String, line: usize, field: &'static str, message: String },
    #[error("{file}: at {at}: {message}")]
    GeoJson { file: String, at: String, message: String },
    #[error("{file}: waypoint {index}: {source}")]
    Projection { file: String, index: usize, source: GeoError },
    #[error("{file}: {source}")]
    Shape { file: String, source: RouteError },
    #[error(
        "{file}: at {at}: the line starts {gap_m:.2} m from where the one before it ended (path.max_gap_m = {max_gap_m} m): the route would cross the gap in a straight line"
    )]
    Gap { file: String, at: String, gap_m: f64, max_gap_m: f64 },
    #[error("{file}: waypoint {index}: speed {} m/s is more than vehicle.max_track_speed_mps = {max_mps} m/s", shown(*speed_mps))]
    TooFast { file: String, index: usize, speed_mps: f64, max_mps: f64 },
}

/// A JSON value as an error quotes it: its JSON text (escaped as JSON), cut short however long.
fn quoted(v: &Value) -> String {
    crate::text::truncated(&v.to_string())
}

fn check_lat_lon(lat: f64, lon: f64) -> Result<(), String> {
    if !(lat.is_finite() && lat.abs() <= 90.0) {
        return Err(format!("latitude {} is outside [-90, 90]", shown(lat)));
    }
    if !(lon.is_finite() && lon.abs() <= 180.0) {
        return Err(format!("longitude {} is outside [-180, 180]", shown(lon)));
    }
    Ok(())
}

impl GeoRoute {
    /// Parses CSV `lat,lon[,speed_mps]`. A first line that is not numeric is a header and must name
    /// those columns. Blank lines and lines starting with `#` are skipped.
    pub fn from_csv(text: &str, file: &str) -> Result<GeoRoute, WaypointError> {
        let err = |line: usize, field: &'static str, message: String| WaypointError::Csv {
            file: file.to_owned(),
            line,
            field,
            message,
        };
        let mut waypoints = Vec::new();
        let mut first = true;
        for (n, raw) in text.lines().enumerate() {
            let line = n + 1;
            let row = raw.trim();
            if row.is_empty() || row.starts_with('#') {
                continue;
            }
            let fields: Vec<&str> = row.split(',').map(str::trim).collect();
            if std::mem::take(&mut first) && fields.first().is_some_and(|f| f.parse::<f64>().is_err()) {
                let names = fields.join(",");
                if names != "lat,lon" && names != "lat,lon,speed_mps" {
                    return Err(err(
                        line,
                        "header",
                        format!("found `{}`, expected `lat,lon` or `lat,lon,speed_mps`", excerpt(&names)),
                    ));
                }
                continue;
            }
            if !(2..=3).contains(&fields.len()) {
                return Err(err(line, "row", format!("found {} fields, expected lat,lon[,speed_mps]", fields.len())));
            }
            let num = |i: usize, name: &'static str| -> Result<f64, WaypointError> {
                let f = fields.get(i).copied().unwrap_or("");
                f.parse::<f64>().map_err(|_| err(line, name, format!("found `{}`, expected a number", excerpt(f))))
            };
            let (lat, lon) = (num(0, "lat")?, num(1, "lon")?);
            check_lat_lon(lat, lon).map_err(|m| err(line, if m.starts_with("lat") { "lat" } else { "lon" }, m))?;
            let speed_mps = if fields.len() == 3 {
                let v = num(2, "speed_mps")?;
                if !(v.is_finite() && v > 0.0) {
                    return Err(err(line, "speed_mps", format!("found {}, expected a speed > 0", shown(v))));
                }
                Some(v)
            } else {
                None
            };
            waypoints.push(Waypoint { geo: GeoPoint::new(lat, lon), speed_mps, section: Section::Path });
        }
        Ok(GeoRoute { waypoints, joins: Vec::new() })
    }

    /// Parses GeoJSON. A Feature's `speed_mps` property applies to all its waypoints.
    pub fn from_geojson(text: &str, file: &str) -> Result<GeoRoute, WaypointError> {
        let err =
            |at: &str, message: String| WaypointError::GeoJson { file: file.to_owned(), at: at.to_owned(), message };
        let root: Value = serde_json::from_str(text)
            .map_err(|e| err(&format!("line {} column {}", e.line(), e.column()), e.to_string()))?;
        let mut route = GeoRoute::default();
        route
            .read_object(&root, "", Props::default())
            .map_err(|(at, m)| err(if at.is_empty() { "/" } else { &at }, m))?;
        Ok(route)
    }

    fn read_object(&mut self, v: &Value, at: &str, props: Props) -> Result<(), (String, String)> {
        let kind = v
            .get("type")
            .and_then(Value::as_str)
            .ok_or_else(|| (format!("{at}/type"), "expected a GeoJSON \"type\"".to_owned()))?;
        match kind {
            "FeatureCollection" => {
                let features = v
                    .get("features")
                    .and_then(Value::as_array)
                    .ok_or_else(|| (format!("{at}/features"), "expected an array of features".to_owned()))?;
                for (i, f) in features.iter().enumerate() {
                    self.read_object(f, &format!("{at}/features/{i}"), props)?;
                }
                Ok(())
            }
            "Feature" => {
                let speed = match v.pointer("/properties/speed_mps") {
                    None | Some(Value::Null) => props.speed,
                    Some(s) => match s.as_f64() {
                        Some(x) if x.is_finite() && x > 0.0 => Some(x),
                        _ => {
                            return Err((
                                format!("{at}/properties/speed_mps"),
                                format!("found {}, expected a speed > 0", quoted(s)),
                            ));
                        }
                    },
                };
                let section = match v.pointer("/properties/section") {
                    None | Some(Value::Null) => props.section,
                    Some(kind) => {
                        let kind = kind.as_str().ok_or_else(|| {
                            (format!("{at}/properties/section"), format!("found {}, expected a string", quoted(kind)))
                        })?;
                        let index = match v.pointer("/properties/index") {
                            None | Some(Value::Null) => None,
                            Some(i) => Some(i.as_u64().and_then(|i| u32::try_from(i).ok()).ok_or_else(|| {
                                (
                                    format!("{at}/properties/index"),
                                    format!("found {}, expected an integer ≥ 0", quoted(i)),
                                )
                            })?),
                        };
                        Section::from_parts(kind, index).map_err(|m| (format!("{at}/properties/section"), m))?
                    }
                };
                let geometry = v.get("geometry").ok_or_else(|| (format!("{at}/geometry"), "missing".to_owned()))?;
                self.read_object(geometry, &format!("{at}/geometry"), Props { speed, section })
            }
            "LineString" => self.read_line(v.get("coordinates"), &format!("{at}/coordinates"), props),
            "MultiLineString" => {
                let lines = v
                    .get("coordinates")
                    .and_then(Value::as_array)
                    .ok_or_else(|| (format!("{at}/coordinates"), "expected an array of lines".to_owned()))?;
                for (i, line) in lines.iter().enumerate() {
                    self.read_line(Some(line), &format!("{at}/coordinates/{i}"), props)?;
                }
                Ok(())
            }
            other => Err((
                format!("{at}/type"),
                format!(
                    "found \"{}\", expected a LineString, MultiLineString, Feature or FeatureCollection",
                    excerpt(other)
                ),
            )),
        }
    }

    fn read_line(&mut self, coords: Option<&Value>, at: &str, props: Props) -> Result<(), (String, String)> {
        let coords = coords
            .and_then(Value::as_array)
            .ok_or_else(|| (at.to_owned(), "expected an array of positions".to_owned()))?;
        if !self.waypoints.is_empty() {
            self.joins.push((self.waypoints.len(), at.to_owned()));
        }
        for (i, c) in coords.iter().enumerate() {
            let here = format!("{at}/{i}");
            let pos = c.as_array().filter(|a| (2..=3).contains(&a.len()));
            let lon_lat = pos.and_then(|a| Some((a.first()?.as_f64()?, a.get(1)?.as_f64()?)));
            let (lon, lat) = lon_lat.ok_or_else(|| {
                (here.clone(), format!("found {}, expected [lon, lat] or [lon, lat, alt]", quoted(c)))
            })?;
            check_lat_lon(lat, lon).map_err(|m| (here.clone(), m))?;
            self.waypoints.push(Waypoint {
                geo: GeoPoint::new(lat, lon),
                speed_mps: props.speed,
                section: props.section,
            });
        }
        Ok(())
    }

    /// GeoJSON FeatureCollection. A route of one path without speeds is one LineString Feature with
    /// `properties`; otherwise one Feature per run of waypoints of the same section and speed (each
    /// ending on the first point of the next, so the lines join), with their `section`, `index` and
    /// `speed_mps`, and `properties` on the collection.
    pub fn to_geojson(&self, properties: Value) -> String {
        let coord = |w: &Waypoint| json!([round9(w.geo.lon_deg), round9(w.geo.lat_deg)]);
        let plain = self.waypoints.iter().all(|w| w.section == Section::Path && w.speed_mps.is_none());
        let doc = if plain {
            let coords: Vec<Value> = self.waypoints.iter().map(coord).collect();
            json!({
                "type": "FeatureCollection",
                "features": [{
                    "type": "Feature",
                    "properties": properties,
                    "geometry": { "type": "LineString", "coordinates": coords },
                }],
            })
        } else {
            let mut features = Vec::new();
            let mut start = 0;
            while start < self.waypoints.len() {
                let key = |w: &Waypoint| (w.section, w.speed_mps.map(f64::to_bits));
                let first = self.waypoints.get(start).map(key);
                let end = (start..self.waypoints.len())
                    .find(|&i| self.waypoints.get(i).map(key) != first)
                    .unwrap_or(self.waypoints.len());
                // the run's points, and the next run's first point where its stretch ends
                let stop = (end + 1).min(self.waypoints.len());
                let coords: Vec<Value> =
                    self.waypoints.get(start..stop).unwrap_or_default().iter().map(coord).collect();
                if let Some(w) = self.waypoints.get(start) {
                    let mut p = serde_json::Map::new();
                    p.insert("section".into(), json!(w.section.kind()));
                    if let Some(k) = w.section.index() {
                        p.insert("index".into(), json!(k));
                    }
                    if let Some(v) = w.speed_mps {
                        p.insert("speed_mps".into(), json!(v));
                    }
                    // a last lone point is already the end of the line before it
                    if coords.len() >= 2 {
                        features.push(json!({
                            "type": "Feature",
                            "properties": p,
                            "geometry": { "type": "LineString", "coordinates": coords },
                        }));
                    }
                }
                start = end;
            }
            json!({ "type": "FeatureCollection", "properties": properties, "features": features })
        };
        let mut s = serde_json::to_string_pretty(&doc).unwrap_or_default();
        s.push('\n');
        s
    }

    /// Eq. 12 for a vehicle standing on the first waypoint facing the second: the frame to drive the
    /// route in when no pose is known yet (the demos and the simulator start there).
    pub fn start_frame(&self, zone: ZoneChoice, file: &str) -> Result<OdomFrame, WaypointError> {
        let shape =
            |distinct| WaypointError::Shape { file: file.to_owned(), source: RouteError::TooShort { distinct } };
        let first = self.waypoints.first().ok_or_else(|| shape(0))?.geo;
        let projection = |index, source| WaypointError::Projection { file: file.to_owned(), index, source };
        // a frame facing true north at the first point gives the bearing towards the next distinct one
        let north = OdomFrame::at_start(first, 0.0, zone).map_err(|e| projection(0, e))?;
        for (index, w) in self.waypoints.iter().enumerate().skip(1) {
            let p = north.geo_to_odom(w.geo).map_err(|e| projection(index, e))?;
            if p.coords.norm() > 1e-6 {
                let heading_deg = (-p.y.atan2(p.x)).to_degrees();
                return OdomFrame::at_start(first, heading_deg, zone).map_err(|e| projection(0, e));
            }
        }
        Err(shape(1))
    }

    /// Refuses a waypoint faster than the tracks can go.
    pub fn check_speeds(&self, max_mps: f64, file: &str) -> Result<(), WaypointError> {
        for (index, w) in self.waypoints.iter().enumerate() {
            if let Some(v) = w.speed_mps.filter(|v| *v > max_mps) {
                return Err(WaypointError::TooFast { file: file.to_owned(), index, speed_mps: v, max_mps });
            }
        }
        Ok(())
    }

    /// The route in `frame` (eq. 12: every waypoint projected, translated and rotated). Where a line
    /// of the file begins more than `max_gap_m` from where the one before it ended, the route is
    /// refused: joining them would drive a straight line nobody drew.
    pub fn to_route(&self, frame: &OdomFrame, file: &str, max_gap_m: f64) -> Result<Route, WaypointError> {
        let mut points: Vec<RoutePoint> = Vec::with_capacity(self.waypoints.len());
        let mut joins = self.joins.iter().peekable();
        for (index, w) in self.waypoints.iter().enumerate() {
            let p: Point2<f64> = frame.geo_to_odom(w.geo).map_err(|source| WaypointError::Projection {
                file: file.to_owned(),
                index,
                source,
            })?;
            if let Some((_, at)) = joins.next_if(|(i, _)| *i == index)
                && let Some(before) = points.last()
            {
                let gap_m = (p - before.p).norm();
                if gap_m > max_gap_m {
                    return Err(WaypointError::Gap { file: file.to_owned(), at: at.clone(), gap_m, max_gap_m });
                }
            }
            points.push(RoutePoint { p, speed_mps: w.speed_mps, section: w.section });
        }
        Route::from_points(&points).map_err(|source| WaypointError::Shape { file: file.to_owned(), source })
    }
}

/// What a GeoJSON object hands down to the waypoints in it.
#[derive(Debug, Clone, Copy, Default)]
struct Props {
    speed: Option<f64>,
    section: Section,
}

/// Nine decimals of a degree are 0.1 mm.
fn round9(deg: f64) -> f64 {
    (deg * 1e9).round() / 1e9
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn geojson_is_read_in_lon_lat_order() {
        let text = r#"{"type":"LineString","coordinates":[[116.5,40.1],[116.6,40.2,50.0]]}"#;
        let r = GeoRoute::from_geojson(text, "r.geojson").unwrap();
        assert_eq!(r.waypoints[0].geo, GeoPoint::new(40.1, 116.5));
        assert_eq!(r.waypoints[1].geo, GeoPoint::new(40.2, 116.6));
    }

    #[test]
    fn a_feature_collection_concatenates_its_lines_with_their_speeds() {
        let text = r#"{"type":"FeatureCollection","features":[
            {"type":"Feature","properties":{"speed_mps":0.3},"geometry":{"type":"LineString","coordinates":[[116.5,40.1],[116.6,40.1]]}},
            {"type":"Feature","properties":null,"geometry":{"type":"MultiLineString","coordinates":[[[116.6,40.2]],[[116.5,40.2]]]}}]}"#;
        let r = GeoRoute::from_geojson(text, "r").unwrap();
        assert_eq!(r.waypoints.len(), 4);
        assert_eq!(r.waypoints[1].speed_mps, Some(0.3));
        assert_eq!(r.waypoints[3].speed_mps, None);
        assert_eq!(r.waypoints[3].geo, GeoPoint::new(40.2, 116.5));
    }

    #[test]
    fn geojson_errors_name_the_json_path() {
        let text = r#"{"type":"FeatureCollection","features":[{"type":"Feature","geometry":{"type":"LineString","coordinates":[[116.5,40.1],[116.5,"x"]]}}]}"#;
        let e = GeoRoute::from_geojson(text, "r.geojson").unwrap_err().to_string();
        assert_eq!(
            e,
            r#"r.geojson: at /features/0/geometry/coordinates/1: found [116.5,"x"], expected [lon, lat] or [lon, lat, alt]"#
        );
        let e = GeoRoute::from_geojson(r#"{"type":"Point","coordinates":[1,2]}"#, "p").unwrap_err().to_string();
        assert!(e.contains("at /type: found \"Point\""), "{e}");
        let e = GeoRoute::from_geojson(r#"{"type":"LineString","coordinates":[[1,95]]}"#, "p").unwrap_err().to_string();
        assert!(e.contains("latitude 95 is outside"), "{e}");
        let e = GeoRoute::from_geojson("{\n  oops", "p").unwrap_err().to_string();
        assert!(e.starts_with("p: at line 2 column 3"), "{e}");
    }

    #[test]
    fn csv_takes_an_optional_header_and_speed() {
        let r = GeoRoute::from_csv("lat,lon,speed_mps\n40.1,116.5,0.3\n# note\n\n40.2,116.5,0.25\n", "r.csv").unwrap();
        assert_eq!(r.waypoints.len(), 2);
        assert_eq!(r.waypoints[1].speed_mps, Some(0.25));
        let r = GeoRoute::from_csv("40.1,116.5\n40.2,116.5\n", "r.csv").unwrap();
        assert_eq!(r.waypoints[0].speed_mps, None);
    }

    #[test]
    fn csv_errors_name_the_line_and_field() {
        let e = GeoRoute::from_csv("lat,lon\n40.1,116.5\n40.2,east\n", "r.csv").unwrap_err().to_string();
        assert_eq!(e, "r.csv:3: field `lon`: found `east`, expected a number");
        let e = GeoRoute::from_csv("latitude,longitude\n", "r.csv").unwrap_err().to_string();
        assert!(e.starts_with("r.csv:1: field `header`"), "{e}");
        let e = GeoRoute::from_csv("40.1,116.5,0\n", "r.csv").unwrap_err().to_string();
        assert_eq!(e, "r.csv:1: field `speed_mps`: found 0, expected a speed > 0");
        let e = GeoRoute::from_csv("40.1\n", "r.csv").unwrap_err().to_string();
        assert!(e.contains("found 1 fields"), "{e}");
        let e = GeoRoute::from_csv("91,116\n", "r.csv").unwrap_err().to_string();
        assert!(e.contains("field `lat`"), "{e}");
    }

    #[test]
    fn geojson_written_reads_back_to_a_tenth_of_a_millimetre() {
        let r = GeoRoute::from_csv("40.123456789,116.5\n40.2,116.55\n", "r").unwrap();
        let back = GeoRoute::from_geojson(&r.to_geojson(json!({})), "r").unwrap();
        for (a, b) in r.waypoints.iter().zip(&back.waypoints) {
            assert!((a.geo.lat_deg - b.geo.lat_deg).abs() < 1e-9);
            assert!((a.geo.lon_deg - b.geo.lon_deg).abs() < 1e-9);
        }
    }

    #[test]
    fn the_start_frame_faces_along_the_first_leg() {
        let r = GeoRoute::from_csv("40.0,116.0\n40.0,116.0\n40.0005,116.0005\n", "r").unwrap();
        let frame = r.start_frame(ZoneChoice::Auto, "r").unwrap();
        let p = frame.geo_to_odom(r.waypoints[2].geo).unwrap();
        assert!(p.x > 60.0 && p.y.abs() < 1e-6, "{p}");
        let single = GeoRoute::from_csv("40.0,116.0\n40.0,116.0\n", "r").unwrap();
        assert!(single.start_frame(ZoneChoice::Auto, "r").is_err());
    }

    #[test]
    fn projecting_into_the_start_frame_puts_the_route_start_at_the_origin() {
        let r = GeoRoute::from_csv("40.0,116.0\n40.001,116.0\n", "r").unwrap();
        let frame = OdomFrame::at_start(r.waypoints[0].geo, 0.0, ZoneChoice::Auto).unwrap();
        let route = r.to_route(&frame, "r", 1.0).unwrap();
        assert!(route.vertices()[0].coords.norm() < 1e-9);
        // due north, 0.001° of latitude ≈ 111.0 m straight ahead
        assert!((route.vertices()[1].x - 111.03).abs() < 0.05 && route.vertices()[1].y.abs() < 1e-4);
    }

    #[test]
    fn sections_and_speeds_survive_a_round_trip_through_geojson() {
        let w = |lat: f64, speed_mps, section| Waypoint { geo: GeoPoint::new(lat, 116.0), speed_mps, section };
        let r = GeoRoute {
            waypoints: vec![
                w(40.0, Some(0.3), Section::Lane(0)),
                w(40.001, Some(0.3), Section::Lane(0)),
                w(40.002, Some(0.3), Section::Turn(0)),
                w(40.003, Some(0.2), Section::Lane(1)),
                w(40.004, Some(0.2), Section::Lane(1)),
            ],
            joins: Vec::new(),
        };
        let text = r.to_geojson(json!({"name": "x"}));
        let v: Value = serde_json::from_str(&text).unwrap();
        assert_eq!(v["features"].as_array().unwrap().len(), 3);
        assert_eq!(v["features"][1]["properties"], json!({"section": "turn", "index": 0, "speed_mps": 0.3}));
        assert_eq!(
            v["features"][0]["geometry"]["coordinates"].as_array().unwrap().len(),
            3,
            "ends where the turn starts"
        );
        let back = GeoRoute::from_geojson(&text, "r").unwrap();
        let frame = back.start_frame(ZoneChoice::Auto, "r").unwrap();
        let route = back.to_route(&frame, "r", 1.0).unwrap();
        let kinds: Vec<_> = route.sections().iter().map(|s| s.0).collect();
        assert_eq!(kinds, [Section::Lane(0), Section::Turn(0), Section::Lane(1)]);
        assert_eq!(route.speed_mps(3), Some(0.2));
        let bad = text.replace("\"turn\"", "\"row\"");
        let e = GeoRoute::from_geojson(&bad, "r").unwrap_err().to_string();
        assert!(e.contains("/features/1/properties/section") && e.contains("expected `lane`, `turn` or `path`"), "{e}");
    }

    #[test]
    fn lines_far_apart_are_not_joined_and_a_waypoint_too_fast_is_refused() {
        // two parts of a MultiLineString 100 m apart (0.0009° of latitude)
        let text = r#"{"type":"MultiLineString","coordinates":[[[116.0,40.0],[116.0,40.0005]],[[116.0,40.0014],[116.0,40.002]]]}"#;
        let r = GeoRoute::from_geojson(text, "r").unwrap();
        let frame = r.start_frame(ZoneChoice::Auto, "r").unwrap();
        let e = r.to_route(&frame, "r", 1.0).unwrap_err().to_string();
        assert!(e.contains("at /coordinates/1") && e.contains("the line starts 99.9"), "{e}");
        assert!(r.to_route(&frame, "r", 200.0).is_ok(), "allowed when the configuration says so");
        let r = GeoRoute::from_csv("40.0,116.0,0.3\n40.001,116.0,100\n", "r.csv").unwrap();
        let e = r.check_speeds(1.0, "r.csv").unwrap_err().to_string();
        assert_eq!(e, "r.csv: waypoint 1: speed 100 m/s is more than vehicle.max_track_speed_mps = 1 m/s");
    }
}
