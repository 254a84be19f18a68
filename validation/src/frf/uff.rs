//! Universal File Format dataset 58 (function at nodal DOF), the
//! exchange format of modal-test software, ASCII (`58`) and binary
//! (`58b`). Each FRF record (function type 4, or 5 for a transmissibility)
//! becomes a pair: the response node is the floor, the reference node the
//! floor of the force; a reference of node 0 or an acceleration
//! denominator (data type 12) means the ground's acceleration. A negative
//! direction flips the sign. Units come from the ordinate records' unit
//! labels (records 9 and 10) when they give one, else SI.
//!
//! Layout of a record (after the `    58` line): 11 header lines —
//! 1–5 text; 6 `function type, id, version, load case, response entity,
//! node, direction, reference entity, node, direction`; 7 `ordinate type
//! (2/4 real, 5/6 complex single/double), points, even spacing (1) or not
//! (0), abscissa min, increment, z`; 8–11 the abscissa, numerator,
//! denominator and z axes (`data type, length/force/temperature unit
//! exponents, label, unit label`) — then the values, then `    -1`.

use super::{C64, FrfSet, Pair, Quantity, Reference, table::unit_factor_of};

/// The SI unit label of a response quantity.
fn quantity_si(q: Quantity) -> &'static str {
    match q {
        Quantity::Acceleration => "m/s^2",
        Quantity::Velocity => "m/s",
        Quantity::Displacement => "m",
    }
}
use crate::Error;

/// One dataset-58 record's header, what the reader needs of it.
struct Header {
    function_type: i64,
    response_node: i64,
    response_dir: i64,
    reference_node: i64,
    reference_dir: i64,
    ordinate_type: i64,
    points: usize,
    even: bool,
    x_min: f64,
    dx: f64,
    numerator_type: i64,
    numerator_unit: String,
    denominator_type: i64,
    denominator_unit: String,
}

fn ints(line: &str) -> Vec<i64> {
    line.split_whitespace()
        .filter_map(|t| t.parse().ok())
        .collect()
}

/// Record 6 in its fixed columns: (2(I5,I10),2(1X,10A1,I10,I4)).
fn record6(line: &str) -> Option<[i64; 6]> {
    let field = |a: usize, b: usize| -> Option<i64> {
        line.get(a.min(line.len())..b.min(line.len()))?
            .trim()
            .parse()
            .ok()
    };
    let fixed = (|| {
        Some([
            field(0, 5)?,
            field(5, 15)?,
            field(41, 51)?,
            field(51, 55)?,
            field(66, 76)?,
            field(76, 80)?,
        ])
    })();
    // Some writers do not keep the columns: fall back to the integers in
    // order (the entity names are text).
    fixed.or_else(|| {
        let v = ints(line);
        (v.len() >= 8).then(|| [v[0], v[1], v[4], v[5], v[6], v[7]])
    })
}

/// An axis record (8–11) in its fixed columns (I10,3I5,2(1X,20A1)): its
/// data type and unit label.
fn axis(line: &str) -> (i64, String) {
    let data_type = line
        .get(..10.min(line.len()))
        .and_then(|s| s.trim().parse().ok());
    let unit = line
        .get(47.min(line.len())..67.min(line.len()))
        .unwrap_or("")
        .trim()
        .to_string();
    match data_type {
        Some(t) => (t, unit),
        None => (ints(line).first().copied().unwrap_or(0), String::new()),
    }
}

