//! FRF tables as CSV: a column `f` [Hz] and one complex column per pair,
//! named `a2/f1` (acceleration at floor 2 per force at floor 1), `v1/f3`,
//! `x1/f1`, `a3/ag` (per ground acceleration); `y2/f1` takes its kind from
//! the stated one. A complex value is either two columns, `a2/f1.re` and
//! `a2/f1.im` (also `re(a2/f1)`/`im(a2/f1)`, `a2/f1_re`/`_im`), or one in
//! numpy's `a+bj` form (`(1.5-2e-3j)`).
//!
//! Units: a column may carry its own in brackets (`a2/f1 [g/N]`); a
//! comment line `# unit: g/N` sets all; `# kind: mobility` states the kind.
//! Without either, SI: m/s²/N, m/s/N, m/N, and m/s² per m/s² for `ag`.

use super::{C64, FrfSet, Pair, Quantity, Reference};
use crate::Error;

/// What the caller states about a file (the command line), over what the
/// file says.
#[derive(Debug, Clone, Default)]
pub struct Stated {
    /// `accelerance`, `mobility` or `receptance`.
    pub kind: Option<String>,
    /// A unit for every column, e.g. `g/N`.
    pub unit: Option<String>,
}

/// Conversion to SI of a response unit, and the quantity it measures.
fn response_unit(u: &str) -> Option<(Quantity, f64)> {
    let g = 9.80665;
    Some(match u {
        "m/s^2" | "m/s2" | "m/s²" | "m s^-2" => (Quantity::Acceleration, 1.0),
        "mm/s^2" | "mm/s2" | "mm/s²" => (Quantity::Acceleration, 1e-3),
        "g" | "G" => (Quantity::Acceleration, g),
        "m/s" => (Quantity::Velocity, 1.0),
        "mm/s" => (Quantity::Velocity, 1e-3),
        "m" => (Quantity::Displacement, 1.0),
        "mm" => (Quantity::Displacement, 1e-3),
        "um" | "µm" | "μm" => (Quantity::Displacement, 1e-6),
        _ => return None,
    })
}

/// What a response unit measures (`g` → acceleration).
pub fn response_quantity(u: &str) -> Option<Quantity> {
    response_unit(unparen(u)).map(|(q, _)| q)
}

/// Conversion to SI of an excitation unit: force, or (for `ag`) an
/// acceleration.
fn reference_unit(u: &str, r: Reference) -> Option<f64> {
    match r {
        Reference::Force(_) => match u {
            "N" => Some(1.0),
            "kN" => Some(1e3),
            "lbf" => Some(4.448_221_615_260_5),
            _ => None,
        },
        Reference::Ground => response_unit(u)
            .filter(|(q, _)| *q == Quantity::Acceleration)
            .map(|(_, f)| f),
    }
}

fn unparen(s: &str) -> &str {
    let s = s.trim();
    s.strip_prefix('(')
        .and_then(|t| t.strip_suffix(')'))
        .unwrap_or(s)
        .trim()
}

/// The factor to SI of a pair's `unit` (e.g. `g/N`, `(m/s^2)/N`, `g/g`,
/// `m/s^2/m/s^2`), checked against the pair's quantity: the split at a
/// `/` where both sides are known units.
pub fn unit_factor(unit: &str, q: Quantity, r: Reference, what: &str) -> Result<f64, Error> {
    let u = unit.trim();
    if r == Reference::Ground && q == Quantity::Acceleration && matches!(u, "1" | "-" | "") {
        return Ok(1.0);
    }
    let splits: Vec<usize> = u.match_indices('/').map(|(i, _)| i).collect();
    let Some(&last) = splits.last() else {
        return Err(Error::Data(format!(
            "{what}: unit {u:?} is not RESPONSE/EXCITATION (e.g. \"m/s^2/N\", \"g/N\")"
        )));
    };
    let known = splits
        .iter()
        .rev()
        .find(|&&i| {
            response_unit(unparen(&u[..i])).is_some()
                && reference_unit(unparen(&u[i + 1..]), r).is_some()
        })
        .copied()
        .unwrap_or(last);
    unit_factor_of(&u[..known], &u[known + 1..], q, r, what)
}

