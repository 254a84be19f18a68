//! Ground-motion records (Sec. 2.3.3): parsing (PEER AT2, two-column text),
//! units, scaling, resampling to the run rate and double integration to the
//! table displacement with baseline correction.
//!
//! Parsers take the text and a `source` name for messages; reading files is
//! the caller's business, so this module stays pure.

use rths_analysis::sampling::TimeBase;

use crate::{Error, Result};

/// Standard gravity [m/s²], the g of PEER and USGS records.
pub const G: f64 = 9.80665;

/// The bundled El Centro 1940 NS record (Chopra's digitization, 0.02 s, g).
pub const ELCENTRO_CSV: &str = include_str!("../../configs/records/elcentro-1940-ns-chopra.csv");

/// A uniformly sampled ground acceleration.
#[derive(Debug, Clone, PartialEq)]
pub struct Record {
    /// Where it came from (file name or bundled name), for messages.
    pub name: String,
    /// Sample period [s].
    pub dt: f64,
    /// Ground acceleration [m/s²], sample i at t = i·dt.
    pub accel: Vec<f64>,
}

/// Acceleration units a record file may be in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AccelUnit {
    G,
    MetersPerSecond2,
    CentimetersPerSecond2,
}

impl AccelUnit {
    /// Accepts `g`, `m/s^2` (`m/s2`, `m/s²`), `cm/s^2` (`cm/s2`, `gal`).
    pub fn parse(s: &str, field: &str) -> Result<Self> {
        match s.trim() {
            "g" => Ok(Self::G),
            "m/s^2" | "m/s2" | "m/s²" => Ok(Self::MetersPerSecond2),
            "cm/s^2" | "cm/s2" | "cm/s²" | "gal" => Ok(Self::CentimetersPerSecond2),
            other => Err(Error::invalid(
                field,
                format!(
                    "unknown acceleration unit {other:?}; expected \"g\", \"m/s^2\" or \"cm/s^2\""
                ),
            )),
        }
    }
    /// Factor to m/s².
    pub fn to_si(self) -> f64 {
        match self {
            Self::G => G,
            Self::MetersPerSecond2 => 1.0,
            Self::CentimetersPerSecond2 => 0.01,
        }
    }
}

/// A record the seed uses, by the name a user types.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KnownRecord {
    pub name: &'static str,
    pub description: &'static str,
    /// The seed's scale factor (Sec. 2.3.3).
    pub seed_scale: f64,
    /// `None` when bundled; otherwise what to download.
    pub download: Option<&'static str>,
}

/// El Centro is bundled; Kobe and Morgan Hill are PEER NGA-West2 records a
/// user downloads (their licence does not allow redistribution here).
pub const KNOWN_RECORDS: [KnownRecord; 3] = [
    KnownRecord {
        name: "elcentro",
        description: "Imperial Valley 1940, El Centro NS (bundled, 0.02 s)",
        seed_scale: 0.5,
        download: None,
    },
    KnownRecord {
        name: "kobe",
        description: "Kobe 1995, Takarazuka",
        seed_scale: 0.35,
        download: Some(
            "PEER NGA-West2 RSN 1119 \"Kobe, Japan\" 1995, station Takarazuka (TAZ000 component AT2 file)",
        ),
    },
    KnownRecord {
        name: "morgan-hill",
        description: "Morgan Hill 1984, Gilroy Array #6",
        seed_scale: 1.0,
        download: Some(
            "PEER NGA-West2 RSN 459 \"Morgan Hill\" 1984, station Gilroy Array #6 (G06000 component AT2 file)",
        ),
    },
];

/// Looks a record name up (`elcentro`, `kobe`, `morgan-hill`).
pub fn known(name: &str) -> Option<&'static KnownRecord> {
    KNOWN_RECORDS.iter().find(|r| r.name == name)
}

fn parse_err(source: &str, line: usize, message: impl std::fmt::Display) -> Error {
    Error::Parse {
        source_name: format!("{source}:{line}"),
        message: message.to_string(),
    }
}

fn finite(v: f64, source: &str, line: usize) -> Result<f64> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(parse_err(
            source,
            line,
            format!("non-finite acceleration value {v}"),
        ))
    }
}

