//! Validation statistics (paper §2.3.6, Eq. 5): pairing of reference and simulated
//! kinematics, the regression numbers against closed forms and an independent implementation,
//! degenerate inputs, and the CSV/JSON outputs.

use kneesim::analysis::kinematics_csv::{KinematicsTable, Motion};
use kneesim::analysis::regression::{regress, two_sided_p};
use kneesim::analysis::validate::pair;
use kneesim::analysis::{CSV_HEADER, FlexionRange, ValidationReport, ValidationRow, validate};
use nalgebra::{DMatrix, DVector};
use std::path::PathBuf;
use tempfile::TempDir;

/// One simulated step: its cycle, phase, flexion, the five motions and whether it converged.
struct Step {
    cycle: u32,
    phase: &'static str,
    flexion: f64,
    motions: [f64; 5],
    converged: bool,
}

fn step(flexion: f64, motions: [f64; 5]) -> Step {
    Step {
        cycle: 1,
        phase: "flexing",
        flexion,
        motions,
        converged: true,
    }
}

/// A `kinematics.csv` as the simulator writes it (all columns).
fn sim_csv(steps: &[Step]) -> String {
    let mut s = String::from(
        "step,cycle,phase,flexion_deg,abduction_deg,external_rotation_deg,medial_lateral_mm,\
         anterior_posterior_mm,superior_inferior_mm,q1_mm,q2_mm,q3_mm,converged,iterations,\
         residual_force_n,residual_moment_nmm\n",
    );
    for (i, st) in steps.iter().enumerate() {
        let m = st.motions;
        s += &format!(
            "{i},{},{},{},{},{},{},{},{},0,0,0,{},3,0.001,0.01\n",
            st.cycle, st.phase, st.flexion, m[0], m[1], m[2], m[3], m[4], st.converged
        );
    }
    s
}

/// A reference table with a flexion column and the given motion columns.
fn ref_csv(columns: &[&str], rows: &[Vec<f64>]) -> String {
    let mut s = format!("flexion_deg,{}\n", columns.join(","));
    for r in rows {
        let r: Vec<String> = r.iter().map(f64::to_string).collect();
        s += &(r.join(",") + "\n");
    }
    s
}

struct Files {
    dir: TempDir,
}

impl Files {
    fn new() -> Self {
        Files {
            dir: tempfile::tempdir().unwrap(),
        }
    }

    fn write(&self, name: &str, text: &str) -> PathBuf {
        let p = self.dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p
    }
}

/// Simulated motions at flexion `f`: smooth, distinct per motion, nonlinear.
fn smooth(f: f64) -> [f64; 5] {
    let r = f.to_radians();
    [
        2.0 * r.sin(),
        -10.0 * r + 1.0,
        1.5 * r.cos(),
        -0.2 * f + 0.001 * f * f,
        -3.0 * r * r,
    ]
}

fn row(report: &ValidationReport, motion: Motion, range: &str) -> ValidationRow {
    let range: FlexionRange = range.parse().unwrap();
    report
        .rows
        .iter()
        .find(|r| r.motion == motion && r.range == range)
        .unwrap_or_else(|| panic!("no row {motion} {range}"))
        .clone()
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * (1.0 + b.abs())
}

#[test]
fn perfect_agreement_gives_identity_fit() {
    let files = Files::new();
    let steps: Vec<Step> = (0..=22)
        .map(|k| step(5.0 * k as f64, smooth(5.0 * k as f64)))
        .collect();
    let sim = files.write("kinematics.csv", &sim_csv(&steps));
    let names: Vec<&str> = Motion::ALL.iter().map(|m| m.column()).collect();
    let rows: Vec<Vec<f64>> = (2..=22)
        .map(|k| {
            let f = 5.0 * k as f64;
            [vec![f], smooth(f).to_vec()].concat()
        })
        .collect();
    let reference = files.write("ref.csv", &ref_csv(&names, &rows));
    let report = validate(&reference, &sim, &[]).unwrap();
    assert_eq!(report.rows.len(), 5);
    assert_eq!(report.pairing.paired, 21);
    for r in &report.rows {
        assert_eq!(
            r.range.to_string(),
            "10:110",
            "default range is the paired overlap"
        );
        assert_eq!(r.n, 21);
        assert!(close(r.slope.unwrap(), 1.0, 1e-12), "{r:?}");
        assert!(r.intercept.unwrap().abs() < 1e-12, "{r:?}");
        assert!(close(r.r2.unwrap(), 1.0, 1e-12) && close(r.pearson_r.unwrap(), 1.0, 1e-12));
        assert!(r.rmse.unwrap() < 1e-12 && r.rmse_direct.unwrap() < 1e-12);
        assert!(r.p_value.unwrap() < 1e-12);
        assert_eq!(r.note, None);
    }
}

