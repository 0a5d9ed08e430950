//! The receiver twin: as hard on the navigation as an orchard is (RTK fixed at 1–1.5 cm in the open;
//! float, DGPS and single with decimetres to metres of error under a net; slow to refix; wrong
//! fixes; a drifting INS heading), on time like a serial receiver, and decoded by the vehicle's own
//! decoder into exactly what the twin says it sent.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use nalgebra::Vector3;
use orchard_nav::gnss::sim::Solution;
use orchard_nav::gnss::{GnssConfig, GnssDecoder, Message, Sentence};
use orchard_nav::msg::{FixQuality, GnssFix};
use orchard_nav::sim::gnss::{EpochOutput, ReceiverOptions, ReceiverTwin};
use orchard_nav::sim::scenario::{GnssFormat, GnssSimSpec, NetSpec, Scenario};
use orchard_nav::sim::vehicle::Pose3;
use orchard_nav::sim::world::{Sky, World};
use orchard_nav::time::Stamp;

const ANTENNA_M: [f64; 3] = [-0.2, 0.0, 1.3];

/// The default orchard with a net over lane 2 (between rows 2 and 3) from x = 30 to 60 m.
pub(crate) fn netted() -> Scenario {
    let mut s = Scenario::default();
    s.nets.push(NetSpec {
        outline_m: vec![[30.0, -10.5], [60.0, -10.5], [60.0, -7.0], [30.0, -7.0]],
        height_m: 3.5,
        hit_probability: 0.03,
    });
    s
}

/// Driving along a lane's centre line at `speed_mps` from `x0_m`, on the ground, level.
pub(crate) fn drive(world: &World, lane: usize, x0_m: f64, speed_mps: f64) -> impl Fn(Stamp) -> Pose3 + '_ {
    let y = world.lanes_y_m[lane];
    move |t| {
        let x = x0_m + speed_mps * t.as_secs_f64();
        Pose3 {
            stamp: t,
            position: Vector3::new(x, y, world.ground.height_at(x, y)),
            roll_rad: 0.0,
            pitch_rad: 0.0,
            yaw_rad: 0.0,
        }
    }
}

fn run(
    spec: &GnssSimSpec,
    seed: u64,
    world: &World,
    seconds: f64,
    pose_at: &dyn Fn(Stamp) -> Pose3,
) -> Vec<EpochOutput> {
    let mut twin = ReceiverTwin::new(spec, ANTENNA_M, seed, Scenario::default().start_unix_s).unwrap();
    let mut out = Vec::new();
    twin.run_until(world, Stamp::from_secs_f64(seconds), pose_at, &mut |e| out.push(e.clone())).unwrap();
    out
}

fn horizontal(e: &EpochOutput) -> f64 {
    e.error_m[0].hypot(e.error_m[1])
}

fn rms(values: impl Iterator<Item = f64>) -> f64 {
    let (n, sum2) = values.fold((0usize, 0.0), |(n, s), v| (n + 1, s + v * v));
    (sum2 / n as f64).sqrt()
}

/// Decodes every epoch's bytes at its receive stamp, as the serial reader would.
fn decode(epochs: &[EpochOutput]) -> (Vec<GnssFix>, GnssDecoder) {
    let mut d = GnssDecoder::new(&GnssConfig::default());
    let mut fixes = Vec::new();
    for e in epochs {
        d.feed_fixes(e.stamp, &e.bytes, &mut |f| fixes.push(f));
    }
    d.flush(epochs.last().unwrap().stamp, &mut |_| {}, &mut |f| fixes.push(f));
    (fixes, d)
}

fn spec(format: GnssFormat) -> GnssSimSpec {
    GnssSimSpec { format, ..GnssSimSpec::default() }
}

