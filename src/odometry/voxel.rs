//! Voxel-grid downsampling: every point falls into the voxel `floor(p / leaf)` (exact integer keys,
//! per axis), and each occupied voxel becomes the centroid of its points.
//!
//! The keys of a cloud are packed into one `u64` with just as many bits per axis as the cloud's extent
//! needs (so equal keys are equal voxels, exactly), and each point is summed into its voxel found
//! through an open-addressing hash table of those keys, kept at most half full: no sort. The extent
//! comes from the coordinates' minimum and maximum (`floor(c / leaf)` is monotonic), so only the
//! second pass divides. Voxels come out in the order of their first point (deterministic for a
//! given input). An LSD radix sort of the keys carrying the points was 2–3× slower here (4.2–6.8 ms
//! against 2.1 ms for the HDL-32 target): its scattered writes and fresh buffers cost more than the
//! hash table, which stays in cache. The HDL-32 target (69,088 points → 6,147 voxels of 0.25 m)
//! takes 1.5–1.7 ms on one thread (2.0–2.1 ms with the dividing first pass, run alternately) and
//! 1.1–1.2 ms on two (criterion `voxel`, `voxel_t2`; a 2-core machine shared with other jobs).
//!
//! On a pool ([`voxel_downsample_with`]) the points are keyed in contiguous chunks, one per
//! thread, each key sent to one of as many partitions as threads by a hash of the key; each
//! partition then sums its voxels' points in the points' order, and the partitions' voxels are
//! merged by first point: the same voxels, the same sums in the same order, the same bits as on one
//! thread.

use std::sync::Arc;

use super::RegistrationError;
use super::parallel::{Parallel, part};

/// Longest extent of a cloud in voxels along one axis: 2^21 (keys of three axes fit 63 bits).
pub const MAX_VOXELS_PER_AXIS: i64 = 1 << 21;

/// The integer voxel key of `p` for a leaf size `leaf_m`: `floor(p / leaf)` per axis, or `None` when a
/// coordinate is not finite or its key does not fit an `i64`.
pub fn voxel_key(p: &[f64; 3], leaf_m: f64) -> Option<[i64; 3]> {
    let mut key = [0i64; 3];
    for (k, c) in key.iter_mut().zip(p) {
        let v = c / leaf_m;
        if v.is_nan() || v.abs() >= 4.0e18 {
            return None; // not finite, or no i64 key
        }
        // floor without a libm call (baseline x86-64 has no rounding instruction): truncate, then
        // step down for negative non-integers
        let t = v as i64;
        *k = if (t as f64) > v { t - 1 } else { t };
    }
    Some(key)
}

/// Downsamples `points` with leaf size `leaf_m` (metres): one centroid per occupied voxel, on the
/// calling thread.
pub fn voxel_downsample(points: &[[f64; 3]], leaf_m: f64) -> Result<Vec<[f64; 3]>, RegistrationError> {
    let Some(grid) = Grid::of(points, leaf_m)? else { return Ok(Vec::new()) };
    let mut acc = Accumulator::new(points.len());
    for (i, p) in points.iter().enumerate() {
        if let Some(key) = grid.key(p) {
            acc.add(key, i as u32, p);
        }
    }
    Ok(acc.voxels.iter().map(Voxel::centroid).collect())
}