/// x = 1..5, y = 2x + 1 + e with e = (1, −2, 0, 2, −1) orthogonal to 1 and x, so by hand:
/// b1 = 2, b0 = 1, SSE = 10, Sxx = 10, Syy = 50, R² = 0.8, adj R² = 1 − 0.2·4/3 = 11/15,
/// RMSE = √(10/3), SE(b1) = √(1/3), t = 2√3, r = 2/√5; with 3 dof the t CDF is closed-form,
/// p = 1 − (2/π)(t/√3/(1 + t²/3) + atan(t/√3)) = 1 − (2/π)(0.4 + atan 2).
/// Direct: y − x = (3, 1, 4, 7, 5), bias 4, RMS √20.
#[test]
fn closed_form_small_dataset() {
    let x = [1.0, 2.0, 3.0, 4.0, 5.0];
    let e = [1.0, -2.0, 0.0, 2.0, -1.0];
    let y: Vec<f64> = x.iter().zip(e).map(|(x, e)| 2.0 * x + 1.0 + e).collect();
    let r = regress(&x, &y).unwrap();
    let p = 1.0 - 2.0 / std::f64::consts::PI * (0.4 + 2.0_f64.atan());
    let expect = [
        (r.slope, 2.0),
        (r.intercept, 1.0),
        (r.rmse, (10.0_f64 / 3.0).sqrt()),
        (r.r2, 0.8),
        (r.adjusted_r2, 11.0 / 15.0),
        (r.slope_se, (1.0_f64 / 3.0).sqrt()),
        (r.t, 2.0 * 3.0_f64.sqrt()),
        (r.pearson_r, 2.0 / 5.0_f64.sqrt()),
        (r.p_value, p),
    ];
    for (i, (got, want)) in expect.into_iter().enumerate() {
        assert!(close(got, want, 1e-12), "quantity {i}: {got} vs {want}");
    }
    assert!(close(p, 0.040519, 1e-4), "p = {p}");

    // The same numbers through files: simulated steps at 10·x°, reference at those steps.
    let files = Files::new();
    let steps: Vec<Step> = (0..=6)
        .map(|k| step(10.0 * k as f64, [k as f64, 0.0, 0.0, 0.0, 0.0]))
        .collect();
    let sim = files.write("sim.csv", &sim_csv(&steps));
    let rows: Vec<Vec<f64>> = (0..5).map(|i| vec![10.0 * x[i], y[i]]).collect();
    let reference = files.write("ref.csv", &ref_csv(&["abduction_deg"], &rows));
    let report = validate(&reference, &sim, &[]).unwrap();
    assert_eq!(
        report.rows.len(),
        1,
        "only the reference's motions are compared"
    );
    let row = &report.rows[0];
    assert_eq!((row.motion, row.n), (Motion::Abduction, 5));
    assert!(close(row.adjusted_r2.unwrap(), 11.0 / 15.0, 1e-12));
    assert!(close(row.p_value.unwrap(), p, 1e-12));
    assert!(close(row.bias.unwrap(), 4.0, 1e-12));
    assert!(close(row.rmse_direct.unwrap(), 20.0_f64.sqrt(), 1e-12));
}

