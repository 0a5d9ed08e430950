//! Ray casting against the [`World`]: the first surface a LiDAR ray meets, found through a spatial
//! index built once from the world. Pure: the same world, ray and key give the same answer.
//!
//! **The index** is one 2-D uniform grid of [`CELL_M`] columns over the orchard's bounds and a
//! [`GROUND_MARGIN_M`] margin of open ground around them. Each column lists, in flat arrays, the
//! primitives whose footprint touches it — leaf clusters and weeds (spheres, copied into the column
//! so that a column's spheres are read in one sweep), trunks (leaning cylinders with a top cap) —
//! and the height range they span. A ray walks the columns along its horizontal projection
//! (Amanatides–Woo), tests the primitives of each column whose height range it crosses, and stops at
//! the first column whose far side is beyond the nearest hit found so far. Before the walk, the ray
//! is clipped to the slab between the lowest ground and the highest canopy: a ray that rises out of
//! it meets nothing more, and a ray pointing up never reaches the ground.
//!
//! **The ground** is `world.ground.height_at`, sampled every [`GROUND_SAMPLE_M`] and interpolated
//! bilinearly (the sampled ground stays within 3 mm of `height_at` on the default world). Each
//! column's 11 × 11 samples and their maximum are computed the first time a ray comes low enough
//! to need them — so building the index costs nothing for the ground, and a column's maximum lets
//! a ray pass over it without looking closer. Inside a column the ray is
//! sampled at the ground's spacing and the first sign change of (ray height − ground height) is
//! refined by linear interpolation.
//!
//! **Partly transparent surfaces**: a leaf cluster returns light with probability
//! `foliage_density` per crossing, a net with its `hit_probability`. Whether a crossing returns is
//! a hash of the ray's `key` and the primitive's id, so the answer does not depend on the order in
//! which the walk meets primitives (a sphere listed in three columns is tested three times, with
//! the same outcome): the hit is the nearest crossing that returns.
//!
//! **Nets** are horizontal meshes at z = `height_m` over their outline (z = 0 is the ground's mean
//! level: the heightfield undulates around it). Beyond the margin there is nothing: a ray that
//! leaves the grid returns nothing.

use nalgebra::Vector3;
use std::sync::OnceLock;
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};

use super::world::{Ground, Net, World};
use crate::lidar::sim::mix64;

/// Width of a grid column.
pub const CELL_M: f64 = 0.5;
/// Ground samples per column side.
const SAMPLES_PER_CELL: usize = 10;
const SAMPLE_NODES: usize = SAMPLES_PER_CELL + 1;
/// Spacing of the ground samples.
pub const GROUND_SAMPLE_M: f64 = CELL_M / SAMPLES_PER_CELL as f64;
const PER_SAMPLE: f64 = SAMPLES_PER_CELL as f64 / CELL_M;
/// Open ground around the world's bounds (the farthest a −1° beam from 1 m sees the ground is ~57 m).
pub const GROUND_MARGIN_M: f64 = 60.0;
/// Trunks reach this far below their base, so that no gap opens between a trunk on a slope and
/// the ground.
const TRUNK_BELOW_BASE_M: f64 = 0.1;

/// What a ray hit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Surface {
    Ground,
    Trunk,
    Foliage,
    Weed,
    Net,
}

/// The first surface that returned light along a ray.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RayHit {
    /// Distance from the ray's origin (the ray's direction is a unit vector).
    pub range_m: f64,
    /// The hit point, orchard frame.
    pub point: Vector3<f64>,
    /// Unit surface normal at the hit, facing the ray (`normal · direction ≤ 0`).
    pub normal: Vector3<f64>,
    pub surface: Surface,
}

/// A sphere as a column holds it.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Ball {
    centre: [f64; 3],
    radius_m: f64,
    radius_sq: f64,
    id: u32,
    foliage: bool,
}

/// A leaning trunk: a cylinder from `bottom` along the unit `axis` for `length_m`, capped at the top.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Trunk {
    bottom: Vector3<f64>,
    axis: Vector3<f64>,
    length_m: f64,
    radius_sq: f64,
}

/// Ground samples of one column, row-major from its low corner, and their maximum.
#[derive(Debug, Clone, PartialEq)]
struct Patch {
    max_m: f64,
    heights_m: [f32; SAMPLE_NODES * SAMPLE_NODES],
}

/// Columns are stored in tiles of `TILE` × `TILE`, so that the columns a ray walks through lie
/// near each other in memory whichever way it goes.
const TILE: usize = 8;

/// A column: where it is stored and where it lies.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Col {
    slot: usize,
    cx: usize,
    cy: usize,
}

/// What a ray needs to know of a column first, in one place: the height span of its objects, its
/// ground maximum, and where its lists start (they end where the next slot's start).
#[derive(Debug)]
struct Column {
    z_lo_m: f32,
    z_hi_m: f32,
    /// f32 bits of the maximum of the column's ground samples; +∞ until they are taken.
    ground_max_bits: AtomicU32,
    first_ball: u32,
    first_trunk: u32,
}

/// What the nearest hit so far is.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Nearest {
    Nothing,
    Ball(Ball),
    Trunk(u32),
    Ground(Col),
    Net(f64),
}

/// A ray being cast: origin, unit direction, key of its trials, and the nearest hit so far.
#[derive(Debug, Clone, Copy)]
struct Ray {
    o: Vector3<f64>,
    d: Vector3<f64>,
    key: u64,
    best_t: f64,
    nearest: Nearest,
}

