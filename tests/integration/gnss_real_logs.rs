//! Real receiver output through the GNSS decoder, against values computed independently
//! (`tools/gnss_golden.py`: pynmea2 for NMEA, plain field splitting with its own CRC checks for
//! NovAtel and INS sentences; output committed as `fixtures/gnss/golden.jsonl`).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use orchard_nav::gnss::novatel::NovatelLog;
use orchard_nav::gnss::{GnssConfig, GnssDecoder, Located, Message};
use orchard_nav::msg::{FixQuality, GnssFix, STATUS_FIX, STATUS_GBAS_FIX};
use orchard_nav::time::Stamp;
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::PathBuf;

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fixtures/gnss").join(name)
}

/// The file's bytes, with the vector file's comment lines blanked (line numbers kept).
fn stream(name: &str) -> Vec<u8> {
    let text = std::fs::read_to_string(fixture(name)).unwrap();
    if name != "ins_ascii_vectors.txt" {
        return text.into_bytes();
    }
    let is_comment = |l: &str| l.starts_with('#') && !l.chars().nth(1).is_some_and(|c| c.is_ascii_uppercase());
    text.lines()
        .map(|l| if is_comment(l) { String::new() } else { l.to_owned() })
        .collect::<Vec<_>>()
        .join("\r\n")
        .into_bytes()
}

struct Decoded {
    sentences: BTreeMap<u64, Located>,
    fixes: Vec<GnssFix>,
    decoder: GnssDecoder,
}

fn decode(name: &str, chunk: usize) -> Decoded {
    let mut decoder = GnssDecoder::new(&GnssConfig::default());
    let mut sentences = BTreeMap::new();
    let mut fixes = Vec::new();
    for (i, c) in stream(name).chunks(chunk).enumerate() {
        decoder.feed(
            Stamp(i as u64),
            c,
            &mut |l| {
                sentences.insert(l.line, l.clone());
            },
            &mut |f| fixes.push(f),
        );
    }
    decoder.flush(
        Stamp(u64::MAX),
        &mut |l| {
            sentences.insert(l.line, l.clone());
        },
        &mut |f| fixes.push(f),
    );
    Decoded { sentences, fixes, decoder }
}

