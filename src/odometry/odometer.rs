//! The LiDAR odometer: scans in, the sensor's pose in the odometer frame out.
//!
//! Per scan:
//! 1. **Prediction** from a constant-velocity model: the mean motion over the last
//!    [`MOTION_WINDOW`] scan intervals, scaled to this one's length — over one interval alone the
//!    registration's scan-to-scan noise (centimetres and tenths of a degree among an orchard's
//!    leaves, against a step of a few centimetres) would go into the prediction and into the next
//!    scan's deskew whole.
//! 2. **Deskew** ([`super::deskew`]): each point moved into the sensor frame at the scan's end with
//!    the predicted motion over the scan.
//! 3. **Selection**: points within `[min_range_m, max_range_m]`; the ground found by
//!    [`super::ground`] is handled as [`GroundHandling`] says — on flat lanes the ground rings move
//!    with the sensor and pull toward "no motion". By default ([`GroundHandling::Split`]) the scan
//!    is registered twice: without the ground for x, y and yaw, then its ground alone against the
//!    map's ground, from the first answer, moving z, roll and pitch only — the two-step split of
//!    LeGO-LOAM (Shan & Englot, 2018), at the cost of one registration of three degrees of freedom.
//! 4. **Registration** ([`super::gicp::align`]) of the scan against a local map: the points of the
//!    last `local_map_keyframes` keyframes in the odometer frame, voxel-downsampled together, from
//!    the predicted pose.
//! 5. **Degeneracy**: the translation block of the registration's Hessian is decomposed; when its
//!    smallest eigenvalue is below `degeneracy_ratio` times its largest, the scan is flagged (a row
//!    is a corridor: along it, the trees repeat) and, when `degeneracy_hold` is set, the update along
//!    the weak direction is replaced by the prediction.
//! 6. **Keyframes**: a scan becomes one when the sensor has moved `keyframe_distance_m`, turned
//!    `keyframe_angle_deg` or spent `keyframe_interval_s` since the last while moving at least a tenth
//!    of either (standing still, the map stays: the pose does not drift); the local map is rebuilt
//!    then. Only the new keyframe's covariances are estimated (from their neighbours in the new
//!    map); each map voxel gets the mean of its points' covariances, regularised again, so a
//!    keyframe costs one voxel merge and one tree more than a scan, not the whole map's covariances.
//! 7. **Rows** (when [`OdometerParams::rows`] is set): the tree rows either side, from the deskewed
//!    scan and its ground ([`super::rows`]), into [`OdomPose::rows`].
//!
//! [`Odometer::reset`] clears the keyframes and restarts from a given pose: the paper's re-anchoring
//! to GNSS at every row end. The pose's covariance is the inverse Hessian scaled by the fitness (the
//! covariances GICP weighs with are shape, not metric noise), a quality figure the share of points
//! with a correspondence.

use nalgebra::{Isometry3, Matrix3, Matrix6, Point3, SymmetricEigen, Translation3, UnitQuaternion, Vector3};
use std::collections::{HashMap, VecDeque};
use std::sync::Arc;

use super::covariance::{Cov3, covariances_at, regularize_plane};
use super::deskew::deskew_to_end;
use super::gicp::{Dofs, align_dofs_with};
use super::ground::{GroundParams, GroundPlane, segment_ground};
use super::kdtree::KdTree;
use super::parallel::Parallel;
use super::pool::ThreadPool;
use super::rows::{RowParams, RowScratch, Rows, perceive};
use super::voxel::{voxel_downsample_with, voxel_key};
use super::{GicpParams, PreprocessParams, PreprocessedCloud, RegistrationError, align_with};
use crate::msg::{OdomPose, Scan, ScanPoint};
use crate::time::Stamp;

/// What the odometer does with the ground.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GroundHandling {
    /// Register every point.
    Keep,
    /// Drop the ground.
    Remove,
    /// Keep one ground point per `ground_voxel_m` cell.
    Sparse,
    /// Two registrations: without the ground for x, y and yaw; then the ground alone, from the
    /// first one's answer, moving z, roll and pitch only ([`Dofs::Vertical`]).
    Split,
}