/// The spatial index over a [`World`], ready for [`RayIndex::cast`].
#[derive(Debug)]
pub struct RayIndex {
    origin_x_m: f64,
    origin_y_m: f64,
    /// Columns along x and y (multiples of `TILE`).
    nx: usize,
    ny: usize,
    /// One per slot, and one more that ends the lists.
    columns: Vec<Column>,
    /// The columns' spheres, each column's from the lowest up, with their height spans beside them
    /// (read first: a ray stops at the first sphere above it).
    balls: Vec<Ball>,
    ball_z_m: Vec<[f32; 2]>,
    trunk_ids: Vec<u32>,
    trunks: Vec<Trunk>,
    ground: Ground,
    patches: Vec<OnceLock<Box<Patch>>>,
    /// The ground lies between these heights (see [`ground_bounds`]).
    ground_lo_m: f64,
    ground_hi_m: f64,
    /// Nothing but nets lies above this.
    top_m: f64,
    nets: Vec<Net>,
    net_thresholds: Vec<Threshold>,
    foliage_threshold: Threshold,
    /// Id of the first net (spheres take 0.., nets follow).
    first_net_id: u32,
}

/// The chance that a crossing returns, as a comparison against a uniform 64-bit hash.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Threshold {
    Always,
    Below(u64),
}

impl Threshold {
    fn of(p: f64) -> Threshold {
        if p >= 1.0 {
            Threshold::Always
        } else if p > 0.0 {
            // p · 2^64; the cast saturates
            Threshold::Below((p * 18_446_744_073_709_551_616.0) as u64)
        } else {
            Threshold::Below(0)
        }
    }

    #[inline]
    fn passes(self, key: u64, id: u32) -> bool {
        match self {
            Threshold::Always => true,
            Threshold::Below(t) => mix64(key ^ u64::from(id).wrapping_mul(0xD1B5_4A32_D192_ED03)) < t,
        }
    }
}

/// The storage slot of column (cx, cy) in a grid `nx` columns wide.
#[inline]
fn slot_of(nx: usize, cx: usize, cy: usize) -> usize {
    ((cy / TILE) * (nx / TILE) + cx / TILE) * TILE * TILE + (cy % TILE) * TILE + cx % TILE
}

