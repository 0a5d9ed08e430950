//! The Foxglove view (`daemon::view`, publishing `nav::view`'s messages): an MCAP file read back by
//! an independent reader (the `mcap` crate), a file cut short by a crash still readable up to its
//! last chunk, and the live WebSocket view through a minimal client (the route latched for a late
//! subscriber, a client that stops reading costs the publisher nothing, the server gone after
//! `finish`).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use std::collections::BTreeMap;
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::path::Path;
use std::time::{Duration, Instant};

use foxglove::Decode;
use foxglove::schemas::{PointCloud, PoseInFrame};
use orchard_nav::control::route::Section;
use orchard_nav::daemon::view::{View, ViewError};
use orchard_nav::geo::GeoPoint;
use orchard_nav::msg::{FixQuality, GnssFix, NavPose, Scan, ScanPoint, TrackSpeeds};
use orchard_nav::time::{Stamp, TimeBase};

const BASE: TimeBase = TimeBase { unix_ns_at_zero: 1_780_000_000_123_000_000 };

fn ms(t: u64) -> Stamp {
    Stamp::from_millis(t)
}

fn pose(t: u64, x: f64) -> NavPose {
    NavPose { stamp: ms(t), x_m: x, y_m: 0.5 * x, yaw_rad: 0.3, ..NavPose::default() }
}

fn fix(t: u64, with_position: bool) -> GnssFix {
    GnssFix {
        stamp: ms(t),
        position: with_position.then(|| GeoPoint::new(34.25, 108.07)),
        height_m: Some(402.5),
        quality: FixQuality::RtkFixed,
        status: 2,
        satellites: Some(21),
        horizontal_sigma_m: Some(0.02),
        ..GnssFix::default()
    }
}

fn scan(t: u64, n: usize) -> Scan {
    // a cheap deterministic scatter (poorly compressible, like real returns)
    let mut s = 0x9e37_79b9_u32;
    let mut next = move || {
        s ^= s << 13;
        s ^= s >> 17;
        s ^= s << 5;
        (s as f32 / u32::MAX as f32) * 40.0 - 20.0
    };
    let points = (0..n)
        .map(|i| ScanPoint {
            xyz_m: [next(), next(), next() * 0.1],
            intensity: (i % 256) as u8,
            ring: (i % 16) as u8,
            time_offset_ns: i as u32,
        })
        .collect();
    Scan { start: ms(t.saturating_sub(100)), end: ms(t), points, complete: true, ..Scan::default() }
}

#[derive(Default, Debug)]
struct TopicRead {
    schema: String,
    encoding: String,
    log_times: Vec<u64>,
    data: Vec<Vec<u8>>,
}

/// Every message of `bytes`, by topic, with the `mcap` crate; and the error the stream ended on.
fn read_mcap(bytes: &[u8], lenient: bool) -> (BTreeMap<String, TopicRead>, Option<String>) {
    let options = if lenient { mcap::read::Options::IgnoreEndMagic.into() } else { Default::default() };
    let mut topics: BTreeMap<String, TopicRead> = BTreeMap::new();
    let stream = match mcap::MessageStream::new_with_options(bytes, options) {
        Ok(s) => s,
        Err(e) => return (topics, Some(e.to_string())),
    };
    for m in stream {
        let m = match m {
            Ok(m) => m,
            Err(e) => return (topics, Some(e.to_string())),
        };
        let t = topics.entry(m.channel.topic.clone()).or_default();
        t.schema = m.channel.schema.as_ref().map(|s| s.name.clone()).unwrap_or_default();
        t.encoding = m.channel.message_encoding.clone();
        t.log_times.push(m.log_time);
        t.data.push(m.data.into_owned());
    }
    (topics, None)
}

fn publish_a_short_run(view: &mut View) {
    view.set_lidar_mount(&nalgebra::Isometry3::translation(0.35, 0.0, 0.95));
    view.route(
        ms(0),
        &[(0.0, 0.0), (20.0, 0.0), (21.75, 1.75), (20.0, 3.5), (0.0, 3.5)],
        &[Section::Lane(0), Section::Turn(0), Section::Turn(0), Section::Lane(1), Section::Lane(1)],
    );
    view.mode(ms(0), "waiting_for_frame", "none", FixQuality::NoFix);
    view.log(ms(0), tracing::Level::INFO, "started");
    for k in 0..5 {
        view.pose(&pose(100 * k, 0.5 * k as f64));
    }
    view.pose(&NavPose { x_m: f64::NAN, ..pose(550, 1.0) });
    view.fix(&fix(200, true));
    view.fix(&fix(300, false));
    view.fix(&fix(400, true));
    view.scan(&scan(450, 100));
    view.mode(ms(500), "tracking", "fused", FixQuality::RtkFixed);
    view.command(ms(500), TrackSpeeds { left_mps: 0.5, right_mps: 0.45 });
    view.command(ms(600), TrackSpeeds { left_mps: f64::NAN, right_mps: 0.0 });
    view.log(ms(600), tracing::Level::WARN, "a warning");
}

