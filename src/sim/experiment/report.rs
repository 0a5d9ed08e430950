//! What the experiment writes, as text: each run's files ([`run_files`]), the report's tables
//! ([`report_md`]) and its figures ([`figures`]). Pure: runs and their metrics in, file contents out;
//! the same runs give the same bytes.

use serde::Serialize;
use std::fmt::Write as _;

use super::metrics::{RunMetrics, paper};
use crate::eval::svg::{Panel, Series, Style, render};
use crate::eval::tum::{TumPose, line as tum_line};
use crate::fusion::Method;
use crate::msg::FixQuality;
use crate::sim::closed_loop::{LoopRun, TickSample};

fn tum(t0_unix: f64, t_s: f64, x: f64, y: f64, z: f64, yaw: f64) -> String {
    let q = nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, yaw);
    tum_line(&TumPose { t_s: t0_unix + t_s, position_m: nalgebra::Vector3::new(x, y, z), orientation: q })
}

#[derive(Serialize)]
struct TimelineLine<'a> {
    t_s: f64,
    mode: crate::nav::NavMode,
    refused: Option<crate::nav::Refusal>,
    source: crate::msg::PoseSource,
    fix: FixQuality,
    health: crate::msg::Health,
    reasons: &'a [crate::msg::HealthReason],
    sigma95_m: f64,
    /// The reported position covariance: xx, xy, yy (m²).
    position_covariance_m2: [f64; 3],
    error_m: f64,
    lateral_m: f64,
    under_net: bool,
    wrong_fix: bool,
    #[serde(skip_serializing_if = "Option::is_none")]
    calibration: Option<crate::fusion::Calibration>,
}

fn round(v: f64, digits: i32) -> f64 {
    let k = 10f64.powi(digits);
    (v * k).round() / k
}

/// The files of one run's folder, `(name, text)`: the estimate and the truth as TUM, the timeline
/// and the events as JSON lines.
pub fn run_files(run: &LoopRun, start_unix_s: f64) -> [(&'static str, String); 4] {
    let (mut est, mut tru, mut timeline, mut events) = (String::new(), String::new(), String::new(), String::new());
    for s in &run.samples {
        let e = &s.estimate;
        est.push_str(&tum(start_unix_s, s.t_s, e.x_m, e.y_m, e.z_m, e.yaw_rad));
        tru.push_str(&tum(start_unix_s, s.t_s, s.truth.x_m, s.truth.y_m, 0.0, s.truth.yaw_rad));
        let line = TimelineLine {
            t_s: s.t_s,
            mode: s.mode,
            refused: s.refused,
            source: e.source,
            fix: e.fix_quality,
            health: e.health,
            reasons: &e.reasons,
            sigma95_m: round(e.position_sigma95_m(), 4),
            position_covariance_m2: [e.covariance[0][0], e.covariance[0][1], e.covariance[1][1]].map(|v| round(v, 8)),
            error_m: round(s.error_m, 4),
            lateral_m: round(s.lateral_m, 4),
            under_net: s.under_net,
            wrong_fix: s.wrong_fix,
            calibration: s.calibration.map(|c| c.rounded()),
        };
        timeline.push_str(&serde_json::to_string(&line).unwrap_or_default());
        timeline.push('\n');
    }
    for e in &run.events {
        events.push_str(&serde_json::to_string(e).unwrap_or_default());
        events.push('\n');
    }
    [("estimate.tum", est), ("truth.tum", tru), ("timeline.jsonl", timeline), ("events.jsonl", events)]
}

fn fmt_opt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "—".into(), |v| format!("{v:.digits$}"))
}

fn pct(v: Option<f64>) -> String {
    v.map_or_else(|| "—".into(), |v| format!("{:.1} %", 100.0 * v))
}