impl RayIndex {
    /// Indexes `world`; leaf clusters return light with `foliage_density` per crossing (the
    /// scenario's `trees.foliage_density`, which the world does not carry).
    pub fn new(world: &World, foliage_density: f64) -> RayIndex {
        let (lo, hi) = world.bounds;
        let origin_x_m = lo.x - GROUND_MARGIN_M;
        let origin_y_m = lo.y - GROUND_MARGIN_M;
        let tiles = |span_m: f64| ((span_m + 2.0 * GROUND_MARGIN_M) / (CELL_M * TILE as f64)).ceil().max(1.0) as usize;
        let (nx, ny) = (tiles(hi.x - lo.x) * TILE, tiles(hi.y - lo.y) * TILE);
        let slots = nx * ny;
        let cell_of = |x: f64, y: f64| -> (usize, usize) {
            let cx = ((x - origin_x_m) / CELL_M).floor().clamp(0.0, (nx - 1) as f64) as usize;
            let cy = ((y - origin_y_m) / CELL_M).floor().clamp(0.0, (ny - 1) as f64) as usize;
            (cx, cy)
        };
        let slots_under = |x0: f64, x1: f64, y0: f64, y1: f64| {
            let (ax, ay) = cell_of(x0, y0);
            let (bx, by) = cell_of(x1, y1);
            (ay..=by).flat_map(move |cy| (ax..=bx).map(move |cx| slot_of(nx, cx, cy)))
        };

        // every sphere: leaf clusters, then weeds; ids in that order
        let clusters = world.trees.iter().flat_map(|t| t.clusters.iter().map(|c| (c, true)));
        let balls_all: Vec<Ball> = clusters
            .chain(world.weeds.iter().map(|w| (w, false)))
            .enumerate()
            .map(|(i, (s, foliage))| Ball {
                centre: [s.centre.x, s.centre.y, s.centre.z],
                radius_m: s.radius_m,
                radius_sq: s.radius_m * s.radius_m,
                id: i as u32,
                foliage,
            })
            .collect();
        let trunks: Vec<Trunk> = world
            .trees
            .iter()
            .map(|t| {
                let along = t.trunk_top - t.base;
                let height = along.norm().max(1e-6);
                let axis = along / height;
                Trunk {
                    bottom: t.base - axis * TRUNK_BELOW_BASE_M,
                    axis,
                    length_m: height + TRUNK_BELOW_BASE_M,
                    radius_sq: t.trunk_radius_m * t.trunk_radius_m,
                }
            })
            .collect();
        let trunk_radius: Vec<f64> = world.trees.iter().map(|t| t.trunk_radius_m).collect();
        let trunk_box = |t: &Trunk, r: f64| {
            let top = t.bottom + t.axis * t.length_m;
            let (x0, x1) = (t.bottom.x.min(top.x) - r, t.bottom.x.max(top.x) + r);
            let (y0, y1) = (t.bottom.y.min(top.y) - r, t.bottom.y.max(top.y) + r);
            (x0, x1, y0, y1, t.bottom.z.min(top.z) - r, t.bottom.z.max(top.z) + r)
        };

        // count, prefix-sum, fill: the columns' lists in one flat array each
        let mut z_span = vec![(f64::INFINITY, f64::NEG_INFINITY); slots];
        let mut ball_start = vec![0u32; slots + 1];
        for b in &balls_all {
            let ([x, y, z], r) = (b.centre, b.radius_m);
            for slot in slots_under(x - r, x + r, y - r, y + r) {
                ball_start[slot + 1] += 1;
                z_span[slot] = (z_span[slot].0.min(z - r), z_span[slot].1.max(z + r));
            }
        }
        let mut trunk_start = vec![0u32; slots + 1];
        for (t, &r) in trunks.iter().zip(&trunk_radius) {
            let (x0, x1, y0, y1, z0, z1) = trunk_box(t, r);
            for slot in slots_under(x0, x1, y0, y1) {
                trunk_start[slot + 1] += 1;
                z_span[slot] = (z_span[slot].0.min(z0), z_span[slot].1.max(z1));
            }
        }
        for i in 0..slots {
            ball_start[i + 1] += ball_start[i];
            trunk_start[i + 1] += trunk_start[i];
        }
        let mut balls = vec![EMPTY_BALL; ball_start[slots] as usize];
        let mut fill = ball_start.clone();
        for b in &balls_all {
            let ([x, y, _], r) = (b.centre, b.radius_m);
            for slot in slots_under(x - r, x + r, y - r, y + r) {
                balls[fill[slot] as usize] = *b;
                fill[slot] += 1;
            }
        }
        for c in 0..slots {
            if let Some(list) = balls.get_mut(ball_start[c] as usize..ball_start[c + 1] as usize) {
                list.sort_by(|a, b| (a.centre[2] - a.radius_m).total_cmp(&(b.centre[2] - b.radius_m)));
            }
        }
        // widened by a millimetre: f32 must not cut a sphere short
        let ball_z_m = balls
            .iter()
            .map(|b| [(b.centre[2] - b.radius_m - 1e-3) as f32, (b.centre[2] + b.radius_m + 1e-3) as f32])
            .collect();
        let mut trunk_ids = vec![0u32; trunk_start[slots] as usize];
        let mut fill = trunk_start.clone();
        for (i, (t, &r)) in trunks.iter().zip(&trunk_radius).enumerate() {
            let (x0, x1, y0, y1, _, _) = trunk_box(t, r);
            for slot in slots_under(x0, x1, y0, y1) {
                trunk_ids[fill[slot] as usize] = i as u32;
                fill[slot] += 1;
            }
        }

        let (ground_lo_m, ground_hi_m) = ground_bounds(world);
        let top_m = z_span.iter().map(|s| s.1).fold(ground_hi_m, f64::max);
        let columns = (0..=slots)
            .map(|i| {
                let (z0, z1) = z_span.get(i).copied().unwrap_or((f64::INFINITY, f64::NEG_INFINITY));
                Column {
                    z_lo_m: (z0 - 1e-3) as f32,
                    z_hi_m: (z1 + 1e-3) as f32,
                    ground_max_bits: AtomicU32::new(f32::INFINITY.to_bits()),
                    first_ball: ball_start[i],
                    first_trunk: trunk_start[i],
                }
            })
            .collect();
        RayIndex {
            origin_x_m,
            origin_y_m,
            nx,
            ny,
            columns,
            balls,
            ball_z_m,
            trunk_ids,
            trunks,
            ground: world.ground.clone(),
            patches: (0..slots).map(|_| OnceLock::new()).collect(),
            ground_lo_m,
            ground_hi_m,
            top_m,
            nets: world.nets.clone(),
            net_thresholds: world.nets.iter().map(|n| Threshold::of(n.hit_probability)).collect(),
            foliage_threshold: Threshold::of(foliage_density),
            first_net_id: balls_all.len() as u32,
        }
    }

    /// The first surface that returns light along `origin + t · direction`, 0 < t ≤ `max_range_m`.
    /// `direction` must be a unit vector. `key` decides the partly transparent crossings (leaves,
    /// nets): the same key gives the same answer; give each ray its own random key.
    pub fn cast(&self, origin: &Vector3<f64>, direction: &Vector3<f64>, max_range_m: f64, key: u64) -> Option<RayHit> {
        let mut ray = Ray { o: *origin, d: *direction, key, best_t: max_range_m, nearest: Nearest::Nothing };
        let (o, d) = (ray.o, ray.d);
        for (i, (net, threshold)) in self.nets.iter().zip(&self.net_thresholds).enumerate() {
            if d.z.abs() < 1e-12 {
                break;
            }
            let t = (net.height_m - o.z) / d.z;
            if t > 0.0 && t < ray.best_t {
                let p = o + d * t;
                if net.contains(p.x, p.y) && threshold.passes(key, self.first_net_id + i as u32) {
                    ray.best_t = t;
                    ray.nearest = Nearest::Net(d.z);
                }
            }
        }
        if let Some((t_enter, t_leave)) = self.clip(&o, &d, ray.best_t) {
            self.walk(&mut ray, t_enter, t_leave);
        }
        self.finish(&ray)
    }

