//! GICP registration (Segal et al.; the paper's eq. 13–19): find `T_target_source` minimising
//!
//! ```text
//!   Σ_i  ρ( r_iᵀ (C_t,j + R C_s,i Rᵀ)⁻¹ r_i ),   r_i = b_j − T a_i,
//! ```
//!
//! over the source points `a_i` with covariance `C_s,i` and their nearest target point `b_j` (within
//! `max_correspondence_m`) with covariance `C_t,j`; `ρ` is the identity or a robust kernel.
//!
//! Each iteration is one pass over the source: transform, find the correspondence (warm-started
//! from the previous iteration's, which shrinks the search to a few leaves once the transform
//! settles), and add the point's Gauss–Newton terms to the 6×6 system in the same pass. The
//! perturbation is on the left, in the target frame: `T ← exp(δ)·T`, `δ = (ω, v)`, so the Jacobian
//! of a residual is `[ [q]×, −I ]` with `q = T a` and needs no rotation of its own. The iteration
//! stops when a step turns the estimate by less than `rotation_eps_rad` and moves its translation
//! by less than `translation_eps_m` (small_gicp's defaults: 0.1°, 1 mm), or after `max_iterations`.
//!
//! The sums are formed per block of [`BLOCK`] source points (in the tree's order) and the blocks'
//! sums added in block order. On a pool ([`align_with`]) each thread takes a contiguous run of
//! blocks — one region of space — for the whole registration, and an iteration is one
//! [`Parallel::map`] over the threads; the pool's threads were started by its owner, not here. The
//! answer is the same bits for any policy and thread count.

use nalgebra::{Isometry3, Matrix3, Matrix6, Rotation3, Translation3, UnitQuaternion, Vector3, Vector6};
use std::ops::Range;
use std::sync::{Arc, Mutex};

use super::RegistrationError;
use super::cloud::PreprocessedCloud;
use super::covariance::Cov3;
use super::parallel::{Parallel, part};

/// A robust kernel ρ on the squared Mahalanobis distance e = rᵀ W r, applied as the IRLS weight.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RobustKernel {
    /// Plain least squares.
    None,
    /// Huber: weight 1 up to a Mahalanobis distance √e of `width`, `width/√e` beyond.
    Huber { width: f64 },
    /// Cauchy: weight `1 / (1 + e / width²)`.
    Cauchy { width: f64 },
}

impl RobustKernel {
    #[inline(always)]
    fn weight(self, e: f64) -> f64 {
        match self {
            RobustKernel::None => 1.0,
            RobustKernel::Huber { width } => {
                let s = e.sqrt();
                if s <= width { 1.0 } else { width / s }
            }
            RobustKernel::Cauchy { width } => 1.0 / (1.0 + e / (width * width)),
        }
    }
}

/// Parameters of [`align`] and [`align_with`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GicpParams {
    /// A source point without a target point this close (m) has no correspondence.
    pub max_correspondence_m: f64,
    pub max_iterations: usize,
    /// Converged when a step rotates by less than this (rad) ...
    pub rotation_eps_rad: f64,
    /// ... and moves the translation by less than this (m).
    pub translation_eps_m: f64,
    pub kernel: RobustKernel,
    /// Threads (1..=16) of the pool the owner of the work creates (the odometer, the `align`
    /// command). The answer does not depend on it; [`align`] runs on the calling thread,
    /// [`align_with`] on a given [`Parallel`] policy.
    pub threads: usize,
}

impl Default for GicpParams {
    fn default() -> Self {
        GicpParams {
            max_correspondence_m: 1.0,
            max_iterations: 20,
            rotation_eps_rad: 0.1f64.to_radians(),
            translation_eps_m: 1e-3,
            kernel: RobustKernel::None,
            threads: 1,
        }
    }
}