impl GroundHandling {
    pub const NAMES: [&'static str; 4] = ["keep", "remove", "sparse", "split"];

    pub fn name(self) -> &'static str {
        match self {
            GroundHandling::Keep => "keep",
            GroundHandling::Remove => "remove",
            GroundHandling::Sparse => "sparse",
            GroundHandling::Split => "split",
        }
    }
}

impl std::str::FromStr for GroundHandling {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "keep" => Ok(GroundHandling::Keep),
            "remove" => Ok(GroundHandling::Remove),
            "sparse" => Ok(GroundHandling::Sparse),
            "split" => Ok(GroundHandling::Split),
            other => Err(format!(
                "found `{}`, expected one of {}",
                crate::text::excerpt(other),
                GroundHandling::NAMES.join(", ")
            )),
        }
    }
}

/// The odometer's parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OdometerParams {
    pub preprocess: PreprocessParams,
    pub gicp: GicpParams,
    pub min_range_m: f64,
    pub max_range_m: f64,
    pub deskew: bool,
    pub ground: GroundHandling,
    pub ground_params: GroundParams,
    pub ground_voxel_m: f64,
    pub keyframe_distance_m: f64,
    pub keyframe_angle_deg: f64,
    pub keyframe_interval_s: f64,
    pub local_map_keyframes: usize,
    pub degeneracy_ratio: f64,
    pub degeneracy_hold: bool,
    /// The tree rows looked for in each scan ([`super::rows`]); `None`: not looked for.
    pub rows: Option<RowParams>,
}

/// The defaults are `[odometry]`'s: one list of default values, in `OdometryConfig`.
impl Default for OdometerParams {
    fn default() -> Self {
        super::OdometryConfig::default().odometer_params()
    }
}

#[derive(Debug, Clone, thiserror::Error)]
pub enum OdometryError {
    #[error("the scan has {found} usable points, at least {needed} are needed")]
    TooFewPoints { found: usize, needed: usize },
    #[error(transparent)]
    Registration(#[from] RegistrationError),
    #[error("a partial sweep ({points} points) cannot begin the map; waiting for a whole one")]
    PartialFirstScan { points: usize },
}

#[derive(Debug, Clone)]
struct Keyframe {
    pose: Isometry3<f64>,
    stamp: Stamp,
    /// The scan's registered points in the odometer frame, with their covariances.
    points: Surfels,
    /// With [`GroundHandling::Split`]: the ground's points.
    ground_points: Surfels,
}

/// A keyframe's points in the odometer frame and their covariances, estimated once, when the
/// keyframe joins the map, from their neighbours in the map it joins (empty until then).
#[derive(Debug, Clone, Default)]
struct Surfels {
    points: Vec<[f64; 3]>,
    covariances: Vec<Cov3>,
}

/// The local map of `parts` (oldest first): one point per voxel of `voxel_m`, the centroid of the
/// parts' points in it, in the order of its first point (the voxel grid of every point together),
/// with the mean of its points' covariances. The covariances of the newest part are estimated first,
/// from their `k` nearest neighbours among the map's points; the others keep theirs. A leaf of 0
/// keeps every point.
fn local_map(
    parts: &mut [&mut Surfels],
    k: usize,
    voxel_m: f64,
    par: Parallel<'_>,
) -> Result<Option<PreprocessedCloud>, OdometryError> {
    let mut index: HashMap<[i64; 3], u32> = HashMap::new();
    // per voxel: sum of points and their count
    let mut sums: Vec<([f64; 3], f64)> = Vec::new();
    let mut members: Vec<Vec<u32>> = Vec::with_capacity(parts.len());
    for part in parts.iter() {
        let mut of = Vec::with_capacity(part.points.len());
        for p in &part.points {
            let fresh = sums.len() as u32;
            let v = match voxel_key(p, voxel_m) {
                Some(key) if voxel_m > 0.0 => *index.entry(key).or_insert(fresh),
                Some(_) => fresh,
                None => return Err(RegistrationError::NonFinitePoint { index: of.len() }.into()),
            };
            if v == fresh {
                sums.push(([0.0; 3], 0.0));
            }
            if let Some((s, n)) = sums.get_mut(v as usize) {
                for (a, b) in s.iter_mut().zip(p) {
                    *a += b;
                }
                *n += 1.0;
            }
            of.push(v);
        }
        members.push(of);
    }
    if sums.is_empty() {
        return Ok(None);
    }
    if sums.len() < k {
        return Err(RegistrationError::TooFewPoints { found: sums.len(), needed: k }.into());
    }
    let centroids: Vec<[f64; 3]> = sums.iter().map(|(s, n)| s.map(|c| c / n)).collect();
    let mut tree = KdTree::build_with(&centroids, par);
    // voxel -> position in leaf order
    let mut position = vec![0u32; centroids.len()];
    for (pos, &v) in tree.order().iter().enumerate() {
        if let Some(slot) = position.get_mut(v as usize) {
            *slot = pos as u32;
        }
    }
    let points: Vec<[f64; 3]> = tree.order().iter().filter_map(|&v| centroids.get(v as usize).copied()).collect();
    tree.renumber_in_leaf_order();
    if let Some(newest) = parts.last_mut() {
        newest.covariances = covariances_at(&newest.points, &points, &tree, k);
    }
    let mut cov_sums = vec![([0.0f64; 6], 0.0f64); points.len()];
    for (part, of) in parts.iter().zip(&members) {
        for (c, &v) in part.covariances.iter().zip(of) {
            let Some((s, n)) = position.get(v as usize).and_then(|&p| cov_sums.get_mut(p as usize)) else { continue };
            for (a, b) in s.iter_mut().zip(c) {
                *a += b;
            }
            *n += 1.0;
        }
    }
    // a mean of plane covariances with different normals is no plane: regularised again
    let covariances = cov_sums
        .iter()
        .map(|(s, n)| match *n {
            0.0 => IDENTITY_COV,
            1.0 => *s,
            _ => regularize_plane(s),
        })
        .collect();
    Ok(Some(PreprocessedCloud::from_ordered(points, covariances, tree)))
}

/// The covariance of a point without neighbours.
const IDENTITY_COV: Cov3 = [1.0, 0.0, 0.0, 1.0, 0.0, 1.0];

/// Counters over a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct OdometerCounts {
    pub scans: u64,
    pub keyframes: u64,
    pub degenerate: u64,
    pub failed: u64,
    /// Resets, asked for ([`Odometer::reset`]) or made after a gap in the scans.
    pub resets: u64,
    /// Restarts after a gap in the scans longer than [`MAX_SCAN_GAP`].
    pub gap_restarts: u64,
}