/// Parses a PEER NGA AT2 file: 3 text lines, a line with `NPTS=` and `DT=`,
/// then values in g, several per line.
pub fn parse_at2(text: &str, source: &str) -> Result<Record> {
    let lines: Vec<&str> = text.lines().collect();
    let header = lines
        .iter()
        .position(|l| l.to_ascii_uppercase().contains("NPTS"))
        .ok_or_else(|| {
            parse_err(
                source,
                4,
                "no NPTS=…, DT=… header line (is this a PEER AT2 file?)",
            )
        })?;
    let upper = lines[header].to_ascii_uppercase();
    let field = |key: &str| -> Result<f64> {
        let start = upper
            .find(key)
            .ok_or_else(|| parse_err(source, header + 1, format!("missing {key} in the header")))?
            + key.len();
        let rest = upper[start..].trim_start_matches(['=', ' ']);
        let end = rest.find([',', ' ', '\t']).unwrap_or(rest.len());
        rest[..end].parse::<f64>().map_err(|_| {
            parse_err(
                source,
                header + 1,
                format!("{key} is not a number: {:?}", &rest[..end]),
            )
        })
    };
    let npts = field("NPTS")?;
    let dt = field("DT")?;
    if !(dt > 0.0 && dt.is_finite()) {
        return Err(parse_err(
            source,
            header + 1,
            format!("DT must be positive, got {dt}"),
        ));
    }
    let mut accel = Vec::with_capacity(npts.max(0.0) as usize);
    for (i, line) in lines.iter().enumerate().skip(header + 1) {
        for tok in line.split_whitespace() {
            let v: f64 = tok
                .parse()
                .map_err(|_| parse_err(source, i + 1, format!("not a number: {tok:?}")))?;
            accel.push(finite(v, source, i + 1)? * G);
        }
    }
    if accel.len() != npts as usize {
        return Err(parse_err(
            source,
            header + 1,
            format!(
                "header says NPTS={npts} but the file has {} values (truncated?)",
                accel.len()
            ),
        ));
    }
    if accel.is_empty() {
        return Err(parse_err(source, header + 1, "the record has no samples"));
    }
    Ok(Record {
        name: source.to_string(),
        dt,
        accel,
    })
}

/// Parses a two-column `t, a` text file (comma, semicolon or white space
/// separated; an optional header line; `#` comments). Time must start at 0 or
/// later and be uniform (a column rounded to a few decimals is read at its
/// fitted rate, see `rths_analysis::sampling`); `unit` is the acceleration unit.
pub fn parse_two_column(text: &str, source: &str, unit: AccelUnit) -> Result<Record> {
    let mut t = Vec::new();
    let mut a = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = raw.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let cols: Vec<&str> = line
            .split([',', ';', ' ', '\t'])
            .filter(|s| !s.is_empty())
            .collect();
        let nums: Option<Vec<f64>> = cols.iter().map(|c| c.parse::<f64>().ok()).collect();
        match nums {
            None if t.is_empty() && a.is_empty() => continue, // header line
            None => {
                return Err(parse_err(
                    source,
                    i + 1,
                    format!("not two numbers: {line:?}"),
                ));
            }
            Some(v) if v.len() != 2 => {
                return Err(parse_err(
                    source,
                    i + 1,
                    format!("expected 2 columns (t, a), found {}", v.len()),
                ));
            }
            Some(v) => {
                if !v[0].is_finite() {
                    return Err(parse_err(
                        source,
                        i + 1,
                        format!("non-finite time {}", v[0]),
                    ));
                }
                t.push((v[0], i + 1));
                a.push(finite(v[1], source, i + 1)? * unit.to_si());
            }
        }
    }
    if t.len() < 2 {
        return Err(parse_err(source, 1, "a record needs at least two samples"));
    }
    let times: Vec<f64> = t.iter().map(|x| x.0).collect();
    let dt = TimeBase::fit(&times)
        .map_err(|e| parse_err(source, t[e.row()].1, e.to_string()))?
        .dt_s;
    // A record that starts late is padded with zeros from t = 0.
    let lead = (t[0].0 / dt).round() as usize;
    let mut accel = vec![0.0; lead];
    accel.extend(a);
    Ok(Record {
        name: source.to_string(),
        dt,
        accel,
    })
}

/// The bundled El Centro record in m/s².
pub fn elcentro() -> Record {
    // The bundled file is part of the build; a parse failure is a build defect
    // caught by the tests, not a user error.
    match parse_two_column(ELCENTRO_CSV, "elcentro", AccelUnit::G) {
        Ok(r) => r,
        Err(e) => panic!("bundled El Centro record is corrupt: {e}"),
    }
}

