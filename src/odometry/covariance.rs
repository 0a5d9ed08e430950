//! Per-point covariances for GICP: the covariance of each point's `k` nearest neighbours (the point
//! itself included, divided by `k` as small_gicp does), then regularised to a plane.
//!
//! The regularisation is GICP's (Segal et al.) as small_gicp 1.0 does it: eigen-decompose, replace
//! the eigenvalues by (1e-3, 1, 1) — smallest first — and recompose. That only needs the eigenvector
//! `n` of the smallest eigenvalue: `C = I − (1 − 1e-3)·n·nᵀ`. It is found in closed form (the
//! trigonometric solution for the eigenvalue, cross products of the rows of `A − λI` for the
//! vector), with nalgebra's iterative solver as the fallback when the two smallest eigenvalues are
//! too close for the closed form to be accurate. On the HDL-32 target (6,147 points, k = 20) the
//! covariances take 7.2–7.6 ms on one thread (criterion `covariance_t1`; 9.4–10.4 ms, run
//! alternately with it, before the k-NN collected its candidates without a branch) and 3.8–4.2 ms on
//! two (`covariance_t2`), most of it in the k-NN queries, on a 2-core machine shared with other jobs.
//!
//! Each point's neighbours are the k nearest with equal distances taken in leaf order, and are
//! summed nearest first: a point's covariance does not depend on which thread computed it nor on
//! where its chunk starts.

use nalgebra::{Matrix3, SymmetricEigen};
use std::ops::Range;
use std::sync::Arc;

use super::kdtree::{KdTree, dist2};
use super::parallel::{Parallel, part};

/// A symmetric 3×3 matrix as its upper triangle: `[xx, xy, xz, yy, yz, zz]`.
pub type Cov3 = [f64; 6];

/// The eigenvalue GICP gives a point's normal direction (the others are 1).
pub const PLANE_EPSILON: f64 = 1e-3;

pub fn cov_to_matrix(c: &Cov3) -> Matrix3<f64> {
    Matrix3::new(c[0], c[1], c[2], c[1], c[3], c[4], c[2], c[4], c[5])
}

/// The covariance of `neighbours` (points), around their mean, divided by their count.
pub fn neighbourhood_covariance(neighbours: impl Iterator<Item = [f64; 3]> + Clone) -> Option<Cov3> {
    // centred on the first point for precision far from the origin
    let origin = neighbours.clone().next()?;
    let mut n = 0.0;
    let mut s = [0.0f64; 3];
    let mut ss = [0.0f64; 6];
    for p in neighbours {
        let d = [p[0] - origin[0], p[1] - origin[1], p[2] - origin[2]];
        n += 1.0;
        for a in 0..3 {
            s[a] += d[a];
        }
        ss[0] += d[0] * d[0];
        ss[1] += d[0] * d[1];
        ss[2] += d[0] * d[2];
        ss[3] += d[1] * d[1];
        ss[4] += d[1] * d[2];
        ss[5] += d[2] * d[2];
    }
    let m = [s[0] / n, s[1] / n, s[2] / n];
    Some([
        ss[0] / n - m[0] * m[0],
        ss[1] / n - m[0] * m[1],
        ss[2] / n - m[0] * m[2],
        ss[3] / n - m[1] * m[1],
        ss[4] / n - m[1] * m[2],
        ss[5] / n - m[2] * m[2],
    ])
}

