//! `--report DIR`: an HTML page with SVG plots of a comparison (compare,
//! diagnose) — overlays per floor, moving RMS error over time, PSDs with the
//! error PSD, error against amplitude and velocity, damper loops, measured
//! against model — the seed's Ch. 5/6 figures for any two records.

use std::path::Path;

use anyhow::Result;
use rths_analysis::{criteria::moving_normalized_rms_error, spectral::welch};
use rths_app::bad_input;

use crate::svg::{Plot, Series, render};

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

/// What a report shows.
pub struct Report<'a> {
    pub title: &'a str,
    pub reference_label: &'a str,
    /// Lines of text (the summary, the explanation).
    pub text: Vec<String>,
    /// A preformatted table (the criteria).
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
}

fn series(label: &str, x: Vec<f64>, y: Vec<f64>) -> Series {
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

/// Writes `index.html` and its SVG plots into `dir`; returns the plot count.
pub fn write(dir: &Path, r: &Report) -> Result<usize> {
    std::fs::create_dir_all(dir)
        .map_err(|e| bad_input(format!("--report {}: cannot create: {e}", dir.display())))?;
    let mut plots: Vec<(String, String)> = Vec::new();
    let mut add = |file: String, caption: String, plot: Plot| -> Result<()> {
        std::fs::write(dir.join(&file), render(&plot))
            .map_err(|e| bad_input(format!("--report {}: {e}", dir.display())))?;
        plots.push((file, caption));
        Ok(())
    };
    let fs = r.fs_hz;
    for c in &r.channels {
        let n = c.reference.len();
        let t: Vec<f64> = (0..n).map(|i| r.t0_s + i as f64 / fs).collect();
        let mut overlay = vec![series(r.reference_label, t.clone(), c.reference.to_vec())];
        overlay.extend(
            c.candidates
                .iter()
                .map(|(l, y)| series(l, t.clone(), y.to_vec())),
        );
        let y_label = format!("{} [{}]", c.name, c.unit);
        add(
            format!("{}-overlay.svg", c.name),
            format!("{}: time histories", c.name),
            Plot::lines(
                &format!("{} over time", c.name),
                "t [s]",
                &y_label,
                &overlay,
            ),
        )?;
        let window = (fs.round() as usize).max(1);
        let moving: Vec<Series> = c
            .candidates
            .iter()
            .map(|(l, y)| {
                let m = moving_normalized_rms_error(y, c.reference, window);
                series(l, t.clone(), m.iter().map(|v| 100.0 * v).collect())
            })
            .collect();
        add(
            format!("{}-moving-rms.svg", c.name),
            format!("{}: moving RMS error over 1 s (J7/J8)", c.name),
            Plot::lines(
                &format!("{}: moving normalized RMS error (1 s)", c.name),
                "t [s]",
                "error [%]",
                &moving,
            ),
        )?;
        let seg = 4096.min(n / 4).max(64);
        let band = |label: &str, x: &[f64]| {
            let p = welch(x, x, fs, seg);
            let keep: Vec<usize> = (0..p.f.len()).filter(|k| p.f[*k] <= r.f_max_hz).collect();
            series(
                label,
                keep.iter().map(|k| p.f[*k]).collect(),
                keep.iter().map(|k| p.pxx[*k]).collect(),
            )
        };
        let mut psd = vec![band(r.reference_label, c.reference)];
        for (l, y) in &c.candidates {
            psd.push(band(l, y));
            psd.push(band(&format!("error ({l})"), &residual(c.reference, y)));
        }
        let psd_label = format!("PSD [{}²/Hz]", c.unit);
        add(
            format!("{}-psd.svg", c.name),
            format!("{}: Welch PSDs with the error PSD", c.name),
            Plot {
                log_y: true,
                ..Plot::lines(
                    &format!("{}: power spectral density", c.name),
                    "f [Hz]",
                    &psd_label,
                    &psd,
                )
            },
        )?;
        let amp: Vec<f64> = c.reference.iter().map(|v| v.abs()).collect();
        let by_amp = error_by(&amp, c);
        let amp_label = format!("|{}| [{}]", c.name, c.unit);
        let err_label = format!("mean |error| [{}]", c.unit);
        add(
            format!("{}-error-vs-amplitude.svg", c.name),
            format!("{}: error against response amplitude", c.name),
            Plot {
                markers: true,
                ..Plot::lines(
                    &format!("{}: error against amplitude", c.name),
                    &amp_label,
                    &err_label,
                    &by_amp,
                )
            },
        )?;
        if let Some(v) = r.velocity {
            let speed: Vec<f64> = v.iter().map(|x| x.abs()).collect();
            let by_v = error_by(&speed, c);
            add(
                format!("{}-error-vs-velocity.svg", c.name),
                format!("{}: error against floor-1 speed", c.name),
                Plot {
                    markers: true,
                    ..Plot::lines(
                        &format!("{}: error against floor-1 speed", c.name),
                        "|v1| [m/s]",
                        &err_label,
                        &by_v,
                    )
                },
            )?;
        }
        let scatter: Vec<Series> = c
            .candidates
            .iter()
            .map(|(l, y)| series(l, c.reference.to_vec(), y.to_vec()))
            .collect();
        let model_label = format!("model {} [{}]", c.name, c.unit);
        let meas_label = format!("{} {} [{}]", r.reference_label, c.name, c.unit);
        add(
            format!("{}-measured-vs-model.svg", c.name),
            format!("{}: model against {}", c.name, r.reference_label),
            Plot {
                scatter: true,
                ..Plot::lines(
                    &format!("{}: model against {}", c.name, r.reference_label),
                    &meas_label,
                    &model_label,
                    &scatter,
                )
            },
        )?;
    }
    if !r.damper.is_empty() {
        let dt = 1.0 / fs;
        let fx: Vec<Series> = r
            .damper
            .iter()
            .map(|(l, x, f)| series(l, x.iter().map(|v| v * 1e3).collect(), f.to_vec()))
            .collect();
        add(
            "damper-force-displacement.svg".into(),
            "damper force against displacement".into(),
            Plot {
                scatter: true,
                ..Plot::lines("damper force–displacement", "xd [mm]", "fd [N]", &fx)
            },
        )?;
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
                series(l, v, f.to_vec())
            })
            .collect();
        add(
            "damper-force-velocity.svg".into(),
            "damper force against velocity".into(),
            Plot {
                scatter: true,
                ..Plot::lines("damper force–velocity", "ẋd [m/s]", "fd [N]", &fv)
            },
        )?;
    }
    page(dir, r.title, &r.text, &r.table, &plots)?;
    Ok(plots.len())
}

