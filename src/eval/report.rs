//! What the `control` commands write: CSV of every control period, an SVG plot, and a JSON summary.

use serde::Serialize;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::metrics::ErrorStats;
use super::metrics::{StepFigures, step_figures, swing_past_zero};
use super::svg::{Panel, Series, Style, render};
use crate::control::route::Route;
use crate::control::tracker::TrackerMode;
use crate::control::tracker::TrackerOutput;
use crate::geo::Pose2;
use crate::record::atomic::{OutputError, write_atomic};

/// One control period of a closed-loop run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopSample {
    pub t_s: f64,
    /// True pose at the tick (what the tracker saw).
    pub pose: Pose2,
    pub out: TrackerOutput,
}

/// Step-response figures of a run: lateral (rise, overshoot, settling to ±2 cm, steady state over
/// the last 2 s) and heading (peak, and swing past straight after the peak).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StepResponse {
    pub lateral: StepFigures,
    pub heading_peak_rad: f64,
    pub heading_overshoot_rad: f64,
}

impl StepResponse {
    pub fn of(samples: &[LoopSample]) -> Self {
        let t: Vec<f64> = samples.iter().map(|s| s.t_s).collect();
        let d: Vec<f64> = samples.iter().map(|s| s.out.cross_track_m).collect();
        let theta: Vec<f64> = samples.iter().map(|s| s.out.heading_error_rad).collect();
        StepResponse {
            lateral: step_figures(&t, &d, 0.02, 2.0),
            heading_peak_rad: theta.iter().fold(0.0, |m, v| m.max(v.abs())),
            heading_overshoot_rad: swing_past_zero(&theta),
        }
    }
}

#[derive(Debug, thiserror::Error)]
#[error("{}: {source}", path.display())]
pub struct ReportError {
    pub path: PathBuf,
    pub source: std::io::Error,
}

fn write(dir: &Path, name: &str, contents: &str) -> Result<PathBuf, ReportError> {
    let path = dir.join(name);
    std::fs::create_dir_all(dir).map_err(|source| ReportError { path: dir.to_owned(), source })?;
    write_atomic(&path, contents.as_bytes()).map_err(|e| match e {
        OutputError::Io { path, source } => ReportError { path, source },
        other => ReportError { path: path.clone(), source: std::io::Error::other(other.to_string()) },
    })?;
    Ok(path)
}

/// One CSV row per control period.
pub fn samples_csv(samples: &[LoopSample]) -> String {
    let mut csv = String::from(
        "t_s,x_m,y_m,yaw_rad,cross_track_m,heading_error_rad,progress_m,segment,mode,left_mps,right_mps,steer_mps\n",
    );
    for s in samples {
        let _ = writeln!(
            csv,
            "{:.3},{:.4},{:.4},{:.5},{:.5},{:.5},{:.3},{},{},{:.4},{:.4},{:.4}",
            s.t_s,
            s.pose.x_m,
            s.pose.y_m,
            s.pose.yaw_rad,
            s.out.cross_track_m,
            s.out.heading_error_rad,
            s.out.progress_m,
            s.out.segment,
            s.out.mode.as_str(),
            s.out.tracks.left_mps,
            s.out.tracks.right_mps,
            s.out.steer_mps
        );
    }
    csv
}

/// The files [`write_step_response`] writes into its folder: the samples, the figure, the summary.
pub const STEP_RESPONSE_FILES: [&str; 3] = ["step_response.csv", "step_response.svg", "summary.json"];

/// The files [`write_track`] writes into its folder: the samples, the figure, the summary.
pub const TRACK_FILES: [&str; 3] = ["track.csv", "track.svg", "summary.json"];