/// The factor to SI of a response unit `num` per excitation unit `den`.
pub fn unit_factor_of(
    num: &str,
    den: &str,
    q: Quantity,
    r: Reference,
    what: &str,
) -> Result<f64, Error> {
    let (num, den) = (unparen(num), unparen(den));
    let known = "m/s^2, mm/s^2, g, m/s, mm/s, m, mm, um per N, kN, lbf (or per m/s^2, g for ag)";
    let (uq, fnum) = response_unit(num).ok_or_else(|| {
        Error::Data(format!(
            "{what}: unknown response unit {num:?}; expected one of {known}"
        ))
    })?;
    let fden = reference_unit(den, r).ok_or_else(|| {
        Error::Data(format!(
            "{what}: unknown excitation unit {den:?}; expected one of {known}"
        ))
    })?;
    if uq != q {
        return Err(Error::Data(format!(
            "{what}: unit {num}/{den} is a {}'s, but the column is a {}",
            uq.kind(),
            q.kind()
        )));
    }
    Ok(fnum / fden)
}

/// `a2/f1`, `y2/f1` (with a stated kind) → (quantity, floor, reference).
pub fn parse_pair(
    name: &str,
    kind: Option<Quantity>,
    what: &str,
) -> Result<(Quantity, usize, Reference), Error> {
    let bad = || {
        Error::Data(format!(
            "{what}: column {name:?} is not an FRF pair; expected e.g. a2/f1, v1/f3, x1/f1, a3/ag (response/excitation)"
        ))
    };
    let (out, inp) = name.split_once('/').ok_or_else(bad)?;
    let (out, inp) = (out.trim(), inp.trim());
    let letter = out.chars().next().ok_or_else(bad)?;
    let floor: usize = out[letter.len_utf8()..].parse().map_err(|_| bad())?;
    let q = match letter.to_ascii_lowercase() {
        'a' => Quantity::Acceleration,
        'v' => Quantity::Velocity,
        'x' | 'd' => Quantity::Displacement,
        'y' | 'h' => kind.ok_or_else(|| {
            Error::Data(format!(
                "{what}: column {name:?} does not say what it measures: state the kind (# kind: accelerance, or --kind)"
            ))
        })?,
        _ => return Err(bad()),
    };
    if let Some(k) = kind
        && k != q
    {
        return Err(Error::Data(format!(
            "{what}: column {name:?} is a {}, but the stated kind is {}",
            q.kind(),
            k.kind()
        )));
    }
    let r = if inp.eq_ignore_ascii_case("ag") {
        Reference::Ground
    } else {
        let j = inp
            .strip_prefix(['f', 'F'])
            .and_then(|j| j.parse().ok())
            .ok_or_else(bad)?;
        Reference::Force(j)
    };
    if floor == 0 || r == Reference::Force(0) {
        return Err(Error::Data(format!(
            "{what}: column {name:?}: floors count from 1"
        )));
    }
    Ok((q, floor, r))
}

/// One value in numpy's complex form, `(1.5-2e-3j)`, `-0.1j`, `3`.
pub fn parse_complex(s: &str) -> Option<C64> {
    let t = unparen(s).replace(' ', "");
    let Some(body) = t.strip_suffix(['j', 'J', 'i']) else {
        return t.parse().ok().map(|re| C64::new(re, 0.0));
    };
    // The sign that starts the imaginary part: not the first character, not
    // an exponent's.
    let b = body.as_bytes();
    let split = (1..b.len())
        .rev()
        .find(|&i| (b[i] == b'+' || b[i] == b'-') && !matches!(b[i - 1], b'e' | b'E'));
    let (re, im) = match split {
        Some(i) => (body[..i].parse().ok()?, &body[i..]),
        None => (0.0, body),
    };
    let im = match im {
        "" | "+" => 1.0,
        "-" => -1.0,
        v => v.parse().ok()?,
    };
    Some(C64::new(re, im))
}