/// What [`align`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct Registration {
    /// Maps source points into the target frame.
    pub t_target_source: Isometry3<f64>,
    /// Gauss–Newton Hessian `Σ Jᵀ W J` of the last linearisation, for the left perturbation
    /// `exp(δ)·T` with `δ = (ω, v)` (rotation first) in the target frame: an information matrix.
    pub hessian: Matrix6<f64>,
    /// Gauss–Newton steps taken.
    pub iterations: usize,
    /// The last step was below both tolerances (otherwise `max_iterations` ended the iteration).
    pub converged: bool,
    /// Source points with a correspondence at the last linearisation.
    pub inliers: usize,
    /// Mean squared Mahalanobis distance `rᵀ W r` of those inliers (unweighted by the kernel).
    pub fitness: f64,
}

/// Gauss–Newton sums of a block of source points.
#[derive(Debug, Clone, Copy)]
struct Partial {
    hww: Matrix3<f64>,
    hwv: Matrix3<f64>,
    hvv: Matrix3<f64>,
    gw: Vector3<f64>,
    gv: Vector3<f64>,
    error: f64,
    inliers: usize,
}

impl Partial {
    fn zero() -> Partial {
        Partial {
            hww: Matrix3::zeros(),
            hwv: Matrix3::zeros(),
            hvv: Matrix3::zeros(),
            gw: Vector3::zeros(),
            gv: Vector3::zeros(),
            error: 0.0,
            inliers: 0,
        }
    }

    fn add(&mut self, o: &Partial) {
        self.hww += o.hww;
        self.hwv += o.hwv;
        self.hvv += o.hvv;
        self.gw += o.gw;
        self.gv += o.gv;
        self.error += o.error;
        self.inliers += o.inliers;
    }

    fn hessian(&self) -> Matrix6<f64> {
        let mut h = Matrix6::zeros();
        h.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.hww);
        h.fixed_view_mut::<3, 3>(0, 3).copy_from(&self.hwv);
        h.fixed_view_mut::<3, 3>(3, 0).copy_from(&self.hwv.transpose());
        h.fixed_view_mut::<3, 3>(3, 3).copy_from(&self.hvv);
        h
    }

    fn gradient(&self) -> Vector6<f64> {
        Vector6::new(self.gw[0], self.gw[1], self.gw[2], self.gv[0], self.gv[1], self.gv[2])
    }
}

const NO_MATCH: u32 = u32::MAX;

/// Source points per block: the Gauss–Newton sums are formed per block and the blocks' sums added in
/// block order, whichever thread computed them, so the answer does not depend on the threads.
pub const BLOCK: usize = 64;

/// Registers `source` onto `target` from the initial guess `init` (`T_target_source`), on the
/// calling thread. The same answer as [`align_with`] on any policy.
pub fn align(
    target: &PreprocessedCloud,
    source: &PreprocessedCloud,
    init: &Isometry3<f64>,
    params: &GicpParams,
) -> Result<Registration, RegistrationError> {
    align_with(target, source, init, params, Parallel::Serial)
}

/// [`align`] with each linearisation split over the threads of `par`: each thread takes a
/// contiguous run of blocks (in the tree's order, so one region of space) for the whole
/// registration and keeps its correspondences between iterations.
pub fn align_with(
    target: &PreprocessedCloud,
    source: &PreprocessedCloud,
    init: &Isometry3<f64>,
    params: &GicpParams,
    par: Parallel<'_>,
) -> Result<Registration, RegistrationError> {
    align_dofs_with(target, source, init, params, Dofs::All, par)
}

/// Which degrees of freedom a registration moves.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dofs {
    /// All six.
    All,
    /// Height and tilt: the translation along the target frame's z and the rotations about its x
    /// and y axes; x, y and the rotation about z stay as the initial guess has them (to the
    /// rotations' lever about the target frame's origin). The registration of a ground alone,
    /// which fixes nothing else.
    Vertical,
}

