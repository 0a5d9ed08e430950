//! `orchard-nav doctor`: each device of `[gnss]`, `[lidar]` and `[motor]` checked in a few seconds,
//! the three at once, with what is missing or wrong said plainly.
//!
//! - **GNSS**: the port opens; bytes arrive; they decode as sentences (else: the baud rate or the
//!   format); fixes come at a rate; their quality (RTK fixed is what `run` needs to set its frame);
//!   an INS heading.
//! - **LiDAR**: the ports bind; packets arrive; from `[lidar] source_address` (else: whom from);
//!   of the configured model; scans at a rate; packets lost.
//! - **Motor driver**: the port or interface opens; the driver answers; both channels enable at zero
//!   speed (the tracks are held, never moved) and are disabled again; faults it reports.
//!
//! Run it with the service stopped: the daemon holds the serial ports (opened exclusively) and the
//! LiDAR ports.

use std::sync::Arc;
use std::time::{Duration, Instant};

use serde::Serialize;

use crate::config::Config;
use crate::gnss::GnssDecoder;
use crate::gnss::imu::ImuSource;
use crate::gnss::reader::{PortOpener, SerialOpener};
use crate::lidar::pipeline::ScanPipeline;
use crate::lidar::receiver::{LidarReceiver, ReceiverStats};
use crate::motor::Transport;
use crate::msg::{DrivePhase, FixQuality, GnssFix, TrackSpeeds};
use crate::time::{Clock, SystemClock};

/// How a finding weighs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    Ok,
    /// Works, but not as `run` would want it (said why).
    Warning,
    /// Missing or wrong: `run` cannot use the device.
    Failed,
}

/// One thing found about a device.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Finding {
    pub verdict: Verdict,
    pub text: String,
}

/// What was found about one device.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DeviceReport {
    pub device: &'static str,
    /// Where it was looked for (port, addresses).
    pub at: String,
    pub findings: Vec<Finding>,
}

impl DeviceReport {
    fn new(device: &'static str, at: String) -> DeviceReport {
        DeviceReport { device, at, findings: Vec::new() }
    }
    fn ok(&mut self, text: impl Into<String>) {
        self.findings.push(Finding { verdict: Verdict::Ok, text: text.into() });
    }
    fn warn(&mut self, text: impl Into<String>) {
        self.findings.push(Finding { verdict: Verdict::Warning, text: text.into() });
    }
    fn fail(&mut self, text: impl Into<String>) {
        self.findings.push(Finding { verdict: Verdict::Failed, text: text.into() });
    }
    /// The worst of its findings.
    pub fn verdict(&self) -> Verdict {
        self.findings.iter().map(|f| f.verdict).max().unwrap_or(Verdict::Ok)
    }
}

/// Below this many fixes a second the GNSS check warns (the navigator is tuned for 10 Hz).
const MIN_FIX_RATE_HZ: f64 = 5.0;
/// Scan rate expected of a LiDAR, within this share of its nominal 10 Hz.
const SCAN_RATE_HZ: (f64, f64) = (5.0, 20.0);
/// Packet loss above this share warns.
const MAX_LOSS: f64 = 0.01;

/// Checks the three devices at once, each listened to for `listen`.
pub fn check_all(config: &Config, listen: Duration) -> Vec<DeviceReport> {
    std::thread::scope(|s| {
        let g = s.spawn(|| check_gnss(config, listen));
        let l = s.spawn(|| check_lidar(config, listen));
        let m = s.spawn(|| check_motor(config, listen));
        [g, l, m]
            .into_iter()
            .zip(["GNSS receiver", "LiDAR", "motor driver"])
            .map(|(h, device)| {
                h.join().unwrap_or_else(|_| {
                    let mut r = DeviceReport::new(device, String::new());
                    r.fail("the check itself failed (a bug: please report it)");
                    r
                })
            })
            .collect()
    })
}

fn quality_name(q: FixQuality) -> &'static str {
    match q {
        FixQuality::NoFix => "no fix",
        FixQuality::Single => "single",
        FixQuality::Dgps => "DGPS",
        FixQuality::Sbas => "SBAS",
        FixQuality::Ppp => "PPP",
        FixQuality::RtkFloat => "RTK float",
        FixQuality::RtkFixed => "RTK fixed",
        FixQuality::DeadReckoning => "dead reckoning",
        FixQuality::Manual => "manual",
        FixQuality::Simulator => "simulator",
    }
}

