//! Reading kinematics tables: the simulator's `kinematics.csv` and measured reference tables
//! in the same layout.
//!
//! Format: the first line that is neither blank nor a `#` comment is the header; fields are
//! separated by `,`, or by `;` or a tab when the header uses that instead. Header names are
//! matched trimmed and case-insensitively; columns this module does not know are ignored.
//! A table needs `flexion_deg` and may have any of the five dependent motions ([`Motion`]),
//! `cycle` (a positive integer), `phase` (`flexing`/`extending`) and `converged`
//! (`true`/`false`). Aliases ([`Motion::aliases`], `flexion`) are other names only: no
//! alias changes a sign or a unit. Every value must parse and be finite: an empty field, a
//! `NaN` or an `inf` is an error naming the line and the column.

use crate::osim::storage::StorageTable;
use crate::state::Phase;
use crate::table::CsvTable;
use crate::{Error, Result, bail};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::Path;

/// The flexion column's name in `kinematics.csv`.
pub const FLEXION_COLUMN: &str = "flexion_deg";
const FLEXION_ALIASES: &[&str] = &["flexion"];

/// A dependent joint motion of passive flexion (paper §2.3.5–2.3.6), named by its
/// `kinematics.csv` column.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub enum Motion {
    #[serde(rename = "abduction_deg")]
    Abduction,
    #[serde(rename = "external_rotation_deg")]
    ExternalRotation,
    #[serde(rename = "medial_lateral_mm")]
    MedialLateral,
    #[serde(rename = "anterior_posterior_mm")]
    AnteriorPosterior,
    #[serde(rename = "superior_inferior_mm")]
    SuperiorInferior,
}

impl Motion {
    /// In `kinematics.csv` column order.
    pub const ALL: [Motion; 5] = [
        Motion::Abduction,
        Motion::ExternalRotation,
        Motion::MedialLateral,
        Motion::AnteriorPosterior,
        Motion::SuperiorInferior,
    ];

    /// The `kinematics.csv` column name.
    pub fn column(self) -> &'static str {
        match self {
            Motion::Abduction => "abduction_deg",
            Motion::ExternalRotation => "external_rotation_deg",
            Motion::MedialLateral => "medial_lateral_mm",
            Motion::AnteriorPosterior => "anterior_posterior_mm",
            Motion::SuperiorInferior => "superior_inferior_mm",
        }
    }

    /// Other accepted header names (names only: same sign, same unit).
    pub fn aliases(self) -> &'static [&'static str] {
        match self {
            Motion::Abduction => &["abduction", "ab_ad_deg"],
            Motion::ExternalRotation => &["external_rotation", "internal_external_deg"],
            Motion::MedialLateral => &["medial_lateral", "ml_mm"],
            Motion::AnteriorPosterior => &["anterior_posterior", "ap_mm"],
            Motion::SuperiorInferior => &["superior_inferior", "si_mm"],
        }
    }

    /// Its positive direction in clinical words (the sign convention of the joint coordinates
    /// in `docs/model.md`; Grood & Suntay 1983), for a legend beside an axis that names the
    /// quantity ("rotation (°)", "translation (mm)").
    pub fn label(self) -> &'static str {
        match self {
            Motion::Abduction => "abduction (valgus)",
            Motion::ExternalRotation => "external rotation",
            Motion::MedialLateral => "lateral",
            Motion::AnteriorPosterior => "anterior",
            Motion::SuperiorInferior => "superior",
        }
    }

    /// The abbreviation of the paper's Table 1.
    pub fn abbreviation(self) -> &'static str {
        match self {
            Motion::Abduction => "AA",
            Motion::ExternalRotation => "EI",
            Motion::MedialLateral => "ML",
            Motion::AnteriorPosterior => "AP",
            Motion::SuperiorInferior => "SI",
        }
    }
}

impl fmt::Display for Motion {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.column())
    }
}

/// One kinematics table, column-wise. Optional columns are `None` when the file lacks them;
/// every present column has one value per row.
#[derive(Debug, Clone, PartialEq)]
pub struct KinematicsTable {
    /// Source line (1-based) of each row, for messages.
    pub lines: Vec<usize>,
    pub flexion: Vec<f64>,
    /// Indexed like [`Motion::ALL`].
    pub motions: [Option<Vec<f64>>; 5],
    pub cycle: Option<Vec<u32>>,
    pub phase: Option<Vec<Phase>>,
    pub converged: Option<Vec<bool>>,
}

impl KinematicsTable {
    pub fn len(&self) -> usize {
        self.flexion.len()
    }

