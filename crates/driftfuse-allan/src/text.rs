//! One numeric column of a text table (CSV, semicolon-, tab- or whitespace-separated) as a
//! series, so the crate reads a logger's export without a CSV dependency.
//!
//! Rules: blank lines and lines starting with `#` are skipped; the delimiter is the first data
//! line's `,`, else `;`, else tab, else runs of whitespace; the first row is a header when any
//! cell is not a number; empty cells and `nan`, `na`, `null`, `none` (any case) are gaps (NaN,
//! which the analysis rejects or splits at, see [`crate::GapPolicy`]). The column is chosen by
//! [`pick_column`].
//!
//! ```
//! let text = "t_s,rate_dph\n0.0,1.5\n0.1,NaN\n0.2,1.7\n";
//! let v = driftfuse_allan::text::read_column_from(text.as_bytes(), "log.csv", None).unwrap();
//! assert_eq!(v.len(), 3);
//! assert!(v[1].is_nan());
//! ```

use std::fs::File;
use std::io::{BufRead, BufReader};
use std::path::Path;

use crate::{AllanError, Result};

/// Column names taken for time when a table has exactly two columns (the other is the value).
pub const TIME_COLUMNS: [&str; 6] = ["t", "t_s", "t_ns", "time", "time_s", "timestamp"];

/// Reads one numeric column of the text table at `path` ([module rules](self)).
pub fn read_column(path: &Path, column: Option<&str>) -> Result<Vec<f64>> {
    let mut all = read_columns(path, &[column])?;
    Ok(all.pop().unwrap_or_default())
}

/// Reads several columns of the text table at `path` in one pass (the axes of a gyro), one
/// series per entry of `columns`, each picked as [`read_column`] picks its one.
pub fn read_columns(path: &Path, columns: &[Option<&str>]) -> Result<Vec<Vec<f64>>> {
    let file = File::open(path).map_err(|e| AllanError::Input {
        source_name: path.display().to_string(),
        message: format!("cannot open it ({e}); check the path"),
    })?;
    read_columns_from(
        BufReader::with_capacity(1 << 20, file),
        &path.display().to_string(),
        columns,
    )
}

/// [`read_column`] from any buffered reader; `source_name` is used in messages.
pub fn read_column_from<R: BufRead>(
    reader: R,
    source_name: &str,
    column: Option<&str>,
) -> Result<Vec<f64>> {
    let mut all = read_columns_from(reader, source_name, &[column])?;
    Ok(all.pop().unwrap_or_default())
}

/// [`read_columns`] from any buffered reader; `source_name` is used in messages.
pub fn read_columns_from<R: BufRead>(
    mut reader: R,
    source_name: &str,
    columns: &[Option<&str>],
) -> Result<Vec<Vec<f64>>> {
    let err = |message: String| AllanError::Input {
        source_name: source_name.to_string(),
        message,
    };
    let mut delim: Option<char> = None;
    let mut names: Vec<String> = Vec::new();
    let mut cols: Option<Vec<usize>> = None;
    let mut out: Vec<Vec<f64>> = vec![Vec::new(); columns.len()];
    let mut buf = String::new();
    let mut lineno = 0usize;
    loop {
        buf.clear();
        let read = reader
            .read_line(&mut buf)
            .map_err(|_| err(format!("line {} is not UTF-8 text", lineno + 1)))?;
        if read == 0 {
            break;
        }
        lineno += 1;
        let line = buf.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let d = *delim.get_or_insert_with(|| {
            if line.contains(',') {
                ','
            } else if line.contains(';') {
                ';'
            } else if line.contains('\t') {
                '\t'
            } else {
                ' '
            }
        });
        if cols.is_none() {
            let first: Vec<&str> = cells(line, d).collect();
            let header = first.iter().any(|c| parse_cell(c).is_none());
            names = if header {
                first
                    .iter()
                    .map(|c| c.trim_matches('"').to_string())
                    .collect()
            } else {
                (0..first.len()).map(|i| i.to_string()).collect()
            };
            let picked: Vec<usize> = columns
                .iter()
                .map(|c| pick_column(&names, *c))
                .collect::<std::result::Result<_, _>>()
                .map_err(err)?;
            cols = Some(picked);
            if header {
                continue;
            }
        }
        // Set above on the first line; one split of the line serves every picked column.
        let picked = cols.as_deref().unwrap_or_default();
        let row: Vec<&str> = cells(line, d).collect();
        for (series, &c) in out.iter_mut().zip(picked) {
            let cell = *row
                .get(c)
                .ok_or_else(|| err(format!("line {lineno} has no column {c}")))?;
            let v = parse_cell(cell).ok_or_else(|| {
                let name = names.get(c).cloned().unwrap_or_default();
                err(format!(
                    "line {lineno}, column `{name}`: `{cell}` is not a number"
                ))
            })?;
            series.push(v);
        }
    }
    if out.iter().any(Vec::is_empty) {
        return Err(err("no data rows".into()));
    }
    Ok(out)
}