/// The GNSS receiver on `[gnss] port`.
pub fn check_gnss(config: &Config, listen: Duration) -> DeviceReport {
    let c = &config.gnss;
    let mut r = DeviceReport::new("GNSS receiver", format!("{} at {} baud", c.port, c.baud));
    let mut opener = SerialOpener::from_config(c);
    let mut port = match opener.open() {
        Ok(p) => p,
        Err(e) => {
            r.fail(format!("cannot open {}: {e}{}", c.port, busy_hint(&e)));
            return r;
        }
    };
    r.ok("the port opens");
    // what waited in the buffer is old: the rate and the quality are of what comes now
    let _ = port.clear(serialport::ClearBuffer::Input);
    let clock = SystemClock::new();
    let mut decoder = GnssDecoder::new(c);
    let mut fixes: Vec<GnssFix> = Vec::new();
    let mut buf = vec![0u8; 4096];
    let started = Instant::now();
    let mut read_error = None;
    while started.elapsed() < listen {
        match std::io::Read::read(&mut port, &mut buf) {
            Ok(0) => {
                read_error = Some("the port closed (end of stream)".to_owned());
                break;
            }
            Ok(n) => decoder.feed_fixes(clock.now(), buf.get(..n).unwrap_or_default(), &mut |f| fixes.push(f)),
            Err(e) if matches!(e.kind(), std::io::ErrorKind::TimedOut | std::io::ErrorKind::WouldBlock) => {}
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => {
                read_error = Some(format!("read error: {e}"));
                break;
            }
        }
        decoder.poll(clock.now(), &mut |f| fixes.push(f));
    }
    let seconds = started.elapsed().as_secs_f64().max(1e-3);
    let counts = decoder.counts.clone();
    if let Some(e) = read_error {
        r.fail(e);
    }
    if counts.bytes == 0 {
        r.fail(format!(
            "no bytes in {seconds:.1} s: is the receiver powered, its output port enabled, the cable on {}?",
            c.port
        ));
        return r;
    }
    let sentences: u64 = counts.sentences.values().sum();
    if sentences == 0 {
        r.fail(format!(
            "{} bytes but no sentence decodes ({} noise bytes): a wrong baud rate ({} is set) or a format this reader does not know",
            counts.bytes, counts.noise_bytes, c.baud
        ));
        return r;
    }
    let names: Vec<String> = counts.sentences.iter().map(|(k, v)| format!("{k} {v}")).collect();
    r.ok(format!("{} bytes, {sentences} sentences in {seconds:.1} s: {}", counts.bytes, names.join(", ")));
    let errors = counts.error_total();
    if errors > 0 {
        let kinds: Vec<String> = counts.errors.iter().map(|(k, e)| format!("{k} {}", e.count)).collect();
        r.warn(format!("{errors} frames rejected ({})", kinds.join(", ")));
    }
    if fixes.is_empty() {
        r.fail("sentences but no fix: the receiver sends no position (GGA, BESTPOS, INSPVAX, $GPFPD, $GPCHC)");
        return r;
    }
    let rate = fix_rate_hz(&fixes, seconds);
    if rate < MIN_FIX_RATE_HZ {
        r.warn(format!(
            "{} fixes, {rate:.1} per second: the navigator expects about 10 Hz (slower fixes leave more to the odometer)",
            fixes.len()
        ));
    } else {
        r.ok(format!("{} fixes, {rate:.1} per second", fixes.len()));
    }
    let mut by_quality: std::collections::BTreeMap<&str, usize> = std::collections::BTreeMap::new();
    for f in &fixes {
        *by_quality.entry(quality_name(f.quality)).or_default() += 1;
    }
    let share: Vec<String> = by_quality.iter().map(|(k, v)| format!("{k} {v}")).collect();
    let last = fixes.last();
    let where_ =
        last.and_then(|f| f.position).map(|p| format!(" at {:.7}, {:.7}", p.lat_deg, p.lon_deg)).unwrap_or_default();
    let rtk = fixes.iter().filter(|f| f.quality == FixQuality::RtkFixed).count();
    if rtk == 0 {
        r.warn(format!(
            "no RTK fixed solution ({}){where_}: `run` waits for one to set its frame (open sky, the base station's corrections)",
            share.join(", ")
        ));
    } else {
        r.ok(format!("fix quality: {}{where_}", share.join(", ")));
        if let Some(s) = last.and_then(|f| f.horizontal_sigma_m) {
            r.ok(format!("horizontal σ {:.3} m as the receiver reports it", s));
        }
    }
    check_imu(&mut r, config, counts.imu_samples, seconds);
    if fixes.iter().any(|f| f.heading_true_deg.is_some() && f.heading_valid) {
        r.ok("INS heading present and valid");
    } else if fixes.iter().any(|f| f.heading_true_deg.is_some()) {
        r.warn("a heading, but the receiver does not vouch for it (INS not aligned): `run` needs it to set its frame");
    } else {
        r.warn("no heading: `run` sets its frame from the INS heading (HDT, INSPVAX, $GPFPD)");
    }
    r
}