    /// Visits the columns along the ray from `t_enter` until the nearest hit is behind the column
    /// or the ray reaches `t_leave`.
    fn walk(&self, ray: &mut Ray, t_enter: f64, t_leave: f64) {
        let (o, d) = (ray.o, ray.d);
        let p = o + d * t_enter;
        let mut cx = (((p.x - self.origin_x_m) / CELL_M).floor() as i64).clamp(0, self.nx as i64 - 1);
        let mut cy = (((p.y - self.origin_y_m) / CELL_M).floor() as i64).clamp(0, self.ny as i64 - 1);
        let (step_x, mut next_x, delta_x) = axis_walk(o.x, d.x, self.origin_x_m, cx);
        let (step_y, mut next_y, delta_y) = axis_walk(o.y, d.y, self.origin_y_m, cy);
        let mut t0 = t_enter;
        loop {
            let t1 = next_x.min(next_y).min(t_leave);
            let (ux, uy) = (cx as usize, cy as usize);
            self.visit(Col { slot: slot_of(self.nx, ux, uy), cx: ux, cy: uy }, ray, t0, t1);
            if ray.best_t <= t1 || t1 >= t_leave {
                return;
            }
            if next_x < next_y {
                cx += step_x;
                next_x += delta_x;
            } else {
                cy += step_y;
                next_y += delta_y;
            }
            if cx < 0 || cy < 0 || cx >= self.nx as i64 || cy >= self.ny as i64 {
                return;
            }
            t0 = t1;
        }
    }

    /// The part of the ray (t in [enter, leave]) inside the grid and the slab where anything but a
    /// net can be.
    fn clip(&self, o: &Vector3<f64>, d: &Vector3<f64>, max_t: f64) -> Option<(f64, f64)> {
        let x0 = self.origin_x_m;
        let y0 = self.origin_y_m;
        let x1 = x0 + self.nx as f64 * CELL_M;
        let y1 = y0 + self.ny as f64 * CELL_M;
        let z0 = self.ground_lo_m - 1e-3;
        let z1 = self.top_m + 1e-3;
        let (mut enter, mut leave) = (0.0f64, max_t);
        for (o, d, lo, hi) in [(o.x, d.x, x0, x1), (o.y, d.y, y0, y1), (o.z, d.z, z0, z1)] {
            if d.abs() < 1e-12 {
                if o < lo || o > hi {
                    return None;
                }
                continue;
            }
            let (a, b) = ((lo - o) / d, (hi - o) / d);
            enter = enter.max(a.min(b));
            leave = leave.min(a.max(b));
        }
        (enter < leave).then_some((enter, leave))
    }

    /// Tests one column's primitives and ground over the ray's stretch [t0, t1] inside it.
    #[inline]
    fn visit(&self, col: Col, ray: &mut Ray, t0: f64, t1: f64) {
        let Some(column) = self.columns.get(col.slot) else { return };
        let za = ray.o.z + ray.d.z * t0;
        let zb = ray.o.z + ray.d.z * t1;
        let (z_lo, z_hi) = if za < zb { (za, zb) } else { (zb, za) };
        if z_hi >= f64::from(column.z_lo_m) && z_lo <= f64::from(column.z_hi_m) {
            self.visit_objects(col.slot, ray, z_lo, z_hi);
        }
        if z_lo <= self.ground_hi_m
            && t0 < ray.best_t
            && z_lo <= f64::from(f32::from_bits(column.ground_max_bits.load(Ordering::Relaxed)))
            && let Some(t) = self.ground_crossing(col, self.patch(col), &ray.o, &ray.d, t0, t1.min(ray.best_t))
            && t < ray.best_t
        {
            ray.best_t = t;
            ray.nearest = Nearest::Ground(col);
        }
    }

    /// The column's spheres and trunks; the ray is between `z_lo` and `z_hi` in the column.
    fn visit_objects(&self, slot: usize, ray: &mut Ray, z_lo: f64, z_hi: f64) {
        let (o, d) = (ray.o, ray.d);
        let (Some(this), Some(next)) = (self.columns.get(slot), self.columns.get(slot + 1)) else { return };
        let balls = this.first_ball as usize..next.first_ball as usize;
        let (z_lo32, z_hi32) = (z_lo as f32, z_hi as f32);
        // the ray's height within this column bounds the spheres it can meet here (one it meets in
        // another column is listed there too)
        for (i, z) in self.ball_z_m.get(balls.clone()).unwrap_or(&[]).iter().enumerate() {
            if z[0] > z_hi32 {
                break;
            }
            if z[1] < z_lo32 {
                continue;
            }
            let Some(b) = self.balls.get(balls.start + i) else { break };
            let oc = [b.centre[0] - o.x, b.centre[1] - o.y, b.centre[2] - o.z];
            let along = oc[0] * d.x + oc[1] * d.y + oc[2] * d.z;
            if along - b.radius_m >= ray.best_t || along + b.radius_m <= 0.0 {
                continue;
            }
            let off_sq = oc[0] * oc[0] + oc[1] * oc[1] + oc[2] * oc[2] - along * along;
            let half_sq = b.radius_sq - off_sq;
            if half_sq < 0.0 {
                continue;
            }
            let half = half_sq.sqrt();
            // from inside a cluster (the sensor among leaves) the leaves ahead are at its far side
            let t = if along - half > 0.0 { along - half } else { along + half };
            if t < ray.best_t && (!b.foliage || self.foliage_threshold.passes(ray.key, b.id)) {
                ray.best_t = t;
                ray.nearest = Nearest::Ball(*b);
            }
        }
        let trunks = this.first_trunk as usize..next.first_trunk as usize;
        for &i in self.trunk_ids.get(trunks).unwrap_or(&[]) {
            if let Some(t) = self.trunks.get(i as usize).and_then(|tr| trunk_crossing(tr, &o, &d))
                && t < ray.best_t
            {
                ray.best_t = t;
                ray.nearest = Nearest::Trunk(i);
            }
        }
    }