/// The tables of the report, as Markdown.
pub fn report_md(metrics: &[RunMetrics], title: &str) -> String {
    let mut md = String::new();
    let _ = writeln!(md, "# {title}\n");
    let _ = writeln!(md, "Closed loop: every method drives its own vehicle on its own estimate; the truth scores.\n");
    let _ = writeln!(md, "## Under the net (Table 1)\n");
    let _ = writeln!(
        md,
        "| scenario | seed | method | ticks | mean (m) | std (m) | max (m) | RMSE (m) | 95 % ellipse holds the truth |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|");
    for m in metrics {
        if let Some(e) = m.under_net {
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {:.3} | {:.3} | {:.3} | {:.3} | {} |",
                m.label,
                m.seed,
                m.method,
                e.count,
                e.mean_abs,
                e.std_abs,
                e.max_abs,
                e.rmse,
                pct(m.coverage.under_net)
            );
        }
    }
    let [am, asd, amax] = paper::AKF;
    let [lm, lsd, lmax] = paper::LIDAR;
    let _ = writeln!(md, "| paper | — | GNSS/INS + adaptive KF | — | {am:.2} | {asd:.2} | {amax:.2} | — | — |");
    let _ =
        writeln!(md, "| paper | — | GNSS-corrected LiDAR odometer | — | {lm:.2} | {lsd:.3} | {lmax:.2} | — | — |\n");
    let _ = writeln!(md, "## Path tracking: the true chassis' lateral deviation from the route\n");
    let _ = writeln!(
        md,
        "| scenario | seed | method | outcome | driven | max (m) | mean (m) | std (m) | lanes: max / mean (m) |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|");
    for m in metrics {
        let l = m.lateral;
        let ll = m.lateral_lanes;
        let _ = writeln!(
            md,
            "| {} | {} | {} | {:?} | {:.1} / {:.1} m | {} | {} | {} | {} / {} |",
            m.label,
            m.seed,
            m.method,
            m.outcome,
            m.progress_m,
            m.route_length_m,
            fmt_opt(l.map(|l| l.max_abs), 3),
            fmt_opt(l.map(|l| l.mean_abs), 3),
            fmt_opt(l.map(|l| l.std_abs), 3),
            fmt_opt(ll.map(|l| l.max_abs), 3),
            fmt_opt(ll.map(|l| l.mean_abs), 3),
        );
    }
    let [tmax, tmean, tstd] = paper::TRACKING;
    let _ = writeln!(md, "| paper (open sky) | — | — | — | ~360 m | {tmax:.2} | {tmean:.2} | {tstd:.3} | — |\n");
    let _ = writeln!(md, "## The estimate\n");
    let _ = writeln!(
        md,
        "| scenario | seed | method | error mean / max (m) | RTK out: mean / max (m) | 95 % ellipse: all / open / RTK out | largest step beyond the truth's (m): any / at a switch | wrong fixes: stretches, largest move (m) | refused ticks | odometer resets | fixes rejected | scans failed |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|---|---|---|");
    for m in metrics {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} / {} | {} / {} | {} / {} / {} | {:.3} / {:.3} | {}, {:.3} | {} | {} | {} | {} of {} |",
            m.label,
            m.seed,
            m.method,
            fmt_opt(m.error.map(|e| e.mean_abs), 3),
            fmt_opt(m.error.map(|e| e.max_abs), 3),
            fmt_opt(m.rtk_out.map(|e| e.mean_abs), 3),
            fmt_opt(m.rtk_out.map(|e| e.max_abs), 3),
            pct(m.coverage.all),
            pct(m.coverage.open),
            pct(m.coverage.rtk_out),
            m.max_step_excess_m,
            m.max_switch_excess_m,
            m.wrong_fix_stretches,
            m.wrong_fix_max_move_m,
            m.refused_ticks,
            m.odometer_resets,
            m.fixes_rejected,
            m.scans_failed,
            m.scans,
        );
    }
    if metrics.iter().any(|m| m.rows.scans_in_lane > 0) {
        let _ = writeln!(md, "\n## Row perception against the world\n");
        let _ = writeln!(
            md,
            "Each scan taken in a lane (the LiDAR within a quarter of the row spacing of the lane's centre, heading \
             within 20° of it): the lane's centre and the rows' direction as the scan saw them against the truth, and \
             the end of the rows where a scan saw it against the lane's last tree.\n"
        );
        let _ = writeln!(
            md,
            "| scenario | seed | method | scans in a lane | with the centre | centre error mean / max (m) | within its 95 % | heading error mean / max (°) | row ends seen | end error mean / max (m) | ends > 0.3 m off |"
        );
        let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|---|---|");
        for m in metrics.iter().filter(|m| m.rows.scans_in_lane > 0) {
            let r = &m.rows;
            let share =
                |n: u64, of: u64| if of > 0 { format!("{:.1} %", 100.0 * n as f64 / of as f64) } else { "—".into() };
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {} | {} / {:.3} | {} | {} / {:.2} | {} | {} / {:.2} | {} |",
                m.label,
                m.seed,
                m.method,
                r.scans_in_lane,
                share(r.with_centre, r.scans_in_lane),
                fmt_opt(r.lateral_mean_m(), 3),
                r.lateral_max_m,
                share(r.within_95, r.with_centre),
                fmt_opt(r.heading_mean_deg(), 2),
                r.heading_max_rad.to_degrees(),
                r.ends_seen,
                fmt_opt(r.end_mean_m(), 2),
                r.end_max_m,
                r.ends_off,
            );
        }
    }
    let learnt: Vec<_> = metrics.iter().filter_map(|m| m.learnt.map(|l| (m, l))).collect();
    if !learnt.is_empty() {
        let _ = writeln!(md, "\n## What the navigator learnt of its vehicle\n");
        let _ = writeln!(
            md,
            "The vehicle against its configuration (true − configured) beside what the filter estimated by the end, ± its σ.\n"
        );
        let _ = writeln!(
            md,
            "| scenario | seed | LiDAR yaw: true / learnt (°) | antenna x, y: true / learnt (cm) | LiDAR x, y: true / learnt (cm) | track gauge (true ÷ configured) / turn over the tracks' learnt | speed over the tracks' learnt |"
        );
        let _ = writeln!(md, "|---|---|---|---|---|---|---|");
        let cm = |v: [[f64; 2]; 2]| {
            format!(
                "{:+.1} ± {:.1}, {:+.1} ± {:.1}",
                100.0 * v[0][0],
                100.0 * v[1][0],
                100.0 * v[0][1],
                100.0 * v[1][1]
            )
        };
        for (m, l) in learnt {
            let i = &m.install;
            let _ = writeln!(
                md,
                "| {} | {} | {:+.2} / {:+.2} ± {:.2} | {:+.1}, {:+.1} / {} | {:+.1}, {:+.1} / {} | {:.3} / {:.3} ± {:.3} | {:.4} ± {:.4} |",
                m.label,
                m.seed,
                i.lidar_rotation_deg[2],
                l.lidar_yaw_deg[0],
                l.lidar_yaw_deg[1],
                100.0 * i.antenna_position_m[0],
                100.0 * i.antenna_position_m[1],
                cm(l.antenna_m),
                100.0 * i.lidar_position_m[0],
                100.0 * i.lidar_position_m[1],
                cm(l.lidar_m),
                1.0 + i.gauge,
                l.track_turn_scale[0],
                l.track_turn_scale[1],
                l.track_speed_scale[0],
                l.track_speed_scale[1],
            );
        }
    }
    md
}