/// The receiver's IMU sentences against `[imu]`: there and at their rate when the navigator reads
/// them, a note when it is set to ignore them.
fn check_imu(r: &mut DeviceReport, config: &Config, samples: u64, seconds: f64) {
    let imu = &config.imu;
    let rate = samples as f64 / seconds;
    match imu.source {
        ImuSource::None if samples > 0 => r.ok(format!(
            "{samples} IMU sentences ({rate:.0} per second), ignored: [imu] source = \"none\" (\"receiver\" gives the localizer the gyro)"
        )),
        ImuSource::None => {}
        ImuSource::Receiver if samples == 0 => r.warn(format!(
            "no IMU sentence ($GTIMU, $GPCHC): [imu] source = \"receiver\" expects {:.0} per second; without them the localizer turns on the tracks alone",
            imu.rate_hz
        )),
        ImuSource::Receiver if rate < 0.8 * imu.rate_hz => r.warn(format!(
            "{samples} IMU sentences, {rate:.0} per second: [imu] rate_hz = {:.0} (the receiver's output rate, or a line too slow for it)",
            imu.rate_hz
        )),
        ImuSource::Receiver => r.ok(format!("{samples} IMU sentences, {rate:.0} per second (the gyro the localizer uses)")),
    }
}

/// Fixes per second: by the receiver's own epoch times where it gives them (a day's wrap aside),
/// else by the count over the time listened.
fn fix_rate_hz(fixes: &[GnssFix], seconds: f64) -> f64 {
    let tod: Vec<u32> = fixes.iter().filter_map(|f| f.time_of_day_ms).collect();
    if let (Some(first), Some(last)) = (tod.first(), tod.last())
        && tod.len() >= 2
        && last > first
    {
        return (tod.len() - 1) as f64 / (f64::from(last - first) / 1000.0);
    }
    fixes.len() as f64 / seconds
}

fn busy_hint(e: &std::io::Error) -> &'static str {
    let text = e.to_string().to_lowercase();
    if text.contains("busy") || e.raw_os_error() == Some(16) {
        " (another program holds it: is the orchard-nav service running? stop it first)"
    } else if e.kind() == std::io::ErrorKind::PermissionDenied || text.contains("permission") {
        " (this user may not open it: a member of `dialout`?)"
    } else if e.kind() == std::io::ErrorKind::NotFound || text.contains("no such") {
        " (no such device: plugged in? the udev rules installed?)"
    } else {
        ""
    }
}

