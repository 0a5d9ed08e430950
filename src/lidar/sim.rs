//! The RS-LiDAR-16's device twin, the half that belongs to the codec: the sensor's timing, beams and
//! packets. An [`Rs16Emitter`] turns the head, fires every laser at its time and direction, asks a
//! [`Scene`] what each firing returns, and packs the answers into MSOP packets — 24 firing sequences
//! each, encoded by [`super::rs16`] (the same code the vehicle's decoder is the inverse of) — with a
//! DIFOP about once a second, so that whatever decodes a real sensor decodes the twin. What a firing
//! meets in the orchard is the simulator's (`sim::lidar`).
//!
//! **Geometry and timing** are the sensor's (`docs/specs/rslidar16.md` §3–4): 16 lasers fire
//! 2.8 µs apart, a sequence every 55.5 µs, the head turning at the configured rpm (600: 0.1998° per
//! sequence, ~1801.8 sequences and ~75 packets per turn). Each laser's ray leaves the lens centre
//! — 38.25 mm out from the rotation axis along the beam's azimuth — at its calibrated elevation
//! ([`UNIT_ELEVATIONS_E4_DEG`], a real unit's small offsets from the nominal ±15°, which the DIFOP
//! carries so that the decoder uses them). Every firing is cast from the sensor's pose at its own
//! firing time (asked of `pose_at` at the first and last firing of each sequence, interpolated
//! between), so a scan taken while moving or turning is distorted as a real one is. The azimuth a
//! block reports is the encoder's: the true azimuth of its first firing rounded to 0.01°, from
//! which the decoder interpolates the others, with the same small error a real sensor's stream has.
//!
//! **Randomness** comes from one ChaCha8 stream per MSOP packet (stream number = packet number,
//! key from the twin's seed), handed to the scene for each firing: the output is a function of the
//! seed, the scene and the poses only — not of how the caller slices time into
//! [`Rs16Emitter::run_until`] calls.
//!
//! **Clock**: the sensor's own (UTC, as if PPS-synchronised) is `start_unix_s` + stamp. A packet's
//! header carries the time of its first firing; the packet leaves the sensor (its [`LidarPacket`]
//! stamp) when its last sequence ends, 1.332 ms later — the duration the decoder assumes. The first
//! DIFOP goes out at `start`, the next every `difop_period_s` (0: none, and the decoder falls back
//! on the nominal table and 0.5 cm).
//!
//! Not modelled: dual return, rotation-speed jitter.