fn header(lines: &[&str], at: &str) -> Result<Header, Error> {
    let bad = |m: &str| Error::Data(format!("{at}: {m}"));
    if lines.len() < 11 {
        return Err(bad("the record's header is shorter than its 11 lines"));
    }
    let r6 = record6(lines[5]).ok_or_else(|| bad("record 6 (function and DOFs) is malformed"))?;
    let r7: Vec<&str> = lines[6].split_whitespace().collect();
    if r7.len() < 5 {
        return Err(bad("record 7 (data form) is malformed"));
    }
    let num = |i: usize| -> Result<f64, Error> {
        r7[i]
            .replace(['D', 'd'], "E")
            .parse()
            .map_err(|_| bad(&format!("record 7 field {} is not a number", i + 1)))
    };
    let (nt, nu) = axis(lines[8]);
    let (dt, du) = axis(lines[9]);
    Ok(Header {
        function_type: r6[0],
        response_node: r6[2],
        response_dir: r6[3],
        reference_node: r6[4],
        reference_dir: r6[5],
        ordinate_type: num(0)? as i64,
        points: num(1)? as usize,
        even: num(2)? as i64 == 1,
        x_min: num(3)?,
        dx: num(4)?,
        numerator_type: nt,
        numerator_unit: nu,
        denominator_type: dt,
        denominator_unit: du,
    })
}

/// The values of a record: all numbers of its data lines (Fortran D
/// exponents allowed; a fixed-width E13.5 or E20.12 field that touches its
/// neighbour is split by its width).
fn ascii_values(lines: &[&str]) -> Option<Vec<f64>> {
    let mut v = Vec::new();
    for l in lines {
        for tok in l.split_whitespace() {
            let t = tok.replace(['D', 'd'], "E");
            match t.parse::<f64>() {
                Ok(x) => v.push(x),
                Err(_) => {
                    // Touching fields: split before each sign that follows a digit.
                    let mut start = 0;
                    let b = t.as_bytes();
                    for i in 1..b.len() {
                        if (b[i] == b'-' || b[i] == b'+') && b[i - 1].is_ascii_digit() {
                            v.push(t[start..i].parse().ok()?);
                            start = i;
                        }
                    }
                    v.push(t[start..].parse().ok()?);
                }
            }
        }
    }
    Some(v)
}

/// The FRF pair of one record, its abscissa and SI values.
fn pair_of(h: &Header, values: &[f64], at: &str) -> Result<(Vec<f64>, Pair), Error> {
    let bad = |m: String| Error::Data(format!("{at}: {m}"));
    if !matches!(h.function_type, 4 | 5) {
        return Err(bad(format!(
            "function type {} is not an FRF (4) or transmissibility (5)",
            h.function_type
        )));
    }
    if !matches!(h.ordinate_type, 5 | 6) {
        return Err(bad(format!(
            "ordinate type {} is not complex (5 or 6): an FRF needs magnitude and phase",
            h.ordinate_type
        )));
    }
    let per = if h.even { 2 } else { 3 };
    if values.len() < per * h.points {
        return Err(bad(format!(
            "{} values for {} complex points (truncated?)",
            values.len(),
            h.points
        )));
    }
    let quantity = match h.numerator_type {
        12 => Quantity::Acceleration,
        11 => Quantity::Velocity,
        8 => Quantity::Displacement,
        // Unknown or general: what the unit label measures.
        t => super::table::response_quantity(&h.numerator_unit).ok_or_else(|| {
            bad(format!(
                "the response's data type {t} is not displacement (8), velocity (11) or acceleration (12), and its unit {:?} does not say",
                h.numerator_unit
            ))
        })?,
    };
    let reference = if h.reference_node == 0 || h.denominator_type == 12 || h.function_type == 5 {
        Reference::Ground
    } else if h.denominator_type == 13 || h.denominator_type == 9 || h.denominator_type == 0 {
        Reference::Force(h.reference_node.unsigned_abs() as usize)
    } else {
        return Err(bad(format!(
            "the excitation's data type {} is not a force (13) or an acceleration (12)",
            h.denominator_type
        )));
    };
    if h.response_node <= 0 {
        return Err(bad(format!(
            "response node {}: floors count from 1",
            h.response_node
        )));
    }
    let floor = h.response_node as usize;
    let probe = Pair {
        quantity,
        floor,
        reference,
        h: Vec::new(),
    };
    let si = if reference == Reference::Ground {
        "m/s^2"
    } else {
        "N"
    };
    let factor = match (h.numerator_unit.as_str(), h.denominator_unit.as_str()) {
        ("", "") => 1.0,
        (n, d) => unit_factor_of(
            if n.is_empty() {
                quantity_si(quantity)
            } else {
                n
            },
            if d.is_empty() { si } else { d },
            quantity,
            reference,
            &format!("{at} ({})", probe.name()),
        )?,
    };
    let sign = (h.response_dir.signum() * h.reference_dir.signum()) as f64;
    let sign = if sign == 0.0 { 1.0 } else { sign };
    let (mut f, mut hv) = (Vec::with_capacity(h.points), Vec::with_capacity(h.points));
    for k in 0..h.points {
        let (x, re, im) = if h.even {
            (h.x_min + k as f64 * h.dx, values[2 * k], values[2 * k + 1])
        } else {
            (values[3 * k], values[3 * k + 1], values[3 * k + 2])
        };
        f.push(x);
        hv.push(C64::new(re, im) * (factor * sign));
    }
    Ok((f, Pair { h: hv, ..probe }))
}

