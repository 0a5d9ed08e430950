//! Voxel-grid downsampling: every point falls into the voxel `floor(p / leaf)` (exact integer keys,
//! per axis), and each occupied voxel becomes the centroid of its points.
//!
//! The keys of a cloud are packed into one `u64` with just as many bits per axis as the cloud's extent
//! needs, and sorted by an LSD radix sort (11-bit digits), so that the work is a few linear passes:
//! no hashing, no comparison sort. Output voxels come in key order (x slowest, z fastest), which is
//! deterministic for a given input. On the HDL-32 pair of the fixtures (69,088 points, 0.25 m leaf)
//! it takes about 0.7 ms on one core of the development machine (criterion `voxel`).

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

/// A point with its packed voxel key; sorted by key, the points of one voxel are adjacent and
/// their centroid is a sequential pass (no gather through an index).
#[derive(Debug, Clone, Copy, Default)]
struct Keyed {
    key: u64,
    p: [f64; 3],
}

/// Reusable buffers of [`voxel_downsample_into`].
#[derive(Debug, Default, Clone)]
pub struct VoxelScratch {
    keys: Vec<Keyed>,
    tmp: Vec<Keyed>,
    coords: Vec<[i64; 3]>,
}

/// Downsamples `points` with leaf size `leaf_m` (metres): one centroid per occupied voxel.
pub fn voxel_downsample(points: &[[f64; 3]], leaf_m: f64) -> Result<Vec<[f64; 3]>, RegistrationError> {
    let mut out = Vec::new();
    voxel_downsample_into(points, leaf_m, &mut VoxelScratch::default(), &mut out)?;
    Ok(out)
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
    let coords = &mut scratch.coords;
    coords.clear();
    coords.reserve(points.len());
    let mut lo = [i64::MAX; 3];
    let mut hi = [i64::MIN; 3];
    for (i, p) in points.iter().enumerate() {
        let key = voxel_key(p, leaf_m).ok_or(RegistrationError::NonFinitePoint { index: i })?;
        for a in 0..3 {
            lo[a] = lo[a].min(key[a]);
            hi[a] = hi[a].max(key[a]);
        }
        coords.push(key);
    }
    let mut bits = [0u32; 3];
    for a in 0..3 {
        let span = hi[a].checked_sub(lo[a]).unwrap_or(i64::MAX);
        if span >= MAX_VOXELS_PER_AXIS {
            return Err(RegistrationError::CloudTooLarge { voxels: span.saturating_add(1), leaf_m });
        }
        bits[a] = 64 - (span as u64).leading_zeros();
    }
    let keys = &mut scratch.keys;
    keys.clear();
    keys.extend(coords.iter().zip(points).map(|(c, p)| {
        let key = (((c[0] - lo[0]) as u64) << (bits[1] + bits[2]))
            | (((c[1] - lo[1]) as u64) << bits[2])
            | (c[2] - lo[2]) as u64;
        Keyed { key, p: *p }
    }));
    radix_sort(keys, &mut scratch.tmp, bits[0] + bits[1] + bits[2]);

    let mut rest = keys.as_slice();
    while let Some(first) = rest.first() {
        let run = rest.iter().position(|e| e.key != first.key).unwrap_or(rest.len());
        let (voxel, tail) = rest.split_at(run);
        let mut sum = [0.0f64; 3];
        for e in voxel {
            sum = [sum[0] + e.p[0], sum[1] + e.p[1], sum[2] + e.p[2]];
        }
        let n = voxel.len() as f64;
        out.push([sum[0] / n, sum[1] / n, sum[2] / n]);
        rest = tail;
    }
    Ok(())
}

/// Stable LSD radix sort by the low `key_bits` bits of the key.
fn radix_sort(keys: &mut Vec<Keyed>, tmp: &mut Vec<Keyed>, key_bits: u32) {
    const DIGIT: u32 = 11;
    const BUCKETS: usize = 1 << DIGIT;
    let mut shift = 0;
    let mut counts = vec![0usize; BUCKETS];
    while shift < key_bits {
        counts.fill(0);
        for e in keys.iter() {
            counts[((e.key >> shift) as usize) & (BUCKETS - 1)] += 1;
        }
        let mut total = 0;
        for c in counts.iter_mut() {
            let n = *c;
            *c = total;
            total += n;
        }
        tmp.clear();
        tmp.resize(keys.len(), Keyed::default());
        for e in keys.iter() {
            let slot = &mut counts[((e.key >> shift) as usize) & (BUCKETS - 1)];
            if let Some(t) = tmp.get_mut(*slot) {
                *t = *e;
            }
            *slot += 1;
        }
        std::mem::swap(keys, tmp);
        shift += DIGIT;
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
        // every centroid lies in its own voxel, and the keys come out in order
        let keys: Vec<[i64; 3]> = out.iter().map(|p| voxel_key(p, 0.5).unwrap()).collect();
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