    /// The ground samples of a column, taken on first use.
    fn patch(&self, col: Col) -> &Patch {
        match self.patches.get(col.slot) {
            Some(slot) => slot.get_or_init(|| {
                let patch = self.sample_patch(col);
                if let Some(c) = self.columns.get(col.slot) {
                    // the maximum of f32 samples: exact as an f32
                    c.ground_max_bits.store((patch.max_m as f32).to_bits(), Ordering::Relaxed);
                }
                Box::new(patch)
            }),
            None => &FLAT_PATCH,
        }
    }

    fn sample_patch(&self, col: Col) -> Patch {
        let mut p = Patch { max_m: f64::NEG_INFINITY, heights_m: [0.0; SAMPLE_NODES * SAMPLE_NODES] };
        let mut min_m = f64::INFINITY;
        for j in 0..SAMPLE_NODES {
            // from the global sample number, so that neighbouring columns share their border samples exactly
            let y = self.origin_y_m + (col.cy * SAMPLES_PER_CELL + j) as f64 * GROUND_SAMPLE_M;
            for i in 0..SAMPLE_NODES {
                let x = self.origin_x_m + (col.cx * SAMPLES_PER_CELL + i) as f64 * GROUND_SAMPLE_M;
                let h = self.ground.height_at(x, y) as f32;
                p.heights_m[j * SAMPLE_NODES + i] = h;
                p.max_m = p.max_m.max(f64::from(h));
                min_m = min_m.min(f64::from(h));
            }
        }
        if (p.max_m > self.ground_hi_m || min_m < self.ground_lo_m)
            && !OUT_OF_BOUNDS_WARNED.swap(true, Ordering::Relaxed)
        {
            tracing::warn!(
                x_m = self.origin_x_m + col.cx as f64 * CELL_M,
                y_m = self.origin_y_m + col.cy as f64 * CELL_M,
                "the ground reaches {min_m:.3}..{:.3} m, beyond the bounds {:.3}..{:.3} m the LiDAR twin assumed: \
                 rays passing there may miss it",
                p.max_m,
                self.ground_lo_m,
                self.ground_hi_m
            );
        }
        p
    }

    /// Column-local sample coordinates of (x, y): the sample square (i, j) and the position in it.
    #[inline]
    fn local(&self, col: Col, x: f64, y: f64) -> (usize, usize, f64, f64) {
        let u = ((x - self.origin_x_m) * PER_SAMPLE - (col.cx * SAMPLES_PER_CELL) as f64)
            .clamp(0.0, SAMPLES_PER_CELL as f64);
        let v = ((y - self.origin_y_m) * PER_SAMPLE - (col.cy * SAMPLES_PER_CELL) as f64)
            .clamp(0.0, SAMPLES_PER_CELL as f64);
        let i = (u as usize).min(SAMPLES_PER_CELL - 1);
        let j = (v as usize).min(SAMPLES_PER_CELL - 1);
        (i, j, u - i as f64, v - j as f64)
    }

    /// The four samples around square (i, j): (00, 10, 01, 11).
    #[inline]
    fn corners(patch: &Patch, i: usize, j: usize) -> (f64, f64, f64, f64) {
        let h = |i: usize, j: usize| f64::from(patch.heights_m.get(j * SAMPLE_NODES + i).copied().unwrap_or(0.0));
        (h(i, j), h(i + 1, j), h(i, j + 1), h(i + 1, j + 1))
    }

    #[inline]
    fn height_in(&self, col: Col, patch: &Patch, x: f64, y: f64) -> f64 {
        let (i, j, fu, fv) = self.local(col, x, y);
        let (h00, h10, h01, h11) = Self::corners(patch, i, j);
        (h00 * (1.0 - fu) + h10 * fu) * (1.0 - fv) + (h01 * (1.0 - fu) + h11 * fu) * fv
    }

    /// Where the ray first goes below the ground within [t0, t1] in this column.
    fn ground_crossing(
        &self,
        col: Col,
        patch: &Patch,
        o: &Vector3<f64>,
        d: &Vector3<f64>,
        t0: f64,
        t1: f64,
    ) -> Option<f64> {
        if t1 <= t0 {
            return None;
        }
        let horizontal = (d.x * d.x + d.y * d.y).sqrt();
        let steps = ((t1 - t0) * horizontal * PER_SAMPLE).ceil().clamp(1.0, 4.0 * SAMPLES_PER_CELL as f64) as usize;
        let dt = (t1 - t0) / steps as f64;
        let above = |t: f64| {
            let p = o + d * t;
            p.z - self.height_in(col, patch, p.x, p.y)
        };
        let mut prev_t = t0;
        let mut prev_f = above(t0);
        if prev_f <= 0.0 {
            return Some(t0);
        }
        for k in 1..=steps {
            let t = if k == steps { t1 } else { t0 + dt * k as f64 };
            let f = above(t);
            if f <= 0.0 {
                return Some(prev_t + (t - prev_t) * prev_f / (prev_f - f));
            }
            prev_t = t;
            prev_f = f;
        }
        None
    }