const COLORS: [&str; 3] = ["#1f77b4", "#d62728", "#2ca02c"];

fn color(method: Method) -> &'static str {
    match method {
        Method::Fused => COLORS[0],
        Method::Paper => COLORS[1],
        Method::GnssInsAkf => COLORS[2],
    }
}

/// One series per run against time: `value` of each sample (`None`: not plotted).
fn over_time(
    runs: &[&LoopRun],
    title: &str,
    y_label: &str,
    style: Style,
    value: impl Fn(&TickSample) -> Option<f64>,
) -> Panel {
    Panel {
        title: title.into(),
        x_label: "t (s)".into(),
        y_label: y_label.into(),
        equal_aspect: false,
        series: runs
            .iter()
            .map(|r| {
                let points = r.samples.iter().filter_map(|s| value(s).map(|v| (s.t_s, v))).collect();
                Series::new(r.method.name(), color(r.method), style, points)
            })
            .collect(),
    }
}

/// The figures of one scenario and seed: `(file name, SVG)`.
pub fn figures(label: &str, seed: u64, runs: &[&LoopRun]) -> Vec<(String, String)> {
    let mut out = Vec::new();
    let stem = format!("{label}-seed{seed}");
    // Fig. 13/15: the truth and each method's estimate, top-down
    let mut map = Panel {
        title: format!("{label}, seed {seed}: true path (grey) and each method's estimate"),
        x_label: "x (m)".into(),
        y_label: "y (m)".into(),
        equal_aspect: true,
        series: Vec::new(),
    };
    if let Some(first) = runs.first() {
        map.series.push(Series::new(
            "truth",
            "#7f7f7f",
            Style::Line,
            first.samples.iter().map(|s| (s.truth.x_m, s.truth.y_m)).collect(),
        ));
    }
    for r in runs {
        map.series.push(Series::new(
            r.method.name(),
            color(r.method),
            Style::Line,
            r.samples.iter().map(|s| (s.estimate.x_m, s.estimate.y_m)).collect(),
        ));
    }
    out.push((format!("{stem}-map.svg"), render(&[map], 1000.0, 520.0)));
    // Fig. 14: lateral deviation along the route; Fig. 16: position error against time
    let lateral =
        over_time(runs, "true lateral deviation from the route", "deviation (m)", Style::Line, |s| Some(s.lateral_m));
    let error = over_time(runs, "position error of the estimate", "error (m)", Style::Line, |s| Some(s.error_m));
    out.push((format!("{stem}-lateral-error.svg"), render(&[lateral, error], 1000.0, 300.0)));
    // under the net: the error there, and the mode/RTK timeline
    let net_error = over_time(runs, "under the net: position error", "error (m)", Style::Dots, |s| {
        s.under_net.then_some(s.error_m)
    });
    let quality_level = |q: FixQuality| match q {
        FixQuality::RtkFixed => 4.0,
        FixQuality::RtkFloat => 3.0,
        FixQuality::Dgps => 2.0,
        FixQuality::Single => 1.0,
        _ => 0.0,
    };
    let source_level = |s: crate::msg::PoseSource| match s {
        crate::msg::PoseSource::Gnss | crate::msg::PoseSource::Fused => 4.0,
        crate::msg::PoseSource::Lidar => 3.0,
        crate::msg::PoseSource::DeadReckoning => 2.0,
        crate::msg::PoseSource::None => 0.0,
    };
    let mut timeline = Panel {
        title: "RTK quality (grey: 4 fixed, 3 float, 2 DGPS, 1 single) and each method's pose source (4 GNSS/fused, 3 LiDAR, 2 dead reckoning)".into(),
        x_label: "t (s)".into(),
        y_label: "level".into(),
        equal_aspect: false,
        series: Vec::new(),
    };
    if let Some(first) = runs.first() {
        timeline.series.push(Series::new(
            "fix quality",
            "#7f7f7f",
            Style::Line,
            first.samples.iter().map(|s| (s.t_s, quality_level(s.estimate.fix_quality))).collect(),
        ));
    }
    for (k, r) in runs.iter().enumerate() {
        let off = 0.1 * (k as f64 + 1.0);
        timeline.series.push(Series::new(
            r.method.name(),
            color(r.method),
            Style::Line,
            r.samples.iter().map(|s| (s.t_s, source_level(s.estimate.source) - off)).collect(),
        ));
    }
    out.push((format!("{stem}-net-timeline.svg"), render(&[net_error, timeline], 1000.0, 300.0)));
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fusion::{LocEvent, ResetReason};
    use crate::sim::calibration::Calibration;
    use crate::sim::experiment::metrics::tests::{run_of, tick};

    #[test]
    fn a_runs_files_hold_a_line_per_tick_and_one_per_event() {
        let run = run_of(
            vec![tick(0.25, 1.0, 0.02), tick(0.5, 1.1, 0.03)],
            vec![LocEvent::OdometerReset { t_s: 0.25, reason: ResetReason::Setup }],
        );
        let files = run_files(&run, 1_700_000_000.0);
        let names: Vec<_> = files.iter().map(|(n, _)| *n).collect();
        assert_eq!(names, ["estimate.tum", "truth.tum", "timeline.jsonl", "events.jsonl"]);
        let [(_, est), (_, tru), (_, timeline), (_, events)] = files;
        assert_eq!(
            est.lines().collect::<Vec<_>>(),
            [
                "1700000000.250000 1.00000 0.02000 0.00000 0.0000000 0.0000000 0.0000000 1.0000000",
                "1700000000.500000 1.10000 0.03000 0.00000 0.0000000 0.0000000 0.0000000 1.0000000",
            ]
        );
        assert_eq!(
            tru.lines().next(),
            Some("1700000000.250000 1.00000 0.00000 0.00000 0.0000000 0.0000000 0.0000000 1.0000000")
        );
        let lines: Vec<serde_json::Value> = timeline.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
        assert_eq!(lines.len(), 2);
        assert_eq!((lines[1]["t_s"].as_f64(), lines[1]["error_m"].as_f64()), (Some(0.5), Some(0.03)));
        assert_eq!((lines[0]["mode"].as_str(), lines[0]["fix"].as_str()), (Some("tracking"), Some("rtk_fixed")));
        assert_eq!(lines[0]["position_covariance_m2"], serde_json::json!([0.01, 0.0, 0.01]));
        assert!(lines[0].get("calibration").is_none(), "left out when none");
        assert_eq!(events, "{\"event\":\"odometer_reset\",\"t_s\":0.25,\"reason\":\"setup\"}\n");
    }

    #[test]
    fn the_report_sets_each_run_beside_the_papers_numbers() {
        let mut s = vec![tick(0.0, 0.0, 0.1), tick(0.25, 0.1, 0.3)];
        s[1].under_net = true;
        let m = RunMetrics::of("orchard", &run_of(s, Vec::new()), Calibration::None.errors());
        let md = report_md(std::slice::from_ref(&m), "a title");
        assert!(md.starts_with("# a title\n"), "{md}");
        assert!(md.contains("| orchard | 7 | fused | 1 | 0.300 | 0.000 | 0.300 | 0.300 | 0.0 % |"), "{md}");
        assert!(md.contains("| paper | — | GNSS/INS + adaptive KF | — | 1.24 | 0.69 | 2.23 | — | — |"), "{md}");
        assert!(md.contains("| paper (open sky) | — | — | — | ~360 m | 0.35 | 0.10 | 0.076 | — |"), "{md}");
        assert!(md.contains("| orchard | 7 | fused | Tracking | 12.5 / 100.0 m |"), "{md}");
        assert!(!md.contains("Row perception") && !md.contains("learnt of its vehicle"), "{md}");
        // no runs: the tables and the paper's rows, nothing else
        let empty = report_md(&[], "none");
        assert!(empty.contains("| paper | — | GNSS-corrected LiDAR odometer |") && !empty.contains("orchard"));
    }

    #[test]
    fn the_figures_of_a_scenario_are_three_svgs_with_or_without_runs() {
        for runs in [Vec::new(), vec![run_of(vec![tick(0.0, 0.0, 0.1), tick(0.25, 0.1, 0.2)], Vec::new())]] {
            let refs: Vec<&LoopRun> = runs.iter().collect();
            let figs = figures("orchard", 3, &refs);
            let names: Vec<_> = figs.iter().map(|(n, _)| n.as_str()).collect();
            assert_eq!(
                names,
                ["orchard-seed3-map.svg", "orchard-seed3-lateral-error.svg", "orchard-seed3-net-timeline.svg"]
            );
            assert!(figs.iter().all(|(_, svg)| svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>")));
            assert_eq!(figs[0].1.contains("fused"), !runs.is_empty());
        }
    }
}