#[test]
fn in_the_open_the_receiver_stays_rtk_fixed_with_a_horizontal_sigma_of_1_to_1_5_cm() {
    let world = World::build(&Scenario::default()).unwrap();
    let epochs = run(&GnssSimSpec::default(), 3, &world, 600.0, &drive(&world, 1, -5.0, 0.15));
    assert_eq!(epochs.len(), 6001);
    assert!(epochs.iter().all(|e| e.sky == Sky::Open && e.quality == FixQuality::RtkFixed && !e.wrong_fix));
    let sigma_h = rms(epochs.iter().map(horizontal));
    assert!((0.010..=0.015).contains(&sigma_h), "horizontal σ {sigma_h} m");
    let sigma_up = rms(epochs.iter().map(|e| e.error_up_m));
    assert!((0.015..=0.025).contains(&sigma_up), "vertical σ {sigma_up} m");
    assert!(epochs.iter().all(|e| horizontal(e) < 0.07), "an open-sky fix 5σ off");
    // RTK errors are correlated in time, not white at 10 Hz: consecutive errors are alike
    let e: Vec<f64> = epochs.iter().map(|e| e.error_m[0]).collect();
    let lag1 = e.windows(2).map(|w| w[0] * w[1]).sum::<f64>() / e.iter().map(|v| v * v).sum::<f64>();
    assert!((0.4..0.9).contains(&lag1), "lag-1 autocorrelation {lag1}");
    // and the receiver reports the σ it has
    let reported = rms(epochs.iter().map(|e| e.reported_sigma_m[0].hypot(e.reported_sigma_m[1])));
    assert!((reported - 0.012).abs() < 0.002, "{reported}");
}

/// The epochs of a drive through the net of [`netted`], with the times the antenna entered and left
/// it (first and last epoch under it).
fn through_the_net(seed: u64, spec: &GnssSimSpec) -> (Vec<EpochOutput>, f64, f64) {
    let world = World::build(&netted()).unwrap();
    let epochs = run(spec, seed, &world, 190.0, &drive(&world, 2, 0.0, 0.5));
    let under: Vec<f64> = epochs.iter().filter(|e| e.sky == Sky::UnderNet).map(|e| e.epoch.as_secs_f64()).collect();
    let (first, last) = (under[0], *under.last().unwrap());
    // the antenna is 0.2 m behind the centre: in the net from x = 30 to 60 m
    assert!((first - 60.4).abs() < 0.11 && (last - 120.3).abs() < 0.11, "{first} {last}");
    (epochs, first, last)
}

#[test]
fn under_a_net_fixed_is_lost_within_the_loss_delay_then_float_dgps_and_single_with_errors_of_decimetres_to_metres() {
    let spec = GnssSimSpec::default();
    for seed in 1..=5 {
        let (epochs, entered, left) = through_the_net(seed, &spec);
        let under: Vec<&EpochOutput> = epochs.iter().filter(|e| e.sky == Sky::UnderNet).collect();
        let fixed_until = under
            .iter()
            .filter(|e| e.quality == FixQuality::RtkFixed)
            .map(|e| e.epoch.as_secs_f64())
            .fold(0.0, f64::max);
        assert!(fixed_until < entered + spec.loss_delay_s, "seed {seed}: fixed at {fixed_until} s under the net");
        let lost: Vec<&&EpochOutput> =
            under.iter().filter(|e| e.epoch.as_secs_f64() >= entered + spec.loss_delay_s).collect();
        assert!(lost.iter().all(|e| e.quality != FixQuality::RtkFixed));
        // the solution degrades in order as the time under cover grows
        let order: Vec<Solution> = lost.iter().map(|e| e.solution).fold(Vec::new(), |mut v, s| {
            if v.last() != Some(&s) {
                v.push(s);
            }
            v
        });
        assert_eq!(order, [Solution::RtkFloat, Solution::Dgps, Solution::Single], "seed {seed}");
        // decimetres at first, metres after a minute; never absurd
        let early = rms(lost.iter().take(30).map(|e| horizontal(e)));
        let late = rms(lost.iter().filter(|e| e.epoch.as_secs_f64() > left - 20.0).map(|e| horizontal(e)));
        assert!(early < 0.6, "seed {seed}: {early} m in the first 3 s");
        assert!((0.3..4.0).contains(&late), "seed {seed}: {late} m after 40 s under the net");
        assert!(lost.iter().all(|e| horizontal(e) < 8.0));
        assert!(lost.iter().any(|e| horizontal(e) > 0.5), "seed {seed}");
    }
}

