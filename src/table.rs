//! A small comma-separated table with a header line: what kneesim writes (`kinematics.csv`,
//! `frames.csv`, `ligaments.csv`, `contact.csv`, `loads.csv`) and reads back. Blank lines and
//! `#` comments are skipped; fields are trimmed; columns are found by name, so extra columns
//! and any column order are accepted. Errors name the line and the column.

use crate::{Result, bail};

/// A parsed table: its header and its rows of text fields, with their line numbers.
#[derive(Debug, Clone, PartialEq)]
pub struct CsvTable {
    pub header: Vec<String>,
    rows: Vec<(usize, Vec<String>)>,
}

impl CsvTable {
    /// Parse `text`; every row must have as many fields as the header.
    pub fn parse(text: &str) -> Result<Self> {
        let mut lines = text
            .lines()
            .enumerate()
            .map(|(i, l)| (i + 1, l.trim()))
            .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'));
        let Some((_, header)) = lines.next() else {
            bail!("no header line (empty table)");
        };
        let header: Vec<String> = header.split(',').map(|s| s.trim().to_string()).collect();
        let mut rows = Vec::new();
        for (line, row) in lines {
            let fields: Vec<String> = row.split(',').map(|s| s.trim().to_string()).collect();
            if fields.len() != header.len() {
                bail!(
                    "line {line}: {} fields, the header has {}",
                    fields.len(),
                    header.len()
                );
            }
            rows.push((line, fields));
        }
        Ok(CsvTable { header, rows })
    }

    pub fn len(&self) -> usize {
        self.rows.len()
    }

    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    /// The index of column `name`, or an error saying it is missing.
    pub fn column(&self, name: &str) -> Result<usize> {
        match self.header.iter().position(|h| h == name) {
            Some(c) => Ok(c),
            None => bail!("no '{name}' column"),
        }
    }

    /// Whether the table has column `name`.
    pub fn has(&self, name: &str) -> bool {
        self.header.iter().any(|h| h == name)
    }

    /// The text of row `row`, column `col`.
    pub fn text(&self, row: usize, col: usize) -> &str {
        &self.rows[row].1[col]
    }

    /// Row `row`, column `col` parsed as a finite number.
    pub fn number(&self, row: usize, col: usize) -> Result<f64> {
        let (line, fields) = &self.rows[row];
        match fields[col].parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => bail!(
                "line {line}, column '{}': '{}' is not a finite number",
                self.header[col],
                fields[col]
            ),
        }
    }

    /// Row `row`, column `col` as a number, or `None` when the field is empty.
    pub fn optional_number(&self, row: usize, col: usize) -> Result<Option<f64>> {
        if self.rows[row].1[col].is_empty() {
            Ok(None)
        } else {
            self.number(row, col).map(Some)
        }
    }

    /// Row `row`, column `col` parsed with `parse`, which names what it expects.
    pub fn parsed<T>(
        &self,
        row: usize,
        col: usize,
        expected: &str,
        parse: impl FnOnce(&str) -> Option<T>,
    ) -> Result<T> {
        let (line, fields) = &self.rows[row];
        match parse(&fields[col]) {
            Some(v) => Ok(v),
            None => bail!(
                "line {line}, column '{}': '{}' is not {expected}",
                self.header[col],
                fields[col]
            ),
        }
    }

    /// Row `row`, column `col` as a non-negative integer.
    pub fn integer(&self, row: usize, col: usize) -> Result<u64> {
        self.parsed(row, col, "a non-negative integer", |s| s.parse().ok())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn columns_by_name_and_errors_name_line_and_column() {
        let t = CsvTable::parse("# comment\nstep, a_mm ,b\n0,1.5,\n\n1,-2e-3,x\n").unwrap();
        assert_eq!(t.len(), 2);
        let a = t.column("a_mm").unwrap();
        assert_eq!(t.number(1, a).unwrap(), -0.002);
        assert_eq!(t.integer(1, t.column("step").unwrap()).unwrap(), 1);
        assert_eq!(t.optional_number(0, 2).unwrap(), None);
        let err = t.number(1, 2).unwrap_err().to_string();
        assert_eq!(err, "line 5, column 'b': 'x' is not a finite number");
        assert!(t.column("c").unwrap_err().to_string().contains("'c'"));
        let err = CsvTable::parse("a,b\n1\n").unwrap_err().to_string();
        assert_eq!(err, "line 2: 1 fields, the header has 2");
        assert!(CsvTable::parse("\n# only\n").is_err());
        let nan = CsvTable::parse("a\nNaN\n").unwrap();
        assert!(nan.number(0, 0).is_err());
    }
}