    fn finish(&self, ray: &Ray) -> Option<RayHit> {
        let (d, t) = (&ray.d, ray.best_t);
        let point = ray.o + d * t;
        let (normal, surface) = match ray.nearest {
            Nearest::Nothing => return None,
            Nearest::Net(dz) => (Vector3::new(0.0, 0.0, -dz.signum()), Surface::Net),
            Nearest::Ball(b) => {
                let n = (point - Vector3::from(b.centre)) / b.radius_m;
                (n, if b.foliage { Surface::Foliage } else { Surface::Weed })
            }
            Nearest::Trunk(i) => {
                let tr = self.trunks.get(i as usize)?;
                let w = point - tr.bottom;
                let s = w.dot(&tr.axis);
                let n = if s >= tr.length_m - 1e-9 { tr.axis } else { w - tr.axis * s };
                (n, Surface::Trunk)
            }
            Nearest::Ground(col) => {
                let patch = self.patch(col);
                let (i, j, fu, fv) = self.local(col, point.x, point.y);
                let (h00, h10, h01, h11) = Self::corners(patch, i, j);
                let dhdx = ((h10 - h00) * (1.0 - fv) + (h11 - h01) * fv) * PER_SAMPLE;
                let dhdy = ((h01 - h00) * (1.0 - fu) + (h11 - h10) * fu) * PER_SAMPLE;
                (Vector3::new(-dhdx, -dhdy, 1.0), Surface::Ground)
            }
        };
        let n = normal.try_normalize(1e-12).unwrap_or(-d);
        let normal = if n.dot(d) > 0.0 { -n } else { n };
        Some(RayHit { range_m: t, point, normal, surface })
    }

    /// Height of the ground the rays meet at (x, y) (the sampled heightfield); `None` outside the
    /// grid.
    pub fn ground_height_m(&self, x: f64, y: f64) -> Option<f64> {
        let fx = (x - self.origin_x_m) / CELL_M;
        let fy = (y - self.origin_y_m) / CELL_M;
        if fx < 0.0 || fy < 0.0 || fx >= self.nx as f64 || fy >= self.ny as f64 {
            return None;
        }
        let (cx, cy) = (fx as usize, fy as usize);
        let col = Col { slot: slot_of(self.nx, cx, cy), cx, cy };
        Some(self.height_in(col, self.patch(col), x, y))
    }

    /// Takes the ground samples of every column within `radius_m` of (x, y) now rather than on first
    /// use, so that a real-time run does not stall while its first turns look around; returns the
    /// columns sampled.
    pub fn sample_ground_around(&self, x: f64, y: f64, radius_m: f64) -> usize {
        let cell = |v: f64, origin: f64, n: usize| ((v - origin) / CELL_M).floor().clamp(0.0, (n - 1) as f64) as usize;
        let (x0, x1) = (cell(x - radius_m, self.origin_x_m, self.nx), cell(x + radius_m, self.origin_x_m, self.nx));
        let (y0, y1) = (cell(y - radius_m, self.origin_y_m, self.ny), cell(y + radius_m, self.origin_y_m, self.ny));
        let mut n = 0;
        for cy in y0..=y1 {
            for cx in x0..=x1 {
                let col = Col { slot: slot_of(self.nx, cx, cy), cx, cy };
                std::hint::black_box(self.patch(col));
                n += 1;
            }
        }
        n
    }

    /// Primitives indexed: (spheres, trunks, nets).
    pub fn counts(&self) -> (usize, usize, usize) {
        (self.first_net_id as usize, self.trunks.len(), self.nets.len())
    }
}

static OUT_OF_BOUNDS_WARNED: AtomicBool = AtomicBool::new(false);

/// Heights the ground stays between, for clipping rays and passing over columns without sampling
/// them: the extremes of `height_at` on a [`BOUND_SAMPLE_M`] lattice over the world's bounds, widened
/// by `max_abs_height_m` for what lies between the lattice points, and never wider than
/// ±`max_abs_height_m` itself (a true bound on the ground's height). Outside the bounds the world
/// has no bumps or ruts. A column found beyond these bounds when sampled is reported once
/// (`tracing::warn`).
fn ground_bounds(world: &World) -> (f64, f64) {
    let (lo, hi) = world.bounds;
    let allowance = world.ground.max_abs_height_m();
    let (mut min_m, mut max_m) = (0.0f64, 0.0f64);
    let nx = ((hi.x - lo.x + 4.0) / BOUND_SAMPLE_M).ceil() as usize;
    let ny = ((hi.y - lo.y + 4.0) / BOUND_SAMPLE_M).ceil() as usize;
    for j in 0..=ny {
        for i in 0..=nx {
            let h =
                world.ground.height_at(lo.x - 2.0 + i as f64 * BOUND_SAMPLE_M, lo.y - 2.0 + j as f64 * BOUND_SAMPLE_M);
            min_m = min_m.min(h);
            max_m = max_m.max(h);
        }
    }
    ((min_m - allowance).max(-allowance), (max_m + allowance).min(allowance))
}

/// Lattice spacing of [`ground_bounds`].
const BOUND_SAMPLE_M: f64 = 0.25;

const EMPTY_BALL: Ball = Ball { centre: [0.0; 3], radius_m: 0.0, radius_sq: 0.0, id: 0, foliage: false };
static FLAT_PATCH: Patch = Patch { max_m: 0.0, heights_m: [0.0; SAMPLE_NODES * SAMPLE_NODES] };

