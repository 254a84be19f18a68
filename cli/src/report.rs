//! `--report DIR`: one self-contained HTML page of a comparison (compare,
//! diagnose, launch), the seed's Ch. 5/6 figures for any two records. A
//! summary card first (what was compared, each criterion against its
//! bound, the verdict and the next step), then a grid of interactive plots
//! (zoom, pan, each plot's data as CSV; `report.js`, in the page) with units
//! that fit: overlays per floor, moving RMS error, PSDs with the error PSD
//! at ≤ 0.1 Hz where the record is long enough, error against amplitude and
//! velocity, measured against model, the damper's loops and the tracking
//! with its synchronization subspace plot. The page fetches nothing.

use std::path::Path;

use anyhow::Result;
use rths_analysis::{criteria::moving_normalized_rms_error, spectral::welch};
use rths_app::bad_input;

use crate::svg::Series;

/// Whether `name` is a floor channel (`x1`, `a2`, …).
pub fn is_floor_channel(name: &str) -> bool {
    name.split_at_checked(1)
        .is_some_and(|(q, i)| (q == "x" || q == "a") && i.parse::<usize>().is_ok_and(|i| i >= 1))
}

pub use rths_models::sample::unit;

/// One channel: the reference (measured) and one or more candidates.
pub struct Channel<'a> {
    pub name: &'a str,
    pub unit: &'a str,
    pub reference: &'a [f64],
    pub candidates: Vec<(&'a str, &'a [f64])>,
}

/// One row of the summary card: a criterion's value per column (floor) and
/// its bound; it passes where the value is within the bound.
pub struct Criterion {
    pub name: String,
    /// Per column; NaN where the column lacks it.
    pub values: Vec<f64>,
    pub bound: Option<f64>,
}

/// The summary card at the top of a report.
#[derive(Default)]
pub struct Card {
    /// What was compared: (role, what), e.g. ("measured", "run.csv").
    pub compared: Vec<(String, String)>,
    /// The criteria's columns ("floor 1", …) and the unit of their values.
    pub columns: Vec<String>,
    pub unit: String,
    /// Where the bounds come from.
    pub bounds_from: String,
    pub criteria: Vec<Criterion>,
    /// A diagnosis: the verdict and the next step.
    pub verdict: Option<(String, String)>,
}

/// The bound of a diagnosis's error on its card.
pub const NOISE_FLOOR_BOUND: &str =
    "1.5 × the data's own scatter (its noise floor), the error a right model leaves";

/// The next step after a diagnosis's `verdict`: add the effect and diagnose
/// again, or (`none`) why nothing is to be added.
pub fn next_step(verdict: &str, none: String) -> String {
    if verdict == "none" {
        none
    } else {
        format!(
            "add {verdict}: rerun with --apply NEW.toml to write the model with it, then diagnose again on NEW.toml until the verdict is none"
        )
    }
}

/// What a report shows.
pub struct Report<'a> {
    pub title: &'a str,
    pub reference_label: &'a str,
    pub card: Card,
    /// Lines of text (the explanation).
    pub text: Vec<String>,
    /// A preformatted table (the full criteria, as the command printed them).
    pub table: String,
    pub fs_hz: f64,
    /// Highest frequency the PSDs show [Hz] (the low-pass cutoff).
    pub f_max_hz: f64,
    pub t0_s: f64,
    pub channels: Vec<Channel<'a>>,
    /// Damper channels (xd, fd) of reference and candidates when present:
    /// (label, xd, fd).
    pub damper: Vec<(&'a str, &'a [f64], &'a [f64])>,
    /// Velocity for the error-against-velocity plot (floor 1), if known.
    pub velocity: Option<&'a [f64]>,
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

pub fn series(label: &str, x: Vec<f64>, y: Vec<f64>) -> Series {
    Series {
        label: label.to_string(),
        x,
        y,
    }
}

/// Mean |error| per bin of `key` (10 bins between its min and max): (centre, mean).
fn binned(key: &[f64], err: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let (lo, hi) = key
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(*v), b.max(*v))
        });
    if hi.partial_cmp(&lo) != Some(std::cmp::Ordering::Greater) {
        return (Vec::new(), Vec::new());
    }
    let bins = 10;
    let mut sum = vec![0.0; bins];
    let mut n = vec![0usize; bins];
    for (k, e) in key.iter().zip(err) {
        let b = (((k - lo) / (hi - lo)) * bins as f64)
            .floor()
            .min(bins as f64 - 1.0) as usize;
        sum[b] += e.abs();
        n[b] += 1;
    }
    (0..bins)
        .filter(|b| n[*b] > 0)
        .map(|b| {
            (
                lo + (b as f64 + 0.5) * (hi - lo) / bins as f64,
                sum[b] / n[b] as f64,
            )
        })
        .unzip()
}