/// Writes `step_response.csv`, `step_response.svg` (lateral and heading deviation over time, as the
/// paper's Figure 11) and `summary.json`. Returns the paths written.
pub fn write_step_response<S: Serialize>(
    dir: &Path,
    samples: &[LoopSample],
    figures: &StepResponse,
    setup: &S,
) -> Result<Vec<PathBuf>, ReportError> {
    let lateral = samples.iter().map(|s| (s.t_s, s.out.cross_track_m)).collect();
    let heading = samples.iter().map(|s| (s.t_s, s.out.heading_error_rad)).collect();
    let end = samples.last().map_or(1.0, |s| s.t_s);
    let band =
        |v: f64| Series::new(if v > 0.0 { "±2 cm" } else { "" }, "#999", Style::Dashed, vec![(0.0, v), (end, v)]);
    let panels = [
        Panel {
            title: "Lateral deviation".into(),
            x_label: "time (s)".into(),
            y_label: "d (m)".into(),
            equal_aspect: false,
            series: vec![Series::new("lateral deviation", "#c0392b", Style::Line, lateral), band(0.02), band(-0.02)],
        },
        Panel {
            title: "Heading deviation".into(),
            x_label: "time (s)".into(),
            y_label: "θ (rad)".into(),
            equal_aspect: false,
            series: vec![Series::new("heading deviation", "#2471a3", Style::Line, heading)],
        },
    ];
    let summary = serde_json::json!({ "setup": setup, "figures": figures });
    let [csv, svg, json] = STEP_RESPONSE_FILES;
    Ok(vec![
        write(dir, csv, &samples_csv(samples))?,
        write(dir, svg, &render(&panels, 800.0, 320.0))?,
        write(dir, json, &format!("{:#}\n", summary))?,
    ])
}

/// The figures of a route run.
#[derive(Debug, Clone, Serialize)]
pub struct TrackSummary {
    pub route_length_m: f64,
    pub driven_s: f64,
    pub progress_m: f64,
    pub final_mode: &'static str,
    /// Cross-track deviation over every control period.
    pub lateral_m: Option<ErrorStats>,
    pub pivot_periods: usize,
}

impl TrackSummary {
    pub fn of(route: &Route, samples: &[LoopSample]) -> Self {
        let d: Vec<f64> = samples.iter().map(|s| s.out.cross_track_m).collect();
        let last = samples.last();
        TrackSummary {
            route_length_m: route.length_m(),
            driven_s: last.map_or(0.0, |s| s.t_s),
            progress_m: last.map_or(0.0, |s| s.out.progress_m),
            final_mode: last.map_or("tracking", |s| s.out.mode.as_str()),
            lateral_m: ErrorStats::of(&d),
            pivot_periods: samples.iter().filter(|s| s.out.mode == TrackerMode::Pivoting).count(),
        }
    }
}

/// Writes `track.csv`, `track.svg` (top-down route and driven path, and the lateral deviation along
/// the route) and `summary.json`.
pub fn write_track<S: Serialize>(
    dir: &Path,
    route: &Route,
    samples: &[LoopSample],
    summary: &TrackSummary,
    setup: &S,
) -> Result<Vec<PathBuf>, ReportError> {
    let planned = route.vertices().iter().map(|p| (p.x, p.y)).collect();
    let driven = samples.iter().map(|s| (s.pose.x_m, s.pose.y_m)).collect();
    let lateral = samples.iter().map(|s| (s.out.progress_m, s.out.cross_track_m)).collect();
    let panels = [
        Panel {
            title: "Route (odometer frame: x along the first row at start)".into(),
            x_label: "x (m)".into(),
            y_label: "y (m)".into(),
            equal_aspect: true,
            series: vec![
                Series::new("planned route", "#7f8c8d", Style::Dashed, planned),
                Series::new("driven path", "#c0392b", Style::Line, driven),
            ],
        },
        Panel {
            title: "Lateral deviation along the route".into(),
            x_label: "distance along the route (m)".into(),
            y_label: "d (m)".into(),
            equal_aspect: false,
            series: vec![Series::new("lateral deviation", "#2471a3", Style::Line, lateral)],
        },
    ];
    let json = serde_json::json!({ "setup": setup, "summary": summary });
    let [csv, svg, summary_json] = TRACK_FILES;
    Ok(vec![
        write(dir, csv, &samples_csv(samples))?,
        write(dir, svg, &render(&panels, 900.0, 420.0))?,
        write(dir, summary_json, &format!("{:#}\n", json))?,
    ])
}