#[test]
fn after_the_net_fixed_returns_only_after_reacquire_s_of_open_sky_and_the_error_snaps_back() {
    let spec = GnssSimSpec::default();
    for seed in 1..=5 {
        let (epochs, _, left) = through_the_net(seed, &spec);
        let exit = left + 0.1;
        let refixed = epochs
            .iter()
            .find(|e| e.epoch.as_secs_f64() > left && e.quality == FixQuality::RtkFixed)
            .map(|e| e.epoch.as_secs_f64())
            .unwrap();
        let waited = refixed - exit;
        assert!(waited >= spec.reacquire_s - 1e-6 && waited <= 1.5 * spec.reacquire_s + 0.1, "seed {seed}: {waited} s");
        // float soon after leaving, not single
        let after: Vec<&EpochOutput> =
            epochs.iter().filter(|e| e.epoch.as_secs_f64() >= exit + 1.0 && e.epoch.as_secs_f64() < refixed).collect();
        assert!(after.iter().all(|e| e.quality == FixQuality::RtkFloat), "seed {seed}");
        let back: Vec<&EpochOutput> = epochs.iter().filter(|e| e.epoch.as_secs_f64() >= refixed).collect();
        assert!(back.iter().all(|e| e.quality == FixQuality::RtkFixed && horizontal(e) < 0.07));
    }
}

#[test]
fn the_reported_sigma_is_centimetres_when_fixed_and_decimetres_to_metres_when_not() {
    let (epochs, _, _) = through_the_net(2, &GnssSimSpec::default());
    let h = |e: &EpochOutput| e.reported_sigma_m[0].hypot(e.reported_sigma_m[1]);
    for e in &epochs {
        match e.solution {
            Solution::RtkFixed => assert!(h(e) < 0.02, "{e:?}"),
            Solution::RtkFloat => assert!((0.1..2.0).contains(&h(e)), "{}", h(e)),
            Solution::Dgps | Solution::Single => assert!(h(e) > 0.2, "{}", h(e)),
        }
    }
    let single = epochs.iter().filter(|e| e.solution == Solution::Single).map(h).fold(0.0, f64::max);
    assert!(single > 0.6, "{single}");
}

#[test]
fn while_rtk_is_out_the_heading_drifts_and_in_the_open_its_noise_is_heading_sigma() {
    let spec = GnssSimSpec::default();
    let (epochs, entered, left) = through_the_net(4, &spec);
    let open: Vec<f64> =
        epochs.iter().filter(|e| e.epoch.as_secs_f64() < entered - 1.0).map(EpochOutput::heading_error_deg).collect();
    let sigma = rms(open.iter().copied());
    assert!((sigma - spec.heading_sigma_deg).abs() < 0.03, "{sigma}");
    // the bias after a minute out: 0.5–1.5 × 1.5°/min, plus noise
    let late: Vec<f64> = epochs
        .iter()
        .filter(|e| (left - 5.0..=left).contains(&e.epoch.as_secs_f64()))
        .map(EpochOutput::heading_error_deg)
        .collect();
    let bias = late.iter().sum::<f64>() / late.len() as f64;
    let minutes = (left - entered) / 60.0;
    assert!(
        bias.abs() > 0.4 * spec.heading_drift_deg_per_min * minutes
            && bias.abs() < 2.0 * spec.heading_drift_deg_per_min * minutes,
        "{bias}° after {minutes} min"
    );
    // and it converges back once fixed
    let end: Vec<f64> = epochs.iter().rev().take(100).map(EpochOutput::heading_error_deg).collect();
    assert!((end.iter().sum::<f64>() / 100.0).abs() < 0.1);
}

#[test]
fn wrong_fixes_say_rtk_fixed_with_half_to_one_metre_of_error_and_a_centimetre_sigma() {
    let world = World::build(&Scenario::default()).unwrap();
    let spec = GnssSimSpec { wrong_fix_per_min: 2.0, wrong_fix_duration_s: 6.0, ..GnssSimSpec::default() };
    let epochs = run(&spec, 11, &world, 600.0, &drive(&world, 1, -5.0, 0.15));
    let wrong: Vec<&EpochOutput> = epochs.iter().filter(|e| e.wrong_fix).collect();
    let events = epochs.windows(2).filter(|w| !w[0].wrong_fix && w[1].wrong_fix).count();
    // ~2 a minute over the ~8.5 minutes of lane beside the rows (Poisson: generous)
    assert!((6..=30).contains(&events), "{events} wrong fixes");
    for e in &wrong {
        assert_eq!(e.quality, FixQuality::RtkFixed);
        assert!((0.45..1.08).contains(&horizontal(e)), "{}", horizontal(e));
        assert!(e.reported_sigma_m[0].hypot(e.reported_sigma_m[1]) < 0.02);
    }
    // each lasts its duration, then the receiver notices: float, and fixed again within 3 s
    let ends: Vec<usize> = (1..epochs.len()).filter(|&i| epochs[i - 1].wrong_fix && !epochs[i].wrong_fix).collect();
    for &i in &ends {
        assert_eq!(epochs[i].quality, FixQuality::RtkFloat);
        assert!(epochs[i..].iter().take(31).any(|e| e.quality == FixQuality::RtkFixed && !e.wrong_fix));
    }
    // and none outside the rows
    let outside = run(&spec, 11, &world, 300.0, &|t| Pose3 {
        position: Vector3::new(-20.0, 20.0, 0.0),
        ..drive(&world, 1, 0.0, 0.0)(t)
    });
    assert!(outside.iter().all(|e| !e.wrong_fix && e.quality == FixQuality::RtkFixed));
}