fn residual(reference: &[f64], y: &[f64]) -> Vec<f64> {
    reference.iter().zip(y).map(|(a, b)| a - b).collect()
}

/// Mean |error| of each candidate in bins of `key`.
fn error_by(key: &[f64], c: &Channel) -> Vec<Series> {
    c.candidates
        .iter()
        .map(|(l, y)| {
            let (x, m) = binned(key, &residual(c.reference, y));
            series(l, x, m)
        })
        .collect()
}

/// A unit that fits values of magnitude up to `peak` in `unit`: the unit
/// and the factor to it (a 6 mm drift reads 6 mm, not 6.00e-3 m).
pub fn fit(unit: &str, peak: f64) -> (String, f64) {
    match unit {
        "m" if peak < 0.5 => ("mm".into(), 1e3),
        "m/s" if peak < 0.5 => ("mm/s".into(), 1e3),
        "N" if peak >= 5e3 => ("kN".into(), 1e-3),
        u => (u.into(), 1.0),
    }
}

/// Largest |value| (what a unit must fit, [`fit`]).
pub fn peak_of(x: &[f64]) -> f64 {
    x.iter().fold(0.0f64, |m, v| m.max(v.abs()))
}

/// Five significant digits: the page's numbers are for the eye.
fn sig(v: f64) -> f64 {
    if v == 0.0 || !v.is_finite() {
        return v;
    }
    let e = 10f64.powi(4 - v.abs().log10().floor() as i32);
    (v * e).round() / e
}

/// At most about `max` points of a line whose x increases: the min and the
/// max of each bucket, in order, so a peak survives the decimation.
fn envelope(x: &[f64], y: &[f64], max: usize) -> (Vec<f64>, Vec<f64>) {
    let n = x.len().min(y.len());
    if n <= max {
        return (x[..n].to_vec(), y[..n].to_vec());
    }
    let bucket = n.div_ceil(max / 2).max(1);
    let (mut xs, mut ys) = (Vec::with_capacity(max + 2), Vec::with_capacity(max + 2));
    for start in (0..n).step_by(bucket) {
        let end = (start + bucket).min(n);
        let (mut lo, mut hi) = (start, start);
        for i in start..end {
            if y[i] < y[lo] {
                lo = i;
            }
            if y[i] > y[hi] {
                hi = i;
            }
        }
        for i in if lo <= hi { [lo, hi] } else { [hi, lo] } {
            xs.push(x[i]);
            ys.push(y[i]);
        }
    }
    (xs, ys)
}

/// Every `n.div_ceil(max)`th point (a scatter of many cycles).
fn strided(x: &[f64], y: &[f64], max: usize) -> (Vec<f64>, Vec<f64>) {
    let step = x.len().div_ceil(max).max(1);
    x.iter().zip(y).step_by(step).map(|(a, b)| (*a, *b)).unzip()
}

/// One interactive plot: its data in display units.
pub struct Figure {
    id: String,
    caption: String,
    x_label: String,
    y_label: String,
    series: Vec<Series>,
    scatter: bool,
    log_y: bool,
}

