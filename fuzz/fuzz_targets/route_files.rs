//! Route files and configuration from outside: GeoJSON, CSV and TOML parsers must return a value or a
//! typed error, never panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use orchard_nav::config::Config;
use orchard_nav::control::waypoints::GeoRoute;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = GeoRoute::from_geojson(text, "fuzz");
        let _ = GeoRoute::from_csv(text, "fuzz");
        let _ = Config::from_toml(text, std::path::Path::new("fuzz.toml"));
    }
});
