//! Inline SVG charts for the report and the comparison page. Every chart has a title for
//! screen readers, both axes titled and ticked, a legend naming every series and reference line,
//! and the values that matter printed beside their points, so a static, printed or screenshotted
//! copy says what the page says (tooltips only repeat them).

use std::fmt::Write as _;

/// Series colours, in the order series are added (distinguishable in greyscale print too).
pub const PALETTE: &[&str] = &["#c33", "#36c", "#2a7", "#c80", "#84c", "#088", "#a55", "#555", "#c3a", "#7a2"];

/// How values map to positions along one axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Scale {
    Linear {
        min: f64,
        max: f64,
    },
    /// Base-10, between two powers of ten (`10^lo ..= 10^hi`).
    Log {
        lo: i32,
        hi: i32,
    },
}

impl Scale {
    /// The position of `v` in `0..=1` (values outside the range are clamped to its edges).
    fn unit(&self, v: f64) -> f64 {
        match *self {
            Scale::Linear { min, max } => ((v - min) / (max - min).max(f64::MIN_POSITIVE)).clamp(0.0, 1.0),
            Scale::Log { lo, hi } => ((v.max(1e-300).log10() - f64::from(lo)) / f64::from((hi - lo).max(1))).clamp(0.0, 1.0),
        }
    }

    /// A log scale spanning every positive value given (at least one decade).
    pub fn log_over(values: impl IntoIterator<Item = f64>) -> Scale {
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for v in values.into_iter().filter(|v| v.is_finite() && *v > 0.0) {
            lo = lo.min(v);
            hi = hi.max(v);
        }
        if !lo.is_finite() {
            return Scale::Log { lo: -1, hi: 1 };
        }
        let (lo, hi) = (lo.log10().floor() as i32, hi.log10().ceil() as i32);
        Scale::Log { lo, hi: hi.max(lo + 1) }
    }

    /// A linear scale from 0 (or the smallest value, if negative) to a little above the largest.
    pub fn linear_over(values: impl IntoIterator<Item = f64>) -> Scale {
        let (mut min, mut max) = (0.0f64, f64::NEG_INFINITY);
        for v in values.into_iter().filter(|v| v.is_finite()) {
            min = min.min(v);
            max = max.max(v);
        }
        if !max.is_finite() || max <= min {
            max = min + 1.0;
        }
        Scale::Linear { min, max: nice_ceiling(max) }
    }

    /// Tick values and their labels.
    fn ticks(&self) -> Vec<(f64, String)> {
        match *self {
            Scale::Linear { min, max } => {
                let step = nice_step((max - min) / 5.0);
                let first = (min / step).ceil() as i64;
                let last = (max / step + 1e-9).floor() as i64;
                (first..=last).map(|i| i as f64 * step).map(|v| (v, number(v))).collect()
            }
            Scale::Log { lo, hi } => (lo..=hi).map(|e| (10f64.powi(e), power_of_ten(e))).collect(),
        }
    }
}

/// `1`, `10`, `0.01`, `1e6`: a power of ten as a person writes it.
fn power_of_ten(e: i32) -> String {
    match e {
        -3..=0 => format!("{}", 10f64.powi(e)),
        1..=4 => format!("{}", 10u64.pow(e as u32)),
        _ => format!("1e{e}"),
    }
}

fn nice_step(raw: f64) -> f64 {
    let mag = 10f64.powf(raw.max(1e-12).log10().floor());
    let f = raw / mag;
    mag * if f <= 1.0 {
        1.0
    } else if f <= 2.0 {
        2.0
    } else if f <= 2.5 {
        2.5
    } else if f <= 5.0 {
        5.0
    } else {
        10.0
    }
}

fn nice_ceiling(v: f64) -> f64 {
    let step = nice_step(v / 5.0);
    (v / step).ceil() * step
}

/// Four significant digits, without trailing zeros (`0.003339`, `12.5`, `3000`).
pub fn significant(v: f64) -> String {
    if !v.is_finite() || v == 0.0 {
        return format!("{v}");
    }
    let digits = (3 - v.abs().log10().floor() as i32).clamp(0, 12) as usize;
    let s = format!("{v:.digits$}");
    if s.contains('.') { s.trim_end_matches('0').trim_end_matches('.').to_string() } else { s }
}