/// Scans further apart than this (a silent sensor, a cable pulled and put back) restart the
/// odometer where it was, with a new anchor: the motion model cannot bridge the gap, and
/// registering against a map left metres behind finds a wrong match in a row of look-alike trees.
pub const MAX_SCAN_GAP: std::time::Duration = std::time::Duration::from_secs(1);

/// (m, rad): how far from the prediction an unconverged registration may land and still be used.
const UNCONVERGED_JUMP: (f64, f64) = (0.1, 0.035);

/// Whether `b` lies farther than `limit` (translation or rotation) from `a`.
fn beyond(a: &Isometry3<f64>, b: &Isometry3<f64>, limit: (f64, f64)) -> bool {
    let d = a.inverse() * b;
    d.translation.vector.norm() > limit.0 || d.rotation.angle() > limit.1
}

/// Scan intervals the motion model averages over (0.5 s at 10 Hz).
pub const MOTION_WINDOW: usize = 5;

/// Scans failing registration in a row before the map is dropped and restarted at the prediction.
const LOST_LIMIT: u32 = 3;

/// A keyframe by time needs this share of `keyframe_distance_m` or `keyframe_angle_deg` of motion.
const STANDING_SHARE: f64 = 0.1;

/// The odometer. It owns the thread pool its registrations and preprocessing run on, created with
/// it (`threads` of its parameters' `preprocess` and `gicp`, the larger) and stopped when the last
/// clone is dropped; clones share it.
#[derive(Debug, Clone)]
pub struct Odometer {
    params: OdometerParams,
    pool: Arc<ThreadPool>,
    pose: Isometry3<f64>,
    /// Motion over the motion model's window (its oldest pose ← current) and that window's length
    /// (ns).
    velocity: Option<(Isometry3<f64>, u64)>,
    /// The last poses and their stamps, oldest first: the motion model's window.
    trail: VecDeque<(Stamp, Isometry3<f64>)>,
    last_stamp: Option<Stamp>,
    keyframes: VecDeque<Keyframe>,
    map: Option<PreprocessedCloud>,
    /// With [`GroundHandling::Split`]: the map of the ground.
    map_ground: Option<PreprocessedCloud>,
    /// A keyframe joined since the maps were built: [`Odometer::settle`] rebuilds them.
    map_stale: bool,
    /// Why the last rebuild failed, for the next [`Odometer::process`] to return.
    map_error: Option<OdometryError>,
    lost: u32,
    counts: OdometerCounts,
    // scratch
    points: Vec<ScanPoint>,
    xyz: Vec<[f32; 3]>,
    is_ground: Vec<bool>,
    ground_plane: Option<GroundPlane>,
    rows: Option<Rows>,
    rows_scratch: RowScratch,
}

