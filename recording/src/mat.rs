//! Run tables as MATLAB MAT-files (Level 5, the format of MATLAB's `save
//! -v7` and of most DAQ exports): one N×1 double variable per column, and a
//! struct `rths` with the table's metadata (its columns in order, their
//! units, the sample rate and whatever the writer adds).
//!
//! Reading goes through the `matrw` crate, which also reads compressed
//! (`-v7`) files as MATLAB writes them; v7.3 (HDF5) is refused by name.
//! Writing is done here, on any [`Write`]: matrw's writer takes a path and
//! discards its write errors, and a table that reads as complete but is not
//! is worse than none. The element layout is that of MathWorks' "MAT-File
//! Format" (Level 5): a 128-byte header, then one `miMATRIX` element per
//! variable, every element padded to 8 bytes.

use std::io::Write;

use crate::{Result, format_err, table::Table};

/// The name of the metadata variable.
pub const META: &str = "rths";

/// Whether `bytes` start like a Level 5 MAT-file.
pub fn is_mat(bytes: &[u8]) -> bool {
    bytes.starts_with(b"MATLAB 5.0 MAT-file")
}

const MI_INT8: u32 = 1;
const MI_INT32: u32 = 5;
const MI_UINT32: u32 = 6;
const MI_DOUBLE: u32 = 9;
const MI_MATRIX: u32 = 14;
const MI_UTF8: u32 = 16;
const MX_STRUCT: u32 = 2;
const MX_CHAR: u32 = 4;
const MX_DOUBLE: u32 = 6;
/// Longest field name of a struct (MATLAB's `namelengthmax` is 63).
const FIELD_LEN: usize = 64;

/// A metadata value.
#[derive(Debug, Clone, PartialEq)]
pub enum Meta {
    Text(String),
    Number(f64),
    /// A nested struct (the units of each column).
    Fields(Vec<(String, Meta)>),
}

/// The metadata of a table of `columns` sampled at `fs_hz`: the columns in
/// order, each one's SI unit (`rths.units.x1` is `'m'`), the rate, and the
/// writer's own `fields` (keys made identifiers: `model-name` → `model_name`).
pub fn metadata(
    columns: &[String],
    fs_hz: f64,
    fields: &std::collections::BTreeMap<String, String>,
) -> Vec<(String, Meta)> {
    let mut m = vec![
        ("columns".to_string(), Meta::Text(columns.join(","))),
        (
            "units".to_string(),
            Meta::Fields(
                columns
                    .iter()
                    .map(|c| (c.clone(), Meta::Text(rths_models::sample::unit(c).into())))
                    .collect(),
            ),
        ),
        ("fs_hz".to_string(), Meta::Number(fs_hz)),
    ];
    for (k, v) in fields {
        let mut key: String = k
            .chars()
            .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
            .collect();
        if !key.starts_with(|c: char| c.is_ascii_alphabetic()) {
            key.insert(0, 'm');
        }
        key.truncate(FIELD_LEN - 1);
        if !m.iter().any(|(n, _)| *n == key) {
            m.push((key, Meta::Text(v.clone())));
        }
    }
    m
}

/// Whether `name` is a MATLAB identifier (a letter, then letters, digits
/// and `_`, at most 63 characters).
pub fn is_identifier(name: &str) -> bool {
    let mut c = name.chars();
    c.next().is_some_and(|f| f.is_ascii_alphabetic())
        && c.all(|ch| ch.is_ascii_alphanumeric() || ch == '_')
        && name.len() < FIELD_LEN
}

/// One data element: its tag, its bytes, padding to 8. Data of 1 to 4
/// bytes goes in the small format (type and size in 4 bytes, the data in
/// the next 4), as MATLAB writes it and as readers expect.
fn element(out: &mut Vec<u8>, ty: u32, data: &[u8]) {
    if (1..=4).contains(&data.len()) {
        out.extend_from_slice(&(((data.len() as u32) << 16) | ty).to_le_bytes());
        out.extend_from_slice(data);
        out.resize(out.len().next_multiple_of(8), 0);
        return;
    }
    out.extend_from_slice(&ty.to_le_bytes());
    out.extend_from_slice(&(data.len() as u32).to_le_bytes());
    out.extend_from_slice(data);
    out.resize(out.len().next_multiple_of(8), 0);
}

