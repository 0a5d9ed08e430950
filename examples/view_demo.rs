//! A demonstration of the Foxglove view: a robot driving a serpentine route through a small
//! orchard (two lanes and a U-turn), with its poses, GNSS fixes, scans of the trees, modes,
//! commands and log lines on the view's channels.
//!
//! cargo run --release --example view_demo -- --mcap demo.mcap            # 60 s of run, as fast as it writes
//! cargo run --release --example view_demo -- --serve 127.0.0.1:8765 --seconds 30   # live, in real time

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use orchard_nav::control::route::Section;
use orchard_nav::daemon::view::View;
use orchard_nav::geo::GeoPoint;
use orchard_nav::msg::{FixQuality, GnssFix, NavPose, PoseSource, Scan, ScanPoint, TrackSpeeds};
use orchard_nav::time::{Stamp, TimeBase};

const ROW_M: f64 = 30.0;
const SPACING_M: f64 = 3.5;
const SPEED_MPS: f64 = 0.8;

/// The route: lane 0 out along +x, a half-circle turn, lane 1 back.
fn route() -> (Vec<(f64, f64)>, Vec<Section>) {
    let mut points = vec![(0.0, 0.0), (ROW_M, 0.0)];
    let mut sections = vec![Section::Lane(0), Section::Turn(0)];
    let r = 0.5 * SPACING_M;
    for k in 1..12 {
        let a = -std::f64::consts::FRAC_PI_2 + std::f64::consts::PI * f64::from(k) / 12.0;
        points.push((ROW_M + r * a.cos(), r + r * a.sin()));
        sections.push(Section::Turn(0));
    }
    points.push((ROW_M, SPACING_M));
    sections.push(Section::Lane(1));
    points.push((0.0, SPACING_M));
    sections.push(Section::Lane(1));
    (points, sections)
}

/// Where the robot is after `s_m` along the route, and its heading.
fn along(points: &[(f64, f64)], s_m: f64) -> (f64, f64, f64) {
    let mut left = s_m;
    for w in points.windows(2) {
        let [(x0, y0), (x1, y1)] = [w[0], w[1]];
        let len = (x1 - x0).hypot(y1 - y0);
        if left <= len {
            let f = left / len;
            return (x0 + f * (x1 - x0), y0 + f * (y1 - y0), (y1 - y0).atan2(x1 - x0));
        }
        left -= len;
    }
    let [(x0, y0), (x1, y1)] = [points[points.len() - 2], points[points.len() - 1]];
    (x1, y1, (y1 - y0).atan2(x1 - x0))
}