/// The unit eigenvector of the smallest eigenvalue of the symmetric `c`.
pub fn smallest_eigenvector(c: &Cov3) -> [f64; 3] {
    let [a00, a01, a02, a11, a12, a22] = *c;
    let scale = c.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    if !(scale > 0.0 && scale.is_finite()) {
        return [0.0, 0.0, 1.0];
    }
    let q = (a00 + a11 + a22) / 3.0;
    let p1 = a01 * a01 + a02 * a02 + a12 * a12;
    let p2 = (a00 - q).powi(2) + (a11 - q).powi(2) + (a22 - q).powi(2) + 2.0 * p1;
    let p = (p2 / 6.0).sqrt();
    if p <= 1e-12 * scale {
        return [0.0, 0.0, 1.0]; // isotropic: every direction is an eigenvector
    }
    let b = [(a00 - q) / p, a01 / p, a02 / p, (a11 - q) / p, a12 / p, (a22 - q) / p];
    let det_b =
        b[0] * (b[3] * b[5] - b[4] * b[4]) - b[1] * (b[1] * b[5] - b[4] * b[2]) + b[2] * (b[1] * b[4] - b[3] * b[2]);
    let phi = (det_b / 2.0).clamp(-1.0, 1.0).acos() / 3.0;
    let largest = q + 2.0 * p * phi.cos();
    let mut smallest = q + 2.0 * p * (phi + 2.0 * std::f64::consts::FRAC_PI_3).cos();
    let middle = 3.0 * q - largest - smallest;
    let gap = middle - smallest;
    if gap.is_nan() || gap <= 1e-4 * scale {
        return eigen_fallback(c);
    }
    // acos loses half the digits near a double root: polish the simple root with Newton on det(A − λI)
    for _ in 0..2 {
        let (d0, d1, d2) = (a00 - smallest, a11 - smallest, a22 - smallest);
        let f = d0 * (d1 * d2 - a12 * a12) - a01 * (a01 * d2 - a12 * a02) + a02 * (a01 * a12 - d1 * a02);
        let df = -((d1 * d2 - a12 * a12) + (d0 * d2 - a02 * a02) + (d0 * d1 - a01 * a01));
        if df != 0.0 && (f / df).is_finite() {
            smallest -= f / df;
        }
    }
    let r0 = [a00 - smallest, a01, a02];
    let r1 = [a01, a11 - smallest, a12];
    let r2 = [a02, a12, a22 - smallest];
    let cross =
        |u: &[f64; 3], v: &[f64; 3]| [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]];
    let norm2 = |v: &[f64; 3]| v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
    let mut best = cross(&r0, &r1);
    for cand in [cross(&r0, &r2), cross(&r1, &r2)] {
        if norm2(&cand) > norm2(&best) {
            best = cand;
        }
    }
    let nb = norm2(&best);
    // the cross product has the size of (λ1 − λ3)(λ2 − λ3); if that is tiny the direction is noise
    if nb > (1e-10 * scale * scale).powi(2) && nb.is_finite() {
        let inv = 1.0 / nb.sqrt();
        return [best[0] * inv, best[1] * inv, best[2] * inv];
    }
    eigen_fallback(c)
}

fn eigen_fallback(c: &Cov3) -> [f64; 3] {
    let eig = SymmetricEigen::new(cov_to_matrix(c));
    let i = eig.eigenvalues.imin();
    let v = eig.eigenvectors.column(i);
    [v[0], v[1], v[2]]
}

/// GICP's plane regularisation of a covariance: eigenvalues (1e-3, 1, 1), eigenvectors kept.
pub fn regularize_plane(c: &Cov3) -> Cov3 {
    let n = smallest_eigenvector(c);
    let s = 1.0 - PLANE_EPSILON;
    [
        1.0 - s * n[0] * n[0],
        -s * n[0] * n[1],
        -s * n[0] * n[2],
        1.0 - s * n[1] * n[1],
        -s * n[1] * n[2],
        1.0 - s * n[2] * n[2],
    ]
}

/// The regularised covariance of every point of `points` (whose tree is `tree`) from its `k` nearest
/// neighbours, into `out`, on the calling thread. A point with fewer than 3 neighbours (a cloud of
/// fewer than 3 points) gets the identity.
pub fn estimate_covariances(points: &[[f64; 3]], tree: &KdTree, k: usize, out: &mut Vec<Cov3>) {
    out.clear();
    covariances_of(points, tree, k, 0..points.len(), out);
}

