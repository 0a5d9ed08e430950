//! The shipped scenarios parse, validate and build into worlds, and document every key.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use orchard_nav::sim::scenario::Scenario;
use orchard_nav::sim::world::{Sky, World};
use std::path::PathBuf;

fn path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fixtures/scenarios").join(name)
}

#[test]
fn every_shipped_scenario_loads_and_builds() {
    for name in ["paper.toml", "open-sky.toml", "harsh.toml"] {
        let s = Scenario::load(&path(name)).unwrap_or_else(|e| panic!("{e}"));
        let w = World::build(&s).unwrap();
        assert_eq!(w.rows_y_m.len(), 5, "{name}");
        assert!(w.trees.len() > 250, "{name}: {}", w.trees.len());
    }
    // ours, not the paper's: the orchards the goals are checked on besides
    for (name, rows) in
        [("young-orchard.toml", 5), ("terraced.toml", 4), ("short-net.toml", 2), ("wrong-fixes.toml", 4)]
    {
        let s = Scenario::load(&path(name)).unwrap_or_else(|e| panic!("{e}"));
        let w = World::build(&s).unwrap();
        assert_eq!(w.rows_y_m.len(), rows, "{name}");
        assert!(!w.nets.is_empty() && w.trees.len() > 40, "{name}: {}", w.trees.len());
    }
}

#[test]
fn the_paper_scenario_has_its_net_over_the_lane_between_rows_3_and_4() {
    let s = Scenario::load(&path("paper.toml")).unwrap();
    let w = World::build(&s).unwrap();
    let lane = w.lanes_y_m[2];
    assert!((lane + 8.75).abs() < 1e-9);
    assert_eq!(w.sky(45.0, lane), Sky::UnderNet);
    assert_eq!(w.sky(45.0, w.lanes_y_m[1]), Sky::Open);
    assert_eq!(w.sky(20.0, lane), Sky::Open);
    let open = Scenario::load(&path("open-sky.toml")).unwrap();
    assert!(open.nets.is_empty());
    assert_eq!(World::build(&open).unwrap().sky(45.0, lane), Sky::Open);
}

#[test]
fn the_wrong_fix_scenario_has_its_net_over_the_second_lane_and_wrong_fixes_beside_the_rows() {
    let s = Scenario::load(&path("wrong-fixes.toml")).unwrap();
    assert!(s.gnss.wrong_fix_per_min > 0.0);
    let w = World::build(&s).unwrap();
    assert_eq!(w.sky(27.0, w.lanes_y_m[1]), Sky::UnderNet);
    assert_ne!(w.sky(27.0, w.lanes_y_m[0]), Sky::UnderNet);
    assert_ne!(w.sky(45.0, w.lanes_y_m[1]), Sky::UnderNet);
}

#[test]
fn every_key_of_a_scenario_file_has_its_comment() {
    for name in ["paper.toml", "open-sky.toml", "harsh.toml"] {
        let text = std::fs::read_to_string(path(name)).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        for (i, line) in lines.iter().enumerate() {
            if !line.starts_with('#') && !line.starts_with('[') && line.contains(" = ") {
                assert!(lines[i - 1].starts_with('#'), "{name}:{}: `{line}` has no comment above it", i + 1);
            }
        }
    }
}
