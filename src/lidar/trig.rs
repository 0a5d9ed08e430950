//! Sine and cosine of azimuths in 0.01° steps, from a table built once: every LiDAR here reports
//! azimuth in 0.01°, and the RoboSense and Velodyne reference drivers interpolate in those units
//! too, so a table is both exact for them and faster than `sin_cos` per point.

use std::sync::LazyLock;

const STEPS: usize = 36_000;

struct Table {
    sin_cos: Box<[(f32, f32)]>,
}

static TABLE: LazyLock<Table> = LazyLock::new(|| Table {
    sin_cos: (0..STEPS)
        .map(|i| {
            let (s, c) = (i as f64 * 0.01).to_radians().sin_cos();
            (s as f32, c as f32)
        })
        .collect(),
});

/// The table, to look up many angles without touching the lazy static each time.
#[derive(Clone, Copy)]
pub(crate) struct SinCos(&'static [(f32, f32)]);

impl SinCos {
    pub(crate) fn get() -> SinCos {
        SinCos(&TABLE.sin_cos)
    }

    /// (sin, cos) of `cdeg` × 0.01°, any integer (wrapped into one turn).
    #[inline]
    pub(crate) fn of(self, cdeg: i32) -> (f32, f32) {
        let i = cdeg.rem_euclid(STEPS as i32) as usize;
        self.0.get(i).copied().unwrap_or((0.0, 1.0))
    }
}

/// Wraps an angle in 0.01° into [0, 36000).
#[inline]
pub(crate) fn wrap_cdeg(cdeg: i32) -> u16 {
    cdeg.rem_euclid(STEPS as i32) as u16
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_agrees_with_sin_cos_and_wraps() {
        for cdeg in [-9000, -1, 0, 1, 4500, 9000, 17999, 35999, 36000, 45001] {
            let (s, c) = SinCos::get().of(cdeg);
            let (es, ec) = (cdeg as f64 * 0.01).to_radians().sin_cos();
            assert!((s as f64 - es).abs() < 1e-7 && (c as f64 - ec).abs() < 1e-7, "{cdeg}");
        }
        assert_eq!(wrap_cdeg(-1), 35999);
        assert_eq!(wrap_cdeg(36000), 0);
    }
}