/// Reads every dataset-58 record of a UFF file (other datasets are
/// skipped); the records must share their frequency lines.
pub fn read_uff(bytes: &[u8], source: &str) -> Result<FrfSet, Error> {
    let mut pos = 0usize;
    let mut lines_f: Option<Vec<f64>> = None;
    let mut pairs = Vec::new();
    let mut record = 0;
    let next_line = |pos: &mut usize| -> Option<(usize, String)> {
        if *pos >= bytes.len() {
            return None;
        }
        let start = *pos;
        let end = bytes[start..]
            .iter()
            .position(|b| *b == b'\n')
            .map_or(bytes.len(), |i| start + i);
        *pos = (end + 1).min(bytes.len() + 1);
        Some((
            start,
            String::from_utf8_lossy(&bytes[start..end])
                .trim_end_matches('\r')
                .to_string(),
        ))
    };
    while let Some((_, line)) = next_line(&mut pos) {
        if line.trim() != "-1" {
            continue;
        }
        // The dataset's number, past any further -1 (some writers
        // double it) or blank lines.
        let mut id_line = String::new();
        while let Some((_, l)) = next_line(&mut pos) {
            if !(l.trim() == "-1" || l.trim().is_empty()) {
                id_line = l;
                break;
            }
        }
        if id_line.is_empty() {
            break;
        }
        let id: Vec<&str> = id_line.split_whitespace().collect();
        let Some(&tag) = id.first() else { continue };
        if tag != "58" && tag != "58b" {
            // Skip to the dataset's closing -1.
            while let Some((_, l)) = next_line(&mut pos) {
                if l.trim() == "-1" {
                    break;
                }
            }
            continue;
        }
        record += 1;
        let at = format!("{source}: dataset 58 record {record}");
        let mut head = Vec::new();
        for _ in 0..11 {
            let (_, l) = next_line(&mut pos)
                .ok_or_else(|| Error::Data(format!("{at}: truncated header")))?;
            head.push(l);
        }
        let refs: Vec<&str> = head.iter().map(String::as_str).collect();
        let h = header(&refs, &at)?;
        let values = if tag == "58b" {
            let field = |i: usize| id.get(i).and_then(|v| v.parse::<i64>().ok());
            let (order, format, nbytes) = (field(1), field(2), field(4));
            let (Some(order), Some(2), Some(nbytes)) = (order, format, nbytes) else {
                return Err(Error::Data(format!(
                    "{at}: the 58b line {id_line:?} must give the byte order, IEEE floats (2) and the byte count"
                )));
            };
            let width = match h.ordinate_type {
                5 => 4,
                _ => 8,
            };
            // The announced byte count, or what the header's points need
            // (some writers announce one value per point for complex data):
            // whichever the closing -1 follows.
            let needed = h.points * if h.even { 2 } else { 3 } * width;
            let closes = |n: usize| {
                bytes.get(pos + n..).is_some_and(|rest| {
                    let rest = String::from_utf8_lossy(&rest[..rest.len().min(16)]).to_string();
                    rest.trim_start_matches(['\r', '\n'])
                        .trim_start()
                        .starts_with("-1")
                })
            };
            let n = [needed, nbytes as usize]
                .into_iter()
                .find(|&n| closes(n))
                .unwrap_or(nbytes as usize);
            let data = bytes.get(pos..pos + n).ok_or_else(|| {
                Error::Data(format!(
                    "{at}: {n} bytes of binary data announced, the file ends first"
                ))
            })?;
            pos += n;
            // An uneven abscissa is single-precision real in 5, double in 6.
            let vals: Vec<f64> = data
                .chunks_exact(width)
                .map(|c| match (width, order) {
                    (4, 1) => f32::from_le_bytes([c[0], c[1], c[2], c[3]]) as f64,
                    (4, _) => f32::from_be_bytes([c[0], c[1], c[2], c[3]]) as f64,
                    (_, 1) => f64::from_le_bytes(c.try_into().unwrap_or([0; 8])),
                    _ => f64::from_be_bytes(c.try_into().unwrap_or([0; 8])),
                })
                .collect();
            // The closing -1.
            while let Some((_, l)) = next_line(&mut pos) {
                if l.trim() == "-1" {
                    break;
                }
            }
            vals
        } else {
            let mut data = Vec::new();
            loop {
                let (_, l) = next_line(&mut pos).ok_or_else(|| {
                    Error::Data(format!(
                        "{at}: the data end without the closing -1 (truncated?)"
                    ))
                })?;
                if l.trim() == "-1" {
                    break;
                }
                data.push(l);
            }
            let refs: Vec<&str> = data.iter().map(String::as_str).collect();
            ascii_values(&refs)
                .ok_or_else(|| Error::Data(format!("{at}: a data value is not a number")))?
        };
        let (f, pair) = pair_of(&h, &values, &at)?;
        match &lines_f {
            None => lines_f = Some(f),
            Some(first) => {
                let same = first.len() == f.len()
                    && first
                        .iter()
                        .zip(&f)
                        .all(|(a, b)| (a - b).abs() <= 1e-6 * a.abs().max(1e-9));
                if !same {
                    return Err(Error::Data(format!(
                        "{at}: its frequency lines differ from the first record's"
                    )));
                }
            }
        }
        pairs.push(pair);
    }
    let f = lines_f.ok_or_else(|| Error::Data(format!("{source}: no dataset 58 (FRF) records")))?;
    FrfSet::new(f, pairs, source)
}

