//! The orchard as geometry, built from a [`Scenario`] and its seed: ground heightfield, trees (leaning
//! trunks and canopies of leaf clusters with gaps), weeds, bird nets. Everything is in the orchard
//! frame (see [`scenario`](super::scenario)); lat/lon come from [`World::frame`].
//!
//! The world is built once and never changes; every random choice is drawn here from the scenario's
//! seed in a fixed order, so the same scenario and seed give the same world.

use nalgebra::{Point2, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use super::scenario::Scenario;
use crate::geo::{GeoError, GeoPoint, OdomFrame, ZoneChoice};

/// A sphere (leaf cluster, weed tuft).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sphere {
    pub centre: Vector3<f64>,
    pub radius_m: f64,
}

/// One tree: a leaning trunk (a cylinder from `base` to `trunk_top`) and a canopy of leaf clusters.
#[derive(Debug, Clone, PartialEq)]
pub struct Tree {
    pub row: usize,
    pub base: Vector3<f64>,
    pub trunk_top: Vector3<f64>,
    pub trunk_radius_m: f64,
    pub clusters: Vec<Sphere>,
    /// A sphere that holds the whole canopy (for culling).
    pub canopy_bound: Sphere,
}

/// A bird net: a horizontal mesh at `height_m` above the ground over a polygon.
#[derive(Debug, Clone, PartialEq)]
pub struct Net {
    pub outline: Vec<Point2<f64>>,
    pub height_m: f64,
    pub hit_probability: f64,
    /// Axis-aligned bounds of the outline: (min, max).
    pub bounds: (Point2<f64>, Point2<f64>),
}

impl Net {
    /// Whether (x, y) lies inside the outline (even–odd rule).
    pub fn contains(&self, x: f64, y: f64) -> bool {
        let (lo, hi) = self.bounds;
        if x < lo.x || x > hi.x || y < lo.y || y > hi.y {
            return false;
        }
        let n = self.outline.len();
        let mut inside = false;
        for i in 0..n {
            let a = self.outline[i];
            let b = self.outline[(i + 1) % n];
            if (a.y > y) != (b.y > y) && x < (b.x - a.x) * (y - a.y) / (b.y - a.y) + a.x {
                inside = !inside;
            }
        }
        inside
    }
}

/// A smooth hump (positive height) or hollow (negative).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Bump {
    x: f64,
    y: f64,
    radius_m: f64,
    height_m: f64,
}

/// The ground: undulation (a sum of waves) + bumps + two ruts along each lane.
#[derive(Debug, Clone, PartialEq)]
pub struct Ground {
    waves: Vec<(f64, f64, f64, f64)>,
    bumps: Vec<Bump>,
    /// For each 2 m cell, every bump that reaches into it (a bump is listed in each cell its
    /// support overlaps, so one cell's list is all a point needs).
    bump_grid: std::collections::HashMap<(i32, i32), Vec<u32>>,
    /// The largest sum of |height| over the bumps listed in one cell.
    bump_bound_m: f64,
    /// Lane centre lines (y) and the half distance between the two ruts of a lane.
    lanes_y: Vec<f64>,
    rut_half_spacing_m: f64,
    rut_depth_m: f64,
    rut_x: (f64, f64),
    /// The most ruts whose supports overlap at one point.
    ruts_overlapping: usize,
}

const BUMP_CELL_M: f64 = 2.0;
/// A bump reaches this many radii, a rut this many σ: beyond, exactly nothing.
const BUMP_REACH_RADII: f64 = 3.0;
const RUT_SIGMA_M: f64 = 0.08;
const RUT_REACH_SIGMAS: f64 = 4.0;
/// Over this length at each headland a rut fades out (smoothly), rather than ending in a step.
const RUT_FADE_M: f64 = 1.0;

/// A Gaussian of unit peak at d² = 0 with variance `sigma2`, lowered and rescaled so that it
/// reaches exactly 0 at d² = `reach2` (continuous, no step where the support ends).
fn truncated_gaussian(d2: f64, sigma2: f64, reach2: f64) -> f64 {
    if d2 >= reach2 {
        return 0.0;
    }
    let floor = (-0.5 * reach2 / sigma2).exp();
    ((-0.5 * d2 / sigma2).exp() - floor) / (1.0 - floor)
}

