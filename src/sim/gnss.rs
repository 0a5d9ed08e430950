//! The receiver twin: the vehicle's true trajectory in, the bytes an RTK-GNSS/INS receiver sends out,
//! at its rate, in its format, with the errors an orchard gives it.
//!
//! The twin owns no format: each epoch becomes a [`Report`], which the encoders beside the parsers
//! write ([`gnss::sim`](crate::gnss::sim)); every quality it reports is what the decoder's own tables
//! make of the code written, so a test that decodes the twin's bytes tests the code the vehicle runs.
//!
//! Per epoch (whole multiples of the period since stamp 0):
//! 1. **Truth.** The antenna phase centre is the lever arm turned by the full 3-D pose, so roll and
//!    pitch move it; latitude/longitude and the true heading of the vehicle's x axis come from the
//!    orchard frame ([`OdomFrame::odom_pose_to_geo`], meridian convergence included); the height is
//!    ellipsoidal (`origin_height_m` + z), and GGA/BESTPOS split it into MSL height and a geoid
//!    separation.
//! 2. **Quality.** A state machine driven by [`World::sky`] at the antenna. RTK fixed in the open.
//!    Under a net, fixed is lost `loss_delay_s` after the first epoch under it; then float, DGPS and
//!    single as the time under cover grows (the length of each phase drawn per outage). Out in the
//!    open again the solution is float within a second and fixed only after `reacquire_s` (× 1–1.5,
//!    drawn) of continuous open sky. Near the canopy, only if `canopy_loss_per_s` > 0: fixed is lost
//!    at that rate, float is the best it gets, and reacquisition waits for open sky. Beside the rows,
//!    `wrong_fix_per_min` starts wrong fixes: "RTK fixed" with a 0.5–1 m offset and a small reported
//!    σ for `wrong_fix_duration_s`, then the receiver notices, drops to float, and refixes in 1–3 s.
//! 3. **Errors.** Fixed: a Gauss–Markov error of 2 s correlation (64 % of the variance: RTK errors
//!    are not white at 10 Hz) plus white noise, horizontal σ = `rtk_sigma_m` (√(σ_e² + σ_n²)).
//!    Otherwise: multipath bias as a Gauss–Markov random walk of correlation time
//!    `multipath_correlation_s` whose σ grows from `multipath_min_m` towards `multipath_max_m` with
//!    the time under cover (in the open, bias and σ also relax at 4 s: the float solution converges
//!    while it waits for the fix), jumps (`jump_rate_per_s`, ~`jump_m`) added
//!    to it so they decay with it, and white noise by solution (float 2 cm, DGPS 6 cm, single 15 cm
//!    per axis: receivers filter their output, so the error is mostly slow). The bias is gone when
//!    fixed returns: the position snaps back, as real ones do.
//! 4. **Heading, attitude, velocity.** Heading noise `heading_sigma_deg`; while RTK is out a bias
//!    drifting at ±(0.5–1.5)·`heading_drift_deg_per_min`, converging back (5 s) once fixed. Pitch
//!    and roll as an INS reports them (nose up, right side down positive) with 0.05° noise; velocity
//!    from the true antenna track with 1–5 cm/s noise.
//! 5. **Reported σ.** What the receiver believes: `rtk_sigma_m` when fixed — wrong fixes included,
//!    that is the point of them —, the solution's white noise and 70 % of the multipath σ otherwise
//!    (receivers are optimistic under multipath); ±10 % jitter epoch to epoch.
//! 6. **Timing.** The bytes leave after an output latency (`output_latency_ms` + up to
//!    `latency_jitter_ms`) and take 10 bits a byte at `baud` (8N1); an epoch that is ready while the
//!    previous one is still being sent waits for the line. The stamp is the last byte's receive
//!    time, as the serial reader would stamp it.
//!
//! Determinism: every random number comes from the seed through one ChaCha stream per process
//! (fixed noise, multipath, quality events, INS, serial line), and each epoch draws the same count
//! from each stream whatever the state, so turning one effect on does not reshuffle the others.
//! `pose_at` is only asked for times at or before the epoch's, so a [`TruthBuffer`] that holds the
//! trajectory up to `until` answers every question exactly.
//!
//! [`OdomFrame::odom_pose_to_geo`]: crate::geo::OdomFrame::odom_pose_to_geo
//! [`TruthBuffer`]: crate::sim::truth::TruthBuffer
//! [`World::sky`]: crate::sim::world::World::sky
//! [`Report`]: crate::gnss::sim::Report

use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use std::collections::VecDeque;

use super::imu::{ImuOutput, ImuTwin};
use super::scenario::GnssSimSpec;
use super::vehicle::Pose3;
use super::world::{Sky, World};
use crate::geo::{GeoError, GeoPoint, Pose2};
use crate::gnss::imu::{G_MPS2, SignedAxis};
use crate::gnss::sim::{ATTITUDE_SIGMA_DEG, Encoding, EpochTime, ImuReport, Report, Solution, epoch_time};
use crate::msg::FixQuality;
use crate::time::Stamp;

/// How the receiver is wired and where the orchard lies vertically; not part of the scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct ReceiverOptions {
    /// Baud rate of the output port (8N1: 10 bits a byte on the line).
    pub baud: u32,
    /// From the epoch to the first byte on the line.
    pub output_latency_ms: f64,
    /// Uniform extra latency, 0 to this.
    pub latency_jitter_ms: f64,
    /// Ellipsoidal height of the orchard frame's z = 0.
    pub origin_height_m: f64,
    /// Geoid separation N (ellipsoidal height = MSL height + N), written in GGA and BESTPOS.
    pub geoid_separation_m: f64,
    /// NMEA talker ("GN": several constellations).
    pub talker: String,
    /// Dual-antenna baseline written in `$GPFPD`.
    pub baseline_m: f64,
}

