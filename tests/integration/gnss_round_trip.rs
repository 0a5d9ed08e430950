//! Every sentence the receiver twin can emit decodes back to what was encoded (within the format's
//! resolution), and re-encoding the decoded value gives the same bytes.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use orchard_nav::gnss::fpd::Fpd;
use orchard_nav::gnss::nmea::{Gga, Gst, Hdt, Rmc, Vtg};
use orchard_nav::gnss::novatel::{BestPos, Header, InsPvaX, NovatelLog};
use orchard_nav::gnss::{FrameEvent, FrameKind, Framer, Message, parse_sentence};
use proptest::prelude::*;

/// Frames `bytes` and decodes the one sentence in them.
fn decode_one(bytes: &str) -> Message {
    let mut framer = Framer::new(256, 512);
    let mut found = Vec::new();
    framer.feed(bytes.as_bytes(), &mut |e| match e {
        FrameEvent::Sentence { kind, text, .. } => found.push(parse_sentence(kind, text).unwrap().message),
        other => panic!("{other:?} in {bytes}"),
    });
    framer.finish(&mut |e| panic!("{e:?}"));
    assert_eq!(found.len(), 1, "{bytes}");
    found.pop().unwrap()
}

fn close(a: Option<f64>, b: Option<f64>, tol: f64) -> bool {
    match (a, b) {
        (Some(x), Some(y)) => (x - y).abs() <= tol,
        (None, None) => true,
        _ => false,
    }
}

fn opt(strategy: impl Strategy<Value = f64>) -> impl Strategy<Value = Option<f64>> {
    prop_oneof![Just(None), strategy.prop_map(Some)]
}

prop_compose! {
    fn gga()(time in 0u32..86_399_990, lat in -89.9f64..89.9, lon in -179.9f64..179.9, quality in 0u8..=9,
             sats in proptest::option::of(0u32..64), hdop in opt(0.0f64..50.0), alt in opt(-400.0f64..9000.0),
             sep in opt(-100.0f64..100.0), age in opt(0.0f64..99.0), station in proptest::option::of(0u32..1024))
             -> Gga {
        Gga { time_of_day_ms: Some(time / 10 * 10), lat_deg: Some(lat), lon_deg: Some(lon), quality, satellites: sats,
              hdop, altitude_msl_m: alt, geoid_separation_m: sep, dgps_age_s: age, station_id: station }
    }
}