impl Odometer {
    /// An odometer whose first scan is at `pose`. If the pool's threads cannot be started it runs
    /// on the calling thread alone (logged): slower, the same poses.
    pub fn new(params: OdometerParams, pose: Isometry3<f64>) -> Odometer {
        let threads = params.preprocess.threads.max(params.gicp.threads);
        let pool = ThreadPool::new(threads).unwrap_or_else(|e| {
            tracing::warn!("odometry: cannot start {threads} threads ({e}); running on one");
            ThreadPool::serial()
        });
        Odometer {
            params,
            pool: Arc::new(pool),
            pose,
            velocity: None,
            trail: VecDeque::new(),
            last_stamp: None,
            keyframes: VecDeque::new(),
            map: None,
            map_ground: None,
            map_stale: false,
            map_error: None,
            lost: 0,
            counts: OdometerCounts::default(),
            points: Vec::new(),
            xyz: Vec::new(),
            is_ground: Vec::new(),
            ground_plane: None,
            rows: None,
            rows_scratch: RowScratch::default(),
        }
    }

    /// Clears the keyframes; the next scan is at `pose`. The motion model's velocity is kept:
    /// a reset comes while the vehicle moves (a row end, mid-turn), and the next scan, the new
    /// map's first keyframe, must be deskewed by that motion or the map is bent by it.
    pub fn reset(&mut self, pose: Isometry3<f64>) {
        self.pose = pose;
        self.trail.clear();
        self.last_stamp = None;
        self.keyframes.clear();
        self.map = None;
        self.map_ground = None;
        self.map_stale = false;
        self.map_error = None;
        self.lost = 0;
        self.counts.resets += 1;
    }

    pub fn pose(&self) -> Isometry3<f64> {
        self.pose
    }

    /// Whether the constant-velocity motion model has a velocity (to predict and deskew with).
    pub fn has_motion_model(&self) -> bool {
        self.velocity.is_some()
    }

    pub fn keyframes(&self) -> usize {
        self.keyframes.len()
    }

    pub fn counts(&self) -> OdometerCounts {
        self.counts
    }

    /// The predicted motion from the last scan's end to `end`.
    fn predicted(&self, end: Stamp) -> Isometry3<f64> {
        match (self.velocity, self.last_stamp) {
            (Some((v, dt_ns)), Some(last)) if dt_ns > 0 && end > last => {
                let s = (end.as_nanos() - last.as_nanos()) as f64 / dt_ns as f64;
                scale(&v, s.min(5.0))
            }
            _ => Isometry3::identity(),
        }
    }

    /// Builds the local maps again if a keyframe has joined them since they were built. A
    /// keyframe's scan gets its pose before the maps are rebuilt: this runs at the start of the
    /// next [`Odometer::process`], unless the owner calls it in the time between two scans — the
    /// odometer thread does, once the pose has gone out, so that a keyframe's map does not delay
    /// its pose. The same poses either way. A failure is returned by the next `process`.
    pub fn settle(&mut self) {
        if !std::mem::take(&mut self.map_stale) {
            return;
        }
        if let Err(e) = self.build_maps() {
            self.map_error = Some(e);
        }
    }