impl Default for ReceiverOptions {
    fn default() -> Self {
        ReceiverOptions {
            baud: 115_200,
            output_latency_ms: 15.0,
            latency_jitter_ms: 5.0,
            // the default orchard near Beijing: ≈ 40 m above sea level, a geoid separation of the size
            // found there
            origin_height_m: 30.5,
            geoid_separation_m: -9.5,
            talker: "GN".into(),
            baseline_m: 0.8,
        }
    }
}

/// What the twin sent for one epoch and what it knows about it.
#[derive(Debug, Clone, PartialEq)]
pub struct EpochOutput {
    /// The measurement time (a whole multiple of the period).
    pub epoch: Stamp,
    /// Receive time of the last byte.
    pub stamp: Stamp,
    /// Everything the receiver sent for the epoch, sentences in order.
    pub bytes: Vec<u8>,
    pub solution: Solution,
    /// The quality the sentences say, as the decoder's tables read them (`$GPFPD` has no DGPS: it
    /// says single).
    pub quality: FixQuality,
    /// "RTK fixed" with an offset.
    pub wrong_fix: bool,
    /// The sky at the antenna.
    pub sky: Sky,
    /// True antenna phase centre in the orchard frame.
    pub antenna_m: [f64; 3],
    pub true_position: GeoPoint,
    /// Ellipsoidal.
    pub true_height_m: f64,
    /// The position in the sentences, before the format rounds it.
    pub reported_position: GeoPoint,
    pub reported_height_m: f64,
    /// Reported − true antenna position, east and north.
    pub error_m: [f64; 2],
    pub error_up_m: f64,
    /// The σ the receiver reports: east, north, up.
    pub reported_sigma_m: [f64; 3],
    pub true_heading_deg: f64,
    pub reported_heading_deg: f64,
}

impl EpochOutput {
    /// Reported − true heading, in (−180, 180].
    pub fn heading_error_deg(&self) -> f64 {
        let d = (self.reported_heading_deg - self.true_heading_deg).rem_euclid(360.0);
        if d > 180.0 { d - 360.0 } else { d }
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GnssSimError {
    #[error("the antenna at ({x_m:.1}, {y_m:.1}) m cannot be placed on the globe: {source}")]
    Geo { x_m: f64, y_m: f64, source: GeoError },
    #[error("receiver rate {0} Hz: not a positive rate of at most 100 Hz")]
    Rate(f64),
    #[error("baud rate {0}: too slow for any receiver")]
    Baud(u32),
    #[error(
        "the receiver's sentences need {bytes_per_s:.0} bytes/s, {percent:.0} % of a {baud} baud line (at most 90 %): raise [gnss] baud or lower [imu] output_hz or [gnss] rate_hz"
    )]
    LineBudget { bytes_per_s: f64, percent: f64, baud: u32 },
    #[error("[imu] output_hz {output_hz}: not a whole fraction of [imu] rate_hz {rate_hz}")]
    ImuOutputRate { output_hz: f64, rate_hz: f64 },
}