/// Splits a header cell into its name and bracketed unit: `a2/f1 [g/N]`.
fn name_and_unit(cell: &str) -> (String, Option<String>) {
    let c = cell.trim().trim_matches('"');
    match c.split_once('[') {
        Some((n, u)) => (
            n.trim().to_string(),
            Some(u.trim_end_matches(']').trim().to_string()),
        ),
        None => (c.to_string(), None),
    }
}

/// Which part of a pair a column holds.
#[derive(Clone, Copy, PartialEq)]
enum Part {
    Re,
    Im,
    Whole,
}

fn part_of(name: &str) -> (String, Part) {
    let lower = name.to_ascii_lowercase();
    for (pre, part) in [("re(", Part::Re), ("im(", Part::Im)] {
        if lower.starts_with(pre) && lower.ends_with(')') {
            return (name[3..name.len() - 1].trim().to_string(), part);
        }
    }
    for (suf, part) in [
        (".re", Part::Re),
        (".im", Part::Im),
        ("_re", Part::Re),
        ("_im", Part::Im),
        (" re", Part::Re),
        (" im", Part::Im),
    ] {
        if lower.ends_with(suf) {
            return (name[..name.len() - 3].trim().to_string(), part);
        }
    }
    (name.to_string(), Part::Whole)
}