impl Figure {
    /// The same on a logarithmic y axis (magnitudes, PSDs).
    pub fn log_y(self) -> Self {
        Self {
            log_y: true,
            ..self
        }
    }

    /// Lines (or points, with `scatter`) of `series` on linear axes; the
    /// labels carry their units (`t [s]`).
    pub fn new(
        id: &str,
        caption: &str,
        x_label: &str,
        y_label: &str,
        series: Vec<Series>,
        scatter: bool,
    ) -> Self {
        Self {
            id: id.into(),
            caption: caption.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            series,
            scatter,
            log_y: false,
        }
    }

    fn json(&self) -> serde_json::Value {
        let series: Vec<serde_json::Value> = self
            .series
            .iter()
            .map(|s| {
                let (x, y) = if self.scatter {
                    strided(&s.x, &s.y, 3000)
                } else {
                    envelope(&s.x, &s.y, 3000)
                };
                serde_json::json!({
                    "label": s.label,
                    "x": x.into_iter().map(sig).collect::<Vec<_>>(),
                    "y": y.into_iter().map(sig).collect::<Vec<_>>(),
                })
            })
            .collect();
        serde_json::json!({
            "id": self.id, "x_label": self.x_label, "y_label": self.y_label,
            "scatter": self.scatter, "log_y": self.log_y, "series": series,
        })
    }
}

/// Frequency resolution of the report's PSDs where the record allows it
/// [Hz]: finer than the modes' half-power bandwidths.
const PSD_RESOLUTION_HZ: f64 = 0.1;