#[test]
fn near_the_canopy_fixed_is_lost_only_when_configured() {
    let world = World::build(&Scenario::default()).unwrap();
    // 0.35 m from the canopy of row 1: within the 0.4 m margin
    let beside = |t: Stamp| {
        let y = world.rows_y_m[1] + world.canopy_radius_m + 0.35;
        Pose3 { position: Vector3::new(20.0 + 0.1 * t.as_secs_f64(), y, 0.0), ..drive(&world, 0, 0.0, 0.0)(t) }
    };
    let calm = run(&GnssSimSpec::default(), 5, &world, 120.0, &beside);
    assert!(calm.iter().all(|e| e.sky == Sky::NearCanopy && e.quality == FixQuality::RtkFixed));
    let lossy = GnssSimSpec { canopy_loss_per_s: 0.2, ..GnssSimSpec::default() };
    let epochs = run(&lossy, 5, &world, 120.0, &beside);
    let lost_at = epochs.iter().position(|e| e.quality != FixQuality::RtkFixed).unwrap();
    assert!(lost_at < 600, "{lost_at}");
    // float is the best it gets there, and it never refixes beside the canopy
    assert!(epochs[lost_at..].iter().all(|e| e.quality == FixQuality::RtkFloat));
}

#[test]
fn the_lever_arm_moves_the_reported_position_when_the_vehicle_tilts() {
    let world = World::build(&Scenario::default()).unwrap();
    let exact = GnssSimSpec { rtk_sigma_m: 0.0, rtk_vertical_sigma_m: 0.0, ..spec(GnssFormat::Novatel) };
    let lane_y = world.lanes_y_m[0];
    let position = |roll_rad: f64, pitch_rad: f64| {
        let pose = move |t: Stamp| Pose3 {
            stamp: t,
            position: Vector3::new(20.0, lane_y, 0.0),
            roll_rad,
            pitch_rad,
            yaw_rad: 0.0,
        };
        let epochs = run(&exact, 1, &world, 0.5, &pose);
        let (fixes, _) = decode(&epochs);
        let p = fixes.last().unwrap().position.unwrap();
        let xy = world.frame.geo_to_odom(p).unwrap();
        (xy, fixes.last().unwrap().height_m.unwrap())
    };
    let (level, h_level) = position(0.0, 0.0);
    // the antenna sits 0.2 m behind the origin, 1.3 m up
    assert!((level.x - 19.8).abs() < 1e-3 && (level.y - lane_y).abs() < 1e-3, "{level}");
    // left side up 10°: the mast leans right (−y) by 1.3 sin 10° = 0.226 m, and down by 2 cm
    let (rolled, h_rolled) = position(10f64.to_radians(), 0.0);
    assert!(((rolled.y - level.y) + 1.3 * 10f64.to_radians().sin()).abs() < 2e-3, "{}", rolled.y - level.y);
    assert!(((h_level - h_rolled) - 1.3 * (1.0 - 10f64.to_radians().cos())).abs() < 2e-3);
    // nose up 10° (negative pitch): the mast leans back, and the antenna behind the origin rises
    let (pitched, _) = position(0.0, -10f64.to_radians());
    let a = -10f64.to_radians();
    let expected_x = 20.0 + (-0.2) * a.cos() + 1.3 * a.sin();
    assert!((pitched.x - expected_x).abs() < 2e-3, "{} vs {expected_x}", pitched.x);
}