/// [`voxel_downsample`] on the threads of `par`, with the same result: the points are keyed in
/// contiguous chunks, each key going to one of as many partitions as threads (by a hash of the
/// key); each partition sums its voxels' points in the points' order, and the voxels of all
/// partitions are merged in the order of their first point.
pub fn voxel_downsample_with<P>(
    points: &Arc<P>,
    leaf_m: f64,
    par: Parallel<'_>,
) -> Result<Vec<[f64; 3]>, RegistrationError>
where
    P: AsRef<[[f64; 3]]> + Send + Sync + ?Sized + 'static,
{
    let all = (**points).as_ref();
    let threads = par.threads().min(all.len() / 1024).max(1);
    if threads == 1 {
        return voxel_downsample(all, leaf_m);
    }
    let Some(grid) = Grid::of(all, leaf_m)? else { return Ok(Vec::new()) };
    // keys, by chunk of points and partition: (point index, key), in the points' order
    let pts = points.clone();
    let keyed: Vec<Vec<Vec<(u32, u64)>>> = par.map(threads, move |c| {
        let all = (*pts).as_ref();
        let range = part(all.len(), threads, c);
        let mut out: Vec<Vec<(u32, u64)>> =
            (0..threads).map(|_| Vec::with_capacity(range.len() / threads + range.len() / 8)).collect();
        for (i, p) in all.iter().enumerate().skip(range.start).take(range.len()) {
            if let Some(key) = grid.key(p)
                && let Some(o) = out.get_mut(partition_of(key, threads))
            {
                o.push((i as u32, key));
            }
        }
        out
    });
    let keyed = Arc::new(keyed);
    let pts = points.clone();
    let parts: Vec<Vec<Voxel>> = par.map(threads, move |t| {
        let all = (*pts).as_ref();
        let mut acc = Accumulator::new(keyed.iter().map(|c| c.get(t).map_or(0, Vec::len)).sum());
        for chunk in keyed.iter() {
            for &(i, key) in chunk.get(t).map_or(&[][..], Vec::as_slice) {
                if let Some(p) = all.get(i as usize) {
                    acc.add(key, i, p);
                }
            }
        }
        acc.voxels
    });
    // merge by first point: each partition's voxels are in that order already
    let mut heads: Vec<std::iter::Peekable<std::vec::IntoIter<Voxel>>> =
        parts.into_iter().map(|v| v.into_iter().peekable()).collect();
    let mut out = Vec::with_capacity(heads.iter().map(|h| h.len()).sum());
    loop {
        let next = heads
            .iter_mut()
            .enumerate()
            .filter_map(|(h, it)| it.peek().map(|v| (v.first, h)))
            .min()
            .and_then(|(_, h)| heads.get_mut(h))
            .and_then(Iterator::next);
        let Some(v) = next else { break };
        out.push(v.centroid());
    }
    Ok(out)
}

/// The voxel keys of one cloud: each axis's key offset by the cloud's smallest and packed into one
/// `u64` with just the bits the cloud's extent needs.
#[derive(Debug, Clone, Copy)]
struct Grid {
    leaf_m: f64,
    lo: [i64; 3],
    bits: [u32; 3],
}

impl Grid {
    /// The grid of `points`, or `None` when there are none. Errors: a bad leaf size, a point without
    /// a key (the first such), or an extent beyond [`MAX_VOXELS_PER_AXIS`].
    fn of(points: &[[f64; 3]], leaf_m: f64) -> Result<Option<Grid>, RegistrationError> {
        if !(leaf_m.is_finite() && leaf_m > 0.0) {
            return Err(RegistrationError::InvalidParameter {
                name: "voxel_m",
                found: leaf_m,
                expected: "a size > 0 m",
            });
        }
        if points.is_empty() {
            return Ok(None);
        }
        // the keys' extent is the extent of the coordinates' keys: `floor(c / leaf)` is monotonic
        let mut min = [f64::INFINITY; 3];
        let mut max = [f64::NEG_INFINITY; 3];
        let mut finite = true;
        for p in points {
            for a in 0..3 {
                finite &= p[a].is_finite();
                min[a] = min[a].min(p[a]);
                max[a] = max[a].max(p[a]);
            }
        }
        let (lo, hi) = match (voxel_key(&min, leaf_m), voxel_key(&max, leaf_m)) {
            (Some(lo), Some(hi)) if finite => (lo, hi),
            _ => {
                let index = points.iter().position(|p| voxel_key(p, leaf_m).is_none()).unwrap_or(0);
                return Err(RegistrationError::NonFinitePoint { index });
            }
        };
        let mut bits = [0u32; 3];
        for a in 0..3 {
            let span = hi[a].checked_sub(lo[a]).unwrap_or(i64::MAX);
            if span >= MAX_VOXELS_PER_AXIS {
                return Err(RegistrationError::CloudTooLarge { voxels: span.saturating_add(1), leaf_m });
            }
            bits[a] = 64 - (span as u64).leading_zeros();
        }
        Ok(Some(Grid { leaf_m, lo, bits }))
    }

