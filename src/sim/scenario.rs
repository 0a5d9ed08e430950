//! A simulated orchard, as a TOML file (`fixtures/scenarios/*.toml` document every key). Like the
//! vehicle configuration: serde with `deny_unknown_fields`, every key with a default, then
//! validation; errors name the file, line, column and key.
//!
//! Frames: the **orchard frame** is metric, origin at the start of the first tree row, x along the
//! rows (`bearing_deg`), y to the left, z up; the rows lie at y = 0, −spacing, −2·spacing, … (the
//! following rows to the right of the first). It is an [`OdomFrame`](crate::geo::OdomFrame), so
//! latitude/longitude come from the Gauss–Krüger projection the vehicle uses.

use serde::{Deserialize, Serialize};
use std::path::Path;

use crate::gnss::imu::SignedAxis;
pub use crate::gnss::sim::GnssFormat;
use crate::validate::{ConfigError, Invalid, check, in_range, parse_validated, read_text, shown};
use crate::vehicle::{check_lever_arm, check_rotation};

/// The whole scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Scenario {
    /// What the scenario is for, printed in reports.
    pub name: String,
    /// Seed of every random choice: the same scenario and seed give the same bytes.
    pub seed: u64,
    /// Simulated time; 0 runs until the route is driven.
    pub duration_s: f64,
    /// UTC time of the start, in seconds since 1970 (the devices' clocks and the pcap's timestamps).
    pub start_unix_s: f64,
    pub orchard: OrchardSpec,
    pub trees: TreeSpec,
    pub weeds: WeedSpec,
    pub ground: GroundSpec,
    pub nets: Vec<NetSpec>,
    pub route: RouteSpec,
    pub vehicle: VehicleSpec,
    pub gnss: GnssSimSpec,
    pub imu: ImuSpec,
    pub lidar: LidarSimSpec,
    /// What the navigator is told about this vehicle (a whole `config.toml`, every key optional):
    /// what its installer measured and its parts' datasheets say, not what the vehicle is. Left out:
    /// `config.toml`'s defaults. `experiment --config FILE` lays that file's keys over it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub navigator: Option<crate::config::Config>,
    /// The `[navigator]` table as written (only its keys), for a `--config` file to be laid over.
    #[serde(skip)]
    pub navigator_table: Option<toml::Table>,
}

/// Where the rows are.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OrchardSpec {
    /// Start of the first tree row.
    pub origin_lat_deg: f64,
    pub origin_lon_deg: f64,
    /// Direction of the rows, degrees clockwise from true north.
    pub bearing_deg: f64,
    /// Number of tree rows.
    pub rows: usize,
    /// Distance between neighbouring rows.
    pub row_spacing_m: f64,
    pub row_length_m: f64,
    /// Open ground beyond both row ends, where the vehicle turns.
    pub headland_m: f64,
}

impl Default for OrchardSpec {
    fn default() -> Self {
        OrchardSpec {
            origin_lat_deg: 40.1786,
            origin_lon_deg: 116.4497,
            bearing_deg: 12.0,
            rows: 5,
            row_spacing_m: 3.5,
            row_length_m: 95.0,
            headland_m: 6.0,
        }
    }
}

/// A stretch of a row without trees.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TreeGap {
    /// Row index, 0 for the first row.
    pub row: usize,
    pub from_m: f64,
    pub to_m: f64,
}

/// The trees: trunks and leafy canopies made of clusters, with gaps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TreeSpec {
    /// Distance between trees along a row.
    pub spacing_m: f64,
    /// Standard deviation of each tree's position along and across the row.
    pub position_jitter_m: f64,
    /// Fraction of trees missing at random.
    pub missing_fraction: f64,
    pub gaps: Vec<TreeGap>,
    pub trunk_radius_m: f64,
    pub trunk_radius_jitter_m: f64,
    /// Height of the trunk, where the canopy starts.
    pub trunk_height_m: f64,
    /// Standard deviation of the trunk's lean from vertical.
    pub lean_deg: f64,
    /// Half-width of the canopy across the row at its widest.
    pub canopy_radius_m: f64,
    /// Top of the canopy above the ground.
    pub canopy_top_m: f64,
    /// Leaf clusters per tree.
    pub clusters_per_tree: usize,
    /// Mean radius of a leaf cluster.
    pub cluster_radius_m: f64,
    /// Probability that a LiDAR ray crossing a leaf cluster returns from it (foliage lets light
    /// through); 1 makes clusters solid.
    pub foliage_density: f64,
}