/// A `miMATRIX` of class `class`, dimensions `dims`, named `name`, with its
/// class's own sub-elements `body` after the name.
fn matrix(out: &mut Vec<u8>, class: u32, dims: [usize; 2], name: &str, body: &[u8]) {
    let mut m = Vec::with_capacity(64 + body.len());
    let flags: Vec<u8> = [class, 0].iter().flat_map(|v| v.to_le_bytes()).collect();
    element(&mut m, MI_UINT32, &flags);
    let d: Vec<u8> = dims
        .iter()
        .flat_map(|v| (*v as i32).to_le_bytes())
        .collect();
    element(&mut m, MI_INT32, &d);
    element(&mut m, MI_INT8, name.as_bytes());
    m.extend_from_slice(body);
    element(out, MI_MATRIX, &m);
}

fn doubles(out: &mut Vec<u8>, name: &str, values: &[f64]) {
    let mut body = Vec::with_capacity(8 * values.len() + 8);
    let data: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    element(&mut body, MI_DOUBLE, &data);
    matrix(out, MX_DOUBLE, [values.len(), 1], name, &body);
}

fn meta(out: &mut Vec<u8>, name: &str, value: &Meta) -> Result<()> {
    match value {
        Meta::Number(v) => doubles(out, name, &[*v]),
        Meta::Text(s) => {
            // UTF-8 text, its dimension in characters (units: "m/s²").
            let mut body = Vec::new();
            element(&mut body, MI_UTF8, s.as_bytes());
            matrix(out, MX_CHAR, [1, s.chars().count()], name, &body);
        }
        Meta::Fields(fields) => {
            let mut body = Vec::new();
            element(&mut body, MI_INT32, &(FIELD_LEN as i32).to_le_bytes());
            let mut names = vec![0u8; FIELD_LEN * fields.len()];
            for (i, (f, _)) in fields.iter().enumerate() {
                if !is_identifier(f) {
                    return Err(format_err(
                        name,
                        format!("field {f:?} is not a MATLAB identifier"),
                    ));
                }
                names[i * FIELD_LEN..i * FIELD_LEN + f.len()].copy_from_slice(f.as_bytes());
            }
            element(&mut body, MI_INT8, &names);
            for (_, v) in fields {
                meta(&mut body, "", v)?;
            }
            matrix(out, MX_STRUCT, [1, 1], name, &body);
        }
    }
    Ok(())
}

/// Writes `table` as a MAT-file on `out`: its columns as N×1 doubles, in
/// order, and `metadata` as the fields of the struct [`META`]. Every column
/// name must be a MATLAB identifier (errors name it).
pub fn write<W: Write>(mut out: W, table: &Table, metadata: &[(String, Meta)]) -> Result<W> {
    for n in &table.names {
        if !is_identifier(n) || n == META {
            return Err(format_err(
                "MAT-file",
                format!(
                    "column {n:?} cannot be a MATLAB variable (a letter, then letters, digits or _, not {META:?})"
                ),
            ));
        }
    }
    let mut header = format!(
        "MATLAB 5.0 MAT-file, Platform: {}, Created by: rths {}",
        std::env::consts::OS,
        env!("CARGO_PKG_VERSION")
    )
    .into_bytes();
    header.resize(116, b' ');
    header.extend_from_slice(&[0; 8]);
    header.extend_from_slice(&0x0100u16.to_le_bytes());
    header.extend_from_slice(b"IM");
    out.write_all(&header)?;
    let mut buf = Vec::new();
    meta(&mut buf, META, &Meta::Fields(metadata.to_vec()))?;
    out.write_all(&buf)?;
    for (name, column) in table.names.iter().zip(&table.columns) {
        buf.clear();
        doubles(&mut buf, name, column);
        out.write_all(&buf)?;
    }
    out.flush()?;
    Ok(out)
}