impl Record {
    pub fn duration(&self) -> f64 {
        self.dt * (self.accel.len().saturating_sub(1)) as f64
    }

    /// Peak ground acceleration |a|max [m/s²].
    pub fn pga(&self) -> f64 {
        self.accel.iter().fold(0.0, |m, a| m.max(a.abs()))
    }

    /// Multiplies by `factor` (the seed scales El Centro to 50 %).
    pub fn scaled(mut self, factor: f64) -> Result<Self> {
        if !factor.is_finite() {
            return Err(Error::invalid("ground_motion.scale", "must be finite"));
        }
        self.accel.iter_mut().for_each(|a| *a *= factor);
        Ok(self)
    }

    /// Scales so that the PGA becomes `target` [m/s²].
    pub fn scaled_to_pga(self, target: f64) -> Result<Self> {
        let pga = self.pga();
        if pga == 0.0 || !(target.is_finite() && target >= 0.0) {
            return Err(Error::invalid(
                "ground_motion.target_pga",
                format!("cannot scale a record with PGA {pga} to {target}"),
            ));
        }
        self.scaled(target / pga)
    }

    /// Linear interpolation onto t = k/rate, k = 0..=duration·rate. Upsampling
    /// a record by linear interpolation adds no content above its Nyquist
    /// frequency beyond the interpolation's own (small) images.
    pub fn resampled(&self, rate_hz: f64) -> Result<Self> {
        if !(rate_hz > 0.0 && rate_hz.is_finite()) {
            return Err(Error::invalid(
                "run.rate_hz",
                format!("must be positive, got {rate_hz}"),
            ));
        }
        let dt = 1.0 / rate_hz;
        let steps = (self.duration() * rate_hz + 1e-9).floor() as usize + 1;
        let last = self.accel.len() - 1;
        let accel = (0..steps)
            .map(|k| {
                let pos = k as f64 * dt / self.dt;
                let i = (pos.floor() as usize).min(last);
                if i >= last {
                    return self.accel[last];
                }
                let frac = pos - i as f64;
                self.accel[i] + frac * (self.accel[i + 1] - self.accel[i])
            })
            .collect();
        Ok(Record {
            name: self.name.clone(),
            dt,
            accel,
        })
    }

    /// Velocity and displacement by trapezoidal integration.
    pub fn integrate(&self) -> (Vec<f64>, Vec<f64>) {
        integrate(&self.accel, self.dt)
    }

    /// Baseline correction: fits d(t) ≈ c₂t² + c₃t³ to the doubly integrated
    /// displacement by least squares and removes its second derivative from the
    /// acceleration, which takes out the parabolic drift an acceleration offset
    /// causes while keeping zero initial displacement and velocity.
    pub fn baseline_corrected(&self) -> Self {
        let (_, d) = self.integrate();
        let t: Vec<f64> = (0..d.len()).map(|k| k as f64 * self.dt).collect();
        // Normal equations for the basis (t², t³).
        let (mut s44, mut s45, mut s55, mut r4, mut r5) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for (&tk, &dk) in t.iter().zip(&d) {
            let (p2, p3) = (tk * tk, tk * tk * tk);
            s44 += p2 * p2;
            s45 += p2 * p3;
            s55 += p3 * p3;
            r4 += p2 * dk;
            r5 += p3 * dk;
        }
        let det = s44 * s55 - s45 * s45;
        if det.abs() < f64::MIN_POSITIVE {
            return self.clone();
        }
        let c2 = (r4 * s55 - r5 * s45) / det;
        let c3 = (s44 * r5 - s45 * r4) / det;
        let accel = self
            .accel
            .iter()
            .zip(&t)
            .map(|(a, tk)| a - (2.0 * c2 + 6.0 * c3 * tk))
            .collect();
        Record {
            name: self.name.clone(),
            dt: self.dt,
            accel,
        }
    }
}

