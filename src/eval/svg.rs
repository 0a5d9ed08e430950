//! Minimal SVG line plots: time series in stacked panels and top-down maps with equal axes. Text is
//! SVG text, so no font files are needed and the output is byte-for-byte deterministic.

use std::fmt::Write as _;

/// How a series is drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Style {
    Line,
    Dashed,
    Dots,
    /// A closed polygon, filled translucent.
    Filled,
    /// A disc of this radius (in data units) at every point.
    Discs(f64),
}

#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    pub name: String,
    pub color: &'static str,
    pub style: Style,
    pub points: Vec<(f64, f64)>,
}

impl Series {
    pub fn new(name: impl Into<String>, color: &'static str, style: Style, points: Vec<(f64, f64)>) -> Self {
        Series { name: name.into(), color, style, points }
    }
}

/// One panel: axes, labels and series.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Panel {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    /// Same scale on both axes (maps).
    pub equal_aspect: bool,
    pub series: Vec<Series>,
}

const MARGIN_L: f64 = 70.0;
const MARGIN_R: f64 = 20.0;
const MARGIN_T: f64 = 30.0;
const MARGIN_B: f64 = 45.0;

/// A 1-2-5 step giving about `target` intervals over `span`.
fn nice_step(span: f64, target: f64) -> f64 {
    let raw = (span / target).max(1e-12);
    let mag = 10f64.powf(raw.log10().floor());
    let norm = raw / mag;
    let nice = if norm < 1.5 {
        1.0
    } else if norm < 3.5 {
        2.0
    } else if norm < 7.5 {
        5.0
    } else {
        10.0
    };
    nice * mag
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}

fn fmt_tick(v: f64, step: f64) -> String {
    let decimals = if step >= 1.0 { 0 } else { (-step.log10().floor()) as usize };
    // + 0.0 turns −0 into 0
    format!("{:.decimals$}", v + 0.0)
}

/// Multiples of `step` within [lo, hi], each computed from its index (no accumulated error).
fn ticks(lo: f64, hi: f64, step: f64) -> impl Iterator<Item = f64> {
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    (first..=last).map(move |k| k as f64 * step)
}

impl Panel {
    fn bounds(&self) -> (f64, f64, f64, f64) {
        let mut b = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
        for (x, y) in self.series.iter().flat_map(|s| s.points.iter()).filter(|(x, y)| x.is_finite() && y.is_finite()) {
            b = (b.0.min(*x), b.1.max(*x), b.2.min(*y), b.3.max(*y));
        }
        if !b.0.is_finite() {
            return (0.0, 1.0, 0.0, 1.0);
        }
        let pad = |lo: f64, hi: f64| {
            let span = (hi - lo).max(1e-9);
            (lo - 0.04 * span, hi + 0.04 * span)
        };
        let (x0, x1) = pad(b.0, b.1);
        let (y0, y1) = pad(b.2, b.3);
        (x0, x1, y0, y1)
    }