/// The report's figures, in the order of the page.
fn figures(r: &Report) -> Vec<Figure> {
    let fs = r.fs_hz;
    let mut out = Vec::new();
    for c in &r.channels {
        let n = c.reference.len();
        let t: Vec<f64> = (0..n).map(|i| r.t0_s + i as f64 / fs).collect();
        let (u, k) = fit(c.unit, peak_of(c.reference));
        let scaled = |y: &[f64]| -> Vec<f64> { y.iter().map(|v| v * k).collect() };
        let mut overlay = vec![series(r.reference_label, t.clone(), scaled(c.reference))];
        overlay.extend(
            c.candidates
                .iter()
                .map(|(l, y)| series(l, t.clone(), scaled(y))),
        );
        let y_label = format!("{} [{u}]", c.name);
        out.push(Figure::new(
            &format!("{}-overlay", c.name),
            &format!("{}: time histories", c.name),
            "t [s]",
            &y_label,
            overlay,
            false,
        ));
        let window = (fs.round() as usize).max(1);
        let moving: Vec<Series> = c
            .candidates
            .iter()
            .map(|(l, y)| {
                let m = moving_normalized_rms_error(y, c.reference, window);
                series(l, t.clone(), m.iter().map(|v| 100.0 * v).collect())
            })
            .collect();
        out.push(Figure::new(
            &format!("{}-moving-rms", c.name),
            &format!("{}: moving normalized RMS error over 1 s (J7/J8)", c.name),
            "t [s]",
            "error [%]",
            moving,
            false,
        ));
        // Segments long enough for PSD_RESOLUTION_HZ (welch rounds down to
        // a power of two and to the record).
        let seg = ((fs / PSD_RESOLUTION_HZ).ceil() as usize).next_power_of_two();
        let mut df = fs;
        let mut band = |label: &str, x: &[f64]| {
            let p = welch(x, x, fs, seg);
            if p.f.len() > 1 {
                df = p.f[1] - p.f[0];
            }
            let keep: Vec<usize> = (1..p.f.len()).filter(|i| p.f[*i] <= r.f_max_hz).collect();
            series(
                label,
                keep.iter().map(|i| p.f[*i]).collect(),
                keep.iter().map(|i| p.pxx[*i] * k * k).collect(),
            )
        };
        let mut psd = vec![band(r.reference_label, c.reference)];
        for (l, y) in &c.candidates {
            psd.push(band(l, y));
            psd.push(band(&format!("error ({l})"), &residual(c.reference, y)));
        }
        out.push(
            Figure::new(
                &format!("{}-psd", c.name),
                &format!(
                    "{}: Welch PSDs with the error PSD (Δf = {df:.3} Hz)",
                    c.name
                ),
                "f [Hz]",
                &format!("PSD [{u}²/Hz]"),
                psd,
                false,
            )
            .log_y(),
        );
        let amp: Vec<f64> = c.reference.iter().map(|v| v.abs() * k).collect();
        let err_label = format!("mean |error| [{u}]");
        let by = |key: &[f64]| -> Vec<Series> {
            error_by(key, c)
                .into_iter()
                .map(|s| Series {
                    y: s.y.iter().map(|v| v * k).collect(),
                    ..s
                })
                .collect()
        };
        out.push(Figure::new(
            &format!("{}-error-vs-amplitude", c.name),
            &format!("{}: error against response amplitude", c.name),
            &format!("|{}| [{u}]", c.name),
            &err_label,
            by(&amp),
            true,
        ));
        if let Some(v) = r.velocity {
            let speed: Vec<f64> = v.iter().map(|x| x.abs()).collect();
            out.push(Figure::new(
                &format!("{}-error-vs-velocity", c.name),
                &format!("{}: error against floor-1 speed", c.name),
                "|v1| [m/s]",
                &err_label,
                by(&speed),
                true,
            ));
        }
        let scatter: Vec<Series> = c
            .candidates
            .iter()
            .map(|(l, y)| series(l, scaled(c.reference), scaled(y)))
            .collect();
        out.push(Figure::new(
            &format!("{}-measured-vs-model", c.name),
            &format!("{}: model against {}", c.name, r.reference_label),
            &format!("{} {} [{u}]", r.reference_label, c.name),
            &format!("model {} [{u}]", c.name),
            scatter,
            true,
        ));
    }
    if !r.damper.is_empty() {
        let dt = 1.0 / fs;
        let fpeak = r
            .damper
            .iter()
            .map(|(_, _, f)| peak_of(f))
            .fold(0.0, f64::max);
        let xpeak = r
            .damper
            .iter()
            .map(|(_, x, _)| peak_of(x))
            .fold(0.0, f64::max);
        let (fu, fk) = fit("N", fpeak);
        let (xu, xk) = fit("m", xpeak);
        let fx: Vec<Series> = r
            .damper
            .iter()
            .map(|(l, x, f)| {
                series(
                    l,
                    x.iter().map(|v| v * xk).collect(),
                    f.iter().map(|v| v * fk).collect(),
                )
            })
            .collect();
        out.push(Figure::new(
            "damper-force-displacement",
            "damper force against displacement (hysteresis)",
            &format!("xd [{xu}]"),
            &format!("fd [{fu}]"),
            fx,
            true,
        ));
        let fv: Vec<Series> = r
            .damper
            .iter()
            .map(|(l, x, f)| {
                let n = x.len();
                let v: Vec<f64> = (0..n)
                    .map(|i| {
                        let (a, b) = (i.saturating_sub(1), (i + 1).min(n - 1));
                        (x[b] - x[a]) / ((b - a).max(1) as f64 * dt)
                    })
                    .collect();
                series(l, v, f.iter().map(|v| v * fk).collect())
            })
            .collect();
        out.push(Figure::new(
            "damper-force-velocity",
            "damper force against velocity",
            "ẋd [m/s]",
            &format!("fd [{fu}]"),
            fv,
            true,
        ));
        // The tracking: the story drift the numerical part asks for (x1,
        // the damper's story) against the damper displacement measured.
        if let Some(x1) = r.channels.iter().find(|c| c.name == "x1") {
            let (l, xd, _) = r.damper[0];
            let n = xd.len().min(x1.reference.len());
            let t: Vec<f64> = (0..n).map(|i| r.t0_s + i as f64 / fs).collect();
            let s = |y: &[f64]| -> Vec<f64> { y[..n].iter().map(|v| v * xk).collect() };
            out.push(Figure::new(
                "tracking",
                &format!("tracking ({l}): desired x1 and measured xd"),
                "t [s]",
                &format!("displacement [{xu}]"),
                vec![
                    series("desired (x1)", t.clone(), s(x1.reference)),
                    series("measured (xd)", t, s(xd)),
                ],
                false,
            ));
            let mut sync = vec![series(l, s(x1.reference), s(xd))];
            for ((cl, cxd, _), (_, cx1)) in r.damper[1..].iter().zip(&x1.candidates) {
                let m = cxd.len().min(cx1.len());
                sync.push(series(
                    cl,
                    cx1[..m].iter().map(|v| v * xk).collect(),
                    cxd[..m].iter().map(|v| v * xk).collect(),
                ));
            }
            out.push(Figure::new("synchronization", "synchronization subspace: measured against desired (a 45° line is perfect tracking; an ellipse, a delay)", &format!("desired x1 [{xu}]"), &format!("measured xd [{xu}]"), sync, true));
        }
    }
    out
}

