//! `orchard-nav experiment`: closed-loop drives, one per scenario, seed and method, scored against
//! the truth — the paper's §3 (Table 1, Figs. 13–16) on the simulated orchard.
//!
//! Each method drives its own vehicle: the tracker follows that method's estimate
//! ([`closed_loop`](super::closed_loop)). Per run the folder `RUN/` (scenario, seed, method) holds
//!
//! | file | content |
//! |---|---|
//! | `estimate.tum`, `truth.tum` | the estimate and the true chassis pose at every control tick, navigation frame, UTC seconds (evo reads them) |
//! | `timeline.jsonl` | one line per tick: time, mode, pose source, fix quality, health, 95 % radius, the position's covariance (xx, xy, yy), error, lateral deviation |
//! | `events.jsonl` | the localizer's events (switches, rejected fixes, resets, RTK lost and back) |
//!
//! and the whole: `report.md` and `report.json` (the tables below), and SVG figures. Everything
//! written depends on the scenarios, seeds and methods alone (no wall-clock figure), so the same
//! experiment gives the same bytes.
//!
//! **What is measured.** Position error: horizontal distance between the estimate the tracker got
//! and the true chassis, at every tick. *Under the net*: the ticks with the true chassis under a net
//! (Table 1). *RTK out*: the ticks whose latest fix is not RTK fixed. *Coverage*: the share of ticks
//! whose true error lies inside the estimate's 95 % ellipse. *Lateral deviation*: the true chassis'
//! distance from the planned route (the paper's Figs. 13–14, max/mean/std of its magnitude).
//! *Bumpless*: the largest amount by which the estimate moved more than the truth between two ticks.
//! *Wrong fixes*: for each stretch of "fixed" reports a metre off, how far the error grew from its
//! start to 5 s after its end.

use serde::Serialize;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use super::calibration::InstallErrors;
use super::closed_loop::{LoopProgress, LoopRun, LoopSettings, TickSample, loop_config, run_closed_loop};
use super::run::SimError;
use super::scenario::Scenario;
use crate::config::Config;
use crate::eval::metrics::ErrorStats;
use crate::eval::svg::{Panel, Series, Style, render};
use crate::eval::tum::{TumPose, line as tum_line};
use crate::fusion::Method;
use crate::msg::FixQuality;
use crate::record::atomic::{OutputError, write_atomic};

/// The paper's numbers (§3, Table 1).
pub mod paper {
    /// Under the net: GNSS/INS with an adaptive Kalman filter — mean, std, max (m).
    pub const AKF: [f64; 3] = [1.24, 0.69, 2.23];
    /// Under the net: the GNSS-corrected LiDAR odometer — mean, std, max (m).
    pub const LIDAR: [f64; 3] = [0.14, 0.115, 0.62];
    /// Open sky, path tracking: max, mean, std of the lateral deviation (m).
    pub const TRACKING: [f64; 3] = [0.35, 0.10, 0.076];
}

/// One run to make.
#[derive(Debug, Clone)]
pub struct RunSpec {
    /// The scenario's label in reports (its file's stem).
    pub label: String,
    pub scenario: Scenario,
    pub method: Method,
    /// What the navigator is told (`--config`, the scenario's `[navigator]`, or the defaults).
    pub navigator: Config,
    /// Where to record what the core took, if anywhere.
    pub record: Option<PathBuf>,
}

impl RunSpec {
    /// The run's folder name.
    pub fn dir_name(&self) -> String {
        format!("{}-seed{}-{}", self.label, self.scenario.seed, self.method.name())
    }
}