#[test]
fn an_mcap_of_a_short_run_reads_back_with_its_topics_schemas_counts_and_times() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let mut view = View::new(Some(&path), None, BASE).unwrap();
    publish_a_short_run(&mut view);
    assert!(!path.exists(), "the file is in place only when complete");
    let stats = view.stats();
    assert_eq!(stats.invalid, 1, "{stats:?}");
    let written = view.finish().unwrap();
    assert_eq!(written.as_deref(), Some(path.as_path()));
    let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(names, ["run.mcap"], "no temporary file is left");

    let bytes = std::fs::read(&path).unwrap();
    let (topics, error) = read_mcap(&bytes, false);
    assert_eq!(error, None);
    let expect = [
        ("/pose", "foxglove.PoseInFrame", "protobuf", 5),
        ("/tf", "foxglove.FrameTransforms", "protobuf", 5),
        // the first pose publishes the path, the rest come within the period: once more at the end
        ("/path", "foxglove.PosesInFrame", "protobuf", 2),
        ("/gnss", "foxglove.LocationFix", "protobuf", 2),
        ("/gnss/status", "orchard.GnssStatus", "json", 3),
        ("/scan", "foxglove.PointCloud", "protobuf", 1),
        ("/route", "foxglove.SceneUpdate", "protobuf", 1),
        ("/nav", "orchard.Nav", "json", 4),
        ("/log", "foxglove.Log", "protobuf", 2),
    ];
    let got: Vec<_> =
        topics.iter().map(|(t, r)| (t.as_str(), r.schema.as_str(), r.encoding.as_str(), r.log_times.len())).collect();
    let mut want = expect.to_vec();
    want.sort();
    assert_eq!(got, want);

    let unix = |t: u64| BASE.unix_ns(ms(t));
    assert_eq!(topics["/pose"].log_times, [0, 100, 200, 300, 400].map(unix));
    assert_eq!(topics["/gnss"].log_times, [200, 400].map(unix));
    assert_eq!(topics["/scan"].log_times, [unix(450)]);
    assert_eq!(topics["/log"].log_times, [0, 600].map(unix));
    assert_eq!(topics["/path"].log_times, [0, 400].map(unix));

    let p = PoseInFrame::decode(topics["/pose"].data[4].as_slice()).unwrap();
    assert_eq!(p.frame_id, "odom");
    let q = p.pose.unwrap().orientation.unwrap();
    assert!((2.0 * q.z.atan2(q.w) - 0.3).abs() < 1e-12, "{q:?}");
    let t = p.timestamp.unwrap();
    assert_eq!(u64::from(t.sec()) * 1_000_000_000 + u64::from(t.nsec()), unix(400));

    let cloud = PointCloud::decode(topics["/scan"].data[0].as_slice()).unwrap();
    assert_eq!((cloud.frame_id.as_str(), cloud.point_stride, cloud.data.len()), ("lidar", 16, 1600));
    let names: Vec<_> = cloud.fields.iter().map(|f| f.name.as_str()).collect();
    assert_eq!(names, ["x", "y", "z", "intensity"]);
    let first = scan(450, 1).points[0].xyz_m[0];
    assert_eq!(f32::from_le_bytes(cloud.data[0..4].try_into().unwrap()), first);

    let nav: Vec<serde_json::Value> = topics["/nav"].data.iter().map(|d| serde_json::from_slice(d).unwrap()).collect();
    assert_eq!(nav[1]["mode"], "tracking");
    assert_eq!(nav[1]["fix_quality"], "rtk_fixed");
    assert_eq!(nav[2]["left_mps"], 0.5);
    assert!(nav[3]["left_mps"].is_null(), "{}", nav[3]);
    let status: serde_json::Value = serde_json::from_slice(&topics["/gnss/status"].data[1]).unwrap();
    assert_eq!((status["has_position"].as_bool(), status["satellites"].as_u64()), (Some(false), Some(21)));
}

fn temporary_files(dir: &Path) -> Vec<std::path::PathBuf> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "tmp"))
        .collect()
}

fn wait_for(mut done: impl FnMut() -> bool) {
    let deadline = Instant::now() + Duration::from_secs(20);
    while !done() {
        assert!(Instant::now() < deadline, "timed out");
        std::thread::sleep(Duration::from_millis(10));
    }
}