fn golden(name: &str) -> Vec<Value> {
    std::fs::read_to_string(fixture("golden.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str::<Value>(l).unwrap())
        .filter(|v| v["file"] == name)
        .collect()
}

/// The fields of a decoded sentence under the names the golden file uses.
fn fields(l: &Located) -> BTreeMap<&'static str, Value> {
    let mut m = BTreeMap::new();
    let mut put = |k: &'static str, v: Value| {
        m.insert(k, v);
    };
    match &l.sentence.message {
        Message::Gga(g) => {
            put("time_of_day_ms", g.time_of_day_ms.into());
            put("lat_deg", g.lat_deg.into());
            put("lon_deg", g.lon_deg.into());
            put("quality", g.quality.into());
            put("satellites", g.satellites.into());
            put("hdop", g.hdop.into());
            put("altitude_msl_m", g.altitude_msl_m.into());
            put("geoid_separation_m", g.geoid_separation_m.into());
        }
        Message::Rmc(r) => {
            put("time_of_day_ms", r.time_of_day_ms.into());
            put("valid", r.valid.into());
            put("lat_deg", r.lat_deg.into());
            put("lon_deg", r.lon_deg.into());
            put("speed_knots", r.speed_knots.into());
            if let Some(c) = r.course_true_deg {
                put("course_true_deg", c.into());
            }
            put("date", r.date.map(|(d, m, y)| vec![d, m, y]).into());
        }
        Message::Fpd(f) => {
            put("gps_week", f.gps_week.into());
            put("gps_seconds", f.gps_seconds.into());
            put("heading_deg", f.heading_deg.into());
            put("lat_deg", f.lat_deg.into());
            put("lon_deg", f.lon_deg.into());
            put("altitude_m", f.altitude_m.into());
            put("satellites_1", f.satellites_1.into());
            put("status", f.status.clone().into());
        }
        Message::Gtimu(g) => {
            put("gps_week", g.gps_week.into());
            put("gyro_dps", g.gyro_dps.to_vec().into());
            put("accel_g", g.accel_g.to_vec().into());
            put("temperature_c", g.temperature_c.into());
        }
        Message::Chc(c) => {
            put("gps_week", c.gps_week.into());
            put("gps_seconds", c.gps_seconds.into());
            put("heading_deg", c.heading_deg.into());
            put("lat_deg", c.lat_deg.into());
            put("lon_deg", c.lon_deg.into());
            put("altitude_m", c.altitude_m.into());
            put("status", c.status.clone().into());
            put("warning", c.warning.into());
        }
        Message::Novatel(log) => match log {
            NovatelLog::BestPos(h, b) => {
                put("gps_week", h.gps_week.into());
                put("gps_seconds", h.gps_seconds.into());
                put("position_type", b.position_type.clone().into());
                put("lat_deg", b.lat_deg.into());
                put("lon_deg", b.lon_deg.into());
                put("height_msl_m", b.height_msl_m.into());
                put("lat_sigma_m", b.lat_sigma_m.into());
                put("lon_sigma_m", b.lon_sigma_m.into());
                put("satellites_used", b.satellites_used.into());
            }
            NovatelLog::InsPva(h, p) => {
                put("gps_week", h.gps_week.into());
                put("gps_seconds", h.gps_seconds.into());
                put("lat_deg", p.lat_deg.into());
                put("lon_deg", p.lon_deg.into());
                put("height_m", p.height_m.into());
                put("azimuth_deg", p.azimuth_deg.into());
                put("ins_status", p.ins_status.clone().into());
            }
            NovatelLog::InsPvaX(h, x) => {
                put("gps_week", h.gps_week.into());
                put("gps_seconds", h.gps_seconds.into());
                put("ins_status", x.ins_status.clone().into());
                put("position_type", x.position_type.clone().into());
                put("lat_deg", x.lat_deg.into());
                put("lon_deg", x.lon_deg.into());
                put("azimuth_deg", x.azimuth_deg.into());
                put("lat_sigma_m", x.lat_sigma_m.into());
                put("lon_sigma_m", x.lon_sigma_m.into());
            }
            NovatelLog::Other(h) => {
                put("gps_week", h.gps_week.into());
                put("gps_seconds", h.gps_seconds.into());
            }
        },
        _ => {}
    }
    m
}

fn same(a: &Value, b: &Value) -> bool {
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => (x.as_f64().unwrap() - y.as_f64().unwrap()).abs() <= 1e-9,
        (Value::Array(x), Value::Array(y)) => x.len() == y.len() && x.iter().zip(y).all(|(p, q)| same(p, q)),
        _ => a == b,
    }
}

/// Every golden sentence decodes, at its line, to the same name and field values.
fn check_against_golden(name: &str) -> Decoded {
    let d = decode(name, 4096);
    let expected = golden(name);
    assert!(!expected.is_empty());
    let mut compared = 0;
    for g in &expected {
        let line = g["line"].as_u64().unwrap();
        if g.get("error").is_some() {
            assert!(!d.sentences.contains_key(&line), "{name}:{line} should have been rejected");
            continue;
        }
        let got = d.sentences.get(&line).unwrap_or_else(|| panic!("{name}:{line}: not decoded"));
        assert_eq!(got.sentence.name, g["name"].as_str().unwrap(), "{name}:{line}");
        for (key, value) in fields(got) {
            if let Some(want) = g.get(key) {
                assert!(same(&value, want), "{name}:{line} {key}: ours {value}, reference {want}");
                compared += 1;
            }
        }
    }
    assert!(compared > expected.len(), "{name}: only {compared} values compared");
    d
}