    pub fn is_empty(&self) -> bool {
        self.flexion.is_empty()
    }

    /// The values of `motion`, if the table has that column.
    pub fn motion(&self, motion: Motion) -> Option<&[f64]> {
        self.motions[motion as usize].as_deref()
    }

    /// Whether row `i` may be used: rows without a `converged` column all may.
    pub fn is_converged(&self, i: usize) -> bool {
        self.converged.as_ref().is_none_or(|c| c[i])
    }

    /// Read and parse `path`: an OpenSim `.mot` or `.sto` ([`KinematicsTable::from_storage`])
    /// by its extension, else a CSV table; errors name the file.
    pub fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let storage = path
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| e.eq_ignore_ascii_case("mot") || e.eq_ignore_ascii_case("sto"));
        if storage {
            StorageTable::parse(&text)
                .and_then(|t| Self::from_storage(&t))
                .map_err(|e| e.in_file(path))
        } else {
            Self::parse(&text).map_err(|e| e.in_file(path))
        }
    }

    /// The kinematics of an OpenSim motion (`.mot`) or storage (`.sto`) table. Columns are
    /// matched by name, a full coordinate path (`/jointset/knee/knee_flexion/value`) by its
    /// coordinate: the names [`KinematicsTable::parse`] knows, in their own units, and the
    /// angles of `kneesim osim`'s knee (`knee_flexion`, `knee_abduction`,
    /// `knee_external_rotation`, the same angles as kneesim's), in degrees or, with
    /// `inDegrees=no`, radians. Its translations (`knee_tx`, …) are H in the femoral frame, not
    /// kneesim's translations, and are not read; nor is any other column.
    pub fn from_storage(table: &StorageTable) -> Result<Self> {
        let coordinate = |label: &str| -> String {
            let label = label.strip_suffix("/value").unwrap_or(label);
            label.rsplit('/').next().unwrap_or(label).to_string()
        };
        let columns: Vec<Option<(Column, bool)>> = table
            .columns
            .iter()
            .map(|label| {
                let name = coordinate(label);
                match name.as_str() {
                    "knee_flexion" => Some((Column::Flexion, true)),
                    "knee_abduction" => Some((Column::Motion(Motion::Abduction), true)),
                    "knee_external_rotation" => {
                        Some((Column::Motion(Motion::ExternalRotation), true))
                    }
                    _ => match Column::from_name(&name) {
                        Some(c @ (Column::Flexion | Column::Motion(_))) => Some((c, false)),
                        _ => None,
                    },
                }
            })
            .collect();
        let mut seen = Vec::new();
        for (label, c) in table.columns.iter().zip(&columns) {
            if let Some((c, _)) = c {
                if seen.contains(c) {
                    bail!("column '{label}' repeats an earlier column (names or aliases)");
                }
                seen.push(*c);
            }
        }
        let Some(flexion_at) = columns
            .iter()
            .position(|c| matches!(c, Some((Column::Flexion, _))))
        else {
            bail!("no knee_flexion or {FLEXION_COLUMN} column");
        };
        let mut out = KinematicsTable {
            lines: Vec::new(),
            flexion: Vec::new(),
            motions: Motion::ALL.map(|m| seen.contains(&Column::Motion(m)).then(Vec::new)),
            cycle: None,
            phase: None,
            converged: None,
        };
        for (row, (_, values)) in table.rows.iter().enumerate() {
            let line = table.row_lines.get(row).copied().unwrap_or(row + 1);
            let value = |at: usize, angle: bool| -> Result<f64> {
                let v = values[at];
                if !v.is_finite() {
                    bail!(
                        "line {line}, column '{}': {v} is not a finite number",
                        table.columns[at]
                    );
                }
                Ok(if angle && !table.in_degrees {
                    v.to_degrees()
                } else {
                    v
                })
            };
            out.lines.push(line);
            let flexion_is_angle = matches!(columns[flexion_at], Some((_, true)));
            out.flexion.push(value(flexion_at, flexion_is_angle)?);
            for (at, c) in columns.iter().enumerate() {
                if let Some((Column::Motion(m), angle)) = c {
                    let v = value(at, *angle)?;
                    out.motions[*m as usize].as_mut().expect("present").push(v);
                }
            }
        }
        if out.is_empty() {
            bail!("no data rows after endheader");
        }
        Ok(out)
    }

    /// Parse a table from text ([`CsvTable`]: separator, quoting, comments, byte-order
    /// mark); errors name the line (and the column) but no file.
    pub fn parse(text: &str) -> Result<Self> {
        let csv = CsvTable::parse(text)?;
        let header_line = csv.header_line;
        let names: Vec<&str> = csv.header.iter().map(String::as_str).collect();
        let columns = header_columns(&names, header_line)?;
        let Some(flexion_at) = columns.iter().position(|c| *c == Some(Column::Flexion)) else {
            bail!(
                "line {header_line}: no '{FLEXION_COLUMN}' column (also accepted: {})",
                FLEXION_ALIASES.join(", ")
            );
        };
        let has = |col: Column| columns.contains(&Some(col));
        let mut table = KinematicsTable {
            lines: Vec::new(),
            flexion: Vec::new(),
            motions: Motion::ALL.map(|m| has(Column::Motion(m)).then(Vec::new)),
            cycle: has(Column::Cycle).then(Vec::new),
            phase: has(Column::Phase).then(Vec::new),
            converged: has(Column::Converged).then(Vec::new),
        };
        for row in 0..csv.len() {
            let line = csv.line(row);
            let field = |at: usize| Field {
                text: csv.text(row, at),
                line,
                column: names[at],
            };
            table.lines.push(line);
            table.flexion.push(field(flexion_at).number()?);
            for (at, col) in columns.iter().enumerate() {
                match col {
                    Some(Column::Motion(m)) => {
                        let v = field(at).number()?;
                        table.motions[*m as usize]
                            .as_mut()
                            .expect("present")
                            .push(v);
                    }
                    Some(Column::Cycle) => table
                        .cycle
                        .as_mut()
                        .expect("present")
                        .push(field(at).parse("a cycle number", |s| s.parse().ok())?),
                    Some(Column::Phase) => table.phase.as_mut().expect("present").push(
                        field(at).parse("a phase (flexing, extending or loading)", Phase::parse)?,
                    ),
                    Some(Column::Converged) => {
                        table
                            .converged
                            .as_mut()
                            .expect("present")
                            .push(field(at).parse("true or false", |s| {
                                match s.to_ascii_lowercase().as_str() {
                                    "true" => Some(true),
                                    "false" => Some(false),
                                    _ => None,
                                }
                            })?)
                    }
                    Some(Column::Flexion) | None => {}
                }
            }
        }
        if table.is_empty() {
            bail!("no data rows after the header");
        }
        Ok(table)
    }
}

