//! Reading a table: dialect sniffing, the time column, and one series per signal column.

use std::path::Path;

use crate::iso::{parse_iso, parse_zone};
use crate::{Backwards, Table, TableColumn, TableError, TableOptions, TimeFormat};

/// The dialect and the raw bytes, BOM stripped.
struct Source {
    bytes: Vec<u8>,
    delimiter: u8,
    decimal: u8,
}

fn load(path: &Path, opts: &TableOptions) -> Result<Source, TableError> {
    let mut bytes = std::fs::read(path).map_err(|source| TableError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    if bytes.starts_with(&[0xEF, 0xBB, 0xBF]) {
        bytes.drain(..3);
    }
    let data_lines: Vec<&[u8]> = bytes
        .split(|b| *b == b'\n')
        .filter(|l| {
            let t = l.trim_ascii();
            !t.is_empty() && !t.starts_with(b"#")
        })
        .take(21)
        .collect();
    let Some(header) = data_lines.first() else {
        return Err(TableError::Empty {
            path: path.to_path_buf(),
            what: "no header line (every line is blank or a # comment)".into(),
        });
    };
    let is_tsv = path
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("tsv"));
    let delimiter = opts.delimiter.unwrap_or_else(|| {
        if is_tsv {
            return b'\t';
        }
        let count = |c: u8| header.iter().filter(|b| **b == c).count();
        [b';', b'\t', b','] // a semicolon header wins: its cells may hold decimal commas
            .into_iter()
            .max_by_key(|c| (count(*c), *c == b';'))
            .filter(|c| count(*c) > 0)
            .unwrap_or(b',')
    });
    let decimal = opts.decimal.unwrap_or_else(|| {
        let comma_number = |cell: &[u8]| {
            let t = cell.trim_ascii();
            let t = t.strip_prefix(b"-").unwrap_or(t);
            let mut parts = t.splitn(2, |b| *b == b',');
            let (a, b) = (parts.next().unwrap_or(&[]), parts.next().unwrap_or(&[]));
            !a.is_empty() && !b.is_empty() && (a.iter().chain(b).all(u8::is_ascii_digit))
        };
        let any = delimiter != b','
            && data_lines[1..]
                .iter()
                .any(|l| l.split(|b| *b == delimiter).any(comma_number));
        if any {
            b','
        } else {
            b'.'
        }
    });
    Ok(Source {
        bytes,
        delimiter,
        decimal,
    })
}

fn reader(src: &Source) -> csv::Reader<&[u8]> {
    csv::ReaderBuilder::new()
        .delimiter(src.delimiter)
        .comment(Some(b'#'))
        .flexible(true)
        .trim(csv::Trim::All)
        .has_headers(true)
        .from_reader(&src.bytes[..])
}

/// The header of the table at `path` (dialect sniffed as [`read_table`] does).
pub fn table_header(path: &Path, opts: &TableOptions) -> Result<Vec<String>, TableError> {
    let src = load(path, opts)?;
    header_of(path, &mut reader(&src))
}

fn header_of(path: &Path, rdr: &mut csv::Reader<&[u8]>) -> Result<Vec<String>, TableError> {
    let h = rdr.headers().map_err(|source| TableError::Csv {
        path: path.to_path_buf(),
        line: 1,
        source,
    })?;
    Ok(h.iter().map(str::to_string).collect())
}

fn find(path: &Path, header: &[String], column: &str) -> Result<usize, TableError> {
    header
        .iter()
        .position(|h| h == column)
        .ok_or_else(|| TableError::NoColumn {
            path: path.to_path_buf(),
            column: column.to_string(),
            did_you_mean: header
                .iter()
                .map(|h| (strsim::jaro_winkler(h, column), h))
                .filter(|(s, _)| *s > 0.8)
                .max_by(|a, b| a.0.total_cmp(&b.0))
                .map(|(_, h)| h.clone()),
            header: header.to_vec(),
        })
}

/// A number cell; `Ok(None)` for a gap (blank, nan, NA, null).
fn number(cell: &str, decimal: u8) -> Result<Option<f64>, ()> {
    let c = cell.trim();
    if c.is_empty()
        || c.eq_ignore_ascii_case("nan")
        || c.eq_ignore_ascii_case("na")
        || c.eq_ignore_ascii_case("n/a")
        || c.eq_ignore_ascii_case("null")
    {
        return Ok(None);
    }
    let v: f64 = if decimal == b',' {
        c.replace(',', ".").parse().map_err(|_| ())?
    } else {
        c.parse().map_err(|_| ())?
    };
    Ok(v.is_finite().then_some(v))
}

