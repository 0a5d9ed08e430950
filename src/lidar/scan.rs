//! Scan assembly: decoded packets in, whole revolutions out. A pure state machine — packets and
//! their receive [`Stamp`]s go in through [`ScanAssembler::push`], a [`Scan`] comes out when the
//! azimuth crosses the split angle.
//!
//! - **Split** (as RoboSense's `rs_driver` does it): per block, with `p` the previous block's
//!   azimuth and `a` this one's, unwrap `p` by a turn when `a < p`; a new scan starts at the block
//!   where `p < split ≤ a`. The block that crosses belongs to the new scan, so a packet can be
//!   divided between two scans. A scan that began at the split is `complete`; the first scan of a
//!   stream, and one cut short by a gap or the size bound, is not.
//! - **Time**: a point's `time_offset_ns` is its firing time after the scan's first point, from
//!   the sensor's clock in the packets (µs resolution, no network jitter) plus the firing offsets.
//!   A packet without a valid sensor time falls back on its receive stamp minus its duration. The
//!   scan's `start`/`end` are the first and last point in the receive clock: the first packet's
//!   stamp, less that packet's duration, plus the sensor-clock offsets.
//! - **Lost packets**: a sensor-time gap to the previous packet of more than 1.5 packet durations
//!   counts `round(gap / duration) − 1` lost packets; a gap over [`MAX_GAP_NS`] is a break in the
//!   stream (counted, and the scan is cut there). A packet without a valid sensor time is checked
//!   by its azimuth gap instead: the step between its own firing groups says how far a packet turns.
//! - **Reordered packets**: a packet older than the previous one is counted; a reordered packet
//!   that fills a gap un-counts one lost packet. Its points join the scan in progress if they are
//!   not older than its start, and are dropped (and counted) otherwise. It does not take part in
//!   the split. A packet with the same sensor time as the previous one is a duplicate, dropped.
//! - **Bounds**: a scan holds at most [`ScanLimits::max_packets`] packets; past that it is
//!   emitted as incomplete (a sensor whose azimuth never crosses the split cannot grow memory).
//! - **The stream's totals** ([`ScanAssembler::flush`]): the packets seen are kept as one bit per
//!   packet slot of sensor time over the last 65,536 slots (84 s of an RS-LiDAR-16; 16 kB), so
//!   that a packet seen twice within that is a duplicate (dropped, its points not taken twice), and
//!   at the end of the stream the lost packets are the empty slots within the span — holes up to
//!   [`MAX_GAP_NS`] long; longer ones are stream breaks — whatever order the packets came in within
//!   the window. Older slots are settled into those counts as the window moves on, so a daemon's
//!   stream of weeks holds no more than a minute's. (While the stream runs, the counters are the
//!   running estimates above.)

use super::{PacketInfo, PacketPoint};
use crate::msg::{Scan, ScanPoint};
use crate::time::Stamp;

/// A gap in sensor time longer than this (1 s) is a break in the stream, not lost packets.
pub const MAX_GAP_NS: u64 = 1_000_000_000;

/// Totals over the whole stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct ScanCounts {
    pub packets: u64,
    pub scans: u64,
    pub incomplete_scans: u64,
    pub lost_packets: u64,
    pub reordered_packets: u64,
    /// Reordered packets older than the scan in progress: their scan was already out.
    pub late_packets_dropped: u64,
    pub duplicate_packets: u64,
    /// Sensor-time gaps over [`MAX_GAP_NS`] or backwards jumps beyond it.
    pub stream_breaks: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ScanLimits {
    pub max_packets: u32,
}

impl Default for ScanLimits {
    fn default() -> Self {
        // 2 s of the busiest stream here (RS-LiDAR-16 dual return at 1200 rpm: ~1500 packets/s)
        ScanLimits { max_packets: 3000 }
    }
}

/// The scan in progress.
#[derive(Debug)]
struct Building {
    scan: Scan,
    /// Sensor time (ns) of the scan's first point, or, in receive-clock mode, its stamp.
    t0_ns: u64,
    /// Times come from the sensor clock (else from receive stamps).
    sensor_clock: bool,
    /// Receive-clock stamp minus sensor time, at the scan's first packet.
    stamp_minus_sensor_ns: i128,
    last_offset_ns: u32,
}