    /// Processes one scan.
    pub fn process(&mut self, scan: &Scan) -> Result<OdomPose, OdometryError> {
        self.settle();
        if let Some(e) = self.map_error.take() {
            return Err(e);
        }
        if let Some(last) = self.last_stamp
            && scan.end.saturating_since(last) > MAX_SCAN_GAP
        {
            // after a gap the old velocity says nothing of the motion now
            self.reset(self.pose);
            self.velocity = None;
            self.counts.gap_restarts += 1;
        }
        self.counts.scans += 1;
        if self.map.is_none() && !scan.complete {
            // a map begun on a sliver of a sweep (the first packets after a start or a gap) misleads
            // every registration until the next keyframe: the first keyframe is a whole sweep
            return Err(OdometryError::PartialFirstScan { points: scan.points.len() });
        }
        let motion = self.predicted(scan.end);
        let duration_ns = scan.end.as_nanos().saturating_sub(scan.start.as_nanos());
        let (source_points, ground_points) = self.select(scan, duration_ns);
        self.rows =
            self.params.rows.and_then(|p| perceive(&self.xyz, self.ground_plane.as_ref(), &p, &mut self.rows_scratch));
        let needed = self.params.preprocess.neighbors.max(10);
        if source_points.len() < needed {
            return Err(OdometryError::TooFewPoints { found: source_points.len(), needed });
        }
        let k = self.params.preprocess.neighbors;
        let par = Parallel::Pool(&self.pool);
        let source = PreprocessedCloud::from_points_with(source_points, k, par)?;
        // the ground's cloud, for z, roll and pitch
        let source_ground = match ground_points {
            Some(points) if points.len() >= needed => Some(PreprocessedCloud::from_points_with(points, k, par)?),
            _ => None,
        };
        let ground: &[[f64; 3]] = source_ground.as_ref().map_or(&[], |c| c.points());
        let init = self.pose * motion;
        let Some(map) = &self.map else {
            // the first scan (after a reset) is the first keyframe
            self.pose = init;
            self.add_keyframe(scan.end, source.points(), ground);
            self.last_stamp = Some(scan.end);
            return Ok(self.output(scan.end, Matrix6::zeros(), None, 1.0, 0.0, 0, source.len(), true, false, 1.0));
        };
        let reg = match align_with(map, &source, &init, &self.params.gicp, par) {
            // a registration that ran out of iterations far from the motion model's prediction is
            // not believed (seen once at the start of a headland turn: 20 iterations, 0.27 m off)
            Ok(r) if !r.converged && beyond(&init, &r.t_target_source, UNCONVERGED_JUMP) => None,
            Ok(r) if r.inliers >= needed => Some(r),
            Ok(_) | Err(RegistrationError::NoCorrespondences { .. } | RegistrationError::Degenerate { .. }) => None,
            Err(e) => return Err(e.into()),
        };
        let Some(reg) = reg else {
            self.counts.failed += 1;
            self.lost += 1;
            self.advance(init, scan.end);
            if self.lost >= LOST_LIMIT {
                // lost: start a new map where the prediction says the sensor is
                self.keyframes.clear();
                self.add_keyframe(scan.end, source.points(), ground);
            }
            return Ok(self.output(scan.end, Matrix6::zeros(), None, 0.0, 0.0, 0, source.len(), false, true, 0.0));
        };
        self.lost = 0;
        let (conditioning, weak) = translation_conditioning(&reg.hessian);
        let degenerate = conditioning < self.params.degeneracy_ratio;
        let mut pose = reg.t_target_source;
        if let (Some(map_ground), Some(src_ground)) = (&self.map_ground, &source_ground)
            && let Ok(vertical) = align_dofs_with(map_ground, src_ground, &pose, &self.params.gicp, Dofs::Vertical, par)
        {
            pose = combine(&pose, &vertical.t_target_source);
        }
        if degenerate {
            self.counts.degenerate += 1;
            if self.params.degeneracy_hold {
                // along the weak direction, keep the prediction
                let d = weak;
                let delta = pose.translation.vector - init.translation.vector;
                pose.translation = Translation3::from(pose.translation.vector - d * d.dot(&delta));
            }
        }
        self.advance(pose, scan.end);
        let covariance = reg.hessian.try_inverse().map_or(Matrix6::zeros(), |c| c * reg.fitness.max(1e-12));
        let keyframe = self.needs_keyframe(scan.end);
        if keyframe {
            self.add_keyframe(scan.end, source.points(), ground);
        }
        let quality = reg.inliers as f64 / source.len().max(1) as f64;
        Ok(self.output(
            scan.end,
            covariance,
            degenerate.then(|| [weak.x, weak.y, weak.z]),
            quality,
            reg.fitness,
            reg.iterations,
            source.len(),
            keyframe,
            false,
            conditioning,
        ))
    }

