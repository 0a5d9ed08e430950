//! Gauss–Krüger 6° projection on WGS-84: Krüger's n-series to sixth order (Karney 2011, "Transverse
//! Mercator with an accuracy of a few nanometers"), forward and inverse, with meridian convergence
//! and point scale.
//!
//! The paper's eq. 8 (the classical l-series, printed with the wrong radius and exponents) is not used.
//! Measured against PROJ 9.5 (`fixtures/geo/`, 5,132 points over China's zones 13–23, the southern
//! hemisphere, zone edges, |φ| ≤ 80°, and forced zones out to |Δλ| = 4°): forward and inverse agree to
//! 0.70 µm, which is the 1 µm rounding of the reference file; round trip within 6 nm; convergence
//! within 3.2e-10° and scale within 6.4e-11 of PROJ's (numerical) factors. `tests/integration/geo_reference.rs`
//! asserts 10 µm and 10 nm.
//!
//! Zones: n = ⌊L/6⌋ + 1 with L the east longitude in [0°, 360°), central meridian L0 = 6n − 3, scale 1
//! on the central meridian, false easting 500 km, false northing 0 (northings are negative south of
//! the equator). A zone may be forced (a field straddling a zone edge stays in one zone) as long as
//! the point lies within [`MAX_MERIDIAN_DISTANCE_DEG`] of its central meridian.

use serde::{Deserialize, Serialize};
use std::fmt;

use crate::text::shown;

/// WGS-84 semi-major axis (the paper prints "637,8137 m").
pub const WGS84_A_M: f64 = 6_378_137.0;
/// WGS-84 inverse flattening (the paper prints 298.257233563).
pub const WGS84_INV_F: f64 = 298.257_223_563;
/// False easting of every zone, without zone prefix.
pub const FALSE_EASTING_M: f64 = 500_000.0;
/// How far from its central meridian a point may be projected in a forced zone. The series stays at
/// nanometre accuracy far beyond this; the bound catches a wrong zone number, not a numeric limit.
pub const MAX_MERIDIAN_DISTANCE_DEG: f64 = 9.0;

/// Scale on the central meridian (Gauss–Krüger: 1; UTM would be 0.9996).
const K0: f64 = 1.0;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GeoError {
    #[error("latitude {}° is outside [-90°, 90°]", shown(*lat_deg))]
    LatitudeOutOfRange { lat_deg: f64 },
    #[error("longitude {}° is outside [-180°, 180°]", shown(*lon_deg))]
    LongitudeOutOfRange { lon_deg: f64 },
    #[error("northing {} m lies beyond the pole (|northing| ≤ {pole_m:.3} m, the meridian's quarter)", shown(*northing_m))]
    BeyondPole { northing_m: f64, pole_m: f64 },
    #[error(
        "easting {} m is {distance_deg:.3}° from the central meridian of zone {zone} \
         (at most {MAX_MERIDIAN_DISTANCE_DEG}° allowed)",
        shown(*easting_m)
    )]
    EastingTooFar { easting_m: f64, zone: u8, distance_deg: f64 },
    #[error("{what} is not a finite number")]
    NotFinite { what: &'static str },
    #[error("zone {zone} does not exist (zones are 1..=60)")]
    NoSuchZone { zone: i64 },
    #[error(
        "longitude {}° is {distance_deg:.3}° from the central meridian of zone {zone} \
         (at most {MAX_MERIDIAN_DISTANCE_DEG}° allowed)",
        shown(*lon_deg)
    )]
    TooFarFromMeridian { lon_deg: f64, zone: u8, distance_deg: f64 },
    #[error("point is in zone {found}, the frame is in zone {expected}")]
    ZoneMismatch { expected: u8, found: u8 },
}

/// A 6° Gauss–Krüger zone, 1..=60.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
pub struct Zone(u8);

impl Zone {
    pub fn new(number: i64) -> Result<Self, GeoError> {
        match u8::try_from(number) {
            Ok(n @ 1..=60) => Ok(Zone(n)),
            _ => Err(GeoError::NoSuchZone { zone: number }),
        }
    }