/// Two-sided p of Student's t, independently: with s = √ν·tan θ the t kernel
/// (1 + s²/ν)^(−(ν+1)/2) ds becomes √ν·cos^(ν−1)θ dθ, so
/// p = ∫_{θ0}^{π/2} cos^(ν−1) / ∫_0^{π/2} cos^(ν−1), θ0 = atan(|t|/√ν) (composite Simpson).
fn p_by_quadrature(t: f64, dof: f64) -> f64 {
    let simpson = |a: f64, b: f64| {
        let n = 20_000;
        let h = (b - a) / n as f64;
        let f = |th: f64| th.cos().powf(dof - 1.0);
        let inner: f64 = (1..n)
            .map(|i| f(a + i as f64 * h) * if i % 2 == 1 { 4.0 } else { 2.0 })
            .sum();
        (f(a) + f(b) + inner) * h / 3.0
    };
    let half_pi = std::f64::consts::FRAC_PI_2;
    simpson((t.abs() / dof.sqrt()).atan(), half_pi) / simpson(0.0, half_pi)
}

#[test]
fn t_distribution_matches_tables_and_quadrature() {
    // Two-sided 5 % critical values (e.g. NIST/SEMATECH e-Handbook §1.3.6.7.2).
    for (t, dof) in [(12.706, 1.0), (2.776, 4.0), (2.228, 10.0)] {
        assert!(
            (two_sided_p(t, dof) - 0.05).abs() < 1e-4,
            "t = {t}, ν = {dof}"
        );
        assert!(
            (p_by_quadrature(t, dof) - 0.05).abs() < 1e-4,
            "checker: t = {t}, ν = {dof}"
        );
    }
    for (t, dof) in [(0.7, 3.0), (1.9, 7.0), (3.3, 18.0), (5.0, 40.0)] {
        let (a, b) = (two_sided_p(t, dof), p_by_quadrature(t, dof));
        assert!(close(a, b, 1e-8), "t = {t}, ν = {dof}: {a} vs {b}");
    }
}

#[test]
fn noisy_set_matches_normal_equations() {
    // Deterministic noise (a 64-bit LCG, Knuth's MMIX constants), uniform in [−1.5, 1.5).
    let mut state: u64 = 42;
    let mut noise = || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64 * 3.0 - 1.5
    };
    let x: Vec<f64> = (0..14).map(|i| 0.5 * i as f64 - 2.0).collect();
    let y: Vec<f64> = x.iter().map(|x| 0.3 + 0.25 * x + noise()).collect();
    let r = regress(&x, &y).unwrap();

    // Independent: β = (XᵀX)⁻¹Xᵀy with X = [1 x]; Cov(β) = MSE·(XᵀX)⁻¹.
    let n = x.len();
    let design = DMatrix::from_fn(n, 2, |i, j| if j == 0 { 1.0 } else { x[i] });
    let yv = DVector::from_column_slice(&y);
    let xtx_inv = (design.transpose() * &design).try_inverse().unwrap();
    let beta = &xtx_inv * design.transpose() * &yv;
    let resid = &yv - &design * &beta;
    let sse = resid.norm_squared();
    let ybar = yv.mean();
    let sst: f64 = y.iter().map(|v| (v - ybar).powi(2)).sum();
    let mse = sse / (n - 2) as f64;
    let se_b1 = (mse * xtx_inv[(1, 1)]).sqrt();
    let t = beta[1] / se_b1;
    let r2 = 1.0 - sse / sst;
    let p = p_by_quadrature(t, (n - 2) as f64);
    assert!(
        p > 1e-4 && p < 0.5,
        "the set should be noisy but not hopeless: p = {p}"
    );
    let pairs = [
        (r.intercept, beta[0]),
        (r.slope, beta[1]),
        (r.rmse, mse.sqrt()),
        (r.r2, r2),
        (
            r.adjusted_r2,
            1.0 - (1.0 - r2) * (n - 1) as f64 / (n - 2) as f64,
        ),
        (r.pearson_r, beta[1].signum() * r2.sqrt()),
        (r.slope_se, se_b1),
        (r.t, t),
        (r.p_value, p),
    ];
    for (i, (got, want)) in pairs.into_iter().enumerate() {
        assert!(close(got, want, 1e-8), "quantity {i}: {got} vs {want}");
    }
}