/// Amanatides–Woo set-up along one axis: the step in columns, the t of the first column border
/// and the t between borders.
fn axis_walk(o: f64, d: f64, grid_origin: f64, cell: i64) -> (i64, f64, f64) {
    if d > 1e-12 {
        let border = grid_origin + (cell + 1) as f64 * CELL_M;
        (1, (border - o) / d, CELL_M / d)
    } else if d < -1e-12 {
        let border = grid_origin + cell as f64 * CELL_M;
        (-1, (border - o) / d, -CELL_M / d)
    } else {
        (0, f64::INFINITY, f64::INFINITY)
    }
}

/// The nearest t > 0 where the ray meets the trunk's side or top cap.
fn trunk_crossing(tr: &Trunk, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<f64> {
    let w = o - tr.bottom;
    let dd = d.dot(&tr.axis);
    let wd = w.dot(&tr.axis);
    let a = 1.0 - dd * dd;
    let mut best = f64::INFINITY;
    if a > 1e-12 {
        let b = w.dot(d) - wd * dd;
        let c = w.norm_squared() - wd * wd - tr.radius_sq;
        let disc = b * b - a * c;
        if disc >= 0.0 {
            let t = (-b - disc.sqrt()) / a;
            let s = wd + t * dd;
            if t > 0.0 && (0.0..=tr.length_m).contains(&s) {
                best = t;
            }
        }
    }
    if dd.abs() > 1e-12 {
        let t = (tr.length_m - wd) / dd;
        if t > 0.0 && t < best {
            let q = w + d * t - tr.axis * tr.length_m;
            if q.norm_squared() <= tr.radius_sq {
                best = t;
            }
        }
    }
    best.is_finite().then_some(best)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::scenario::{NetSpec, Scenario};

    /// A scenario with flat ground and nothing on it but what a test adds.
    fn bare() -> Scenario {
        let mut s = Scenario::default();
        s.ground.undulation_m = 0.0;
        s.ground.bumps_per_100m2 = 0.0;
        s.ground.rut_depth_m = 0.0;
        s.trees.missing_fraction = 1.0;
        s.weeds.per_m2 = 0.0;
        s
    }

    fn unit(x: f64, y: f64, z: f64) -> Vector3<f64> {
        Vector3::new(x, y, z).normalize()
    }

    #[test]
    fn a_ray_down_onto_flat_ground_hits_at_the_height_over_the_sine() {
        let w = World::build(&bare()).unwrap();
        let idx = RayIndex::new(&w, 0.5);
        let o = Vector3::new(10.0, -1.75, 1.0);
        for deg in [1.0f64, 3.0, 7.0, 15.0, 60.0, 90.0] {
            let (s, c) = deg.to_radians().sin_cos();
            let d = Vector3::new(c * 0.6, c * 0.8, -s);
            let hit = idx.cast(&o, &d, 200.0, 7).unwrap();
            assert_eq!(hit.surface, Surface::Ground);
            assert!((hit.range_m - 1.0 / s).abs() < 1e-9, "{deg}°: {}", hit.range_m);
            assert!((hit.normal - Vector3::z()).norm() < 1e-9);
        }
        // up, level, or beyond the range: nothing
        assert!(idx.cast(&o, &unit(1.0, 0.0, 0.1), 200.0, 7).is_none());
        assert!(idx.cast(&o, &unit(1.0, 0.0, 0.0), 200.0, 7).is_none());
        assert!(idx.cast(&o, &unit(1.0, 0.0, -0.01), 50.0, 7).is_none(), "ground at 100 m");
    }

    #[test]
    fn the_sampled_ground_follows_the_heightfield_within_three_millimetres() {
        let w = World::build(&Scenario::default()).unwrap();
        let idx = RayIndex::new(&w, 0.5);
        let mut worst: f64 = 0.0;
        for k in 0..20_000u64 {
            let h = mix64(k);
            let x = -8.0 + (h & 0xFFFF) as f64 / 65536.0 * 110.0;
            let y = -17.0 + ((h >> 16) & 0xFFFF) as f64 / 65536.0 * 20.0;
            worst = worst.max((idx.ground_height_m(x, y).unwrap() - w.ground.height_at(x, y)).abs());
        }
        assert!(worst < 0.003, "{worst}");
        assert!(idx.ground_height_m(1e4, 0.0).is_none());
    }

    #[test]
    fn ground_hits_lie_on_the_uneven_ground() {
        let w = World::build(&Scenario::default()).unwrap();
        let idx = RayIndex::new(&w, 0.5);
        let o = Vector3::new(-4.0, -1.75, 1.0);
        let mut hits = 0;
        for k in 0..2000 {
            let az = f64::from(k) * 0.18f64.to_radians();
            let el = -(1.0 + f64::from(k % 15)).to_radians();
            let d = Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
            if let Some(h) = idx.cast(&o, &d, 100.0, k as u64)
                && h.surface == Surface::Ground
            {
                hits += 1;
                assert!((h.point.z - w.ground.height_at(h.point.x, h.point.y)).abs() < 0.003, "{h:?}");
                assert!(h.normal.z > 0.8 && h.normal.dot(&d) < 0.0);
            }
        }
        assert!(hits > 500, "{hits}");
    }

    #[test]
    fn a_trunk_is_hit_on_its_surface_and_hides_what_is_behind() {
        let w = World::build(&Scenario::default()).unwrap();
        let idx = RayIndex::new(&w, 0.5);
        let tree = &w.trees[10];
        let mid = tree.base + (tree.trunk_top - tree.base) * 0.5;
        // from the lane, straight at the trunk's middle
        let o = Vector3::new(mid.x + 0.3, w.lanes_y_m[tree.row.min(w.lanes_y_m.len() - 1)], mid.z);
        let d = (mid - o).normalize();
        let hit = idx.cast(&o, &d, 100.0, 1).unwrap();
        assert_eq!(hit.surface, Surface::Trunk);
        let axis = (tree.trunk_top - tree.base).normalize();
        let w_ = hit.point - tree.base;
        let radial = (w_ - axis * w_.dot(&axis)).norm();
        assert!((radial - tree.trunk_radius_m).abs() < 1e-9, "{radial}");
        assert!(((mid - o).norm() - hit.range_m - tree.trunk_radius_m).abs() < 0.01);
        assert!(hit.normal.dot(&d) < -0.9);
    }

    #[test]
    fn foliage_returns_with_its_density_and_is_opaque_at_one() {
        let w = World::build(&Scenario::default()).unwrap();
        let tree = &w.trees[20];
        // the highest cluster: above the trunk, near the canopy's edge
        let c = *tree.clusters.iter().max_by(|a, b| a.centre.z.total_cmp(&b.centre.z)).unwrap();
        // rays through the cluster's centre from 5 m away, along y, at its height
        let o = c.centre + Vector3::new(0.0, 5.0, 0.0);
        let d = Vector3::new(0.0, -1.0, 0.0);
        let opaque = RayIndex::new(&w, 1.0);
        let h = opaque.cast(&o, &d, 100.0, 3).unwrap();
        assert_eq!(h.surface, Surface::Foliage);
        let clear = RayIndex::new(&w, 0.0);
        assert!(clear.cast(&o, &d, 100.0, 3).is_none_or(|h| h.surface != Surface::Foliage));
        let half = RayIndex::new(&w, 0.5);
        let first: Vec<f64> = (0..4000).filter_map(|k| half.cast(&o, &d, 100.0, k)).map(|h| h.range_m).collect();
        let at_first_cluster = first.iter().filter(|&&t| (t - h.range_m).abs() < 1e-9).count();
        // the first cluster on the way returns half of the rays (the key decides, ±4σ)
        let p = at_first_cluster as f64 / 4000.0;
        assert!((p - 0.5).abs() < 0.032, "{p}");
        // the same key gives the same answer
        assert_eq!(half.cast(&o, &d, 100.0, 99), half.cast(&o, &d, 100.0, 99));
    }

    #[test]
    fn a_net_returns_a_sparse_share_of_the_rays_crossing_it() {
        let mut s = bare();
        s.nets.push(NetSpec {
            outline_m: vec![[0.0, -10.0], [50.0, -10.0], [50.0, 5.0], [0.0, 5.0]],
            height_m: 3.5,
            hit_probability: 0.1,
        });
        let w = World::build(&s).unwrap();
        let idx = RayIndex::new(&w, 0.5);
        let o = Vector3::new(20.0, -2.0, 1.0);
        let d = unit(1.0, 0.0, 1.0);
        let hits: Vec<RayHit> = (0..10_000).filter_map(|k| idx.cast(&o, &d, 100.0, k)).collect();
        let p = hits.len() as f64 / 10_000.0;
        assert!((p - 0.1).abs() < 0.012, "{p}");
        assert!(hits.iter().all(|h| h.surface == Surface::Net && (h.point.z - 3.5).abs() < 1e-9));
        assert!(hits.iter().all(|h| (h.normal - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-12));
        // outside the outline nothing is there
        let o = Vector3::new(70.0, -2.0, 1.0);
        assert!((0..1000).all(|k| idx.cast(&o, &d, 100.0, k).is_none()));
    }

    #[test]
    fn the_index_gives_what_a_brute_force_cast_gives() {
        // every primitive tested for every ray, no grid: the index must find the same hit
        let mut s = Scenario::default();
        s.orchard.row_length_m = 12.0;
        s.orchard.rows = 3;
        let w = World::build(&s).unwrap();
        let idx = RayIndex::new(&w, 1.0);
        let o = Vector3::new(5.0, w.lanes_y_m[0] + 0.2, 0.9);
        for k in 0..3000u64 {
            let h = mix64(k);
            let az = (h & 0xFFFF) as f64 / 65536.0 * std::f64::consts::TAU;
            let el = (((h >> 16) & 0xFFFF) as f64 / 65536.0 * 32.0 - 16.0).to_radians();
            let d = Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
            let mut best = f64::INFINITY;
            for sphere in w.trees.iter().flat_map(|t| &t.clusters).chain(&w.weeds) {
                let oc = sphere.centre - o;
                let b = oc.dot(&d);
                let disc = b * b - oc.norm_squared() + sphere.radius_m * sphere.radius_m;
                if disc >= 0.0 {
                    let t = if b - disc.sqrt() > 0.0 { b - disc.sqrt() } else { b + disc.sqrt() };
                    if t > 0.0 {
                        best = best.min(t);
                    }
                }
            }
            for t in &idx.trunks {
                if let Some(tt) = trunk_crossing(t, &o, &d) {
                    best = best.min(tt);
                }
            }
            let found = idx.cast(&o, &d, 100.0, k);
            match found {
                Some(hit) if hit.surface != Surface::Ground => {
                    assert!((hit.range_m - best).abs() < 1e-9, "ray {k}: {} vs {best}", hit.range_m)
                }
                Some(hit) => assert!(hit.range_m <= best + 1e-9, "ray {k}: ground at {} behind {best}", hit.range_m),
                None => assert!(best > 100.0, "ray {k}: missed a hit at {best}"),
            }
        }
    }
}