    /// The zone whose 6° band holds `lon_deg` (its west edge belongs to it, its east edge to the next).
    pub fn containing(lon_deg: f64) -> Result<Self, GeoError> {
        if !lon_deg.is_finite() {
            return Err(GeoError::NotFinite { what: "longitude" });
        }
        if lon_deg.abs() > 180.0 {
            return Err(GeoError::LongitudeOutOfRange { lon_deg });
        }
        let east_deg = lon_deg.rem_euclid(360.0);
        // rem_euclid can round up to exactly 360.0 for tiny negative inputs
        let n = ((east_deg / 6.0).floor() as i64).min(59) + 1;
        Zone::new(n)
    }

    pub fn number(self) -> u8 {
        self.0
    }

    /// Central meridian in degrees east, in [3°, 357°].
    pub fn central_meridian_deg(self) -> f64 {
        6.0 * f64::from(self.0) - 3.0
    }
}

impl fmt::Display for Zone {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.0)
    }
}

/// Which zone to project into: the one holding each point, or one fixed zone for a whole field.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ZoneChoice {
    #[default]
    Auto,
    Fixed(Zone),
}

impl ZoneChoice {
    pub fn zone_for(self, lon_deg: f64) -> Result<Zone, GeoError> {
        match self {
            ZoneChoice::Auto => Zone::containing(lon_deg),
            ZoneChoice::Fixed(zone) => Ok(zone),
        }
    }
}

/// WGS-84 geodetic position in degrees (latitude north-positive, longitude east-positive).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GeoPoint {
    pub lat_deg: f64,
    pub lon_deg: f64,
}

impl GeoPoint {
    pub fn new(lat_deg: f64, lon_deg: f64) -> Self {
        GeoPoint { lat_deg, lon_deg }
    }
}

/// A point in a Gauss–Krüger zone plane. `northing_m` is the paper's x, `easting_m` its y (with the
/// 500 km false easting, no zone prefix).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct GridPoint {
    pub zone: Zone,
    pub northing_m: f64,
    pub easting_m: f64,
}

impl GridPoint {
    /// The easting as Chinese topographic maps print it: zone number × 10⁶ m + easting.
    pub fn prefixed_easting_m(&self) -> f64 {
        f64::from(self.zone.number()) * 1.0e6 + self.easting_m
    }
}

/// Local properties of the projection at a point.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct GridFactors {
    /// Meridian convergence γ: the grid bearing of a direction is its true bearing minus γ. Positive
    /// east of the central meridian in the northern hemisphere (≈ Δλ·sin φ).
    pub convergence_rad: f64,
    /// Point scale k: grid distance / ellipsoid distance (1 on the central meridian).
    pub scale: f64,
}

/// The constants of the series for one ellipsoid.
struct Series {
    e: f64,
    e2: f64,
    /// Rectifying radius A (times k0): ξ, η are grid coordinates divided by it.
    k0_a_rect: f64,
    alpha: [f64; 6],
    beta: [f64; 6],
}