/// What the receiver's serial line carries.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ReceiverEvent<'a> {
    /// An epoch; with a format that writes its own sentences, when they have left the line (its
    /// `stamp` is then the last byte's receive time), else when it is computed.
    Epoch(&'a EpochOutput),
    /// A sample of the receiver's IMU (what the IMU twin measured).
    Imu(&'a ImuOutput),
    /// Bytes that left the line, `stamp` the receive time of their last byte.
    Bytes { stamp: Stamp, bytes: &'a [u8] },
}

/// A sentence waiting for the line.
#[derive(Debug, Clone)]
struct Pending {
    ready: Stamp,
    seq: u64,
    bytes: Vec<u8>,
    epoch: Option<Box<EpochOutput>>,
}

/// The receiver's IMU: the twin measuring the truth, and the output it makes of its samples.
#[derive(Debug, Clone)]
struct ReceiverImu {
    twin: ImuTwin,
    /// Samples averaged into one sentence; `None`: the receiver sends none.
    every: Option<u32>,
    sum_gyro: [f64; 3],
    sum_accel: [f64; 3],
    count: u32,
    /// The receiver's axes as the vehicle's (`[imu] axes`).
    axes: [SignedAxis; 3],
    latency: ChaCha8Rng,
}

/// The epoch's errors, held until the next: what `$GPCHC` reports between epochs, the solution of
/// the latest carried to the sample's time.
#[derive(Debug, Clone, Copy)]
struct Held {
    report: Report,
    error_m: [f64; 3],
    heading_error_deg: f64,
    attitude_noise_deg: [f64; 2],
    velocity_error_mps: [f64; 3],
}

/// The truth at the antenna at one time.
struct AntennaTruth {
    p: Vector3<f64>,
    position: GeoPoint,
    heading_deg: f64,
    height_m: f64,
    velocity_enu_mps: [f64; 3],
}

/// Latency of an IMU sentence (ms): from the sample to the first byte on the line.
const IMU_LATENCY_MS: f64 = 2.0;
const IMU_LATENCY_JITTER_MS: f64 = 1.0;
/// The IMU's temperature in its sentences.
const IMU_TEMPERATURE_C: f64 = 40.0;
/// Share of the line's capacity the receiver's output may use.
const MAX_LINE_LOAD: f64 = 0.9;

/// A first-order Gauss–Markov process: x ← φx + σ√(1 − φ²)·w, φ = e^(−dt/τ); stationary σ.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct GaussMarkov {
    value: f64,
}

impl GaussMarkov {
    fn step(&mut self, dt_s: f64, tau_s: f64, sigma: f64, w: f64) {
        let phi = if tau_s > 0.0 { (-dt_s / tau_s).exp() } else { 0.0 };
        self.value = phi * self.value + sigma * (1.0 - phi * phi).sqrt() * w;
    }
}

/// The random numbers of one epoch, all drawn whatever the state.
#[derive(Debug, Clone, Copy)]
struct Draws {
    fixed_gm: [f64; 3],
    fixed_white: [f64; 3],
    mp_gm: [f64; 3],
    mp_white: [f64; 3],
    jump: [f64; 3],
    jump_up: f64,
    /// Quality events: wrong fix (start, direction, size), canopy loss, outage phases (float,
    /// DGPS, reacquire), heading drift (sign, size), refix after a wrong fix.
    event: [f64; 10],
    ins: [f64; 7],
    sigma_jitter: f64,
    latency: f64,
    satellites: f64,
}

/// One ChaCha stream per process.
#[derive(Debug, Clone)]
struct Streams {
    fixed: ChaCha8Rng,
    multipath: ChaCha8Rng,
    events: ChaCha8Rng,
    ins: ChaCha8Rng,
    line: ChaCha8Rng,
}

fn stream(seed: u64, n: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(n);
    r
}

fn normals<const N: usize>(r: &mut ChaCha8Rng) -> [f64; N] {
    std::array::from_fn(|_| StandardNormal.sample(r))
}

fn uniforms<const N: usize>(r: &mut ChaCha8Rng) -> [f64; N] {
    std::array::from_fn(|_| r.random::<f64>())
}

impl Streams {
    fn draw(&mut self) -> Draws {
        Draws {
            fixed_gm: normals(&mut self.fixed),
            fixed_white: normals(&mut self.fixed),
            mp_gm: normals(&mut self.multipath),
            mp_white: normals(&mut self.multipath),
            jump: uniforms(&mut self.multipath),
            jump_up: StandardNormal.sample(&mut self.multipath),
            event: uniforms(&mut self.events),
            ins: normals(&mut self.ins),
            sigma_jitter: StandardNormal.sample(&mut self.ins),
            latency: self.line.random::<f64>(),
            satellites: StandardNormal.sample(&mut self.line),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct WrongFix {
    offset_en_m: [f64; 2],
    until: Stamp,
}

/// The quality state machine.
#[derive(Debug, Clone, PartialEq)]
struct QualityState {
    fixed: bool,
    /// While fixed: the first epoch of the current stretch under a net.
    net_since: Option<Stamp>,
    /// While not fixed: time under a net during this outage (from the first epoch under it, so the
    /// loss delay counts), the first epoch of the current stretch of open sky, and how long the
    /// receiver needs of it.
    cover_s: f64,
    clear_since: Option<Stamp>,
    reacquire_s: f64,
    /// Length of the outage's float and DGPS phases under cover.
    float_s: f64,
    dgps_s: f64,
    solution: Solution,
    wrong: Option<WrongFix>,
    heading_drift_deg_per_s: f64,
    outage_s: f64,
}

/// Within this distance of a canopy edge the antenna is "beside the rows" (where wrong fixes
/// happen): a lane between rows is 0.65 m from both canopies with the default scenario.
const BESIDE_ROWS_M: f64 = 1.5;
/// Correlation time of the RTK fixed error and its share of the variance.
const FIXED_TAU_S: f64 = 2.0;
const FIXED_CORRELATED_SHARE: f64 = 0.64;
/// The heading bias converges back at this time constant once fixed returns.
const HEADING_RECOVERY_S: f64 = 5.0;
/// Out of cover, the float solution's bias and σ relax at this time constant.
const OPEN_CONVERGENCE_S: f64 = 4.0;
/// Step of the velocity's backward difference.
const VELOCITY_STEP_S: f64 = 0.05;
const BITS_PER_BYTE: f64 = 10.0;
const WGS84_A_M: f64 = 6_378_137.0;
const WGS84_F: f64 = 1.0 / 298.257_223_563;

/// White noise of the position, per horizontal axis.
fn white_sigma_m(solution: Solution, rtk_sigma_m: f64) -> f64 {
    match solution {
        Solution::RtkFixed => rtk_sigma_m / std::f64::consts::SQRT_2,
        Solution::RtkFloat => 0.02,
        Solution::Dgps => 0.06,
        Solution::Single => 0.15,
    }
}

/// `p` moved by `east_m`, `north_m` on the ellipsoid (local radii of curvature; exact to 1e-7 m for
/// metre offsets).
fn offset_en(p: GeoPoint, east_m: f64, north_m: f64) -> GeoPoint {
    let e2 = WGS84_F * (2.0 - WGS84_F);
    let phi = p.lat_deg.to_radians();
    let w = (1.0 - e2 * phi.sin().powi(2)).sqrt();
    let meridian_m = WGS84_A_M * (1.0 - e2) / w.powi(3);
    let prime_vertical_m = WGS84_A_M / w;
    GeoPoint::new(
        p.lat_deg + (north_m / meridian_m).to_degrees(),
        p.lon_deg + (east_m / (prime_vertical_m * phi.cos())).to_degrees(),
    )
}

/// The RTK-GNSS/INS receiver twin.
#[derive(Debug, Clone)]
pub struct ReceiverTwin {
    spec: GnssSimSpec,
    options: ReceiverOptions,
    encoding: Encoding,
    antenna_m: Vector3<f64>,
    period_ns: u64,
    start_ms: i64,
    next_epoch: u64,
    streams: Streams,
    state: QualityState,
    fixed_error: [GaussMarkov; 3],
    multipath: [GaussMarkov; 3],
    /// σ of the multipath process: follows the target up at once and back down at its correlation
    /// time (the receiver's covariance converges as slowly as the bias does).
    multipath_sigma_m: f64,
    heading_bias_deg: f64,
    satellite_offset: f64,
    line_free: Stamp,
    imu: Option<ReceiverImu>,
    pending: VecDeque<Pending>,
    seq: u64,
    held: Option<Held>,
}

impl ReceiverTwin {
    /// Dates the receiver's epochs from `start_unix_s` (UTC at simulated time 0) from now on: the
    /// live vehicle reports the wall clock's time, as a real receiver does.
    pub fn set_start_unix_s(&mut self, start_unix_s: f64) {
        self.start_ms = (start_unix_s * 1000.0).round() as i64;
    }

    /// A receiver whose antenna phase centre sits at `antenna_m` in the vehicle frame, with stamp 0
    /// at `start_unix_s` (UTC) and the default wiring ([`ReceiverOptions`]). It starts RTK fixed, as
    /// after an initialisation in the open; started under a net it loses the fix after the loss delay.
    pub fn new(spec: &GnssSimSpec, antenna_m: [f64; 3], seed: u64, start_unix_s: f64) -> Result<Self, GnssSimError> {
        let options = ReceiverOptions { baud: spec.baud, ..ReceiverOptions::default() };
        Self::with_options(spec, antenna_m, seed, start_unix_s, options)
    }

    pub fn with_options(
        spec: &GnssSimSpec,
        antenna_m: [f64; 3],
        seed: u64,
        start_unix_s: f64,
        options: ReceiverOptions,
    ) -> Result<Self, GnssSimError> {
        if !(spec.rate_hz.is_finite() && spec.rate_hz > 0.0 && spec.rate_hz <= 100.0) {
            return Err(GnssSimError::Rate(spec.rate_hz));
        }
        if options.baud < 1200 {
            return Err(GnssSimError::Baud(options.baud));
        }
        let encoding = Encoding {
            format: spec.format,
            talker: options.talker.clone(),
            geoid_separation_m: options.geoid_separation_m,
            baseline_m: options.baseline_m,
        };
        Ok(ReceiverTwin {
            spec: spec.clone(),
            options,
            encoding,
            antenna_m: Vector3::from(antenna_m),
            period_ns: (1e9 / spec.rate_hz).round() as u64,
            start_ms: (start_unix_s * 1000.0).round() as i64,
            next_epoch: 0,
            streams: Streams {
                fixed: stream(seed, 1),
                multipath: stream(seed, 2),
                events: stream(seed, 3),
                ins: stream(seed, 4),
                line: stream(seed, 5),
            },
            state: QualityState {
                fixed: true,
                net_since: None,
                cover_s: 0.0,
                clear_since: None,
                reacquire_s: spec.reacquire_s,
                float_s: 0.0,
                dgps_s: 0.0,
                solution: Solution::RtkFixed,
                wrong: None,
                heading_drift_deg_per_s: 0.0,
                outage_s: 0.0,
            },
            fixed_error: [GaussMarkov::default(); 3],
            multipath: [GaussMarkov::default(); 3],
            multipath_sigma_m: spec.multipath_min_m,
            heading_bias_deg: 0.0,
            satellite_offset: 0.0,
            line_free: Stamp::ZERO,
            imu: None,
            pending: VecDeque::new(),
            seq: 0,
            held: None,
        })
    }

    /// Puts the receiver's IMU in the receiver: `twin` measures, and `output_hz` times a second the
    /// mean of its samples goes out on the line (`$GTIMU`, or `$GPCHC` with the solution), in the
    /// receiver's `axes` (0: the receiver sends none). Refused when the line cannot carry it with the
    /// epochs ([`Self::line_load`]).
    pub fn attach_imu(
        &mut self,
        twin: ImuTwin,
        output_hz: f64,
        axes: [SignedAxis; 3],
        seed: u64,
    ) -> Result<(), GnssSimError> {
        let rate_hz = 1e9 / twin.period().as_nanos() as f64;
        let every = rate_hz / output_hz;
        let whole = every >= 1.0 - 1e-9 && (every - every.round()).abs() < 1e-6;
        if !(output_hz == 0.0 || (output_hz.is_finite() && output_hz > 0.0 && whole)) {
            return Err(GnssSimError::ImuOutputRate { output_hz, rate_hz });
        }
        self.imu = Some(ReceiverImu {
            twin,
            every: (output_hz > 0.0).then(|| every.round() as u32),
            sum_gyro: [0.0; 3],
            sum_accel: [0.0; 3],
            count: 0,
            axes,
            latency: stream(seed, 6),
        });
        let (bytes_per_s, capacity) = self.line_load(output_hz);
        if bytes_per_s > MAX_LINE_LOAD * capacity {
            return Err(GnssSimError::LineBudget {
                bytes_per_s,
                percent: 100.0 * bytes_per_s / capacity,
                baud: self.options.baud,
            });
        }
        Ok(())
    }

    /// The bytes per second the receiver's sentences need (its epochs at their rate, its IMU
    /// sentences at `imu_hz`, each as long as a typical one in the orchard) and the line's capacity
    /// (10 bits a byte).
    pub fn line_load(&self, imu_hz: f64) -> (f64, f64) {
        let time = epoch_time(1_715_679_000_000);
        let report = Report {
            solution: Solution::RtkFixed,
            time,
            position: GeoPoint::new(-40.178_612_345, -116.449_712_345),
            height_m: -130.512,
            sigma_m: [0.0085, 0.0091, 0.0203],
            heading_deg: 359.987,
            heading_sigma_deg: 0.15,
            pitch_deg: -10.123,
            roll_deg: -10.456,
            velocity_enu_mps: [-0.2931, -0.0612, -0.0012],
            satellites: 24,
            hdop: 0.55,
            diff_age_s: Some(1.3),
        };
        let imu =
            ImuReport { time, gyro_dps: [-10.1234; 3], accel_g: [-0.0123, -0.0045, -0.9987], temperature_c: 40.0 };
        let epoch = self.encoding.encode(&report).len() as f64 * self.spec.rate_hz;
        let imu_bytes = self.encoding.encode_imu(Some(&report), &imu).map_or(0, |s| s.len());
        let sends = self.imu.as_ref().is_some_and(|i| i.every.is_some());
        let sentences = if sends { imu_bytes as f64 * imu_hz } else { 0.0 };
        (epoch + sentences, f64::from(self.options.baud) / BITS_PER_BYTE)
    }

    /// The period between epochs.
    pub fn period(&self) -> std::time::Duration {
        std::time::Duration::from_nanos(self.period_ns)
    }

    /// Time of the next epoch to be produced.
    pub fn next_epoch(&self) -> Stamp {
        Stamp(self.next_epoch.saturating_mul(self.period_ns))
    }

    /// Every epoch at or before `until` not produced yet, in order, with its bytes and their receive
    /// time (the receiver without its IMU: [`Self::run_line_until`] gives everything the line
    /// carries). `pose_at` is asked only for times at or before each epoch. Returns the number of
    /// epochs produced.
    pub fn run_until(
        &mut self,
        world: &World,
        until: Stamp,
        pose_at: &dyn Fn(Stamp) -> Pose3,
        out: &mut dyn FnMut(&EpochOutput),
    ) -> Result<usize, GnssSimError> {
        let mut produced = 0;
        self.run_line_until(world, until, pose_at, &mut |e| {
            if let ReceiverEvent::Epoch(e) = e {
                produced += 1;
                out(e);
            }
        })?;
        Ok(produced)
    }

    /// Everything the receiver does up to `until`, in time order: its epochs and its IMU's samples
    /// measured, and the sentences they make put on the serial line, first ready first sent, each
    /// waiting for the one before it to leave (10 bits a byte at the baud rate). A sentence leaves
    /// once it is ready at or before `until` (without an IMU: as soon as it is made, as the epochs
    /// alone never wait for anything made later).
    pub fn run_line_until(
        &mut self,
        world: &World,
        until: Stamp,
        pose_at: &dyn Fn(Stamp) -> Pose3,
        out: &mut dyn FnMut(ReceiverEvent<'_>),
    ) -> Result<(), GnssSimError> {
        loop {
            let epoch_t = self.next_epoch();
            let imu_t = self.imu.as_ref().map(|i| i.twin.next_sample());
            match imu_t {
                // the IMU's samples before the next epoch come first
                Some(t) if t <= until && t < epoch_t => self.imu_sample(world, t, pose_at, out)?,
                _ if epoch_t <= until => {
                    let e = self.epoch(world, epoch_t, pose_at)?;
                    self.next_epoch += 1;
                    if e.bytes.is_empty() {
                        out(ReceiverEvent::Epoch(&e));
                    } else {
                        let ready = e.stamp;
                        let bytes = e.bytes.clone();
                        self.queue(ready, bytes, Some(Box::new(e)));
                    }
                }
                _ => break,
            }
            if self.imu.as_ref().is_none_or(|i| i.every.is_none()) {
                self.send(Stamp(u64::MAX), out);
            }
        }
        self.send(until, out);
        Ok(())
    }

    /// Queues a sentence ready at `ready`, in order of readiness (then of making).
    fn queue(&mut self, ready: Stamp, bytes: Vec<u8>, epoch: Option<Box<EpochOutput>>) {
        self.seq += 1;
        let at = self.pending.partition_point(|p| (p.ready, p.seq) <= (ready, self.seq));
        self.pending.insert(at, Pending { ready, seq: self.seq, bytes, epoch });
    }

    /// Sends what is ready at or before `until`.
    fn send(&mut self, until: Stamp, out: &mut dyn FnMut(ReceiverEvent<'_>)) {
        while self.pending.front().is_some_and(|p| p.ready <= until) {
            let Some(p) = self.pending.pop_front() else { break };
            let start = p.ready.max(self.line_free);
            let on_line_s = p.bytes.len() as f64 * BITS_PER_BYTE / f64::from(self.options.baud);
            let stamp = start.saturating_add(std::time::Duration::from_secs_f64(on_line_s));
            self.line_free = stamp;
            if let Some(mut e) = p.epoch {
                e.stamp = stamp;
                out(ReceiverEvent::Epoch(&e));
            }
            out(ReceiverEvent::Bytes { stamp, bytes: &p.bytes });
        }
    }

    /// The IMU's sample at `t`: measured, added to the sentence being averaged, and the sentence
    /// queued when it is complete.
    fn imu_sample(
        &mut self,
        world: &World,
        t: Stamp,
        pose_at: &dyn Fn(Stamp) -> Pose3,
        out: &mut dyn FnMut(ReceiverEvent<'_>),
    ) -> Result<(), GnssSimError> {
        let Some(imu) = self.imu.as_mut() else { return Ok(()) };
        let mut sample = None;
        imu.twin.run_until(t, pose_at, &mut |o| sample = Some(*o));
        let Some(o) = sample else { return Ok(()) };
        out(ReceiverEvent::Imu(&o));
        let Some(every) = imu.every else { return Ok(()) };
        for i in 0..3 {
            imu.sum_gyro[i] += o.sample.gyro_radps[i];
            imu.sum_accel[i] += o.sample.accel_mps2[i];
        }
        imu.count += 1;
        if imu.count < every {
            return Ok(());
        }
        let n = f64::from(imu.count);
        // the receiver's axes: vehicle axis i is its axis `axes[i]`, with the sign
        let mut gyro_dps = [0.0; 3];
        let mut accel_g = [0.0; 3];
        for (i, a) in imu.axes.iter().enumerate() {
            let sign = if a.negative { -1.0 } else { 1.0 };
            if let (Some(g), Some(f)) = (gyro_dps.get_mut(a.index), accel_g.get_mut(a.index)) {
                *g = sign * (imu.sum_gyro[i] / n).to_degrees();
                *f = sign * imu.sum_accel[i] / n / G_MPS2;
            }
        }
        imu.sum_gyro = [0.0; 3];
        imu.sum_accel = [0.0; 3];
        imu.count = 0;
        let latency_ms = IMU_LATENCY_MS + IMU_LATENCY_JITTER_MS * imu.latency.random::<f64>();
        let time = self.receiver_time(t);
        let report = ImuReport { time, gyro_dps, accel_g, temperature_c: IMU_TEMPERATURE_C };
        let carried = match self.held {
            Some(h) if self.encoding.format.solution_with_imu() => Some(self.carried(world, t, pose_at, &h)?),
            _ => None,
        };
        // before the first epoch a format whose IMU sentence is the solution has nothing to say
        let Some(text) = self.encoding.encode_imu(carried.as_ref(), &report) else { return Ok(()) };
        let ready = t.saturating_add(std::time::Duration::from_secs_f64(latency_ms / 1000.0));
        self.queue(ready, text.into_bytes(), None);
        Ok(())
    }

    /// The time the receiver writes for an instant: its clock, `clock_offset_ms` behind.
    fn receiver_time(&self, t: Stamp) -> EpochTime {
        let ms = self.start_ms + i64::try_from(t.as_nanos() / 1_000_000).unwrap_or(i64::MAX);
        epoch_time(ms - self.spec.clock_offset_ms.round() as i64)
    }

    /// The truth at the antenna at `t`.
    fn antenna_truth(
        &self,
        world: &World,
        t: Stamp,
        pose_at: &dyn Fn(Stamp) -> Pose3,
    ) -> Result<AntennaTruth, GnssSimError> {
        let pose = pose_at(t);
        let p = self.antenna_at(&pose);
        let geo_error = |source| GnssSimError::Geo { x_m: p.x, y_m: p.y, source };
        let (position, heading_deg) =
            world.frame.odom_pose_to_geo(Pose2::new(p.x, p.y, pose.yaw_rad)).map_err(geo_error)?;
        // orchard-frame velocity by a second-order backward difference, turned to east/north by the
        // true bearing of the orchard x axis at the antenna
        let h = std::time::Duration::from_secs_f64(VELOCITY_STEP_S);
        let back = |n: u32| {
            let s = Stamp(t.as_nanos().saturating_sub(u64::try_from((h * n).as_nanos()).unwrap_or(u64::MAX)));
            self.antenna_at(&pose_at(s))
        };
        let v = (3.0 * p - 4.0 * back(1) + back(2)) / (2.0 * VELOCITY_STEP_S);
        let bearing = (heading_deg + pose.yaw_rad.to_degrees()).to_radians();
        let (sb, cb) = bearing.sin_cos();
        Ok(AntennaTruth {
            p,
            position,
            heading_deg,
            height_m: self.options.origin_height_m + p.z,
            velocity_enu_mps: [v.x * sb - v.y * cb, v.x * cb + v.y * sb, v.z],
        })
    }

    /// The latest epoch's solution carried to `t`: the truth then, with the epoch's errors.
    fn carried(
        &self,
        world: &World,
        t: Stamp,
        pose_at: &dyn Fn(Stamp) -> Pose3,
        h: &Held,
    ) -> Result<Report, GnssSimError> {
        let truth = self.antenna_truth(world, t, pose_at)?;
        let pose = pose_at(t);
        let v = truth.velocity_enu_mps;
        Ok(Report {
            time: self.receiver_time(t),
            position: offset_en(truth.position, h.error_m[0], h.error_m[1]),
            height_m: truth.height_m + h.error_m[2],
            heading_deg: (truth.heading_deg + h.heading_error_deg).rem_euclid(360.0),
            pitch_deg: -pose.pitch_rad.to_degrees() + h.attitude_noise_deg[0],
            roll_deg: pose.roll_rad.to_degrees() + h.attitude_noise_deg[1],
            velocity_enu_mps: [
                v[0] + h.velocity_error_mps[0],
                v[1] + h.velocity_error_mps[1],
                v[2] + h.velocity_error_mps[2],
            ],
            ..h.report
        })
    }

    /// The antenna phase centre in the orchard frame at pose `pose`.
    pub fn antenna_at(&self, pose: &Pose3) -> Vector3<f64> {
        pose.transform(&self.antenna_m)
    }

    fn epoch(
        &mut self,
        world: &World,
        t: Stamp,
        pose_at: &dyn Fn(Stamp) -> Pose3,
    ) -> Result<EpochOutput, GnssSimError> {
        let dt_s = self.period_ns as f64 * 1e-9;
        let spec = self.spec.clone();
        let d = self.streams.draw();

        // 1. truth
        let pose = pose_at(t);
        let truth = self.antenna_truth(world, t, pose_at)?;
        let p = truth.p;
        let sky = world.sky(p.x, p.y);
        let beside_rows = world.distance_to_canopy_m(p.x, p.y) < BESIDE_ROWS_M;
        let (true_position, true_heading_deg, true_height_m) = (truth.position, truth.heading_deg, truth.height_m);
        let v_true = truth.velocity_enu_mps;

        // 2. quality
        let solution = self.advance_state(t, dt_s, sky, beside_rows, &d);
        let fixed = solution == Solution::RtkFixed;

        // 3. errors
        let corr = FIXED_CORRELATED_SHARE.sqrt();
        let white = (1.0 - FIXED_CORRELATED_SHARE).sqrt();
        let fixed_axis = [spec.rtk_sigma_m / std::f64::consts::SQRT_2, spec.rtk_sigma_m / std::f64::consts::SQRT_2];
        let fixed_sigma = [fixed_axis[0], fixed_axis[1], spec.rtk_vertical_sigma_m];
        for (i, gm) in self.fixed_error.iter_mut().enumerate() {
            gm.step(dt_s, FIXED_TAU_S, corr * fixed_sigma[i], d.fixed_gm[i]);
        }
        let fixed_error: [f64; 3] =
            std::array::from_fn(|i| self.fixed_error[i].value + white * fixed_sigma[i] * d.fixed_white[i]);
        let target = self.multipath_sigma_target_m(sky);
        // under cover the bias wanders; in the open the float solution converges (bias and σ
        // relax within a few seconds) while it waits for the fix
        let converging = sky != Sky::UnderNet;
        let relax_tau_s = if converging { OPEN_CONVERGENCE_S } else { spec.multipath_correlation_s };
        let relax = (-dt_s / relax_tau_s.max(dt_s)).exp();
        self.multipath_sigma_m = if fixed {
            spec.multipath_min_m
        } else {
            target.max(relax * self.multipath_sigma_m + (1.0 - relax) * target)
        };
        let mp_axis = self.multipath_sigma_m / std::f64::consts::SQRT_2;
        let mp_sigma = [mp_axis, mp_axis, 1.5 * mp_axis];
        if fixed {
            self.multipath = [GaussMarkov::default(); 3];
        } else {
            for (i, gm) in self.multipath.iter_mut().enumerate() {
                if converging {
                    gm.value *= relax;
                }
                gm.step(dt_s, spec.multipath_correlation_s, mp_sigma[i], d.mp_gm[i]);
            }
            if d.jump[0] < spec.jump_rate_per_s * dt_s {
                let size = spec.jump_m * (0.5 + d.jump[2]);
                let (s, c) = (std::f64::consts::TAU * d.jump[1]).sin_cos();
                self.multipath[0].value += size * c;
                self.multipath[1].value += size * s;
                self.multipath[2].value += 0.7 * size * d.jump_up;
            }
        }
        let level = white_sigma_m(solution, spec.rtk_sigma_m);
        let error: [f64; 3] = if fixed {
            let wrong = self.state.wrong.map_or([0.0, 0.0], |w| w.offset_en_m);
            [fixed_error[0] + wrong[0], fixed_error[1] + wrong[1], fixed_error[2]]
        } else {
            [
                self.multipath[0].value + level * d.mp_white[0],
                self.multipath[1].value + level * d.mp_white[1],
                self.multipath[2].value + 1.8 * level * d.mp_white[2],
            ]
        };
        let jitter = (1.0 + 0.1 * d.sigma_jitter).clamp(0.7, 1.3);
        let reported_sigma_m = if fixed {
            [fixed_sigma[0] * jitter, fixed_sigma[1] * jitter, fixed_sigma[2] * jitter]
        } else {
            let h = level.hypot(0.7 * mp_axis) * jitter;
            [h, h, 1.8 * h]
        };
        let reported_position = offset_en(true_position, error[0], error[1]);
        let reported_height_m = true_height_m + error[2];

        // 4. heading, attitude, velocity
        if fixed {
            self.heading_bias_deg *= (-dt_s / HEADING_RECOVERY_S).exp();
        } else {
            self.heading_bias_deg +=
                self.state.heading_drift_deg_per_s * dt_s + 0.2 * spec.heading_sigma_deg * dt_s.sqrt() * d.ins[1];
        }
        let reported_heading_deg =
            (true_heading_deg + self.heading_bias_deg + spec.heading_sigma_deg * d.ins[0]).rem_euclid(360.0);
        let pitch_deg = -pose.pitch_rad.to_degrees() + ATTITUDE_SIGMA_DEG * d.ins[2];
        let roll_deg = pose.roll_rad.to_degrees() + ATTITUDE_SIGMA_DEG * d.ins[3];
        let v_sigma = if fixed { 0.01 } else { 0.05 };
        let velocity_enu =
            [v_true[0] + v_sigma * d.ins[4], v_true[1] + v_sigma * d.ins[5], v_true[2] + v_sigma * d.ins[6]];

        // 5. the bytes
        self.satellite_offset = (self.satellite_offset + 0.05 * d.satellites).clamp(-2.5, 2.5);
        let base = match sky {
            Sky::Open => 24.0,
            Sky::NearCanopy => 20.0,
            Sky::UnderNet => 13.0,
        };
        let satellites = (base + self.satellite_offset).round().max(4.0) as u32;
        let hdop = 0.55 * (24.0 / f64::from(satellites)).sqrt() * if sky == Sky::UnderNet { 1.6 } else { 1.0 };
        let time = self.receiver_time(t);
        let utc_ms = self.start_ms + i64::try_from(t.as_nanos() / 1_000_000).unwrap_or(i64::MAX);
        let report = Report {
            solution,
            time,
            position: reported_position,
            height_m: reported_height_m,
            sigma_m: reported_sigma_m,
            heading_deg: reported_heading_deg,
            heading_sigma_deg: spec.heading_sigma_deg
                + if fixed { 0.0 } else { spec.heading_drift_deg_per_min / 60.0 * self.state.outage_s },
            pitch_deg,
            roll_deg,
            velocity_enu_mps: velocity_enu,
            satellites,
            hdop,
            // corrections arrive once a second
            diff_age_s: (solution != Solution::Single).then(|| 0.3 + (utc_ms.rem_euclid(1000) as f64) / 1000.0),
        };
        let bytes = self.encoding.encode(&report).into_bytes();
        self.held = Some(Held {
            report,
            error_m: error,
            heading_error_deg: reported_heading_deg - true_heading_deg,
            attitude_noise_deg: [ATTITUDE_SIGMA_DEG * d.ins[2], ATTITUDE_SIGMA_DEG * d.ins[3]],
            velocity_error_mps: [velocity_enu[0] - v_true[0], velocity_enu[1] - v_true[1], velocity_enu[2] - v_true[2]],
        });

        // 6. ready for the serial line after the output latency (the line itself: `send`)
        let latency_ms = self.options.output_latency_ms + self.options.latency_jitter_ms * d.latency;
        let stamp = t.saturating_add(std::time::Duration::from_secs_f64(latency_ms.max(0.0) / 1000.0));

        Ok(EpochOutput {
            epoch: t,
            stamp,
            bytes,
            solution,
            quality: self.encoding.reported_quality(solution),
            wrong_fix: fixed && self.state.wrong.is_some(),
            sky,
            antenna_m: [p.x, p.y, p.z],
            true_position,
            true_height_m,
            reported_position,
            reported_height_m,
            error_m: [error[0], error[1]],
            error_up_m: error[2],
            reported_sigma_m,
            true_heading_deg,
            reported_heading_deg,
        })
    }

    /// σ (horizontal) the multipath process is driven towards: growing with the time under cover,
    /// `multipath_min_m` elsewhere.
    fn multipath_sigma_target_m(&self, sky: Sky) -> f64 {
        let s = &self.spec;
        if sky != Sky::UnderNet {
            return s.multipath_min_m;
        }
        let grown = (self.state.cover_s - s.loss_delay_s).max(0.0);
        let f = if s.multipath_correlation_s > 0.0 { 1.0 - (-grown / s.multipath_correlation_s).exp() } else { 1.0 };
        s.multipath_min_m + (s.multipath_max_m - s.multipath_min_m) * f
    }

    /// One step of the quality state machine; returns the epoch's solution.
    fn advance_state(&mut self, t: Stamp, dt_s: f64, sky: Sky, beside_rows: bool, d: &Draws) -> Solution {
        let spec = &self.spec;
        let st = &mut self.state;
        let under_net = sky == Sky::UnderNet;
        let canopy = sky == Sky::NearCanopy && spec.canopy_loss_per_s > 0.0;
        let e = d.event;
        let lose = |st: &mut QualityState, cover_s: f64, reacquire_s: f64| {
            st.fixed = false;
            st.net_since = None;
            st.wrong = None;
            st.cover_s = cover_s;
            st.clear_since = None;
            st.reacquire_s = reacquire_s;
            st.float_s = 2.0 + 4.0 * e[4];
            st.dgps_s = 4.0 + 8.0 * e[5];
            let sign = if e[7] < 0.5 { -1.0 } else { 1.0 };
            st.heading_drift_deg_per_s = sign * spec.heading_drift_deg_per_min / 60.0 * (0.5 + e[8]);
            st.outage_s = 0.0;
        };
        let reacquire_s = spec.reacquire_s * (1.0 + 0.5 * e[6]);
        if st.fixed {
            if st.wrong.is_some_and(|w| t >= w.until) {
                // the receiver notices its wrong fix: float, and a quick refix
                lose(st, 0.0, 1.0 + 2.0 * e[9]);
                st.clear_since = Some(t);
            } else if under_net {
                let since = *st.net_since.get_or_insert(t);
                if t.saturating_since(since).as_secs_f64() >= spec.loss_delay_s - 1e-9 {
                    let cover_s = t.saturating_since(since).as_secs_f64();
                    lose(st, cover_s, reacquire_s);
                }
            } else {
                st.net_since = None;
                if canopy && e[3] < spec.canopy_loss_per_s * dt_s {
                    lose(st, 0.0, reacquire_s);
                } else if st.wrong.is_none() && beside_rows && e[0] < spec.wrong_fix_per_min / 60.0 * dt_s {
                    let size = 0.5 + 0.5 * e[2];
                    let (s, c) = (std::f64::consts::TAU * e[1]).sin_cos();
                    st.wrong = Some(WrongFix {
                        offset_en_m: [size * c, size * s],
                        until: t.saturating_add(std::time::Duration::from_secs_f64(spec.wrong_fix_duration_s)),
                    });
                }
            }
        } else {
            st.outage_s += dt_s;
            if under_net {
                st.cover_s += dt_s;
                st.clear_since = None;
            } else if canopy {
                st.clear_since = None;
            } else {
                let since = *st.clear_since.get_or_insert(t);
                if t.saturating_since(since).as_secs_f64() >= st.reacquire_s - 1e-9 {
                    st.fixed = true;
                    st.net_since = None;
                    st.cover_s = 0.0;
                    st.clear_since = None;
                }
            }
        }
        st.solution = if st.fixed {
            Solution::RtkFixed
        } else if under_net {
            let lost_for = (st.cover_s - spec.loss_delay_s).max(0.0);
            if lost_for < st.float_s {
                Solution::RtkFloat
            } else if lost_for < st.float_s + st.dgps_s {
                Solution::Dgps
            } else {
                Solution::Single
            }
        } else if canopy
            || st.solution == Solution::RtkFixed
            || st.clear_since.is_some_and(|s| t.saturating_since(s).as_secs_f64() >= 1.0 - 1e-9)
        {
            Solution::RtkFloat
        } else {
            // the first second out of cover keeps what the receiver had under it
            st.solution
        };
        st.solution
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_offset_on_the_ellipsoid_moves_by_metres_east_and_north() {
        let p = GeoPoint::new(40.0, 116.0);
        let q = offset_en(p, 1.0, 2.0);
        // one degree of latitude at 40° is 111.03 km, of longitude 85.39 km
        assert!(((q.lat_deg - p.lat_deg) * 111_034.6 - 2.0).abs() < 1e-3, "{q:?}");
        assert!(((q.lon_deg - p.lon_deg) * 85_394.6 - 1.0).abs() < 1e-3, "{q:?}");
    }

    #[test]
    fn a_gauss_markov_process_keeps_its_sigma() {
        let mut r = stream(7, 0);
        let mut gm = GaussMarkov::default();
        let n = 200_000;
        let mut sum2 = 0.0;
        for _ in 0..n {
            gm.step(0.1, 2.0, 0.5, StandardNormal.sample(&mut r));
            sum2 += gm.value * gm.value;
        }
        let sigma = (sum2 / f64::from(n)).sqrt();
        assert!((sigma - 0.5).abs() < 0.03, "{sigma}");
    }
}