#[test]
fn every_format_decodes_with_the_vehicle_decoder_into_the_epochs_the_twin_sent() {
    // (format, position resolution in degrees, height resolution, heading resolution)
    for (format, deg, height, heading) in [
        (GnssFormat::Nmea, 2e-9, 6e-5, 6e-4),
        (GnssFormat::Novatel, 1e-10, 6e-5, 1e-8),
        (GnssFormat::Fpd, 6e-8, 6e-3, 6e-4),
    ] {
        let (epochs, _, _) = through_the_net(6, &spec(format));
        let (fixes, decoder) = decode(&epochs);
        assert_eq!(decoder.counts.error_total(), 0, "{format:?}: {:?}", decoder.counts.errors);
        assert_eq!(decoder.counts.noise_bytes, 0);
        assert_eq!(fixes.len(), epochs.len(), "{format:?}: one fix per epoch");
        let start_ms = (Scenario::default().start_unix_s * 1000.0) as u64;
        for (f, e) in fixes.iter().zip(&epochs) {
            assert_eq!(f.stamp, e.stamp, "{format:?}: the fix completes with its epoch's last byte");
            assert_eq!(f.quality, e.quality, "{format:?} at {:?}", e.epoch);
            assert_eq!(f.time_of_day_ms, Some(((start_ms + e.epoch.as_nanos() / 1_000_000) % 86_400_000) as u32));
            let p = f.position.unwrap();
            assert!((p.lat_deg - e.reported_position.lat_deg).abs() <= deg, "{format:?}");
            assert!((p.lon_deg - e.reported_position.lon_deg).abs() <= deg, "{format:?}");
            assert!((f.height_m.unwrap() - e.reported_height_m).abs() <= height, "{format:?}");
            let dh = (f.heading_true_deg.unwrap() - e.reported_heading_deg + 540.0).rem_euclid(360.0) - 180.0;
            assert!(dh.abs() <= heading, "{format:?}: {dh}");
            assert!(f.heading_valid);
            if format != GnssFormat::Fpd {
                let sigma = e.reported_sigma_m[0].hypot(e.reported_sigma_m[1]);
                assert!((f.horizontal_sigma_m.unwrap() - sigma).abs() < 2e-4, "{format:?}");
            }
        }
        // the quality names of each format survive the decoder
        let seen: std::collections::BTreeSet<FixQuality> = fixes.iter().map(|f| f.quality).collect();
        let expected = match format {
            GnssFormat::Fpd => vec![FixQuality::Single, FixQuality::RtkFloat, FixQuality::RtkFixed],
            _ => vec![FixQuality::Single, FixQuality::Dgps, FixQuality::RtkFloat, FixQuality::RtkFixed],
        };
        assert_eq!(seen.into_iter().collect::<Vec<_>>(), expected, "{format:?}");
    }
}

#[test]
fn nmea_velocity_and_course_are_the_antenna_track() {
    let world = World::build(&Scenario::default()).unwrap();
    let epochs = run(&GnssSimSpec::default(), 8, &world, 30.0, &drive(&world, 1, 0.0, 0.8));
    let (fixes, _) = decode(&epochs);
    let bearing = Scenario::default().orchard.bearing_deg;
    for f in fixes.iter().skip(5) {
        assert!((f.speed_mps.unwrap() - 0.8).abs() < 0.05, "{:?}", f.speed_mps);
        let dc = (f.course_true_deg.unwrap() - bearing + 540.0).rem_euclid(360.0) - 180.0;
        assert!(dc.abs() < 5.0, "{dc}");
        // the heading of the vehicle along the rows is their bearing (meridian convergence aside)
        let dh = (f.heading_true_deg.unwrap() - bearing + 540.0).rem_euclid(360.0) - 180.0;
        assert!(dh.abs() < 1.0, "{dh}");
    }
}

fn sentences(bytes: &[u8]) -> Vec<Sentence> {
    let mut framer = orchard_nav::gnss::Framer::new(256, 512);
    let mut out = Vec::new();
    framer.feed(bytes, &mut |e| {
        if let orchard_nav::gnss::FrameEvent::Sentence { kind, text, .. } = e {
            out.push(orchard_nav::gnss::parse_sentence(kind, text).unwrap());
        }
    });
    out
}

