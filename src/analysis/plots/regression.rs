//! Figure 7: per motion, the reference against the simulation at the paired flexion angles,
//! with the fitted line y = b0 + b1·x of each flexion range (paper Eq. 5, y the reference, x the
//! simulation) and the identity line y = x of perfect agreement (paper §3, Figure 7 b–f).

use super::{FigureSpec, Layer, LegendEntry, PanelSpec, Rgb, Stroke, kinematics, padded_range};
use crate::analysis::validate::{Pairing, ValidationRow};

pub const NAME: &str = "figure7_regression";
pub const SIZE_PX: (u32, u32) = (1500, 1000);

pub const SAMPLES: Rgb = (0, 80, 200);
pub const IDENTITY: Rgb = (120, 120, 120);
/// The fitted line of the first, second, … flexion range.
pub const FITS: [Rgb; 4] = [(205, 25, 25), (130, 40, 170), (20, 140, 60), (230, 120, 0)];

/// Figure 7 of the paired samples and the table's rows (one per motion × range).
pub fn figure(pairing: &Pairing, rows: &[ValidationRow]) -> FigureSpec {
    let mut panels = Vec::new();
    let mut ranges = Vec::new();
    for (k, &motion) in pairing.motions.iter().enumerate() {
        let x = &pairing.simulated[k];
        let y = &pairing.reference[k];
        // One square range for both axes, so that the identity line is the diagonal.
        let range = padded_range(x.iter().chain(y).copied());
        let mut layers = vec![
            Layer::Line {
                points: vec![(range.0, range.0), (range.1, range.1)],
                colour: IDENTITY,
                stroke: Stroke::Dashed,
            },
            Layer::Points {
                points: x.iter().copied().zip(y.iter().copied()).collect(),
                colour: SAMPLES,
            },
        ];
        let mut notes = Vec::new();
        for row in rows.iter().filter(|r| r.motion == motion) {
            if !ranges.contains(&row.range) {
                ranges.push(row.range);
            }
            let colour = FITS[ranges
                .iter()
                .position(|q| *q == row.range)
                .expect("pushed above")
                % FITS.len()];
            match (row.slope, row.intercept) {
                (Some(b1), Some(b0)) => {
                    // The fit over the x extent of this range's samples.
                    let (lo, hi) = (0..x.len())
                        .filter(|&i| row.range.contains(pairing.flexion[i]))
                        .map(|i| x[i])
                        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                            (lo.min(v), hi.max(v))
                        });
                    layers.push(Layer::Line {
                        points: vec![(lo, b0 + b1 * lo), (hi, b0 + b1 * hi)],
                        colour,
                        stroke: Stroke::Solid,
                    });
                    notes.push(format!(
                        "{}°: slope {:.3}, r² {:.3}, RMSE {:.3}, n {}",
                        row.range,
                        b1,
                        row.r2.unwrap_or(f64::NAN),
                        row.rmse.unwrap_or(f64::NAN),
                        row.n
                    ));
                }
                _ => notes.push(format!(
                    "{}°: {}",
                    row.range,
                    row.note.as_deref().unwrap_or("no fit")
                )),
            }
        }
        let column = motion.column();
        panels.push(PanelSpec {
            title: kinematics::title(motion).to_string(),
            x_label: format!("simulated {column}"),
            y_label: format!("reference {column}"),
            x_range: range,
            y_range: range,
            layers,
            notes,
            legend: Vec::new(),
        });
    }
    let mut key = vec![
        LegendEntry {
            label: "paired samples".into(),
            colour: SAMPLES,
            stroke: None,
        },
        LegendEntry {
            label: "identity y = x".into(),
            colour: IDENTITY,
            stroke: Some(Stroke::Dashed),
        },
    ];
    for (i, range) in ranges.iter().enumerate() {
        key.push(LegendEntry {
            label: format!("fit y = b0 + b1·x, {range}°"),
            colour: FITS[i % FITS.len()],
            stroke: Some(Stroke::Solid),
        });
    }
    FigureSpec {
        name: NAME,
        title: "Reference against simulation per motion (Eq. 5)".into(),
        size_px: SIZE_PX,
        grid: (2, 3),
        panels,
        key,
        key_notes: vec![
            "y: reference, x: simulation,".into(),
            "paired at the same flexion".into(),
            "RMSE = √(SSE/(n − 2)) of the fit".into(),
        ],
    }
}