/// [`estimate_covariances`] with the points split into contiguous ranges, one per thread of `par`.
/// Each point's covariance is computed alone, so the result is the same for any policy.
pub fn estimate_covariances_with<P>(points: &Arc<P>, tree: &Arc<KdTree>, k: usize, par: Parallel<'_>) -> Vec<Cov3>
where
    P: AsRef<[[f64; 3]]> + Send + Sync + ?Sized + 'static,
{
    let all = (**points).as_ref();
    let threads = par.threads().min(all.len() / 64).max(1);
    if threads == 1 {
        let mut out = Vec::new();
        estimate_covariances(all, tree, k, &mut out);
        return out;
    }
    let (p, t) = (points.clone(), tree.clone());
    let parts = par.map(threads, move |i| {
        let all = (*p).as_ref();
        let mut out = Vec::with_capacity(all.len() / threads + 1);
        covariances_of(all, &t, k, part(all.len(), threads, i), &mut out);
        out
    });
    let mut out = Vec::with_capacity(all.len());
    for c in parts {
        out.extend(c);
    }
    out
}

/// The regularised covariance at each of `queries` from its `k` nearest neighbours among `points`
/// (whose tree is `tree`, renumbered in leaf order), on the calling thread: for points that are not
/// in the tree, such as a scan's against a map it joins. Fewer than 3 neighbours give the identity.
pub fn covariances_at(queries: &[[f64; 3]], points: &[[f64; 3]], tree: &KdTree, k: usize) -> Vec<Cov3> {
    let mut nn = Vec::with_capacity(k + 2 * super::kdtree::LEAF_SIZE);
    queries
        .iter()
        .map(|p| {
            tree.knn(&[p[0] as f32, p[1] as f32, p[2] as f32], k, f32::INFINITY, &mut nn);
            let neighbours = nn.iter().filter_map(|&(_, i)| points.get(i as usize).copied());
            let cov = if nn.len() < 3 { None } else { neighbourhood_covariance(neighbours) };
            cov.map_or([1.0, 0.0, 0.0, 1.0, 0.0, 1.0], |c| regularize_plane(&c))
        })
        .collect()
}

/// Appends the covariances of the points of `range` to `out`.
fn covariances_of(points: &[[f64; 3]], tree: &KdTree, k: usize, range: Range<usize>, out: &mut Vec<Cov3>) {
    let mut nn = Vec::with_capacity(k + 2 * super::kdtree::LEAF_SIZE);
    let f32_of = |i: u32| points.get(i as usize).map(|p| [p[0] as f32, p[1] as f32, p[2] as f32]);
    for p in points.get(range).unwrap_or(&[]) {
        let q = [p[0] as f32, p[1] as f32, p[2] as f32];
        // The previous query's k neighbours are k points within the farthest of them: that bounds
        // this query's k-th distance from the start (consecutive points are near in leaf order),
        // so the search prunes from its first leaf on. The answer is unchanged.
        let bound = if nn.len() == k {
            nn.iter().filter_map(|&(_, i)| f32_of(i)).fold(0.0f32, |m, n| m.max(dist2(&n, &q)))
        } else {
            f32::INFINITY
        };
        tree.knn(&q, k, bound, &mut nn);
        if nn.len() < k && bound.is_finite() {
            tree.knn(&q, k, f32::INFINITY, &mut nn); // not reached: the bound holds k points
        }
        let neighbours = nn.iter().filter_map(|&(_, i)| points.get(i as usize).copied());
        let cov = if nn.len() < 3 { None } else { neighbourhood_covariance(neighbours) };
        out.push(cov.map_or([1.0, 0.0, 0.0, 1.0, 0.0, 1.0], |c| regularize_plane(&c)));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reference_regularized(c: &Cov3) -> Matrix3<f64> {
        let eig = SymmetricEigen::new(cov_to_matrix(c));
        let mut idx = [0usize, 1, 2];
        idx.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
        let mut m = Matrix3::zeros();
        for (rank, &i) in idx.iter().enumerate() {
            let v = eig.eigenvectors.column(i);
            let lambda = if rank == 0 { PLANE_EPSILON } else { 1.0 };
            m += lambda * v * v.transpose();
        }
        m
    }

    #[test]
    fn the_closed_form_regularisation_equals_the_eigen_decomposition() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for _ in 0..2000 {
            // random planar-ish and linear-ish neighbourhoods
            let spread = [rng.random_range(0.01..1.0), rng.random_range(0.01..1.0), rng.random_range(1e-4..0.3)];
            let rot = nalgebra::Rotation3::new(nalgebra::Vector3::new(
                rng.random_range(-3.0..3.0),
                rng.random_range(-3.0..3.0),
                rng.random_range(-3.0..3.0),
            ));
            let pts: Vec<[f64; 3]> = (0..20)
                .map(|_| {
                    let v = nalgebra::Vector3::new(
                        rng.random_range(-1.0..1.0) * spread[0],
                        rng.random_range(-1.0..1.0) * spread[1],
                        rng.random_range(-1.0..1.0) * spread[2],
                    );
                    let w = rot * v + nalgebra::Vector3::new(30.0, -12.0, 1.5);
                    [w[0], w[1], w[2]]
                })
                .collect();
            let c = neighbourhood_covariance(pts.iter().copied()).unwrap();
            let got = cov_to_matrix(&regularize_plane(&c));
            let want = reference_regularized(&c);
            assert!((got - want).abs().max() < 1e-7, "{c:?}: {got} vs {want}");
        }
    }

    #[test]
    fn a_plane_gets_a_thin_covariance_along_its_normal() {
        let pts: Vec<[f64; 3]> = (0..25).map(|i| [(i % 5) as f64 * 0.1, (i / 5) as f64 * 0.1, 2.0]).collect();
        let c = regularize_plane(&neighbourhood_covariance(pts.iter().copied()).unwrap());
        let m = cov_to_matrix(&c);
        let expected = Matrix3::from_diagonal(&nalgebra::Vector3::new(1.0, 1.0, PLANE_EPSILON));
        assert!((m - expected).abs().max() < 1e-12, "{m}");
    }

    #[test]
    fn degenerate_neighbourhoods_still_give_a_valid_covariance() {
        // all points equal, and points on a line
        for pts in [vec![[1.0, 2.0, 3.0]; 20], (0..20).map(|i| [i as f64, 0.0, 0.0]).collect::<Vec<_>>()] {
            let c = regularize_plane(&neighbourhood_covariance(pts.iter().copied()).unwrap());
            let m = cov_to_matrix(&c);
            assert!(m.iter().all(|v| v.is_finite()));
            assert!((m.determinant() - PLANE_EPSILON).abs() < 1e-9, "{m}");
        }
    }

    #[test]
    fn covariances_on_a_pool_are_the_serial_ones() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let pts: Vec<[f64; 3]> = (0..3000)
            .map(|_| [rng.random_range(-10.0..10.0), rng.random_range(-10.0..10.0), rng.random_range(0.0..0.3)])
            .collect();
        let mut tree = KdTree::build(&pts);
        let pts: Arc<Vec<[f64; 3]>> = Arc::new(tree.order().iter().map(|&i| pts[i as usize]).collect());
        tree.renumber_in_leaf_order();
        let tree = Arc::new(tree);
        let mut serial = Vec::new();
        estimate_covariances(&pts, &tree, 20, &mut serial);
        for threads in [2, 3] {
            let pool = crate::odometry::ThreadPool::new(threads).unwrap();
            assert_eq!(estimate_covariances_with(&pts, &tree, 20, Parallel::Pool(&pool)), serial);
        }
    }
}
