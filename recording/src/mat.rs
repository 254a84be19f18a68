//! Run tables as MATLAB MAT-files (Level 5, the format of MATLAB's `save
//! -v7` and of most DAQ exports): one N×1 double variable per column, and a
//! struct `rths` with the table's metadata (its columns in order, their
//! units, the sample rate and whatever the writer adds).
//!
//! Both ways are written here, after MathWorks' "MAT-File Format" (Level
//! 5): a 128-byte header, then one `miMATRIX` element per variable (or one
//! zlib-compressed `miCOMPRESSED` element holding it, as `save -v7` writes),
//! every element padded to 8 bytes. The one crate for it (matrw 0.1) was
//! tried and left: it refuses headers that do not start with MATLAB's exact
//! wording (scipy's do not), panics on scipy's structs and discards its
//! write errors. The tests read what this writes with scipy and read what
//! scipy writes, compressed and not, rows and columns, with structs.

use std::io::Write;

use crate::{Result, format_err, table::Table};

/// The name of the metadata variable.
pub const META: &str = "rths";

/// Whether `bytes` start like a MAT-file (Level 5, or v7.3, which
/// [`read`] refuses by name).
pub fn is_mat(bytes: &[u8]) -> bool {
    bytes.starts_with(b"MATLAB 5.0 MAT-file") || bytes.starts_with(b"MATLAB 7.3 MAT-file")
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

/// A cursor over the data elements of one level (the file, or a matrix's
/// sub-elements) in the file's byte order.
struct Elements<'a> {
    bytes: &'a [u8],
    at: usize,
    big: bool,
}

/// The value of `mi` type `ty` at the start of `b` in the file's byte order.
fn numeric(ty: u32, big: bool, b: &[u8]) -> Option<f64> {
    let w = width(ty)?;
    let s = b.get(..w)?;
    let mut x = [0u8; 8];
    // The w bytes, zero-extended to 64 bits.
    let u = if big {
        x[8 - w..].copy_from_slice(s);
        u64::from_be_bytes(x)
    } else {
        x[..w].copy_from_slice(s);
        u64::from_le_bytes(x)
    };
    Some(match ty {
        1 => u as u8 as i8 as f64,
        2 => u as u8 as f64,
        3 => u as u16 as i16 as f64,
        4 => u as u16 as f64,
        5 => u as u32 as i32 as f64,
        6 => u as u32 as f64,
        7 => f32::from_bits(u as u32) as f64,
        9 => f64::from_bits(u),
        12 => u as i64 as f64,
        13 => u as f64,
        _ => return None,
    })
}

/// Bytes of one value of `mi` type `ty` (the numeric ones).
fn width(ty: u32) -> Option<usize> {
    Some(match ty {
        1 | 2 => 1,
        3 | 4 => 2,
        5..=7 => 4,
        9 | 12 | 13 => 8,
        _ => return None,
    })
}

impl<'a> Elements<'a> {
    fn u32_at(&self, i: usize) -> Option<u32> {
        let b: [u8; 4] = self.bytes.get(i..i + 4)?.try_into().ok()?;
        Some(if self.big {
            u32::from_be_bytes(b)
        } else {
            u32::from_le_bytes(b)
        })
    }

    /// The next element: its type and data; `Err` when the bytes end
    /// inside it.
    fn next(&mut self) -> Option<Result<(u32, &'a [u8]), String>> {
        if self.at >= self.bytes.len() {
            return None;
        }
        let Some(first) = self.u32_at(self.at) else {
            return Some(Err(format!("a cut element tag at byte {}", self.at)));
        };
        let (ty, n, data_at, next) = if first >> 16 != 0 {
            // Small element: size and type in 4 bytes, data in the next 4.
            (
                first & 0xffff,
                (first >> 16) as usize,
                self.at + 4,
                self.at + 8,
            )
        } else {
            let Some(n) = self.u32_at(self.at + 4) else {
                return Some(Err(format!("a cut element tag at byte {}", self.at)));
            };
            let n = n as usize;
            let end = self.at + 8 + n;
            // Compressed elements are not padded.
            let next = if first == 15 {
                end
            } else {
                end.next_multiple_of(8)
            };
            (first, n, self.at + 8, next)
        };
        let Some(data) = self.bytes.get(data_at..data_at + n) else {
            return Some(Err(format!(
                "an element of {n} bytes at byte {} runs past the end ({} bytes): the file is cut",
                self.at,
                self.bytes.len()
            )));
        };
        self.at = next.min(self.bytes.len());
        Some(Ok((ty, data)))
    }
}

/// A top-level variable: its name and, for a real numeric array, its
/// dimensions and values.
struct Variable {
    name: String,
    dims: Vec<usize>,
    /// `None`: not a real numeric array (struct, cell, text, complex, …).
    values: Option<Vec<f64>>,
    complex: bool,
}

