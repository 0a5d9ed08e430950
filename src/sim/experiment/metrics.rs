//! What is measured of a closed-loop run against the truth ([`RunMetrics`]), and the paper's own
//! numbers beside which the report sets them; see the experiment's module docs for the definitions.
//! Pure: a finished run in, figures out.

use serde::Serialize;

use crate::eval::metrics::ErrorStats;
use crate::fusion::Method;
use crate::msg::FixQuality;
use crate::sim::calibration::InstallErrors;
use crate::sim::closed_loop::{LoopRun, TickSample};

/// The paper's numbers (§3, Table 1).
pub mod paper {
    /// Under the net: GNSS/INS with an adaptive Kalman filter — mean, std, max (m).
    pub const AKF: [f64; 3] = [1.24, 0.69, 2.23];
    /// Under the net: the GNSS-corrected LiDAR odometer — mean, std, max (m).
    pub const LIDAR: [f64; 3] = [0.14, 0.115, 0.62];
    /// Open sky, path tracking: max, mean, std of the lateral deviation (m).
    pub const TRACKING: [f64; 3] = [0.35, 0.10, 0.076];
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
    pub rows: crate::sim::rows_truth::RowScore,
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

#[cfg(test)]
pub(super) mod tests {
    use super::*;
    use crate::fusion::{LocEvent, ResetReason};
    use crate::geo::Pose2;
    use crate::msg::{NavPose, PoseSource};
    use crate::nav::NavMode;
    use crate::sim::calibration::Calibration;

    /// A tick at `t_s`: the truth at (x, 0), the estimate `error_m` to its left with σ = 0.1 m.
    pub(in crate::sim::experiment) fn tick(t_s: f64, x: f64, error_m: f64) -> TickSample {
        TickSample {
            t_s,
            truth: Pose2 { x_m: x, y_m: 0.0, yaw_rad: 0.0 },
            estimate: NavPose {
                x_m: x,
                y_m: error_m,
                covariance: [[0.01, 0.0, 0.0], [0.0, 0.01, 0.0], [0.0, 0.0, 0.001]],
                source: PoseSource::Fused,
                fix_quality: FixQuality::RtkFixed,
                ..NavPose::default()
            },
            mode: NavMode::Tracking,
            refused: None,
            command: crate::msg::TrackSpeeds::default(),
            error_m,
            under_net: false,
            lateral_m: 0.0,
            section: "lane",
            wrong_fix: false,
            calibration: None,
        }
    }

    pub(in crate::sim::experiment) fn run_of(samples: Vec<TickSample>, events: Vec<LocEvent>) -> LoopRun {
        LoopRun {
            scenario: "test".into(),
            seed: 7,
            method: Method::Fused,
            outcome: NavMode::Tracking,
            simulated_s: samples.last().map_or(0.0, |s| s.t_s),
            route_length_m: 100.0,
            progress_m: 12.5,
            driven_m: 12.5,
            samples,
            events,
            nav: crate::nav::NavCounts::default(),
            localizer: crate::fusion::LocalizerCounts::default(),
            scans: 40,
            scans_failed: 1,
            gnss_epochs: 0,
            wrong_fix_epochs: 0,
            imu_samples: 0,
            imu_used: 0,
            calibration: None,
            odometer_ms: Vec::new(),
            rows: crate::sim::rows_truth::RowScore::default(),
            wall_s: 0.0,
        }
    }

    fn metrics(samples: Vec<TickSample>) -> RunMetrics {
        RunMetrics::of("test", &run_of(samples, Vec::new()), Calibration::None.errors())
    }

    #[test]
    fn an_empty_run_has_no_statistics_and_nothing_to_count() {
        let m = metrics(Vec::new());
        assert!(m.error.is_none() && m.under_net.is_none() && m.rtk_out.is_none() && m.lateral.is_none());
        assert!(m.coverage.all.is_none() && m.coverage.open.is_none());
        assert_eq!((m.max_step_excess_m, m.max_switch_excess_m, m.wrong_fix_stretches), (0.0, 0.0, 0));
        assert_eq!((m.label.as_str(), m.seed, m.scans, m.scans_failed), ("test", 7, 40, 1));
    }