/// Writes `index.html` into `dir`: the title, the lines of `text`, the
/// preformatted `table` and the plots (file, caption) already written there.
pub fn page(
    dir: &Path,
    title: &str,
    text: &[String],
    table: &str,
    plots: &[(String, String)],
) -> Result<()> {
    let mut html = format!(
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{t}</title>\n\
         <style>body{{font-family:sans-serif;max-width:1600px;margin:auto}} figure{{display:inline-block;margin:6px}} \
         img{{width:760px;height:380px;border:1px solid #ddd}} pre{{background:#f6f6f6;padding:8px}}</style></head>\n\
         <body><h1>{t}</h1>\n",
        t = escape(title)
    );
    if !text.is_empty() {
        html.push_str("<ul>\n");
        for l in text {
            html.push_str(&format!("<li>{}</li>\n", escape(l)));
        }
        html.push_str("</ul>\n");
    }
    if !table.is_empty() {
        html.push_str(&format!("<pre>{}</pre>\n", escape(table)));
    }
    for (file, caption) in plots {
        html.push_str(&format!(
            "<figure><img class=\"plot\" src=\"{file}\" alt=\"{c}\"><figcaption>{c}</figcaption></figure>\n",
            c = escape(caption)
        ));
    }
    // The page reports whether every plot loaded (the report test reads it).
    html.push_str(
        "<p id=\"status\">loading</p>\n<script>\n\
         function check(){const imgs=[...document.querySelectorAll('img.plot')];\
         if(!imgs.every(i=>i.complete)){setTimeout(check,50);return;}\
         const ok=imgs.filter(i=>i.naturalWidth>0).length;\
         document.getElementById('status').textContent='plots loaded: '+ok+' of '+imgs.length;}\n\
         window.addEventListener('load',check);\n</script>\n</body></html>\n",
    );
    std::fs::write(dir.join("index.html"), html)
        .map_err(|e| bad_input(format!("--report {}: {e}", dir.display())))?;
    Ok(())
}
