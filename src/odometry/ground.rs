//! Ground segmentation of one scan. On the flat floor of a lane a 16-beam sensor's ground rings stay
//! at the same ranges around the sensor whatever it does, so registering them pulls toward "no
//! motion" along the lane; the odometer keeps the ground only for what it does constrain (roll,
//! pitch, height) and registers the rest on trunks and leaves.
//!
//! Method: the scan's points within [`GroundParams::radius_m`] fall into square cells of
//! `cell_m`; each cell's lowest point is a ground candidate. A plane z = a·x + b·y + c is fitted to
//! the candidates by least squares, three times, each time keeping the candidates within
//! `plane_band_m` of the last fit (cells under a canopy whose lowest point is a leaf drop out). A
//! point is ground when its cell's lowest point is within the band of the plane and the point is
//! within `height_m` above that lowest point — local, so bumps and ruts a plane cannot follow stay
//! ground. Points beyond the radius, or in cells with no ground candidate, are not ground.

use nalgebra::{Matrix3, Vector3};

/// Parameters of [`segment_ground`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundParams {
    /// Side of the cells (m).
    pub cell_m: f64,
    /// Points farther than this horizontally are not classified (m).
    pub radius_m: f64,
    /// A candidate farther than this from the plane is not ground (m).
    pub plane_band_m: f64,
    /// A point at most this far above its cell's lowest point is ground (m).
    pub height_m: f64,
    /// The sensor's height above the ground, for the first fit (m): candidates far from z = −h
    /// are ignored from the start.
    pub sensor_height_m: f64,
}

impl Default for GroundParams {
    fn default() -> Self {
        GroundParams { cell_m: 1.0, radius_m: 25.0, plane_band_m: 0.25, height_m: 0.12, sensor_height_m: 0.95 }
    }
}

/// The fitted plane z = a·x + b·y + c in the sensor frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundPlane {
    pub a: f64,
    pub b: f64,
    pub c: f64,
    /// Candidates in the last fit.
    pub support: usize,
}

impl GroundPlane {
    pub fn height_at(&self, x: f64, y: f64) -> f64 {
        self.a * x + self.b * y + self.c
    }
}

/// Marks the ground points of `points` (sensor frame) in `is_ground` (resized to match) and returns
/// the plane, or `None` (and no ground) when fewer than 10 cells support one.
pub fn segment_ground(points: &[[f32; 3]], params: &GroundParams, is_ground: &mut Vec<bool>) -> Option<GroundPlane> {
    is_ground.clear();
    is_ground.resize(points.len(), false);
    let cells_per_side = ((2.0 * params.radius_m / params.cell_m).ceil() as usize).max(1);
    let radius2 = params.radius_m * params.radius_m;
    let cell_of = |p: &[f32; 3]| -> Option<usize> {
        let (x, y) = (f64::from(p[0]), f64::from(p[1]));
        // squared: `hypot` cost 4 % of a live run's odometer
        if x * x + y * y > radius2 {
            return None;
        }
        let cx = ((x + params.radius_m) / params.cell_m).floor() as usize;
        let cy = ((y + params.radius_m) / params.cell_m).floor() as usize;
        (cx < cells_per_side && cy < cells_per_side).then_some(cy * cells_per_side + cx)
    };
    let mut lowest: Vec<Option<[f32; 3]>> = vec![None; cells_per_side * cells_per_side];
    for p in points {
        if let Some(c) = cell_of(p)
            && let Some(slot) = lowest.get_mut(c)
            && slot.is_none_or(|q| p[2] < q[2])
        {
            *slot = Some(*p);
        }
    }
    let candidates: Vec<[f64; 3]> =
        lowest.iter().flatten().map(|p| [f64::from(p[0]), f64::from(p[1]), f64::from(p[2])]).collect();
    let mut plane = GroundPlane { a: 0.0, b: 0.0, c: -params.sensor_height_m, support: 0 };
    let mut band = 2.0 * params.plane_band_m;
    for _ in 0..3 {
        plane = fit(&candidates, &plane, band)?;
        band = params.plane_band_m;
    }
    for (p, g) in points.iter().zip(is_ground.iter_mut()) {
        let Some(low) = cell_of(p).and_then(|c| lowest.get(c).copied().flatten()) else { continue };
        let (lx, ly, lz) = (f64::from(low[0]), f64::from(low[1]), f64::from(low[2]));
        *g = (lz - plane.height_at(lx, ly)).abs() <= params.plane_band_m && f64::from(p[2]) - lz <= params.height_m;
    }
    Some(plane)
}

/// Least squares of the candidates within `band` of `around`.
fn fit(candidates: &[[f64; 3]], around: &GroundPlane, band: f64) -> Option<GroundPlane> {
    let mut ata = Matrix3::zeros();
    let mut atb = Vector3::zeros();
    let mut n = 0;
    for &[x, y, z] in candidates {
        if (z - around.height_at(x, y)).abs() > band {
            continue;
        }
        let row = Vector3::new(x, y, 1.0);
        ata += row * row.transpose();
        atb += row * z;
        n += 1;
    }
    if n < 10 {
        return None;
    }
    let s = ata.lu().solve(&atb)?;
    Some(GroundPlane { a: s.x, b: s.y, c: s.z, support: n })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::indexing_slicing)]
    use super::*;

    #[test]
    fn a_tilted_floor_with_trunks_and_canopy_is_split() {
        let mut points = Vec::new();
        let mut truth = Vec::new();
        // floor 0.95 m below the sensor, tilted 2° in pitch, rings out to 15 m
        let slope = 2f64.to_radians().tan();
        for r in 1..30 {
            for k in 0..360 {
                let a = f64::from(k).to_radians();
                let (x, y) = (0.5 * f64::from(r) * a.cos(), 0.5 * f64::from(r) * a.sin());
                points.push([x as f32, y as f32, (-0.95 + slope * x) as f32]);
                truth.push(true);
            }
        }
        // trunks at ±1.75 m every 2 m, canopy above 1 m
        for i in -5..5 {
            for side in [-1.75f64, 1.75] {
                for h in 0..30 {
                    let x = 2.0 * f64::from(i);
                    points.push([x as f32, side as f32, (-0.95 + slope * x + 0.05 * f64::from(h)) as f32]);
                    truth.push(0.05 * f64::from(h) <= 0.12);
                }
            }
        }
        let mut is_ground = Vec::new();
        let plane = segment_ground(&points, &GroundParams::default(), &mut is_ground).unwrap();
        assert!((plane.a - slope).abs() < 1e-3 && plane.b.abs() < 1e-3 && (plane.c + 0.95).abs() < 1e-3, "{plane:?}");
        let wrong = is_ground.iter().zip(&truth).filter(|(a, b)| a != b).count();
        assert_eq!(wrong, 0);
    }

    #[test]
    fn too_few_points_give_no_plane_and_no_ground() {
        let points = vec![[1.0f32, 0.0, -1.0]; 5];
        let mut g = Vec::new();
        assert!(segment_ground(&points, &GroundParams::default(), &mut g).is_none());
        assert_eq!(g, vec![false; 5]);
    }
}