/// 0 at `t ≤ 0`, 1 at `t ≥ 1`, smooth between.
fn smoothstep(t: f64) -> f64 {
    let t = t.clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

impl Ground {
    /// Height of the ground at (x, y): the waves, each bump once, and the ruts. Continuous
    /// everywhere (no steps where the bump cells meet, where a bump's or a rut's support ends, or
    /// at the ends of the ruts).
    pub fn height_at(&self, x: f64, y: f64) -> f64 {
        let mut h: f64 = self.waves.iter().map(|(kx, ky, phase, amp)| amp * (kx * x + ky * y + phase).sin()).sum();
        let cell = ((x / BUMP_CELL_M).floor() as i32, (y / BUMP_CELL_M).floor() as i32);
        if let Some(ids) = self.bump_grid.get(&cell) {
            for &i in ids {
                h += self.bumps[i as usize].height_over(x, y);
            }
        }
        h - self.rut_depth_below(x, y)
    }

    fn rut_depth_below(&self, x: f64, y: f64) -> f64 {
        if self.rut_depth_m <= 0.0 || x <= self.rut_x.0 || x >= self.rut_x.1 {
            return 0.0;
        }
        let fade = smoothstep((x - self.rut_x.0).min(self.rut_x.1 - x) / RUT_FADE_M);
        let (sigma2, reach2) = (RUT_SIGMA_M * RUT_SIGMA_M, (RUT_REACH_SIGMAS * RUT_SIGMA_M).powi(2));
        let mut depth = 0.0;
        for &ly in &self.lanes_y {
            for side in [-1.0, 1.0] {
                let d = y - (ly + side * self.rut_half_spacing_m);
                depth += truncated_gaussian(d * d, sigma2, reach2);
            }
        }
        self.rut_depth_m * fade * depth
    }

    /// Unit normal of the ground at (x, y), by central differences.
    pub fn normal_at(&self, x: f64, y: f64) -> Vector3<f64> {
        let e = 0.02;
        let dhdx = (self.height_at(x + e, y) - self.height_at(x - e, y)) / (2.0 * e);
        let dhdy = (self.height_at(x, y + e) - self.height_at(x, y - e)) / (2.0 * e);
        Vector3::new(-dhdx, -dhdy, 1.0).normalize()
    }

    /// A bound on |height| anywhere: every wave's amplitude, the most the bumps of one cell can
    /// add up to inside it (each at its highest point in the cell), and the ruts that can overlap
    /// at one point.
    pub fn max_abs_height_m(&self) -> f64 {
        self.waves.iter().map(|w| w.3.abs()).sum::<f64>()
            + self.bump_bound_m
            + self.rut_depth_m * self.ruts_overlapping as f64
    }
}

impl Bump {
    fn height_over(&self, x: f64, y: f64) -> f64 {
        self.height_at_d2((x - self.x).powi(2) + (y - self.y).powi(2))
    }

    fn height_at_d2(&self, d2: f64) -> f64 {
        let r2 = self.radius_m * self.radius_m;
        self.height_m * truncated_gaussian(d2, r2, BUMP_REACH_RADII * BUMP_REACH_RADII * r2)
    }

    /// The bump's largest height (signed) anywhere in a lookup cell: at the cell's point nearest to
    /// its centre.
    fn most_over_cell(&self, (cx, cy): (i32, i32)) -> f64 {
        let gap = |v: f64, c: i32| {
            let (lo, hi) = (f64::from(c) * BUMP_CELL_M, f64::from(c + 1) * BUMP_CELL_M);
            (lo - v).max(v - hi).max(0.0)
        };
        self.height_at_d2(gap(self.x, cx).powi(2) + gap(self.y, cy).powi(2))
    }
}

/// The most of the lines `ys` (ruts) lying within `reach` of one point.
fn most_within(mut ys: Vec<f64>, reach: f64) -> usize {
    ys.sort_by(f64::total_cmp);
    let mut most = 0;
    let mut first = 0;
    for last in 0..ys.len() {
        while ys[last] - ys[first] >= 2.0 * reach {
            first += 1;
        }
        most = most.max(last + 1 - first);
    }
    most
}

/// Where the sky is blocked, for the GNSS twin.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sky {
    Open,
    /// Within the canopy margin of a tree row.
    NearCanopy,
    UnderNet,
}