    #[allow(clippy::too_many_arguments)]
    fn output(
        &self,
        stamp: Stamp,
        covariance: Matrix6<f64>,
        weak_direction: Option<[f64; 3]>,
        quality: f64,
        fitness: f64,
        iterations: usize,
        points: usize,
        keyframe: bool,
        predicted_only: bool,
        conditioning: f64,
    ) -> OdomPose {
        OdomPose {
            stamp,
            pose: self.pose,
            covariance,
            degenerate: weak_direction.is_some(),
            weak_direction,
            conditioning,
            quality,
            fitness,
            iterations,
            points,
            keyframe,
            predicted_only,
            anchor: self.counts.resets as u32,
            rows: self.rows,
        }
    }

    /// Moves to `pose` at `stamp`, updating the motion model.
    fn advance(&mut self, pose: Isometry3<f64>, stamp: Stamp) {
        if let Some(last) = self.last_stamp
            && stamp > last
        {
            if self.trail.is_empty() {
                self.trail.push_back((last, self.pose));
            }
            self.trail.push_back((stamp, pose));
            while self.trail.len() > MOTION_WINDOW + 1 {
                self.trail.pop_front();
            }
            if let Some(&(t0, p0)) = self.trail.front() {
                self.velocity = Some((p0.inverse() * pose, stamp.as_nanos() - t0.as_nanos()));
            }
        }
        self.pose = pose;
        self.last_stamp = Some(stamp);
    }

    fn needs_keyframe(&self, stamp: Stamp) -> bool {
        let Some(last) = self.keyframes.back() else { return true };
        let rel = last.pose.inverse() * self.pose;
        let (moved_m, turned_deg) = (rel.translation.vector.norm(), rel.rotation.angle().to_degrees());
        // by time only if the sensor has moved at all: a standing vehicle's keyframes would each
        // add a registration's error to the pose, and it would drift without moving
        let moved = moved_m >= STANDING_SHARE * self.params.keyframe_distance_m
            || turned_deg >= STANDING_SHARE * self.params.keyframe_angle_deg;
        moved_m >= self.params.keyframe_distance_m
            || turned_deg >= self.params.keyframe_angle_deg
            || (moved
                && stamp.as_nanos().saturating_sub(last.stamp.as_nanos()) as f64 * 1e-9
                    >= self.params.keyframe_interval_s)
    }

    /// Adds a keyframe at the current pose; the maps are rebuilt by [`Odometer::settle`].
    fn add_keyframe(&mut self, stamp: Stamp, points_sensor: &[[f64; 3]], ground_sensor: &[[f64; 3]]) {
        let pose = self.pose;
        let to_map = |p: &[f64; 3]| {
            let q = pose * Point3::new(p[0], p[1], p[2]);
            [q.x, q.y, q.z]
        };
        let surfels =
            |points: &[[f64; 3]]| Surfels { points: points.iter().map(to_map).collect(), covariances: vec![] };
        let (points, ground_points) = (surfels(points_sensor), surfels(ground_sensor));
        self.keyframes.push_back(Keyframe { pose, stamp, points, ground_points });
        while self.keyframes.len() > self.params.local_map_keyframes.max(1) {
            self.keyframes.pop_front();
        }
        self.counts.keyframes += 1;
        self.map_stale = true;
    }

    /// The local maps of the keyframes.
    fn build_maps(&mut self) -> Result<(), OdometryError> {
        let (k, voxel) = (self.params.preprocess.neighbors, self.params.preprocess.voxel_m);
        let par = Parallel::Pool(&self.pool);
        let mut parts: Vec<&mut Surfels> = self.keyframes.iter_mut().map(|k| &mut k.points).collect();
        self.map = local_map(&mut parts, k, voxel, par)?;
        let mut parts: Vec<&mut Surfels> = self.keyframes.iter_mut().map(|k| &mut k.ground_points).collect();
        self.map_ground = local_map(&mut parts, k, voxel, par)?;
        Ok(())
    }

