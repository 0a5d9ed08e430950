//! Row perception: the tree rows either side of the lane, seen in one scan, as a measurement of
//! where the vehicle is in its lane — GNSS or not.
//!
//! Pure and per scan. From the scan's points (sensor frame, deskewed) and the ground plane the
//! odometer fitted, the returns in a height band above the ground (trunks, the bottom of the
//! canopy: `band_m`, above the weeds and below the canopy's widest) within `reach_m` ahead and
//! behind and `half_width_m` to either side:
//!
//! 1. **Direction.** The rows are the direction along which the points pile up: for headings
//!    within ±[`MAX_ANGLE_DEG`], the points' cross coordinates go into 5 cm bins and the heading
//!    whose bins are most concentrated (the sum of the squared counts) wins, refined to a tenth of
//!    a degree.
//! 2. **Rows.** The fullest bin on each side (beyond [`MIN_ROW_OFFSET_M`]) is a row; its points within
//!    [`ROW_BAND_M`] fall into trees — runs along the row with no gap of more than [`TREE_GAP_M`] —
//!    and each tree is one point (its along mean, its cross median): the trees, not the returns,
//!    are the independent samples, so a near trunk with 200 returns counts once.
//! 3. **Lines.** One direction and an offset per row, fitted by least squares to the trees, once
//!    again without the trees more than 3 median deviations off (a leaning trunk, a weed clump),
//!    with the covariance of the fit from its own residuals.
//! 4. **Ends.** The first and last tree of each row along it: the rows' end is in view when the
//!    last trees of both are nearer than [`END_WITHIN_M`] (the LiDAR would have seen trees beyond)
//!    and nothing stands in either row's line beyond them, up to [`BEYOND_M`] — canopy and upper
//!    trunks, which the LiDAR sees much farther than the trunks' band: where trees are missing in
//!    both rows at once, the rows go on past the gap.
//!
//! What it does not see, it says: no row either side (a headland), one row only (the lane's
//! centre then is not measured, only its direction), too few trees to fit.

use super::ground::GroundPlane;
pub use crate::msg::{END_WITHIN_M, Row, Rows};

/// The perception's parameters (`[odometry] rows_*`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RowParams {
    /// Heights above the ground whose returns are taken (m).
    pub band_m: [f64; 2],
    /// How far ahead and behind the sensor the rows are looked for (m).
    pub reach_m: f64,
    /// How far to either side (m): more than half the widest row spacing.
    pub half_width_m: f64,
    /// The sensor's height above the ground, where no ground plane was fitted (m).
    pub sensor_height_m: f64,
}

impl Default for RowParams {
    fn default() -> Self {
        RowParams { band_m: [0.3, 0.6], reach_m: 10.0, half_width_m: 3.0, sensor_height_m: 0.95 }
    }
}

/// Headings searched either side of the sensor's x axis (degrees).
pub const MAX_ANGLE_DEG: f64 = 25.0;
/// Width of the bins of the cross coordinate (m).
const BIN_M: f64 = 0.05;
/// A row is at least this far to the side (m).
pub const MIN_ROW_OFFSET_M: f64 = 0.5;
/// The points within this of a row's fullest bin are its points (m).
const ROW_BAND_M: f64 = 0.3;
/// Returns of one tree are no further apart along the row than this (m).
const TREE_GAP_M: f64 = 0.35;
/// A tree is at least this many returns.
const MIN_TREE_POINTS: usize = 3;
/// Trees a row needs to be fitted.
const MIN_TREES: usize = 3;
/// The residual σ is at least this (m): trunks are not points.
const MIN_RESIDUAL_M: f64 = 0.02;
/// How far ahead and behind a row is looked along for anything beyond its last tree (m).
pub const BEYOND_M: f64 = 20.0;
/// Heights above the ground of what is looked for beyond a row's last tree (m): above the weeds,
/// through the canopy.
const BEYOND_BAND_M: [f64; 2] = [0.8, 2.5];
/// What is beyond a row is looked for from this far outside its line to this far inside it, toward
/// the lane (m): the trunks and the canopy's face seen from the lane.
const BEYOND_OUTSIDE_M: f64 = 0.5;
const BEYOND_INSIDE_M: f64 = 1.5;
/// ... from this far past the last tree (m): its own canopy reaches a little beyond its trunk.
const BEYOND_CLEAR_M: f64 = 2.0;
/// Returns beyond a row that make it go on.
const BEYOND_POINTS: usize = 5;