fn cells(line: &str, d: char) -> Box<dyn Iterator<Item = &str> + '_> {
    if d == ' ' {
        Box::new(line.split_whitespace())
    } else {
        Box::new(line.split(d).map(str::trim))
    }
}

/// A cell's number; NaN for a gap (empty, `nan`, `na`, `null`, `none`); `None` when it is text.
pub fn parse_cell(s: &str) -> Option<f64> {
    let s = s.trim().trim_matches('"');
    if let Ok(v) = s.parse::<f64>() {
        return Some(v);
    }
    let gap = s.is_empty()
        || ["nan", "na", "null", "none"]
            .iter()
            .any(|g| s.eq_ignore_ascii_case(g));
    gap.then_some(f64::NAN)
}

/// Which column of `names` to read: `column` by exact name, by name ignoring case, or as a
/// 0-based index; without `column`, the only column, one named `value`, or the second of two
/// when the first is a time column ([`TIME_COLUMNS`]). The error says what the columns are.
pub fn pick_column(names: &[String], column: Option<&str>) -> std::result::Result<usize, String> {
    if let Some(c) = column {
        if let Some(i) = names.iter().position(|n| n == c) {
            return Ok(i);
        }
        if let Some(i) = names.iter().position(|n| n.eq_ignore_ascii_case(c)) {
            return Ok(i);
        }
        if let Ok(i) = c.parse::<usize>() {
            if i < names.len() {
                return Ok(i);
            }
        }
        return Err(format!(
            "no column `{c}`; columns are: {}",
            names.join(", ")
        ));
    }
    if names.len() == 1 {
        return Ok(0);
    }
    if let Some(i) = names.iter().position(|n| n.eq_ignore_ascii_case("value")) {
        return Ok(i);
    }
    if names.len() == 2
        && TIME_COLUMNS
            .iter()
            .any(|t| names[0].eq_ignore_ascii_case(t))
    {
        return Ok(1);
    }
    Err(format!(
        "several columns ({}); choose one with --column",
        names.join(", ")
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read(text: &str, column: Option<&str>) -> Result<Vec<f64>> {
        read_column_from(text.as_bytes(), "t.csv", column)
    }

    #[test]
    fn delimiters_headers_and_gaps() {
        assert_eq!(read("1\n2\n3\n", None).unwrap(), vec![1.0, 2.0, 3.0]);
        assert_eq!(read("a;b\n1;2\n3;4\n", Some("b")).unwrap(), vec![2.0, 4.0]);
        assert_eq!(read("1\t2\n3\t4\n", Some("1")).unwrap(), vec![2.0, 4.0]);
        assert_eq!(
            read("# c\n 1  2\n3 4\n", Some("0")).unwrap(),
            vec![1.0, 3.0]
        );
        assert_eq!(read("time,rate\n0,1\n1,2\n", None).unwrap(), vec![1.0, 2.0]);
        let v = read("value\n1\n\"NA\"\nnull\n", None).unwrap();
        assert!(v[1].is_nan() && v[2].is_nan());
    }

    #[test]
    fn errors_name_the_line_and_column() {
        let e = read("a,b\n1,2\n3,x\n", Some("b")).unwrap_err().to_string();
        assert!(
            e.contains("line 3") && e.contains("`b`") && e.contains("`x`"),
            "{e}"
        );
        let e = read("a,b\n1,2\n", None).unwrap_err().to_string();
        assert!(e.contains("several columns (a, b)"), "{e}");
        let e = read("a,b\n1,2\n", Some("c")).unwrap_err().to_string();
        assert!(e.contains("no column `c`"), "{e}");
        let e = read("a\n", None).unwrap_err().to_string();
        assert!(e.contains("no data rows"), "{e}");
        let e = read("1,2\n3\n", Some("1")).unwrap_err().to_string();
        assert!(e.contains("line 2 has no column 1"), "{e}");
    }
}
