//! The top-down picture of a simulated run: tree canopies, trunks, bird nets, the planned route, and
//! the driven path coloured by the GNSS quality the receiver reported along it.

use super::world::World;
use crate::control::route::Route;
use crate::eval::svg::{Panel, Series, Style, render};
use crate::msg::FixQuality;

/// Colour of the path for a reported quality.
fn colour(q: FixQuality) -> &'static str {
    match q {
        FixQuality::RtkFixed => "#1e8449",
        FixQuality::RtkFloat => "#f39c12",
        FixQuality::Dgps | FixQuality::Sbas | FixQuality::Ppp => "#d35400",
        FixQuality::Single => "#c0392b",
        _ => "#7b241c",
    }
}

/// `driven`: the true path (orchard frame) with the quality reported at each point.
pub fn map_svg(world: &World, route: &Route, driven: &[(f64, f64, FixQuality)], title: &str) -> String {
    let mut series = Vec::new();
    for net in &world.nets {
        let mut pts: Vec<(f64, f64)> = net.outline.iter().map(|p| (p.x, p.y)).collect();
        if let Some(&first) = pts.first() {
            pts.push(first);
        }
        series.push(Series::new(if series.is_empty() { "bird net" } else { "" }, "#5dade2", Style::Filled, pts));
    }
    let canopies = world.trees.iter().map(|t| (t.canopy_bound.centre.x, t.canopy_bound.centre.y)).collect();
    series.push(Series::new("canopy", "#82e0aa", Style::Discs(world.canopy_radius_m * 0.9), canopies));
    let trunks = world.trees.iter().map(|t| (t.base.x, t.base.y)).collect();
    series.push(Series::new("trunk", "#6e2c00", Style::Discs(0.12), trunks));
    series.push(Series::new(
        "planned route",
        "#566573",
        Style::Dashed,
        route.vertices().iter().map(|p| (p.x, p.y)).collect(),
    ));
    // one series per run of equal quality, each overlapping the next by a point so that the path is unbroken
    let mut named = std::collections::HashSet::new();
    let mut start = 0;
    while start < driven.len() {
        let q = driven[start].2;
        let end = driven[start..].iter().position(|d| d.2 != q).map_or(driven.len(), |n| start + n);
        let pts: Vec<(f64, f64)> = driven[start..(end + 1).min(driven.len())].iter().map(|d| (d.0, d.1)).collect();
        let name = if named.insert(q) { format!("driven, GNSS {}", q.as_str()) } else { String::new() };
        series.push(Series::new(name, colour(q), Style::Line, pts));
        start = end;
    }
    let panel = Panel {
        title: title.to_owned(),
        x_label: "x along the rows (m)".into(),
        y_label: "y (m)".into(),
        equal_aspect: true,
        series,
    };
    render(&[panel], 1400.0, 520.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::route::scenario_route;
    use crate::sim::scenario::{NetSpec, Scenario};

    #[test]
    fn the_map_shows_nets_trees_route_and_the_path_by_quality() {
        let mut s = Scenario::default();
        s.nets.push(NetSpec {
            outline_m: vec![[30.0, -7.0], [50.0, -7.0], [50.0, -10.5]],
            height_m: 3.5,
            hit_probability: 0.0,
        });
        let w = World::build(&s).unwrap();
        let (route, _) = scenario_route(&s, &w).unwrap();
        let driven = [
            (0.0, -1.75, FixQuality::RtkFixed),
            (5.0, -1.75, FixQuality::RtkFixed),
            (10.0, -1.75, FixQuality::RtkFloat),
        ];
        let svg = map_svg(&w, &route, &driven, "test");
        assert_eq!(svg.matches("<polygon").count(), 1);
        assert_eq!(svg.matches("<circle").count(), 2 * w.trees.len());
        assert!(svg.contains("driven, GNSS rtk_fixed") && svg.contains("driven, GNSS rtk_float"));
    }
}
