//! SVG plots for `rths history --plot` (plotters, SVG backend); the HTML
//! reports draw theirs in the page (`report.rs`).

use plotters::prelude::*;

/// One curve.
#[derive(Debug, Clone)]
pub struct Series {
    pub label: String,
    pub x: Vec<f64>,
    pub y: Vec<f64>,
}

/// What to draw.
pub struct Plot<'a> {
    pub title: &'a str,
    pub x_label: &'a str,
    pub y_label: &'a str,
    pub series: &'a [Series],
    /// Markers at the points (history).
    pub markers: bool,
    /// Points only, no lines (scatter, loops of many cycles).
    pub scatter: bool,
    /// Logarithmic y axis (PSDs).
    pub log_y: bool,
}

impl<'a> Plot<'a> {
    /// Lines, linear axes, no markers.
    pub fn lines(title: &'a str, x_label: &'a str, y_label: &'a str, series: &'a [Series]) -> Self {
        Self {
            title,
            x_label,
            y_label,
            series,
            markers: false,
            scatter: false,
            log_y: false,
        }
    }
}

const COLORS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(23, 190, 207),
];

/// At most `max` points, evenly strided (a plot of 150 000 samples says no
/// more than one of 4 000).
fn decimate(s: &Series, max: usize) -> Vec<(f64, f64)> {
    let step = s.x.len().div_ceil(max).max(1);
    s.x.iter()
        .zip(&s.y)
        .step_by(step)
        .filter(|(x, y)| x.is_finite() && y.is_finite())
        .map(|(x, y)| (*x, *y))
        .collect()
}

/// A tick label: plain for 0.01 ≤ |v| < 10⁴, else scientific.
fn tick(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 {
        "0".into()
    } else if (1e-2..1e4).contains(&a) {
        let s = format!("{v:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        format!("{v:.2e}")
    }
}

/// Renders the plot as an SVG document.
pub fn render(p: &Plot) -> String {
    let mut out = String::new();
    let data: Vec<Vec<(f64, f64)>> = p.series.iter().map(|s| decimate(s, 4000)).collect();
    let all = data.iter().flatten();
    let (mut x0, mut x1, mut y0, mut y1) = all.fold(
        (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ),
        |(a, b, c, d), (x, y)| {
            let y_ok = !p.log_y || *y > 0.0;
            (
                a.min(*x),
                b.max(*x),
                if y_ok { c.min(*y) } else { c },
                if y_ok { d.max(*y) } else { d },
            )
        },
    );
    if !x0.is_finite() {
        (x0, x1, y0, y1) = (0.0, 1.0, if p.log_y { 1e-6 } else { 0.0 }, 1.0);
    }
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    if y1 <= y0 {
        y1 = y0 + y0.abs().max(1e-12);
    }
    if p.log_y {
        // Nine decades: below that a PSD shows only the filter's floor.
        y0 = y0.max(y1 * 1e-9);
    }
    let pad = if p.log_y { 0.0 } else { 0.05 * (y1 - y0) };
    {
        let root = SVGBackend::with_string(&mut out, (760, 380)).into_drawing_area();
        let _ = root.fill(&WHITE);
        let mut builder = ChartBuilder::on(&root);
        builder
            .caption(p.title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(70);
        macro_rules! draw {
            ($chart:expr) => {{
                let mut chart = $chart;
                let _ = chart
                    .configure_mesh()
                    .x_desc(p.x_label)
                    .y_desc(p.y_label)
                    .y_label_formatter(&|v| tick(*v))
                    .x_label_formatter(&|v| tick(*v))
                    .light_line_style(RGBColor(235, 235, 235))
                    .draw();
                for (i, (s, pts)) in p.series.iter().zip(&data).enumerate() {
                    let color = COLORS[i % COLORS.len()];
                    let pts: Vec<(f64, f64)> = if p.log_y {
                        pts.iter().copied().filter(|(_, y)| *y >= y0).collect()
                    } else {
                        pts.clone()
                    };
                    let drawn = if p.scatter {
                        chart.draw_series(
                            pts.iter()
                                .map(|&(x, y)| Circle::new((x, y), 1, color.filled())),
                        )
                    } else {
                        chart.draw_series(LineSeries::new(pts.clone(), color.stroke_width(1)))
                    };
                    if let Ok(a) = drawn {
                        a.label(s.label.clone()).legend(move |(x, y)| {
                            PathElement::new(vec![(x, y), (x + 16, y)], color.stroke_width(2))
                        });
                    }
                    if p.markers {
                        let _ = chart.draw_series(
                            pts.iter()
                                .map(|&(x, y)| Circle::new((x, y), 4, color.filled())),
                        );
                    }
                }
                let _ = chart
                    .configure_series_labels()
                    .background_style(WHITE.mix(0.85))
                    .border_style(BLACK)
                    .draw();
            }};
        }
        if p.log_y {
            if let Ok(c) = builder.build_cartesian_2d(x0..x1, (y0..y1).log_scale()) {
                draw!(c);
            }
        } else if let Ok(c) = builder.build_cartesian_2d(x0..x1, (y0 - pad)..(y1 + pad)) {
            draw!(c);
        }
        let _ = root.present();
    }
    out
}

/// A line plot with markers (the history view).
pub fn line_plot(
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
    markers: bool,
) -> String {
    render(&Plot {
        markers,
        ..Plot::lines(title, x_label, y_label, series)
    })
}