/// Reads an FRF table; `source` names it in messages.
pub fn read_csv(text: &str, source: &str, stated: &Stated) -> Result<FrfSet, Error> {
    let mut kind = stated.kind.clone();
    let mut unit = stated.unit.clone();
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let (header_no, header) = loop {
        let Some((i, l)) = lines.next() else {
            return Err(Error::Data(format!("{source}: no header row")));
        };
        let Some(comment) = l.trim().strip_prefix('#') else {
            break (i, l);
        };
        if let Some((k, v)) = comment.split_once([':', '=']) {
            let v = v.trim().trim_matches('"').to_string();
            match k.trim().to_ascii_lowercase().as_str() {
                "kind" => {
                    kind.get_or_insert(v);
                }
                "unit" | "units" => {
                    unit.get_or_insert(v);
                }
                _ => {}
            }
        }
    };
    let q = match &kind {
        Some(k) => Some(Quantity::from_kind(k).ok_or_else(|| {
            Error::Data(format!(
                "{source}: unknown FRF kind {k:?}; expected accelerance, mobility or receptance"
            ))
        })?),
        None => None,
    };
    let cells: Vec<(String, Option<String>)> = header.split(',').map(name_and_unit).collect();
    let fcol = cells
        .iter()
        .position(|(n, _)| {
            matches!(
                n.to_ascii_lowercase().as_str(),
                "f" | "f_hz" | "freq" | "frequency"
            )
        })
        .ok_or_else(|| {
            Error::Data(format!(
                "{source}: no frequency column \"f\" [Hz] in the header (line {})",
                header_no + 1
            ))
        })?;
    if let Some(u) = &cells[fcol].1
        && u != "Hz"
    {
        return Err(Error::Data(format!(
            "{source}: column f is in {u:?}; expected Hz"
        )));
    }
    // Columns of each pair, in header order.
    struct Col {
        pair: String,
        part: Part,
        unit: Option<String>,
    }
    let cols: Vec<Option<Col>> = cells
        .iter()
        .enumerate()
        .map(|(i, (n, u))| {
            (i != fcol).then(|| {
                let (pair, part) = part_of(n);
                Col {
                    pair,
                    part,
                    unit: u.clone(),
                }
            })
        })
        .collect();
    let mut order: Vec<String> = Vec::new();
    for c in cols.iter().flatten() {
        if !order.contains(&c.pair) {
            order.push(c.pair.clone());
        }
    }
    let mut f = Vec::new();
    let mut values: Vec<Vec<(f64, f64)>> = vec![Vec::new(); order.len()];
    for (i, line) in lines {
        let row = i + 1;
        let fields = split_row(line);
        if fields.len() != cells.len() {
            return Err(Error::Data(format!(
                "{source} line {row}: {} fields, the header has {}",
                fields.len(),
                cells.len()
            )));
        }
        f.push(fields[fcol].trim().parse::<f64>().map_err(|_| {
            Error::Data(format!(
                "{source} line {row}: f = {:?} is not a number",
                fields[fcol].trim()
            ))
        })?);
        for v in values.iter_mut() {
            v.push((0.0, 0.0));
        }
        for (c, field) in cols.iter().zip(&fields) {
            let Some(c) = c else { continue };
            let p = order.iter().position(|o| *o == c.pair).unwrap_or(0);
            let cell = field.trim();
            let bad = || {
                Error::Data(format!(
                    "{source} line {row}: {} = {cell:?} is not a number",
                    c.pair
                ))
            };
            let slot = values[p].last_mut().ok_or_else(bad)?;
            match c.part {
                Part::Re => slot.0 = cell.parse().map_err(|_| bad())?,
                Part::Im => slot.1 = cell.parse().map_err(|_| bad())?,
                Part::Whole => {
                    let z = parse_complex(cell).ok_or_else(bad)?;
                    *slot = (z.re, z.im);
                }
            }
        }
    }
    let mut pairs = Vec::new();
    for (p, name) in order.iter().enumerate() {
        let parts: Vec<&Col> = cols.iter().flatten().filter(|c| c.pair == *name).collect();
        let has = |x: Part| parts.iter().any(|c| c.part == x);
        if !(has(Part::Whole) || has(Part::Re) && has(Part::Im)) {
            return Err(Error::Data(format!(
                "{source}: {name} has {} but not {}: give both {name}.re and {name}.im, or one a+bj column",
                if has(Part::Re) {
                    "a real part"
                } else {
                    "an imaginary part"
                },
                if has(Part::Re) {
                    "its imaginary part"
                } else {
                    "its real part"
                },
            )));
        }
        let (quantity, floor, reference) = parse_pair(name, q, source)?;
        let u = parts.iter().find_map(|c| c.unit.clone()).or(unit.clone());
        let factor = match &u {
            Some(u) => unit_factor(u, quantity, reference, &format!("{source}: {name}"))?,
            None => 1.0,
        };
        pairs.push(Pair {
            quantity,
            floor,
            reference,
            h: values[p]
                .iter()
                .map(|&(re, im)| C64::new(re, im) * factor)
                .collect(),
        });
    }
    FrfSet::new(f, pairs, source)
}

/// A row's fields, commas inside parentheses kept (numpy may write
/// `(1+2j)` unquoted; some exporters quote).
fn split_row(line: &str) -> Vec<String> {
    let mut out = vec![String::new()];
    let mut depth = 0i32;
    for ch in line.chars() {
        match ch {
            '(' => depth += 1,
            ')' => depth -= 1,
            ',' if depth <= 0 => {
                out.push(String::new());
                continue;
            }
            '"' => continue,
            _ => {}
        }
        if let Some(last) = out.last_mut() {
            last.push(ch);
        }
    }
    out
}

/// How [`write_csv`] writes complex values.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ComplexForm {
    /// `a2/f1.re,a2/f1.im`.
    ReIm,
    /// One `a2/f1` column of `(re+imj)`.
    Numpy,
}