#[test]
fn the_rtk_nmea_log_decodes_with_zero_errors_into_rtk_fixed_epochs() {
    let d = check_against_golden("nmea.log");
    let c = &d.decoder.counts;
    assert!(c.errors.is_empty(), "{:?}", c.errors);
    assert_eq!((c.sentences["GGA"], c.sentences["RMC"]), (120, 120));
    assert_eq!(c.noise_bytes, 0);
    // one fix per GGA+RMC pair, all RTK fixed: the paper's status 2
    assert_eq!(d.fixes.len(), 120);
    assert!(d.fixes.iter().all(|f| f.quality == FixQuality::RtkFixed && f.status == STATUS_GBAS_FIX));
    assert!(d.fixes.iter().all(|f| f.sentences == ["RMC", "GGA"] && f.speed_mps.is_some()));
}

#[test]
fn the_novatel_stream_decodes_with_zero_errors_and_merges_bestpos_with_gga() {
    let d = check_against_golden("gpgga-gprmc-bestpos.tcp-payload.txt");
    let c = &d.decoder.counts;
    assert!(c.errors.is_empty(), "{:?}", c.errors);
    assert_eq!(
        (c.sentences["BESTPOSA"], c.sentences["GGA"], c.sentences["RMC"], c.sentences["TIMEA"]),
        (40, 40, 40, 2)
    );
    // 20 Hz epochs: BESTPOSA and the NMEA pair of the same instant (GPS time − 18 s = UTC) merge
    let merged = d
        .fixes
        .iter()
        .filter(|f| f.sentences.iter().any(|s| s == "BESTPOSA") && f.sentences.iter().any(|s| s == "GGA"))
        .count();
    // the receiver swaps GGA and RMC now and then: a GGA after its epoch's learned end is late
    let late = d.decoder.assembler_counts().late;
    assert_eq!(d.fixes.len(), 40);
    assert_eq!(merged as u64 + late, 40, "{merged} merged, {late} late");
    assert!(merged >= 30);
    assert!(d.fixes.iter().all(|f| f.quality == FixQuality::Single && f.status == STATUS_FIX));
    // BESTPOS σ is carried: about 2.1 and 2.2 m
    assert!(d.fixes.iter().filter_map(|f| f.horizontal_sigma_m).all(|s| (3.0..3.3).contains(&s)));
}

#[test]
fn the_ins_vectors_decode_and_the_bad_crc_vector_is_refused() {
    let d = check_against_golden("ins_ascii_vectors.txt");
    let c = &d.decoder.counts;
    let names: Vec<_> = c.sentences.keys().cloned().collect();
    for n in ["GPFPD", "GTIMU", "GPCHC", "BESTPOSA", "INSPVAA", "INSPVASA", "INSPVAXA", "HPD"] {
        assert!(names.iter().any(|x| x == n), "{n} missing from {names:?}");
    }
    // exactly one error: the deliberately bad CRC-32, at its line
    assert_eq!(c.error_total(), 1, "{:?}", c.errors);
    assert_eq!(c.errors["bad_checksum"].first_line, 58);
}

#[test]
fn chunking_does_not_change_what_is_decoded() {
    for name in ["nmea.log", "gpgga-gprmc-bestpos.tcp-payload.txt", "ins_ascii_vectors.txt"] {
        let whole = decode(name, 1 << 20);
        for chunk in [1, 7, 64] {
            let split = decode(name, chunk);
            assert_eq!(split.decoder.counts.sentences, whole.decoder.counts.sentences, "{name} in {chunk}-byte chunks");
            assert_eq!(split.fixes.len(), whole.fixes.len());
            let positions = |d: &Decoded| d.fixes.iter().map(|f| f.position).collect::<Vec<_>>();
            assert_eq!(positions(&split), positions(&whole));
        }
    }
}