/// A column this module reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Column {
    Flexion,
    Motion(Motion),
    Cycle,
    Phase,
    Converged,
}

impl Column {
    fn from_name(name: &str) -> Option<Column> {
        let name = name.to_ascii_lowercase();
        let is = |canonical: &str, aliases: &[&str]| {
            name == canonical || aliases.iter().any(|a| name == *a)
        };
        if is(FLEXION_COLUMN, FLEXION_ALIASES) {
            return Some(Column::Flexion);
        }
        if let Some(m) = Motion::ALL
            .into_iter()
            .find(|m| is(m.column(), m.aliases()))
        {
            return Some(Column::Motion(m));
        }
        match name.as_str() {
            "cycle" => Some(Column::Cycle),
            "phase" => Some(Column::Phase),
            "converged" => Some(Column::Converged),
            _ => None,
        }
    }
}

/// The known column of each header name; a column named twice (also through an alias) is an
/// error.
fn header_columns(names: &[&str], line: usize) -> Result<Vec<Option<Column>>> {
    let columns: Vec<Option<Column>> = names.iter().map(|n| Column::from_name(n)).collect();
    for (i, c) in columns.iter().enumerate() {
        if c.is_some() && columns[..i].contains(c) {
            bail!(
                "line {line}: column '{}' repeats an earlier column (names or aliases)",
                names[i]
            );
        }
    }
    Ok(columns)
}

/// One field of a data row, with where it came from.
struct Field<'a> {
    text: &'a str,
    line: usize,
    column: &'a str,
}