#[derive(Debug)]
pub struct ScanAssembler {
    split_cdeg: i32,
    limits: ScanLimits,
    current: Option<Building>,
    prev_block_az: Option<i32>,
    /// Sensor time and duration of the newest packet so far.
    prev_time: Option<(u64, u32, Option<u64>)>,
    counts: ScanCounts,
    ledger: Ledger,
}

/// Packet slots the ledger keeps bit by bit behind the newest one (64 per word): 84 s of an
/// RS-LiDAR-16 at 781 packets/s, 44 s of the dual-return stream.
const LEDGER_WORDS: i64 = 1024;

/// One bit per packet slot of sensor time: which packets the stream has carried, for the last
/// [`LEDGER_WORDS`] words; older words are settled into the counts of lost packets and breaks, so
/// the ledger's memory is bounded however long the stream runs.
#[derive(Debug, Default)]
struct Ledger {
    /// First packet's sensor time, the packet duration and the clock's period.
    origin: Option<(u64, u32, Option<u64>)>,
    words: std::collections::BTreeMap<i64, u64>,
    /// Words below this one are settled (none until the window first moves).
    floor: Option<i64>,
    settled: Holes,
}

/// Lost packets and breaks counted over slots in order, and the last marked slot so far.
#[derive(Debug, Default, Clone, Copy)]
struct Holes {
    lost: u64,
    breaks: u64,
    last: Option<i64>,
}

impl Holes {
    /// Counts one word's marked slots, continuing from the slots before it.
    fn add_word(&mut self, w: i64, bits: u64, max_gap_slots: u64) {
        let mut b = bits;
        while b != 0 {
            let slot = w * 64 + i64::from(b.trailing_zeros());
            b &= b - 1;
            if let Some(prev) = self.last {
                let hole = u64::try_from(slot - prev - 1).unwrap_or(0);
                if hole > max_gap_slots { self.breaks += 1 } else { self.lost += hole }
            }
            self.last = Some(slot);
        }
    }
}

impl Ledger {
    /// Marks the slot of a packet at sensor time `t`; false if it was marked already (a duplicate).
    /// A packet older than the window cannot be told from a duplicate: it is taken (and its slot
    /// stays counted as lost); one older by more than a break is the stream jumping back — a new
    /// stretch of it, counted as a break.
    fn mark(&mut self, t: u64, duration_ns: u32, period: Option<u64>) -> bool {
        let (t0, d, p) = *self.origin.get_or_insert((t, duration_ns.max(1), period));
        let max_gap_slots = MAX_GAP_NS / u64::from(d);
        let delta = time_delta(t, t0, p);
        let slot = (delta + i128::from(d) / 2).div_euclid(i128::from(d));
        let Ok(slot) = i64::try_from(slot) else { return true };
        let w = slot.div_euclid(64);
        if let Some(floor) = self.floor
            && w < floor
        {
            if u64::try_from((floor * 64).saturating_sub(slot)).unwrap_or(u64::MAX) <= max_gap_slots {
                return true;
            }
            self.settle_below(i64::MAX, max_gap_slots);
            if self.settled.last.take().is_some() {
                self.settled.breaks += 1;
            }
            self.floor = None;
        }
        let word = self.words.entry(w).or_default();
        let bit = 1u64 << slot.rem_euclid(64);
        let fresh = *word & bit == 0;
        *word |= bit;
        if let Some((&top, _)) = self.words.last_key_value()
            && top - LEDGER_WORDS > self.floor.unwrap_or(i64::MIN)
        {
            self.settle_below(top - LEDGER_WORDS, max_gap_slots);
            self.floor = Some(top - LEDGER_WORDS);
        }
        fresh
    }

    /// Settles the words below `w`, in order.
    fn settle_below(&mut self, w: i64, max_gap_slots: u64) {
        while let Some(e) = self.words.first_entry()
            && *e.key() < w
        {
            let (k, bits) = e.remove_entry();
            self.settled.add_word(k, bits, max_gap_slots);
        }
    }

    /// (lost packets, stream breaks): the empty slots between marked ones, holes longer than
    /// [`MAX_GAP_NS`] counted as breaks instead.
    fn holes(&self) -> Option<(u64, u64)> {
        let (_, d, _) = self.origin?;
        let max_gap_slots = MAX_GAP_NS / u64::from(d);
        let mut h = self.settled;
        for (&w, &bits) in &self.words {
            h.add_word(w, bits, max_gap_slots);
        }
        Some((h.lost, h.breaks))
    }
}