impl Default for TreeSpec {
    fn default() -> Self {
        TreeSpec {
            spacing_m: 1.5,
            position_jitter_m: 0.08,
            missing_fraction: 0.03,
            gaps: Vec::new(),
            trunk_radius_m: 0.07,
            trunk_radius_jitter_m: 0.015,
            trunk_height_m: 0.8,
            lean_deg: 3.0,
            canopy_radius_m: 1.1,
            canopy_top_m: 3.2,
            clusters_per_tree: 45,
            cluster_radius_m: 0.28,
            foliage_density: 0.55,
        }
    }
}

/// Low clutter on the ground.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WeedSpec {
    /// Weed tufts per square metre over the whole orchard.
    pub per_m2: f64,
    pub height_m: f64,
    pub radius_m: f64,
}

impl Default for WeedSpec {
    fn default() -> Self {
        WeedSpec { per_m2: 0.6, height_m: 0.2, radius_m: 0.06 }
    }
}

/// The ground: a smooth heightfield with bumps and ruts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GroundSpec {
    /// Amplitude of the gentle undulation (sum of random waves).
    pub undulation_m: f64,
    /// Shortest wavelength of the undulation.
    pub wavelength_m: f64,
    /// Bumps per 100 m², each a smooth hump or hollow of up to `bump_height_m`.
    pub bumps_per_100m2: f64,
    pub bump_height_m: f64,
    pub bump_radius_m: f64,
    /// Depth of the two ruts the tracks wear along each lane.
    pub rut_depth_m: f64,
}

impl Default for GroundSpec {
    fn default() -> Self {
        GroundSpec {
            undulation_m: 0.05,
            wavelength_m: 6.0,
            bumps_per_100m2: 3.0,
            bump_height_m: 0.05,
            bump_radius_m: 0.4,
            rut_depth_m: 0.03,
        }
    }
}

/// A bird net: a horizontal mesh over a region. It blocks RTK and returns sparse LiDAR hits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetSpec {
    /// Outline in the orchard frame, metres `[x, y]`, at least three corners.
    pub outline_m: Vec<[f64; 2]>,
    /// Height of the mesh above the ground.
    pub height_m: f64,
    /// Probability that a LiDAR ray crossing the mesh returns from it.
    pub hit_probability: f64,
}

/// The route the vehicle drives: the lanes between the tree rows, serpentine.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RouteSpec {
    /// First lane driven (0: between rows 0 and 1).
    pub first_lane: usize,
    /// Number of lanes driven.
    pub lanes: usize,
    pub speed_mps: f64,
    /// Headland turn radius; 0 for pivot turns.
    pub turn_radius_m: f64,
    /// How far before the row start the route begins and after the row end the turns begin.
    pub overrun_m: f64,
}

impl Default for RouteSpec {
    fn default() -> Self {
        RouteSpec { first_lane: 0, lanes: 4, speed_mps: 0.3, turn_radius_m: 1.75, overrun_m: 0.0 }
    }
}

/// The tracked chassis and where its sensors sit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VehicleSpec {
    pub track_centre_distance_m: f64,
    /// Length of the track's ground contact (for pitch and roll from the ground).
    pub track_length_m: f64,
    pub max_track_speed_mps: f64,
    pub max_track_accel_mps2: f64,
    pub motor_time_constant_s: f64,
    /// Mean slip of the left and right tracks (fraction of speed lost).
    pub slip_left: f64,
    pub slip_right: f64,
    /// Standard deviation of the random slip of each track (fraction), correlation time below.
    pub slip_noise: f64,
    /// Standard deviation of the sideways slip velocity with the tracks at 0.3 m/s or faster (in
    /// proportion below, none at a standstill).
    pub side_slip_mps: f64,
    pub slip_correlation_s: f64,
    /// LiDAR origin in the vehicle frame (x forward, y left, z up from the ground under the centre).
    pub lidar_position_m: [f64; 3],
    /// GNSS antenna phase centre in the vehicle frame (the lever arm).
    pub antenna_position_m: [f64; 3],
    /// LiDAR axes relative to the vehicle's, roll, pitch, yaw (degrees, as `config.toml`'s key);
    /// left out: mounted level, looking forward.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lidar_rotation_deg: Option<[f64; 3]>,
    /// IMU origin in the vehicle frame (its axes are the vehicle's); left out: at the LiDAR.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub imu_position_m: Option<[f64; 3]>,
}