#[test]
fn a_recording_cut_short_reads_up_to_its_last_chunk_and_a_dropped_view_still_closes_its_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("cut.mcap");
    let mut view = View::new(Some(&path), None, BASE).unwrap();
    let scans = 12;
    for k in 0..scans {
        view.scan(&scan(100 * k, 20_000));
        view.pose(&pose(100 * k, 0.1 * k as f64));
    }
    wait_for(|| view.stats().published.get("/scan") == Some(&scans));
    // what a crash would leave now: the temporary file, no summary, no footer
    let tmp = temporary_files(dir.path());
    assert_eq!(tmp.len(), 1, "{tmp:?}");
    let cut = std::fs::read(&tmp[0]).unwrap();
    assert!(!path.exists());
    let (topics, error) = read_mcap(&cut, true);
    let recovered = topics.get("/scan").map_or(0, |t| t.log_times.len()) as u64;
    assert!(error.is_some(), "the stream ends where the file was cut");
    assert!((4..=scans).contains(&recovered), "{recovered} of {scans} scans, then: {error:?}");
    // the recovered scans are the first ones, whole
    let times = &topics["/scan"].log_times;
    assert_eq!(times[..], (0..recovered).map(|k| BASE.unix_ns(ms(100 * k))).collect::<Vec<_>>()[..]);

    drop(view);
    assert!(temporary_files(dir.path()).is_empty());
    let (topics, error) = read_mcap(&std::fs::read(&path).unwrap(), false);
    assert_eq!((error, topics["/scan"].log_times.len() as u64), (None, scans));
}

#[test]
fn a_view_that_cannot_serve_leaves_no_file() {
    let dir = tempfile::tempdir().unwrap();
    let taken = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = taken.local_addr().unwrap();
    let err = View::new(Some(&dir.path().join("x.mcap")), Some(addr), BASE).err().unwrap();
    assert!(matches!(err, ViewError::Serve { .. }), "{err}");
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    let err = View::new(Some(&dir.path().join("no/such/dir/x.mcap")), None, BASE).err().unwrap();
    assert!(matches!(err, ViewError::Io { .. }), "{err}");
}

type Socket = tungstenite::WebSocket<TcpStream>;

/// A minimal Foxglove WebSocket client: connects with the SDK's subprotocol.
fn connect(addr: SocketAddr) -> Socket {
    use tungstenite::client::IntoClientRequest;
    let stream = TcpStream::connect(addr).unwrap();
    stream.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let mut request = format!("ws://{addr}").into_client_request().unwrap();
    request.headers_mut().insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
    let (socket, response) = tungstenite::client::client(request, stream).unwrap();
    assert_eq!(response.headers()["Sec-WebSocket-Protocol"], "foxglove.sdk.v1");
    socket
}

/// Reads until every topic in `topics` has been advertised; subscribes to all (subscription id =
/// channel id); returns topic by channel id.
fn subscribe_all(socket: &mut Socket, topics: &[&str]) -> BTreeMap<u64, String> {
    let mut channels = BTreeMap::new();
    let mut server = None;
    while server.is_none() || !topics.iter().all(|t| channels.values().any(|c: &String| c == t)) {
        let msg = socket.read().unwrap();
        let tungstenite::Message::Text(text) = msg else { continue };
        let op: serde_json::Value = serde_json::from_str(&text).unwrap();
        match op["op"].as_str() {
            Some("serverInfo") => server = op["name"].as_str().map(str::to_owned),
            Some("advertise") => {
                for c in op["channels"].as_array().unwrap() {
                    channels.insert(c["id"].as_u64().unwrap(), c["topic"].as_str().unwrap().to_owned());
                }
            }
            _ => {}
        }
    }
    assert_eq!(server.as_deref(), Some("orchard-nav"));
    let subs: Vec<_> = channels.keys().map(|id| serde_json::json!({"id": id, "channelId": id})).collect();
    let msg = serde_json::json!({"op": "subscribe", "subscriptions": subs}).to_string();
    socket.send(tungstenite::Message::text(msg)).unwrap();
    channels
}

/// The topic and log time of the next message data frame.
fn next_message(socket: &mut Socket, channels: &BTreeMap<u64, String>) -> (String, u64) {
    loop {
        if let tungstenite::Message::Binary(b) = socket.read().unwrap()
            && b.len() >= 13
            && b[0] == 0x01
        {
            let sub = u32::from_le_bytes(b[1..5].try_into().unwrap());
            let time = u64::from_le_bytes(b[5..13].try_into().unwrap());
            return (channels[&u64::from(sub)].clone(), time);
        }
    }
}