/// The signed sensor-time difference `t − prev`, wrapping with the clock's period.
fn time_delta(t: u64, prev: u64, period: Option<u64>) -> i128 {
    let d = i128::from(t) - i128::from(prev);
    match period {
        Some(p) if p > 0 => {
            let p = i128::from(p);
            let d = d.rem_euclid(p);
            if d > p / 2 { d - p } else { d }
        }
        _ => d,
    }
}

/// Packets missing between a block at `prev_cdeg` and a packet with these block azimuths, from
/// the azimuth gap: the packet's own step between firing groups tells how far one packet turns.
fn lost_by_azimuth(prev_cdeg: i32, az: &[u16; 12]) -> u32 {
    let wrap = |d: i32| d.rem_euclid(36_000);
    let (first, last) = (i32::from(az[0]), i32::from(az[11]));
    let groups = 1 + az.windows(2).filter(|w| w[0] != w[1]).count() as i32;
    if groups < 2 {
        return 0;
    }
    let step = wrap(last - first) / (groups - 1);
    let gap = wrap(first - prev_cdeg);
    if step == 0 || gap > 18_000 {
        return 0;
    }
    let per_packet = step * groups;
    u32::try_from((gap - step + per_packet / 2).max(0) / per_packet).unwrap_or(0)
}

impl ScanAssembler {
    pub fn new(split_azimuth_cdeg: u16, limits: ScanLimits) -> ScanAssembler {
        ScanAssembler {
            split_cdeg: i32::from(split_azimuth_cdeg % 36_000),
            limits,
            current: None,
            prev_block_az: None,
            prev_time: None,
            counts: ScanCounts::default(),
            ledger: Ledger::default(),
        }
    }

    pub fn counts(&self) -> ScanCounts {
        self.counts
    }

    /// Adds one decoded packet (its info and the points the decoder appended for it), received at
    /// `stamp`. Returns the scan it completed, if any.
    pub fn push(&mut self, info: &PacketInfo, points: &[PacketPoint], stamp: Stamp) -> Option<Scan> {
        self.counts.packets += 1;
        if let Some(t) = info.sensor_time_ns
            && !self.ledger.mark(t, info.duration_ns, info.sensor_clock_period_ns)
        {
            self.counts.duplicate_packets += 1;
            return None;
        }
        let mut finished = None;
        let mut lost = 0u32;
        if let (Some(t), Some((prev, prev_duration, period))) = (info.sensor_time_ns, self.prev_time) {
            let d = time_delta(t, prev, period);
            if d == 0 {
                self.counts.duplicate_packets += 1;
                return None;
            }
            if d.unsigned_abs() > u128::from(MAX_GAP_NS) {
                self.counts.stream_breaks += 1;
                finished = self.finish(false);
                self.prev_block_az = None;
            } else if d < 0 {
                return self.push_reordered(info, points, stamp);
            } else {
                let duration = i128::from(prev_duration.max(1));
                if d * 2 > duration * 3 {
                    lost = u32::try_from((d + duration / 2) / duration - 1).unwrap_or(u32::MAX);
                }
            }
        }
        match info.sensor_time_ns {
            Some(t) => self.prev_time = Some((t, info.duration_ns, info.sensor_clock_period_ns)),
            None => lost = self.prev_block_az.map_or(0, |prev| lost_by_azimuth(prev, &info.block_azimuths_cdeg)),
        }
        self.counts.lost_packets += u64::from(lost);

        // where (if anywhere) this packet crosses the split azimuth
        let mut split_block = None;
        for (b, &a) in info.block_azimuths_cdeg.iter().enumerate() {
            let a = i32::from(a);
            if let Some(mut p) = self.prev_block_az {
                if a < p {
                    p -= 36_000;
                }
                if split_block.is_none() && p < self.split_cdeg && self.split_cdeg <= a {
                    split_block = Some(b as u8);
                }
            }
            self.prev_block_az = Some(a);
        }

        let (before, after) = match split_block {
            Some(b) => {
                let cut = points.partition_point(|p| p.block < b);
                (points.get(..cut).unwrap_or(&[]), points.get(cut..).unwrap_or(&[]))
            }
            None => (points, &[][..]),
        };
        if let Some(cur) = self.current.as_mut() {
            cur.scan.lost_packets = cur.scan.lost_packets.saturating_add(lost);
        }
        if self.current.is_none() && !before.is_empty() {
            self.current = Some(self.start(info, before, stamp, false));
        }
        if split_block != Some(0)
            && let Some(cur) = self.current.as_mut()
        {
            Self::append(cur, info, before, stamp);
        }
        if split_block.is_some() {
            let done = self.finish(true);
            finished = finished.or(done);
            let mut b = self.start(info, after, stamp, true);
            Self::append(&mut b, info, after, stamp);
            self.current = Some(b);
        }
        if self.current.as_ref().is_some_and(|c| c.scan.packets >= self.limits.max_packets) {
            let done = self.finish(false);
            finished = finished.or(done);
        }
        finished
    }