/// Statistics of a run.
#[derive(Debug, Clone, Serialize)]
pub struct RunMetrics {
    pub label: String,
    pub seed: u64,
    pub method: Method,
    pub outcome: crate::nav::NavMode,
    pub progress_m: f64,
    pub route_length_m: f64,
    pub simulated_s: f64,
    /// Position error over every tick with a frame.
    pub error: Option<ErrorStats>,
    pub under_net: Option<ErrorStats>,
    pub rtk_out: Option<ErrorStats>,
    /// |lateral deviation| of the true chassis from the planned route.
    pub lateral: Option<ErrorStats>,
    /// ... in the lanes only.
    pub lateral_lanes: Option<ErrorStats>,
    /// Share of ticks inside the 95 % ellipse: all, under the net, RTK out, in the open.
    pub coverage: Coverage,
    /// Largest excess of the estimate's step over the truth's between two ticks (m), and the same
    /// at the ticks where the pose source changed.
    pub max_step_excess_m: f64,
    pub max_switch_excess_m: f64,
    pub wrong_fix_stretches: usize,
    /// Largest growth of the error over a wrong-fix stretch (m).
    pub wrong_fix_max_move_m: f64,
    pub refused_ticks: u64,
    pub odometer_resets: usize,
    pub fixes_rejected: usize,
    pub scans: u64,
    pub scans_failed: u64,
    /// The vehicle against its configuration (truth − configuration), and what the navigator
    /// learnt of it.
    pub install: InstallErrors,
    pub learnt: Option<crate::fusion::Calibration>,
    /// The row perception against the world, every scan of the run.
    pub rows: super::rows_truth::RowScore,
}

#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Coverage {
    pub all: Option<f64>,
    pub under_net: Option<f64>,
    pub rtk_out: Option<f64>,
    pub open: Option<f64>,
}

/// χ² of 2 degrees of freedom at 95 %.
const CHI2_2_95: f64 = 5.991;

fn inside_95(s: &TickSample) -> bool {
    let c = s.estimate.covariance;
    let (a, b, d) = (c[0][0], c[0][1], c[1][1]);
    let det = a * d - b * b;
    if det <= 0.0 || !det.is_finite() {
        return false;
    }
    let (ex, ey) = (s.estimate.x_m - s.truth.x_m, s.estimate.y_m - s.truth.y_m);
    (d * ex * ex - 2.0 * b * ex * ey + a * ey * ey) / det <= CHI2_2_95
}

fn share(samples: &[&TickSample]) -> Option<f64> {
    (!samples.is_empty()).then(|| samples.iter().filter(|s| inside_95(s)).count() as f64 / samples.len() as f64)
}