use nalgebra::{Matrix3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::io::Write;
use std::net::{Ipv4Addr, SocketAddrV4};
use std::time::Duration;

use super::pcap_writer::{Endpoint, PcapWriteError, UdpCaptureWriter};
use super::rs16::{self, Channel, Difop, EncodeError, Msop, PACKET_LEN, Rs16ReturnMode, RsTime};
use crate::time::Stamp;

/// UDP ports the sensor sends to (and from).
pub const MSOP_PORT: u16 = 6699;
pub const DIFOP_PORT: u16 = 7788;
/// The sensor's factory addresses (spec §1) and the host it sends to.
pub const SENSOR_IP: Ipv4Addr = Ipv4Addr::new(192, 168, 1, 200);
pub const HOST_IP: Ipv4Addr = Ipv4Addr::new(192, 168, 1, 102);
/// RoboSense's OUI (40:2c:76, as in the RS-Helios-16P capture) and a host NIC.
pub const SENSOR_MAC: [u8; 6] = [0x40, 0x2C, 0x76, 0x08, 0x4A, 0xCC];
pub const HOST_MAC: [u8; 6] = [0x00, 0x1B, 0x21, 0x3A, 0x5C, 0x02];

/// Vertical angles of the simulated unit in packet (laser) order, 0.0001°: the example calibrated
/// unit of the spec (§3.2, from RoboSense's ROS driver), within 0.03° of the nominal ±15° in 2°
/// steps. The DIFOP carries them.
pub const UNIT_ELEVATIONS_E4_DEG: [i32; 16] = [
    -149_994, -129_766, -109_894, -89_750, -69_734, -49_900, -29_946, -9_918, 149_860, 129_630, 109_756, 89_960,
    69_945, 50_113, 29_803, 10_133,
];

/// Lens centre's distance from the rotation axis (spec §4.3; the decoder adds it back).
const LENS_RX_M: f64 = 0.038_25;
const SEQUENCES_PER_PACKET: u64 = 24;
/// MSOP byte 30 (0x01 is the RS-LiDAR-16 code in RoboSense's table; spec §2.1).
const MODEL_FLAG: u8 = 0x01;
/// The sensor's board temperature, 1/16 °C (41.5 °C).
const TEMPERATURE_SIXTEENTHS: i16 = 664;
/// Top-board firmware whose bytes 2–4 tell a decoder in "auto" the distance LSB (spec §2.5): any
/// other pattern than the four 1 cm ones means 0.5 cm.
const FIRMWARE_HALF_CM: [u8; 5] = [0x00, 0x06, 0x00, 0x03, 0x10];
const FIRMWARE_ONE_CM: [u8; 5] = [0x00, 0x55, 0xAA, 0x5A, 0x00];
/// Bottom-board firmware (≥ 08 02 09: dual return supported, spec §3).
const FIRMWARE_BOTTOM: [u8; 5] = [0x00, 0x08, 0x02, 0x09, 0x00];

/// Why the twin cannot start or go on.
#[derive(Debug, thiserror::Error)]
pub enum LidarSimError {
    #[error("lidar.rpm {0} is not 300, 600 or 1200")]
    Rpm(f64),
    #[error("lidar.distance_resolution_m {0} is not 0.005 or 0.01")]
    Resolution(f64),
    #[error("start_unix_s {0} is not a time the sensor's calendar (2000–2255) holds")]
    Start(f64),
    #[error("the sensor clock ({unix_ns} ns since 1970) ran past its calendar (2255)")]
    Clock { unix_ns: u64 },
    #[error("cannot encode a packet: {0}")]
    Encode(#[from] EncodeError),
    #[error(transparent)]
    Capture(#[from] PcapWriteError),
}

/// One UDP payload as the sensor sends it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LidarPacket {
    /// When it leaves the sensor: an MSOP when its last firing sequence ends, a DIFOP when due.
    pub stamp: Stamp,
    /// [`MSOP_PORT`] or [`DIFOP_PORT`].
    pub dst_port: u16,
    pub payload: [u8; PACKET_LEN],
}

impl LidarPacket {
    /// The sensor's and the host's ends of the datagram.
    pub fn endpoints(&self) -> (Endpoint, Endpoint) {
        (
            Endpoint { mac: SENSOR_MAC, addr: SocketAddrV4::new(SENSOR_IP, self.dst_port) },
            Endpoint { mac: HOST_MAC, addr: SocketAddrV4::new(HOST_IP, self.dst_port) },
        )
    }
}

/// Where the sensor is at one instant: world ← sensor rotation and the sensor origin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorPose {
    pub rotation: Matrix3<f64>,
    pub origin: Vector3<f64>,
}

#[derive(Debug, Clone, Copy)]
struct Beam {
    sin_el: f64,
    cos_el: f64,
}

/// One laser firing: when, which laser, and the ray it casts (world frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Firing {
    pub stamp: Stamp,
    pub laser: u8,
    /// Azimuth of the firing in the sensor frame, degrees clockwise from x seen from above, [0, 360).
    pub azimuth_deg: f64,
    /// Lens centre and unit beam direction.
    pub origin: Vector3<f64>,
    pub direction: Vector3<f64>,
}

/// What the sensor looks at: the range and intensity a firing returns, or `None` (no return). It
/// draws its random numbers from `rng`, the same count for every firing.
pub trait Scene {
    fn fire(&mut self, firing: &Firing, rng: &mut ChaCha8Rng) -> Option<(f64, u8)>;
}

/// The sensor's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rs16Settings {
    /// 300, 600 or 1200.
    pub rpm: f64,
    /// 0.005 or 0.01 m.
    pub distance_resolution_m: f64,
    /// Seconds between DIFOPs; 0 for none.
    pub difop_period_s: f64,
    /// UTC of stamp 0 (the sensor's PPS-synchronised clock).
    pub start_unix_s: f64,
}

/// Running totals.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct EmitterCounts {
    pub firings: u64,
    /// Firings sent with a distance.
    pub returns: u64,
    pub msop_packets: u64,
    pub difop_packets: u64,
}

