//! Measurement files as CSV, read with the `csv` crate: a header line naming the columns, then
//! one record per line (cells may be quoted; spaces around a cell are ignored). Blank lines and
//! lines starting with `#` are skipped, so files can carry notes. Rows are deserialized by
//! column name into the caller's serde types ([`Table::get`]). Every error names the file, the
//! line and, for a cell, its column number and name.

use serde::de::DeserializeOwned;

use crate::BadInput;

/// A parsed file: column names and records, each with its 1-based line number.
#[derive(Debug, Clone, PartialEq)]
pub struct Table {
    /// The file's name as the user gave it, for messages.
    pub origin: String,
    /// 1-based line of the header.
    pub header_line: usize,
    pub columns: Vec<String>,
    pub rows: Vec<Row>,
    header: csv::StringRecord,
}

/// One record.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// 1-based line in the file.
    pub line: usize,
    pub cells: csv::StringRecord,
}

/// Parses `text`; `origin` names it in errors.
pub fn parse(origin: &str, text: &str) -> Result<Table, BadInput> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    // Notes and blank lines become empty lines, which the reader skips (so a quote in a note
    // cannot open a cell). The reader counts only the lines it reads: a record's line is found
    // from its byte offset instead.
    let text: String = text
        .lines()
        .map(|l| if l.trim().is_empty() || l.trim_start().starts_with('#') { "" } else { l })
        .collect::<Vec<_>>()
        .join("\n");
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(text.as_bytes());
    let mut header: Option<(usize, csv::StringRecord)> = None;
    let mut rows = Vec::new();
    for record in reader.records() {
        let record = record.map_err(|e| {
            let line = e.position().map_or(String::new(), |p| format!(":{}", p.line()));
            BadInput(format!("{origin}{line}: {e}"))
        })?;
        let line = record.position().map_or(0, |p| line_at(&text, p.byte()));
        match &header {
            None => header = Some((line, record)),
            Some((header_line, names)) => {
                if record.len() != names.len() {
                    return Err(BadInput(format!(
                        "{origin}:{line}: {} cells, but the header (line {header_line}) has {} columns: {}",
                        record.len(),
                        names.len(),
                        names.iter().collect::<Vec<_>>().join(",")
                    )));
                }
                rows.push(Row { line, cells: record });
            }
        }
    }
    let Some((header_line, header)) = header else {
        return Err(BadInput(format!("{origin}: no header line (the file has no data)")));
    };
    let columns: Vec<String> = header.iter().map(str::to_owned).collect();
    for (i, name) in columns.iter().enumerate() {
        if name.is_empty() {
            return Err(BadInput(format!(
                "{origin}:{header_line}: column {}: empty column name in the header",
                i + 1
            )));
        }
        if columns[..i].contains(name) {
            return Err(BadInput(format!(
                "{origin}:{header_line}: column {} ({name}): named twice in the header",
                i + 1
            )));
        }
    }
    Ok(Table { origin: origin.to_owned(), header_line, columns, rows, header })
}

/// The 1-based line of the record that starts at `byte` (or after the empty lines there).
fn line_at(text: &str, byte: u64) -> usize {
    let start = usize::try_from(byte).unwrap_or(usize::MAX).min(text.len());
    let skipped = text[start..].bytes().take_while(|b| matches!(b, b'\n' | b'\r')).count();
    text[..start + skipped].matches('\n').count() + 1
}

impl Table {
    /// The index of column `name`, if the header has it.
    pub fn column(&self, name: &str) -> Option<usize> {
        self.columns.iter().position(|c| c == name)
    }

    /// The index of column `name`, or an error naming the header line and what it has.
    pub fn require(&self, name: &str) -> Result<usize, BadInput> {
        self.column(name).ok_or_else(|| {
            BadInput(format!(
                "{}:{}: missing column \"{name}\" (the header has: {})",
                self.origin,
                self.header_line,
                self.columns.join(",")
            ))
        })
    }

    /// An error about one cell: `file:line: column N (name): message`.
    pub fn cell_error(
        &self,
        row: &Row,
        column: usize,
        message: impl std::fmt::Display,
    ) -> BadInput {
        BadInput(format!(
            "{}:{}: column {} ({}): {message}",
            self.origin,
            row.line,
            column + 1,
            self.columns[column]
        ))
    }

    /// The row as `T`, its fields taken from the columns of the same names (other columns are
    /// ignored; an `Option` field may be missing or empty). A cell that is not a number where
    /// `T` wants one, and a number that is not finite (`inf`, `nan`) in any cell, is an error
    /// naming its column.
    pub fn get<T: DeserializeOwned>(&self, row: &Row) -> Result<T, BadInput> {
        if let Some((column, text)) = row
            .cells
            .iter()
            .enumerate()
            .find(|(_, c)| c.parse::<f64>().is_ok_and(|v| !v.is_finite()))
        {
            return Err(self.cell_error(row, column, format!("\"{text}\" is not a number")));
        }
        row.cells.deserialize(Some(&self.header)).map_err(|e| self.deserialize_error(row, &e))
    }