impl Field<'_> {
    fn parse<T>(&self, what: &str, parse: impl FnOnce(&str) -> Option<T>) -> Result<T> {
        parse(self.text).ok_or_else(|| {
            Error::invalid(format!(
                "line {}, column '{}': expected {what}, found '{}'",
                self.line, self.column, self.text
            ))
        })
    }

    /// A finite number; NaN and infinities are errors.
    fn number(&self) -> Result<f64> {
        let v: f64 = self.parse("a number", |s| s.parse().ok())?;
        if !v.is_finite() {
            bail!(
                "line {}, column '{}': {} is not a finite number",
                self.line,
                self.column,
                self.text
            );
        }
        Ok(v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An OpenSim table: `kneesim osim`'s angle names (and full coordinate paths) in radians
    /// with `inDegrees=no` become degrees; kneesim's own names keep their units; the
    /// export's translations (H in the femoral frame, not S1..S3) are not read.
    #[test]
    fn opensim_motions_give_their_angles_in_degrees() {
        let text = "kinematics\nversion=1\nnRows=2\nnColumns=5\ninDegrees=no\nendheader\n\
                    time\t/jointset/knee/knee_flexion/value\tknee_abduction\tknee_tx\tap_mm\n\
                    0\t0\t0.5\t0.01\t-2\n\
                    1\t1.5707963267948966\t-0.25\t0.02\t3.5\n";
        let table = KinematicsTable::from_storage(&StorageTable::parse(text).unwrap()).unwrap();
        assert_eq!(table.flexion, [0.0, 90.0]);
        assert_eq!(
            table.motion(Motion::Abduction).unwrap(),
            [0.5f64.to_degrees(), -0.25f64.to_degrees()]
        );
        assert_eq!(
            table.motion(Motion::AnteriorPosterior).unwrap(),
            [-2.0, 3.5]
        );
        assert!(table.motion(Motion::MedialLateral).is_none());
        assert_eq!(table.lines, [8, 9]);
        let no_flexion = text.replace("/jointset/knee/knee_flexion/value", "hip_flexion");
        let err = KinematicsTable::from_storage(&StorageTable::parse(&no_flexion).unwrap())
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("no knee_flexion or flexion_deg column"),
            "{err}"
        );
    }

    #[test]
    fn reads_a_spreadsheet_export_with_a_byte_order_mark_and_quoted_fields() {
        // "CSV UTF-8" from a spreadsheet: a BOM before the header, quoted names and a quoted
        // free-text column holding the separator.
        let text = "\u{feff}\"flexion_deg\",\"ap_mm\",\"note\"\r\n7,1.5,\"knee 1, left\"\r\n8.5,-2,\"said \"\"ok\"\"\"\r\n";
        let t = KinematicsTable::parse(text).unwrap();
        assert_eq!(t.flexion, [7.0, 8.5]);
        assert_eq!(t.motion(Motion::AnteriorPosterior), Some(&[1.5, -2.0][..]));
        assert_eq!(t.lines, [2, 3]);
    }

    #[test]
    fn reads_aliases_separators_comments_case() {
        let text = "# measured, knee 1\n\n Flexion ; AP_mm;ignored;Phase\n7;1.5;x;flexing\n# mid\n8.5;-2;y;EXTENDING\n";
        let t = KinematicsTable::parse(text).unwrap();
        assert_eq!(t.flexion, [7.0, 8.5]);
        assert_eq!(t.motion(Motion::AnteriorPosterior), Some(&[1.5, -2.0][..]));
        assert_eq!(t.motion(Motion::Abduction), None);
        assert_eq!(t.phase, Some(vec![Phase::Flexing, Phase::Extending]));
        assert_eq!(t.lines, [4, 6]);
        assert!(t.cycle.is_none() && t.is_converged(1));
        let tabbed = KinematicsTable::parse("flexion_deg\tsi_mm\n1\t2\n").unwrap();
        assert_eq!(tabbed.motion(Motion::SuperiorInferior), Some(&[2.0][..]));
    }

    #[test]
    fn errors_name_line_and_column() {
        let err = |text: &str| KinematicsTable::parse(text).unwrap_err().to_string();
        assert_eq!(
            err("abduction_deg\n1\n"),
            "line 1: no 'flexion_deg' column (also accepted: flexion)"
        );
        assert_eq!(
            err("flexion_deg,ml_mm\n1,2\n3,abc\n"),
            "line 3, column 'ml_mm': expected a number, found 'abc'"
        );
        assert_eq!(
            err("flexion_deg,ml_mm\n1,NaN\n"),
            "line 2, column 'ml_mm': NaN is not a finite number"
        );
        assert_eq!(
            err("flexion_deg,ml_mm\n1\n"),
            "line 2: 1 fields, the header has 2"
        );
        assert_eq!(
            err("flexion_deg,converged\n1,maybe\n"),
            "line 2, column 'converged': expected true or false, found 'maybe'"
        );
        assert_eq!(
            err("flexion_deg,ml_mm,medial_lateral_mm\n1,2,3\n"),
            "line 1: column 'medial_lateral_mm' repeats an earlier column (names or aliases)"
        );
        assert_eq!(err("# only\n"), "no header line (empty table)");
    }
}