/// A tick label: as few digits as show the value.
fn number(v: f64) -> String {
    let s = format!("{v:.4}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" { "0".into() } else { s.into() }
}

/// One axis: its title and scale, and optional categorical labels at given values (rounds).
#[derive(Debug, Clone)]
pub struct Axis {
    pub title: String,
    pub scale: Scale,
    /// Labels at these values instead of the scale's own ticks.
    pub labels: Option<Vec<(f64, String)>>,
}

impl Axis {
    pub fn new(title: impl Into<String>, scale: Scale) -> Axis {
        Axis { title: title.into(), scale, labels: None }
    }

    pub fn labelled(mut self, labels: Vec<(f64, String)>) -> Axis {
        self.labels = Some(labels);
        self
    }
}

/// One point of a series, with an optional interval, the text printed beside it, and a tooltip.
#[derive(Debug, Clone, Default)]
pub struct Point {
    pub x: f64,
    pub y: f64,
    pub interval: Option<(f64, f64)>,
    pub label: Option<String>,
    pub tip: Option<String>,
}

impl Point {
    pub fn at(x: f64, y: f64) -> Point {
        Point { x, y, ..Point::default() }
    }
}

/// How a series is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Style {
    /// Markers (with whiskers where a point has an interval), no line.
    Points,
    /// A line through the points, with markers.
    Line,
    /// A line through the points, without markers (long curves).
    Curve,
    /// A step line without markers: each value holds until the next point.
    Step,
}

#[derive(Debug, Clone)]
pub struct Series {
    pub name: String,
    pub colour: String,
    pub style: Style,
    pub points: Vec<Point>,
}

/// A horizontal reference line (a target, a promotion threshold), named in the legend; `span`
/// limits it to an x range.
#[derive(Debug, Clone)]
pub struct Reference {
    pub name: String,
    pub y: f64,
    pub colour: String,
    pub span: Option<(f64, f64)>,
}

#[derive(Debug, Clone)]
pub struct Chart {
    /// What the chart shows, in words (its accessible name).
    pub title: String,
    pub x: Axis,
    pub y: Axis,
    pub series: Vec<Series>,
    pub references: Vec<Reference>,
}

const WIDTH: f64 = 760.0;
const HEIGHT: f64 = 300.0;
const LEFT: f64 = 66.0;
const RIGHT: f64 = 24.0;
const BOTTOM: f64 = 46.0;
/// Approximate width of one character of 11 px text, for laying out the legend.
const CHAR: f64 = 6.2;

fn esc(s: &str) -> String {
    super::esc(s)
}

impl Chart {
    /// The legend's rows: (label, colour, dashed) laid out left to right, wrapped to the width.
    fn legend(&self) -> Vec<Vec<(String, String, bool, f64)>> {
        let mut rows: Vec<Vec<(String, String, bool, f64)>> = vec![Vec::new()];
        let mut x = LEFT;
        let items = self.series.iter().map(|s| (s.name.clone(), s.colour.clone(), false)).chain(self.references.iter().map(|r| (r.name.clone(), r.colour.clone(), true)));
        // References of the same name (one per round) appear once.
        let mut seen = std::collections::BTreeSet::new();
        for (name, colour, dashed) in items.filter(|(n, _, _)| seen.insert(n.clone())) {
            let w = 26.0 + CHAR * name.chars().count() as f64 + 14.0;
            if x + w > WIDTH - RIGHT && x > LEFT {
                rows.push(Vec::new());
                x = LEFT;
            }
            rows.last_mut().expect("one row").push((name, colour, dashed, x));
            x += w;
        }
        rows
    }