#[test]
fn pairing_interpolates_drops_and_counts() {
    let files = Files::new();
    // Motion = 10·flexion + k on steps every 10°, except a non-converged wild step at 20°.
    let mut steps: Vec<Step> = (0..=9)
        .map(|k| {
            let f = 10.0 * k as f64;
            step(f, [10.0 * f, 10.0 * f + 1.0, 2.0, 3.0, 4.0])
        })
        .collect();
    steps[2].motions = [1e6; 5];
    steps[2].converged = false;
    let sim = files.write("sim.csv", &sim_csv(&steps));
    let sim_t = KinematicsTable::read(&sim).unwrap();
    let rows = vec![
        vec![-3.0, 0.0, 0.0],
        vec![5.0, 0.0, 0.0],
        vec![12.5, 0.0, 0.0],
        vec![20.0, 0.0, 0.0],
        vec![37.0, 0.0, 0.0],
        vec![90.0, 0.0, 0.0],
        vec![120.0, 0.0, 0.0],
    ];
    let reference = files.write(
        "ref.csv",
        &ref_csv(&["ab_ad_deg", "Internal_External_deg"], &rows),
    );
    let ref_t = KinematicsTable::read(&reference).unwrap();
    let p = pair(&reference, &ref_t, &sim, &sim_t).unwrap();
    assert_eq!(p.motions, [Motion::Abduction, Motion::ExternalRotation]);
    assert_eq!(p.flexion, [5.0, 12.5, 20.0, 37.0, 90.0]);
    // Linear in flexion between the bracketing converged steps; 20° is bridged from 10° to 30°.
    let want = [50.0, 125.0, 200.0, 370.0, 900.0];
    for (got, want) in p.simulated[0].iter().zip(want) {
        assert!(close(*got, want, 1e-12), "{got} vs {want}");
    }
    assert!(close(p.simulated[1][1], 126.0, 1e-12));
    let c = p.counts;
    assert_eq!(
        (c.reference_samples, c.paired, c.outside_simulated_range),
        (7, 5, 2)
    );
    assert_eq!((c.simulated_rows, c.non_converged_excluded), (10, 1));
    assert_eq!(c.without_simulated_run, 0);
}

/// A 2-cycle flex–extend simulation, each run offset by 100·run so the run used is visible.
fn two_cycle_steps() -> Vec<Step> {
    let mut steps = Vec::new();
    for (run, (cycle, phase)) in [
        (1, "flexing"),
        (1, "extending"),
        (2, "flexing"),
        (2, "extending"),
    ]
    .into_iter()
    .enumerate()
    {
        for k in 0..=9 {
            let f = if phase == "flexing" {
                10.0 * k as f64
            } else {
                90.0 - 10.0 * k as f64
            };
            let v = 100.0 * run as f64 + f;
            steps.push(Step {
                cycle,
                phase,
                flexion: f,
                motions: [v; 5],
                converged: true,
            });
        }
    }
    steps
}

#[test]
fn cycle_and_phase_pick_the_matching_run() {
    let files = Files::new();
    let sim = files.write("sim.csv", &sim_csv(&two_cycle_steps()));
    let sim_t = KinematicsTable::read(&sim).unwrap();
    let paired = |name: &str, text: &str| {
        let reference = files.write(name, text);
        let ref_t = KinematicsTable::read(&reference).unwrap();
        pair(&reference, &ref_t, &sim, &sim_t).map(|p| (p.simulated[0].clone(), p.counts))
    };
    // Both cycle and phase: each sample finds its own run.
    let (x, c) = paired(
        "both.csv",
        "cycle;phase;flexion;ml_mm\n1;flexing;45;0\n1;extending;45;0\n2;flexing;45;0\n2;extending;45;0\n3;flexing;45;0\n",
    )
    .unwrap();
    assert_eq!(x, [45.0, 145.0, 245.0, 345.0]);
    assert_eq!(c.without_simulated_run, 1, "cycle 3 is not simulated");
    // Neither: the first flexing run (cycle 1).
    let (x, _) = paired("neither.csv", "flexion_deg,ml_mm\n45,0\n85,0\n").unwrap();
    assert_eq!(x, [45.0, 85.0]);
    // Phase only: the first cycle's run of that phase.
    let (x, _) = paired(
        "phase.csv",
        "phase,flexion_deg,ml_mm\nextending,45,0\nflexing,45,0\n",
    )
    .unwrap();
    assert_eq!(x, [145.0, 45.0]);
    // Cycle only: that cycle's flexing run.
    let (x, _) = paired("cycle.csv", "cycle,flexion_deg,ml_mm\n2,45,0\n").unwrap();
    assert_eq!(x, [245.0]);

    // A simulation without cycle and phase columns: its first monotone-increasing run.
    let bare: String = sim_csv(&two_cycle_steps())
        .lines()
        .map(|l| {
            l.split(',')
                .enumerate()
                .filter(|(i, _)| *i != 1 && *i != 2)
                .map(|(_, f)| f)
                .collect::<Vec<_>>()
                .join(",")
                + "\n"
        })
        .collect();
    let bare_sim = files.write("bare.csv", &bare);
    let bare_t = KinematicsTable::read(&bare_sim).unwrap();
    let reference = files.write(
        "r.csv",
        "cycle,phase,flexion_deg,ml_mm\n2,extending,45,0\n2,extending,90,0\n",
    );
    let ref_t = KinematicsTable::read(&reference).unwrap();
    let p = pair(&reference, &ref_t, &bare_sim, &bare_t).unwrap();
    assert_eq!(p.simulated[0], [45.0, 90.0]);
}