/// [`align_with`] moving only `dofs`.
pub fn align_dofs_with(
    target: &PreprocessedCloud,
    source: &PreprocessedCloud,
    init: &Isometry3<f64>,
    params: &GicpParams,
    dofs: Dofs,
    par: Parallel<'_>,
) -> Result<Registration, RegistrationError> {
    check_params(params)?;
    if target.is_empty() || source.is_empty() {
        return Err(RegistrationError::EmptyCloud);
    }
    let blocks = source.len().div_ceil(BLOCK);
    let threads = par.threads().min(blocks).max(1);
    // thread t: blocks part(blocks, threads, t), their points, and their correspondences
    let ranges: Vec<Range<usize>> = (0..threads)
        .map(|t| {
            let b = part(blocks, threads, t);
            b.start * BLOCK..(b.end * BLOCK).min(source.len())
        })
        .collect();
    let correspondences = ranges.iter().map(|r| Mutex::new(vec![NO_MATCH; r.len()])).collect();
    let max_d2 = (params.max_correspondence_m * params.max_correspondence_m) as f32;
    let ctx = Arc::new(Context {
        target: target.clone(),
        source: source.clone(),
        max_d2,
        kernel: params.kernel,
        ranges,
        correspondences,
    });
    let mut sums = Vec::with_capacity(blocks);
    iterate(init, params, dofs, |t| {
        let c = ctx.clone();
        let t = *t;
        let parts = par.map(threads, move |i| c.linearize(i, &t));
        let mut total = Partial::zero();
        sums.clear();
        sums.extend(parts.into_iter().flatten());
        for p in &sums {
            total.add(p);
        }
        total
    })
}

fn check_params(p: &GicpParams) -> Result<(), RegistrationError> {
    let positive = |name, v: f64, expected| {
        if v.is_finite() && v > 0.0 {
            Ok(())
        } else {
            Err(RegistrationError::InvalidParameter { name, found: v, expected })
        }
    };
    positive("max_correspondence_m", p.max_correspondence_m, "a distance > 0 m")?;
    positive("rotation_eps_rad", p.rotation_eps_rad, "an angle > 0 rad")?;
    positive("translation_eps_m", p.translation_eps_m, "a distance > 0 m")?;
    if let RobustKernel::Huber { width } | RobustKernel::Cauchy { width } = p.kernel {
        positive("robust_kernel_width", width, "a width > 0")?;
    }
    if p.max_iterations == 0 {
        return Err(RegistrationError::InvalidParameter { name: "max_iterations", found: 0.0, expected: "at least 1" });
    }
    Ok(())
}

/// The Gauss–Newton loop around a linearisation `lin(T) → sums`.
fn iterate(
    init: &Isometry3<f64>,
    params: &GicpParams,
    dofs: Dofs,
    mut lin: impl FnMut(&Isometry3<f64>) -> Partial,
) -> Result<Registration, RegistrationError> {
    let mut t = *init;
    let mut last = Partial::zero();
    let mut converged = false;
    let mut iterations = 0;
    while iterations < params.max_iterations {
        last = lin(&t);
        if last.inliers == 0 {
            return Err(RegistrationError::NoCorrespondences { iteration: iterations });
        }
        let h = last.hessian();
        let g = last.gradient();
        let delta = match dofs {
            Dofs::All => h.cholesky().map(|c| -c.solve(&g)),
            Dofs::Vertical => {
                // the rows and columns of ωx, ωy and vz
                const FREE: [usize; 3] = [0, 1, 5];
                let hs = Matrix3::from_fn(|r, c| h[(FREE[r], FREE[c])]);
                let gs = Vector3::from_fn(|r, _| g[FREE[r]]);
                hs.cholesky().map(|c| {
                    let d = -c.solve(&gs);
                    Vector6::new(d[0], d[1], 0.0, 0.0, 0.0, d[2])
                })
            }
        }
        .ok_or(RegistrationError::Degenerate { iteration: iterations })?;
        if !delta.iter().all(|v| v.is_finite()) {
            return Err(RegistrationError::Degenerate { iteration: iterations });
        }
        let omega = Vector3::new(delta[0], delta[1], delta[2]);
        let v = Vector3::new(delta[3], delta[4], delta[5]);
        let step = UnitQuaternion::from_rotation_matrix(&Rotation3::new(omega));
        let new_t = Isometry3::from_parts(Translation3::from(step * t.translation.vector + v), step * t.rotation);
        let moved = (new_t.translation.vector - t.translation.vector).norm();
        t = new_t;
        iterations += 1;
        if omega.norm() < params.rotation_eps_rad && moved < params.translation_eps_m {
            converged = true;
            break;
        }
    }
    let fitness = if last.inliers > 0 { last.error / last.inliers as f64 } else { 0.0 };
    Ok(Registration {
        t_target_source: t,
        hessian: last.hessian(),
        iterations,
        converged,
        inliers: last.inliers,
        fitness,
    })
}