/// The set as ASCII dataset-58 records (complex double, even spacing when
/// the lines are, SI unit labels).
pub fn write_uff(set: &FrfSet, title: &str) -> String {
    let mut out = String::new();
    let n = set.f_hz.len();
    let df = (set.f_hz[n - 1] - set.f_hz[0]) / (n - 1).max(1) as f64;
    let even = set
        .f_hz
        .windows(2)
        .all(|w| ((w[1] - w[0]) - df).abs() <= 1e-9 * df.abs().max(1e-12));
    for (i, p) in set.pairs.iter().enumerate() {
        let num_unit = quantity_si(p.quantity);
        let (num_type, num_label) = match p.quantity {
            Quantity::Acceleration => (12, "Acceleration"),
            Quantity::Velocity => (11, "Velocity"),
            Quantity::Displacement => (8, "Displacement"),
        };
        let (fun, ref_node, den_type, den_label, den_unit) = match p.reference {
            Reference::Force(j) => (4, j, 13, "Force", "N"),
            Reference::Ground => (5, 0, 12, "Acceleration", "m/s^2"),
        };
        out.push_str("    -1\n    58\n");
        out.push_str(&format!("{title:<80}\n"));
        out.push_str(&format!("{:<80}\n", p.name()));
        out.push_str("NONE\nNONE\nNONE\n");
        out.push_str(&format!(
            "{fun:>5}{:>10}{:>5}{:>10} {:<10}{:>10}{:>4} {:<10}{:>10}{:>4}\n",
            i + 1,
            0,
            0,
            "FLOOR",
            p.floor,
            1,
            "FLOOR",
            ref_node,
            1
        ));
        out.push_str(&format!(
            "{:>10}{:>10}{:>10}{:>13.5E}{:>13.5E}{:>13.5E}\n",
            6,
            n,
            if even { 1 } else { 0 },
            set.f_hz[0],
            if even { df } else { 0.0 },
            0.0
        ));
        let axis_line = |t: i64, label: &str, unit: &str| {
            format!("{t:>10}{:>5}{:>5}{:>5} {label:<20} {unit:<20}\n", 0, 0, 0)
        };
        out.push_str(&axis_line(18, "Frequency", "Hz"));
        out.push_str(&axis_line(num_type, num_label, num_unit));
        out.push_str(&axis_line(den_type, den_label, den_unit));
        out.push_str(&axis_line(0, "NONE", "NONE"));
        let mut col = 0;
        for (k, h) in p.h.iter().enumerate() {
            if even {
                out.push_str(&format!("{:>20.12E}{:>20.12E}", h.re, h.im));
                col += 2;
                if col == 4 {
                    out.push('\n');
                    col = 0;
                }
            } else {
                out.push_str(&format!(
                    "{:>13.5E}{:>20.12E}{:>20.12E}\n",
                    set.f_hz[k], h.re, h.im
                ));
            }
        }
        if col != 0 {
            out.push('\n');
        }
        out.push_str("    -1\n");
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn set() -> FrfSet {
        let f: Vec<f64> = (1..=9).map(|k| 0.5 * k as f64).collect();
        let h = |s: f64| f.iter().map(|x| C64::new(s * x, -x * x)).collect();
        FrfSet::new(
            f.clone(),
            vec![
                Pair {
                    quantity: Quantity::Acceleration,
                    floor: 2,
                    reference: Reference::Force(1),
                    h: h(1.0),
                },
                Pair {
                    quantity: Quantity::Acceleration,
                    floor: 3,
                    reference: Reference::Ground,
                    h: h(-2.0),
                },
            ],
            "t",
        )
        .unwrap()
    }

    #[test]
    fn ascii_records_read_back() {
        let s = set();
        let text = write_uff(&s, "test");
        let back = read_uff(text.as_bytes(), "t.uff").unwrap();
        assert_eq!(back.pairs.len(), 2);
        assert_eq!(back.pairs[1].reference, Reference::Ground);
        for (a, b) in s.pairs.iter().zip(&back.pairs) {
            assert_eq!(a.name(), b.name());
            for (x, y) in a.h.iter().zip(&b.h) {
                assert!((x - y).norm() < 1e-11 * x.norm());
            }
        }
        for (x, y) in s.f_hz.iter().zip(&back.f_hz) {
            assert!((x - y).abs() < 1e-4);
        }
    }

    #[test]
    fn a_binary_record_reads_as_its_ascii_twin() {
        let s = set();
        let text = write_uff(&s, "test");
        // The first record as 58b: the same header, the values as
        // little-endian doubles.
        let lines: Vec<&str> = text.lines().collect();
        let mut bin = Vec::new();
        let values: Vec<f64> = s.pairs[0].h.iter().flat_map(|h| [h.re, h.im]).collect();
        bin.extend_from_slice(
            format!(
                "    -1\n    58b     1     2          11{:>12}     0     0           0           0\n",
                8 * values.len()
            )
            .as_bytes(),
        );
        for l in &lines[2..13] {
            bin.extend_from_slice(l.as_bytes());
            bin.push(b'\n');
        }
        for v in &values {
            bin.extend_from_slice(&v.to_le_bytes());
        }
        bin.extend_from_slice(b"\n    -1\n");
        let back = read_uff(&bin, "b.uff").unwrap();
        assert_eq!(back.pairs[0].name(), "a2/f1");
        assert_eq!(back.pairs[0].h, s.pairs[0].h);
        // Truncated: named.
        let cut = read_uff(&bin[..bin.len() - 40], "cut.uff")
            .unwrap_err()
            .to_string();
        assert!(cut.contains("cut.uff") && cut.contains("bytes"), "{cut}");
    }
}