impl Series {
    fn wgs84() -> Self {
        let f = 1.0 / WGS84_INV_F;
        let e2 = f * (2.0 - f);
        let n = f / (2.0 - f);
        let n2 = n * n;
        let n3 = n2 * n;
        let n4 = n3 * n;
        let n5 = n4 * n;
        let n6 = n5 * n;
        let a_rect = WGS84_A_M / (1.0 + n) * (1.0 + n2 / 4.0 + n4 / 64.0 + n6 / 256.0);
        // Krüger's coefficients to n^6 (Karney 2011, eq. 35 and 36).
        let alpha = [
            n / 2.0 - 2.0 / 3.0 * n2 + 5.0 / 16.0 * n3 + 41.0 / 180.0 * n4 - 127.0 / 288.0 * n5 + 7891.0 / 37800.0 * n6,
            13.0 / 48.0 * n2 - 3.0 / 5.0 * n3 + 557.0 / 1440.0 * n4 + 281.0 / 630.0 * n5
                - 1_983_433.0 / 1_935_360.0 * n6,
            61.0 / 240.0 * n3 - 103.0 / 140.0 * n4 + 15061.0 / 26880.0 * n5 + 167_603.0 / 181_440.0 * n6,
            49561.0 / 161_280.0 * n4 - 179.0 / 168.0 * n5 + 6_601_661.0 / 7_257_600.0 * n6,
            34729.0 / 80640.0 * n5 - 3_418_889.0 / 1_995_840.0 * n6,
            212_378_941.0 / 319_334_400.0 * n6,
        ];
        let beta = [
            n / 2.0 - 2.0 / 3.0 * n2 + 37.0 / 96.0 * n3 - 1.0 / 360.0 * n4 - 81.0 / 512.0 * n5
                + 96199.0 / 604_800.0 * n6,
            n2 / 48.0 + n3 / 15.0 - 437.0 / 1440.0 * n4 + 46.0 / 105.0 * n5 - 1_118_711.0 / 3_870_720.0 * n6,
            17.0 / 480.0 * n3 - 37.0 / 840.0 * n4 - 209.0 / 4480.0 * n5 + 5569.0 / 90720.0 * n6,
            4397.0 / 161_280.0 * n4 - 11.0 / 504.0 * n5 - 830_251.0 / 7_257_600.0 * n6,
            4583.0 / 161_280.0 * n5 - 108_847.0 / 3_991_680.0 * n6,
            20_648_693.0 / 638_668_800.0 * n6,
        ];
        Series { e: e2.sqrt(), e2, k0_a_rect: K0 * a_rect, alpha, beta }
    }

    /// tan of the conformal latitude from tan of the geodetic latitude.
    fn tau_prime(&self, tau: f64) -> f64 {
        let tau1 = tau.hypot(1.0);
        let sigma = (self.e * (self.e * tau / tau1).atanh()).sinh();
        tau * sigma.hypot(1.0) - sigma * tau1
    }

    /// Inverts [`Self::tau_prime`] by Newton's method (converges in 2–3 steps for |φ| < 90°).
    fn tau_from_tau_prime(&self, tau_prime: f64) -> f64 {
        let mut tau = tau_prime;
        for _ in 0..8 {
            let tp = self.tau_prime(tau);
            let step = (tau_prime - tp) / tp.hypot(1.0) * (1.0 + (1.0 - self.e2) * tau * tau)
                / ((1.0 - self.e2) * tau.hypot(1.0));
            tau += step;
            if step.abs() <= 1e-15 * tau.abs().max(1.0) {
                break;
            }
        }
        tau
    }
}

fn series() -> &'static Series {
    static SERIES: std::sync::OnceLock<Series> = std::sync::OnceLock::new();
    SERIES.get_or_init(Series::wgs84)
}

fn check_lat_lon(p: GeoPoint) -> Result<(), GeoError> {
    if !p.lat_deg.is_finite() {
        return Err(GeoError::NotFinite { what: "latitude" });
    }
    if !p.lon_deg.is_finite() {
        return Err(GeoError::NotFinite { what: "longitude" });
    }
    if p.lat_deg.abs() > 90.0 {
        return Err(GeoError::LatitudeOutOfRange { lat_deg: p.lat_deg });
    }
    if p.lon_deg.abs() > 180.0 {
        return Err(GeoError::LongitudeOutOfRange { lon_deg: p.lon_deg });
    }
    Ok(())
}

/// Longitude relative to the zone's central meridian, in (−180°, 180°].
fn meridian_distance_deg(lon_deg: f64, zone: Zone) -> f64 {
    let d = (lon_deg - zone.central_meridian_deg()).rem_euclid(360.0);
    if d > 180.0 { d - 360.0 } else { d }
}

/// Projects `p` into `zone`.
pub fn forward(p: GeoPoint, zone: Zone) -> Result<GridPoint, GeoError> {
    forward_with_factors(p, zone).map(|(g, _)| g)
}