#[test]
fn ranges_filter_inclusively() {
    let files = Files::new();
    let steps: Vec<Step> = (0..=12)
        .map(|k| step(10.0 * k as f64, smooth(10.0 * k as f64)))
        .collect();
    let sim = files.write("sim.csv", &sim_csv(&steps));
    let rows: Vec<Vec<f64>> = [5.0, 7.0, 8.0, 50.0, 90.0, 95.0, 112.0, 115.0]
        .iter()
        .map(|&f| vec![f, smooth(f)[3] + 0.1 * f.sin()])
        .collect();
    let reference = files.write("ref.csv", &ref_csv(&["AP_MM"], &rows));
    let ranges: Vec<FlexionRange> = ["7:90", "7:112"]
        .iter()
        .map(|r| r.parse().unwrap())
        .collect();
    let report = validate(&reference, &sim, &ranges).unwrap();
    assert_eq!(report.rows.len(), 2);
    assert_eq!(row(&report, Motion::AnteriorPosterior, "7:90").n, 4);
    assert_eq!(row(&report, Motion::AnteriorPosterior, "7:112").n, 6);
    let whole = validate(&reference, &sim, &[]).unwrap();
    assert_eq!(
        (whole.rows[0].n, whole.rows[0].range.to_string()),
        (8, "5:115".to_string())
    );

    assert_eq!(
        "7.5:90".parse::<FlexionRange>().unwrap().to_string(),
        "7.5:90"
    );
    for bad in ["90:7", "7", "a:b", "7:NaN"] {
        let e = bad.parse::<FlexionRange>().unwrap_err().to_string();
        assert!(e.contains(bad) && e.contains("A:B"), "{e}");
    }
}

#[test]
fn degenerate_rows_say_why_instead_of_nan() {
    let files = Files::new();
    let steps: Vec<Step> = (0..=10)
        .map(|k| step(10.0 * k as f64, smooth(10.0 * k as f64)))
        .collect();
    let sim = files.write("sim.csv", &sim_csv(&steps));
    let rows: Vec<Vec<f64>> = (1..=9)
        .map(|k| vec![10.0 * k as f64, 0.25, smooth(10.0 * k as f64)[2]])
        .collect();
    let reference = files.write("ref.csv", &ref_csv(&["si_mm", "ml_mm"], &rows));
    let ranges: Vec<FlexionRange> = ["10:20", "10:90", "200:300"]
        .iter()
        .map(|r| r.parse().unwrap())
        .collect();
    let report = validate(&reference, &sim, &ranges).unwrap();

    let few = row(&report, Motion::MedialLateral, "10:20");
    assert_eq!(few.n, 2);
    assert_eq!(few.note.as_deref(), Some("n = 2: too few samples (need 3)"));
    assert_eq!((few.slope, few.p_value), (None, None));
    assert!(
        few.rmse_direct.unwrap() < 1e-12,
        "direct measures need no fit"
    );
    let flat = row(&report, Motion::SuperiorInferior, "10:90");
    assert_eq!(flat.note.as_deref(), Some("zero variance in the reference"));
    let none = row(&report, Motion::SuperiorInferior, "200:300");
    assert_eq!((none.n, none.rmse_direct, none.bias), (0, None, None));

    let table = report.table();
    assert!(
        table
            .split_whitespace()
            .all(|w| !["nan", "inf", "-inf"].contains(&w.to_lowercase().as_str())),
        "{table}"
    );
    assert!(table.contains("n = 2: too few samples") && table.contains("zero variance"));
    let csv = report.csv();
    assert!(!csv.to_lowercase().contains("nan"));
    assert!(
        csv.contains("\nmedial_lateral_mm,10:20,2,,,,,,,,0,0\n"),
        "{csv}"
    );

    // Zero variance in the simulation.
    let flat_steps: Vec<Step> = (0..=10).map(|k| step(10.0 * k as f64, [0.1; 5])).collect();
    let flat_sim = files.write("flat.csv", &sim_csv(&flat_steps));
    let r = validate(&reference, &flat_sim, &[]).unwrap();
    assert_eq!(
        row(&r, Motion::MedialLateral, "10:90").note.as_deref(),
        Some("zero variance in the simulation")
    );
}