/// What the threads of a registration share: the clouds, and each thread's run of source points
/// with its correspondences (the previous iteration's, which warm-start the search).
struct Context {
    target: PreprocessedCloud,
    source: PreprocessedCloud,
    max_d2: f32,
    kernel: RobustKernel,
    ranges: Vec<Range<usize>>,
    correspondences: Vec<Mutex<Vec<u32>>>,
}

#[inline(always)]
fn sym(c: &Cov3) -> Matrix3<f64> {
    Matrix3::new(c[0], c[1], c[2], c[1], c[3], c[4], c[2], c[4], c[5])
}

#[inline(always)]
fn skew(q: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -q[2], q[1], q[2], 0.0, -q[0], -q[1], q[0], 0.0)
}

/// Inverse of a symmetric positive-definite 3×3 matrix by its adjugate.
#[inline(always)]
fn inverse_sym(m: &Matrix3<f64>) -> Option<Matrix3<f64>> {
    let (a, b, c, d, e, f) = (m[(0, 0)], m[(0, 1)], m[(0, 2)], m[(1, 1)], m[(1, 2)], m[(2, 2)]);
    let c00 = d * f - e * e;
    let c01 = c * e - b * f;
    let c02 = b * e - c * d;
    let det = a * c00 + b * c01 + c * c02;
    if det.is_nan() || det <= 0.0 {
        return None;
    }
    let inv = 1.0 / det;
    let c11 = a * f - c * c;
    let c12 = b * c - a * e;
    let c22 = a * d - b * b;
    Some(Matrix3::new(c00, c01, c02, c01, c11, c12, c02, c12, c22) * inv)
}

impl Context {
    /// The Gauss–Newton sums of each block of thread `i`'s run of source points under `t`, finding
    /// their correspondences. Not inlined into the pool's job: the hot loop keeps one layout
    /// whichever caller it has (inlined, it ran 9 % slower in the criterion build).
    #[inline(never)]
    fn linearize(&self, i: usize, t: &Isometry3<f64>) -> Vec<Partial> {
        let (Some(range), Some(corr)) = (self.ranges.get(i), self.correspondences.get(i)) else { return Vec::new() };
        // only thread i takes this lock; a poisoned one (a panic in a test) holds valid indices
        let mut corr = corr.lock().unwrap_or_else(|e| e.into_inner());
        let spts = self.source.points().get(range.clone()).unwrap_or(&[]);
        let scov = self.source.covariances().get(range.clone()).unwrap_or(&[]);
        corr.chunks_mut(BLOCK)
            .zip(spts.chunks(BLOCK).zip(scov.chunks(BLOCK)))
            .map(|(c, (p, cov))| self.linearize_block(c, p, cov, t))
            .collect()
    }