fn time_ns(cell: &str, format: TimeFormat, decimal: u8, zone: Option<i64>) -> Result<i64, String> {
    let int = |scale: i64, what: &str| {
        cell.trim()
            .parse::<i64>()
            .ok()
            .and_then(|v| v.checked_mul(scale))
            .ok_or_else(|| format!("an integer count of {what}"))
    };
    match format {
        TimeFormat::Seconds => match number(cell, decimal) {
            Ok(Some(s)) if s.abs() < 9.2e9 => Ok((s * 1e9).round() as i64),
            _ => Err("seconds as a number (set time_format if the column holds another unit or an ISO-8601 date)".into()),
        },
        TimeFormat::Milliseconds => int(1_000_000, "milliseconds"),
        TimeFormat::Microseconds => int(1_000, "microseconds"),
        TimeFormat::Nanoseconds => int(1, "nanoseconds"),
        TimeFormat::Iso8601 => parse_iso(cell, zone).map_err(|e| format!("an ISO-8601 time: expected {e}")),
    }
}

/// The options' zone as seconds east, if given.
fn zone_of(path: &Path, opts: &TableOptions) -> Result<Option<i64>, TableError> {
    match &opts.zone {
        Some(z) => parse_zone(z).map(Some).ok_or_else(|| TableError::Option {
            path: path.to_path_buf(),
            what: format!("zone `{z}` is not UTC, Z or ±HH:MM (named zones like Europe/Berlin change offset with the season: convert to an offset)"),
        }),
        None => Ok(None),
    }
}

/// Where a row's time stands against the row before's.
enum Order {
    Later,
    Same,
    Backwards,
    Drop,
}

fn order(last: Option<i64>, t: i64, policy: Backwards) -> Order {
    match last {
        Some(prev) if t < prev => match policy {
            Backwards::Drop => Order::Drop,
            _ => Order::Backwards,
        },
        Some(prev) if t == prev => Order::Same,
        _ => Order::Later,
    }
}

/// The header indexes of `wanted` (every column but the time `ti` when empty).
fn column_indexes(
    path: &Path,
    header: &[String],
    ti: usize,
    wanted: &[&str],
) -> Result<Vec<usize>, TableError> {
    if wanted.is_empty() {
        return Ok((0..header.len()).filter(|&i| i != ti).collect());
    }
    wanted.iter().map(|w| find(path, header, w)).collect()
}

/// The numeric columns, and the names of those left out for a cell that is not a number.
fn split_numeric(out: Vec<TableColumn>, numeric: Vec<bool>) -> (Vec<TableColumn>, Vec<String>) {
    let mut columns = Vec::new();
    let mut skipped = Vec::new();
    for (c, ok) in out.into_iter().zip(numeric) {
        if ok {
            columns.push(c);
        } else {
            skipped.push(c.name);
        }
    }
    (columns, skipped)
}

/// What a data row's cells are read against.
struct Row<'a> {
    path: &'a Path,
    header: &'a [String],
    decimal: u8,
    /// Every column was asked for: a non-numeric one is skipped, not an error.
    all: bool,
    line: u64,
}

impl Row<'_> {
    /// Appends the row's numeric cells (at time `t`) to their columns; a blank cell is a gap.
    fn push(
        &self,
        record: &csv::StringRecord,
        cols: &[usize],
        numeric: &mut [bool],
        out: &mut [TableColumn],
        t: i64,
    ) -> Result<(), TableError> {
        for (k, &ci) in cols.iter().enumerate() {
            if !numeric[k] {
                continue;
            }
            let cell = record.get(ci).unwrap_or("");
            match number(cell, self.decimal) {
                Ok(Some(v)) => {
                    out[k].t_ns.push(t);
                    out[k].values.push(v);
                }
                Ok(None) => {}
                Err(()) if self.all => numeric[k] = false,
                Err(()) => {
                    return Err(TableError::BadNumber {
                        path: self.path.to_path_buf(),
                        line: self.line,
                        column: self.header[ci].clone(),
                        value: cell.to_string(),
                        hint: if self.decimal == b'.' && cell.contains(',') {
                            "a decimal comma? set decimal = \",\"".into()
                        } else {
                            "check the column mapping".into()
                        },
                    })
                }
            }
        }
        Ok(())
    }
}