    #[test]
    fn the_error_is_split_under_the_net_and_rtk_out_and_the_ellipse_is_scored_per_share() {
        // σ = 0.1 m on each axis: the 95 % ellipse is a circle of √5.991 · 0.1 ≈ 0.245 m
        let mut s = vec![tick(0.0, 0.0, 0.1), tick(0.25, 0.1, 0.5), tick(0.5, 0.2, 0.2), tick(0.75, 0.3, 1.0)];
        for t in &mut s[2..] {
            t.under_net = true;
            t.estimate.fix_quality = FixQuality::RtkFloat;
        }
        let m = metrics(s);
        let net = m.under_net.unwrap();
        assert_eq!(net.count, 2);
        assert!((net.mean_abs - 0.6).abs() < 1e-12 && net.max_abs == 1.0, "{net:?}");
        assert_eq!(m.rtk_out.unwrap().count, 2);
        assert_eq!(m.error.unwrap().count, 4);
        let c = m.coverage;
        assert_eq!((c.all, c.under_net, c.rtk_out, c.open), (Some(0.5), Some(0.5), Some(0.5), Some(0.5)));
    }

    #[test]
    fn a_degenerate_covariance_never_holds_the_truth() {
        let mut t = tick(0.0, 0.0, 0.0);
        t.estimate.covariance = [[0.0; 3]; 3];
        let mut nan = tick(0.25, 0.0, 0.0);
        nan.estimate.covariance[0][0] = f64::NAN;
        assert_eq!(metrics(vec![t, nan]).coverage.all, Some(0.0));
    }

    #[test]
    fn the_largest_step_beyond_the_truths_is_kept_overall_and_at_a_switch_of_source() {
        // the truth moves 0.1 m a tick; the estimate 0.1, then 0.4 (switching source), then 0.6
        let mut s = vec![tick(0.0, 0.0, 0.0), tick(0.25, 0.1, 0.0), tick(0.5, 0.2, 0.0), tick(0.75, 0.3, 0.0)];
        s[1].estimate.x_m = 0.1;
        s[2].estimate.x_m = 0.5;
        s[2].estimate.source = PoseSource::Lidar;
        s[3].estimate.x_m = 1.1;
        s[3].estimate.source = PoseSource::Lidar;
        let m = metrics(s);
        assert!((m.max_step_excess_m - 0.5).abs() < 1e-12, "{}", m.max_step_excess_m);
        assert!((m.max_switch_excess_m - 0.3).abs() < 1e-12, "{}", m.max_switch_excess_m);
    }

    #[test]
    fn a_wrong_fix_stretch_counts_the_errors_growth_up_to_5_s_after_it() {
        let mut s: Vec<TickSample> = (0..12).map(|k| tick(k as f64, 0.1 * k as f64, 0.1)).collect();
        s[2].wrong_fix = true;
        s[3].wrong_fix = true;
        s[6].error_m = 1.1; // within 5 s of the stretch's end (t = 3 s): counts
        s[9].error_m = 5.0; // after it: does not
        let m = metrics(s);
        assert_eq!(m.wrong_fix_stretches, 1);
        assert!((m.wrong_fix_max_move_m - 1.0).abs() < 1e-12, "{}", m.wrong_fix_max_move_m);
    }

    #[test]
    fn the_lateral_deviation_counts_while_driving_and_in_the_lanes_apart() {
        let mut s = vec![tick(0.0, 0.0, 0.0), tick(0.25, 0.1, 0.0), tick(0.5, 0.2, 0.0)];
        s[0].lateral_m = 0.1;
        s[1].lateral_m = -0.3;
        s[1].section = "turn";
        s[2].lateral_m = 2.0;
        s[2].mode = NavMode::Arrived;
        let events = vec![
            LocEvent::OdometerReset { t_s: 0.0, reason: ResetReason::Setup },
            LocEvent::FixRejected { t_s: 0.25, innovation_m: 1.0, chi2: 30.0 },
            LocEvent::OdometerReset { t_s: 0.5, reason: ResetReason::RowEnd },
        ];
        let m = RunMetrics::of("test", &run_of(s, events), Calibration::None.errors());
        let lateral = m.lateral.unwrap();
        assert_eq!((lateral.count, lateral.max_abs), (2, 0.3), "not after the end: {lateral:?}");
        let lanes = m.lateral_lanes.unwrap();
        assert_eq!((lanes.count, lanes.max_abs), (1, 0.1));
        assert_eq!((m.odometer_resets, m.fixes_rejected), (2, 1));
    }
}