impl VehicleSpec {
    /// The IMU twin's place: `imu_position_m`, or the LiDAR's when it is left out.
    pub fn imu_position(&self) -> [f64; 3] {
        self.imu_position_m.unwrap_or(self.lidar_position_m)
    }

    /// The LiDAR's axes relative to the vehicle's (level when left out).
    pub fn lidar_rotation(&self) -> [f64; 3] {
        self.lidar_rotation_deg.unwrap_or([0.0; 3])
    }
}

impl Default for VehicleSpec {
    fn default() -> Self {
        VehicleSpec {
            track_centre_distance_m: 0.6,
            track_length_m: 1.2,
            max_track_speed_mps: 1.0,
            max_track_accel_mps2: 2.0,
            motor_time_constant_s: 0.05,
            slip_left: 0.02,
            slip_right: 0.0,
            slip_noise: 0.03,
            side_slip_mps: 0.01,
            slip_correlation_s: 1.0,
            lidar_position_m: [0.35, 0.0, 0.95],
            antenna_position_m: [-0.2, 0.0, 1.3],
            lidar_rotation_deg: None,
            imu_position_m: None,
        }
    }
}

/// The RTK-GNSS/INS receiver and how the orchard degrades it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GnssSimSpec {
    pub format: GnssFormat,
    pub rate_hz: f64,
    /// Horizontal σ of an RTK fixed solution in the open.
    pub rtk_sigma_m: f64,
    /// Vertical σ of an RTK fixed solution.
    pub rtk_vertical_sigma_m: f64,
    /// Under a net: time to lose RTK fixed after entering, and to regain it after leaving.
    pub loss_delay_s: f64,
    pub reacquire_s: f64,
    /// Distance from the canopy edge (m) within which the sky is partly blocked: RTK fixed is lost
    /// with `canopy_loss_per_s` per second and float is the best it gets.
    pub canopy_margin_m: f64,
    pub canopy_loss_per_s: f64,
    /// Multipath bias while RTK is out: a correlated random walk whose σ grows from
    /// `multipath_min_m` towards `multipath_max_m`, correlation time `multipath_correlation_s`.
    pub multipath_min_m: f64,
    pub multipath_max_m: f64,
    pub multipath_correlation_s: f64,
    /// Jumps of the float/DGPS solution: rate per second and size.
    pub jump_rate_per_s: f64,
    pub jump_m: f64,
    /// "RTK fixed" reported with a wrong fix of 0.5–1 m: events per minute in the open beside the
    /// rows, each lasting `wrong_fix_duration_s`. 0 disables them.
    pub wrong_fix_per_min: f64,
    pub wrong_fix_duration_s: f64,
    /// INS heading noise (σ) and drift while RTK is out.
    pub heading_sigma_deg: f64,
    pub heading_drift_deg_per_min: f64,
    /// Baud rate of the receiver's serial line (8N1): its sentences must fit in 90 % of it.
    pub baud: u32,
    /// The receiver's clock is this far behind (ms): every time it writes is this much early.
    pub clock_offset_ms: f64,
}

impl Default for GnssSimSpec {
    fn default() -> Self {
        GnssSimSpec {
            format: GnssFormat::Nmea,
            rate_hz: 10.0,
            rtk_sigma_m: 0.012,
            rtk_vertical_sigma_m: 0.02,
            loss_delay_s: 1.0,
            reacquire_s: 8.0,
            canopy_margin_m: 0.4,
            canopy_loss_per_s: 0.0,
            multipath_min_m: 0.3,
            multipath_max_m: 2.0,
            multipath_correlation_s: 20.0,
            jump_rate_per_s: 0.05,
            jump_m: 0.6,
            wrong_fix_per_min: 0.0,
            wrong_fix_duration_s: 6.0,
            heading_sigma_deg: 0.15,
            heading_drift_deg_per_min: 1.5,
            baud: 115_200,
            clock_offset_ms: 0.0,
        }
    }
}

