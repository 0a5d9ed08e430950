//! The run's latencies (control-tick lateness, scan to pose) as percentiles over the whole run, in
//! fixed memory however long it runs. Pure: milliseconds in, p50 and p99 out.

/// Milliseconds counted in buckets of [`Millis::BUCKET_MS`] up to [`Millis::TOP_MS`] (larger ones
/// in the last): percentiles over the whole run in a fixed 80 kB, however long it runs. A bucket's
/// edge is its number divided by [`Millis::PER_MS`], so that it prints as it is (30.4, not
/// 30.400000000000002).
#[derive(Debug)]
pub struct Millis {
    counts: Vec<u64>,
    n: u64,
}

impl Millis {
    pub const PER_MS: f64 = 10.0;
    pub const BUCKET_MS: f64 = 1.0 / Self::PER_MS;
    pub const TOP_MS: f64 = 1000.0;

    pub fn new() -> Millis {
        Millis { counts: vec![0; (Self::TOP_MS / Self::BUCKET_MS) as usize + 1], n: 0 }
    }

    pub fn push(&mut self, ms: f64) {
        let last = self.counts.len() - 1;
        // NaN and negatives count in the first bucket; the cast saturates
        let i = ((ms * Self::PER_MS) as usize).min(last);
        if let Some(c) = self.counts.get_mut(i) {
            *c += 1;
        }
        self.n += 1;
    }

    /// p50 and p99 (ms): the upper edge of the bucket that holds each (0 without samples).
    pub fn p50_p99(&self) -> [f64; 2] {
        let at = |q: f64| {
            if self.n == 0 {
                return 0.0;
            }
            let rank = ((self.n - 1) as f64 * q).round() as u64;
            let mut seen = 0;
            for (i, c) in self.counts.iter().enumerate() {
                seen += c;
                if seen > rank {
                    return (i + 1) as f64 / Self::PER_MS;
                }
            }
            Self::TOP_MS
        };
        [at(0.5), at(0.99)]
    }
}

#[cfg(test)]
mod tests {
    use super::Millis;

    #[test]
    fn percentiles_cover_the_whole_run_to_a_tenth_of_a_millisecond() {
        let mut m = Millis::new();
        assert_eq!(m.p50_p99(), [0.0, 0.0]);
        // an hour of 10 Hz latencies, 2 % of them slow, early and late in the run: against the
        // exact percentiles of all of them, within the bucket above
        let all: Vec<f64> = (0..36_000u32)
            .map(|i| if i % 50 == 7 { 60.0 + f64::from(i % 7) } else { 1.0 + f64::from(i % 997) * 0.01 })
            .collect();
        for &x in &all {
            m.push(x);
        }
        let mut sorted = all.clone();
        sorted.sort_by(f64::total_cmp);
        let exact = |q: f64| sorted[((sorted.len() - 1) as f64 * q).round() as usize];
        for (got, q) in m.p50_p99().into_iter().zip([0.5, 0.99]) {
            assert!(
                got >= exact(q) - 1e-9 && got <= exact(q) + Millis::BUCKET_MS + 1e-9,
                "p{q}: {got} against {}",
                exact(q)
            );
        }
        // the edges print as they are: 304 × 0.1 would be 30.400000000000002
        let mut one = Millis::new();
        one.push(30.35);
        assert_eq!(format!("{:?}", one.p50_p99()), "[30.4, 30.4]");
        // whatever comes in is counted, nothing panics
        for x in [f64::NAN, -5.0, 1e300, f64::INFINITY] {
            m.push(x);
        }
        assert_eq!(m.n, 36_004);
    }
}