/// Everything the devices can see.
#[derive(Debug, Clone)]
pub struct World {
    /// The orchard frame: lat/lon ↔ (x along the rows, y left).
    pub frame: OdomFrame,
    pub ground: Ground,
    pub trees: Vec<Tree>,
    pub weeds: Vec<Sphere>,
    pub nets: Vec<Net>,
    /// y of each tree row.
    pub rows_y_m: Vec<f64>,
    /// y of the centre of each lane (between rows i and i+1).
    pub lanes_y_m: Vec<f64>,
    pub row_length_m: f64,
    pub canopy_radius_m: f64,
    pub canopy_margin_m: f64,
    /// Extent of the orchard, headlands included: (min, max) corners.
    pub bounds: (Point2<f64>, Point2<f64>),
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WorldError {
    #[error("the orchard's origin cannot be projected: {0}")]
    Geo(#[from] GeoError),
}

fn gauss(rng: &mut ChaCha8Rng, sigma: f64) -> f64 {
    if sigma > 0.0 { Normal::new(0.0, sigma).map(|n| n.sample(rng)).unwrap_or(0.0) } else { 0.0 }
}

impl World {
    pub fn build(s: &Scenario) -> Result<World, WorldError> {
        let o = &s.orchard;
        let frame =
            OdomFrame::at_start(GeoPoint::new(o.origin_lat_deg, o.origin_lon_deg), o.bearing_deg, ZoneChoice::Auto)?;
        let mut rng = ChaCha8Rng::seed_from_u64(s.seed);
        let rows_y_m: Vec<f64> = (0..o.rows).map(|r| -(r as f64) * o.row_spacing_m).collect();
        let lanes_y_m: Vec<f64> = rows_y_m.windows(2).map(|w| 0.5 * (w[0] + w[1])).collect();
        let margin = o.headland_m + 2.0;
        let bounds = (
            Point2::new(-margin, rows_y_m.last().copied().unwrap_or(0.0) - o.row_spacing_m),
            Point2::new(o.row_length_m + margin, o.row_spacing_m),
        );

        // ground
        let g = &s.ground;
        let mut waves = Vec::new();
        for i in 0..4 {
            let wavelength = g.wavelength_m * (1.0 + 1.7 * i as f64);
            let dir: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            let k = std::f64::consts::TAU / wavelength;
            let phase: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            waves.push((k * dir.cos(), k * dir.sin(), phase, g.undulation_m / 4.0 * (1.0 + i as f64) / 2.5));
        }
        let area_m2 = (bounds.1.x - bounds.0.x) * (bounds.1.y - bounds.0.y);
        let n_bumps = (area_m2 / 100.0 * g.bumps_per_100m2).round() as usize;
        let mut bumps = Vec::with_capacity(n_bumps);
        let mut bump_grid: std::collections::HashMap<(i32, i32), Vec<u32>> = std::collections::HashMap::new();
        for i in 0..n_bumps {
            let b = Bump {
                x: rng.random_range(bounds.0.x..bounds.1.x),
                y: rng.random_range(bounds.0.y..bounds.1.y),
                radius_m: g.bump_radius_m * rng.random_range(0.6..1.4),
                height_m: g.bump_height_m * rng.random_range(-1.0..1.0),
            };
            let reach = BUMP_REACH_RADII * b.radius_m;
            let (x0, x1) = (((b.x - reach) / BUMP_CELL_M).floor() as i32, ((b.x + reach) / BUMP_CELL_M).floor() as i32);
            let (y0, y1) = (((b.y - reach) / BUMP_CELL_M).floor() as i32, ((b.y + reach) / BUMP_CELL_M).floor() as i32);
            for cx in x0..=x1 {
                for cy in y0..=y1 {
                    bump_grid.entry((cx, cy)).or_default().push(i as u32);
                }
            }
            bumps.push(b);
        }
        let bump_bound_m = bump_grid
            .iter()
            .map(|(&cell, ids)| {
                let (mut up, mut down) = (0.0f64, 0.0f64);
                for &i in ids {
                    let b: &Bump = &bumps[i as usize];
                    let most = b.most_over_cell(cell);
                    if most > 0.0 { up += most } else { down -= most }
                }
                up.max(down)
            })
            .fold(0.0, f64::max);
        let rut_half_spacing_m = s.vehicle.track_centre_distance_m / 2.0;
        let ruts_y = lanes_y_m.iter().flat_map(|&ly| [ly - rut_half_spacing_m, ly + rut_half_spacing_m]).collect();
        let ground = Ground {
            waves,
            bumps,
            bump_grid,
            bump_bound_m,
            lanes_y: lanes_y_m.clone(),
            rut_half_spacing_m,
            rut_depth_m: g.rut_depth_m,
            rut_x: (-o.headland_m, o.row_length_m + o.headland_m),
            ruts_overlapping: most_within(ruts_y, RUT_REACH_SIGMAS * RUT_SIGMA_M),
        };

        // trees
        let t = &s.trees;
        let mut trees = Vec::new();
        let per_row = (o.row_length_m / t.spacing_m).floor() as usize + 1;
        for (row, &row_y) in rows_y_m.iter().enumerate() {
            for k in 0..per_row {
                let along = k as f64 * t.spacing_m;
                // draw everything for every slot, so that a gap does not shift the other trees
                let jx = gauss(&mut rng, t.position_jitter_m);
                let jy = gauss(&mut rng, t.position_jitter_m);
                let missing = rng.random::<f64>() < t.missing_fraction;
                let radius = (t.trunk_radius_m + gauss(&mut rng, t.trunk_radius_jitter_m)).max(0.01);
                let lean = gauss(&mut rng, t.lean_deg.to_radians());
                let lean_dir: f64 = rng.random_range(0.0..std::f64::consts::TAU);
                let seed: u64 = rng.random();
                let in_gap = t.gaps.iter().any(|gap| gap.row == row && along >= gap.from_m && along <= gap.to_m);
                if missing || in_gap {
                    continue;
                }
                let (x, y) = (along + jx, row_y + jy);
                let base = Vector3::new(x, y, ground.height_at(x, y));
                let h = t.trunk_height_m;
                let trunk_top = base
                    + Vector3::new(lean.sin() * lean_dir.cos() * h, lean.sin() * lean_dir.sin() * h, lean.cos() * h);
                let clusters = canopy(&mut ChaCha8Rng::seed_from_u64(seed), t, trunk_top, base.z);
                let centre = Vector3::new(trunk_top.x, trunk_top.y, 0.5 * (trunk_top.z + base.z + t.canopy_top_m));
                let reach = clusters.iter().map(|c| (c.centre - centre).norm() + c.radius_m).fold(0.0, f64::max);
                trees.push(Tree {
                    row,
                    base,
                    trunk_top,
                    trunk_radius_m: radius,
                    clusters,
                    canopy_bound: Sphere { centre, radius_m: reach.max((trunk_top - centre).norm()) },
                });
            }
        }

        // weeds, over the lanes and headlands (not under the trunks)
        let w = &s.weeds;
        let n_weeds = (area_m2 * w.per_m2).round() as usize;
        let mut weeds = Vec::with_capacity(n_weeds);
        for _ in 0..n_weeds {
            let x = rng.random_range(bounds.0.x..bounds.1.x);
            let y = rng.random_range(bounds.0.y..bounds.1.y);
            let r = w.radius_m * rng.random_range(0.5..1.5);
            let height = w.height_m * rng.random_range(0.3..1.0);
            weeds.push(Sphere { centre: Vector3::new(x, y, ground.height_at(x, y) + height - r), radius_m: r });
        }

        let nets = s
            .nets
            .iter()
            .map(|n| {
                let outline: Vec<Point2<f64>> = n.outline_m.iter().map(|p| Point2::new(p[0], p[1])).collect();
                let lo = outline
                    .iter()
                    .fold(Point2::new(f64::INFINITY, f64::INFINITY), |a, p| Point2::new(a.x.min(p.x), a.y.min(p.y)));
                let hi = outline.iter().fold(Point2::new(f64::NEG_INFINITY, f64::NEG_INFINITY), |a, p| {
                    Point2::new(a.x.max(p.x), a.y.max(p.y))
                });
                Net { outline, height_m: n.height_m, hit_probability: n.hit_probability, bounds: (lo, hi) }
            })
            .collect();

        Ok(World {
            frame,
            ground,
            trees,
            weeds,
            nets,
            rows_y_m,
            lanes_y_m,
            row_length_m: o.row_length_m,
            canopy_radius_m: t.canopy_radius_m,
            canopy_margin_m: s.gnss.canopy_margin_m,
            bounds,
        })
    }

    /// The net over (x, y), if any.
    pub fn net_over(&self, x: f64, y: f64) -> Option<&Net> {
        self.nets.iter().find(|n| n.contains(x, y))
    }

    /// Horizontal distance from (x, y) to the nearest canopy edge of a row (negative inside a canopy).
    pub fn distance_to_canopy_m(&self, x: f64, y: f64) -> f64 {
        let along = if x < 0.0 {
            -x
        } else if x > self.row_length_m {
            x - self.row_length_m
        } else {
            0.0
        };
        self.rows_y_m
            .iter()
            .map(|ry| {
                let across = (y - ry).abs() - self.canopy_radius_m;
                if along > 0.0 { across.max(0.0).hypot(along) } else { across }
            })
            .fold(f64::INFINITY, f64::min)
    }

    /// What blocks the sky at (x, y), for the receiver.
    pub fn sky(&self, x: f64, y: f64) -> Sky {
        if self.net_over(x, y).is_some() {
            Sky::UnderNet
        } else if self.distance_to_canopy_m(x, y) < self.canopy_margin_m {
            Sky::NearCanopy
        } else {
            Sky::Open
        }
    }

    /// Latitude/longitude of an orchard-frame point.
    pub fn to_geo(&self, x: f64, y: f64) -> Result<GeoPoint, GeoError> {
        self.frame.odom_to_geo(Point2::new(x, y))
    }
}

/// Leaf clusters of one canopy: centres drawn in an ellipsoid above the trunk top, denser towards
/// the middle, with a few empty sectors (gaps), radii varying ±50 %.
fn canopy(rng: &mut ChaCha8Rng, t: &super::scenario::TreeSpec, trunk_top: Vector3<f64>, ground_z: f64) -> Vec<Sphere> {
    let bottom = trunk_top.z;
    let top = ground_z + t.canopy_top_m;
    let half_height = 0.5 * (top - bottom).max(0.1);
    let centre = Vector3::new(trunk_top.x, trunk_top.y, bottom + half_height);
    // two or three missing sectors make the canopy uneven, as pruned trees are
    let gaps: Vec<f64> = (0..rng.random_range(1..=3)).map(|_| rng.random_range(0.0..std::f64::consts::TAU)).collect();
    let mut clusters = Vec::with_capacity(t.clusters_per_tree);
    let mut tries = 0;
    while clusters.len() < t.clusters_per_tree && tries < 20 * t.clusters_per_tree.max(1) {
        tries += 1;
        let u: Vector3<f64> =
            Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
        if u.norm() > 1.0 {
            continue;
        }
        let azimuth = u.y.atan2(u.x);
        if gaps.iter().any(|g| (crate::geo::wrap_pi(azimuth - g)).abs() < 0.35) && u.xy().norm() > 0.4 {
            continue;
        }
        let r = t.cluster_radius_m * rng.random_range(0.5..1.5);
        let c = centre + Vector3::new(u.x * t.canopy_radius_m, u.y * t.canopy_radius_m * 0.9, u.z * half_height);
        clusters.push(Sphere { centre: c, radius_m: r });
    }
    clusters
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::scenario::{NetSpec, TreeGap};

    fn scenario() -> Scenario {
        let mut s = Scenario::default();
        s.nets.push(NetSpec {
            outline_m: vec![[30.0, -8.5], [70.0, -8.5], [70.0, -5.5], [30.0, -5.5]],
            height_m: 3.5,
            hit_probability: 0.03,
        });
        s.trees.gaps.push(TreeGap { row: 1, from_m: 40.0, to_m: 46.0 });
        s
    }

    #[test]
    fn the_same_seed_builds_the_same_world_and_another_seed_another() {
        let a = World::build(&scenario()).unwrap();
        let b = World::build(&scenario()).unwrap();
        assert_eq!(a.trees, b.trees);
        assert_eq!(a.weeds, b.weeds);
        let mut s = scenario();
        s.seed = 2;
        assert_ne!(World::build(&s).unwrap().trees, a.trees);
    }

    #[test]
    fn rows_hold_trees_at_their_spacing_with_the_gap_empty() {
        let w = World::build(&scenario()).unwrap();
        let row1: Vec<&Tree> = w.trees.iter().filter(|t| t.row == 1).collect();
        // 64 slots, ~3 % missing, 4 in the gap
        assert!((55..=61).contains(&row1.len()), "{}", row1.len());
        assert!(row1.iter().all(|t| !(40.2..45.8).contains(&t.base.x)));
        assert!(row1.iter().all(|t| (t.base.y + 3.5).abs() < 0.4));
        for t in &w.trees {
            assert!(t.clusters.len() == 45 || t.clusters.is_empty());
            assert!(
                t.clusters
                    .iter()
                    .all(|c| (c.centre - t.canopy_bound.centre).norm() + c.radius_m <= t.canopy_bound.radius_m + 1e-9)
            );
        }
    }

    /// The ground as written down: every wave, every bump (however far) and every rut, with no
    /// lookup structure.
    fn brute_force_height(g: &Ground, x: f64, y: f64) -> f64 {
        let waves: f64 = g.waves.iter().map(|(kx, ky, phase, amp)| amp * (kx * x + ky * y + phase).sin()).sum();
        let bumps: f64 = g.bumps.iter().map(|b| b.height_over(x, y)).sum();
        waves + bumps - g.rut_depth_below(x, y)
    }

    fn rough() -> Scenario {
        let mut s = scenario();
        s.ground.bumps_per_100m2 = 40.0;
        s.ground.bump_height_m = 0.12;
        s.ground.bump_radius_m = 0.9;
        s.ground.undulation_m = 0.1;
        s.ground.rut_depth_m = 0.06;
        s
    }

    #[test]
    fn the_ground_adds_each_bump_once_and_stays_within_its_bound() {
        for s in [scenario(), rough()] {
            let w = World::build(&s).unwrap();
            let bound = w.ground.max_abs_height_m();
            let (lo, hi) = w.bounds;
            let (mut worst, mut highest) = (0.0f64, 0.0f64);
            for k in 0..40_000u64 {
                let h = crate::lidar::sim::mix64(k);
                let x = lo.x - 3.0 + (h & 0xFFFF) as f64 / 65536.0 * (hi.x - lo.x + 6.0);
                let y = lo.y - 3.0 + ((h >> 16) & 0xFFFF) as f64 / 65536.0 * (hi.y - lo.y + 6.0);
                let z = w.ground.height_at(x, y);
                worst = worst.max((z - brute_force_height(&w.ground, x, y)).abs());
                highest = highest.max(z.abs());
            }
            assert!(worst < 1e-12, "height_at differs from the sum over all bumps by {worst} m");
            assert!(highest <= bound, "ground {highest} m high against a bound of {bound} m");
            // the bound is a bound, not a gross over-estimate
            assert!(highest > 0.3 * bound, "{highest} {bound}");
        }
    }

    #[test]
    fn the_ground_has_no_steps() {
        // across the 2 m lookup cells, the supports' edges and the ends of the ruts, one millimetre
        // apart the ground differs by less than its steepest slope allows
        let w = World::build(&rough()).unwrap();
        let (lo, hi) = w.bounds;
        let (mut worst, mut steepest) = (0.0f64, 0.0f64);
        for k in 0..40_000u64 {
            let h = crate::lidar::sim::mix64(k ^ 0x5eed);
            let x = lo.x + (h & 0xFFFF) as f64 / 65536.0 * (hi.x - lo.x);
            let y = lo.y + ((h >> 16) & 0xFFFF) as f64 / 65536.0 * (hi.y - lo.y);
            for (dx, dy) in [(0.001, 0.0), (0.0, 0.001)] {
                worst = worst.max((w.ground.height_at(x + dx, y + dy) - w.ground.height_at(x, y)).abs());
            }
            if w.ground.rut_depth_below(x, y) == 0.0 {
                steepest = steepest.max(w.ground.normal_at(x, y).z.acos().to_degrees());
            }
        }
        for line in [2.0, 4.0, 10.0, -2.0] {
            for y in [-1.0, -1.75, -5.3] {
                worst = worst.max((w.ground.height_at(line + 5e-4, y) - w.ground.height_at(line - 5e-4, y)).abs());
                worst = worst.max((w.ground.height_at(y, line + 5e-4) - w.ground.height_at(y, line - 5e-4)).abs());
            }
        }
        for x in [w.ground.rut_x.0, w.ground.rut_x.1] {
            for &ly in &w.lanes_y_m {
                let y = ly + w.ground.rut_half_spacing_m;
                worst = worst.max((w.ground.height_at(x + 5e-4, y) - w.ground.height_at(x - 5e-4, y)).abs());
            }
        }
        assert!(worst < 0.001, "a {worst} m step in 1 mm");
        // beside the ruts, rough ground tilts by degrees, not the tens a bump counted nine times gave
        assert!(steepest < 20.0, "{steepest}°");
    }

    #[test]
    fn the_ground_is_uneven_by_centimetres_with_ruts_in_the_lanes() {
        let w = World::build(&scenario()).unwrap();
        let heights: Vec<f64> = (0..500).map(|i| w.ground.height_at(f64::from(i) * 0.2, -1.75 + 0.7)).collect();
        let span = heights.iter().fold(f64::NEG_INFINITY, |a, h| a.max(*h))
            - heights.iter().fold(f64::INFINITY, |a, h| a.min(*h));
        assert!((0.02..0.4).contains(&span), "{span}");
        assert!(heights.iter().all(|h| h.abs() <= w.ground.max_abs_height_m()));
        // a rut under each track: lower than a hand's width beside it
        let lane = w.lanes_y_m[0];
        let rut = w.ground.height_at(10.0, lane + 0.3);
        let beside = w.ground.height_at(10.0, lane + 0.55);
        assert!(beside - rut > 0.015, "{rut} {beside}");
        let n = w.ground.normal_at(10.0, lane);
        assert!(n.z > 0.95);
    }

    #[test]
    fn the_sky_is_blocked_under_the_net_and_near_the_canopy() {
        let w = World::build(&scenario()).unwrap();
        assert_eq!(w.sky(50.0, -7.0), Sky::UnderNet);
        assert_eq!(w.sky(50.0, -1.75), Sky::Open);
        assert_eq!(w.sky(50.0, -1.2), Sky::NearCanopy);
        assert_eq!(w.sky(-5.0, -1.75), Sky::Open);
        assert!((w.distance_to_canopy_m(50.0, -1.75) - 0.65).abs() < 1e-9);
    }

    #[test]
    fn the_orchard_frame_is_anchored_at_the_first_row_start() {
        let s = scenario();
        let w = World::build(&s).unwrap();
        let g = w.to_geo(0.0, 0.0).unwrap();
        assert!(
            (g.lat_deg - s.orchard.origin_lat_deg).abs() < 1e-12
                && (g.lon_deg - s.orchard.origin_lon_deg).abs() < 1e-12
        );
    }
}