/// The LiDAR on `[lidar]`'s ports.
pub fn check_lidar(config: &Config, listen: Duration) -> DeviceReport {
    let c = &config.lidar;
    let mut r = DeviceReport::new(
        "LiDAR",
        format!(
            "{} on {}:{} and {}, from {}",
            c.model.name(),
            c.bind_address,
            c.msop_port,
            c.difop_port,
            c.source_address
        ),
    );
    let receiver = match LidarReceiver::bind(c) {
        Ok(rx) => rx,
        Err(e) => {
            r.fail(format!("cannot bind the ports: {e}"));
            return r;
        }
    };
    r.ok("the ports bind");
    let mut pipeline = match ScanPipeline::new(c, None) {
        Ok(p) => p,
        Err(e) => {
            r.fail(format!("the configuration: {e}"));
            return r;
        }
    };
    let (clock, stats) = (SystemClock::new(), ReceiverStats::default());
    let source = c.source();
    let mut foreign: std::collections::BTreeMap<String, u64> = std::collections::BTreeMap::new();
    let (mut accepted, mut socket_error) = (0u64, None);
    let started = Instant::now();
    let mut first_scan: Option<Instant> = None;
    let mut scans_after_first = 0u64;
    while started.elapsed() < listen {
        match receiver.receive(&clock, Duration::from_millis(50), &stats) {
            Ok(Some(d)) => {
                if let Some(want) = source
                    && d.src.is_none_or(|a| *a.ip() != want)
                {
                    let from = d.src.map_or("an IPv6 address".to_owned(), |a| a.ip().to_string());
                    *foreign.entry(from).or_default() += 1;
                    continue;
                }
                accepted += 1;
                if pipeline.push(&d).is_some() {
                    match first_scan {
                        None => first_scan = Some(Instant::now()),
                        Some(_) => scans_after_first += 1,
                    }
                }
            }
            Ok(None) => {}
            Err(e) => {
                socket_error = Some(e.to_string());
                break;
            }
        }
    }
    let seconds = started.elapsed().as_secs_f64().max(1e-3);
    if let Some(e) = socket_error {
        r.fail(format!("socket error: {e}"));
    }
    let malformed = ReceiverStats::get(&stats.malformed);
    let received = ReceiverStats::get(&stats.received);
    if received == 0 {
        r.fail(format!(
            "no datagram in {seconds:.1} s on ports {} and {}: is the LiDAR powered, its destination address this computer's and its ports these?",
            c.msop_port, c.difop_port
        ));
        return r;
    }
    if !foreign.is_empty() {
        let from: Vec<String> = foreign.iter().map(|(k, v)| format!("{v} from {k}")).collect();
        let text = format!("datagrams dropped for their sender ({}), as `run` drops them", from.join(", "));
        if accepted == 0 {
            r.fail(format!("{text}: [lidar] source_address is {} — is that the LiDAR's address?", c.source_address));
            return r;
        }
        r.warn(text);
    }
    if malformed > 0 {
        r.warn(format!("{malformed} datagrams of a length no {} packet has", c.model.name()));
    }
    if accepted == 0 {
        r.fail(format!("{received} datagrams, none of a {} packet", c.model.name()));
        return r;
    }
    let counts = pipeline.counts();
    let rate = accepted as f64 / seconds;
    r.ok(format!("{accepted} packets, {rate:.0} per second ({} device-info)", counts.device_info_packets));
    match counts.model {
        Some(m) if m == c.model => r.ok(format!("the packets are {}'s", m.name())),
        Some(m) => r.fail(format!("the packets are {}'s, but [lidar] model is {}", m.name(), c.model.name())),
        None => {
            r.fail(format!("no point packet decodes as any model this reader knows ({} configured)", c.model.name()))
        }
    }
    if !counts.errors.is_empty() {
        let kinds: Vec<String> =
            counts.errors.iter().map(|(k, e)| format!("{k} {} (first: {})", e.count, e.first_message)).collect();
        r.warn(format!("packets that did not decode: {}", kinds.join("; ")));
    }
    let scans = counts.scans;
    match first_scan {
        Some(t0) if scans_after_first > 0 => {
            let hz = scans_after_first as f64 / t0.elapsed().as_secs_f64().max(1e-3);
            if (SCAN_RATE_HZ.0..=SCAN_RATE_HZ.1).contains(&hz) {
                r.ok(format!("{} scans, {hz:.1} per second", scans.scans));
            } else {
                r.warn(format!(
                    "{} scans, {hz:.1} per second: the odometer expects about 10 Hz (600 rpm)",
                    scans.scans
                ));
            }
        }
        _ => r.fail(format!("packets but not two whole scans in {seconds:.1} s (the sensor not spinning?)")),
    }
    let loss = scans.lost_packets as f64 / (scans.packets + scans.lost_packets).max(1) as f64;
    if loss > MAX_LOSS {
        r.warn(format!(
            "{} packets lost ({:.1} %): the network or the receive buffer ([lidar] receive_buffer_bytes)",
            scans.lost_packets,
            loss * 100.0
        ));
    } else {
        r.ok(format!("{} packets lost", scans.lost_packets));
    }
    r
}