#[test]
fn the_live_view_serves_the_channels_latches_the_route_and_stops_on_finish() {
    let mut view = View::new(None, Some("127.0.0.1:0".parse().unwrap()), BASE).unwrap();
    let addr = view.serving().unwrap();
    assert_ne!(addr.port(), 0);
    // the route goes out before anyone listens
    view.route(ms(0), &[(0.0, 0.0), (10.0, 0.0)], &[]);
    view.pose(&pose(0, 0.0));
    wait_for(|| view.stats().published.get("/route") == Some(&1));

    let mut client = connect(addr);
    let channels = subscribe_all(&mut client, &["/route", "/pose", "/tf", "/path"]);
    assert!(channels.len() >= 4, "{channels:?}");
    // the latched route arrives unasked
    assert_eq!(next_message(&mut client, &channels), ("/route".to_owned(), BASE.unix_ns(ms(0))));
    // and what is published now
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut seen = Vec::new();
    let mut t = 100;
    while !seen.contains(&"/pose".to_owned()) {
        assert!(Instant::now() < deadline, "no pose came: {seen:?}");
        view.pose(&pose(t, 0.01 * t as f64));
        view.log(ms(t), tracing::Level::INFO, "tick");
        t += 100;
        let (topic, time) = next_message(&mut client, &channels);
        assert!(time >= BASE.unix_ns(ms(100)), "{topic} {time}");
        seen.push(topic);
    }

    view.finish().unwrap();
    // the server is gone: the client is closed, and nothing listens on the port
    let closed = (0..100).any(|_| client.read().is_err());
    assert!(closed);
    let refused = (0..50).any(|_| {
        std::thread::sleep(Duration::from_millis(20));
        TcpStream::connect(addr).is_err()
    });
    assert!(refused, "{addr} still accepts connections");
}

#[test]
fn a_client_that_stops_reading_costs_the_publisher_nothing() {
    let mut view = View::new(None, Some("127.0.0.1:0".parse().unwrap()), BASE).unwrap();
    let addr = view.serving().unwrap();
    view.scan(&scan(0, 10));
    let mut stalled = connect(addr);
    subscribe_all(&mut stalled, &["/scan"]);
    // from here on the client reads nothing: its socket buffers fill, then its outbox
    let scans = 300;
    let big = scan(0, 30_000);
    let mut slowest = Duration::ZERO;
    let start = Instant::now();
    for k in 0..scans {
        let s = Scan { end: ms(100 * k), ..big.clone() };
        let t = Instant::now();
        view.scan(&s);
        slowest = slowest.max(t.elapsed());
        if k % 50 == 0 {
            // pace so that the writer keeps up (the point is the client, not the queue)
            wait_for(|| view.stats().published.get("/scan").is_some_and(|n| *n > k));
        }
    }
    wait_for(|| view.stats().published.get("/scan").is_some_and(|n| *n == scans + 1));
    let total = start.elapsed();
    let stats = view.stats();
    assert!(stats.dropped.is_empty(), "{stats:?}");
    eprintln!(
        "{scans} scans of 30000 points ({:.0} MB) to a stalled client: {total:?}, slowest call {slowest:?}",
        scans as f64 * 30_000.0 * 16.0 / 1e6
    );
    assert!(slowest < Duration::from_millis(100), "{slowest:?}");
    let t = Instant::now();
    view.finish().unwrap();
    assert!(t.elapsed() < Duration::from_secs(5), "finish took {:?}", t.elapsed());
    drop(stalled);
}

#[test]
fn the_driven_path_stays_bounded_and_covers_the_whole_run() {
    use foxglove::schemas::PosesInFrame;
    use orchard_nav::nav::view::{PATH_MAX_POSES, PATH_SPACING_M};
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("long.mcap");
    let mut view = View::new(Some(&path), None, BASE).unwrap();
    let n = 10_000u64;
    for k in 0..n {
        view.pose(&NavPose { stamp: ms(100 * k), x_m: 0.3 * k as f64, ..NavPose::default() });
        if k % 500 == 0 {
            wait_for(|| view.stats().published.get("/pose").is_some_and(|p| *p > k));
        }
    }
    view.finish().unwrap();
    let (topics, error) = read_mcap(&std::fs::read(&path).unwrap(), false);
    assert_eq!(error, None);
    let last = PosesInFrame::decode(topics["/path"].data.last().unwrap().as_slice()).unwrap();
    assert!(last.poses.len() <= PATH_MAX_POSES + 1 && last.poses.len() > PATH_MAX_POSES / 4, "{}", last.poses.len());
    let xs: Vec<f64> = last.poses.iter().map(|p| p.position.unwrap().x).collect();
    assert_eq!(xs[0], 0.0);
    assert!((xs[xs.len() - 1] - 0.3 * (n - 1) as f64).abs() < 1e-9, "the last pose is kept");
    assert!(xs[..xs.len() - 1].windows(2).all(|w| w[1] - w[0] >= PATH_SPACING_M - 1e-9));
}
