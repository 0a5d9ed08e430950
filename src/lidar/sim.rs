//! The RS-LiDAR-16's device twin: the simulated orchard in, the sensor's UDP payloads out — MSOP
//! packets of 24 firing sequences and a DIFOP about once a second, encoded by [`super::rs16`]
//! (the same code the vehicle's decoder is the inverse of), so that whatever decodes a real
//! sensor decodes the twin.
//!
//! **Geometry and timing** are the sensor's (`docs/specs/rslidar16.md` §3–4): 16 lasers fire
//! 2.8 µs apart, a sequence every 55.5 µs, the head turning at the scenario's rpm (600: 0.1998° per
//! sequence, ~1801.8 sequences and ~75 packets per turn). Each laser's ray leaves the lens centre
//! — 38.25 mm out from the rotation axis along the beam's azimuth — at its calibrated elevation
//! ([`UNIT_ELEVATIONS_E4_DEG`], a real unit's small offsets from the nominal ±15°, which the DIFOP
//! carries so that the decoder uses them). Every firing is cast from the vehicle's pose at its own
//! firing time (asked of `pose_at` at the first and last firing of each sequence, interpolated
//! between), so a scan taken while moving or turning is distorted as a real one is. The azimuth a
//! block reports is the encoder's: the true azimuth of its first firing rounded to 0.01°, from
//! which the decoder interpolates the others, with the same small error a real sensor's stream has.
//!
//! **What a firing returns** ([`RayIndex::cast`]): the first surface along the ray that sends light
//! back — ground, trunk, weed, or a leaf cluster or net that the ray's crossing happens to hit
//! (`foliage_density`, `hit_probability`). Then the sensor: a hit whose incidence on the ground or
//! a trunk is beyond `grazing_limit_deg` is lost with a probability rising linearly to 1 at 90°;
//! the range gets Gaussian noise of `range_sigma_m`, is cut at `max_range_m`, and is quantised to
//! `distance_resolution_m`; the intensity is the surface's reflectivity, shaded by incidence (leaves
//! and nets, whose orientation the spheres and planes do not model, get a fixed average shading)
//! and varied by 8 %. No return is sent as distance 0.
//!
//! **Randomness** comes from one ChaCha8 stream per MSOP packet (stream number = packet number,
//! key from the twin's seed): the output is a function of the seed, the world and the poses only —
//! not of how the caller slices time into [`LidarTwin::run_until`] calls.
//!
//! **Clock**: the sensor's own (UTC, as if PPS-synchronised) is `start_unix_s` + stamp. A packet's
//! header carries the time of its first firing; the packet leaves the sensor (its [`LidarPacket`]
//! stamp) when its last sequence ends, 1.332 ms later — the duration the decoder assumes. The first
//! DIFOP goes out at `start`, the next every `difop_period_s` (0: none, and the decoder falls back
//! on the nominal table and 0.5 cm).
//!
//! Not modelled: dual return, beam divergence and mixed pixels at edges, the sensor's own body,
//! rain and dust, intensity-dependent dropouts, rotation-speed jitter.

use nalgebra::{Matrix3, Vector3};
use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use std::io::Write;
use std::net::{Ipv4Addr, SocketAddrV4};
use std::time::Duration;

use super::pcap_writer::{Endpoint, PcapWriteError, UdpCaptureWriter};
use super::rs16::{self, Channel, Difop, EncodeError, Msop, PACKET_LEN, Rs16ReturnMode, RsTime};
use crate::sim::raycast::{RayHit, RayIndex, Surface, mix64};
use crate::sim::scenario::Scenario;
use crate::sim::vehicle::Pose3;
use crate::sim::world::World;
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

/// Calibrated reflectivity of each surface (RS-LiDAR-16 intensity, 0–255).
fn reflectivity(surface: Surface) -> f64 {
    match surface {
        Surface::Ground => 28.0,
        Surface::Trunk => 42.0,
        // leaves reflect about half of the 905 nm light
        Surface::Foliage => 95.0,
        Surface::Weed => 70.0,
        Surface::Net => 18.0,
    }
}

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

/// What the twin did with one firing, for tests and for the truth of what the sensor saw.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FiringTruth {
    pub stamp: Stamp,
    pub laser: u8,
    /// Azimuth of the firing in the sensor frame, degrees clockwise from x seen from above, [0, 360).
    pub azimuth_deg: f64,
    /// Lens centre and unit beam direction at the firing, orchard frame.
    pub origin: Vector3<f64>,
    pub direction: Vector3<f64>,
    /// The surface the beam met, before the sensor's own losses.
    pub hit: Option<RayHit>,
    /// The range sent (after noise, before quantisation); `None`: sent as no return.
    pub sent_range_m: Option<f64>,
}