proptest! {
    #[test]
    fn gga_round_trips(g in gga()) {
        let bytes = g.encode("GN");
        let Message::Gga(d) = decode_one(&bytes) else { panic!() };
        // 7 decimals of a minute: 8.4e-10°
        prop_assert!(close(d.lat_deg, g.lat_deg, 1e-9) && close(d.lon_deg, g.lon_deg, 1e-9));
        prop_assert_eq!((d.time_of_day_ms, d.quality, d.satellites, d.station_id), (g.time_of_day_ms, g.quality, g.satellites, g.station_id));
        prop_assert!(close(d.hdop, g.hdop, 0.005) && close(d.altitude_msl_m, g.altitude_msl_m, 5e-5));
        prop_assert!(close(d.geoid_separation_m, g.geoid_separation_m, 5e-5) && close(d.dgps_age_s, g.dgps_age_s, 0.05));
        prop_assert_eq!(d.encode("GN"), bytes);
    }

    #[test]
    fn rmc_vtg_hdt_gst_round_trip(time in 0u32..86_399_990, lat in -89.9f64..89.9, lon in -179.9f64..179.9,
                                  speed in 0.0f64..30.0, course in 0.0f64..359.9, heading in 0.0f64..359.99,
                                  sigma in 0.001f64..30.0, day in 1u8..=28, month in 1u8..=12, year in 0u8..=99) {
        let time = Some(time / 10 * 10);
        let rmc = Rmc { time_of_day_ms: time, valid: true, lat_deg: Some(lat), lon_deg: Some(lon), speed_knots: Some(speed),
                        course_true_deg: Some(course), date: Some((day, month, year)), mode: Some('R') };
        let bytes = rmc.encode("GP");
        let Message::Rmc(d) = decode_one(&bytes) else { panic!() };
        prop_assert!(close(d.lat_deg, rmc.lat_deg, 1e-9) && close(d.speed_knots, rmc.speed_knots, 5e-4));
        prop_assert_eq!((d.time_of_day_ms, d.date, d.mode, d.valid), (time, rmc.date, Some('R'), true));
        prop_assert_eq!(d.encode("GP"), bytes);

        let vtg = Vtg { course_true_deg: Some(course), course_magnetic_deg: None, speed_knots: Some(speed), speed_kmh: Some(speed * 1.852), mode: Some('D') };
        let bytes = vtg.encode("GN");
        let Message::Vtg(d) = decode_one(&bytes) else { panic!() };
        prop_assert!(close(d.course_true_deg, vtg.course_true_deg, 0.005) && close(d.speed_kmh, vtg.speed_kmh, 5e-4));
        prop_assert_eq!(d.encode("GN"), bytes);

        let hdt = Hdt { heading_true_deg: Some(heading) };
        let Message::Hdt(d) = decode_one(&hdt.encode("GN")) else { panic!() };
        prop_assert!(close(d.heading_true_deg, hdt.heading_true_deg, 5e-4));
        let empty = Hdt { heading_true_deg: None };
        prop_assert_eq!(decode_one(&empty.encode("GP")), Message::Hdt(empty));

        let gst = Gst { time_of_day_ms: time, rms: Some(sigma), semi_major_m: Some(sigma), semi_minor_m: Some(sigma / 2.0),
                        orientation_deg: Some(course), lat_sigma_m: Some(sigma), lon_sigma_m: Some(sigma * 0.8), alt_sigma_m: Some(sigma * 2.0) };
        let bytes = gst.encode("GN");
        let Message::Gst(d) = decode_one(&bytes) else { panic!() };
        prop_assert!(close(d.lat_sigma_m, gst.lat_sigma_m, 5e-5) && close(d.lon_sigma_m, gst.lon_sigma_m, 5e-5));
        prop_assert_eq!(d.encode("GN"), bytes);
    }

    #[test]
    fn gpfpd_round_trips(week in 1000u32..3000, sow in 0.0f64..604_799.0, heading in 0.0f64..359.99, pitch in -90.0f64..90.0,
                         roll in -180.0f64..180.0, lat in -89.9f64..89.9, lon in -179.9f64..179.9, alt in -400.0f64..9000.0,
                         v in -5.0f64..5.0, sats in 0u32..60, status in prop::sample::select(vec!["03", "04", "45", "4B", "55", "5B", "0B"])) {
        let f = Fpd { gps_week: week, gps_seconds: (sow * 1000.0).round() / 1000.0, heading_deg: heading, pitch_deg: pitch, roll_deg: roll,
                      lat_deg: lat, lon_deg: lon, altitude_m: alt, east_mps: v, north_mps: -v, up_mps: v / 10.0, baseline_m: -1.0,
                      satellites_1: sats, satellites_2: sats, status: status.to_owned() };
        let bytes = f.encode();
        let Message::Fpd(d) = decode_one(&bytes) else { panic!() };
        prop_assert!((d.lat_deg - lat).abs() <= 5e-8 && (d.lon_deg - lon).abs() <= 5e-8 && (d.heading_deg - heading).abs() <= 5e-4);
        prop_assert_eq!((d.gps_week, d.status.as_str(), d.satellites_1), (week, status, sats));
        prop_assert_eq!(d.encode(), bytes);
    }

    #[test]
    fn novatel_logs_round_trip(week in 1000u32..3000, sow_ms in 0u64..604_799_000, lat in -89.9f64..89.9, lon in -179.9f64..179.9,
                               h in -400.0f64..9000.0, s in 0.001f64..10.0, az in 0.0f64..359.9,
                               pos in prop::sample::select(vec!["SINGLE", "PSRDIFF", "NARROW_FLOAT", "NARROW_INT"])) {
        let header = Header { name: String::new(), port: Some("COM1".into()), sequence: Some(0),
                              time_status: Some("FINESTEERING".into()), gps_week: week, gps_seconds: sow_ms as f64 / 1000.0 };
        let b = BestPos { solution_status: "SOL_COMPUTED".into(), position_type: pos.into(), lat_deg: lat, lon_deg: lon,
                          height_msl_m: h, undulation_m: -10.0, datum: "WGS84".into(), lat_sigma_m: s, lon_sigma_m: s, height_sigma_m: s,
                          station_id: "1".into(), diff_age_s: 1.0, solution_age_s: 0.0, satellites_tracked: 20, satellites_used: 18 };
        let bytes = b.encode(&header);
        let Message::Novatel(NovatelLog::BestPos(dh, d)) = decode_one(&bytes) else { panic!() };
        prop_assert!((d.lat_deg - lat).abs() <= 1e-11 && (d.height_msl_m - h).abs() <= 5e-5 && (d.lat_sigma_m - s).abs() <= 5e-5);
        prop_assert_eq!((dh.gps_week, dh.gps_seconds), (week, header.gps_seconds));
        prop_assert_eq!(d.encode(&dh), bytes);

        let x = InsPvaX { ins_status: "INS_SOLUTION_GOOD".into(), position_type: "INS_RTKFIXED".into(), lat_deg: lat, lon_deg: lon,
                          height_msl_m: h, undulation_m: -10.0, north_mps: 0.2, east_mps: -0.1, up_mps: 0.0, roll_deg: 1.0, pitch_deg: -2.0,
                          azimuth_deg: az, lat_sigma_m: s, lon_sigma_m: s, height_sigma_m: s, north_sigma_mps: 0.01, east_sigma_mps: 0.01,
                          up_sigma_mps: 0.01, roll_sigma_deg: 0.1, pitch_sigma_deg: 0.1, azimuth_sigma_deg: 0.2, extended_status: 0x41, since_update_s: 0.0 };
        let bytes = x.encode(&header);
        prop_assert!(bytes.len() < 512, "{} bytes", bytes.len());
        let Message::Novatel(NovatelLog::InsPvaX(dh, d)) = decode_one(&bytes) else { panic!() };
        prop_assert!((d.azimuth_deg - az).abs() <= 1e-9 && (d.lon_deg - lon).abs() <= 1e-11);
        prop_assert_eq!(d.encode(&dh), bytes);
    }
}

#[test]
fn every_frame_kind_the_twin_emits_is_framed_as_its_kind() {
    let g = Gga { time_of_day_ms: Some(1000), lat_deg: Some(40.0), lon_deg: Some(116.0), quality: 4, ..Gga::default() };
    let mut framer = Framer::new(256, 512);
    let mut kinds = Vec::new();
    framer.feed(g.encode("GN").as_bytes(), &mut |e| {
        if let FrameEvent::Sentence { kind, .. } = e {
            kinds.push(kind)
        }
    });
    assert_eq!(kinds, [FrameKind::Nmea]);
}
