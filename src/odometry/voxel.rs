//! Voxel-grid downsampling: every point falls into the voxel `floor(p / leaf)` (exact integer keys,
//! per axis), and each occupied voxel becomes the centroid of its points.
//!
//! The keys of a cloud are packed into one `u64` with just as many bits per axis as the cloud's extent
//! needs (so equal keys are equal voxels, exactly), and each point is summed into its voxel found
//! through an open-addressing hash table of those keys, kept at most half full: two linear passes
//! over the points, no sort. Voxels come out in the order of their first point (deterministic for a
//! given input). An LSD radix sort of the keys carrying the points was 2–3× slower here (4.2–6.8 ms
//! against 2.1 ms for the HDL-32 target): its scattered writes and fresh buffers cost more than the
//! hash table, which stays in cache. The HDL-32 target (69,088 points → 6,147 voxels of 0.25 m)
//! takes 2.1–3.0 ms (criterion `voxel`; a 2-core machine shared with other jobs, load about 3).

use super::RegistrationError;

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

/// Reusable buffers of [`voxel_downsample_into`].
#[derive(Debug, Default, Clone)]
pub struct VoxelScratch {
    /// Open-addressing table: voxel number + 1, 0 for an empty slot.
    table: Vec<u32>,
    keys: Vec<u64>,
    sums: Vec<[f64; 4]>,
}

/// Downsamples `points` with leaf size `leaf_m` (metres): one centroid per occupied voxel.
pub fn voxel_downsample(points: &[[f64; 3]], leaf_m: f64) -> Result<Vec<[f64; 3]>, RegistrationError> {
    let mut out = Vec::new();
    voxel_downsample_into(points, leaf_m, &mut VoxelScratch::default(), &mut out)?;
    Ok(out)
}

#[inline(always)]
fn slot_of(key: u64, mask: usize) -> usize {
    (key.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 40) as usize & mask
}

/// [`voxel_downsample`] into `out` (cleared first), reusing `scratch`.
pub fn voxel_downsample_into(
    points: &[[f64; 3]],
    leaf_m: f64,
    scratch: &mut VoxelScratch,
    out: &mut Vec<[f64; 3]>,
) -> Result<(), RegistrationError> {
    out.clear();
    if !(leaf_m.is_finite() && leaf_m > 0.0) {
        return Err(RegistrationError::InvalidParameter { name: "voxel_m", found: leaf_m, expected: "a size > 0 m" });
    }
    if points.is_empty() {
        return Ok(());
    }
    // pass 1: the extent in voxels, so that the three keys pack exactly into one u64
    let mut lo = [i64::MAX; 3];
    let mut hi = [i64::MIN; 3];
    for (i, p) in points.iter().enumerate() {
        let key = voxel_key(p, leaf_m).ok_or(RegistrationError::NonFinitePoint { index: i })?;
        for a in 0..3 {
            lo[a] = lo[a].min(key[a]);
            hi[a] = hi[a].max(key[a]);
        }
    }
    let mut bits = [0u32; 3];
    for a in 0..3 {
        let span = hi[a].checked_sub(lo[a]).unwrap_or(i64::MAX);
        if span >= MAX_VOXELS_PER_AXIS {
            return Err(RegistrationError::CloudTooLarge { voxels: span.saturating_add(1), leaf_m });
        }
        bits[a] = 64 - (span as u64).leading_zeros();
    }
    // pass 2: accumulate each point into its voxel, found through a hash table of the packed keys
    let VoxelScratch { table, keys, sums } = scratch;
    let mut size = (points.len() / 4).next_power_of_two().max(1024);
    table.clear();
    table.resize(size, 0);
    keys.clear();
    sums.clear();
    for p in points {
        let Some(c) = voxel_key(p, leaf_m) else { continue };
        let key = (((c[0] - lo[0]) as u64) << (bits[1] + bits[2]))
            | (((c[1] - lo[1]) as u64) << bits[2])
            | (c[2] - lo[2]) as u64;
        let mut slot = slot_of(key, size - 1);
        let voxel = loop {
            match table.get(slot).copied() {
                Some(0) | None => {
                    keys.push(key);
                    sums.push([0.0; 4]);
                    if let Some(t) = table.get_mut(slot) {
                        *t = keys.len() as u32;
                    }
                    break keys.len() - 1;
                }
                Some(v) if keys.get(v as usize - 1) == Some(&key) => break v as usize - 1,
                Some(_) => slot = (slot + 1) & (size - 1),
            }
        };
        if let Some(s) = sums.get_mut(voxel) {
            *s = [s[0] + p[0], s[1] + p[1], s[2] + p[2], s[3] + 1.0];
        }
        if 2 * keys.len() > size {
            // keep the table at most half full: rebuild it twice as large
            size *= 2;
            table.clear();
            table.resize(size, 0);
            for (v, &k) in keys.iter().enumerate() {
                let mut slot = slot_of(k, size - 1);
                while table.get(slot).is_some_and(|&t| t != 0) {
                    slot = (slot + 1) & (size - 1);
                }
                if let Some(t) = table.get_mut(slot) {
                    *t = v as u32 + 1;
                }
            }
        }
    }
    out.extend(sums.iter().map(|s| [s[0] / s[3], s[1] / s[3], s[2] / s[3]]));
    Ok(())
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
}