    /// The chart as one `<svg>` element.
    pub fn svg(&self) -> String {
        let legend = self.legend();
        let top = 14.0 + 16.0 * legend.len() as f64;
        let height = HEIGHT + top;
        let (x0, x1, y0, y1) = (LEFT, WIDTH - RIGHT, height - BOTTOM, top);
        let px = |v: f64| x0 + (x1 - x0) * self.x.scale.unit(v);
        let py = |v: f64| y0 - (y0 - y1) * self.y.scale.unit(v);
        let mut s = format!(
            r#"<svg class="chart" viewBox="0 0 {WIDTH} {height}" width="{WIDTH}" height="{height}" role="img" aria-label="{}" font-family="sans-serif" font-size="11"><title>{}</title><rect width="{WIDTH}" height="{height}" fill="white"/>"#,
            esc(&self.title),
            esc(&self.title)
        );
        for (i, row) in legend.iter().enumerate() {
            let y = 14.0 + 16.0 * i as f64;
            for (name, colour, dashed, x) in row {
                let dash = if *dashed { r#" stroke-dasharray="5 3""# } else { "" };
                let _ =
                    write!(s, r#"<line x1="{x:.1}" x2="{:.1}" y1="{y}" y2="{y}" stroke="{colour}" stroke-width="2"{dash}/><text x="{:.1}" y="{}">{}</text>"#, x + 20.0, x + 26.0, y + 4.0, esc(name));
            }
        }
        // Grid and ticks.
        for (v, label) in self.y.scale.ticks() {
            let y = py(v);
            let _ = write!(s, r##"<line x1="{x0}" x2="{x1}" y1="{y:.1}" y2="{y:.1}" stroke="#e6e6e6"/><text x="{}" y="{:.1}" text-anchor="end">{}</text>"##, x0 - 6.0, y + 4.0, esc(&label));
        }
        let x_ticks = self.x.labels.clone().unwrap_or_else(|| self.x.scale.ticks());
        for (v, label) in &x_ticks {
            let x = px(*v);
            let _ = write!(s, r##"<line x1="{x:.1}" x2="{x:.1}" y1="{y0}" y2="{}" stroke="#999"/><text x="{x:.1}" y="{}" text-anchor="middle">{}</text>"##, y0 + 4.0, y0 + 16.0, esc(label));
        }
        let _ = write!(s, r##"<line x1="{x0}" x2="{x1}" y1="{y0}" y2="{y0}" stroke="#999"/><line x1="{x0}" x2="{x0}" y1="{y1}" y2="{y0}" stroke="#999"/>"##);
        let _ = write!(s, r#"<text x="{:.1}" y="{}" text-anchor="middle" font-size="12">{}</text>"#, (x0 + x1) / 2.0, height - 8.0, esc(&self.x.title));
        let _ = write!(s, r#"<text transform="translate(14 {:.1}) rotate(-90)" text-anchor="middle" font-size="12">{}</text>"#, (y0 + y1) / 2.0, esc(&self.y.title));
        for r in &self.references {
            let (a, b) = r.span.map_or((x0, x1), |(a, b)| (px(a), px(b)));
            let y = py(r.y);
            let _ = write!(
                s,
                r#"<line x1="{a:.1}" x2="{b:.1}" y1="{y:.1}" y2="{y:.1}" stroke="{}" stroke-dasharray="5 3"><title>{}</title></line>"#,
                r.colour,
                esc(&format!("{} = {}", r.name, significant(r.y)))
            );
        }
        for series in &self.series {
            let c = &series.colour;
            let pts: Vec<(f64, f64)> = series.points.iter().map(|p| (px(p.x), py(p.y))).collect();
            let path: Vec<String> = match series.style {
                Style::Step => pts
                    .iter()
                    .enumerate()
                    .flat_map(|(i, &(x, y))| if i == 0 { vec![format!("{x:.1},{y:.1}")] } else { vec![format!("{x:.1},{:.1}", pts[i - 1].1), format!("{x:.1},{y:.1}")] })
                    .collect(),
                _ => pts.iter().map(|(x, y)| format!("{x:.1},{y:.1}")).collect(),
            };
            if series.style != Style::Points && pts.len() > 1 {
                let _ = write!(s, r#"<polyline points="{}" fill="none" stroke="{c}" stroke-width="2"/>"#, path.join(" "));
            }
            for (p, &(x, y)) in series.points.iter().zip(&pts) {
                if let Some((lo, hi)) = p.interval {
                    let _ = write!(
                        s,
                        r#"<line x1="{x:.1}" x2="{x:.1}" y1="{:.1}" y2="{:.1}" stroke="{c}"/><line x1="{:.1}" x2="{:.1}" y1="{:.1}" y2="{:.1}" stroke="{c}"/><line x1="{:.1}" x2="{:.1}" y1="{:.1}" y2="{:.1}" stroke="{c}"/>"#,
                        py(lo),
                        py(hi),
                        x - 3.0,
                        x + 3.0,
                        py(lo),
                        py(lo),
                        x - 3.0,
                        x + 3.0,
                        py(hi),
                        py(hi)
                    );
                }
                if matches!(series.style, Style::Points | Style::Line) {
                    let tip = p.tip.as_deref().map(|t| format!("<title>{}</title>", esc(t))).unwrap_or_default();
                    let _ = write!(s, r#"<circle cx="{x:.1}" cy="{y:.1}" r="3.5" fill="{c}">{tip}</circle>"#);
                }
                if let Some(label) = &p.label {
                    // Beside the point, above its interval when it has one.
                    let ly = p.interval.map_or(y, |(_, hi)| py(hi)) - 6.0;
                    let _ = write!(s, r#"<text x="{:.1}" y="{:.1}" text-anchor="middle" fill="{c}">{}</text>"#, x, ly.max(y1 + 8.0), esc(label));
                }
            }
        }
        s.push_str("</svg>");
        s
    }
}

/// A heatmap's row: its name, and per column the successes and trials (none: not read).
pub type HeatRow = (String, Vec<Option<(u64, u64)>>);

/// A table whose cells are coloured by rate (white 0 to green 1) and print their value: rows
/// are named down the left, columns across the top, with a colour key.
pub fn heatmap(corner: &str, columns: &[String], rows: &[HeatRow], key: &str) -> String {
    let mut s = format!(r#"<table class="heat"><tr><th>{}</th>"#, esc(corner));
    for c in columns {
        let _ = write!(s, "<th>{}</th>", esc(c));
    }
    s.push_str("</tr>");
    for (name, cells) in rows {
        let _ = write!(s, "<tr><th>{}</th>", esc(name));
        for cell in cells {
            match cell {
                Some((k, n)) if *n > 0 => {
                    let rate = *k as f64 / *n as f64;
                    let _ = write!(s, r#"<td style="background:{}" title="{k}/{n}">{rate:.2}<small> {k}/{n}</small></td>"#, shade(rate));
                }
                _ => s.push_str("<td>-</td>"),
            }
        }
        s.push_str("</tr>");
    }
    let _ = write!(
        s,
        r#"</table><p class="key">{} <span style="background:{}">0.0</span><span style="background:{}">0.5</span><span style="background:{}">1.0</span></p>"#,
        esc(key),
        shade(0.0),
        shade(0.5),
        shade(1.0)
    );
    s
}

/// White at 0 to a green at 1, light enough that black text reads on every shade.
fn shade(rate: f64) -> String {
    let r = rate.clamp(0.0, 1.0);
    let mix = |white: f64, full: f64| (white + (full - white) * r).round() as u8;
    format!("#{:02x}{:02x}{:02x}", mix(255.0, 120.0), mix(255.0, 200.0), mix(255.0, 130.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_numbers_that_cover_the_range() {
        let t: Vec<String> = Scale::Linear { min: 0.0, max: 1.0 }.ticks().into_iter().map(|t| t.1).collect();
        assert_eq!(t, ["0", "0.2", "0.4", "0.6", "0.8", "1"]);
        let t: Vec<String> = Scale::Log { lo: -2, hi: 2 }.ticks().into_iter().map(|t| t.1).collect();
        assert_eq!(t, ["0.01", "0.1", "1", "10", "100"]);
        assert_eq!(Scale::log_over([0.004, 37.0]), Scale::Log { lo: -3, hi: 2 });
        assert_eq!(Scale::log_over([]), Scale::Log { lo: -1, hi: 1 });
        assert_eq!(Scale::linear_over([3.0, 17.0]), Scale::Linear { min: 0.0, max: 20.0 });
        assert_eq!(number(2.5), "2.5");
        assert_eq!(power_of_ten(6), "1e6");
    }

    #[test]
    fn a_chart_titles_its_axes_names_every_series_and_prints_its_labels() {
        let chart = Chart {
            title: "metric per round".into(),
            x: Axis::new("round", Scale::Linear { min: 0.0, max: 2.0 }).labelled(vec![(0.0, "0".into()), (1.0, "1".into()), (2.0, "2".into())]),
            y: Axis::new("success rate", Scale::Linear { min: 0.0, max: 1.0 }),
            series: vec![Series {
                name: "candidate".into(),
                colour: PALETTE[1].into(),
                style: Style::Points,
                points: vec![Point { label: Some("0.45".into()), interval: Some((0.35, 0.55)), ..Point::at(1.0, 0.45) }],
            }],
            references: vec![Reference { name: "target 0.8".into(), y: 0.8, colour: PALETTE[2].into(), span: None }],
        };
        let svg = chart.svg();
        for text in [">round<", ">success rate<", ">candidate<", ">target 0.8<", ">0.45<", "<title>metric per round</title>"] {
            assert!(svg.contains(text), "{text} missing: {svg}");
        }
        assert_eq!(svg.matches("<circle").count(), 1);
        // A value off the scale is drawn at its edge, never outside the plot.
        assert_eq!(Scale::Log { lo: 0, hi: 2 }.unit(1e9), 1.0);
        assert_eq!(Scale::Linear { min: 0.0, max: 1.0 }.unit(-3.0), 0.0);
    }

    #[test]
    fn a_heatmap_prints_each_rate_with_its_counts() {
        let t = heatmap("task", &["0".into(), "1".into()], &[("reach".into(), vec![Some((4, 20)), None])], "success rate");
        assert!(t.contains("0.20<small> 4/20</small>") && t.contains("<td>-</td>") && t.contains("success rate"), "{t}");
        assert_eq!(shade(0.0), "#ffffff");
        assert_eq!(shade(1.0), "#78c882");
    }
}