    fn deserialize_error(&self, row: &Row, e: &csv::Error) -> BadInput {
        let csv::ErrorKind::Deserialize { err, .. } = e.kind() else {
            return BadInput(format!("{}:{}: {e}", self.origin, row.line));
        };
        match err.field().and_then(|i| usize::try_from(i).ok()).filter(|&i| i < row.cells.len()) {
            Some(column) => {
                let text = &row.cells[column];
                if text.is_empty() {
                    self.cell_error(row, column, "empty cell, expected a number")
                } else {
                    self.cell_error(row, column, format!("\"{text}\" is not a number"))
                }
            }
            None => BadInput(format!("{}:{}: {err}", self.origin, row.line)),
        }
    }

    /// The cell's text, trimmed.
    pub fn text<'r>(&self, row: &'r Row, column: usize) -> &'r str {
        &row.cells[column]
    }

    /// The cell as a finite number.
    pub fn number(&self, row: &Row, column: usize) -> Result<f64, BadInput> {
        let text = self.text(row, column);
        if text.is_empty() {
            return Err(self.cell_error(row, column, "empty cell, expected a number"));
        }
        match text.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => Err(self.cell_error(row, column, format!("\"{text}\" is not a number"))),
        }
    }
}

/// Lines as a short list: `2-5, 9, 11-12`.
pub fn line_list(lines: &[usize]) -> String {
    let mut sorted = lines.to_vec();
    sorted.sort_unstable();
    sorted.dedup();
    let mut parts = Vec::new();
    let mut i = 0;
    while i < sorted.len() {
        let start = sorted[i];
        let mut end = start;
        while i + 1 < sorted.len() && sorted[i + 1] == end + 1 {
            i += 1;
            end = sorted[i];
        }
        parts.push(if end == start { start.to_string() } else { format!("{start}-{end}") });
        i += 1;
    }
    let noun = if sorted.len() == 1 { "line" } else { "lines" };
    format!("{noun} {}", parts.join(", "))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_with_comments_and_names_lines() {
        let t = parse("x.csv", "# note\nwheel, duty\n\nfl, 20\n# more\nfr,abc\n").unwrap();
        assert_eq!(t.header_line, 2);
        assert_eq!(t.columns, ["wheel", "duty"]);
        assert_eq!(t.rows.len(), 2);
        assert_eq!(t.rows[1].line, 6);
        assert_eq!(t.number(&t.rows[0], 1).unwrap(), 20.0);
        let err = t.number(&t.rows[1], 1).unwrap_err().to_string();
        assert_eq!(err, "x.csv:6: column 2 (duty): \"abc\" is not a number");
        assert_eq!(
            t.require("omega_rad_s").unwrap_err().to_string(),
            "x.csv:2: missing column \"omega_rad_s\" (the header has: wheel,duty)"
        );
        assert!(
            parse("x.csv", "a,b\n1\n").unwrap_err().to_string().starts_with("x.csv:2: 1 cells")
        );
        assert!(parse("x.csv", "a,a\n").unwrap_err().to_string().contains("named twice"));
        assert!(parse("x.csv", "# only\n").unwrap_err().to_string().contains("no header"));
        let inf = parse("x.csv", "a\ninf\n").unwrap();
        assert!(inf.number(&inf.rows[0], 0).is_err());
    }

    #[derive(Debug, PartialEq, serde::Deserialize)]
    struct Sample {
        wheel: String,
        duty: f64,
        #[serde(default)]
        note: Option<f64>,
    }

    #[test]
    fn rows_deserialize_by_column_name() {
        let t =
            parse("x.csv", "duty, extra, wheel\n\"20\", x, fl\n  # indented note\n-5,,\"rr\"\n")
                .unwrap();
        let rows: Vec<Sample> = t.rows.iter().map(|r| t.get(r).unwrap()).collect();
        assert_eq!(rows[0], Sample { wheel: "fl".into(), duty: 20.0, note: None });
        assert_eq!((rows[1].duty, t.rows[1].line), (-5.0, 4));
        let bad = parse("x.csv", "wheel,duty\nfl,\nfl,1e\nfl,nan\n").unwrap();
        let err = |i: usize| bad.get::<Sample>(&bad.rows[i]).unwrap_err().to_string();
        assert_eq!(err(0), "x.csv:2: column 2 (duty): empty cell, expected a number");
        assert_eq!(err(1), "x.csv:3: column 2 (duty): \"1e\" is not a number");
        assert_eq!(err(2), "x.csv:4: column 2 (duty): \"nan\" is not a number");
    }

    #[test]
    fn line_lists_are_compact() {
        assert_eq!(line_list(&[5, 2, 3, 4, 9, 11, 12]), "lines 2-5, 9, 11-12");
        assert_eq!(line_list(&[7]), "line 7");
    }
}