/// Projects `p` into `zone` and returns the meridian convergence and point scale there.
pub fn forward_with_factors(p: GeoPoint, zone: Zone) -> Result<(GridPoint, GridFactors), GeoError> {
    check_lat_lon(p)?;
    let dlon_deg = meridian_distance_deg(p.lon_deg, zone);
    if dlon_deg.abs() > MAX_MERIDIAN_DISTANCE_DEG {
        return Err(GeoError::TooFarFromMeridian {
            lon_deg: p.lon_deg,
            zone: zone.number(),
            distance_deg: dlon_deg.abs(),
        });
    }
    let s = series();
    let lam = dlon_deg.to_radians();
    let (sin_lam, cos_lam) = lam.sin_cos();
    let phi = p.lat_deg.to_radians();
    let tau = phi.tan();
    let tau_p = s.tau_prime(tau);
    // Gauss–Schreiber: conformal sphere → transverse Mercator on the sphere
    let xi_p = tau_p.atan2(cos_lam);
    let eta_p = (sin_lam / tau_p.hypot(cos_lam)).asinh();
    // Krüger's series: sphere → ellipsoid, with the derivative (p + i q) for convergence and scale
    let (mut xi, mut eta) = (xi_p, eta_p);
    let (mut dp, mut dq) = (1.0, 0.0);
    for (j, alpha) in (1..=6).zip(s.alpha) {
        let k = 2.0 * f64::from(j);
        let (sin_x, cos_x) = (k * xi_p).sin_cos();
        let (sinh_e, cosh_e) = ((k * eta_p).sinh(), (k * eta_p).cosh());
        xi += alpha * sin_x * cosh_e;
        eta += alpha * cos_x * sinh_e;
        dp += k * alpha * cos_x * cosh_e;
        dq += k * alpha * sin_x * sinh_e;
    }
    let grid = GridPoint { zone, northing_m: s.k0_a_rect * xi, easting_m: FALSE_EASTING_M + s.k0_a_rect * eta };
    let gamma_sphere = (tau_p * sin_lam).atan2(tau_p.hypot(1.0) * cos_lam);
    let gamma = gamma_sphere + dq.atan2(dp);
    let k_sphere = (1.0 - s.e2 * phi.sin().powi(2)).sqrt() * tau.hypot(1.0) / tau_p.hypot(cos_lam);
    // k = k0 · k'(sphere) · (A / a)·|p + i q|, and k0_a_rect = k0·A
    let scale = k_sphere * s.k0_a_rect / WGS84_A_M * dp.hypot(dq);
    Ok((grid, GridFactors { convergence_rad: gamma, scale }))
}

