//! Error statistics and step-response figures.

use serde::Serialize;

/// Statistics of a signed error series, as the paper reports them: max, mean and standard deviation
/// of the absolute error, and the RMSE of the error (√mean e²; the paper's Table 1 RMSE column is
/// smaller than its mean, which no RMSE can be).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ErrorStats {
    pub count: usize,
    pub max_abs: f64,
    pub mean_abs: f64,
    pub std_abs: f64,
    pub rmse: f64,
    /// Mean of the signed error: a bias to one side.
    pub mean: f64,
}

impl ErrorStats {
    /// `None` for an empty series.
    pub fn of(errors: &[f64]) -> Option<ErrorStats> {
        if errors.is_empty() {
            return None;
        }
        let n = errors.len() as f64;
        let mean_abs = errors.iter().map(|e| e.abs()).sum::<f64>() / n;
        let var_abs = errors.iter().map(|e| (e.abs() - mean_abs).powi(2)).sum::<f64>() / n;
        Some(ErrorStats {
            count: errors.len(),
            max_abs: errors.iter().fold(0.0, |m, e| m.max(e.abs())),
            mean_abs,
            std_abs: var_abs.sqrt(),
            rmse: (errors.iter().map(|e| e * e).sum::<f64>() / n).sqrt(),
            mean: errors.iter().sum::<f64>() / n,
        })
    }
}

/// Figures of a regulation step response: the error starts at `initial` and should go to 0.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StepFigures {
    /// Time from 90 % to 10 % of the initial error (10–90 % rise of the correction); `None` if never.
    pub rise_time_s: Option<f64>,
    /// Largest excursion past zero, to the other side (m), 0 if none.
    pub overshoot: f64,
    /// Time after which the error stays within the band; `None` if it does not by the end.
    pub settling_time_s: Option<f64>,
    /// Mean |error| over the last `tail_s` of the run.
    pub steady_state: f64,
}

/// Step-response figures of `error` sampled at `t_s`, with settling band `band` and the steady state
/// taken over the final `tail_s` seconds.
pub fn step_figures(t_s: &[f64], error: &[f64], band: f64, tail_s: f64) -> StepFigures {
    let n = t_s.len().min(error.len());
    let (t_s, error) = (&t_s[..n], &error[..n]);
    let initial = error.first().copied().unwrap_or(0.0);
    let sign = initial.signum();
    let crossing = |fraction: f64| {
        t_s.iter()
            .zip(error)
            .position(|(_, e)| e * sign <= fraction * initial.abs())
            .map(|i| interpolate(t_s, error, i, fraction * initial))
    };
    let rise_time_s = match (crossing(0.9), crossing(0.1)) {
        (Some(a), Some(b)) => Some(b - a),
        _ => None,
    };
    let overshoot = error.iter().map(|e| -e * sign).fold(0.0, f64::max);
    let settling_time_s = match error.iter().rposition(|e| e.abs() > band) {
        None => Some(0.0),
        Some(i) if i + 1 < n => Some(t_s[i + 1]),
        Some(_) => None,
    };
    let end = t_s.last().copied().unwrap_or(0.0);
    let tail: Vec<f64> = t_s.iter().zip(error).filter(|(t, _)| **t >= end - tail_s).map(|(_, e)| e.abs()).collect();
    let steady_state = if tail.is_empty() { 0.0 } else { tail.iter().sum::<f64>() / tail.len() as f64 };
    StepFigures { rise_time_s, overshoot, settling_time_s, steady_state }
}

/// The time at which the error passes `level`, between samples i−1 and i.
fn interpolate(t: &[f64], e: &[f64], i: usize, level: f64) -> f64 {
    if i == 0 {
        return t[0];
    }
    let (t0, t1, e0, e1) = (t[i - 1], t[i], e[i - 1], e[i]);
    if (e1 - e0).abs() < 1e-15 { t1 } else { t0 + (level - e0) / (e1 - e0) * (t1 - t0) }
}

/// The largest value of `series` of sign opposite to its first extreme, after that extreme: for a
/// heading error that swings towards the route and back, how far it swings past straight.
pub fn swing_past_zero(series: &[f64]) -> f64 {
    let Some((peak_index, peak)) = series.iter().copied().enumerate().max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
    else {
        return 0.0;
    };
    let sign = peak.signum();
    series.iter().skip(peak_index).map(|v| -v * sign).fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stats_follow_the_definitions() {
        let s = ErrorStats::of(&[0.1, -0.3, 0.2]).unwrap();
        assert_eq!(s.count, 3);
        assert!((s.max_abs - 0.3).abs() < 1e-12);
        assert!((s.mean_abs - 0.2).abs() < 1e-12);
        assert!((s.rmse - (0.14f64 / 3.0).sqrt()).abs() < 1e-12);
        assert!((s.std_abs - (0.02f64 / 3.0).sqrt()).abs() < 1e-12);
        assert!(s.rmse >= s.mean_abs);
        assert!(ErrorStats::of(&[]).is_none());
    }

    #[test]
    fn a_first_order_decay_has_the_textbook_rise_time() {
        // e = e0·exp(−t/τ): from 90 % to 10 % takes τ·ln 9
        let tau = 0.5;
        let t: Vec<f64> = (0..2000).map(|k| f64::from(k) * 0.001).collect();
        let e: Vec<f64> = t.iter().map(|t| 0.1 * (-t / tau).exp()).collect();
        let f = step_figures(&t, &e, 0.02, 0.1);
        assert!((f.rise_time_s.unwrap() - tau * 9f64.ln()).abs() < 1e-3);
        assert_eq!(f.overshoot, 0.0);
        assert!((f.settling_time_s.unwrap() - tau * 5f64.ln()).abs() < 2e-3);
    }

    #[test]
    fn overshoot_and_no_settling_are_reported() {
        let t = [0.0, 1.0, 2.0, 3.0];
        let f = step_figures(&t, &[0.1, -0.04, 0.01, 0.05], 0.02, 1.0);
        assert!((f.overshoot - 0.04).abs() < 1e-12);
        assert_eq!(f.settling_time_s, None);
    }

    #[test]
    fn swing_past_zero_measures_the_far_side_after_the_peak() {
        assert!((swing_past_zero(&[0.0, -0.3, -0.1, 0.05, 0.02]) - 0.05).abs() < 1e-12);
        assert_eq!(swing_past_zero(&[0.0, -0.3, -0.1, 0.0]), 0.0);
        assert_eq!(swing_past_zero(&[]), 0.0);
    }
}