/// Reusable buffers of [`perceive`].
#[derive(Debug, Clone, Default)]
pub struct RowScratch {
    xy: Vec<[f64; 2]>,
    bins: Vec<u32>,
    uv: Vec<[f64; 2]>,
    /// Returns high in the band beyond the trunks' reach: what shows a row going on.
    beyond: Vec<[f64; 2]>,
}

/// The rows in one scan (see the module docs), or `None` where no row is seen.
pub fn perceive(
    points: &[[f32; 3]],
    ground: Option<&GroundPlane>,
    params: &RowParams,
    scratch: &mut RowScratch,
) -> Option<Rows> {
    let RowScratch { xy, bins, uv, beyond } = scratch;
    xy.clear();
    beyond.clear();
    let ground_at = |x: f64, y: f64| ground.map_or(-params.sensor_height_m, |g| g.height_at(x, y));
    let reach = params.reach_m;
    let half = params.half_width_m;
    for p in points {
        let (x, y, z) = (f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
        if !(x.abs() <= BEYOND_M && y.abs() <= half) {
            continue;
        }
        let h = z - ground_at(x, y);
        if x.abs() <= reach && h >= params.band_m[0] && h <= params.band_m[1] {
            xy.push([x, y]);
        }
        if (BEYOND_BAND_M[0]..=BEYOND_BAND_M[1]).contains(&h) {
            beyond.push([x, y]);
        }
    }
    if xy.len() < 2 * MIN_TREES * MIN_TREE_POINTS {
        return None;
    }
    let nbins = (2.0 * half / BIN_M).ceil() as usize + 1;
    let score = |angle: f64, bins: &mut Vec<u32>| -> u64 {
        bins.clear();
        bins.resize(nbins, 0);
        let (s, c) = angle.sin_cos();
        for &[x, y] in xy.iter() {
            let v = -s * x + c * y;
            let b = ((v + half) / BIN_M).floor();
            if b >= 0.0 && (b as usize) < nbins {
                bins[b as usize] += 1;
            }
        }
        bins.iter().map(|&n| u64::from(n) * u64::from(n)).sum()
    };
    // coarse: every degree; then halve the step around the best four times
    let steps = MAX_ANGLE_DEG as i32;
    let mut best = (0.0_f64, 0_u64);
    for k in -steps..=steps {
        let a = f64::from(k).to_radians();
        let sc = score(a, bins);
        if sc > best.1 {
            best = (a, sc);
        }
    }
    let mut step = 0.5_f64.to_radians();
    for _ in 0..4 {
        for a in [best.0 - step, best.0 + step] {
            let sc = score(a, bins);
            if sc > best.1 {
                best = (a, sc);
            }
        }
        step *= 0.5;
    }
    let angle = best.0;
    score(angle, bins);
    let centre_of = |b: usize| (b as f64 + 0.5) * BIN_M - half;
    // the fullest bin each side, counted with its neighbours
    let smoothed = |b: usize| {
        let lo = b.saturating_sub(1);
        let hi = (b + 1).min(nbins - 1);
        bins[lo..=hi].iter().sum::<u32>()
    };
    let peak = |left: bool| {
        (0..nbins)
            .filter(|&b| if left { centre_of(b) >= MIN_ROW_OFFSET_M } else { centre_of(b) <= -MIN_ROW_OFFSET_M })
            .max_by_key(|&b| (smoothed(b), std::cmp::Reverse(b)))
            .filter(|&b| smoothed(b) as usize >= MIN_TREES * MIN_TREE_POINTS)
            .map(centre_of)
    };
    let (s, c) = angle.sin_cos();
    let mut trees_of = |at: Option<f64>| -> Vec<[f64; 2]> {
        let Some(at) = at else { return Vec::new() };
        uv.clear();
        uv.extend(xy.iter().map(|&[x, y]| [c * x + s * y, -s * x + c * y]).filter(|q| (q[1] - at).abs() <= ROW_BAND_M));
        uv.sort_by(|a, b| a[0].total_cmp(&b[0]));
        let mut trees = Vec::new();
        let mut start = 0;
        for i in 1..=uv.len() {
            if i == uv.len() || uv[i][0] - uv[i - 1][0] > TREE_GAP_M {
                let run = &uv[start..i];
                if run.len() >= MIN_TREE_POINTS {
                    let along = run.iter().map(|q| q[0]).sum::<f64>() / run.len() as f64;
                    let mut cross: Vec<f64> = run.iter().map(|q| q[1]).collect();
                    trees.push([along, median(&mut cross)]);
                }
                start = i;
            }
        }
        trees
    };
    let mut left = trees_of(peak(true));
    let mut right = trees_of(peak(false));
    if left.len() < MIN_TREES {
        left.clear();
    }
    if right.len() < MIN_TREES {
        right.clear();
    }
    let mut fit = fit_lines(&left, &right)?;
    // once more without the trees far off their line
    let mut res: Vec<f64> = fit.residuals.iter().map(|r| r.abs()).collect();
    let mad = 1.4826 * median(&mut res);
    let limit = (3.0 * mad).max(0.05);
    let keep = |trees: &mut Vec<[f64; 2]>, a: f64, b: f64| {
        trees.retain(|t| (t[1] - a - b * t[0]).abs() <= limit);
        if trees.len() < MIN_TREES {
            trees.clear();
        }
    };
    keep(&mut left, fit.a_left, fit.b);
    keep(&mut right, fit.a_right, fit.b);
    fit = fit_lines(&left, &right)?;
    // back from the searched direction: the lines v = a + b·u there
    let slope = fit.b.atan();
    let cos = slope.cos();
    let heading_rad = angle + slope;
    let side = |trees: &[[f64; 2]], a: f64| {
        (!trees.is_empty()).then(|| {
            // the trees' along positions on the line's own axis
            let along = |t: &[f64; 2]| (t[0] + fit.b * (t[1] - a)) * cos;
            let first_m = trees.iter().map(along).fold(f64::INFINITY, f64::min);
            let last_m = trees.iter().map(along).fold(f64::NEG_INFINITY, f64::max);
            // what stands in the row's line (between just outside it and the canopy's face toward
            // the lane) past its first and last tree
            let toward_lane = -a.signum();
            let (mut ahead, mut behind) = (0_usize, 0_usize);
            for &[x, y] in beyond.iter() {
                let (u, v) = (c * x + s * y, -s * x + c * y);
                let inward = (v - a - fit.b * u) * cos * toward_lane;
                if !(-BEYOND_OUTSIDE_M..=BEYOND_INSIDE_M).contains(&inward) {
                    continue;
                }
                let t = along(&[u, v]);
                ahead += usize::from(t > last_m + BEYOND_CLEAR_M);
                behind += usize::from(t < first_m - BEYOND_CLEAR_M);
            }
            Row {
                offset_m: a * cos,
                trees: trees.len() as u32,
                first_m,
                last_m,
                more_ahead: ahead >= BEYOND_POINTS,
                more_behind: behind >= BEYOND_POINTS,
            }
        })
    };
    let (l, r) = (side(&left, fit.a_left), side(&right, fit.a_right));
    let dh = cos * cos; // d atan(b) / db
    let cv = &fit.covariance; // (a_left, a_right, b)
    let var_heading = cv[2][2] * dh * dh;
    let (centre_m, covariance) = if l.is_some() && r.is_some() {
        let var_c = 0.25 * (cv[0][0] + cv[1][1] + 2.0 * cv[0][1]) * cos * cos;
        let cov_ch = 0.5 * (cv[0][2] + cv[1][2]) * cos * dh;
        (Some(0.5 * (fit.a_left + fit.a_right) * cos), [[var_c, cov_ch], [cov_ch, var_heading]])
    } else {
        (None, [[f64::INFINITY, 0.0], [0.0, var_heading]])
    };
    Some(Rows { heading_rad, left: l, right: r, centre_m, covariance, residual_m: fit.sigma, reach_m: reach })
}

/// Two parallel lines v = a_side + b·u fitted to the trees of each side (either may be empty).
struct LineFit {
    a_left: f64,
    a_right: f64,
    b: f64,
    /// Of (a_left, a_right, b); a side without trees has an infinite variance.
    covariance: [[f64; 3]; 3],
    sigma: f64,
    /// Left trees' residuals, then the right's.
    residuals: Vec<f64>,
}

fn fit_lines(left: &[[f64; 2]], right: &[[f64; 2]]) -> Option<LineFit> {
    let n = left.len() + right.len();
    if n < MIN_TREES + 1 {
        return None;
    }
    // normal equations of (a_l, a_r, b); a missing side's a is pinned at 0 (and reported infinite)
    let mut m = nalgebra::Matrix3::<f64>::zeros();
    let mut rhs = nalgebra::Vector3::<f64>::zeros();
    for (k, trees) in [left, right].into_iter().enumerate() {
        for &[u, v] in trees {
            let row = if k == 0 { nalgebra::Vector3::new(1.0, 0.0, u) } else { nalgebra::Vector3::new(0.0, 1.0, u) };
            m += row * row.transpose();
            rhs += row * v;
        }
    }
    for (k, trees) in [left, right].into_iter().enumerate() {
        if trees.is_empty() {
            m[(k, k)] = 1.0;
        }
    }
    let inv = m.try_inverse()?;
    let x = inv * rhs;
    // the along spread must fix the direction: trees all at one place do not
    if inv[(2, 2)] > 1.0 {
        return None;
    }
    let residuals: Vec<f64> = [left, right]
        .into_iter()
        .enumerate()
        .flat_map(|(k, trees)| trees.iter().map(move |&[u, v]| v - x[k] - x[2] * u))
        .collect();
    let params = 1 + usize::from(!left.is_empty()) + usize::from(!right.is_empty());
    let dof = n.saturating_sub(params).max(1);
    let sigma = (residuals.iter().map(|r| r * r).sum::<f64>() / dof as f64).sqrt().max(MIN_RESIDUAL_M);
    let mut covariance = [[0.0; 3]; 3];
    for (i, row) in covariance.iter_mut().enumerate() {
        for (j, c) in row.iter_mut().enumerate() {
            *c = inv[(i, j)] * sigma * sigma;
        }
    }
    for (k, trees) in [left, right].into_iter().enumerate() {
        if trees.is_empty() {
            covariance[k][k] = f64::INFINITY;
        }
    }
    Some(LineFit { a_left: x[0], a_right: x[1], b: x[2], covariance, sigma, residuals })
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let mid = v.len() / 2;
    let (_, m, _) = v.select_nth_unstable_by(mid, f64::total_cmp);
    *m
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Trunks of two rows `spacing` apart, the sensor `offset` left of the lane's centre and turned
    /// `yaw` from the rows, returns on each trunk's near face at heights through the band, and the
    /// canopy's face toward the lane above them.
    fn orchard(offset: f64, yaw: f64, spacing: f64, rows_to: f64, seed: u64) -> Vec<[f32; 3]> {
        orchard_with_gap(offset, yaw, spacing, rows_to, None, seed)
    }

    /// [`orchard`] with no trees in both rows over `gap` (along the lane, m).
    fn orchard_with_gap(
        offset: f64,
        yaw: f64,
        spacing: f64,
        rows_to: f64,
        gap: Option<(f64, f64)>,
        seed: u64,
    ) -> Vec<[f32; 3]> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut pts = Vec::new();
        let (s, c) = (-yaw).sin_cos();
        let to_sensor = |tx: f64, ty: f64| (c * tx - s * ty, s * tx + c * ty);
        let in_gap = |x: f64| gap.is_some_and(|(a, b)| x >= a && x <= b);
        for side in [1.0, -1.0] {
            let mut x = -12.0;
            while x <= rows_to {
                if in_gap(x) {
                    x += 1.5;
                    continue;
                }
                let jx = rng.random_range(-0.05..0.05);
                let jy = rng.random_range(-0.05..0.05);
                // the tree in the lane frame, then into the sensor's
                let (tx, ty) = (x + jx, side * spacing / 2.0 - offset + jy);
                let (sx, sy) = to_sensor(tx, ty);
                for k in 0..12 {
                    let z = -0.95 + 0.3 + 0.04 * f64::from(k);
                    let face = -side * 0.07;
                    pts.push([sx as f32, (sy + face) as f32, z as f32]);
                }
                // the canopy's face toward the lane, 1 m in from the row, 1–2.5 m up, around the tree
                for _ in 0..20 {
                    let (cx, cy) = to_sensor(tx + rng.random_range(-1.0..1.0), ty - side * 1.0);
                    pts.push([cx as f32, cy as f32, rng.random_range(0.05..1.55)]);
                }
                x += 1.5;
            }
        }
        // weeds in the lane, below the band
        for _ in 0..400 {
            let (x, y) = (rng.random_range(-10.0..10.0), rng.random_range(-1.5..1.5));
            pts.push([x, y, rng.random_range(-0.95..-0.7)]);
        }
        pts
    }

    fn perceive_default(points: &[[f32; 3]]) -> Option<Rows> {
        perceive(points, None, &RowParams::default(), &mut RowScratch::default())
    }

    #[test]
    fn the_lane_centre_and_the_rows_direction_are_found_off_centre_and_turned() {
        for (offset, yaw_deg) in [(0.0, 0.0), (0.3, 5.0), (-0.45, -12.0), (0.1, 20.0)] {
            let rows = perceive_default(&orchard(offset, f64::to_radians(yaw_deg), 3.5, 30.0, 1)).unwrap();
            let centre = rows.centre_m.unwrap();
            // the sensor is `offset` left of the centre: the centre is `offset` to its right
            assert!((centre + offset).abs() < 0.03, "{offset} {yaw_deg}: {rows:?}");
            assert!((rows.heading_rad + f64::to_radians(yaw_deg)).abs() < f64::to_radians(0.5), "{rows:?}");
            let sd = rows.covariance[0][0].sqrt();
            assert!(sd > 0.002 && sd < 0.03, "σ of the centre {sd}");
            assert_eq!(rows.end_ahead_m(), None, "the rows go on beyond the reach");
        }
    }

    #[test]
    fn the_end_of_the_rows_is_seen_where_the_trees_stop() {
        let rows = perceive_default(&orchard(0.0, 0.0, 3.5, 3.0, 2)).unwrap();
        // trees every 1.5 m from 12 m behind: the last at 3 m
        let end = rows.end_ahead_m().expect("the trees stop 3 m ahead");
        assert!((end - 3.0).abs() < 0.1, "{end}");
    }

    /// Trees missing in both rows from 2 m to 14 m ahead: the trunks stop within the reach, but the
    /// canopy beyond the gap shows the rows going on.
    #[test]
    fn a_gap_in_both_rows_is_not_the_end_of_the_rows() {
        let pts = orchard_with_gap(0.0, 0.0, 3.5, 30.0, Some((2.0, 14.0)), 6);
        let rows = perceive_default(&pts).unwrap();
        let (l, r) = (rows.left.unwrap(), rows.right.unwrap());
        assert!(l.last_m < END_WITHIN_M && r.last_m < END_WITHIN_M, "the trunks stop before the gap: {rows:?}");
        assert!(l.more_ahead && r.more_ahead && rows.end_ahead_m().is_none(), "{rows:?}");
        // and the same rows ending there are an end
        let end = perceive_default(&orchard(0.0, 0.0, 3.5, 1.6, 6)).unwrap();
        assert!(end.end_ahead_m().is_some_and(|e| (e - 1.5).abs() < 0.1), "{end:?}");
        // behind the sensor likewise: trees again 10.5 m behind, past the trunks' reach
        let behind = perceive_default(&orchard_with_gap(0.0, 0.0, 3.5, 30.0, Some((-9.5, -2.0)), 7)).unwrap();
        assert!(behind.end_behind_m().is_none(), "{behind:?}");
    }

    /// A gap in one row (its trees stop 1 m ahead) while the other goes on: not the rows' end.
    #[test]
    fn a_gap_in_one_row_is_not_the_end_of_the_rows() {
        let pts: Vec<[f32; 3]> =
            orchard(0.0, 0.0, 3.5, 3.0, 5).into_iter().filter(|p| !(p[1] < -1.0 && p[0] > 1.0)).collect();
        let rows = perceive_default(&pts).unwrap();
        assert!(rows.centre_m.is_some() && rows.end_ahead_m().is_none(), "{rows:?}");
        let full = perceive_default(&orchard(0.0, 0.0, 3.5, 3.0, 5)).unwrap();
        assert!(full.end_ahead_m().is_some());
    }

    #[test]
    fn one_row_gives_its_direction_and_no_centre() {
        let pts: Vec<[f32; 3]> = orchard(0.0, 0.05, 3.5, 30.0, 3).into_iter().filter(|p| p[1] > -0.5).collect();
        let rows = perceive_default(&pts).unwrap();
        assert!(rows.left.is_some() && rows.right.is_none() && rows.centre_m.is_none(), "{rows:?}");
        assert!((rows.heading_rad + 0.05).abs() < f64::to_radians(0.5));
        assert!(rows.covariance[1][1].is_finite());
    }

    #[test]
    fn a_headland_with_no_rows_and_empty_or_hostile_scans_give_nothing() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let weeds: Vec<[f32; 3]> =
            (0..2000).map(|_| [rng.random_range(-10.0..10.0), rng.random_range(-3.0..3.0), -0.8]).collect();
        assert_eq!(perceive_default(&weeds), None);
        assert_eq!(perceive_default(&[]), None);
        let nan = vec![[f32::NAN, 0.0, 0.0]; 100];
        assert_eq!(perceive_default(&nan), None);
        let huge = vec![[f32::MAX, f32::MIN, f32::MAX]; 100];
        assert_eq!(perceive_default(&huge), None);
        // every point on one spot: no direction
        let spot = vec![[2.0_f32, 1.5, -0.4]; 500];
        assert_eq!(perceive_default(&spot), None);
    }
}
