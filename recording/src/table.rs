//! Run tables — named f64 columns at a uniform rate — as CSV and as MCAP.
//!
//! CSV numbers are written in Rust's shortest round-trip form, so reading a
//! file back gives the identical f64 values. MCAP messages are JSON objects
//! (one per row, `{"t": …, "x1": …}`) on one channel with a `jsonschema`
//! schema, so Foxglove and the `mcap` CLI plot them; serde_json is built with
//! `float_roundtrip`, so MCAP also reads back bit-exact.

use std::{
    collections::BTreeMap,
    io::{Seek, Write},
};

use crate::{Result, format_err};

/// Columns of equal length.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Table {
    pub names: Vec<String>,
    /// `columns[j][i]` is row i of column `names[j]`.
    pub columns: Vec<Vec<f64>>,
}

impl Table {
    pub fn column(&self, name: &str) -> Option<&[f64]> {
        self.names
            .iter()
            .position(|n| n == name)
            .map(|j| self.columns[j].as_slice())
    }
    pub fn rows(&self) -> usize {
        self.columns.first().map_or(0, Vec::len)
    }
    /// The rate of a uniform `t` column [Hz], from its ends; `None` without
    /// one of two rows or more.
    pub fn rate_hz(&self) -> Option<f64> {
        match self.column("t")? {
            t @ [first, .., last] => Some((t.len() - 1) as f64 / (last - first)),
            _ => None,
        }
    }
}

/// Streams rows to CSV with a header line.
pub struct CsvWriter<W: Write> {
    out: W,
    width: usize,
    line: String,
}

impl<W: Write> CsvWriter<W> {
    pub fn new(mut out: W, names: &[&str]) -> Result<Self> {
        writeln!(out, "{}", names.join(","))?;
        Ok(Self {
            out,
            width: names.len(),
            line: String::with_capacity(names.len() * 24),
        })
    }

    pub fn write_row(&mut self, values: &[f64]) -> Result<()> {
        debug_assert_eq!(values.len(), self.width);
        use std::fmt::Write as _;
        self.line.clear();
        for (i, v) in values.iter().enumerate() {
            if i > 0 {
                self.line.push(',');
            }
            // `{}` on f64 is the shortest representation that parses back exactly.
            let _ = write!(self.line, "{v}");
        }
        self.line.push('\n');
        self.out.write_all(self.line.as_bytes())?;
        Ok(())
    }

    pub fn finish(mut self) -> Result<W> {
        self.out.flush()?;
        Ok(self.out)
    }
}

/// Reads a CSV table: one header row of names, then numbers. Every row must
/// have every column and every value must be a finite number; errors name the
/// line and column.
pub fn read_csv(text: &str, source: &str) -> Result<Table> {
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty() && !l.starts_with('#'));
    let (_, header) = lines
        .next()
        .ok_or_else(|| format_err(source, "empty file: expected a header row of column names"))?;
    let names: Vec<String> = header.split(',').map(|s| s.trim().to_string()).collect();
    if names
        .iter()
        .any(|n| n.is_empty() || n.parse::<f64>().is_ok())
    {
        return Err(format_err(
            &format!("{source}:1"),
            "the first row must name the columns (e.g. t,ag,x1,…)",
        ));
    }
    let mut columns = vec![Vec::new(); names.len()];
    for (i, line) in lines {
        let cells: Vec<&str> = line.split(',').collect();
        if cells.len() != names.len() {
            return Err(format_err(
                &format!("{source}:{}", i + 1),
                format!(
                    "{} values, but the header names {} columns",
                    cells.len(),
                    names.len()
                ),
            ));
        }
        for (j, cell) in cells.iter().enumerate() {
            let v: f64 = cell.trim().parse().map_err(|_| {
                format_err(
                    &format!("{source}:{}", i + 1),
                    format!("column {}: not a number: {:?}", names[j], cell.trim()),
                )
            })?;
            if !v.is_finite() {
                return Err(format_err(
                    &format!("{source}:{}", i + 1),
                    format!("column {}: non-finite value {v}", names[j]),
                ));
            }
            columns[j].push(v);
        }
    }
    Ok(Table { names, columns })
}

