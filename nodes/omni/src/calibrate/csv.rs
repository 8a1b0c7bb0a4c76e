//! A tiny CSV reader for measurement files: a header line naming the columns, then one record
//! per line, cells separated by commas (no quoting: every cell is a name or a number). Blank
//! lines and lines starting with `#` are skipped, so files can carry notes. Every error names
//! the file, the line and, for a cell, its column number and name.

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
}

/// One record.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// 1-based line in the file.
    pub line: usize,
    pub cells: Vec<String>,
}

/// Parses `text`; `origin` names it in errors.
pub fn parse(origin: &str, text: &str) -> Result<Table, BadInput> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut records = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'));
    let Some((header_line, header)) = records.next() else {
        return Err(BadInput(format!("{origin}: no header line (the file has no data)")));
    };
    let columns: Vec<String> = split(header).map(str::to_owned).collect();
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
    let mut rows = Vec::new();
    for (line, record) in records {
        let cells: Vec<String> = split(record).map(str::to_owned).collect();
        if cells.len() != columns.len() {
            return Err(BadInput(format!(
                "{origin}:{line}: {} cells, but the header (line {header_line}) has {} columns: {}",
                cells.len(),
                columns.len(),
                columns.join(",")
            )));
        }
        rows.push(Row { line, cells });
    }
    Ok(Table { origin: origin.to_owned(), header_line, columns, rows })
}

fn split(line: &str) -> impl Iterator<Item = &str> {
    line.split(',').map(str::trim)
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

    /// The cell's text, trimmed.
    pub fn text<'r>(&self, row: &'r Row, column: usize) -> &'r str {
        &row.cells[column]
    }

    /// The cell as a finite number.
    pub fn number(&self, row: &Row, column: usize) -> Result<f64, BadInput> {
        self.optional_number(row, column)?
            .ok_or_else(|| self.cell_error(row, column, "empty cell, expected a number"))
    }

    /// The cell as a finite number, `None` when empty.
    pub fn optional_number(&self, row: &Row, column: usize) -> Result<Option<f64>, BadInput> {
        let text = self.text(row, column);
        if text.is_empty() {
            return Ok(None);
        }
        match text.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(Some(v)),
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

    #[test]
    fn line_lists_are_compact() {
        assert_eq!(line_list(&[5, 2, 3, 4, 9, 11, 12]), "lines 2-5, 9, 11-12");
        assert_eq!(line_list(&[7]), "line 7");
    }
}