/// Reads `wanted` columns of the table at `path` (all numeric columns but the time when
/// `wanted` is empty) into one series each.
///
/// # Errors
/// A missing column (with the header and a did-you-mean), a time or number cell that does not
/// read (file:line and column), time going backwards (unless [`Backwards::Drop`]), a table
/// without data rows.
pub fn read_table(path: &Path, opts: &TableOptions, wanted: &[&str]) -> Result<Table, TableError> {
    let zone = zone_of(path, opts)?;
    let src = load(path, opts)?;
    let mut rdr = reader(&src);
    let header = header_of(path, &mut rdr)?;
    let ti = find(path, &header, &opts.time_column)?;
    let all = wanted.is_empty();
    let cols = column_indexes(path, &header, ti, wanted)?;
    let mut out: Vec<TableColumn> = cols
        .iter()
        .map(|&i| TableColumn {
            name: header[i].clone(),
            t_ns: Vec::new(),
            values: Vec::new(),
        })
        .collect();
    let mut numeric = vec![true; cols.len()];
    let (mut rows, mut duplicate_times, mut dropped_backwards) = (0usize, 0usize, 0usize);
    let mut last: Option<i64> = None;
    let mut record = csv::StringRecord::new();
    loop {
        let more = rdr
            .read_record(&mut record)
            .map_err(|source| TableError::Csv {
                path: path.to_path_buf(),
                line: source.position().map_or(0, |p| p.line()),
                source,
            })?;
        if !more {
            break;
        }
        let line = record.position().map_or(0, |p| p.line());
        if record.iter().all(|c| c.trim().is_empty()) {
            continue;
        }
        let cell = record.get(ti).unwrap_or("");
        let t = time_ns(cell, opts.time_format, src.decimal, zone).map_err(|expected| {
            TableError::BadTime {
                path: path.to_path_buf(),
                line,
                column: opts.time_column.clone(),
                value: cell.to_string(),
                expected,
            }
        })?;
        match order(last, t, opts.backwards) {
            Order::Backwards => {
                return Err(TableError::TimeBackwards {
                    path: path.to_path_buf(),
                    line,
                    previous_ns: last.unwrap_or(t),
                    this_ns: t,
                })
            }
            Order::Drop => {
                dropped_backwards += 1;
                continue;
            }
            Order::Same => duplicate_times += 1,
            Order::Later => {}
        }
        last = Some(t);
        rows += 1;
        let row = Row {
            path,
            header: &header,
            decimal: src.decimal,
            all,
            line,
        };
        row.push(&record, &cols, &mut numeric, &mut out, t)?;
    }
    if rows == 0 {
        return Err(TableError::Empty {
            path: path.to_path_buf(),
            what: "no data rows after the header".into(),
        });
    }
    let (columns, skipped_columns) = split_numeric(out, numeric);
    Ok(Table {
        columns,
        rows,
        duplicate_times,
        dropped_backwards,
        skipped_columns,
        dialect: (src.delimiter, src.decimal),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(text: &str, name: &str) -> (tempfile::TempDir, std::path::PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        (dir, p)
    }

    #[test]
    fn signals_at_different_rates_share_a_table() {
        let (_d, p) = table(
            "t_s,gyro,temp\n0.0,1.5,20\n0.5,2.5,\n1.0,nan,21\n1.5,4,\n",
            "a.csv",
        );
        let t = read_table(
            &p,
            &TableOptions::new("t_s", TimeFormat::Seconds),
            &["gyro", "temp"],
        )
        .unwrap();
        assert_eq!(t.rows, 4);
        assert_eq!(t.columns[0].t_ns, vec![0, 500_000_000, 1_500_000_000]);
        assert_eq!(t.columns[0].values, vec![1.5, 2.5, 4.0]);
        assert_eq!(t.columns[1].t_ns, vec![0, 1_000_000_000]);
        assert_eq!(t.dialect, (b',', b'.'));
    }

    #[test]
    fn a_european_export_reads_the_same() {
        let text = "\u{feff}# exported\r\n# by a rig\r\ntime;gyro;temp\r\n0,5;1,25;20,5\r\n1,0;-2,5;21\r\n";
        let (_d, p) = table(text, "b.csv");
        let t = read_table(
            &p,
            &TableOptions::new("time", TimeFormat::Seconds),
            &["gyro", "temp"],
        )
        .unwrap();
        assert_eq!(t.dialect, (b';', b','));
        assert_eq!(t.columns[0].values, vec![1.25, -2.5]);
        assert_eq!(t.columns[0].t_ns, vec![500_000_000, 1_000_000_000]);
        assert_eq!(t.columns[1].values, vec![20.5, 21.0]);
    }

    #[test]
    fn tsv_quoted_cells_and_integer_times() {
        let (_d, p) = table("\"stamp us\"\t\"g\"\n1000\t\"3\"\n2000\t4\n", "c.tsv");
        let t = read_table(
            &p,
            &TableOptions::new("stamp us", TimeFormat::Microseconds),
            &["g"],
        )
        .unwrap();
        assert_eq!(t.columns[0].t_ns, vec![1_000_000, 2_000_000]);
        assert_eq!(t.columns[0].values, vec![3.0, 4.0]);
    }

    #[test]
    fn iso_times_need_a_zone() {
        let (_d, p) = table("when,g\n2023-05-04T17:15:41.000,1\n", "d.csv");
        let mut o = TableOptions::new("when", TimeFormat::Iso8601);
        let e = read_table(&p, &o, &["g"]).unwrap_err().to_string();
        assert!(e.contains("d.csv:2") && e.contains("zone"), "{e}");
        o.zone = Some("UTC".into());
        let t = read_table(&p, &o, &["g"]).unwrap();
        assert_eq!(t.columns[0].t_ns, vec![1_683_220_541_000_000_000]);
    }

    #[test]
    fn malformed_tables_name_file_line_and_column() {
        let o = TableOptions::new("t", TimeFormat::Seconds);
        for (text, want) in [
            (
                "t,g\n0,1\n1,x\n",
                "e.csv:3: column `g`: `x` is not a number",
            ),
            (
                "t,g\n0,1\nnow,2\n",
                "e.csv:3: column `t`: time `now` is not seconds",
            ),
            ("t,g\n0,1\n2,2\n1,3\n", "e.csv:4: time goes backwards"),
            ("t,gyro\n0,1\n", "no column `gyr`"),
            ("t,g\n", "no data rows"),
            ("# only\n", "no header"),
            ("time,g\n0,1\n", "no column `t`"),
            ("t;g\n0;abc\n", "check the column mapping"),
            ("t,g\n0,1\n1,\"2,5\"\n", "decimal comma"),
        ] {
            let (_d, p) = table(text, "e.csv");
            let wanted: &[&str] = if text.contains("gyro") {
                &["gyr"]
            } else {
                &["g"]
            };
            let e = read_table(&p, &o, wanted).unwrap_err().to_string();
            assert!(e.contains(want), "{text:?}: {e}");
        }
        let (_d, p) = table("t,gyro_x\n0,1\n", "f.csv");
        let e = read_table(&p, &o, &["gyro_y"]).unwrap_err().to_string();
        assert!(e.contains("did you mean `gyro_x`"), "{e}");
    }

    #[test]
    fn backwards_rows_can_be_dropped_and_duplicates_are_counted() {
        let (_d, p) = table("t,g\n0,1\n1,2\n1,3\n0.5,4\n2,5\n", "g.csv");
        let mut o = TableOptions::new("t", TimeFormat::Seconds);
        o.backwards = Backwards::Drop;
        let t = read_table(&p, &o, &["g"]).unwrap();
        assert_eq!(t.dropped_backwards, 1);
        assert_eq!(t.duplicate_times, 1);
        assert_eq!(t.columns[0].values, vec![1.0, 2.0, 3.0, 5.0]);
    }

    #[test]
    fn every_numeric_column_when_none_is_named() {
        let (_d, p) = table("t,g,label,temp\n0,1,a,20\n1,2,b,21\n", "h.csv");
        let t = read_table(&p, &TableOptions::new("t", TimeFormat::Seconds), &[]).unwrap();
        let names: Vec<&str> = t.columns.iter().map(|c| c.name.as_str()).collect();
        assert_eq!(names, vec!["g", "temp"]);
        assert_eq!(t.skipped_columns, vec!["label".to_string()]);
    }
}