/// The sensor's firing and packet machine; see the module docs.
#[derive(Debug)]
pub struct Rs16Emitter {
    beams: [Beam; 16],
    resolution_m: f32,
    sequence_ns: u64,
    laser_step_ns: u64,
    sequence_step_deg: f64,
    laser_step_deg: f64,
    /// (sin, cos) of each laser's azimuth lead over the sequence's first firing.
    laser_lead_sin_cos: [(f64, f64); 16],
    phase_deg: f64,
    start: Stamp,
    start_unix_ns: u64,
    difop: Difop,
    difop_period_ns: u64,
    rng_key: [u8; 32],
    // progress
    next_sequence: u64,
    msop: Msop,
    rng: ChaCha8Rng,
    /// The pose of the first firing of `next_sequence`, when it came before the last `until`.
    first_pose: Option<(u64, SensorPose)>,
    /// A finished MSOP not due yet.
    waiting: Option<LidarPacket>,
    difops_sent: u64,
    counts: EmitterCounts,
}

/// Nanoseconds since the Unix epoch of `start_unix_s`, if it is one.
pub fn start_unix_ns(start_unix_s: f64) -> Option<u64> {
    if !(0.0..1.8e10).contains(&start_unix_s) {
        return None;
    }
    let whole = start_unix_s.floor();
    let nanos = ((start_unix_s - whole) * 1e9).round() as u64;
    (whole as u64).checked_mul(1_000_000_000)?.checked_add(nanos)
}

impl Rs16Emitter {
    /// A sensor with `spec`; `seed` drives the scene's draws and the sensor's serial number and
    /// phase; `start` is the time of its first firing.
    pub fn new(spec: &Rs16Settings, seed: u64, start: Stamp) -> Result<Rs16Emitter, LidarSimError> {
        let rpm = spec.rpm;
        if ![300.0, 600.0, 1200.0].contains(&rpm) {
            return Err(LidarSimError::Rpm(rpm));
        }
        let top_firmware = if spec.distance_resolution_m == 0.005 {
            FIRMWARE_HALF_CM
        } else if spec.distance_resolution_m == 0.01 {
            FIRMWARE_ONE_CM
        } else {
            return Err(LidarSimError::Resolution(spec.distance_resolution_m));
        };
        let unix0 = start_unix_ns(spec.start_unix_s)
            .filter(|ns| RsTime::from_unix_ns(ns.saturating_add(start.as_nanos())).is_some())
            .ok_or(LidarSimError::Start(spec.start_unix_s))?;
        let sequence_ns = (f64::from(rs16::SEQUENCE_US) * 1e3).round() as u64;
        let laser_step_ns = (f64::from(rs16::LASER_STEP_US) * 1e3).round() as u64;
        let deg_per_ns = rpm / 60.0 * 360.0 * 1e-9;
        let mut beams = [Beam { sin_el: 0.0, cos_el: 1.0 }; 16];
        for (b, e) in beams.iter_mut().zip(UNIT_ELEVATIONS_E4_DEG) {
            let (s, c) = (f64::from(e) * 1e-4).to_radians().sin_cos();
            *b = Beam { sin_el: s, cos_el: c };
        }
        let difop = Difop {
            rpm: rpm as u16,
            lidar_ip: SENSOR_IP.octets(),
            host_ip: HOST_IP.octets(),
            mac: SENSOR_MAC,
            ports: [MSOP_PORT, MSOP_PORT, DIFOP_PORT, DIFOP_PORT],
            fov_start_cdeg: 0,
            fov_end_cdeg: 36_000,
            top_firmware,
            bottom_firmware: FIRMWARE_BOTTOM,
            serial: (mix64(seed) >> 16).to_be_bytes()[2..].try_into().unwrap_or([0; 6]),
            return_mode: Rs16ReturnMode::Strongest,
            time: RsTime::default(),
            vertical_angles: Some(UNIT_ELEVATIONS_E4_DEG),
        };
        let mut rng_key = [0u8; 32];
        for (i, chunk) in rng_key.chunks_exact_mut(8).enumerate() {
            chunk.copy_from_slice(&mix64(seed ^ mix64(i as u64)).to_le_bytes());
        }
        Ok(Rs16Emitter {
            beams,
            resolution_m: spec.distance_resolution_m as f32,
            sequence_ns,
            laser_step_ns,
            sequence_step_deg: deg_per_ns * sequence_ns as f64,
            laser_step_deg: deg_per_ns * laser_step_ns as f64,
            laser_lead_sin_cos: std::array::from_fn(|k| {
                (deg_per_ns * (k as u64 * laser_step_ns) as f64).to_radians().sin_cos()
            }),
            phase_deg: (mix64(seed.wrapping_add(1)) % 36_000) as f64 * 0.01,
            start,
            start_unix_ns: unix0,
            difop,
            difop_period_ns: (spec.difop_period_s * 1e9).round() as u64,
            rng_key,
            next_sequence: 0,
            msop: Msop::default(),
            rng: ChaCha8Rng::from_seed(rng_key),
            first_pose: None,
            waiting: None,
            difops_sent: 0,
            counts: EmitterCounts::default(),
        })
    }

