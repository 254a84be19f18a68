//! `rths identify structure` and `rths update structure` (seed Ch. 3.2–3.3):
//! a numerical substructure from impact-hammer or base-excitation tests,
//! through ERA and the CK or MCK updating, written as a structure file.

use std::{
    fmt::Write as _,
    path::{Path, PathBuf},
};

use anyhow::Result;
use nalgebra::{Complex, DMatrix};
use rths_app::{
    error::{bad_input, print_stdout},
    load,
};
use rths_models::structure::Structure;
use rths_validation::{
    measured::Measured,
    modal::{
        self, BaseTest, EraSizes, HammerTest, Identification, Options,
        era::real_shape,
        update::{self, Method, ModalTable},
    },
};

use crate::{diagnose::measured, svg::Series};

#[derive(Clone, Copy, clap::ValueEnum)]
pub enum MethodArg {
    Ck,
    Mck,
}

impl From<MethodArg> for Method {
    fn from(m: MethodArg) -> Self {
        match m {
            MethodArg::Ck => Method::Ck,
            MethodArg::Mck => Method::Mck,
        }
    }
}

/// `rths identify structure`.
#[derive(clap::Args)]
pub struct IdentifyArgs {
    /// Test tables: hammer hits (t, f1…fn, a1…an) or base excitation
    /// (t, ag, a1…an), one kind for all.
    #[arg(required = true)]
    data: Vec<PathBuf>,
    /// The analytical structure (its mass, and its modes for CK).
    #[arg(long)]
    structure: PathBuf,
    #[arg(long, value_enum, default_value = "mck")]
    method: MethodArg,
    /// The updated structure file to write.
    #[arg(long)]
    out: PathBuf,
    /// The band kept for the impulse responses [Hz].
    #[arg(long, default_value_t = 40.0)]
    band: f64,
    /// ERA's Hankel block rows and columns, and its model order.
    #[arg(long, default_value_t = 100)]
    rows: usize,
    #[arg(long, default_value_t = 300)]
    columns: usize,
    #[arg(long, default_value_t = 12)]
    order: usize,
    /// Base excitation: the correlations' largest lag [s].
    #[arg(long, default_value_t = 20.0)]
    lags: f64,
    /// MCK: Eq. 3.32's weights W on the mass matrix's elements, n² values
    /// row by row (default all 1: every element kept as close to the
    /// analytical mass as the others).
    #[arg(long, value_delimiter = ',')]
    weights: Vec<f64>,
    #[arg(long)]
    json: Option<PathBuf>,
    /// A folder for the report (FRFs of the data and the models, the
    /// stabilization diagram).
    #[arg(long)]
    report: Option<PathBuf>,
}

/// `rths update structure`.
#[derive(clap::Args)]
pub struct UpdateArgs {
    #[arg(long)]
    structure: PathBuf,
    /// Natural frequencies [Hz], lowest first.
    #[arg(long, value_delimiter = ',', required = true)]
    frequencies: Vec<f64>,
    /// Damping ratios (fractions below 0.3: 0.0057 for 0.57 %).
    #[arg(long, value_delimiter = ',', required = true)]
    damping: Vec<f64>,
    /// Mode shapes (MCK): a CSV with one mode per row, one column per DOF.
    #[arg(long)]
    shapes: Option<PathBuf>,
    #[arg(long, value_enum, default_value = "ck")]
    method: MethodArg,
    #[arg(long)]
    out: PathBuf,
}

/// The numbered columns `prefix1…prefixn` of `m` that exist.
fn numbered<'a>(m: &'a Measured, prefix: &str, n: usize) -> Vec<(usize, &'a [f64])> {
    (0..n)
        .filter_map(|i| m.get(&format!("{prefix}{}", i + 1)).map(|c| (i, c)))
        .collect()
}

/// The accelerations a1…an of `m`, all of them.
fn accelerations(m: &Measured, n: usize) -> Result<Vec<Vec<f64>>> {
    let a = numbered(m, "a", n);
    if a.len() != n {
        return Err(bad_input(format!(
            "{}: the structure has {n} floors, the table has acceleration columns {:?} (expected a1…a{n})",
            m.source,
            a.iter()
                .map(|(i, _)| format!("a{}", i + 1))
                .collect::<Vec<_>>()
        )));
    }
    Ok(a.into_iter().map(|(_, c)| c.to_vec()).collect())
}