#[test]
fn sentence_times_are_utc_of_start_plus_stamp_and_gps_time_is_18_s_ahead() {
    let world = World::build(&Scenario::default()).unwrap();
    // 2024-05-14 09:30:00 UTC = GPS week 2314, second 2·86400 + 34218
    let nmea = run(&GnssSimSpec::default(), 1, &world, 12.3, &drive(&world, 1, 0.0, 0.3));
    let last = sentences(&nmea.last().unwrap().bytes);
    let names: Vec<&str> = last.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(names, ["GGA", "RMC", "HDT", "GST", "VTG"]);
    let Message::Rmc(rmc) = &last[1].message else { panic!() };
    assert_eq!((rmc.time_of_day_ms, rmc.date, rmc.mode), (Some(34_212_300), Some((14, 5, 24)), Some('R')));
    let novatel = run(&spec(GnssFormat::Novatel), 1, &world, 12.3, &drive(&world, 1, 0.0, 0.3));
    let last = sentences(&novatel.last().unwrap().bytes);
    let Message::Novatel(orchard_nav::gnss::novatel::NovatelLog::BestPos(h, b)) = &last[0].message else { panic!() };
    assert_eq!((h.gps_week, h.gps_seconds, b.position_type.as_str()), (2314, 172_800.0 + 34_230.3, "NARROW_INT"));
    let fpd = run(&spec(GnssFormat::Fpd), 1, &world, 12.3, &drive(&world, 1, 0.0, 0.3));
    let Message::Fpd(f) = &sentences(&fpd.last().unwrap().bytes)[0].message else { panic!() };
    assert_eq!((f.gps_week, f.gps_seconds, f.status.as_str()), (2314, 172_800.0 + 34_230.3, "4B"));
}

#[test]
fn epochs_fall_on_whole_periods_and_arrive_after_the_latency_and_the_serial_time() {
    let world = World::build(&Scenario::default()).unwrap();
    let pose = drive(&world, 1, 0.0, 0.3);
    for rate_hz in [1.0, 10.0, 20.0] {
        let spec = GnssSimSpec { rate_hz, ..GnssSimSpec::default() };
        let epochs = run(&spec, 2, &world, 20.0, &pose);
        assert_eq!(epochs.len(), (20.0 * rate_hz) as usize + 1);
        for (k, e) in epochs.iter().enumerate() {
            assert_eq!(e.epoch.as_nanos(), (k as f64 * 1e9 / rate_hz).round() as u64);
            let on_line_ms = e.bytes.len() as f64 * 10.0 / 115.2;
            let delay_ms = (e.stamp.as_nanos() - e.epoch.as_nanos()) as f64 / 1e6;
            assert!(delay_ms >= 15.0 + on_line_ms - 1e-6 && delay_ms <= 20.0 + on_line_ms + 1e-6, "{delay_ms} ms");
        }
    }
    // NovAtel at 20 Hz over 38400 baud: 560 bytes take 146 ms, more than the 50 ms period; each
    // epoch waits for the line, and the stamps are spaced by the transmission time
    let slow = ReceiverOptions { baud: 38_400, ..ReceiverOptions::default() };
    let spec = GnssSimSpec { rate_hz: 20.0, ..spec(GnssFormat::Novatel) };
    let mut twin = ReceiverTwin::with_options(&spec, ANTENNA_M, 2, 1.7e9, slow).unwrap();
    let mut epochs = Vec::new();
    twin.run_until(&world, Stamp::from_secs_f64(2.0), &pose, &mut |e| epochs.push(e.clone())).unwrap();
    for w in epochs.windows(2) {
        let gap_s = (w[1].stamp.as_nanos() - w[0].stamp.as_nanos()) as f64 / 1e9;
        assert!((gap_s - w[1].bytes.len() as f64 * 10.0 / 38_400.0).abs() < 1e-6, "{gap_s}");
    }
}

#[test]
fn the_same_seed_gives_the_same_bytes_and_another_seed_other_bytes() {
    let world = World::build(&netted()).unwrap();
    let pose = drive(&world, 2, 20.0, 0.5);
    for format in [GnssFormat::Nmea, GnssFormat::Novatel, GnssFormat::Fpd] {
        let bytes = |seed| -> Vec<(Stamp, Vec<u8>)> {
            run(&spec(format), seed, &world, 40.0, &pose).into_iter().map(|e| (e.stamp, e.bytes)).collect()
        };
        assert_eq!(bytes(9), bytes(9), "{format:?}");
        assert_ne!(bytes(9), bytes(10), "{format:?}");
    }
}