    pub fn counts(&self) -> EmitterCounts {
        self.counts
    }

    /// Time of the first firing of sequence `n`.
    fn sequence_time(&self, n: u64) -> Stamp {
        Stamp(self.start.as_nanos().saturating_add(n.saturating_mul(self.sequence_ns)))
    }

    /// Emits, in time order, every packet due by `until` (an MSOP is due when its last firing
    /// sequence ends, 1.332 ms after its first firing). `pose_at(t)` gives the sensor's pose at time
    /// t; it is asked only for t in [the previous call's `until`, `until`), in increasing order.
    pub fn run_until(
        &mut self,
        until: Stamp,
        pose_at: &dyn Fn(Stamp) -> SensorPose,
        scene: &mut dyn Scene,
        out: &mut dyn FnMut(LidarPacket),
    ) -> Result<(), LidarSimError> {
        if let Some(p) = self.waiting.take() {
            if p.stamp > until {
                self.waiting = Some(p);
                return self.send_difops(until, false, out);
            }
            self.send_difops(p.stamp, true, out)?;
            self.counts.msop_packets += 1;
            out(p);
        }
        let last_laser_ns = 15 * self.laser_step_ns;
        loop {
            let n = self.next_sequence;
            let t_first = self.sequence_time(n);
            let t_last = Stamp(t_first.as_nanos().saturating_add(last_laser_ns));
            if t_last >= until {
                if t_first < until && self.first_pose.is_none_or(|(m, _)| m != n) {
                    self.first_pose = Some((n, pose_at(t_first)));
                }
                break;
            }
            let first = match self.first_pose.take() {
                Some((m, p)) if m == n => p,
                _ => pose_at(t_first),
            };
            let last = pose_at(t_last);
            self.cast_sequence(n, t_first, first, last, scene)?;
            self.next_sequence += 1;
            if self.next_sequence.is_multiple_of(SEQUENCES_PER_PACKET) {
                let packet = LidarPacket {
                    stamp: self.sequence_time(self.next_sequence),
                    dst_port: MSOP_PORT,
                    payload: self.msop.encode()?,
                };
                if packet.stamp > until {
                    self.waiting = Some(packet);
                    break;
                }
                self.send_difops(packet.stamp, true, out)?;
                self.counts.msop_packets += 1;
                out(packet);
            }
        }
        self.send_difops(until, false, out)
    }

    /// Sends the DIFOPs due before `t` (`strictly`) or at `t`.
    fn send_difops(&mut self, t: Stamp, strictly: bool, out: &mut dyn FnMut(LidarPacket)) -> Result<(), LidarSimError> {
        if self.difop_period_ns == 0 {
            return Ok(());
        }
        loop {
            let due =
                Stamp(self.start.as_nanos().saturating_add(self.difops_sent.saturating_mul(self.difop_period_ns)));
            if due > t || (strictly && due == t) {
                return Ok(());
            }
            self.difop.time = self.sensor_time(due)?;
            let payload = self.difop.encode()?;
            self.difops_sent += 1;
            self.counts.difop_packets += 1;
            out(LidarPacket { stamp: due, dst_port: DIFOP_PORT, payload });
        }
    }

    fn sensor_time(&self, t: Stamp) -> Result<RsTime, LidarSimError> {
        let unix_ns = self.start_unix_ns.saturating_add(t.as_nanos());
        RsTime::from_unix_ns(unix_ns).ok_or(LidarSimError::Clock { unix_ns })
    }