    #[inline(always)]
    fn key(&self, p: &[f64; 3]) -> Option<u64> {
        let c = voxel_key(p, self.leaf_m)?;
        let (lo, bits) = (self.lo, self.bits);
        Some(
            (((c[0] - lo[0]) as u64) << (bits[1] + bits[2]))
                | (((c[1] - lo[1]) as u64) << bits[2])
                | (c[2] - lo[2]) as u64,
        )
    }
}

/// The partition (of `parts`) a key belongs to: a hash independent of the table's.
#[inline(always)]
fn partition_of(key: u64, parts: usize) -> usize {
    let h = key.wrapping_mul(0xD6E8_FEB8_6659_FD93) >> 32;
    ((h * parts as u64) >> 32) as usize
}

#[inline(always)]
fn slot_of(key: u64, mask: usize) -> usize {
    (key.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 40) as usize & mask
}

/// One voxel: its key, its first point and the sum of its points with their count.
#[derive(Debug, Clone, Copy)]
struct Voxel {
    key: u64,
    first: u32,
    sum: [f64; 4],
}

impl Voxel {
    fn centroid(&self) -> [f64; 3] {
        let s = self.sum;
        [s[0] / s[3], s[1] / s[3], s[2] / s[3]]
    }
}

/// The voxels of a stream of keyed points, in the order of their first point, found through an
/// open-addressing hash table of their keys kept at most half full.
struct Accumulator {
    /// Voxel number + 1, 0 for an empty slot.
    table: Vec<u32>,
    voxels: Vec<Voxel>,
}

impl Accumulator {
    /// For about `points` points.
    fn new(points: usize) -> Accumulator {
        Accumulator { table: vec![0; (points / 4).next_power_of_two().max(1024)], voxels: Vec::new() }
    }

    #[inline(always)]
    fn add(&mut self, key: u64, index: u32, p: &[f64; 3]) {
        let mask = self.table.len() - 1;
        let mut slot = slot_of(key, mask);
        let v = loop {
            match self.table.get(slot).copied() {
                Some(0) | None => {
                    self.voxels.push(Voxel { key, first: index, sum: [0.0; 4] });
                    if let Some(t) = self.table.get_mut(slot) {
                        *t = self.voxels.len() as u32;
                    }
                    break self.voxels.len() - 1;
                }
                Some(v) if self.voxels.get(v as usize - 1).is_some_and(|x| x.key == key) => break v as usize - 1,
                Some(_) => slot = (slot + 1) & mask,
            }
        };
        if let Some(x) = self.voxels.get_mut(v) {
            let s = x.sum;
            x.sum = [s[0] + p[0], s[1] + p[1], s[2] + p[2], s[3] + 1.0];
        }
        if 2 * self.voxels.len() > self.table.len() {
            self.grow();
        }
    }