#[test]
fn bad_inputs_are_one_line_errors_naming_file_line_column() {
    let files = Files::new();
    let steps: Vec<Step> = (0..=10)
        .map(|k| step(10.0 * k as f64, smooth(10.0 * k as f64)))
        .collect();
    let sim = files.write("sim.csv", &sim_csv(&steps));
    let err = |name: &str, text: &str| {
        let reference = files.write(name, text);
        let e = validate(&reference, &sim, &[]).unwrap_err().to_string();
        assert!(!e.contains('\n'), "one line: {e}");
        (reference, e)
    };
    let (p, e) = err("nan.csv", "# knee\nflexion_deg,ml_mm\n10,1\n20,NaN\n");
    assert_eq!(
        e,
        format!(
            "{}: line 4, column 'ml_mm': NaN is not a finite number",
            p.display()
        )
    );
    let (p, e) = err("text.csv", "flexion_deg,ml_mm\n10,1\n2o,2\n");
    assert_eq!(
        e,
        format!(
            "{}: line 3, column 'flexion_deg': expected a number, found '2o'",
            p.display()
        )
    );
    let (p, e) = err("noflex.csv", "knee_angle,ml_mm\n10,1\n");
    assert_eq!(
        e,
        format!(
            "{}: line 1: no 'flexion_deg' column (also accepted: flexion)",
            p.display()
        )
    );
    let (p, e) = err("nomotion.csv", "flexion_deg,other\n10,1\n");
    assert!(
        e.starts_with(&format!("{}: no motion column", p.display())),
        "{e}"
    );
    let (p, e) = err("far.csv", "flexion_deg,ml_mm\n150,1\n160,2\n");
    assert!(
        e.contains(&p.display().to_string()) && e.contains(&sim.display().to_string()),
        "{e}"
    );
    assert!(e.starts_with("no overlap in flexion_deg"), "{e}");
    // A simulated phase whose flexion turns back cannot be interpolated in flexion.
    let mut back = steps;
    back[3].flexion = 15.0;
    let back_sim = files.write("back.csv", &sim_csv(&back));
    let reference = files.write("ok.csv", "flexion_deg,ml_mm\n10,1\n");
    let e = validate(&reference, &back_sim, &[])
        .unwrap_err()
        .to_string();
    assert_eq!(
        e,
        format!(
            "{}: line 5: flexion turns back within one phase; cannot interpolate",
            back_sim.display()
        )
    );
    let missing = files.dir.path().join("missing.csv");
    let e = validate(&missing, &sim, &[]).unwrap_err().to_string();
    assert!(e.starts_with(&missing.display().to_string()), "{e}");
}