/// Reads a table from MAT-file bytes: every numeric vector (N×1 or 1×N,
/// double or single) is a column, in the file's order; structs, text and
/// scalars are metadata and skipped. Columns of unequal length, a matrix,
/// complex or non-finite values are refused, naming the variable.
pub fn read(bytes: &[u8], source: &str) -> Result<Table> {
    use matrw::MatVariable;
    // matrw asserts on some malformed input rather than returning an
    // error: a panic there is this file's fault, reported as such (and the
    // default hook's message, which would read as rths's own panic, is
    // held back while it parses).
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let parsed = std::panic::catch_unwind(|| matrw::load_matfile_from_u8(bytes));
    std::panic::set_hook(hook);
    let file = match parsed {
        Ok(Ok(f)) => f,
        Ok(Err(matrw::MatrwError::MatFile73Error)) => {
            return Err(format_err(
                source,
                "a v7.3 (HDF5) MAT-file: save it with -v7 (or -v6) to read it here",
            ));
        }
        Ok(Err(e)) => return Err(format_err(source, format!("not a readable MAT-file: {e}"))),
        Err(_) => {
            return Err(format_err(
                source,
                "not a readable MAT-file (malformed or truncated)",
            ));
        }
    };
    let mut table = Table::default();
    for (name, var) in file.iter() {
        let var = match var {
            MatVariable::Compressed(c) => c.value.as_ref(),
            v => v,
        };
        let MatVariable::NumericArray(a) = var else {
            continue;
        };
        let dims = var.dim();
        let n: usize = dims.iter().product();
        let float = matches!(
            var.numeric_type(),
            Some(matrw::MatlabType::F64(_) | matrw::MatlabType::F32(_))
        );
        if n <= 1 || !float {
            continue;
        }
        let at = |m: String| format_err(source, format!("variable {name}: {m}"));
        if dims.iter().filter(|d| **d > 1).count() > 1 {
            return Err(at(format!(
                "{dims:?} values: expected one vector (N×1) per column"
            )));
        }
        if a.value_cmp.is_some() {
            return Err(at("complex values: expected a real column".into()));
        }
        let values = var
            .to_vec_f64()
            .or_else(|| {
                var.to_vec_f32()
                    .map(|v| v.into_iter().map(f64::from).collect())
            })
            .ok_or_else(|| at("not double or single precision".into()))?;
        if let Some(i) = values.iter().position(|v| !v.is_finite()) {
            return Err(at(format!("row {}: non-finite value {}", i + 1, values[i])));
        }
        if let Some(first) = table.columns.first()
            && first.len() != values.len()
        {
            return Err(at(format!(
                "{} rows, but {} has {}",
                values.len(),
                table.names[0],
                first.len()
            )));
        }
        table.names.push(name.clone());
        table.columns.push(values);
    }
    if table.names.is_empty() {
        return Err(format_err(
            source,
            "no numeric vector variables: expected one N×1 variable per column (t, ag, x1, …)",
        ));
    }
    Ok(table)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table() -> Table {
        Table {
            names: vec!["t".into(), "x1".into(), "v_cmd".into()],
            columns: vec![
                vec![0.0, 0.01, 0.02],
                vec![1e-3, -2.5e-3, std::f64::consts::PI],
                vec![0.0, 1.0, -1.0],
            ],
        }
    }

    fn metadata() -> Vec<(String, Meta)> {
        vec![
            ("fs_hz".into(), Meta::Number(100.0)),
            ("run".into(), Meta::Text("run-1 µ".into())),
            (
                "units".into(),
                Meta::Fields(vec![("x1".into(), Meta::Text("m".into()))]),
            ),
        ]
    }

    #[test]
    fn a_written_table_reads_back_bit_exact() {
        let bytes = write(Vec::new(), &table(), &metadata()).unwrap();
        assert!(is_mat(&bytes));
        assert_eq!(bytes.len() % 8, 0);
        assert_eq!(read(&bytes, "t.mat").unwrap(), table());
        // The metadata struct is read by matrw as written.
        let f = matrw::load_matfile_from_u8(&bytes).unwrap();
        assert_eq!(f[META]["fs_hz"].to_f64(), Some(100.0));
        assert_eq!(f[META]["units"].fieldnames(), Some(vec!["x1".to_string()]));
    }

    #[test]
    fn bad_files_and_names_are_refused_by_name() {
        let bytes = write(Vec::new(), &table(), &metadata()).unwrap();
        for cut in [10, 130, bytes.len() - 5] {
            let e = read(&bytes[..cut], "cut.mat").unwrap_err().to_string();
            assert!(e.contains("cut.mat"), "{e}");
        }
        let mut bad = table();
        bad.names[1] = "a2/f1".into();
        let e = write(Vec::new(), &bad, &[]).unwrap_err().to_string();
        assert!(e.contains("a2/f1"), "{e}");
        let mut nan = table();
        nan.columns[1][2] = f64::NAN;
        let bytes = write(Vec::new(), &nan, &[]).unwrap();
        let e = read(&bytes, "nan.mat").unwrap_err().to_string();
        assert!(e.contains("variable x1: row 3"), "{e}");
    }
}