/// A scan from (x, y, yaw): the trunks of the rows within 15 m, as rings of points, in the sensor frame.
fn scan_at(start: Stamp, x: f64, y: f64, yaw: f64) -> Scan {
    let mut points = Vec::new();
    for row in -1..=2 {
        let ty = (f64::from(row) - 0.5) * SPACING_M;
        for k in 0..16 {
            let tx = f64::from(k) * 2.0;
            let (dx, dy) = (tx - x, ty - y);
            if dx.hypot(dy) > 15.0 {
                continue;
            }
            let (c, s) = (yaw.cos(), yaw.sin());
            let (lx, ly) = (c * dx + s * dy, -s * dx + c * dy);
            for ring in 0..16u8 {
                for a in 0..12 {
                    let a = f64::from(a) * std::f64::consts::TAU / 12.0;
                    points.push(ScanPoint {
                        xyz_m: [
                            (lx + 0.12 * a.cos()) as f32,
                            (ly + 0.12 * a.sin()) as f32,
                            (f32::from(ring) * 0.1) - 0.9,
                        ],
                        intensity: 40 + ring * 8,
                        ring,
                        time_offset_ns: 0,
                    });
                }
            }
        }
    }
    let end = start.saturating_add(Duration::from_millis(100));
    Scan { start, end, points, complete: true, packets: 75, ..Scan::default() }
}

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let (mut mcap, mut serve, mut seconds) = (None::<PathBuf>, None::<SocketAddr>, 60.0_f64);
    while let Some(a) = args.next() {
        let mut value = || args.next().with_context(|| format!("{a} needs a value"));
        match a.as_str() {
            "--mcap" => mcap = Some(value()?.into()),
            "--serve" => serve = Some(value()?.parse().context("--serve ADDR:PORT")?),
            "--seconds" => seconds = value()?.parse().context("--seconds S")?,
            other => bail!("unknown argument {other}; usage: view_demo [--mcap FILE] [--serve ADDR] [--seconds S]"),
        }
    }
    if mcap.is_none() && serve.is_none() {
        bail!("nothing to do: give --mcap FILE and/or --serve ADDR");
    }
    let time_base = TimeBase::live(Stamp::ZERO);
    let mut view = View::new(mcap.as_deref(), serve, time_base)?;
    if let Some(addr) = view.serving() {
        println!("serving ws://{addr} for {seconds} s");
    }
    let vehicle = orchard_nav::vehicle::VehicleConfig::default();
    view.set_lidar_mount(&vehicle.t_base_lidar());
    let (points, sections) = route();
    view.route(Stamp::ZERO, &points, &sections);
    view.log(Stamp::ZERO, tracing::Level::INFO, "view demo started");
    view.mode(Stamp::ZERO, "tracking", "fused", FixQuality::RtkFixed);
    let origin = GeoPoint::new(34.2986, 108.0717);
    let started = Instant::now();
    let ticks = (seconds * 10.0).round() as u64;
    for tick in 0..ticks {
        let stamp = Stamp::from_millis(100 * tick);
        let t = stamp.as_secs_f64();
        let (x, y, yaw) = along(&points, SPEED_MPS * t);
        view.pose(&NavPose {
            stamp,
            x_m: x,
            y_m: y,
            yaw_rad: yaw,
            speed_mps: SPEED_MPS,
            source: PoseSource::Fused,
            fix_quality: FixQuality::RtkFixed,
            ..NavPose::default()
        });
        view.scan(&scan_at(stamp.saturating_add(Duration::from_millis(0)), x, y, yaw));
        if tick % 10 == 0 {
            // the odometer frame's x is east here, y north
            let lat = origin.lat_deg + y / 111_320.0;
            let lon = origin.lon_deg + x / (111_320.0 * origin.lat_deg.to_radians().cos());
            view.fix(&GnssFix {
                stamp,
                position: Some(GeoPoint::new(lat, lon)),
                height_m: Some(402.0),
                quality: FixQuality::RtkFixed,
                status: 2,
                satellites: Some(22),
                hdop: Some(0.7),
                horizontal_sigma_m: Some(0.015),
                ..GnssFix::default()
            });
        }
        if tick % 4 == 0 {
            view.command(stamp, TrackSpeeds { left_mps: SPEED_MPS, right_mps: SPEED_MPS });
        }
        if tick % 100 == 0 {
            view.log(stamp, tracing::Level::INFO, &format!("{t:.0} s: at ({x:.1}, {y:.1})"));
        }
        if serve.is_some() {
            let due = Duration::from_millis(100 * (tick + 1));
            std::thread::sleep(due.saturating_sub(started.elapsed()));
        }
    }
    view.mode(Stamp::from_millis(100 * ticks), "arrived", "fused", FixQuality::RtkFixed);
    let stats = view.stats();
    let written = view.finish()?;
    println!("published {:?}", stats.published);
    if !stats.dropped.is_empty() || stats.invalid > 0 {
        println!("dropped {:?}, invalid {}", stats.dropped, stats.invalid);
    }
    if let Some(path) = written {
        println!("wrote {} in {:.2} s", path.display(), started.elapsed().as_secs_f64());
    }
    Ok(())
}