impl RunMetrics {
    /// The metrics of `run`, made on the vehicle `install` says.
    pub fn of(label: &str, run: &LoopRun, install: InstallErrors) -> RunMetrics {
        let all: Vec<&TickSample> = run.samples.iter().collect();
        let net: Vec<&TickSample> = all.iter().copied().filter(|s| s.under_net).collect();
        let out: Vec<&TickSample> =
            all.iter().copied().filter(|s| s.estimate.fix_quality != FixQuality::RtkFixed).collect();
        let open: Vec<&TickSample> =
            all.iter().copied().filter(|s| !s.under_net && s.estimate.fix_quality == FixQuality::RtkFixed).collect();
        let errors = |v: &[&TickSample]| ErrorStats::of(&v.iter().map(|s| s.error_m).collect::<Vec<_>>());
        let driving: Vec<&TickSample> = all.iter().copied().filter(|s| !s.mode.is_final()).collect();
        let lateral = ErrorStats::of(&driving.iter().map(|s| s.lateral_m).collect::<Vec<_>>());
        let lateral_lanes =
            ErrorStats::of(&driving.iter().filter(|s| s.section == "lane").map(|s| s.lateral_m).collect::<Vec<_>>());
        let (mut max_step, mut max_switch) = (0.0f64, 0.0f64);
        for w in run.samples.windows(2) {
            let est = (w[1].estimate.x_m - w[0].estimate.x_m).hypot(w[1].estimate.y_m - w[0].estimate.y_m);
            let tru = (w[1].truth.x_m - w[0].truth.x_m).hypot(w[1].truth.y_m - w[0].truth.y_m);
            let excess = (est - tru).max(0.0);
            max_step = max_step.max(excess);
            if w[1].estimate.source != w[0].estimate.source {
                max_switch = max_switch.max(excess);
            }
        }
        // wrong-fix stretches: from the tick before the first to 5 s after the last
        let (mut stretches, mut worst) = (0usize, 0.0f64);
        let mut i = 0;
        while i < run.samples.len() {
            if !run.samples[i].wrong_fix {
                i += 1;
                continue;
            }
            let start = i.saturating_sub(1);
            let mut end = i;
            while end + 1 < run.samples.len() && run.samples[end + 1].wrong_fix {
                end += 1;
            }
            let until = run.samples[end].t_s + 5.0;
            let base = run.samples[start].error_m;
            let peak =
                run.samples[start..].iter().take_while(|s| s.t_s <= until).map(|s| s.error_m).fold(0.0, f64::max);
            worst = worst.max(peak - base);
            stretches += 1;
            i = end + 1;
        }
        let count = |f: fn(&crate::fusion::LocEvent) -> bool| run.events.iter().filter(|e| f(e)).count();
        RunMetrics {
            label: label.to_owned(),
            seed: run.seed,
            method: run.method,
            outcome: run.outcome,
            progress_m: run.progress_m,
            route_length_m: run.route_length_m,
            simulated_s: run.simulated_s,
            error: errors(&all),
            under_net: errors(&net),
            rtk_out: errors(&out),
            lateral,
            lateral_lanes,
            coverage: Coverage { all: share(&all), under_net: share(&net), rtk_out: share(&out), open: share(&open) },
            max_step_excess_m: max_step,
            max_switch_excess_m: max_switch,
            wrong_fix_stretches: stretches,
            wrong_fix_max_move_m: worst,
            refused_ticks: run.nav.refused_lost + run.nav.refused_uncertain + run.nav.refused_stale,
            odometer_resets: count(|e| matches!(e, crate::fusion::LocEvent::OdometerReset { .. })),
            fixes_rejected: count(|e| matches!(e, crate::fusion::LocEvent::FixRejected { .. })),
            scans: run.scans,
            scans_failed: run.scans_failed,
            install,
            learnt: run.calibration,
            rows: run.rows,
        }
    }
}

/// Progress of one of the runs.
#[derive(Debug, Clone)]
pub struct RunProgress {
    pub index: usize,
    pub of: usize,
    pub name: String,
    pub progress: LoopProgress,
}

/// Runs every spec on `jobs` threads; results in the specs' order.
pub fn run_all(
    specs: &[RunSpec],
    settings: &LoopSettings,
    jobs: usize,
    progress: &(dyn Fn(&RunProgress) + Sync),
) -> Result<Vec<LoopRun>, SimError> {
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<Result<LoopRun, SimError>>>> = Mutex::new((0..specs.len()).map(|_| None).collect());
    std::thread::scope(|scope| {
        for _ in 0..jobs.clamp(1, specs.len().max(1)) {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(spec) = specs.get(i) else { break };
                    let settings = LoopSettings { record: spec.record.clone(), ..settings.clone() };
                    let name = spec.dir_name();
                    let config = loop_config(&spec.navigator, &spec.scenario, spec.method);
                    let result = run_closed_loop(&spec.scenario, &config, &settings, &mut |p| {
                        progress(&RunProgress { index: i, of: specs.len(), name: name.clone(), progress: *p });
                    });
                    if let Ok(mut r) = results.lock() {
                        r[i] = Some(result);
                    }
                }
            });
        }
    });
    let results = results.into_inner().unwrap_or_default();
    results.into_iter().map(|r| r.unwrap_or(Err(SimError::Config("a run did not finish".into())))).collect()
}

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

/// Writes a run's files into `dir`.
pub fn write_run(dir: &Path, run: &LoopRun, start_unix_s: f64) -> Result<Vec<PathBuf>, OutputError> {
    std::fs::create_dir_all(dir).map_err(|source| OutputError::Io { path: dir.to_owned(), source })?;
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
    let mut written = Vec::new();
    for (name, text) in
        [("estimate.tum", est), ("truth.tum", tru), ("timeline.jsonl", timeline), ("events.jsonl", events)]
    {
        let path = dir.join(name);
        write_atomic(&path, text.as_bytes())?;
        written.push(path);
    }
    Ok(written)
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
