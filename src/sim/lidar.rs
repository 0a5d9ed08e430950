//! The RS-LiDAR-16 twin's scene: what each firing meets in the simulated orchard. The sensor's own
//! timing, beams and packets are the codec's half ([`Rs16Emitter`](crate::lidar::sim::Rs16Emitter));
//! this file places the sensor on the vehicle and answers each firing from the world.
//!
//! **What a firing returns** ([`RayIndex::cast`]): the first surface along the ray that sends light
//! back — ground, trunk, weed, or a leaf cluster or net that the ray's crossing happens to hit
//! (`foliage_density`, `hit_probability`). Then the sensor: a hit whose incidence on the ground or
//! a trunk is beyond `grazing_limit_deg` is lost with a probability rising linearly to 1 at 90°;
//! the range gets Gaussian noise of `range_sigma_m` and is cut at `max_range_m` (the emitter
//! quantises it to `distance_resolution_m`); the intensity is the surface's reflectivity, shaded by
//! incidence (leaves and nets, whose orientation the spheres and planes do not model, get a fixed
//! average shading) and varied by 8 %. Every firing draws the same four numbers from the emitter's
//! stream (ray key, range noise, dropout, shading), whatever it hits.
//!
//! Not modelled: beam divergence and mixed pixels at edges, the sensor's own body, rain and dust,
//! intensity-dependent dropouts.

use nalgebra::{Rotation3, Vector3};
use rand::{Rng, RngExt};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use super::raycast::{RayHit, RayIndex, Surface};
use super::scenario::Scenario;
use super::vehicle::Pose3;
use super::world::World;
use crate::lidar::sim::{Firing, LidarPacket, LidarSimError, Rs16Emitter, Rs16Settings, Scene, SensorPose};
use crate::time::Stamp;
use crate::vehicle::mounting_rotation;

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

/// The orchard as the sensor sees it.
#[derive(Debug)]
struct OrchardScene {
    index: RayIndex,
    range_sigma_m: f64,
    max_range_m: f64,
    grazing_limit_rad: f64,
    grazing_limit_cos: f64,
    counts: LidarTwinCounts,
}

impl OrchardScene {
    /// Casts one firing, draws its four numbers, and says what hit and what was sent.
    fn cast(&mut self, f: &Firing, rng: &mut ChaCha8Rng) -> (Option<RayHit>, Option<(f64, u8)>) {
        let key = rng.next_u64();
        let noise: f64 = StandardNormal.sample(rng);
        let u_loss: f64 = rng.random();
        let shade: f64 = StandardNormal.sample(rng);
        let hit = self.index.cast(&f.origin, &f.direction, self.max_range_m, key);
        let sent = hit.and_then(|h| self.sense(&h, &f.direction, noise, u_loss, shade));
        if hit.is_none() {
            self.counts.no_target += 1;
        }
        if let (Some(_), Some(h)) = (sent, hit)
            && let Some(c) = self.counts.returns_by_surface.get_mut(surface_index(h.surface))
        {
            *c += 1;
        }
        (hit, sent)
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

/// The scene, telling an observer about every firing.
struct Observed<'a, O: FnMut(&FiringTruth) + ?Sized> {
    scene: &'a mut OrchardScene,
    observe: &'a mut O,
}

impl<O: FnMut(&FiringTruth) + ?Sized> Scene for Observed<'_, O> {
    fn fire(&mut self, f: &Firing, rng: &mut ChaCha8Rng) -> Option<(f64, u8)> {
        let (hit, sent) = self.scene.cast(f, rng);
        (self.observe)(&FiringTruth {
            stamp: f.stamp,
            laser: f.laser,
            azimuth_deg: f.azimuth_deg,
            origin: f.origin,
            direction: f.direction,
            hit,
            sent_range_m: sent.map(|s| s.0),
        });
        sent
    }
}

/// The simulated RS-LiDAR-16 on the vehicle.
#[derive(Debug)]
pub struct LidarTwin {
    emitter: Rs16Emitter,
    scene: OrchardScene,
    /// The LiDAR's origin in the vehicle frame (its axes are the vehicle's).
    mount_m: Vector3<f64>,
    /// The sensor's axes in the vehicle's (`lidar_rotation_deg`; none: level, looking forward).
    mount_rotation: Option<Rotation3<f64>>,
}

impl LidarTwin {
    /// The sensor of `scenario` (its `[lidar]`, the LiDAR's place on the vehicle, the leaves'
    /// density and the start of the UTC clock) looking at `world`; `seed` drives its noise and
    /// dropouts; `start` is the time of its first firing.
    pub fn new(scenario: &Scenario, world: &World, seed: u64, start: Stamp) -> Result<LidarTwin, LidarSimError> {
        let spec = &scenario.lidar;
        let settings = Rs16Settings {
            rpm: spec.rpm,
            distance_resolution_m: spec.distance_resolution_m,
            difop_period_s: spec.difop_period_s,
            start_unix_s: scenario.start_unix_s,
        };
        Ok(LidarTwin {
            emitter: Rs16Emitter::new(&settings, seed, start)?,
            scene: OrchardScene {
                index: RayIndex::new(world, scenario.trees.foliage_density),
                range_sigma_m: spec.range_sigma_m,
                max_range_m: spec.max_range_m,
                grazing_limit_rad: spec.grazing_limit_deg.to_radians(),
                grazing_limit_cos: spec.grazing_limit_deg.to_radians().cos(),
                counts: LidarTwinCounts::default(),
            },
            mount_m: Vector3::from(scenario.vehicle.lidar_position_m),
            mount_rotation: scenario.vehicle.lidar_rotation_deg.map(|r| mounting_rotation(r).to_rotation_matrix()),
        })
    }

    /// Emits, in time order, every packet due by `until`. `pose_at(t)` gives the vehicle's pose
    /// (orchard frame) at time t; it is asked only for t in [the previous call's `until`, `until`),
    /// in increasing order.
    pub fn run_until(
        &mut self,
        until: Stamp,
        pose_at: &dyn Fn(Stamp) -> Pose3,
        out: &mut dyn FnMut(LidarPacket),
    ) -> Result<(), LidarSimError> {
        self.run_until_observed(until, pose_at, out, &mut |_| {})
    }

    /// [`LidarTwin::run_until`], telling `observe` about every firing cast.
    pub fn run_until_observed(
        &mut self,
        until: Stamp,
        pose_at: &dyn Fn(Stamp) -> Pose3,
        out: &mut dyn FnMut(LidarPacket),
        observe: &mut dyn FnMut(&FiringTruth),
    ) -> Result<(), LidarSimError> {
        let (mount, mount_rotation) = (self.mount_m, self.mount_rotation);
        let sensor_at = |t: Stamp| {
            let pose = pose_at(t);
            let vehicle = pose.rotation();
            let rotation = match mount_rotation {
                Some(r) => (vehicle * r).into_inner(),
                None => vehicle.into_inner(),
            };
            SensorPose { rotation, origin: vehicle.into_inner() * mount + pose.position }
        };
        let mut scene = Observed { scene: &mut self.scene, observe };
        self.emitter.run_until(until, &sensor_at, &mut scene, out)
    }

    pub fn counts(&self) -> LidarTwinCounts {
        let e = self.emitter.counts();
        LidarTwinCounts {
            firings: e.firings,
            returns: e.returns,
            msop_packets: e.msop_packets,
            difop_packets: e.difop_packets,
            ..self.scene.counts
        }
    }

    /// The spatial index the twin casts against.
    pub fn index(&self) -> &RayIndex {
        &self.scene.index
    }
}