/// Unprojects a grid point back to latitude/longitude (longitude in (−180°, 180°]).
pub fn inverse(g: GridPoint) -> Result<GeoPoint, GeoError> {
    if !g.northing_m.is_finite() {
        return Err(GeoError::NotFinite { what: "northing" });
    }
    if !g.easting_m.is_finite() {
        return Err(GeoError::NotFinite { what: "easting" });
    }
    let s = series();
    let pole_m = s.k0_a_rect * std::f64::consts::FRAC_PI_2;
    if g.northing_m.abs() > pole_m {
        return Err(GeoError::BeyondPole { northing_m: g.northing_m, pole_m });
    }
    let xi = g.northing_m / s.k0_a_rect;
    let eta = (g.easting_m - FALSE_EASTING_M) / s.k0_a_rect;
    // η = 3 is already ~84° from the meridian (and sinh overflows far beyond): refused at once; the
    // zone's useful width is far narrower, and a point beyond it is refused after inversion (below)
    if eta.is_nan() || eta.abs() >= 3.0 {
        return Err(GeoError::EastingTooFar { easting_m: g.easting_m, zone: g.zone.number(), distance_deg: 90.0 });
    }
    let (mut xi_p, mut eta_p) = (xi, eta);
    for (j, beta) in (1..=6).zip(s.beta) {
        let k = 2.0 * f64::from(j);
        xi_p -= beta * (k * xi).sin() * (k * eta).cosh();
        eta_p -= beta * (k * xi).cos() * (k * eta).sinh();
    }
    let sinh_eta = eta_p.sinh();
    let (sin_xi, cos_xi) = xi_p.sin_cos();
    let tau_p = sin_xi / sinh_eta.hypot(cos_xi);
    let lam = sinh_eta.atan2(cos_xi);
    let tau = s.tau_from_tau_prime(tau_p);
    let lat_deg = tau.atan().to_degrees();
    let lon = g.zone.central_meridian_deg() + lam.to_degrees();
    let lon_deg = if lon > 180.0 { lon - 360.0 } else { lon };
    if !lat_deg.is_finite() || !lon_deg.is_finite() {
        return Err(GeoError::NotFinite { what: "unprojected position" });
    }
    let distance_deg = meridian_distance_deg(lon_deg, g.zone).abs();
    if distance_deg > MAX_MERIDIAN_DISTANCE_DEG {
        return Err(GeoError::EastingTooFar { easting_m: g.easting_m, zone: g.zone.number(), distance_deg });
    }
    Ok(GeoPoint { lat_deg, lon_deg })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn zone(n: i64) -> Zone {
        Zone::new(n).unwrap()
    }

    #[test]
    fn zone_numbers_follow_floor_l_over_6_plus_1() {
        assert_eq!(Zone::containing(116.39).unwrap().number(), 20);
        assert_eq!(zone(20).central_meridian_deg(), 117.0);
        // the west edge belongs to the zone, the east edge to the next one
        assert_eq!(Zone::containing(114.0).unwrap().number(), 20);
        assert_eq!(Zone::containing(113.999_999).unwrap().number(), 19);
        assert_eq!(Zone::containing(0.0).unwrap().number(), 1);
        assert_eq!(Zone::containing(-3.0).unwrap().number(), 60);
        assert_eq!(Zone::containing(-1e-300).unwrap().number(), 60);
        assert_eq!(Zone::containing(179.9).unwrap().number(), 30);
        assert!(Zone::new(0).is_err());
        assert!(Zone::new(61).is_err());
        assert!(Zone::containing(f64::NAN).is_err());
    }

    #[test]
    fn central_meridian_maps_to_false_easting_and_meridian_arc() {
        let (g, f) = forward_with_factors(GeoPoint::new(0.0, 117.0), zone(20)).unwrap();
        assert!(g.northing_m.abs() < 1e-9);
        assert!((g.easting_m - FALSE_EASTING_M).abs() < 1e-9);
        assert!((f.scale - 1.0).abs() < 1e-15);
        assert!(f.convergence_rad.abs() < 1e-15);
        // quarter meridian of WGS-84: 10,001,965.729 m
        let pole = forward(GeoPoint::new(90.0, 117.0), zone(20)).unwrap();
        assert!((pole.northing_m - 10_001_965.729_3).abs() < 1e-3, "{}", pole.northing_m);
    }

    #[test]
    fn convergence_at_three_degrees_east_at_forty_north_is_about_1_93_degrees() {
        let (_, f) = forward_with_factors(GeoPoint::new(40.0, 120.0), zone(20)).unwrap();
        // PROJ 9.5 get_factors: 1.929409692340772°, meridional scale 1.0008078199373391 (PROJ takes
        // numerical derivatives: its meridional and parallel scales differ by 6e-11 here)
        assert!((f.convergence_rad.to_degrees() - 1.929_409_692_340_772).abs() < 1e-9);
        assert!((f.scale - 1.000_807_819_937_339_1).abs() < 1e-10);
    }

    #[test]
    fn convergence_matches_the_grid_bearing_of_a_step_due_north() {
        // independent of the closed form: difference the projection along the meridian
        for (lat, lon) in [(40.0, 120.0), (-33.0, 112.5), (70.0, 114.2), (10.0, 119.9)] {
            let (g0, f) = forward_with_factors(GeoPoint::new(lat, lon), zone(20)).unwrap();
            let g1 = forward(GeoPoint::new(lat + 1e-6, lon), zone(20)).unwrap();
            let grid_bearing = (g1.easting_m - g0.easting_m).atan2(g1.northing_m - g0.northing_m);
            assert!((grid_bearing + f.convergence_rad).abs() < 1e-7, "{lat},{lon}");
        }
    }

    #[test]
    fn scale_matches_the_ratio_of_grid_to_ellipsoid_distance() {
        // a small step along the parallel: ellipsoid length N cos φ dλ
        let (lat, lon) = (40.0_f64, 120.0);
        let (g0, f) = forward_with_factors(GeoPoint::new(lat, lon), zone(20)).unwrap();
        let dlon = 1e-6_f64;
        let g1 = forward(GeoPoint::new(lat, lon + dlon), zone(20)).unwrap();
        let e2 = series().e2;
        let n_radius = WGS84_A_M / (1.0 - e2 * lat.to_radians().sin().powi(2)).sqrt();
        let ellipsoid_m = n_radius * lat.to_radians().cos() * dlon.to_radians();
        let grid_m = (g1.easting_m - g0.easting_m).hypot(g1.northing_m - g0.northing_m);
        assert!((grid_m / ellipsoid_m - f.scale).abs() < 1e-7);
    }

    #[test]
    fn inverse_undoes_forward_to_a_nanometre() {
        for lat in [-80.0, -45.0, -0.001, 0.0, 12.0, 39.9, 60.0, 80.0] {
            for dlon in [-4.0, -3.0, -0.3, 0.0, 1.0, 2.999, 4.0] {
                let p = GeoPoint::new(lat, 117.0 + dlon);
                let g = forward(p, zone(20)).unwrap();
                let back = inverse(g).unwrap();
                let again = forward(back, zone(20)).unwrap();
                assert!((again.northing_m - g.northing_m).abs() < 1e-8);
                assert!((again.easting_m - g.easting_m).abs() < 1e-8);
                assert!((back.lat_deg - lat).abs() < 1e-11 && (back.lon_deg - p.lon_deg).abs() < 1e-11);
            }
        }
    }

    #[test]
    fn forced_zone_far_from_its_meridian_is_refused() {
        let err = forward(GeoPoint::new(40.0, 130.0), zone(20)).unwrap_err();
        assert!(matches!(err, GeoError::TooFarFromMeridian { zone: 20, .. }), "{err}");
        assert!(forward(GeoPoint::new(40.0, 125.9), zone(20)).is_ok());
    }

    #[test]
    fn bad_inputs_are_typed_errors_not_panics() {
        assert!(matches!(forward(GeoPoint::new(f64::NAN, 117.0), zone(20)), Err(GeoError::NotFinite { .. })));
        assert!(matches!(forward(GeoPoint::new(91.0, 117.0), zone(20)), Err(GeoError::LatitudeOutOfRange { .. })));
        assert!(matches!(
            inverse(GridPoint { zone: zone(20), northing_m: f64::INFINITY, easting_m: 5e5 }),
            Err(GeoError::NotFinite { .. })
        ));
        assert!(inverse(GridPoint { zone: zone(20), northing_m: 4e6, easting_m: 5e9 }).is_err());
    }

    #[test]
    fn western_longitudes_wrap_into_zones_31_to_60() {
        let p = GeoPoint::new(51.5, -0.12);
        let z = Zone::containing(p.lon_deg).unwrap();
        assert_eq!(z.number(), 60);
        let back = inverse(forward(p, z).unwrap()).unwrap();
        assert!((back.lon_deg - p.lon_deg).abs() < 1e-11);
    }

    #[test]
    fn points_outside_the_projections_domain_are_refused_with_the_reason() {
        let zone = Zone::new(20).unwrap();
        let beyond = inverse(GridPoint { zone, northing_m: 1e12, easting_m: 500_000.0 }).unwrap_err();
        assert!(matches!(beyond, GeoError::BeyondPole { .. }), "{beyond}");
        assert!(inverse(GridPoint { zone, northing_m: -1.1e7, easting_m: 500_000.0 }).is_err());
        assert!(inverse(GridPoint { zone, northing_m: 9_999_000.0, easting_m: 500_000.0 }).is_ok(), "near the pole");
        let wide = inverse(GridPoint { zone, northing_m: 4_000_000.0, easting_m: 2_500_000.0 }).unwrap_err();
        assert!(matches!(wide, GeoError::EastingTooFar { .. }), "{wide}");
        let wide = inverse(GridPoint { zone, northing_m: 4_000_000.0, easting_m: -1e300 }).unwrap_err();
        assert!(matches!(wide, GeoError::EastingTooFar { .. }), "{wide}");
        for lon in [181.0, 1e300, -1e6, -180.5] {
            let e = forward(GeoPoint::new(40.0, lon), Zone::containing(117.0).unwrap()).unwrap_err();
            assert!(matches!(e, GeoError::LongitudeOutOfRange { .. }), "{lon}: {e}");
        }
        assert!(Zone::containing(181.0).is_err());
    }
}