/// MCAP topic of a table written by `rths simulate`.
pub const SIMULATE_TOPIC: &str = "rths/simulate/sample";

/// JSON schema of a row message: an object of named numbers.
fn json_schema(title: &str, names: &[&str]) -> String {
    let props: BTreeMap<&str, serde_json::Value> = names
        .iter()
        .map(|n| (*n, serde_json::json!({"type": "number"})))
        .collect();
    serde_json::json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "type": "object",
        "properties": props,
        "required": names,
    })
    .to_string()
}

/// Streams rows into an MCAP file, one JSON message per row; the `t` column
/// (seconds) becomes the message log time.
pub struct McapTableWriter<W: Write + Seek> {
    writer: mcap::Writer<W>,
    channel: u16,
    names: Vec<String>,
    sequence: u32,
    buf: Vec<u8>,
}

impl<W: Write + Seek> McapTableWriter<W> {
    pub fn new(
        out: W,
        topic: &str,
        names: &[&str],
        metadata: BTreeMap<String, String>,
    ) -> Result<Self> {
        let mut writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .profile("")
            .library(concat!("rths-recording ", env!("CARGO_PKG_VERSION")))
            .create(out)?;
        let schema = writer.add_schema(
            "rths.TableRow",
            "jsonschema",
            json_schema("rths.TableRow", names).as_bytes(),
        )?;
        let channel = writer.add_channel(schema, topic, "json", &BTreeMap::new())?;
        writer.write_metadata(&mcap::records::Metadata {
            name: "rths".into(),
            metadata,
        })?;
        Ok(Self {
            writer,
            channel,
            names: names.iter().map(|s| s.to_string()).collect(),
            sequence: 0,
            buf: Vec::with_capacity(512),
        })
    }

    pub fn write_row(&mut self, values: &[f64]) -> Result<()> {
        debug_assert_eq!(values.len(), self.names.len());
        let obj: serde_json::Map<String, serde_json::Value> = self
            .names
            .iter()
            .zip(values)
            .map(|(n, v)| (n.clone(), serde_json::Value::from(*v)))
            .collect();
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, &obj).map_err(std::io::Error::other)?;
        let t = self
            .names
            .iter()
            .position(|n| n == "t")
            .map_or(0, |j| (values[j].max(0.0) * 1e9).round() as u64);
        self.writer.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: self.channel,
                sequence: self.sequence,
                log_time: t,
                publish_time: t,
            },
            &self.buf,
        )?;
        self.sequence = self.sequence.wrapping_add(1);
        Ok(())
    }

    /// Writes the summary and indexes; a file not finished has no summary
    /// but its completed chunks are still readable.
    pub fn finish(mut self) -> Result<W> {
        self.writer.finish()?;
        Ok(self.writer.into_inner())
    }
}