/// The set as an SI table with a `# kind` line when all pairs share one.
pub fn write_csv(set: &FrfSet, form: ComplexForm) -> String {
    let mut out = String::new();
    if let Some(first) = set.pairs.first()
        && set.pairs.iter().all(|p| p.quantity == first.quantity)
    {
        out.push_str(&format!("# kind: {}\n", first.quantity.kind()));
    }
    out.push('f');
    for p in &set.pairs {
        match form {
            ComplexForm::ReIm => out.push_str(&format!(",{0}.re,{0}.im", p.name())),
            ComplexForm::Numpy => out.push_str(&format!(",{}", p.name())),
        }
    }
    out.push('\n');
    for (k, f) in set.f_hz.iter().enumerate() {
        out.push_str(&format!("{f}"));
        for p in &set.pairs {
            let h = p.h[k];
            match form {
                ComplexForm::ReIm => out.push_str(&format!(",{:e},{:e}", h.re, h.im)),
                ComplexForm::Numpy => out.push_str(&format!(
                    ",({:e}{}{:e}j)",
                    h.re,
                    if h.im < 0.0 { "" } else { "+" },
                    h.im
                )),
            }
        }
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numpy_complex_values_parse() {
        for (s, re, im) in [
            ("(1.5-2e-3j)", 1.5, -2e-3),
            ("(-1.0e+00+2.5e-01j)", -1.0, 0.25),
            ("-0.1j", 0.0, -0.1),
            ("3", 3.0, 0.0),
            ("(1e-05+1e-05j)", 1e-5, 1e-5),
        ] {
            assert_eq!(parse_complex(s), Some(C64::new(re, im)), "{s}");
        }
        assert_eq!(parse_complex("1+2jj"), None);
    }

    #[test]
    fn both_complex_forms_and_units_read_the_same_si_values() {
        let reim = "# unit: g/N\nf,a2/f1.re,a2/f1.im\n1,1,2\n2,3,4\n3,5,6\n4,1,1\n5,1,1\n6,1,1\n7,1,1\n8,1,1\n";
        let numpy = "f [Hz],a2/f1 [m/s^2/N]\n1,(9.80665+19.6133j)\n2,(29.41995+39.2266j)\n3,(49.03325+58.8399j)\n4,(9.80665+9.80665j)\n5,(9.80665+9.80665j)\n6,(9.80665+9.80665j)\n7,(9.80665+9.80665j)\n8,(9.80665+9.80665j)\n";
        let (a, b) = (
            read_csv(reim, "a.csv", &Stated::default()).unwrap(),
            read_csv(numpy, "b.csv", &Stated::default()).unwrap(),
        );
        for k in 0..8 {
            assert!((a.pairs[0].h[k] - b.pairs[0].h[k]).norm() < 1e-9);
        }
        assert_eq!(a.pairs[0].reference, Reference::Force(1));
        // Written and read back.
        let again = read_csv(
            &write_csv(&a, ComplexForm::Numpy),
            "c.csv",
            &Stated::default(),
        )
        .unwrap();
        for k in 0..8 {
            assert!(
                (again.pairs[0].h[k] - a.pairs[0].h[k]).norm() < 1e-12 * a.pairs[0].h[k].norm()
            );
        }
    }

    #[test]
    fn bad_tables_are_named() {
        let rows = "1,1,2\n2,3,4\n3,5,6\n4,1,1\n5,1,1\n6,1,1\n7,1,1\n8,1,1\n";
        let err = |text: &str| {
            read_csv(text, "t.csv", &Stated::default())
                .unwrap_err()
                .to_string()
        };
        assert!(err(&format!("a2/f1.re,a2/f1.im\n{rows}")).contains("\"f\""));
        assert!(err(&format!("f,a2/f1.re,x\n{rows}")).contains("a2/f1"));
        assert!(
            err(&format!(
                "f,a2/f1.re,a2/f1.im\n{}",
                rows.replace("3,5,6", "1.5,5,6")
            ))
            .contains("not increasing")
        );
        assert!(
            err(&format!(
                "f,a2/f1.re,a2/f1.im\n{}",
                rows.replace("3,5,6", "3,nan,6")
            ))
            .contains("not a finite")
        );
        assert!(
            err(&format!("# unit: furlong/N\nf,a2/f1.re,a2/f1.im\n{rows}")).contains("furlong")
        );
        assert!(err(&format!("# unit: m/N\nf,a2/f1.re,a2/f1.im\n{rows}")).contains("receptance"));
    }
}