    /// Rebuilds the table twice as large.
    fn grow(&mut self) {
        let size = 2 * self.table.len();
        self.table.clear();
        self.table.resize(size, 0);
        for (v, x) in self.voxels.iter().enumerate() {
            let mut slot = slot_of(x.key, size - 1);
            while self.table.get(slot).is_some_and(|&t| t != 0) {
                slot = (slot + 1) & (size - 1);
            }
            if let Some(t) = self.table.get_mut(slot) {
                *t = v as u32 + 1;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;

    #[test]
    fn keys_are_the_floor_of_the_coordinate_over_the_leaf() {
        assert_eq!(voxel_key(&[0.0, 0.24999, 0.25], 0.25), Some([0, 0, 1]));
        assert_eq!(voxel_key(&[-0.0001, -0.25, -0.2500001], 0.25), Some([-1, -1, -2]));
        assert_eq!(voxel_key(&[f64::NAN, 0.0, 0.0], 0.25), None);
    }

    #[test]
    fn each_voxel_becomes_the_centroid_of_its_points() {
        let pts = [[0.1, 0.1, 0.1], [0.2, 0.2, 0.2], [-0.1, 0.0, 0.0], [0.3, 0.0, 0.0], [0.15, 0.05, 0.2]];
        let out = voxel_downsample(&pts, 0.25).unwrap();
        // reference: a map from the integer key to the sum
        let mut map: BTreeMap<[i64; 3], ([f64; 3], f64)> = BTreeMap::new();
        for p in &pts {
            let e = map.entry(voxel_key(p, 0.25).unwrap()).or_insert(([0.0; 3], 0.0));
            for (s, c) in e.0.iter_mut().zip(p) {
                *s += c;
            }
            e.1 += 1.0;
        }
        let expected: Vec<[f64; 3]> = map.values().map(|(s, n)| [s[0] / n, s[1] / n, s[2] / n]).collect();
        let mut out = out;
        out.sort_by_key(|p| voxel_key(p, 0.25));
        assert_eq!(out.len(), 3);
        for (o, e) in out.iter().zip(&expected) {
            for a in 0..3 {
                assert!((o[a] - e[a]).abs() < 1e-15, "{out:?} vs {expected:?}");
            }
        }
    }

    #[test]
    fn a_large_random_cloud_matches_a_map_reference() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let pts: Vec<[f64; 3]> = (0..20_000)
            .map(|_| [rng.random_range(-40.0..40.0), rng.random_range(-40.0..40.0), rng.random_range(-3.0..8.0)])
            .collect();
        let out = voxel_downsample(&pts, 0.5).unwrap();
        let mut map: BTreeMap<[i64; 3], usize> = BTreeMap::new();
        for p in &pts {
            *map.entry(voxel_key(p, 0.5).unwrap()).or_default() += 1;
        }
        assert_eq!(out.len(), map.len());
        // every centroid lies in its own voxel, one per voxel
        let mut keys: Vec<[i64; 3]> = out.iter().map(|p| voxel_key(p, 0.5).unwrap()).collect();
        keys.sort();
        assert_eq!(keys, map.keys().copied().collect::<Vec<_>>());
    }

    #[test]
    fn non_finite_points_and_bad_leaves_are_errors() {
        assert_eq!(
            voxel_downsample(&[[0.0; 3], [1.0, f64::INFINITY, 0.0]], 0.25),
            Err(RegistrationError::NonFinitePoint { index: 1 })
        );
        assert!(matches!(voxel_downsample(&[[0.0; 3]], 0.0), Err(RegistrationError::InvalidParameter { .. })));
        assert!(matches!(
            voxel_downsample(&[[0.0; 3], [1e6, 0.0, 0.0]], 0.25),
            Err(RegistrationError::CloudTooLarge { .. })
        ));
        assert_eq!(voxel_downsample(&[], 0.25), Ok(vec![]));
    }

    #[test]
    fn the_grid_on_a_pool_gives_the_same_bits_in_the_same_order() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for n in [0, 100, 5000, 40_000] {
            let pts: Arc<Vec<[f64; 3]>> = Arc::new(
                (0..n)
                    .map(|_| {
                        [rng.random_range(-30.0..30.0), rng.random_range(-30.0..30.0), rng.random_range(-2.0..5.0)]
                    })
                    .collect(),
            );
            let serial = voxel_downsample(&pts, 0.25).unwrap();
            for threads in [2, 3] {
                let pool = crate::odometry::ThreadPool::new(threads).unwrap();
                let par = voxel_downsample_with(&pts, 0.25, Parallel::Pool(&pool)).unwrap();
                assert_eq!(par, serial, "{n} points, {threads} threads");
            }
        }
        let pool = crate::odometry::ThreadPool::new(2).unwrap();
        let mut bad: Vec<[f64; 3]> = vec![[0.5; 3]; 3000];
        bad[2500] = [f64::NAN, 0.0, 0.0];
        assert_eq!(
            voxel_downsample_with(&Arc::new(bad), 0.25, Parallel::Pool(&pool)),
            Err(RegistrationError::NonFinitePoint { index: 2500 })
        );
    }
}