/// The motor driver of `[motor]`: it answers, both channels enable at zero speed, its faults.
pub fn check_motor(config: &Config, listen: Duration) -> DeviceReport {
    let c = &config.motor;
    let at = match c.transport {
        Transport::Slcan => format!("{:?} over SLCAN on {}, node {}", c.driver, c.port, c.node_id),
        Transport::Socketcan => format!("{:?} on {}, node {}", c.driver, c.can_interface, c.node_id),
    };
    let mut r = DeviceReport::new("motor driver", at);
    if c.dry_run {
        r.warn("[motor] dry_run = true: no driver is opened (run only logs the frames)");
        return r;
    }
    let clock: Arc<SystemClock> = Arc::new(SystemClock::new());
    let mut drive = match crate::motor::driver::open(c, clock.clone()) {
        Ok(d) => d,
        Err(e) => {
            let hint = busy_hint(&e.source);
            r.fail(format!("{e}{hint}"));
            return r;
        }
    };
    r.ok("the adapter opens");
    let started = Instant::now();
    let mut running_since: Option<Instant> = None;
    while started.elapsed() < listen {
        drive.set_command(TrackSpeeds::ZERO, clock.now());
        drive.turn(Duration::from_millis(5));
        let s = drive.status();
        if s.phase == DrivePhase::Running {
            let since = *running_since.get_or_insert_with(Instant::now);
            // a second of answers while enabled: telemetry and faults have been read
            if since.elapsed() > Duration::from_secs(1) {
                break;
            }
        }
        if s.phase == DrivePhase::Faulted && started.elapsed() > Duration::from_millis(500) {
            break;
        }
    }
    let seen = drive.status();
    let end = drive.shutdown();
    let answers = seen.counters.replies + seen.counters.heartbeats;
    if answers == 0 {
        r.fail(format!(
            "no answer in {:.1} s ({} requests sent, {} timed out): is the driver powered, the CAN bus wired and terminated, its bit rate {} kbit/s and node id {}?",
            started.elapsed().as_secs_f64(),
            seen.counters.frames_sent,
            seen.counters.reply_timeouts,
            c.can_bitrate_kbps,
            c.node_id
        ));
        return r;
    }
    r.ok(format!(
        "{answers} answers to {} requests ({} timed out, {} did not decode)",
        seen.counters.frames_sent, seen.counters.reply_timeouts, seen.counters.decode_errors
    ));
    if seen.counters.decode_errors > 0
        && let Some(e) = &seen.last_decode_error
    {
        r.warn(format!("answers that did not decode, the last: {e}"));
    }
    for (side, report) in ["left", "right"].iter().zip(seen.reports) {
        match report {
            Some(rep) if rep.fault => {
                r.fail(format!("the {side} channel reports a fault (status word {:#06x})", rep.word))
            }
            Some(rep) => r.ok(format!("the {side} channel: no fault (status word {:#06x})", rep.word)),
            None => r.warn(format!("no status report of the {side} channel")),
        }
    }
    match seen.phase {
        DrivePhase::Running => r.ok("both channels enable at zero speed"),
        DrivePhase::Faulted => r.fail("the driver is in a fault state"),
        p => r.fail(format!("the channels did not both confirm enabled ({p:?}; enabled {:?})", seen.enabled)),
    }
    let t = seen.telemetry;
    let mut parts = Vec::new();
    if let Some(v) = t.bus_voltage_raw {
        parts.push(format!("bus voltage {v} (raw)"));
    }
    if let Some(v) = t.temperature_raw {
        parts.push(format!("temperature {v} (raw)"));
    }
    if let [Some(a), Some(b)] = t.motor_rpm {
        parts.push(format!("motor speeds {a:.0} / {b:.0} rpm"));
    }
    if !parts.is_empty() {
        r.ok(parts.join(", "));
    }
    if end.phase == DrivePhase::Stopped {
        r.ok("disabled again, confirmed");
    } else {
        r.warn(format!("the disable was not confirmed ({:?})", end.phase));
    }
    r
}