    /// The sums of the source points `spts` (covariances `scov`) under `t`; `corr` holds their
    /// previous correspondences and receives the new ones.
    fn linearize_block(&self, corr: &mut [u32], spts: &[[f64; 3]], scov: &[Cov3], t: &Isometry3<f64>) -> Partial {
        let r = t.rotation.to_rotation_matrix().into_inner();
        let tr = t.translation.vector;
        let tree = self.target.tree();
        let tpts = self.target.points();
        let tcov = self.target.covariances();
        let mut acc = Partial::zero();
        for ((c, a), cs) in corr.iter_mut().zip(spts).zip(scov) {
            let q = r * Vector3::new(a[0], a[1], a[2]) + tr;
            let q32 = [q[0] as f32, q[1] as f32, q[2] as f32];
            let candidate = tree.points_f32().get(*c as usize).map(|p| (*c, super::kdtree::dist2(p, &q32)));
            let Some((j, _)) = tree.nearest_within_from(&q32, self.max_d2, candidate) else {
                *c = NO_MATCH;
                continue;
            };
            *c = j;
            let (Some(b), Some(ct)) = (tpts.get(j as usize), tcov.get(j as usize)) else { continue };
            let res = Vector3::new(b[0] - q[0], b[1] - q[1], b[2] - q[2]);
            let rcr = sym(ct) + r * sym(cs) * r.transpose();
            let Some(w) = inverse_sym(&rcr) else { continue };
            let u = w * res;
            let e = res.dot(&u);
            let k = self.kernel.weight(e);
            let qx = skew(&q);
            let p = qx * w; // [q]× W
            acc.hvv += k * w;
            acc.hwv += k * p;
            acc.hww -= k * (p * qx); // [q]×ᵀ W [q]× = −[q]× W [q]×
            acc.gw += k * u.cross(&q); // [q]×ᵀ u
            acc.gv -= k * u;
            acc.error += e;
            acc.inliers += 1;
        }
        acc
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_symmetric_inverse_is_the_inverse() {
        let m = Matrix3::new(2.0, 0.3, -0.1, 0.3, 1.5, 0.2, -0.1, 0.2, 0.5);
        let inv = inverse_sym(&m).unwrap();
        assert!((inv * m - Matrix3::identity()).abs().max() < 1e-12);
        assert_eq!(inverse_sym(&Matrix3::zeros()), None);
    }

    #[test]
    fn kernels_weigh_large_residuals_down() {
        assert_eq!(RobustKernel::None.weight(100.0), 1.0);
        assert_eq!(RobustKernel::Huber { width: 1.0 }.weight(0.25), 1.0);
        assert!((RobustKernel::Huber { width: 1.0 }.weight(4.0) - 0.5).abs() < 1e-15);
        assert!((RobustKernel::Cauchy { width: 1.0 }.weight(1.0) - 0.5).abs() < 1e-15);
    }

    #[test]
    fn bad_parameters_are_typed_errors() {
        let p = GicpParams { max_correspondence_m: -1.0, ..GicpParams::default() };
        assert!(matches!(
            check_params(&p),
            Err(RegistrationError::InvalidParameter { name: "max_correspondence_m", .. })
        ));
        let p = GicpParams { max_iterations: 0, ..GicpParams::default() };
        assert!(matches!(check_params(&p), Err(RegistrationError::InvalidParameter { name: "max_iterations", .. })));
        let p = GicpParams { kernel: RobustKernel::Cauchy { width: f64::NAN }, ..GicpParams::default() };
        assert!(check_params(&p).is_err());
    }

    #[test]
    fn the_hdl32_pair_gives_the_same_bits_on_a_pool_and_serially() {
        use crate::odometry::files::read_cloud;
        use crate::odometry::{PreprocessParams, ThreadPool};
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/hdl32-small-gicp");
        let target = Arc::new(read_cloud(&dir.join("target.ply")).unwrap());
        let source = Arc::new(read_cloud(&dir.join("source.ply")).unwrap());
        let pre = PreprocessParams::default();
        let params = GicpParams::default();
        let tp = PreprocessedCloud::from_raw(&target, &pre).unwrap();
        let sp = PreprocessedCloud::from_raw(&source, &pre).unwrap();
        let serial = align(&tp, &sp, &Isometry3::identity(), &params).unwrap();
        for threads in [2, 3] {
            let pool = ThreadPool::new(threads).unwrap();
            let par = Parallel::Pool(&pool);
            let tq = PreprocessedCloud::from_raw_with(&target, &pre, par).unwrap();
            let sq = PreprocessedCloud::from_raw_with(&source, &pre, par).unwrap();
            assert_eq!(tq.points(), tp.points());
            assert_eq!(tq.covariances(), tp.covariances());
            assert_eq!(sq.covariances(), sp.covariances());
            // the pool twice: the second registration reuses the threads of the first
            for _ in 0..2 {
                let r = align_with(&tq, &sq, &Isometry3::identity(), &params, par).unwrap();
                assert_eq!(r, serial, "{threads} threads");
            }
        }
        // fewer blocks than threads: one block per thread, the rest idle
        let few = PreprocessedCloud::from_points(sp.points().iter().step_by(40).copied().collect(), 20, 1).unwrap();
        assert!(few.len().div_ceil(BLOCK) < 16);
        let pool = ThreadPool::new(16).unwrap();
        let init = Isometry3::translation(0.3, 0.1, 0.0);
        assert_eq!(align_with(&tp, &few, &init, &params, Parallel::Pool(&pool)), align(&tp, &few, &init, &params));
    }

    /// A ground of gentle bumps, 20 m across, sampled every 0.1 m.
    fn bumpy_ground(at: &Isometry3<f64>) -> Vec<[f64; 3]> {
        let mut out = Vec::new();
        for i in -100..100 {
            for j in -100..100 {
                let (x, y) = (f64::from(i) * 0.1, f64::from(j) * 0.1);
                let z = 0.1 * (0.7 * x).sin() * (0.5 * y).cos() + 0.05 * (1.3 * y + 0.4).sin();
                let p = at * nalgebra::Point3::new(x, y, z);
                out.push([p.x, p.y, p.z]);
            }
        }
        out
    }

    #[test]
    fn a_vertical_registration_moves_height_and_tilt_alone() {
        use crate::odometry::PreprocessParams;
        let pre = PreprocessParams { voxel_m: 0.0, ..PreprocessParams::default() };
        let target = PreprocessedCloud::from_raw(&bumpy_ground(&Isometry3::identity()), &pre).unwrap();
        // the source: the same ground seen tilted by 1° and 2° and 5 cm lower (the source frame is
        // the target's moved by `truth`)
        let truth = Isometry3::from_parts(
            Translation3::new(0.0, 0.0, 0.05),
            UnitQuaternion::from_euler_angles(1f64.to_radians(), -2f64.to_radians(), 0.0),
        );
        let source = PreprocessedCloud::from_raw(&bumpy_ground(&truth.inverse()), &pre).unwrap();
        // x, y and yaw of the guess 3 cm, 2 cm and 0.5° off: a vertical registration keeps them
        let init = Isometry3::from_parts(
            Translation3::new(0.03, -0.02, 0.0),
            UnitQuaternion::from_euler_angles(0.0, 0.0, 0.5f64.to_radians()),
        );
        let params = GicpParams::default();
        let r = align_dofs_with(&target, &source, &init, &params, Dofs::Vertical, Parallel::Serial).unwrap();
        let t = r.t_target_source;
        let (roll, pitch, yaw) = t.rotation.euler_angles();
        assert!((t.translation.x - 0.03).abs() < 1e-3 && (t.translation.y + 0.02).abs() < 1e-3, "{t}");
        // (a tilt about the target's axes changes the Euler yaw to second order: 1° × 2° ≈ 0.02°)
        assert!((yaw - 0.5f64.to_radians()).abs() < 0.05f64.to_radians(), "yaw {}", yaw.to_degrees());
        // height and tilt found to what the x, y and yaw left wrong allow on this ground
        assert!((t.translation.z - 0.05).abs() < 5e-3, "z {}", t.translation.z);
        assert!((roll - 1f64.to_radians()).abs() < 0.1f64.to_radians(), "roll {}", roll.to_degrees());
        assert!((pitch + 2f64.to_radians()).abs() < 0.1f64.to_radians(), "pitch {}", pitch.to_degrees());
        // all six from the same guess: x, y and yaw move too
        let all = align_dofs_with(&target, &source, &init, &params, Dofs::All, Parallel::Serial).unwrap();
        assert!((all.t_target_source.translation.x - 0.03).abs() > 1e-3, "{}", all.t_target_source);
    }
}