/// Trapezoidal double integration from rest.
pub fn integrate(accel: &[f64], dt: f64) -> (Vec<f64>, Vec<f64>) {
    let mut v = vec![0.0; accel.len()];
    let mut d = vec![0.0; accel.len()];
    for k in 1..accel.len() {
        v[k] = v[k - 1] + 0.5 * dt * (accel[k - 1] + accel[k]);
        d[k] = d[k - 1] + 0.5 * dt * (v[k - 1] + v[k]);
    }
    (v, d)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bundled_elcentro_is_the_chopra_record() {
        let r = elcentro();
        assert_eq!(r.accel.len(), 1560);
        assert!((r.dt - 0.02).abs() < 1e-12);
        assert!((r.pga() / G - 0.3188).abs() < 5e-4, "PGA {} g", r.pga() / G);
    }

    #[test]
    fn at2_reader_reads_the_nga_file() {
        let text = include_str!("../../configs/records/RSN6_IMPVALL.I_I-ELC180-hor1.AT2");
        let r = parse_at2(text, "RSN6.AT2").unwrap();
        assert_eq!(r.accel.len(), 5372);
        assert!((r.dt - 0.01).abs() < 1e-12);
        // Same station and component as Chopra's: PGA ≈ 0.28–0.35 g.
        assert!((0.25..0.36).contains(&(r.pga() / G)), "{}", r.pga() / G);
    }

    #[test]
    fn at2_truncation_is_reported() {
        let text = include_str!("../../configs/records/RSN6_IMPVALL.I_I-ELC180-hor1.AT2");
        let cut: String = text.lines().take(100).collect::<Vec<_>>().join("\n");
        let err = parse_at2(&cut, "cut.AT2").unwrap_err().to_string();
        assert!(err.contains("NPTS") && err.contains("truncated"), "{err}");
    }

    #[test]
    fn nan_and_nonuniform_time_are_errors_with_line() {
        let err = parse_two_column("t,a\n0,0\n0.01,NaN\n", "x.csv", AccelUnit::G).unwrap_err();
        assert!(err.to_string().contains("x.csv:3"), "{err}");
        let err = parse_two_column("0,0\n0.01,0\n0.03,0\n", "y.csv", AccelUnit::G).unwrap_err();
        assert!(err.to_string().contains("y.csv:3") && err.to_string().contains("non-uniform"));
    }

    #[test]
    fn resampling_keeps_samples_and_interpolates_linearly() {
        let r = Record {
            name: "r".into(),
            dt: 0.02,
            accel: vec![0.0, 1.0, -1.0, 2.0],
        };
        let s = r.resampled(100.0).unwrap();
        assert_eq!(s.accel.len(), 7);
        assert!((s.accel[2] - 1.0).abs() < 1e-12 && (s.accel[1] - 0.5).abs() < 1e-12);
        assert!((s.accel[6] - 2.0).abs() < 1e-12 && (s.accel[5] - 0.5).abs() < 1e-12);
    }

    #[test]
    fn scaling_to_pga() {
        let r = elcentro().scaled_to_pga(0.5 * G).unwrap();
        assert!((r.pga() - 0.5 * G).abs() < 1e-12);
    }

    #[test]
    fn integration_of_a_sine_is_exact_to_second_order() {
        // a = −ω² sin ωt from rest.
        let w = 2.0 * std::f64::consts::PI;
        let dt = 1e-4;
        let a: Vec<f64> = (0..10_001)
            .map(|k| -w * w * (w * k as f64 * dt).sin())
            .collect();
        let (_, d) = integrate(&a, dt);
        // v = ω cos ωt − ω, d = sin ωt − ωt; at t = 1 s: −2π.
        let exact = -w;
        assert!((d[10_000] - exact).abs() < 1e-5, "{} vs {exact}", d[10_000]);
    }

    #[test]
    fn baseline_correction_removes_offset_drift() {
        let r = elcentro().scaled(0.5).unwrap().resampled(1000.0).unwrap();
        let mut biased = r.clone();
        biased.accel.iter_mut().for_each(|a| *a += 0.01); // 1 cm/s² offset
        let (_, d_biased) = biased.integrate();
        let (_, d_fixed) = biased.baseline_corrected().integrate();
        let end_biased = d_biased.last().copied().unwrap_or(0.0).abs();
        let end_fixed = d_fixed.last().copied().unwrap_or(0.0).abs();
        let peak: f64 = d_fixed.iter().fold(0.0, |m, v| m.max(v.abs()));
        assert!(
            end_biased > 1.0,
            "offset should drift by metres: {end_biased}"
        );
        assert!(
            end_fixed < 0.1 * peak,
            "residual drift {end_fixed} m vs peak {peak} m"
        );
    }

    #[test]
    fn units() {
        assert_eq!(AccelUnit::parse("gal", "u").unwrap().to_si(), 0.01);
        assert!(
            AccelUnit::parse("ft/s^2", "ground_motion.units")
                .unwrap_err()
                .to_string()
                .starts_with("ground_motion.units")
        );
    }
}