/// Writes `index.html` into `dir`; returns the plot count.
pub fn write(dir: &Path, r: &Report) -> Result<usize> {
    write_page(dir, r.title, &r.card, &r.text, &r.table, &figures(r))
}

/// Writes `index.html` into `dir`: the title, the card, the text, the
/// table and the interactive `figs`; returns the plot count.
pub fn write_page(
    dir: &Path,
    title: &str,
    card: &Card,
    text: &[String],
    table: &str,
    figs: &[Figure],
) -> Result<usize> {
    let data = serde_json::Value::Array(figs.iter().map(Figure::json).collect()).to_string();
    let mut body = String::new();
    for f in figs {
        body.push_str(&format!(
            "<figure class=\"fig\" id=\"{id}\"><figcaption>{c}</figcaption><canvas width=\"660\" height=\"330\"></canvas>\
             <div class=\"axes\">x: <span class=\"unit\">{x}</span> · y: <span class=\"unit\">{y}</span> \
             <button class=\"csv\" type=\"button\">CSV</button></div></figure>\n",
            id = escape(&f.id),
            c = escape(&f.caption),
            x = escape(&f.x_label),
            y = escape(&f.y_label),
        ));
    }
    // `</` cannot end the data's script element early: JSON has no need of it.
    let data = data.replace("</", "<\\/");
    body.push_str(&format!(
        "<script type=\"application/json\" id=\"figures\">{data}</script>\n<script>{}</script>\n",
        include_str!("report.js")
    ));
    html(dir, title, card, text, table, &body)?;
    Ok(figs.len())
}

fn card_html(card: &Card) -> String {
    let mut h = String::from("<section id=\"card\" class=\"card\"><h2>Summary</h2>\n");
    if !card.compared.is_empty() {
        h.push_str("<dl>");
        for (role, what) in &card.compared {
            h.push_str(&format!(
                "<dt>{}</dt><dd>{}</dd>",
                escape(role),
                escape(what)
            ));
        }
        h.push_str("</dl>\n");
    }
    if !card.criteria.is_empty() {
        h.push_str("<table class=\"criteria\"><tr><th>criterion</th>");
        for c in &card.columns {
            h.push_str(&format!("<th>{}</th>", escape(c)));
        }
        h.push_str(&format!(
            "<th>bound [{}]</th><th>result</th></tr>\n",
            escape(&card.unit)
        ));
        for c in &card.criteria {
            let ok = |v: f64| c.bound.is_none_or(|b| !v.is_finite() || v <= b);
            h.push_str(&format!("<tr><td>{}</td>", escape(&c.name)));
            for v in &c.values {
                let class = match c.bound {
                    None => "",
                    Some(_) if !v.is_finite() => "",
                    Some(_) if ok(*v) => " class=\"pass\"",
                    Some(_) => " class=\"fail\"",
                };
                let text = if v.is_finite() {
                    format!("{v:.2}")
                } else {
                    "–".into()
                };
                h.push_str(&format!("<td{class}>{text}</td>"));
            }
            let (bound, result) = match c.bound {
                None => ("–".to_string(), "<td>–</td>".to_string()),
                Some(b) if c.values.iter().all(|v| ok(*v)) => {
                    (format!("≤ {b:.2}"), "<td class=\"pass\">pass</td>".into())
                }
                Some(b) => (format!("≤ {b:.2}"), "<td class=\"fail\">fail</td>".into()),
            };
            h.push_str(&format!("<td>{bound}</td>{result}</tr>\n"));
        }
        h.push_str("</table>\n");
        if !card.bounds_from.is_empty() {
            h.push_str(&format!(
                "<p class=\"note\">Bounds: {}</p>\n",
                escape(&card.bounds_from)
            ));
        }
    }
    if let Some((verdict, next)) = &card.verdict {
        h.push_str(&format!(
            "<p class=\"verdict\">Verdict: <b>{}</b></p><p class=\"next\">Next step: {}</p>\n",
            escape(verdict),
            escape(next)
        ));
    }
    h.push_str("</section>\n");
    h
}