    /// Renders at (`ox`, `oy`) in a `w` × `h` box.
    fn render(&self, out: &mut String, ox: f64, oy: f64, w: f64, h: f64) {
        let (mut x0, mut x1, mut y0, mut y1) = self.bounds();
        let pw = w - MARGIN_L - MARGIN_R;
        let ph = h - MARGIN_T - MARGIN_B;
        if self.equal_aspect {
            // widen the tighter axis so one metre is as long on both
            let scale = (pw / (x1 - x0)).min(ph / (y1 - y0));
            let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
            let (hx, hy) = (0.5 * pw / scale, 0.5 * ph / scale);
            (x0, x1, y0, y1) = (cx - hx, cx + hx, cy - hy, cy + hy);
        }
        let px = |x: f64| ox + MARGIN_L + (x - x0) / (x1 - x0) * pw;
        let py = |y: f64| oy + MARGIN_T + (y1 - y) / (y1 - y0) * ph;
        let _ = writeln!(
            out,
            r##"<rect x="{:.1}" y="{:.1}" width="{pw:.1}" height="{ph:.1}" fill="#fff" stroke="#333"/>"##,
            ox + MARGIN_L,
            oy + MARGIN_T
        );
        let _ = writeln!(
            out,
            r#"<text x="{:.1}" y="{:.1}" font-size="14" text-anchor="middle">{}</text>"#,
            ox + MARGIN_L + pw / 2.0,
            oy + 18.0,
            escape(&self.title)
        );
        let xs = nice_step(x1 - x0, 8.0);
        for v in ticks(x0, x1, xs) {
            let x = px(v);
            let _ = writeln!(
                out,
                r##"<line x1="{x:.1}" y1="{:.1}" x2="{x:.1}" y2="{:.1}" stroke="#ddd"/><text x="{x:.1}" y="{:.1}" font-size="11" text-anchor="middle">{}</text>"##,
                oy + MARGIN_T,
                oy + MARGIN_T + ph,
                oy + MARGIN_T + ph + 15.0,
                fmt_tick(v, xs)
            );
        }
        let ys = nice_step(y1 - y0, 6.0);
        for v in ticks(y0, y1, ys) {
            let y = py(v);
            let _ = writeln!(
                out,
                r##"<line x1="{:.1}" y1="{y:.1}" x2="{:.1}" y2="{y:.1}" stroke="#ddd"/><text x="{:.1}" y="{:.1}" font-size="11" text-anchor="end">{}</text>"##,
                ox + MARGIN_L,
                ox + MARGIN_L + pw,
                ox + MARGIN_L - 5.0,
                y + 4.0,
                fmt_tick(v, ys)
            );
        }
        let _ = writeln!(
            out,
            r#"<text x="{:.1}" y="{:.1}" font-size="12" text-anchor="middle">{}</text>"#,
            ox + MARGIN_L + pw / 2.0,
            oy + h - 8.0,
            escape(&self.x_label)
        );
        let (lx, ly) = (ox + 16.0, oy + MARGIN_T + ph / 2.0);
        let _ = writeln!(
            out,
            r#"<text x="{lx:.1}" y="{ly:.1}" font-size="12" text-anchor="middle" transform="rotate(-90 {lx:.1} {ly:.1})">{}</text>"#,
            escape(&self.y_label)
        );
        let _ = writeln!(
            out,
            r#"<clipPath id="c{oy:.0}"><rect x="{:.1}" y="{:.1}" width="{pw:.1}" height="{ph:.1}"/></clipPath><g clip-path="url(#c{oy:.0})">"#,
            ox + MARGIN_L,
            oy + MARGIN_T
        );
        for s in &self.series {
            let pts: Vec<(f64, f64)> =
                s.points.iter().filter(|(x, y)| x.is_finite() && y.is_finite()).map(|&(x, y)| (px(x), py(y))).collect();
            match s.style {
                Style::Discs(r) => {
                    let r_px = r / (x1 - x0) * pw;
                    for (x, y) in &pts {
                        let _ = writeln!(
                            out,
                            r#"<circle cx="{x:.1}" cy="{y:.1}" r="{r_px:.2}" fill="{}" fill-opacity="0.5"/>"#,
                            s.color
                        );
                    }
                }
                Style::Filled => {
                    let d: Vec<String> = pts.iter().map(|(x, y)| format!("{x:.1},{y:.1}")).collect();
                    let _ = writeln!(
                        out,
                        r#"<polygon points="{}" fill="{}" fill-opacity="0.25" stroke="{}" stroke-width="1"/>"#,
                        d.join(" "),
                        s.color,
                        s.color
                    );
                }
                Style::Dots => {
                    for (x, y) in &pts {
                        let _ = writeln!(out, r#"<circle cx="{x:.1}" cy="{y:.1}" r="1.6" fill="{}"/>"#, s.color);
                    }
                }
                Style::Line | Style::Dashed => {
                    let mut d = String::new();
                    for (i, (x, y)) in pts.iter().enumerate() {
                        let _ = write!(d, "{}{x:.1},{y:.1}", if i == 0 { "M" } else { " L" });
                    }
                    let dash = if s.style == Style::Dashed { r#" stroke-dasharray="6 4""# } else { "" };
                    let _ =
                        writeln!(out, r#"<path d="{d}" fill="none" stroke="{}" stroke-width="1.5"{dash}/>"#, s.color);
                }
            }
        }
        out.push_str("</g>\n");
        for (i, s) in self.series.iter().filter(|s| !s.name.is_empty()).enumerate() {
            let y = oy + MARGIN_T + 16.0 + 16.0 * i as f64;
            let x = ox + MARGIN_L + pw - 190.0;
            let _ = writeln!(
                out,
                r##"<rect x="{:.1}" y="{:.1}" width="14" height="4" fill="{}"/><text x="{:.1}" y="{:.1}" font-size="11" fill="#222">{}</text>"##,
                x,
                y - 4.0,
                s.color,
                x + 20.0,
                y + 1.0,
                escape(&s.name)
            );
        }
    }
}

/// Panels stacked vertically, each `width` × `panel_height` pixels.
pub fn render(panels: &[Panel], width: f64, panel_height: f64) -> String {
    let height = panel_height * panels.len().max(1) as f64;
    let mut out = format!(
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width:.0}" height="{height:.0}" viewBox="0 0 {width:.0} {height:.0}" font-family="sans-serif">
"#
    );
    for (i, p) in panels.iter().enumerate() {
        p.render(&mut out, 0.0, panel_height * i as f64, width, panel_height);
    }
    out.push_str("</svg>\n");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nice_steps_are_one_two_five() {
        assert_eq!(nice_step(10.0, 10.0), 1.0);
        assert_eq!(nice_step(0.5, 5.0), 0.1);
        assert!((nice_step(37.0, 8.0) - 5.0).abs() < 1e-12);
        assert!((nice_step(0.023, 6.0) - 0.005).abs() < 1e-15);
    }

    #[test]
    fn ticks_are_exact_multiples_and_never_minus_zero() {
        let t: Vec<f64> = ticks(-0.31, 0.2, 0.1).collect();
        assert_eq!(t.len(), 6);
        assert_eq!(fmt_tick(t[3], 0.1), "0.0");
        assert_eq!(fmt_tick(-0.0, 1.0), "0");
        assert_eq!(ticks(0.5, 0.6, 1.0).count(), 0);
    }

    #[test]
    fn a_plot_is_well_formed_svg_with_every_series() {
        let panel = Panel {
            title: "lateral <deviation>".into(),
            x_label: "t (s)".into(),
            y_label: "d (m)".into(),
            equal_aspect: false,
            series: vec![
                Series::new("d", "#c00", Style::Line, vec![(0.0, 0.1), (1.0, 0.0)]),
                Series::new("ref", "#00c", Style::Dots, vec![(0.5, 0.05)]),
            ],
        };
        let svg = render(&[panel.clone(), Panel { equal_aspect: true, ..panel }], 600.0, 300.0);
        assert!(svg.starts_with("<svg") && svg.ends_with("</svg>\n"));
        assert!(svg.contains("lateral &lt;deviation&gt;"));
        assert_eq!(svg.matches("<path").count(), 2);
        assert_eq!(svg.matches("<circle").count(), 2);
    }

    #[test]
    fn empty_and_non_finite_series_do_not_break_the_plot() {
        let panel =
            Panel { series: vec![Series::new("x", "#000", Style::Line, vec![(f64::NAN, 1.0)])], ..Panel::default() };
        let svg = render(&[panel], 400.0, 200.0);
        assert!(!svg.contains("NaN"));
    }
}