fn noisy_report(files: &Files) -> ValidationReport {
    let steps: Vec<Step> = (0..=12)
        .map(|k| step(10.0 * k as f64, smooth(10.0 * k as f64)))
        .collect();
    let sim = files.write("sim.csv", &sim_csv(&steps));
    let names: Vec<&str> = Motion::ALL.iter().map(|m| m.column()).collect();
    let rows: Vec<Vec<f64>> = (0..40)
        .map(|i| {
            let f = 7.0 + 2.7 * i as f64;
            let m = smooth(f).map(|v| 1.05 * v + 0.2 + 0.05 * (3.7 * f).sin());
            [vec![f], m.to_vec()].concat()
        })
        .collect();
    let reference = files.write("ref.csv", &ref_csv(&names, &rows));
    let ranges: Vec<FlexionRange> = ["7:90", "7:112", "7:8"]
        .iter()
        .map(|r| r.parse().unwrap())
        .collect();
    validate(&reference, &sim, &ranges).unwrap()
}

#[test]
fn csv_has_the_documented_header_and_full_precision() {
    let files = Files::new();
    let report = noisy_report(&files);
    let out = files.dir.path().join("validation.csv");
    report.write_csv(&out).unwrap();
    let text = std::fs::read_to_string(&out).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next().unwrap(),
        "motion,range,n,slope,intercept,rmse,r2,adjusted_r2,pearson_r,p_value,rmse_direct,bias"
    );
    assert_eq!(CSV_HEADER, text.lines().next().unwrap());
    let body: Vec<&str> = lines.collect();
    assert_eq!(body.len(), report.rows.len());
    assert_eq!(body.len(), 15);
    for (line, row) in body.iter().zip(&report.rows) {
        let f: Vec<&str> = line.split(',').collect();
        assert_eq!(f.len(), 12);
        assert_eq!(
            (f[0], f[1]),
            (row.motion.column(), row.range.to_string().as_str())
        );
        assert_eq!(f[2].parse::<usize>().unwrap(), row.n);
        let parsed = |s: &str| (!s.is_empty()).then(|| s.parse::<f64>().unwrap());
        // Round-trip exactly: full precision.
        assert_eq!(parsed(f[3]), row.slope);
        assert_eq!(parsed(f[9]), row.p_value);
        assert_eq!(parsed(f[11]), row.bias);
    }
    let ap = row(&report, Motion::AnteriorPosterior, "7:90");
    assert!(ap.p_value.unwrap() < 1e-6 && close(ap.slope.unwrap(), 1.05, 0.05));
    assert!(row(&report, Motion::Abduction, "7:8").note.is_some());
}

#[test]
fn json_parses_back_with_the_same_numbers() {
    let files = Files::new();
    let report = noisy_report(&files);
    let out = files.dir.path().join("validation.json");
    report.write_json(&out).unwrap();
    let text = std::fs::read_to_string(&out).unwrap();
    let back: ValidationReport = serde_json::from_str(&text).unwrap();
    assert_eq!(back.pairing, report.pairing);
    assert_eq!(back.rows.len(), report.rows.len());
    for (b, r) in back.rows.iter().zip(&report.rows) {
        assert_eq!(
            (b.motion, b.range, b.n, &b.note),
            (r.motion, r.range, r.n, &r.note)
        );
        let nums = |r: &ValidationRow| {
            [
                r.slope,
                r.intercept,
                r.rmse,
                r.r2,
                r.adjusted_r2,
                r.pearson_r,
                r.p_value,
                r.rmse_direct,
                r.bias,
            ]
        };
        for (x, y) in nums(b).into_iter().zip(nums(r)) {
            match (x, y) {
                (Some(x), Some(y)) => assert!(close(x, y, 1e-15), "{x} vs {y}"),
                (x, y) => assert_eq!(x, y),
            }
        }
    }
    let value: serde_json::Value = serde_json::from_str(&text).unwrap();
    let degenerate = value["rows"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["range"] == "7:8")
        .unwrap();
    assert!(degenerate["slope"].is_null() && degenerate["note"].is_string());
    assert_eq!(value["rows"][0]["motion"], "abduction_deg");
}

#[test]
fn printed_table_has_a_row_per_motion_and_range() {
    let files = Files::new();
    let report = noisy_report(&files);
    let table = report.table();
    let lines: Vec<&str> = table.lines().collect();
    assert_eq!(lines.len(), 1 + 15 + 2, "{table}");
    assert!(lines[0].contains("slope") && lines[0].contains("adj R2"));
    assert!(lines[1].starts_with("AA  abduction_deg") && lines[1].contains("7:90"));
    assert!(lines[16].contains("40 samples, 40 paired"), "{table}");
}
