//! OpenSim's tab-separated storage files: `.mot` (motions, e.g. coordinates) and `.sto`
//! (states, forces). The format, as OpenSim 4's `STOFileAdapter` writes and reads it: a
//! header of `key=value` lines (the first line may be the table's bare name) ending with
//! `endheader`, then a tab-separated row of column labels whose first is `time`, then one
//! row of numbers per time.

use crate::{Result, bail};

/// One storage table: a name, whether its angles are in degrees, and rows of numbers under
/// column labels (the first column, `time`, is kept apart).
#[derive(Debug, Clone, PartialEq)]
pub struct StorageTable {
    pub name: String,
    /// `inDegrees=yes`: rotational columns are in degrees (OpenSim converts them on reading).
    pub in_degrees: bool,
    /// Labels of the data columns (not `time`).
    pub columns: Vec<String>,
    /// (time, one value per column).
    pub rows: Vec<(f64, Vec<f64>)>,
    /// The 1-based line of each row in the file it was parsed from (empty when built in
    /// memory), for messages.
    pub row_lines: Vec<usize>,
}

impl StorageTable {
    /// The file's text. Numbers are written at full precision (shortest round trip).
    pub fn to_text(&self) -> String {
        let mut out = format!(
            "{}\nversion=1\nnRows={}\nnColumns={}\ninDegrees={}\nendheader\ntime",
            self.name,
            self.rows.len(),
            self.columns.len() + 1,
            if self.in_degrees { "yes" } else { "no" }
        );
        for c in &self.columns {
            out.push('\t');
            out.push_str(c);
        }
        out.push('\n');
        for (time, values) in &self.rows {
            out.push_str(&time.to_string());
            for v in values {
                out.push('\t');
                out.push_str(&(v + 0.0).to_string());
            }
            out.push('\n');
        }
        out
    }

    /// Parse a `.mot` or `.sto` text. Errors say the line.
    pub fn parse(text: &str) -> Result<Self> {
        let mut lines = text.lines().enumerate();
        let mut name = String::new();
        let mut in_degrees = false;
        let mut ended = false;
        for (i, line) in lines.by_ref() {
            let line = line.trim();
            if line.eq_ignore_ascii_case("endheader") {
                ended = true;
                break;
            }
            match line.split_once('=') {
                Some((key, value)) if key.trim() == "inDegrees" => {
                    in_degrees = match value.trim() {
                        "yes" => true,
                        "no" => false,
                        other => bail!("line {}: inDegrees={other} is not yes or no", i + 1),
                    }
                }
                Some(_) => {}
                None if i == 0 => name = line.to_string(),
                None => {}
            }
        }
        if !ended {
            bail!("no endheader line: not an OpenSim .mot/.sto file");
        }
        let Some((i, header)) = lines.by_ref().find(|(_, l)| !l.trim().is_empty()) else {
            bail!("no column labels after endheader");
        };
        let mut labels = header.split('\t').map(|s| s.trim().to_string());
        if labels.next().as_deref() != Some("time") {
            bail!("line {}: the first column label is not `time`", i + 1);
        }
        let columns: Vec<String> = labels.collect();
        let mut rows = Vec::new();
        let mut row_lines = Vec::new();
        for (i, line) in lines {
            if line.trim().is_empty() {
                continue;
            }
            let values = line
                .split(['\t', ' '])
                .filter(|s| !s.is_empty())
                .map(|s| s.parse::<f64>())
                .collect::<std::result::Result<Vec<f64>, _>>();
            let Ok(values) = values else {
                bail!("line {}: a value is not a number", i + 1);
            };
            if values.len() != columns.len() + 1 {
                bail!(
                    "line {}: {} values, the header has {} columns",
                    i + 1,
                    values.len(),
                    columns.len() + 1
                );
            }
            rows.push((values[0], values[1..].to_vec()));
            row_lines.push(i + 1);
        }
        Ok(StorageTable {
            name,
            in_degrees,
            columns,
            rows,
            row_lines,
        })
    }

    /// The index of the column labelled `label`.
    pub fn column(&self, label: &str) -> Option<usize> {
        self.columns.iter().position(|c| c == label)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_table_round_trips_to_the_last_bit() {
        let table = StorageTable {
            name: "kinematics".into(),
            in_degrees: true,
            columns: vec!["knee_flexion".into(), "knee_tx".into()],
            rows: vec![(0.0, vec![0.1 + 0.2, -1e-9]), (1.0, vec![90.0, 1.0 / 3.0])],
            row_lines: Vec::new(),
        };
        let text = table.to_text();
        assert!(text.starts_with("kinematics\nversion=1\nnRows=2\nnColumns=3\ninDegrees=yes\nendheader\ntime\tknee_flexion\tknee_tx\n"), "{text}");
        let back = StorageTable::parse(&text).unwrap();
        assert_eq!(back.row_lines, [8, 9]);
        assert_eq!(
            StorageTable {
                row_lines: Vec::new(),
                ..back
            },
            table
        );
    }

    #[test]
    fn malformed_tables_are_one_line_errors() {
        for (text, needle) in [
            ("x\nversion=1\n", "no endheader"),
            (
                "x\nendheader\nframe\ta\n",
                "line 3: the first column label is not `time`",
            ),
            (
                "x\nendheader\ntime\ta\n0\t1\t2\n",
                "line 4: 3 values, the header has 2",
            ),
            (
                "x\nendheader\ntime\ta\n0\tone\n",
                "line 4: a value is not a number",
            ),
            ("x\ninDegrees=maybe\nendheader\n", "line 2: inDegrees=maybe"),
        ] {
            let err = StorageTable::parse(text).unwrap_err().to_string();
            assert!(err.contains(needle), "{needle}: {err}");
        }
    }
}
