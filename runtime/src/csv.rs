//! Minimal, deterministic CSV output of numeric tables.
//!
//! Floats are written with Rust's `{}` formatting for `f64` (`{:e}` below
//! `1e-5` or from `1e16` in magnitude), both the shortest text that parses
//! back to the same bits (round-trip); `NaN`, `inf` and `-inf` are written as
//! such. Output depends only on the data.

use std::io::{self, Write};

/// Writes a header row, then rows of `f64`, to any [`io::Write`].
///
/// Every row must have as many cells as the header; a mismatch is an
/// [`io::ErrorKind::InvalidInput`] error and nothing of that row is written.
#[derive(Debug)]
pub struct CsvWriter<W: Write> {
    out: W,
    columns: usize,
    line: String,
}

impl<W: Write> CsvWriter<W> {
    /// Start a table: writes the header row. Names containing a comma, a quote
    /// or a line break are quoted.
    pub fn new<S: AsRef<str>>(mut out: W, header: &[S]) -> io::Result<Self> {
        let mut line = String::new();
        for (k, name) in header.iter().enumerate() {
            if k > 0 {
                line.push(',');
            }
            push_field(&mut line, name.as_ref());
        }
        line.push('\n');
        out.write_all(line.as_bytes())?;
        Ok(CsvWriter {
            out,
            columns: header.len(),
            line,
        })
    }

    /// Write one row.
    pub fn row(&mut self, cells: &[f64]) -> io::Result<()> {
        use std::fmt::Write as _;
        if cells.len() != self.columns {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!(
                    "csv row has {} cells but the header has {} columns",
                    cells.len(),
                    self.columns
                ),
            ));
        }
        self.line.clear();
        for (k, v) in cells.iter().enumerate() {
            if k > 0 {
                self.line.push(',');
            }
            // Writing to a String cannot fail. Both forms are the shortest
            // round-trip digits; the exponent form keeps tiny and huge
            // values short.
            let a = v.abs();
            let _ = if a == 0.0 || !a.is_finite() || (1e-5..1e16).contains(&a) {
                write!(self.line, "{v}")
            } else {
                write!(self.line, "{v:e}")
            };
        }
        self.line.push('\n');
        self.out.write_all(self.line.as_bytes())
    }

    /// Flush and return the underlying writer.
    pub fn finish(mut self) -> io::Result<W> {
        self.out.flush()?;
        Ok(self.out)
    }
}

fn push_field(line: &mut String, name: &str) {
    if name.contains([',', '"', '\n', '\r']) {
        line.push('"');
        line.push_str(&name.replace('"', "\"\""));
        line.push('"');
    } else {
        line.push_str(name);
    }
}

/// Write a whole table: `header`, then each row of `rows`.
pub fn write_csv<W, S, R>(out: W, header: &[S], rows: R) -> io::Result<()>
where
    W: Write,
    S: AsRef<str>,
    R: IntoIterator,
    R::Item: AsRef<[f64]>,
{
    let mut writer = CsvWriter::new(out, header)?;
    for row in rows {
        writer.row(row.as_ref())?;
    }
    writer.finish().map(|_| ())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_deterministic() {
        let rows = vec![vec![0.1, 1.0 / 3.0], vec![f64::NAN, -2.5e-300]];
        let mut buf = Vec::new();
        write_csv(&mut buf, &["t", "a,b"], &rows).unwrap();
        let text = String::from_utf8(buf).unwrap();
        assert_eq!(text, "t,\"a,b\"\n0.1,0.3333333333333333\nNaN,-2.5e-300\n");
        let back: f64 = "0.3333333333333333".parse().unwrap();
        assert_eq!(back.to_bits(), (1.0f64 / 3.0).to_bits());
    }

    #[test]
    fn wrong_row_length_is_an_error() {
        let mut w = CsvWriter::new(Vec::new(), &["a", "b"]).unwrap();
        assert!(w.row(&[1.0]).is_err());
    }
}
