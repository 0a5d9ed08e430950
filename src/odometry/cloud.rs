//! [`PreprocessedCloud`]: a cloud ready for GICP — downsampled points, their regularised covariances
//! and their KD-tree, all in the tree's leaf order so that neighbours in space are neighbours in
//! memory (a registration reads a target point and its covariance from the same few cache lines the
//! tree search just touched).

use std::sync::Arc;

use super::RegistrationError;
use super::covariance::{Cov3, estimate_covariances_with};
use super::kdtree::KdTree;
use super::parallel::Parallel;
use super::voxel::{voxel_downsample, voxel_downsample_with};

/// How a raw cloud is prepared.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PreprocessParams {
    /// Voxel-grid leaf size (m); 0 keeps every point.
    pub voxel_m: f64,
    /// Neighbours of each point's covariance (the point itself included).
    pub neighbors: usize,
    /// Threads of the pool the owner of the work creates (the odometer, the `align` command). The
    /// result does not depend on it; [`PreprocessedCloud::from_raw`] runs on the calling thread,
    /// [`PreprocessedCloud::from_raw_with`] on a given [`Parallel`] policy.
    pub threads: usize,
}

impl Default for PreprocessParams {
    fn default() -> Self {
        PreprocessParams { voxel_m: 0.25, neighbors: 10, threads: 1 }
    }
}

/// Points, covariances and KD-tree of one cloud, in the tree's order. Build one with
/// [`PreprocessedCloud::from_raw`] (downsample first) or [`PreprocessedCloud::from_points`]. The
/// parts are shared: a clone is three reference counts, and a job on a pool's thread holds one.
#[derive(Debug, Clone)]
pub struct PreprocessedCloud {
    points: Arc<Vec<[f64; 3]>>,
    covariances: Arc<Vec<Cov3>>,
    tree: Arc<KdTree>,
}

impl PreprocessedCloud {
    /// Voxel-downsamples `raw` (unless `params.voxel_m` is 0), then builds the tree and covariances,
    /// on the calling thread.
    pub fn from_raw(raw: &[[f64; 3]], params: &PreprocessParams) -> Result<PreprocessedCloud, RegistrationError> {
        if raw.is_empty() {
            return Err(RegistrationError::EmptyCloud);
        }
        let points = if params.voxel_m == 0.0 { raw.to_vec() } else { voxel_downsample(raw, params.voxel_m)? };
        PreprocessedCloud::from_points_with(points, params.neighbors, Parallel::Serial)
    }

    /// [`PreprocessedCloud::from_raw`] on the threads of `par` (the same result). `raw` is shared
    /// with the pool's jobs, not copied: an `Arc<[[f64; 3]]>` or `Arc<Vec<[f64; 3]>>`.
    pub fn from_raw_with<P>(
        raw: &Arc<P>,
        params: &PreprocessParams,
        par: Parallel<'_>,
    ) -> Result<PreprocessedCloud, RegistrationError>
    where
        P: AsRef<[[f64; 3]]> + Send + Sync + ?Sized + 'static,
    {
        let all = (**raw).as_ref();
        if all.is_empty() {
            return Err(RegistrationError::EmptyCloud);
        }
        let points =
            if params.voxel_m == 0.0 { all.to_vec() } else { voxel_downsample_with(raw, params.voxel_m, par)? };
        PreprocessedCloud::from_points_with(points, params.neighbors, par)
    }

    /// Builds the tree and covariances (`neighbors` per point) of `points` as they are, on the
    /// calling thread. `threads` is not used (the result does not depend on it); it is kept for
    /// callers that pass one. [`PreprocessedCloud::from_points_with`] runs on a policy.
    pub fn from_points(
        points: Vec<[f64; 3]>,
        neighbors: usize,
        threads: usize,
    ) -> Result<PreprocessedCloud, RegistrationError> {
        let _ = threads;
        PreprocessedCloud::from_points_with(points, neighbors, Parallel::Serial)
    }

    /// [`PreprocessedCloud::from_points`] on the threads of `par` (the same result).
    pub fn from_points_with(
        points: Vec<[f64; 3]>,
        neighbors: usize,
        par: Parallel<'_>,
    ) -> Result<PreprocessedCloud, RegistrationError> {
        if !(3..=1000).contains(&neighbors) {
            return Err(RegistrationError::InvalidParameter {
                name: "neighbors",
                found: neighbors as f64,
                expected: "an integer in 3..=1000",
            });
        }
        if points.is_empty() {
            return Err(RegistrationError::EmptyCloud);
        }
        if let Some(index) = points.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
            return Err(RegistrationError::NonFinitePoint { index });
        }
        if points.len() < neighbors || points.len() > u32::MAX as usize {
            return Err(RegistrationError::TooFewPoints { found: points.len(), needed: neighbors });
        }
        let mut tree = KdTree::build_with(&points, par);
        let points = Arc::new(tree.order().iter().filter_map(|&i| points.get(i as usize).copied()).collect::<Vec<_>>());
        tree.renumber_in_leaf_order();
        let tree = Arc::new(tree);
        let covariances = Arc::new(estimate_covariances_with(&points, &tree, neighbors, par));
        Ok(PreprocessedCloud { points, covariances, tree })
    }

    /// A cloud from its parts: `points` and `covariances` in the leaf order of `tree`, which is
    /// renumbered in that order (as [`PreprocessedCloud::from_points_with`] leaves them).
    pub(crate) fn from_ordered(points: Vec<[f64; 3]>, covariances: Vec<Cov3>, tree: KdTree) -> PreprocessedCloud {
        PreprocessedCloud { points: Arc::new(points), covariances: Arc::new(covariances), tree: Arc::new(tree) }
    }

    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The points (m), in the tree's order.
    pub fn points(&self) -> &[[f64; 3]] {
        &self.points
    }

    /// The regularised covariance of each point.
    pub fn covariances(&self) -> &[Cov3] {
        &self.covariances
    }

    /// The KD-tree; the indices it returns index [`PreprocessedCloud::points`].
    pub fn tree(&self) -> &KdTree {
        &self.tree
    }
}