#[test]
fn a_net_ahead_does_not_change_a_byte_before_the_antenna_reaches_it() {
    // one random stream per process, the same count drawn every epoch: what the net changes starts
    // where the net does
    let open = World::build(&Scenario::default()).unwrap();
    let netted = World::build(&netted()).unwrap();
    let a = run(&GnssSimSpec::default(), 4, &open, 100.0, &drive(&open, 2, 0.0, 0.5));
    let b = run(&GnssSimSpec::default(), 4, &netted, 100.0, &drive(&netted, 2, 0.0, 0.5));
    let first_net = b.iter().position(|e| e.sky == Sky::UnderNet).unwrap();
    assert!(first_net > 500);
    assert!(a[..first_net].iter().zip(&b[..first_net]).all(|(x, y)| x.bytes == y.bytes && x.stamp == y.stamp));
    assert_ne!(a[first_net + 50].bytes, b[first_net + 50].bytes);
}

#[test]
fn a_receiver_that_cannot_exist_is_refused() {
    assert!(ReceiverTwin::new(&GnssSimSpec { rate_hz: 0.0, ..GnssSimSpec::default() }, ANTENNA_M, 1, 1.7e9).is_err());
    let slow = ReceiverOptions { baud: 300, ..ReceiverOptions::default() };
    assert!(ReceiverTwin::with_options(&GnssSimSpec::default(), ANTENNA_M, 1, 1.7e9, slow).is_err());
}

/// The receiver's IMU on its own serial line: at 115200 baud every format carries its epochs and
/// the IMU at 50 Hz within 90 % of the line, and the line keeps up (the last byte leaves within a
/// tenth of a second of the time it is asked for); at 9600 baud the same load is refused.
#[test]
fn the_line_carries_the_receivers_imu_at_115200_baud_and_refuses_it_at_9600() {
    use orchard_nav::sim::gnss::ReceiverEvent;
    use orchard_nav::sim::imu::ImuTwin;
    let world = World::build(&Scenario::default()).unwrap();
    let pose_at = drive(&world, 1, 10.0, 0.3);
    for format in [GnssFormat::Nmea, GnssFormat::Novatel, GnssFormat::Fpd, GnssFormat::Chc] {
        let mut s = Scenario::default();
        s.gnss.format = format;
        let imu = || ImuTwin::new(&s.imu, &world, s.vehicle.imu_position(), 4).unwrap();
        let mut twin = ReceiverTwin::new(&s.gnss, ANTENNA_M, 3, s.start_unix_s).unwrap();
        twin.attach_imu(imu(), s.imu.output_hz, s.imu.axes, 3).unwrap();
        let (bytes_per_s, capacity) = twin.line_load(s.imu.output_hz);
        println!(
            "{format:?}: {:.0} B/s of {capacity:.0} ({:.0} %) with the IMU at {} Hz",
            bytes_per_s,
            100.0 * bytes_per_s / capacity,
            s.imu.output_hz
        );
        assert!(bytes_per_s < 0.9 * capacity, "{format:?}");
        let (mut sent, mut last, mut imu_lines) = (0usize, Stamp::ZERO, 0usize);
        twin.run_line_until(&world, Stamp::from_secs_f64(10.0), &pose_at, &mut |e| {
            if let ReceiverEvent::Bytes { stamp, bytes } = e {
                sent += bytes.len();
                last = last.max(stamp);
                imu_lines += bytes.windows(6).filter(|w| *w == b"$GTIMU" || *w == b"$GPCHC").count();
            }
        })
        .unwrap();
        assert!((sent as f64) < 10.0 * 0.9 * capacity, "{format:?}: {sent} bytes in 10 s");
        assert!(last.as_secs_f64() < 10.1, "{format:?}: the line fell behind, last byte at {last:?}");
        assert!((480..=501).contains(&imu_lines), "{format:?}: {imu_lines} IMU sentences in 10 s");
        let mut slow = s.gnss.clone();
        slow.baud = 9600;
        let mut twin = ReceiverTwin::new(&slow, ANTENNA_M, 3, s.start_unix_s).unwrap();
        let refused = twin.attach_imu(imu(), s.imu.output_hz, s.imu.axes, 3).unwrap_err().to_string();
        assert!(refused.contains("9600"), "{format:?}: {refused}");
    }
}