/// MEMS error profile.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ImuProfile {
    /// Gyro bias instability 10°/h, ARW 0.75°/√h, accel bias instability 2e-4 m/s², VRW 0.05 m/s/√h.
    #[default]
    LowGrade,
    /// Real low-cost parts: gyro bias up to ~200°/h.
    Consumer,
}

/// The receiver's IMU: the part (its rate and error profile), and what the receiver makes of it on
/// its serial line.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImuSpec {
    pub rate_hz: f64,
    pub profile: ImuProfile,
    /// IMU sentences per second on the receiver's line (`$GTIMU`, or `$GPCHC` with the solution),
    /// each the mean of the samples since the last; a whole fraction of `rate_hz`; 0: none.
    pub output_hz: f64,
    /// How the receiver's IMU axes sit on the vehicle: for each vehicle axis the receiver's axis it
    /// is, with a sign (`config.toml`'s `[imu] axes`).
    pub axes: [SignedAxis; 3],
}

impl Default for ImuSpec {
    fn default() -> Self {
        ImuSpec {
            rate_hz: 100.0,
            profile: ImuProfile::LowGrade,
            output_hz: 50.0,
            axes: [SignedAxis::X, SignedAxis::Y, SignedAxis::Z],
        }
    }
}

/// The RS-LiDAR-16.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LidarSimSpec {
    pub rpm: f64,
    /// Range noise σ.
    pub range_sigma_m: f64,
    /// Farthest return.
    pub max_range_m: f64,
    /// Returns fade out at grazing incidence: a hit whose incidence angle from the surface normal
    /// exceeds this is dropped with growing probability.
    pub grazing_limit_deg: f64,
    /// Distance resolution of the packets: 0.005 or 0.01.
    pub distance_resolution_m: f64,
    /// Seconds between DIFOP packets.
    pub difop_period_s: f64,
}

impl Default for LidarSimSpec {
    fn default() -> Self {
        LidarSimSpec {
            rpm: 600.0,
            range_sigma_m: 0.02,
            max_range_m: 100.0,
            grazing_limit_deg: 80.0,
            distance_resolution_m: 0.005,
            difop_period_s: 1.0,
        }
    }
}

impl Default for Scenario {
    fn default() -> Self {
        Scenario {
            name: "orchard".into(),
            seed: 1,
            duration_s: 0.0,
            start_unix_s: 1_715_679_000.0,
            orchard: OrchardSpec::default(),
            trees: TreeSpec::default(),
            weeds: WeedSpec::default(),
            ground: GroundSpec::default(),
            nets: Vec::new(),
            route: RouteSpec::default(),
            vehicle: VehicleSpec::default(),
            gnss: GnssSimSpec::default(),
            imu: ImuSpec::default(),
            lidar: LidarSimSpec::default(),
            navigator: None,
            navigator_table: None,
        }
    }
}