    /// Emits the scan in progress (at the end of a stream), and sets the stream's lost packets and
    /// breaks from the packets it carried (see the module docs).
    pub fn flush(&mut self) -> Option<Scan> {
        if let Some((lost, breaks)) = self.ledger.holes() {
            self.counts.lost_packets = lost;
            self.counts.stream_breaks = breaks;
        }
        self.finish(false)
    }

    fn push_reordered(&mut self, info: &PacketInfo, points: &[PacketPoint], stamp: Stamp) -> Option<Scan> {
        self.counts.reordered_packets += 1;
        if self.counts.lost_packets > 0 {
            self.counts.lost_packets -= 1;
        }
        let Some(cur) = self.current.as_mut() else {
            self.counts.late_packets_dropped += 1;
            return None;
        };
        cur.scan.reordered_packets += 1;
        cur.scan.lost_packets = cur.scan.lost_packets.saturating_sub(1);
        let first = points.iter().map(|p| p.time_offset_ns).min().unwrap_or(0);
        let t = info.sensor_time_ns.unwrap_or(0).saturating_add(u64::from(first));
        if !cur.sensor_clock || t < cur.t0_ns {
            self.counts.late_packets_dropped += 1;
            return None;
        }
        Self::append(cur, info, points, stamp);
        None
    }

    fn start(&self, info: &PacketInfo, points: &[PacketPoint], stamp: Stamp, at_split: bool) -> Building {
        let first = points.iter().map(|p| p.time_offset_ns).min().unwrap_or(0);
        let packet_start_stamp = stamp.0.saturating_sub(u64::from(info.duration_ns));
        let first_stamp = packet_start_stamp.saturating_add(u64::from(first));
        let (t0_ns, sensor_clock, stamp_minus_sensor_ns) = match info.sensor_time_ns {
            Some(t) => (t.saturating_add(u64::from(first)), true, i128::from(packet_start_stamp) - i128::from(t)),
            None => (first_stamp, false, 0),
        };
        Building {
            scan: Scan {
                start: Stamp(first_stamp),
                end: Stamp(first_stamp),
                points: Vec::with_capacity(4096),
                sensor_start_ns: sensor_clock.then_some(t0_ns),
                complete: at_split,
                ..Scan::default()
            },
            t0_ns,
            sensor_clock,
            stamp_minus_sensor_ns,
            last_offset_ns: 0,
        }
    }

    fn append(cur: &mut Building, info: &PacketInfo, points: &[PacketPoint], stamp: Stamp) {
        // the packet's first firing relative to the scan's first point
        let packet_t0: i128 = match (cur.sensor_clock, info.sensor_time_ns) {
            (true, Some(t)) => time_delta(t, cur.t0_ns, info.sensor_clock_period_ns),
            _ => {
                let packet_start_stamp = i128::from(stamp.0.saturating_sub(u64::from(info.duration_ns)));
                let scan_start_stamp = if cur.sensor_clock {
                    i128::from(cur.t0_ns) + cur.stamp_minus_sensor_ns
                } else {
                    i128::from(cur.t0_ns)
                };
                packet_start_stamp - scan_start_stamp
            }
        };
        cur.scan.packets += 1;
        cur.scan.points.reserve(points.len());
        for p in points {
            let offset = (packet_t0 + i128::from(p.time_offset_ns)).clamp(0, i128::from(u32::MAX)) as u32;
            cur.last_offset_ns = cur.last_offset_ns.max(offset);
            cur.scan.points.push(ScanPoint {
                xyz_m: p.xyz_m,
                intensity: p.intensity,
                ring: p.ring,
                time_offset_ns: offset,
            });
        }
        cur.scan.end = cur.scan.start.saturating_add(std::time::Duration::from_nanos(u64::from(cur.last_offset_ns)));
    }