/// Running totals.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LidarTwinCounts {
    pub firings: u64,
    /// Firings sent with a distance.
    pub returns: u64,
    /// Returns by [`Surface`] (in its declaration order: ground, trunk, foliage, weed, net).
    pub returns_by_surface: [u64; 5],
    /// Nothing within `max_range_m` sent light back.
    pub no_target: u64,
    /// Lost at grazing incidence.
    pub grazing_dropouts: u64,
    /// Pushed beyond `max_range_m` (or below 0) by the noise.
    pub noise_out_of_range: u64,
    pub msop_packets: u64,
    pub difop_packets: u64,
}

impl LidarTwinCounts {
    pub fn returns_from(&self, surface: Surface) -> u64 {
        self.returns_by_surface.get(surface_index(surface)).copied().unwrap_or(0)
    }
}

fn surface_index(s: Surface) -> usize {
    match s {
        Surface::Ground => 0,
        Surface::Trunk => 1,
        Surface::Foliage => 2,
        Surface::Weed => 3,
        Surface::Net => 4,
    }
}

/// Where the sensor is at one instant: world ← sensor rotation and the sensor origin (orchard
/// frame). The sensor's axes are the vehicle's.
#[derive(Debug, Clone, Copy, PartialEq)]
struct SensorPose {
    rotation: Matrix3<f64>,
    origin: Vector3<f64>,
}

#[derive(Debug, Clone, Copy)]
struct Beam {
    sin_el: f64,
    cos_el: f64,
}

/// The simulated RS-LiDAR-16.
#[derive(Debug)]
pub struct LidarTwin {
    index: RayIndex,
    mount_m: Vector3<f64>,
    beams: [Beam; 16],
    range_sigma_m: f64,
    max_range_m: f64,
    grazing_limit_rad: f64,
    grazing_limit_cos: f64,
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
    counts: LidarTwinCounts,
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

impl LidarTwin {
    /// The sensor of `scenario` (its `[lidar]`, the LiDAR's place on the vehicle, the leaves'
    /// density and the start of the UTC clock) looking at `world`; `seed` drives its noise and
    /// dropouts; `start` is the time of its first firing.
    pub fn new(scenario: &Scenario, world: &World, seed: u64, start: Stamp) -> Result<LidarTwin, LidarSimError> {
        let spec = &scenario.lidar;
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
        let unix0 = start_unix_ns(scenario.start_unix_s)
            .filter(|ns| RsTime::from_unix_ns(ns.saturating_add(start.as_nanos())).is_some())
            .ok_or(LidarSimError::Start(scenario.start_unix_s))?;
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
        Ok(LidarTwin {
            index: RayIndex::new(world, scenario.trees.foliage_density),
            mount_m: Vector3::from(scenario.vehicle.lidar_position_m),
            beams,
            range_sigma_m: spec.range_sigma_m,
            max_range_m: spec.max_range_m,
            grazing_limit_rad: spec.grazing_limit_deg.to_radians(),
            grazing_limit_cos: spec.grazing_limit_deg.to_radians().cos(),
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
            counts: LidarTwinCounts::default(),
        })
    }

    /// Emits, in time order, every packet due by `until` (an MSOP is due when its last firing
    /// sequence ends, 1.332 ms after its first firing). `pose_at(t)` gives the vehicle's pose
    /// (orchard frame) at time t; it is asked only for t in [the previous call's `until`, `until`),
    /// in increasing order.
    pub fn run_until(
        &mut self,
        until: Stamp,
        pose_at: &dyn Fn(Stamp) -> Pose3,
        out: &mut dyn FnMut(LidarPacket),
    ) -> Result<(), LidarSimError> {
        self.run(until, pose_at, out, &mut |_| {})
    }

    /// [`LidarTwin::run_until`], telling `observe` about every firing cast.
    pub fn run_until_observed(
        &mut self,
        until: Stamp,
        pose_at: &dyn Fn(Stamp) -> Pose3,
        out: &mut dyn FnMut(LidarPacket),
        observe: &mut dyn FnMut(&FiringTruth),
    ) -> Result<(), LidarSimError> {
        self.run(until, pose_at, out, observe)
    }