    /// The scan's points to register, deskewed, range-filtered, ground handled, downsampled.
    /// The second set is the ground's, downsampled alike, for [`GroundHandling::Split`].
    fn select(&mut self, scan: &Scan, duration_ns: u64) -> (Vec<[f64; 3]>, Option<Vec<[f64; 3]>>) {
        let p = &self.params;
        let (r0, r1) = (p.min_range_m * p.min_range_m, p.max_range_m * p.max_range_m);
        self.points.clear();
        self.points.extend(scan.points.iter().filter(|q| {
            let d2 = q.xyz_m.iter().map(|c| f64::from(*c) * f64::from(*c)).sum::<f64>();
            d2 >= r0 && d2 <= r1
        }));
        if p.deskew && duration_ns > 0 {
            // the motion over the scan: the motion model's, scaled to the scan's length (no motion
            // model yet: the identity)
            let over_scan = match self.velocity {
                Some((v, dt)) if dt > 0 => scale(&v, duration_ns as f64 / dt as f64),
                _ => Isometry3::identity(),
            };
            deskew_to_end(&mut self.points, duration_ns, &over_scan);
        }
        self.xyz.clear();
        self.xyz.extend(self.points.iter().map(|q| q.xyz_m));
        let to64 = |q: &[f32; 3]| [f64::from(q[0]), f64::from(q[1]), f64::from(q[2])];
        let (kept, ground): (Vec<[f64; 3]>, Vec<[f64; 3]>) = match p.ground {
            GroundHandling::Keep => {
                self.ground_plane = None;
                (self.xyz.iter().map(to64).collect(), Vec::new())
            }
            _ => {
                self.ground_plane = segment_ground(&self.xyz, &p.ground_params, &mut self.is_ground);
                let mut kept = Vec::with_capacity(self.xyz.len());
                let mut ground = Vec::new();
                for (q, g) in self.xyz.iter().zip(&self.is_ground) {
                    if *g { ground.push(to64(q)) } else { kept.push(to64(q)) }
                }
                (kept, ground)
            }
        };
        let par = Parallel::Pool(&self.pool);
        let voxel = p.preprocess.voxel_m;
        // shared with the pool's jobs for the grid, then taken back (no job holds it after the call)
        let kept = Arc::new(kept);
        let mut out = voxel_downsample_with(&kept, voxel, par).unwrap_or_default();
        let ground = Arc::new(ground);
        let ground = match p.ground {
            GroundHandling::Split => Some(voxel_downsample_with(&ground, voxel, par).unwrap_or_default()),
            GroundHandling::Sparse if !ground.is_empty() => {
                out.extend(voxel_downsample_with(&ground, p.ground_voxel_m, par).unwrap_or_default());
                None
            }
            _ => None,
        };
        (out, ground)
    }
}

/// x, y and yaw of `planar`, z, roll and pitch of `vertical` (odometer frame).
fn combine(planar: &Isometry3<f64>, vertical: &Isometry3<f64>) -> Isometry3<f64> {
    let (_, _, yaw) = planar.rotation.euler_angles();
    let (roll, pitch, _) = vertical.rotation.euler_angles();
    let t = planar.translation.vector;
    Isometry3::from_parts(
        Translation3::new(t.x, t.y, vertical.translation.vector.z),
        UnitQuaternion::from_euler_angles(roll, pitch, yaw),
    )
}

/// The motion `v` scaled by `s` along its twist (rotation vector and translation scaled alike).
fn scale(v: &Isometry3<f64>, s: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::from(v.translation.vector * s),
        UnitQuaternion::from_scaled_axis(v.rotation.scaled_axis() * s),
    )
}

/// Smallest over largest eigenvalue of the translation block of `h` (rotation first, then
/// translation) and the eigenvector of the smallest.
fn translation_conditioning(h: &Matrix6<f64>) -> (f64, Vector3<f64>) {
    let block: Matrix3<f64> = h.fixed_view::<3, 3>(3, 3).into_owned();
    let eig = SymmetricEigen::new(block);
    let (mut lo, mut hi, mut arg) = (f64::INFINITY, 0.0f64, 0usize);
    for (i, &e) in eig.eigenvalues.iter().enumerate() {
        if e < lo {
            lo = e;
            arg = i;
        }
        hi = hi.max(e);
    }
    let v = eig.eigenvectors.column(arg).into_owned();
    if hi <= 0.0 { (0.0, v) } else { (lo.max(0.0) / hi, v) }
}