/// Reads one `miMATRIX` element's data.
fn matrix_of(data: &[u8], big: bool) -> Result<Variable, String> {
    let mut sub = Elements {
        bytes: data,
        at: 0,
        big,
    };
    let mut take = || sub.next().unwrap_or(Err("a matrix ends early".into()));
    let (_, flags) = take()?;
    let flags = Elements {
        bytes: flags,
        at: 0,
        big,
    }
    .u32_at(0)
    .ok_or("no array flags")?;
    let (class, complex) = (flags & 0xff, flags & 0x800 != 0);
    let (dty, d) = take()?;
    let dims: Vec<usize> = d
        .chunks_exact(4)
        .filter_map(|c| numeric(dty, big, c))
        .map(|v| v.max(0.0) as usize)
        .collect();
    let (_, name) = take()?;
    let name = String::from_utf8_lossy(name)
        .trim_end_matches('\0')
        .to_string();
    // Numeric classes: double, single, int8 … uint64 (MATLAB may store a
    // double's values in a smaller integer type).
    let values = if (6..=15).contains(&class) {
        let (ty, real) = take()?;
        let w = width(ty).ok_or(format!("variable {name}: unknown data type {ty}"))?;
        Some(
            real.chunks_exact(w)
                .filter_map(|c| numeric(ty, big, c))
                .collect(),
        )
    } else {
        None
    };
    Ok(Variable {
        name,
        dims,
        values,
        complex,
    })
}

/// Every top-level variable of a Level 5 MAT-file.
fn variables(bytes: &[u8], source: &str) -> Result<Vec<Variable>> {
    let bad = |m: String| format_err(source, m);
    if bytes.len() < 128 {
        return Err(bad(format!(
            "not a readable MAT-file: {} bytes, shorter than its 128-byte header",
            bytes.len()
        )));
    }
    if bytes.starts_with(b"MATLAB 7.3") || bytes[124..126] == [0x00, 0x02] {
        return Err(bad(
            "a v7.3 (HDF5) MAT-file: save it with -v7 (or -v6) to read it here".into(),
        ));
    }
    let big = match &bytes[126..128] {
        b"IM" => false,
        b"MI" => true,
        e => {
            return Err(bad(format!(
                "not a readable MAT-file: endian indicator {e:?}, expected \"IM\" or \"MI\""
            )));
        }
    };
    let mut out = Vec::new();
    let mut top = Elements {
        bytes: &bytes[128..],
        at: 0,
        big,
    };
    while let Some(e) = top.next() {
        let (ty, data) = e.map_err(|m| bad(format!("not a readable MAT-file: {m}")))?;
        let var = match ty {
            MI_MATRIX => matrix_of(data, big),
            15 => {
                use std::io::Read as _;
                let mut inflated = Vec::new();
                flate2::read::ZlibDecoder::new(data)
                    .read_to_end(&mut inflated)
                    .map_err(|e| {
                        bad(format!(
                            "not a readable MAT-file: a compressed variable: {e}"
                        ))
                    })?;
                let mut inner = Elements {
                    bytes: &inflated,
                    at: 0,
                    big,
                };
                match inner.next() {
                    Some(Ok((MI_MATRIX, d))) => matrix_of(d, big),
                    Some(Err(m)) => Err(m),
                    _ => continue,
                }
            }
            _ => continue,
        }
        .map_err(|m| bad(format!("not a readable MAT-file: {m}")))?;
        out.push(var);
    }
    Ok(out)
}

/// Reads a table from MAT-file bytes (Level 5, compressed or not, either
/// byte order): every real numeric vector (N×1 or 1×N, of any numeric
/// class) is a column, in the file's order; structs, cells, text and
/// scalars are metadata and skipped. Columns of unequal length, a matrix,
/// complex or non-finite values are refused, naming the variable; v7.3
/// (HDF5) is refused by name.
pub fn read(bytes: &[u8], source: &str) -> Result<Table> {
    let mut table = Table::default();
    for var in variables(bytes, source)? {
        let Some(values) = var.values else { continue };
        let n: usize = var.dims.iter().product();
        if n <= 1 {
            continue;
        }
        let name = &var.name;
        let at = |m: String| format_err(source, format!("variable {name}: {m}"));
        if var.dims.iter().filter(|d| **d > 1).count() > 1 {
            let dims: Vec<String> = var.dims.iter().map(usize::to_string).collect();
            return Err(at(format!(
                "{} values: expected one vector (N×1) per column",
                dims.join("×")
            )));
        }
        if var.complex {
            return Err(at("complex values: expected a real column".into()));
        }
        if values.len() != n {
            return Err(at(format!(
                "{} values for {n} elements: the file is cut",
                values.len()
            )));
        }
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
        // The metadata struct is a variable of its own (scipy reads its
        // fields: cli/tests/mat.rs).
        let vars = variables(&bytes, "t.mat").unwrap();
        assert_eq!(vars[0].name, META);
        assert!(vars[0].values.is_none());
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