const STYLE: &str = "body{font-family:sans-serif;max-width:1400px;margin:auto;padding:0 12px;color:#222}\
h1{font-size:22px}.card{border:1px solid #ccc;border-radius:6px;padding:8px 16px;margin:12px 0;background:#fafafa}\
.card h2{font-size:17px;margin:6px 0}dl{display:grid;grid-template-columns:max-content 1fr;gap:2px 12px}dt{font-weight:bold}dd{margin:0}\
table.criteria{border-collapse:collapse;margin:8px 0}table.criteria td,table.criteria th{border:1px solid #ccc;padding:3px 8px;text-align:right}\
table.criteria td:first-child{text-align:left}.pass{background:#dff2df}.fail{background:#f8d7d7}.note{font-size:12px;color:#555}\
.grid{display:grid;grid-template-columns:repeat(auto-fill,minmax(660px,1fr));gap:10px}\
figure.fig,figure.img{margin:0;border:1px solid #ddd;padding:4px}figure canvas{width:100%;height:auto;cursor:crosshair}\
figure img{width:100%;height:auto}.axes{font-size:12px;color:#555}button.csv{float:right;font-size:11px}\
details pre{background:#f6f6f6;padding:8px;overflow:auto}";

/// Writes `index.html` into `dir`: the title, the card, the text, the
/// full table (folded) and `body` (the figures).
fn html(
    dir: &Path,
    title: &str,
    card: &Card,
    text: &[String],
    table: &str,
    body: &str,
) -> Result<()> {
    std::fs::create_dir_all(dir)
        .map_err(|e| bad_input(format!("--report {}: cannot create: {e}", dir.display())))?;
    let mut h = format!(
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{t}</title>\n\
         <style>{STYLE}</style></head>\n<body><h1>{t}</h1>\n",
        t = escape(title)
    );
    h.push_str(&card_html(card));
    if !text.is_empty() {
        h.push_str("<ul>\n");
        for l in text {
            h.push_str(&format!("<li>{}</li>\n", escape(l)));
        }
        h.push_str("</ul>\n");
    }
    if !table.is_empty() {
        h.push_str(&format!(
            "<details><summary>All numbers</summary><pre>{}</pre></details>\n",
            escape(table)
        ));
    }
    h.push_str("<p class=\"note\">Plots: drag to zoom, shift-drag to pan, wheel to zoom in time, double-click to reset; CSV downloads a plot's data.</p>\n");
    h.push_str("<p id=\"status\">loading</p>\n<div class=\"grid\">\n");
    h.push_str(body);
    h.push_str("</div>\n</body></html>\n");
    std::fs::write(dir.join("index.html"), h)
        .map_err(|e| bad_input(format!("--report {}: {e}", dir.display())))?;
    Ok(())
}