/// Reads the rows of `topic` (or of the only channel when `topic` is `None`)
/// back into a table. Columns are those of the first message, in schema order.
pub fn read_mcap(bytes: &[u8], topic: Option<&str>, source: &str) -> Result<Table> {
    let stream = mcap::MessageStream::new(bytes)
        .map_err(|e| format_err(source, format!("not a readable MCAP file: {e}")))?;
    let mut table = Table::default();
    let mut chosen: Option<String> = None;
    for message in stream {
        let message = message.map_err(|e| format_err(source, format!("corrupt MCAP data: {e}")))?;
        let name = &message.channel.topic;
        match (&chosen, topic) {
            (_, Some(want)) if want != name => continue,
            (Some(c), None) if c != name => {
                return Err(format_err(
                    source,
                    format!("several channels ({c}, {name}); name the topic to read"),
                ));
            }
            _ => {}
        }
        if message.channel.message_encoding != "json" {
            return Err(format_err(
                source,
                format!(
                    "channel {name}: message encoding {:?}, expected json",
                    message.channel.message_encoding
                ),
            ));
        }
        let obj: serde_json::Map<String, serde_json::Value> = serde_json::from_slice(&message.data)
            .map_err(|e| {
                format_err(
                    source,
                    format!("channel {name}: message is not a JSON object: {e}"),
                )
            })?;
        if chosen.is_none() {
            chosen = Some(name.clone());
            table.names = match message
                .channel
                .schema
                .as_ref()
                .and_then(|s| schema_order(&s.data))
            {
                Some(order) => order,
                None => obj.keys().cloned().collect(),
            };
            table.columns = vec![Vec::new(); table.names.len()];
        }
        for (j, n) in table.names.iter().enumerate() {
            let v = obj
                .get(n)
                .and_then(serde_json::Value::as_f64)
                .ok_or_else(|| {
                    format_err(
                        source,
                        format!(
                            "channel {name}: message {} lacks number {n}",
                            message.sequence
                        ),
                    )
                })?;
            table.columns[j].push(v);
        }
    }
    if chosen.is_none() {
        return Err(format_err(
            source,
            match topic {
                Some(t) => format!("no messages on topic {t}"),
                None => "no messages".to_string(),
            },
        ));
    }
    Ok(table)
}

/// Column order from a schema written by [`McapTableWriter`] (`required`).
fn schema_order(schema: &[u8]) -> Option<Vec<String>> {
    let v: serde_json::Value = serde_json::from_slice(schema).ok()?;
    v.get("required")?
        .as_array()?
        .iter()
        .map(|s| s.as_str().map(str::to_string))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> (Vec<&'static str>, Vec<Vec<f64>>) {
        let names = vec!["t", "a", "b"];
        let rows = (0..5000)
            .map(|i| {
                let t = i as f64 / 5000.0;
                vec![
                    t,
                    (t * 17.3).sin() * 1e-3,
                    1.0 / (1.0 + t) + 1e-17 * i as f64,
                ]
            })
            .collect();
        (names, rows)
    }

    fn assert_bit_exact(t: &Table, rows: &[Vec<f64>]) {
        assert_eq!(t.rows(), rows.len());
        for (i, r) in rows.iter().enumerate() {
            for (col, want) in t.columns.iter().zip(r) {
                assert_eq!(col[i].to_bits(), want.to_bits());
            }
        }
    }

    #[test]
    fn csv_round_trip_is_exact() {
        let (names, rows) = sample();
        let mut w = CsvWriter::new(Vec::new(), &names).unwrap();
        for r in &rows {
            w.write_row(r).unwrap();
        }
        let text = String::from_utf8(w.finish().unwrap()).unwrap();
        let t = read_csv(&text, "mem.csv").unwrap();
        assert_eq!(t.names, names);
        assert_bit_exact(&t, &rows);
    }

    #[test]
    fn mcap_round_trip_is_exact() {
        let (names, rows) = sample();
        let mut w = McapTableWriter::new(
            std::io::Cursor::new(Vec::new()),
            "x",
            &names,
            BTreeMap::new(),
        )
        .unwrap();
        for r in &rows {
            w.write_row(r).unwrap();
        }
        let bytes = w.finish().unwrap().into_inner();
        let t = read_mcap(&bytes, None, "mem.mcap").unwrap();
        assert_eq!(t.names, names);
        assert_eq!(t.rows(), rows.len());
        assert_bit_exact(&t, &rows);
    }

    #[test]
    fn csv_errors_name_line_and_column() {
        let err = read_csv("t,x\n0,1\n0.1,abc\n", "m.csv")
            .unwrap_err()
            .to_string();
        assert!(err.contains("m.csv:3") && err.contains("column x"), "{err}");
        let err = read_csv("t,x\n0,1,2\n", "m.csv").unwrap_err().to_string();
        assert!(err.contains("m.csv:2"), "{err}");
    }

    #[test]
    fn foreign_bytes_are_an_error() {
        let err = read_mcap(b"not an mcap file at all", None, "f.mcap")
            .unwrap_err()
            .to_string();
        assert!(err.starts_with("f.mcap"), "{err}");
    }
}