/// `over`'s keys laid over `base`'s, tables merged key by key.
fn lay_over(base: &mut toml::Table, over: &toml::Table) {
    for (k, v) in over {
        match (base.get_mut(k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => lay_over(b, o),
            _ => {
                base.insert(k.clone(), v.clone());
            }
        }
    }
}

fn fraction(e: &mut Vec<Invalid>, key: &'static str, v: f64) {
    check(e, (0.0..=1.0).contains(&v), key, shown(v), "a fraction in [0, 1]".into());
}

fn non_negative(e: &mut Vec<Invalid>, key: &'static str, v: f64, hi: f64) {
    check(e, v.is_finite() && (0.0..=hi).contains(&v), key, shown(v), format!("a number in [0, {hi}]"));
}

impl Scenario {
    pub fn validate(&self) -> Vec<Invalid> {
        let mut e = Vec::new();
        non_negative(&mut e, "duration_s", self.duration_s, 86_400.0);
        check(
            &mut e,
            (946_684_800.0..4_102_444_800.0).contains(&self.start_unix_s),
            "start_unix_s",
            self.start_unix_s,
            "seconds since 1970 between 2000 and 2100".into(),
        );
        let o = &self.orchard;
        check(
            &mut e,
            o.origin_lat_deg.abs() <= 85.0,
            "orchard.origin_lat_deg",
            o.origin_lat_deg,
            "a latitude within ±85°".into(),
        );
        check(
            &mut e,
            o.origin_lon_deg.abs() <= 180.0,
            "orchard.origin_lon_deg",
            o.origin_lon_deg,
            "a longitude".into(),
        );
        check(&mut e, o.bearing_deg.is_finite(), "orchard.bearing_deg", o.bearing_deg, "degrees".into());
        check(&mut e, (2..=50).contains(&o.rows), "orchard.rows", o.rows, "2..=50 rows".into());
        in_range(&mut e, "orchard.row_spacing_m", o.row_spacing_m, 1.0, 20.0);
        in_range(&mut e, "orchard.row_length_m", o.row_length_m, 2.0, 1000.0);
        non_negative(&mut e, "orchard.headland_m", o.headland_m, 100.0);
        let t = &self.trees;
        in_range(&mut e, "trees.spacing_m", t.spacing_m, 0.2, 20.0);
        non_negative(&mut e, "trees.position_jitter_m", t.position_jitter_m, 1.0);
        fraction(&mut e, "trees.missing_fraction", t.missing_fraction);
        in_range(&mut e, "trees.trunk_radius_m", t.trunk_radius_m, 0.005, 1.0);
        non_negative(&mut e, "trees.trunk_radius_jitter_m", t.trunk_radius_jitter_m, t.trunk_radius_m / 2.0);
        in_range(&mut e, "trees.trunk_height_m", t.trunk_height_m, 0.1, 5.0);
        non_negative(&mut e, "trees.lean_deg", t.lean_deg, 30.0);
        in_range(&mut e, "trees.canopy_radius_m", t.canopy_radius_m, 0.1, o.row_spacing_m / 2.0);
        check(
            &mut e,
            t.canopy_top_m > t.trunk_height_m && t.canopy_top_m <= 15.0,
            "trees.canopy_top_m",
            t.canopy_top_m,
            format!("above trees.trunk_height_m = {} and at most 15", t.trunk_height_m),
        );
        check(
            &mut e,
            (0..=1000).contains(&t.clusters_per_tree),
            "trees.clusters_per_tree",
            t.clusters_per_tree,
            "0..=1000".into(),
        );
        in_range(&mut e, "trees.cluster_radius_m", t.cluster_radius_m, 0.01, 2.0);
        fraction(&mut e, "trees.foliage_density", t.foliage_density);
        for g in &t.gaps {
            check(
                &mut e,
                g.row < o.rows && g.from_m <= g.to_m,
                "trees.gaps",
                format!("{g:?}"),
                "a row index and from_m ≤ to_m".into(),
            );
        }
        non_negative(&mut e, "weeds.per_m2", self.weeds.per_m2, 50.0);
        non_negative(&mut e, "weeds.height_m", self.weeds.height_m, 1.0);
        non_negative(&mut e, "weeds.radius_m", self.weeds.radius_m, 0.5);
        let g = &self.ground;
        non_negative(&mut e, "ground.undulation_m", g.undulation_m, 2.0);
        in_range(&mut e, "ground.wavelength_m", g.wavelength_m, 0.5, 1000.0);
        non_negative(&mut e, "ground.bumps_per_100m2", g.bumps_per_100m2, 100.0);
        non_negative(&mut e, "ground.bump_height_m", g.bump_height_m, 1.0);
        in_range(&mut e, "ground.bump_radius_m", g.bump_radius_m, 0.05, 10.0);
        non_negative(&mut e, "ground.rut_depth_m", g.rut_depth_m, 0.5);
        for n in &self.nets {
            check(&mut e, n.outline_m.len() >= 3, "nets.outline_m", n.outline_m.len(), "at least 3 corners".into());
            check(
                &mut e,
                n.outline_m.iter().flatten().all(|v| v.is_finite()),
                "nets.outline_m",
                "a corner",
                "finite".into(),
            );
            in_range(&mut e, "nets.height_m", n.height_m, 0.5, 20.0);
            fraction(&mut e, "nets.hit_probability", n.hit_probability);
        }
        let r = &self.route;
        check(
            &mut e,
            r.lanes >= 1 && r.first_lane + r.lanes < o.rows,
            "route.lanes",
            r.lanes,
            format!("1.. lanes within the {} lanes between {} rows", o.rows.saturating_sub(1), o.rows),
        );
        in_range(&mut e, "route.speed_mps", r.speed_mps, 0.0, self.vehicle.max_track_speed_mps);
        check(
            &mut e,
            r.turn_radius_m.is_finite() && r.turn_radius_m >= 0.0 && r.turn_radius_m <= o.row_spacing_m / 2.0,
            "route.turn_radius_m",
            r.turn_radius_m,
            format!("0 (pivot) to half the row spacing ({} m)", o.row_spacing_m / 2.0),
        );
        check(
            &mut e,
            r.turn_radius_m + r.overrun_m <= o.headland_m,
            "route.turn_radius_m",
            r.turn_radius_m,
            format!("turn radius + overrun within orchard.headland_m = {}", o.headland_m),
        );
        non_negative(&mut e, "route.overrun_m", r.overrun_m, 50.0);
        let v = &self.vehicle;
        in_range(&mut e, "vehicle.track_centre_distance_m", v.track_centre_distance_m, 0.1, 5.0);
        in_range(&mut e, "vehicle.track_length_m", v.track_length_m, 0.1, 10.0);
        in_range(&mut e, "vehicle.max_track_speed_mps", v.max_track_speed_mps, 0.0, 5.0);
        in_range(&mut e, "vehicle.max_track_accel_mps2", v.max_track_accel_mps2, 0.0, 50.0);
        non_negative(&mut e, "vehicle.motor_time_constant_s", v.motor_time_constant_s, 2.0);
        check(
            &mut e,
            (0.0..0.5).contains(&v.slip_left),
            "vehicle.slip_left",
            v.slip_left,
            "a fraction in [0, 0.5)".into(),
        );
        check(
            &mut e,
            (0.0..0.5).contains(&v.slip_right),
            "vehicle.slip_right",
            v.slip_right,
            "a fraction in [0, 0.5)".into(),
        );
        non_negative(&mut e, "vehicle.slip_noise", v.slip_noise, 0.3);
        non_negative(&mut e, "vehicle.side_slip_mps", v.side_slip_mps, 1.0);
        in_range(&mut e, "vehicle.slip_correlation_s", v.slip_correlation_s, 0.0, 100.0);
        check_lever_arm(&mut e, "vehicle.lidar_position_m", v.lidar_position_m);
        check_lever_arm(&mut e, "vehicle.antenna_position_m", v.antenna_position_m);
        check_lever_arm(&mut e, "vehicle.imu_position_m", v.imu_position());
        check_rotation(&mut e, "vehicle.lidar_rotation_deg", v.lidar_rotation());
        let s = &self.gnss;
        check(
            &mut e,
            [1.0, 2.0, 5.0, 10.0, 20.0].contains(&s.rate_hz),
            "gnss.rate_hz",
            s.rate_hz,
            "1, 2, 5, 10 or 20 Hz".into(),
        );
        in_range(&mut e, "gnss.rtk_sigma_m", s.rtk_sigma_m, 0.0, 0.1);
        in_range(&mut e, "gnss.rtk_vertical_sigma_m", s.rtk_vertical_sigma_m, 0.0, 0.2);
        non_negative(&mut e, "gnss.loss_delay_s", s.loss_delay_s, 60.0);
        non_negative(&mut e, "gnss.reacquire_s", s.reacquire_s, 600.0);
        non_negative(&mut e, "gnss.canopy_margin_m", s.canopy_margin_m, 5.0);
        non_negative(&mut e, "gnss.canopy_loss_per_s", s.canopy_loss_per_s, 10.0);
        in_range(&mut e, "gnss.multipath_min_m", s.multipath_min_m, 0.0, 10.0);
        check(
            &mut e,
            s.multipath_max_m >= s.multipath_min_m && s.multipath_max_m <= 20.0,
            "gnss.multipath_max_m",
            s.multipath_max_m,
            format!("at least gnss.multipath_min_m = {} and at most 20", s.multipath_min_m),
        );
        in_range(&mut e, "gnss.multipath_correlation_s", s.multipath_correlation_s, 0.0, 3600.0);
        non_negative(&mut e, "gnss.jump_rate_per_s", s.jump_rate_per_s, 10.0);
        non_negative(&mut e, "gnss.jump_m", s.jump_m, 20.0);
        non_negative(&mut e, "gnss.wrong_fix_per_min", s.wrong_fix_per_min, 60.0);
        non_negative(&mut e, "gnss.wrong_fix_duration_s", s.wrong_fix_duration_s, 600.0);
        non_negative(&mut e, "gnss.heading_sigma_deg", s.heading_sigma_deg, 10.0);
        non_negative(&mut e, "gnss.heading_drift_deg_per_min", s.heading_drift_deg_per_min, 60.0);
        check(
            &mut e,
            [9600, 19_200, 38_400, 57_600, 115_200, 230_400, 460_800, 921_600].contains(&s.baud),
            "gnss.baud",
            s.baud,
            "a standard baud rate from 9600 to 921600".into(),
        );
        in_range(&mut e, "gnss.clock_offset_ms", s.clock_offset_ms, -1000.0, 1000.0);
        check(
            &mut e,
            [50.0, 100.0, 200.0].contains(&self.imu.rate_hz),
            "imu.rate_hz",
            self.imu.rate_hz,
            "50, 100 or 200 Hz".into(),
        );
        let every = self.imu.rate_hz / self.imu.output_hz;
        check(
            &mut e,
            self.imu.output_hz == 0.0 || (every >= 1.0 && (every - every.round()).abs() < 1e-9),
            "imu.output_hz",
            self.imu.output_hz,
            format!("0 or a whole fraction of imu.rate_hz = {}", self.imu.rate_hz),
        );
        {
            let imu = crate::gnss::imu::ImuConfig { axes: self.imu.axes, ..Default::default() };
            let mut axes = Vec::new();
            imu.validate(&mut axes);
            e.extend(axes);
        }
        if self.gnss.format == GnssFormat::Chc {
            check(
                &mut e,
                self.imu.output_hz > 0.0,
                "imu.output_hz",
                self.imu.output_hz,
                "above 0 with gnss.format = \"chc\" (its sentence is the IMU's)".into(),
            );
        }
        let l = &self.lidar;
        check(&mut e, [300.0, 600.0, 1200.0].contains(&l.rpm), "lidar.rpm", l.rpm, "300, 600 or 1200".into());
        non_negative(&mut e, "lidar.range_sigma_m", l.range_sigma_m, 1.0);
        in_range(&mut e, "lidar.max_range_m", l.max_range_m, 1.0, 150.0);
        in_range(&mut e, "lidar.grazing_limit_deg", l.grazing_limit_deg, 0.0, 90.0);
        check(
            &mut e,
            l.distance_resolution_m == 0.005 || l.distance_resolution_m == 0.01,
            "lidar.distance_resolution_m",
            l.distance_resolution_m,
            "0.005 or 0.01".into(),
        );
        in_range(&mut e, "lidar.difop_period_s", l.difop_period_s, 0.0, 60.0);
        if let Some(n) = &self.navigator {
            e.extend(n.validate().into_iter().map(|i| i.under("navigator")));
        }
        e
    }

    /// Reads and validates a scenario file.
    pub fn load(path: &Path) -> Result<Scenario, ConfigError> {
        Scenario::from_toml(&read_text(path)?, path)
    }

    pub fn from_toml(text: &str, file: &Path) -> Result<Scenario, ConfigError> {
        let mut s: Scenario = parse_validated(text, file, Scenario::validate)?;
        if let Some(n) = s.navigator.as_mut()
            && let Err(message) = n.lidar.read_angles_file()
        {
            let inv = Invalid {
                key: "navigator.lidar.angles_file".into(),
                found: format!("\"{}\"", crate::text::excerpt(&n.lidar.angles_file)),
                expected: format!("a readable angle file ({message})"),
                related: None,
            };
            return Err(crate::validate::locate_error(text, file, inv));
        }
        if s.navigator.is_some() {
            let whole: toml::Table = toml::from_str(text).unwrap_or_default();
            s.navigator_table = whole.get("navigator").and_then(|v| v.as_table()).cloned();
        }
        Ok(s)
    }

    /// What the navigator is told about this vehicle: the defaults, the scenario's `[navigator]`
    /// keys over them, and the keys of `overlay` (a `--config` file's) over those. An error says
    /// what the two together make wrong (each alone is valid).
    pub fn navigator_config(&self, overlay: Option<&toml::Table>) -> Result<crate::config::Config, String> {
        let Some(overlay) = overlay else { return Ok(self.navigator.clone().unwrap_or_default()) };
        let mut merged = self.navigator_table.clone().unwrap_or_default();
        lay_over(&mut merged, overlay);
        let text = toml::to_string(&merged).map_err(|e| e.to_string())?;
        crate::config::Config::from_toml(&text, Path::new("[navigator] with --config over it"))
            .map_err(|e| e.to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_are_a_valid_scenario() {
        assert!(Scenario::default().validate().is_empty(), "{:?}", Scenario::default().validate());
        assert_eq!(Scenario::from_toml("", Path::new("s.toml")).unwrap(), Scenario::default());
    }

    #[test]
    fn a_navigator_table_is_a_configuration_checked_and_located_as_one() {
        let text = "[vehicle]\nlidar_position_m = [0.4, 0.0, 0.9]\n\n[navigator.vehicle]\nlidar_position_m = [0.4, 0.01, 0.9]\n\n[navigator.localizer]\ngyro_bias_deg_per_h = 200.0\n";
        let s = Scenario::from_toml(text, Path::new("s.toml")).unwrap();
        let n = s.navigator_config(None).unwrap();
        assert_eq!(n.vehicle.lidar_position_m, [0.4, 0.01, 0.9]);
        assert_eq!(n.localizer.gyro_bias_deg_per_h, 200.0);
        // a --config file's keys over the table: the rest of the table stays
        let over: toml::Table =
            toml::from_str("[localizer]\nlever_arm_sigma_m = 0.003\n[imu]\nsource = \"none\"\n").unwrap();
        let n = s.navigator_config(Some(&over)).unwrap();
        assert_eq!((n.localizer.lever_arm_sigma_m, n.localizer.gyro_bias_deg_per_h), (0.003, 200.0));
        assert_eq!((n.vehicle.lidar_position_m, n.imu.source), ([0.4, 0.01, 0.9], crate::gnss::imu::ImuSource::None));
        assert_eq!(Scenario::default().navigator_config(None).unwrap(), crate::config::Config::default());
        // what the two make wrong together is said
        let over: toml::Table = toml::from_str("[vehicle]\nmax_track_speed_mps = 0.1\n").unwrap();
        let s = Scenario::from_toml("[navigator.path]\ncruise_speed_mps = 0.3\n", Path::new("s.toml")).unwrap();
        assert!(s.navigator_config(Some(&over)).is_err());
        let e = Scenario::from_toml("[navigator.vehicle]\ntrack_centre_distance_m = 50.0\n", Path::new("s.toml"))
            .unwrap_err();
        assert_eq!((e.line, e.key.as_deref()), (2, Some("navigator.vehicle.track_centre_distance_m")), "{e}");
        let e = Scenario::from_toml("[navigator.vehicle]\nwheels = 4\n", Path::new("s.toml")).unwrap_err();
        assert_eq!(e.line, 2, "{e}");
    }

    #[test]
    fn a_bad_key_is_located() {
        let e = Scenario::from_toml("[route]\nlanes = 9\n", Path::new("s.toml")).unwrap_err();
        assert_eq!((e.line, e.key.as_deref()), (2, Some("route.lanes")));
        let e = Scenario::from_toml("[gnss]\nformat = \"ubx\"\n", Path::new("s.toml")).unwrap_err();
        assert!(e.to_string().contains("unknown variant `ubx`"), "{e}");
    }
}