    /// Casts the 16 firings of sequence `n` into the packet being built.
    fn cast_sequence(
        &mut self,
        n: u64,
        t_first: Stamp,
        first: SensorPose,
        last: SensorPose,
        scene: &mut dyn Scene,
    ) -> Result<(), LidarSimError> {
        let in_packet = (n % SEQUENCES_PER_PACKET) as usize;
        if in_packet == 0 {
            self.msop = Msop {
                time: self.sensor_time(t_first)?,
                model_flag: MODEL_FLAG,
                temperature_sixteenths: TEMPERATURE_SIXTEENTHS,
                ..Msop::default()
            };
            self.rng = ChaCha8Rng::from_seed(self.rng_key);
            self.rng.set_stream(n / SEQUENCES_PER_PACKET);
        }
        let azimuth0_deg = (self.phase_deg + n as f64 * self.sequence_step_deg).rem_euclid(360.0);
        let (block, half) = (in_packet / 2, in_packet % 2);
        if half == 0
            && let Some(b) = self.msop.blocks.get_mut(block)
        {
            // the encoder's reading at the block's first firing
            b.azimuth_cdeg = ((azimuth0_deg * 100.0).round() as i64).rem_euclid(36_000) as u16;
        }
        let (sin0, cos0) = azimuth0_deg.to_radians().sin_cos();
        let d_rotation = last.rotation - first.rotation;
        let d_origin = last.origin - first.origin;
        for laser in 0..16usize {
            let f = laser as f64 / 15.0;
            let rotation = first.rotation + d_rotation * f;
            let origin = first.origin + d_origin * f;
            let azimuth_deg = (azimuth0_deg + laser as f64 * self.laser_step_deg).rem_euclid(360.0);
            // sin and cos of the sequence's azimuth plus the laser's lead
            let (sin_l, cos_l) = self.laser_lead_sin_cos.get(laser).copied().unwrap_or((0.0, 1.0));
            let (sin_a, cos_a) = (sin0 * cos_l + cos0 * sin_l, cos0 * cos_l - sin0 * sin_l);
            let beam = self.beams.get(laser).copied().unwrap_or(Beam { sin_el: 0.0, cos_el: 1.0 });
            // REP-103 sensor axes, azimuth clockwise from x: y = −sin
            let d_sensor = Vector3::new(beam.cos_el * cos_a, -beam.cos_el * sin_a, beam.sin_el);
            let lens_sensor = Vector3::new(LENS_RX_M * cos_a, -LENS_RX_M * sin_a, 0.0);
            let direction = (rotation * d_sensor).normalize();
            let lens = origin + rotation * lens_sensor;

            let firing = Firing {
                stamp: Stamp(t_first.as_nanos() + laser as u64 * self.laser_step_ns),
                laser: laser as u8,
                azimuth_deg,
                origin: lens,
                direction,
            };
            let sent = scene.fire(&firing, &mut self.rng);
            let channel = match sent {
                Some((range_m, intensity)) => Channel::from_range_m(range_m as f32, intensity, self.resolution_m),
                None => Channel::default(),
            };
            if let Some(r) = self.msop.blocks.get_mut(block).and_then(|b| b.records.get_mut(half)?.get_mut(laser)) {
                *r = channel;
            }
            self.counts.firings += 1;
            if sent.is_some() {
                self.counts.returns += 1;
            }
        }
        Ok(())
    }
}

/// SplitMix64's finaliser: a bijective mix, each output bit depending on every input bit (seeds from
/// seeds, and the ray caster's per-ray choices).
#[inline]
pub fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Writes the twin's packets as a capture: Ethernet/IPv4/UDP from the sensor to the host, each
/// record at the UTC the sensor's clock says (`start_unix_s` + stamp).
pub struct LidarPcapWriter<W: Write> {
    writer: UdpCaptureWriter<W>,
    start_unix_ns: u64,
}

impl<W: Write> LidarPcapWriter<W> {
    pub fn new(writer: W, start_unix_s: f64) -> Result<LidarPcapWriter<W>, LidarSimError> {
        let start_unix_ns = start_unix_ns(start_unix_s).ok_or(LidarSimError::Start(start_unix_s))?;
        Ok(LidarPcapWriter { writer: UdpCaptureWriter::new(writer)?, start_unix_ns })
    }

    pub fn write(&mut self, packet: &LidarPacket) -> Result<(), LidarSimError> {
        let time = Duration::from_nanos(self.start_unix_ns.saturating_add(packet.stamp.as_nanos()));
        let (src, dst) = packet.endpoints();
        self.writer.write(time, &src, &dst, &packet.payload)?;
        Ok(())
    }

    pub fn into_inner(self) -> W {
        self.writer.into_inner()
    }
}