    fn finish(&mut self, reached_split: bool) -> Option<Scan> {
        let mut b = self.current.take()?;
        b.scan.complete &= reached_split;
        self.counts.scans += 1;
        if !b.scan.complete {
            self.counts.incomplete_scans += 1;
        }
        Some(b.scan)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A packet of 12 blocks from `az0` in steps of `step`, one point per block.
    fn packet(t_us: u64, az0: u32, step: u32) -> (PacketInfo, Vec<PacketPoint>) {
        let mut az = [0u16; 12];
        let mut pts = Vec::new();
        for (b, a) in az.iter_mut().enumerate() {
            *a = ((az0 + step * b as u32) % 36_000) as u16;
            pts.push(PacketPoint { block: b as u8, time_offset_ns: 111_000 * b as u32, ..PacketPoint::default() });
        }
        let info = PacketInfo {
            sensor_time_ns: Some(t_us * 1000),
            sensor_clock_period_ns: None,
            block_azimuths_cdeg: az,
            duration_ns: 1_332_000,
            dual_return: false,
            out_of_range: 0,
            duplicate_returns: 0,
            factory_byte: None,
        };
        (info, pts)
    }

    #[test]
    fn a_revolution_splits_at_the_block_that_crosses_zero() {
        let mut asm = ScanAssembler::new(0, ScanLimits::default());
        let mut scans = Vec::new();
        // 480 cdeg per packet, 75 packets a turn, starting at 300°
        for i in 0..200u64 {
            let (info, pts) = packet(1_000_000 + 1332 * i, (30_000 + 480 * i as u32) % 36_000, 40);
            if let Some(s) = asm.push(&info, &pts, Stamp((1332 * i + 2000) * 1000)) {
                scans.push(s);
            }
        }
        assert_eq!(scans.len(), 3, "splits in packets 12, 87 and 162");
        assert!(!scans[0].complete && scans[1].complete && scans[2].complete);
        assert_eq!(scans[1].points.len(), 75 * 12);
        assert_eq!(scans[1].lost_packets, 0);
        let last = scans[1].points.last().unwrap().time_offset_ns;
        assert!((99_000_000..=100_000_000).contains(&last), "{last}");
        assert_eq!(scans[1].end.0 - scans[1].start.0, u64::from(last));
    }

    #[test]
    fn gaps_count_lost_packets_and_a_late_packet_is_counted_and_merged() {
        let mut asm = ScanAssembler::new(0, ScanLimits::default());
        let (a, pa) = packet(1_000, 100, 40);
        let (c, pc) = packet(1_000 + 3 * 1332, 100 + 3 * 480, 40);
        let (b, pb) = packet(1_000 + 1332, 100 + 480, 40);
        asm.push(&a, &pa, Stamp(1));
        asm.push(&c, &pc, Stamp(2));
        assert_eq!(asm.counts().lost_packets, 2);
        asm.push(&b, &pb, Stamp(3));
        let n = asm.counts();
        assert_eq!((n.lost_packets, n.reordered_packets, n.late_packets_dropped), (1, 1, 0));
        let s = asm.flush().unwrap();
        assert_eq!(s.points.len(), 36);
        assert_eq!((s.lost_packets, s.reordered_packets), (1, 1));
        asm.push(&a, &pa, Stamp(4));
        assert_eq!(asm.counts().duplicate_packets, 1, "a again, after its scan is out: the same packet twice");
        assert_eq!(asm.counts().late_packets_dropped, 0);
    }

    #[test]
    fn a_packet_that_never_crosses_the_split_cannot_grow_a_scan_without_bound() {
        let mut asm = ScanAssembler::new(0, ScanLimits { max_packets: 10 });
        let mut out = 0;
        for i in 0..35u64 {
            let (info, pts) = packet(1_000 + 1332 * i, 5_000, 0);
            out += usize::from(asm.push(&info, &pts, Stamp(i)).is_some());
        }
        assert_eq!(out, 3);
        assert_eq!(asm.counts().incomplete_scans, 3);
    }

    #[test]
    fn without_sensor_time_lost_packets_show_in_the_azimuth_gap() {
        let az = |a0: u16, step: u16, paired: bool| -> [u16; 12] {
            std::array::from_fn(|b| (a0 + step * if paired { b as u16 / 2 } else { b as u16 }) % 36_000)
        };
        assert_eq!(lost_by_azimuth(35_960, &az(0, 40, false)), 0);
        assert_eq!(lost_by_azimuth(35_960, &az(480, 40, false)), 1);
        assert_eq!(lost_by_azimuth(35_960, &az(3 * 480, 40, false)), 3);
        assert_eq!(lost_by_azimuth(200, &az(240, 40, true)), 0, "pairs: 6 groups a packet");
        assert_eq!(lost_by_azimuth(200, &az(240 + 2 * 240, 40, true)), 2);
        assert_eq!(lost_by_azimuth(100, &[100; 12]), 0, "a standing sensor");
        let mut asm = ScanAssembler::new(0, ScanLimits::default());
        for (i, a0) in [1000u16, 1480, 2440].into_iter().enumerate() {
            let (mut info, pts) = packet(0, u32::from(a0), 40);
            info.sensor_time_ns = None;
            asm.push(&info, &pts, Stamp(i as u64 * 1_332_000));
        }
        assert_eq!(asm.counts().lost_packets, 1);
    }

    #[test]
    fn a_long_gap_breaks_the_stream_and_the_hour_wrap_does_not() {
        let mut asm = ScanAssembler::new(0, ScanLimits::default());
        let (a, pa) = packet(1_000, 100, 40);
        let (b, pb) = packet(5_000_000, 580, 40);
        asm.push(&a, &pa, Stamp(1));
        assert!(asm.push(&b, &pb, Stamp(2)).is_some());
        assert_eq!(asm.counts().stream_breaks, 1);
        assert_eq!(time_delta(5, 3_600_000_000_000 - 5, Some(3_600_000_000_000)), 10);
    }

    #[test]
    fn the_ledger_of_an_hour_holds_a_minute_and_still_counts_every_hole() {
        // 1332 µs packets (750/s) for 66 minutes: every 1000th lost, every 5000th sent twice, and
        // halfway the sensor's clock jumps back an hour (a new stretch of the stream)
        let d = 1_332_000u64;
        let mut ledger = Ledger::default();
        let (mut duplicates, mut lost, mut most_words) = (0, 0, 0);
        for i in 0..3_000_000u64 {
            let t = if i < 1_500_000 { 4_000_000_000_000 + i * d } else { 1_000_000_000 + (i - 1_500_000) * d };
            if i % 1000 == 999 {
                lost += 1;
                continue;
            }
            assert!(ledger.mark(t, d as u32, None), "packet {i} taken for a duplicate");
            if i % 5000 == 0 && !ledger.mark(t, d as u32, None) {
                duplicates += 1;
            }
            most_words = most_words.max(ledger.words.len());
        }
        assert_eq!(duplicates, 600);
        assert!(most_words <= LEDGER_WORDS as usize + 1, "{most_words} words");
        // the packets skipped last in each stretch are no hole between two packets
        assert_eq!(ledger.holes(), Some((lost - 2, 1)));
    }

    #[test]
    fn a_shuffled_and_duplicated_stream_loses_nothing_and_takes_each_packet_once() {
        let packets: Vec<(PacketInfo, Vec<PacketPoint>)> =
            (0..300u64).map(|i| packet(1_000_000 + 1332 * i, ((480 * i) % 36_000) as u32, 40)).collect();
        // every packet twice, far apart, in a shuffled order (a fixed permutation)
        let mut order: Vec<usize> = (0..600).map(|k| (k * 7919) % 300).collect();
        order.extend((0..300).rev());
        let mut asm = ScanAssembler::new(0, ScanLimits::default());
        let mut points = 0;
        for &i in order.iter().take(600) {
            let (info, pts) = &packets[i];
            if let Some(s) = asm.push(info, pts, Stamp(i as u64)) {
                points += s.points.len();
            }
        }
        points += asm.flush().map_or(0, |s| s.points.len());
        let c = asm.counts();
        assert_eq!((c.lost_packets, c.stream_breaks), (0, 0), "{c:?}");
        assert_eq!(c.duplicate_packets, 300, "{c:?}");
        assert!(points <= 300 * 12, "a packet's points taken twice: {points}");
        // a hole of two packets is two lost; a pause of two seconds is a break
        let mut asm = ScanAssembler::new(0, ScanLimits::default());
        for t in [0u64, 1, 2, 5, 6, 2000, 2001] {
            let (info, pts) = packet(1_000_000 + 1332 * t, 0, 40);
            asm.push(&info, &pts, Stamp(t));
        }
        asm.flush();
        assert_eq!((asm.counts().lost_packets, asm.counts().stream_breaks), (2, 1));
    }
}