    pub fn counts(&self) -> LidarTwinCounts {
        self.counts
    }

    /// The spatial index the twin casts against.
    pub fn index(&self) -> &RayIndex {
        &self.index
    }

    /// Time of the first firing of sequence `n`.
    fn sequence_time(&self, n: u64) -> Stamp {
        Stamp(self.start.as_nanos().saturating_add(n.saturating_mul(self.sequence_ns)))
    }

    fn run<O: FnMut(&FiringTruth) + ?Sized>(
        &mut self,
        until: Stamp,
        pose_at: &dyn Fn(Stamp) -> Pose3,
        out: &mut dyn FnMut(LidarPacket),
        observe: &mut O,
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
                    self.first_pose = Some((n, self.sensor_pose(&pose_at(t_first))));
                }
                break;
            }
            let first = match self.first_pose.take() {
                Some((m, p)) if m == n => p,
                _ => self.sensor_pose(&pose_at(t_first)),
            };
            let last = self.sensor_pose(&pose_at(t_last));
            self.cast_sequence(n, t_first, first, last, observe)?;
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

    fn sensor_pose(&self, pose: &Pose3) -> SensorPose {
        let rotation = pose.rotation().into_inner();
        SensorPose { rotation, origin: rotation * self.mount_m + pose.position }
    }

    /// Casts the 16 firings of sequence `n` into the packet being built.
    fn cast_sequence<O: FnMut(&FiringTruth) + ?Sized>(
        &mut self,
        n: u64,
        t_first: Stamp,
        first: SensorPose,
        last: SensorPose,
        observe: &mut O,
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

            // the same four draws for every firing, whatever it hits
            let key = self.rng.next_u64();
            let noise: f64 = StandardNormal.sample(&mut self.rng);
            let u_loss: f64 = self.rng.random();
            let shade: f64 = StandardNormal.sample(&mut self.rng);

            let hit = self.index.cast(&lens, &direction, self.max_range_m, key);
            let sent = hit.and_then(|h| self.sense(&h, &direction, noise, u_loss, shade));
            let channel = match sent {
                Some((range_m, intensity)) => Channel::from_range_m(range_m as f32, intensity, self.resolution_m),
                None => Channel::default(),
            };
            if let Some(r) = self.msop.blocks.get_mut(block).and_then(|b| b.records.get_mut(half)?.get_mut(laser)) {
                *r = channel;
            }
            self.counts.firings += 1;
            if hit.is_none() {
                self.counts.no_target += 1;
            }
            if sent.is_some()
                && let Some(h) = hit
            {
                self.counts.returns += 1;
                if let Some(c) = self.counts.returns_by_surface.get_mut(surface_index(h.surface)) {
                    *c += 1;
                }
            }
            observe(&FiringTruth {
                stamp: Stamp(t_first.as_nanos() + laser as u64 * self.laser_step_ns),
                laser: laser as u8,
                azimuth_deg,
                origin: lens,
                direction,
                hit,
                sent_range_m: sent.map(|s| s.0),
            });
        }
        Ok(())
    }

    /// The sensor's response to a hit: (range, intensity), or `None` when lost.
    fn sense(
        &mut self,
        hit: &RayHit,
        direction: &Vector3<f64>,
        noise: f64,
        u_loss: f64,
        shade: f64,
    ) -> Option<(f64, u8)> {
        let cos_incidence = (-hit.normal.dot(direction)).clamp(0.0, 1.0);
        let shading = match hit.surface {
            Surface::Ground | Surface::Trunk => {
                if cos_incidence < self.grazing_limit_cos {
                    let beyond = cos_incidence.acos() - self.grazing_limit_rad;
                    let span = std::f64::consts::FRAC_PI_2 - self.grazing_limit_rad;
                    if span <= 0.0 || u_loss < beyond / span {
                        self.counts.grazing_dropouts += 1;
                        return None;
                    }
                }
                0.35 + 0.65 * cos_incidence
            }
            Surface::Foliage | Surface::Weed | Surface::Net => 0.7,
        };
        let range_m = hit.range_m + self.range_sigma_m * noise;
        if !(range_m > 0.0 && range_m <= self.max_range_m) {
            self.counts.noise_out_of_range += 1;
            return None;
        }
        let intensity = (reflectivity(hit.surface) * shading * (1.0 + 0.08 * shade)).round().clamp(1.0, 255.0) as u8;
        Some((range_m, intensity))
    }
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