/// Reads the tests and identifies the modes.
fn identification(args: &IdentifyArgs, dofs: usize) -> Result<(Identification, &'static str)> {
    let opts = Options {
        band_hz: args.band,
        sizes: EraSizes {
            rows: args.rows,
            columns: args.columns,
            order: args.order,
        },
        lags_s: args.lags,
        ..Options::default()
    };
    if !(args.lags.is_finite() && args.lags > 0.0) {
        return Err(bad_input(format!(
            "--lags: a time > 0 s, got {}",
            args.lags
        )));
    }
    if !(opts.band_hz.is_finite() && opts.band_hz > 0.0) {
        return Err(bad_input(format!(
            "--band: a frequency > 0 Hz, got {}",
            args.band
        )));
    }
    if let [one] = args.data.as_slice()
        && crate::frf::is_frf(one)
    {
        let set = crate::frf::read(one, &crate::frf::FrfArgs::default())?;
        let id = modal::identify_measured_frfs(&set, dofs, &opts).map_err(bad_input)?;
        return Ok((id, "measured FRFs"));
    }
    let tables: Vec<Measured> = args
        .data
        .iter()
        .map(|d| measured(d))
        .collect::<Result<_>>()?;
    let hammer = tables.iter().all(|m| !numbered(m, "f", dofs).is_empty());
    let base = tables.iter().all(|m| m.get("ag").is_some());
    if hammer {
        let tests = tables
            .iter()
            .map(|m| {
                let forces: Vec<(usize, Vec<f64>)> = numbered(m, "f", dofs)
                    .into_iter()
                    .filter(|(_, c)| c.iter().any(|v| *v != 0.0))
                    .map(|(i, c)| (i, c.to_vec()))
                    .collect();
                Ok(HammerTest {
                    dt: 1.0 / m.fs_hz,
                    forces,
                    responses: accelerations(m, dofs)?,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        let id = modal::identify_hammer(&tests, dofs, &opts).map_err(bad_input)?;
        Ok((id, "impact hammer"))
    } else if base {
        if tables.len() != 1 {
            return Err(bad_input("base excitation: give one table (t, ag, a1…an)"));
        }
        let m = &tables[0];
        let test = BaseTest {
            dt: 1.0 / m.fs_hz,
            ag: m.get("ag").map(<[f64]>::to_vec).unwrap_or_default(),
            responses: accelerations(m, dofs)?,
        };
        let id = modal::identify_base(&test, dofs, &opts).map_err(bad_input)?;
        Ok((id, "base excitation"))
    } else {
        Err(bad_input(format!(
            "{}: neither a hammer test (force columns f1…f{dofs}) nor a base-excitation test \
             (column ag), each with accelerations a1…a{dofs}",
            args.data[0].display()
        )))
    }
}

/// The structure file of `s`, with `header` lines as comments.
fn structure_toml(s: &Structure, name: &str, source: &str, header: &str) -> String {
    let rows = |m: &DMatrix<f64>, scale: f64| {
        let r: Vec<String> = (0..m.nrows())
            .map(|i| {
                let v: Vec<String> = (0..m.ncols())
                    .map(|j| format!("{:.6e}", m[(i, j)] * scale))
                    .collect();
                format!("[{}]", v.join(", "))
            })
            .collect();
        format!("[{}]", r.join(", "))
    };
    let mut t = String::new();
    for l in header.lines() {
        let _ = writeln!(t, "# {l}");
    }
    let _ = writeln!(t, "name = {name:?}");
    let _ = writeln!(t, "source = {source:?}");
    let _ = writeln!(t, "symmetrize = false");
    let _ = writeln!(t, "mass_unit = \"kg\"");
    let _ = writeln!(t, "damping_unit = \"N*s/m\"");
    let _ = writeln!(t, "stiffness_unit = \"N/m\"");
    let _ = writeln!(t, "mass = {}", rows(&s.m, 1.0));
    let _ = writeln!(t, "damping = {}", rows(&s.c, 1.0));
    let _ = writeln!(t, "stiffness = {}", rows(&s.k, 1.0));
    t
}

fn write(path: &Path, text: &str, what: &str) -> Result<()> {
    if let Some(d) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(d)
            .map_err(|e| bad_input(format!("{what} {}: {e}", path.display())))?;
    }
    std::fs::write(path, text).map_err(|e| bad_input(format!("{what} {}: {e}", path.display())))
}

/// The modal table of `s`: frequencies, damping ratios.
fn modes_line(s: &Structure) -> String {
    s.modes()
        .map(|m| {
            m.iter()
                .map(|m| format!("{:.3} Hz {:.2} %", m.frequency_hz, m.damping_ratio * 100.0))
                .collect::<Vec<_>>()
                .join(", ")
        })
        .unwrap_or_default()
}

fn matrix_json(m: &DMatrix<f64>) -> serde_json::Value {
    (0..m.nrows())
        .map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect::<Vec<f64>>())
        .collect::<Vec<_>>()
        .into()
}

pub fn identify(args: &IdentifyArgs) -> Result<()> {
    let analytical = load::structure(&args.structure)?;
    let n = analytical.dofs();
    let (id, kind) = identification(args, n)?;
    let shapes: Vec<Vec<f64>> = id.modes.iter().map(|m| real_shape(&m.shape)).collect();
    let table = ModalTable {
        frequencies_hz: id.modes.iter().map(|m| m.frequency_hz).collect(),
        damping: id.modes.iter().map(|m| m.damping).collect(),
        shapes: Some(shapes.clone()),
    };
    let method = Method::from(args.method);
    let weights = match args.weights.len() {
        0 => None,
        k if k == n * n => Some(DMatrix::from_row_slice(n, n, &args.weights)),
        k => {
            return Err(bad_input(format!(
                "--weights: {k} values; the {n}×{n} mass matrix needs {}",
                n * n
            )));
        }
    };
    let ck = update::update(&analytical, &table, Method::Ck, None).map_err(bad_input)?;
    // MCK needs shapes that some positive-definite mass makes orthogonal;
    // without --method mck its failure is only reported.
    let mck = match update::update(&analytical, &table, Method::Mck, weights.as_ref()) {
        Ok(m) => Some(m),
        Err(e) if method == Method::Mck => {
            return Err(bad_input(format!(
                "{e}; the identified modes: {}",
                id.modes
                    .iter()
                    .zip(&shapes)
                    .map(|(m, s)| format!(
                        "{:.3} Hz {:.3} % {s:.3?}",
                        m.frequency_hz,
                        m.damping * 100.0
                    ))
                    .collect::<Vec<_>>()
                    .join("; ")
            )));
        }
        Err(e) => {
            eprintln!("rths identify structure: no MCK model: {e}");
            None
        }
    };
    let chosen = match (&mck, method) {
        (Some(m), Method::Mck) => m,
        _ => &ck,
    };
    let files = args
        .data
        .iter()
        .map(|d| d.display().to_string())
        .collect::<Vec<_>>()
        .join(", ");
    let mut t = format!(
        "rths identify structure: {} ({kind}; {} hits), {} inputs × {n} outputs\n\
         ERA: {} × {} block Hankel matrix, order {}, band 0–{} Hz\n\
         mode   f [Hz]   ζ [%]   EMAC   MPC   real shape\n",
        files,
        id.hits.len(),
        id.frfs[0].len(),
        args.rows,
        args.columns,
        args.order,
        args.band
    );
    for (i, (m, s)) in id.modes.iter().zip(&shapes).enumerate() {
        let _ = writeln!(
            t,
            "{:>4} {:8.3} {:7.3} {:6.3} {:5.3}   [{}]",
            i + 1,
            m.frequency_hz,
            m.damping * 100.0,
            m.emac,
            m.mpc,
            s.iter()
                .map(|v| format!("{v:.3}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    let rejected = id.candidates.len() - id.modes.len();
    let _ = writeln!(
        t,
        "{rejected} other candidate(s) rejected as spurious (EMAC, MPC, band, strength)"
    );
    let _ = writeln!(t, "analytical: {}", modes_line(&analytical));
    let _ = writeln!(t, "CK:         {}", modes_line(&ck));
    if let Some(mck) = &mck {
        let _ = writeln!(t, "MCK:        {}", modes_line(mck));
    }
    let provenance = format!(
        "{} by rths identify structure from {} ({kind}), {} hit(s)\n\
         analytical structure: {}\nidentified (f [Hz], ζ, EMAC, MPC):\n{}",
        if method == Method::Ck { "CK" } else { "MCK" },
        files,
        id.hits.len(),
        args.structure.display(),
        id.modes
            .iter()
            .map(|m| format!(
                "  {:.4} Hz, {:.5}, {:.3}, {:.3}",
                m.frequency_hz, m.damping, m.emac, m.mpc
            ))
            .collect::<Vec<_>>()
            .join("\n")
    );
    let name = args
        .out
        .file_stem()
        .map_or("identified".into(), |s| s.to_string_lossy().to_string());
    write(
        &args.out,
        &structure_toml(chosen, &name, "rths identify structure", &provenance),
        "--out",
    )?;
    let _ = writeln!(t, "wrote {}", args.out.display());
    if let Some(p) = &args.json {
        let modes: Vec<serde_json::Value> = id
            .modes
            .iter()
            .zip(&shapes)
            .map(|(m, s)| {
                serde_json::json!({"frequency_hz": m.frequency_hz, "damping": m.damping,
                    "shape": s, "emac": m.emac, "mpc": m.mpc})
            })
            .collect();
        let v = serde_json::json!({
            "kind": kind,
            "hits": id.hits.len(),
            "modes": modes,
            "ck": {"m": matrix_json(&ck.m), "c": matrix_json(&ck.c), "k": matrix_json(&ck.k)},
            "mck": mck.as_ref().map(|m| serde_json::json!(
                {"m": matrix_json(&m.m), "c": matrix_json(&m.c), "k": matrix_json(&m.k)})),
            "singular_values": id.singular_values,
        });
        write(p, &serde_json::to_string_pretty(&v)?, "--json")?;
    }
    if let Some(dir) = &args.report {
        let mut models = vec![("analytical", &analytical), ("CK", &ck)];
        if let Some(m) = &mck {
            models.push(("MCK", m));
        }
        let plots = report(dir, &id, &models)?;
        let _ = writeln!(
            t,
            "report: {} ({plots} plots)",
            dir.join("index.html").display()
        );
    }
    print_stdout(&t);
    Ok(())
}

/// The report: each measured FRF's magnitude and phase against the
/// models' (the seed's Fig. 3.8–3.9), the mode shapes (Fig. 3.10) and the
/// stabilization diagram, under a card of the identified modes against
/// each model's.
fn report(dir: &Path, id: &Identification, models: &[(&str, &Structure)]) -> Result<usize> {
    use crate::report::Figure;
    let mut figs = Vec::new();
    let df = id.frfs[0][0].df_hz;
    let top = id.modes.last().map_or(40.0, |m| {
        (m.frequency_hz * 1.5).min(df * id.frfs[0][0].h.len() as f64)
    });
    let bins: Vec<usize> = (1..id.frfs[0][0].h.len())
        .filter(|k| *k as f64 * df <= top)
        .collect();
    let f: Vec<f64> = bins.iter().map(|k| *k as f64 * df).collect();
    for (j, row) in id.frfs.iter().enumerate() {
        for (i, frf) in row.iter().enumerate() {
            let input = id.inputs.get(i).copied();
            // The measured FRF and each model's, complex, on one axis.
            let mut curves: Vec<(String, Vec<Complex<f64>>)> =
                vec![("measured".into(), bins.iter().map(|k| frf.h[*k]).collect())];
            for (label, s) in models {
                let ss = match input {
                    Some(floor) => s.state_space_with_force_at(floor),
                    None => s.state_space(),
                };
                let Ok(ss) = ss else { continue };
                let (col, row_out) = (if input.is_some() { 0 } else { 1 }, 2 * s.dofs() + j);
                let nan = Complex::new(f64::NAN, f64::NAN);
                curves.push((
                    (*label).into(),
                    f.iter()
                        .map(|fr| {
                            ss.frequency_response(*fr)
                                .map_or(nan, |h| h[(row_out, col)])
                        })
                        .collect(),
                ));
            }
            let title = match input {
                Some(floor) => format!("a{} / f{}", j + 1, floor + 1),
                None => format!("a{} / ag", j + 1),
            };
            let series = |part: fn(&Complex<f64>) -> f64| -> Vec<Series> {
                curves
                    .iter()
                    .map(|(label, h)| Series {
                        label: label.clone(),
                        x: f.clone(),
                        y: h.iter().map(part).collect(),
                    })
                    .collect()
            };
            let (magnitude, phase) = (series(|h| h.norm()), series(|h| h.arg().to_degrees()));
            let id = format!("{}-{}", j + 1, i + 1);
            figs.push(
                Figure::new(
                    &format!("frf-{id}"),
                    &format!("{title}: magnitude"),
                    "f [Hz]",
                    &format!("|{title}|"),
                    magnitude,
                    false,
                )
                .log_y(),
            );
            figs.push(Figure::new(
                &format!("phase-{id}"),
                &format!("{title}: phase"),
                "f [Hz]",
                "phase [°]",
                phase,
                false,
            ));
        }
    }
    // The mode shapes (Fig. 3.10): identified (Eq. 3.16) against the
    // analytical structure's, each scaled to a largest component of 1.
    let unit = |v: Vec<f64>| {
        let peak = v
            .iter()
            .copied()
            .fold(0.0f64, |m, x| if x.abs() > m.abs() { x } else { m });
        v.iter()
            .map(|x| x / if peak == 0.0 { 1.0 } else { peak })
            .collect::<Vec<f64>>()
    };
    let floors: Vec<f64> = (1..=id.frfs.len()).map(|i| i as f64).collect();
    let analytical = models
        .first()
        .and_then(|(_, s)| rths_models::structure::normal_modes(&s.m, &s.k).ok())
        .unwrap_or_default();
    let mut shapes = Vec::new();
    for (i, m) in id.modes.iter().enumerate() {
        shapes.push(Series {
            label: format!("mode {} identified ({:.2} Hz)", i + 1, m.frequency_hz),
            x: floors.clone(),
            y: unit(real_shape(&m.shape)),
        });
        if let Some((_, v)) = analytical.get(i) {
            shapes.push(Series {
                label: format!("mode {} analytical", i + 1),
                x: floors.clone(),
                y: unit(v.iter().copied().collect()),
            });
        }
    }
    figs.push(Figure::new(
        "shapes",
        "mode shapes (Fig. 3.10): identified against the analytical structure's",
        "floor",
        "shape (largest 1)",
        shapes,
        false,
    ));
    let (mut stable, mut unstable) = (
        Series {
            label: "stable".into(),
            x: Vec::new(),
            y: Vec::new(),
        },
        Series {
            label: "new".into(),
            x: Vec::new(),
            y: Vec::new(),
        },
    );
    for (order, modes) in &id.stabilization {
        for p in modes {
            let target = if p.stable { &mut stable } else { &mut unstable };
            target.x.push(p.frequency_hz);
            target.y.push(*order as f64);
        }
    }
    figs.push(Figure::new(
        "stabilization",
        "stabilization diagram",
        "f [Hz]",
        "model order",
        vec![stable, unstable],
        true,
    ));
    crate::report::write_page(
        dir,
        "rths identify structure",
        &modes_card(id, models),
        &[],
        "",
        &figs,
    )
}

/// The card: each identified mode's frequency and damping beside each
/// model's undamped frequency.
fn modes_card(id: &Identification, models: &[(&str, &Structure)]) -> crate::report::Card {
    use crate::report::Criterion;
    let model_hz: Vec<Vec<f64>> = models
        .iter()
        .map(|(_, s)| {
            rths_models::structure::normal_modes(&s.m, &s.k)
                .map(|m| {
                    m.iter()
                        .map(|(w2, _)| w2.sqrt() / std::f64::consts::TAU)
                        .collect()
                })
                .unwrap_or_default()
        })
        .collect();
    let mut criteria = Vec::new();
    for (i, m) in id.modes.iter().enumerate() {
        criteria.push(Criterion {
            name: format!("mode {} frequency [Hz]", i + 1),
            values: std::iter::once(m.frequency_hz)
                .chain(
                    model_hz
                        .iter()
                        .map(|f| f.get(i).copied().unwrap_or(f64::NAN)),
                )
                .collect(),
            bound: None,
        });
        criteria.push(Criterion {
            name: format!("mode {} damping [%]", i + 1),
            values: std::iter::once(100.0 * m.damping)
                .chain(models.iter().map(|_| f64::NAN))
                .collect(),
            bound: None,
        });
    }
    crate::report::Card {
        compared: vec![(
            "identified".into(),
            format!(
                "{} modes from {} response channels",
                id.modes.len(),
                id.frfs.len()
            ),
        )],
        columns: std::iter::once("identified".to_string())
            .chain(models.iter().map(|(l, _)| l.to_string()))
            .collect(),
        unit: "Hz, %".into(),
        bounds_from: String::new(),
        criteria,
        verdict: None,
    }
}

/// Mode shapes from a CSV: one mode per row, one column per DOF.
fn read_shapes(path: &PathBuf, n: usize) -> Result<Vec<Vec<f64>>> {
    let source = path.display().to_string();
    let text = std::fs::read_to_string(path)
        .map_err(|e| bad_input(format!("{source}: cannot read: {e}")))?;
    let rows: Vec<Vec<f64>> = text
        .lines()
        .filter(|l| !l.trim().is_empty() && !l.trim_start().starts_with('#'))
        .enumerate()
        .map(|(i, l)| {
            l.split(',')
                .map(|v| {
                    v.trim()
                        .parse::<f64>()
                        .ok()
                        .filter(|x| x.is_finite())
                        .ok_or_else(|| {
                            bad_input(format!("{source} line {}: {v:?} is not a number", i + 1))
                        })
                })
                .collect::<Result<Vec<f64>>>()
        })
        .collect::<Result<_>>()?;
    if rows.len() != n || rows.iter().any(|r| r.len() != n) {
        return Err(bad_input(format!(
            "{source}: {n} mode shapes of {n} components expected (one mode per line)"
        )));
    }
    Ok(rows)
}

pub fn update_structure(args: &UpdateArgs) -> Result<()> {
    let analytical = load::structure(&args.structure)?;
    let n = analytical.dofs();
    // A mode damped 30 % or more hardly vibrates: such a value is a
    // percentage given as a fraction.
    if let Some(z) = args.damping.iter().find(|z| **z >= 0.3) {
        return Err(bad_input(format!(
            "--damping: ratios are fractions (0.0057 for 0.57 %), got {z}"
        )));
    }
    let shapes = args
        .shapes
        .as_ref()
        .map(|p| read_shapes(p, n))
        .transpose()?;
    let method = Method::from(args.method);
    if method == Method::Mck && shapes.is_none() {
        return Err(bad_input("--method mck needs --shapes FILE"));
    }
    let table = ModalTable {
        frequencies_hz: args.frequencies.clone(),
        damping: args.damping.clone(),
        shapes,
    };
    let s = update::update(&analytical, &table, method, None)
        .map_err(|e| bad_input(format!("--frequencies/--damping: {e}")))?;
    let provenance = format!(
        "{} by rths update structure from {}\nfrequencies [Hz] {:?}, damping ratios {:?}",
        if method == Method::Ck { "CK" } else { "MCK" },
        args.structure.display(),
        args.frequencies,
        args.damping
    );
    let name = args
        .out
        .file_stem()
        .map_or("updated".into(), |s| s.to_string_lossy().to_string());
    write(
        &args.out,
        &structure_toml(&s, &name, "rths update structure", &provenance),
        "--out",
    )?;
    print_stdout(&format!(
        "rths update structure: {}\nupdated:    {}\nwrote {}\n",
        args.structure.display(),
        modes_line(&s),
        args.out.display()
    ));
    Ok(())
}
