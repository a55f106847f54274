//! Ligament and capsule tension: the force–elongation law of paper §2.3.1 (Eq. 1–3).
//!
//! The paper's Eq. 1 as printed switches from the quadratic toe region to the linear region at
//! ε1 and jumps there; its remark that ε1 is chosen "for a smooth transition" points to the
//! form of Blankevoort et al. 1991 (also OpenSim's `Blankevoort1991Ligament`), used here.
//! With the transition strain ε_t = 2ε1 (`transition_strain`, default 0.06), the slack length
//! L0, the strain ε = (L − L0)/L0 (Eq. 2), K_L = k/L0 and K_Q = K_L/(2 ε_t L0):
//!
//! ```text
//! F = 0                          ε < 0
//! F = K_Q (L − L0)²              0 ≤ ε ≤ ε_t
//! F = K_L (L − L0 (1 + ε_t/2))   ε > ε_t
//! ```
//!
//! Force and slope are continuous at ε = 0 and ε = ε_t. The energy U(L) = ∫ F dL is given in
//! closed form, so a static pose can be found by minimising the total potential energy.
//!
//! A ligament is a path of points (first on the femur, last on the tibia or fibula) with
//! straight segments between them; its length is the sum of the segments, so that wrapping
//! points can be added later without changing the law.
//!
//! Bad inputs do not panic: the plain law functions return NaN for a non-positive or
//! non-finite slack length, a non-positive transition strain or a negative stiffness, and NaN
//! lengths give NaN; the path functions check their inputs and return an error.

use crate::Result;
use nalgebra::{Matrix3, Point3, Vector3};

/// Blankevoort et al. 1991: the toe region ends at a strain ε_t = 2ε1 = 0.06.
pub const DEFAULT_TRANSITION_STRAIN: f64 = 0.06;

/// The law's constants for one ligament, checked once.
#[derive(Debug, Clone, Copy)]
struct Law {
    slack_mm: f64,
    /// K_L, N/mm.
    linear: f64,
    /// K_Q, N/mm².
    quadratic: f64,
    /// Elongation L − L0 where the toe region ends, mm.
    toe_end_mm: f64,
}

impl Law {
    fn new(slack_mm: f64, k: f64, transition_strain: f64) -> Option<Law> {
        let ok = slack_mm.is_finite()
            && slack_mm > 0.0
            && k.is_finite()
            && k >= 0.0
            && transition_strain.is_finite()
            && transition_strain > 0.0;
        ok.then(|| {
            let linear = k / slack_mm;
            Law {
                slack_mm,
                linear,
                quadratic: linear / (2.0 * transition_strain * slack_mm),
                toe_end_mm: transition_strain * slack_mm,
            }
        })
    }

    /// Elongation where the linear region's line crosses zero force: L0 ε1.
    fn linear_offset_mm(&self) -> f64 {
        0.5 * self.toe_end_mm
    }

    /// (F, dF/dL, U) at `length_mm`. NaN lengths fall through to the linear branch and
    /// propagate.
    fn eval(&self, length_mm: f64) -> (f64, f64, f64) {
        let x = length_mm - self.slack_mm;
        if x < 0.0 {
            (0.0, 0.0, 0.0)
        } else if x <= self.toe_end_mm {
            let kq = self.quadratic;
            (kq * x * x, 2.0 * kq * x, kq * x * x * x / 3.0)
        } else {
            let e = self.linear_offset_mm();
            let xt = self.toe_end_mm;
            let toe_energy = self.quadratic * xt * xt * xt / 3.0;
            let y = x - e;
            (
                self.linear * y,
                self.linear,
                toe_energy + 0.5 * self.linear * (y * y - e * e),
            )
        }
    }
}

fn eval_or_nan(length_mm: f64, slack_mm: f64, k: f64, transition_strain: f64) -> (f64, f64, f64) {
    match Law::new(slack_mm, k, transition_strain) {
        Some(law) => law.eval(length_mm),
        None => (f64::NAN, f64::NAN, f64::NAN),
    }
}

/// Tension F in newtons at length `length_mm` (paper §2.3.1, Eq. 1 in Blankevoort's smooth
/// form), for slack length `slack_mm`, stiffness `k` in N per unit strain and transition
/// strain ε_t. NaN for invalid parameters (see the module docs).
pub fn force_n(length_mm: f64, slack_mm: f64, k: f64, transition_strain: f64) -> f64 {
    eval_or_nan(length_mm, slack_mm, k, transition_strain).0
}

/// dF/dL in N/mm at `length_mm` (0 when slack, 2 K_Q (L − L0) in the toe, K_L beyond).
pub fn stiffness_n_per_mm(length_mm: f64, slack_mm: f64, k: f64, transition_strain: f64) -> f64 {
    eval_or_nan(length_mm, slack_mm, k, transition_strain).1
}

/// Strain energy U in N·mm, with dU/dL = F and U = 0 while slack; continuous everywhere.
pub fn energy_nmm(length_mm: f64, slack_mm: f64, k: f64, transition_strain: f64) -> f64 {
    eval_or_nan(length_mm, slack_mm, k, transition_strain).2
}

/// Slack length L0 = L_e/(1 + ε_ref) from the length at full extension and the reference
/// strain there (paper Eq. 3 with e = 1/(1 + ε_ref)). Errors for a non-finite or non-positive
/// length or ε_ref ≤ −1.
pub fn slack_length_mm(length_at_extension_mm: f64, reference_strain: f64) -> Result<f64> {
    if !(length_at_extension_mm.is_finite() && length_at_extension_mm > 0.0) {
        crate::bail!("length at extension must be finite and > 0 mm, got {length_at_extension_mm}");
    }
    if !(reference_strain.is_finite() && reference_strain > -1.0) {
        crate::bail!("reference strain must be finite and > −1, got {reference_strain}");
    }
    Ok(length_at_extension_mm / (1.0 + reference_strain))
}

/// The parameters of one ligament's law, checked.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LigamentParameters {
    /// L0, mm.
    pub slack_mm: f64,
    /// k, N per unit strain (K_L = k/L0).
    pub stiffness_n_per_strain: f64,
    /// ε_t = 2ε1.
    pub transition_strain: f64,
}

impl LigamentParameters {
    pub fn new(slack_mm: f64, stiffness_n_per_strain: f64, transition_strain: f64) -> Result<Self> {
        if Law::new(slack_mm, stiffness_n_per_strain, transition_strain).is_none() {
            crate::bail!(
                "ligament law needs slack length > 0, stiffness ≥ 0 and transition strain > 0, \
                 all finite (got {slack_mm} mm, {stiffness_n_per_strain} N, {transition_strain})"
            );
        }
        Ok(LigamentParameters {
            slack_mm,
            stiffness_n_per_strain,
            transition_strain,
        })
    }

    fn law(&self) -> Law {
        Law::new(
            self.slack_mm,
            self.stiffness_n_per_strain,
            self.transition_strain,
        )
        .expect("LigamentParameters are checked on construction")
    }
}

/// A ligament's length, strain, tension and energy at one pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LigamentState {
    pub length_mm: f64,
    /// (L − L0)/L0 (paper Eq. 2); negative while slack.
    pub strain: f64,
    pub force_n: f64,
    pub energy_nmm: f64,
}

/// Length of a path of points with straight segments between them, mm.
pub fn path_length_mm(path: &[Point3<f64>]) -> f64 {
    path.windows(2).map(|w| (w[1] - w[0]).norm()).sum()
}

fn check_path(path: &[Point3<f64>]) -> Result<()> {
    if path.len() < 2 {
        crate::bail!(
            "a ligament path needs at least two points, got {}",
            path.len()
        );
    }
    if !path.iter().all(|p| p.coords.iter().all(|v| v.is_finite())) {
        crate::bail!("a ligament path point is not finite");
    }
    Ok(())
}

/// State of the ligament along `path` (world mm).
pub fn ligament_state(path: &[Point3<f64>], params: &LigamentParameters) -> Result<LigamentState> {
    check_path(path)?;
    Ok(state_at(path_length_mm(path), params))
}

/// The state at a path length `length_mm` (straight or wrapped).
pub fn state_at(length_mm: f64, params: &LigamentParameters) -> LigamentState {
    let (force_n, _, energy_nmm) = params.law().eval(length_mm);
    LigamentState {
        length_mm,
        strain: (length_mm - params.slack_mm) / params.slack_mm,
        force_n,
        energy_nmm,
    }
}

/// Unit vector from `a` to `b`, zero when they coincide.
fn unit_or_zero(a: &Point3<f64>, b: &Point3<f64>) -> Vector3<f64> {
    (b - a).try_normalize(0.0).unwrap_or_else(Vector3::zeros)
}

/// The state and the force the ligament applies on each path point, N (world): F times the
/// sum of the unit vectors towards its neighbours, i.e. −F ∂L/∂p. Its first point is pulled
/// towards the second, its last towards the one before. A zero-length segment contributes no
/// direction.
pub fn path_forces(
    path: &[Point3<f64>],
    params: &LigamentParameters,
) -> Result<(LigamentState, Vec<Vector3<f64>>)> {
    let state = ligament_state(path, params)?;
    let mut forces = vec![Vector3::zeros(); path.len()];
    for (j, w) in path.windows(2).enumerate() {
        let pull = state.force_n * unit_or_zero(&w[0], &w[1]);
        forces[j] += pull;
        forces[j + 1] -= pull;
    }
    Ok((state, forces))
}

/// A straight ligament between two points: forces on both ends and the stiffness for a
/// Newton solver.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StraightLigament {
    pub state: LigamentState,
    /// Force on the first point (pulled towards the last), N.
    pub force_on_first_n: Vector3<f64>,
    /// Force on the last point, the opposite of `force_on_first_n`.
    pub force_on_last_n: Vector3<f64>,
    /// K = ∂²U/∂b² = −∂f_b/∂b for the last point b, N/mm:
    /// (dF/dL) û ûᵀ + (F/L)(I − û ûᵀ) with û the unit vector from first to last. The same
    /// matrix is −∂f_a/∂a for the first point. Zero when the points coincide (the ligament is
    /// then slack).
    pub stiffness_n_per_mm: Matrix3<f64>,
}

/// Forces and stiffness of a straight ligament from `first` to `last` (world mm).
pub fn straight_ligament(
    first: &Point3<f64>,
    last: &Point3<f64>,
    params: &LigamentParameters,
) -> Result<StraightLigament> {
    let (state, forces) = path_forces(&[*first, *last], params)?;
    let (_, slope, _) = params.law().eval(state.length_mm);
    let u = unit_or_zero(first, last);
    let uut = u * u.transpose();
    let stiffness_n_per_mm = if state.length_mm > 0.0 {
        slope * uut + (state.force_n / state.length_mm) * (Matrix3::identity() - uut)
    } else {
        Matrix3::zeros()
    };
    Ok(StraightLigament {
        state,
        force_on_first_n: forces[0],
        force_on_last_n: forces[1],
        stiffness_n_per_mm,
    })
}

/// Default stiffness and reference strain of one of the 15 bundles of paper §2.3.1.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BundleDefaults {
    pub name: &'static str,
    /// k, N per unit strain.
    pub stiffness_n_per_strain: f64,
    /// ε_ref, the strain at full extension (L0 = L_e/(1 + ε_ref)).
    pub reference_strain: f64,
}

const fn bundle(
    name: &'static str,
    stiffness_n_per_strain: f64,
    reference_strain: f64,
) -> BundleDefaults {
    BundleDefaults {
        name,
        stiffness_n_per_strain,
        reference_strain,
    }
}

/// The 15 bundles' stiffness k and reference strain ε_ref.
///
/// Source: Blankevoort L, Huiskes R. "Ligament-bone interaction in a three-dimensional model
/// of the knee." J Biomech Eng 113(3):263–269, 1991; and Marra MA et al. "A subject-specific
/// musculoskeletal modeling framework to predict in vivo mechanics of total knee
/// arthroplasty." J Biomech Eng 137(2):020904, 2015 — as used in AnyBody's knee model. The
/// transition strain is [`DEFAULT_TRANSITION_STRAIN`] for all of them.
const DEFAULT_BUNDLES: [BundleDefaults; 15] = [
    bundle("aACL", 3500.0, 0.06),
    bundle("pACL", 3500.0, 0.10),
    bundle("aPCL", 4500.0, -0.24),
    bundle("pPCL", 1500.0, -0.03),
    bundle("LCL", 4000.0, 0.056),
    bundle("ALL", 2000.0, 0.056),
    bundle("sMCL", 2750.0, 0.04),
    bundle("dMCLa", 1000.0, -0.18),
    bundle("dMCLp", 1000.0, -0.04),
    bundle("oMCLa", 1250.0, 0.03),
    bundle("oMCLp", 1250.0, 0.03),
    bundle("OPL", 2000.0, 0.0705),
    bundle("APL", 2000.0, 0.02),
    bundle("mCAP", 2500.0, 0.077),
    bundle("lCAP", 2500.0, 0.064),
];

/// The default parameter table of the 15 tensile elements, in the paper's order (sources
/// beside the table: Blankevoort & Huiskes 1991; Marra et al. 2015, as in AnyBody's knee).
pub fn default_parameters() -> &'static [BundleDefaults] {
    &DEFAULT_BUNDLES
}

#[cfg(test)]
mod tests {
    use super::*;

    const K: f64 = 3500.0;
    const L0: f64 = 30.0;
    const ET: f64 = DEFAULT_TRANSITION_STRAIN;

    fn rel_close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol * a.abs().max(b.abs()).max(1e-12)
    }

    #[test]
    fn force_value_and_slope_continuous_at_zero_and_transition() {
        let h = 1e-9;
        for strain in [0.0, ET] {
            let l = L0 * (1.0 + strain);
            let (lo, hi) = (l - h, l + h);
            let f = |x| force_n(x, L0, K, ET);
            let s = |x| stiffness_n_per_mm(x, L0, K, ET);
            let e = |x| energy_nmm(x, L0, K, ET);
            // Absolute differences on the scale of the values in the linear region.
            let scale_f = K * ET;
            let scale_s = K / L0;
            let scale_e = K * ET * L0 * ET;
            assert!(
                (f(lo) - f(hi)).abs() <= 1e-9 * scale_f + 2.0 * h * scale_s,
                "force jumps at ε = {strain}"
            );
            assert!(
                (s(lo) - s(hi)).abs() <= 1e-9 * scale_s * 10.0,
                "slope jumps at ε = {strain}"
            );
            assert!(
                (e(lo) - e(hi)).abs() <= 1e-9 * scale_e + 2.0 * h * scale_f,
                "energy jumps at ε = {strain}"
            );
        }
        // The exact values on both sides of the transition: F = k ε_t/2, dF/dL = k/L0.
        let lt = L0 * (1.0 + ET);
        assert!(rel_close(force_n(lt, L0, K, ET), K * ET / 2.0, 1e-12));
        assert!(rel_close(stiffness_n_per_mm(lt, L0, K, ET), K / L0, 1e-12));
        assert!(rel_close(
            stiffness_n_per_mm(lt * (1.0 + 1e-12), L0, K, ET),
            K / L0,
            1e-12
        ));
        assert_eq!(force_n(L0, L0, K, ET), 0.0);
        assert_eq!(force_n(L0 * 0.9, L0, K, ET), 0.0);
    }

    #[test]
    fn force_is_energy_derivative_and_stiffness_is_force_derivative() {
        let h = 1e-5;
        for i in 0..200 {
            let strain = -0.05 + 0.2 * i as f64 / 199.0;
            let l = L0 * (1.0 + strain);
            // Skip the two kinks of dF/dL, where a central difference straddles them.
            if (strain.abs() < 1e-3) || ((strain - ET).abs() < 1e-3) {
                continue;
            }
            let du = (energy_nmm(l + h, L0, K, ET) - energy_nmm(l - h, L0, K, ET)) / (2.0 * h);
            let df = (force_n(l + h, L0, K, ET) - force_n(l - h, L0, K, ET)) / (2.0 * h);
            let f = force_n(l, L0, K, ET);
            let s = stiffness_n_per_mm(l, L0, K, ET);
            assert!(
                (du - f).abs() <= 1e-6 * (1.0 + f.abs()),
                "dU/dL {du} vs F {f} at ε = {strain}"
            );
            assert!(
                (df - s).abs() <= 1e-6 * (1.0 + s.abs()),
                "dF/dL {df} vs K {s} at ε = {strain}"
            );
        }
    }

    /// Solve F(L) = target by Newton's method with the law's own slope.
    fn newton_length(target: f64, k: f64) -> f64 {
        let mut l = L0 * (1.0 + ET); // start at the kink, where the slope is positive
        for _ in 0..100 {
            let r = force_n(l, L0, k, ET) - target;
            if r.abs() < 1e-12 * target {
                break;
            }
            l -= r / stiffness_n_per_mm(l, L0, k, ET);
        }
        l
    }

    #[test]
    fn known_load_gives_the_analytic_strain_in_toe_and_linear_regions() {
        let target = 100.0;
        // k = 3500: the toe ends at F = k ε_t/2 = 105 N, so 100 N is in the toe region:
        // K_Q x² = F → x = sqrt(F/K_Q), ε = x/L0.
        let kq = (3500.0 / L0) / (2.0 * ET * L0);
        let toe_strain = (target / kq).sqrt() / L0;
        assert!(toe_strain < ET);
        let l = newton_length(target, 3500.0);
        assert!(
            rel_close((l - L0) / L0, toe_strain, 1e-9),
            "{} vs {toe_strain}",
            (l - L0) / L0
        );
        // k = 1000: the toe ends at 30 N, so 100 N is linear: ε = ε_t/2 + F/k.
        let lin_strain = ET / 2.0 + target / 1000.0;
        let l = newton_length(target, 1000.0);
        assert!(rel_close((l - L0) / L0, lin_strain, 1e-9));
        let params = LigamentParameters::new(L0, 1000.0, ET).unwrap();
        let state = ligament_state(&[Point3::origin(), Point3::new(0.0, 0.0, l)], &params).unwrap();
        assert!(rel_close(state.force_n, target, 1e-9));
        assert!(rel_close(state.strain, lin_strain, 1e-9));
    }

    #[test]
    fn straight_ligament_stiffness_matches_finite_differences_of_end_force() {
        let params = LigamentParameters::new(L0, K, ET).unwrap();
        let a = Point3::new(1.0, -2.0, 3.0);
        // One pose in the toe region, one in the linear region.
        for stretch in [1.02, 1.12] {
            let dir = Vector3::new(0.3, -0.5, 0.8).normalize();
            let b = a + dir * (L0 * stretch);
            let lig = straight_ligament(&a, &b, &params).unwrap();
            assert!(lig.state.force_n > 0.0);
            assert!((lig.force_on_first_n + lig.force_on_last_n).norm() < 1e-12);
            assert!(
                lig.force_on_first_n.dot(&dir) > 0.0,
                "the first point is pulled towards the last"
            );
            let h = 1e-6;
            for j in 0..3 {
                let mut e = Vector3::zeros();
                e[j] = h;
                let fp = straight_ligament(&a, &(b + e), &params)
                    .unwrap()
                    .force_on_last_n;
                let fm = straight_ligament(&a, &(b - e), &params)
                    .unwrap()
                    .force_on_last_n;
                let column = -(fp - fm) / (2.0 * h);
                let expect = lig.stiffness_n_per_mm.column(j);
                assert!(
                    (column - expect).norm() < 1e-5 * lig.stiffness_n_per_mm.norm(),
                    "column {j}: {column} vs {expect}"
                );
            }
        }
    }

    #[test]
    fn path_length_and_forces_of_a_bent_path() {
        let params = LigamentParameters::new(10.0, 1000.0, ET).unwrap();
        let path = [
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(6.0, 0.0, 0.0),
            Point3::new(6.0, 8.0, 0.0),
        ];
        assert!((path_length_mm(&path) - 14.0).abs() < 1e-12);
        let (state, forces) = path_forces(&path, &params).unwrap();
        assert!((state.strain - 0.4).abs() < 1e-12);
        let f = state.force_n;
        assert!((forces[0] - Vector3::new(f, 0.0, 0.0)).norm() < 1e-9);
        assert!((forces[1] - Vector3::new(-f, f, 0.0)).norm() < 1e-9);
        assert!((forces[2] - Vector3::new(0.0, -f, 0.0)).norm() < 1e-9);
        // The forces are the negative gradient of the energy.
        let h = 1e-6;
        let mut moved = path;
        moved[1].x += h;
        let up = ligament_state(&moved, &params).unwrap().energy_nmm;
        moved[1].x -= 2.0 * h;
        let down = ligament_state(&moved, &params).unwrap().energy_nmm;
        assert!((-(up - down) / (2.0 * h) - forces[1].x).abs() < 1e-4);
    }

    #[test]
    fn slack_length_follows_eq3() {
        assert!(rel_close(slack_length_mm(31.8, 0.06).unwrap(), 30.0, 1e-12));
        assert!(rel_close(
            slack_length_mm(22.8, -0.24).unwrap(),
            30.0,
            1e-12
        ));
        assert!(slack_length_mm(30.0, -1.0).is_err());
        assert!(slack_length_mm(0.0, 0.1).is_err());
        assert!(slack_length_mm(f64::NAN, 0.1).is_err());
        assert!(slack_length_mm(30.0, f64::INFINITY).is_err());
    }

    #[test]
    fn bad_inputs_give_nan_or_errors_not_panics() {
        for (l0, k, et) in [
            (0.0, K, ET),
            (-5.0, K, ET),
            (f64::NAN, K, ET),
            (L0, -1.0, ET),
            (L0, K, 0.0),
            (L0, K, f64::NAN),
        ] {
            assert!(force_n(31.0, l0, k, et).is_nan());
            assert!(stiffness_n_per_mm(31.0, l0, k, et).is_nan());
            assert!(energy_nmm(31.0, l0, k, et).is_nan());
            assert!(LigamentParameters::new(l0, k, et).is_err());
        }
        assert!(force_n(f64::NAN, L0, K, ET).is_nan());
        assert!(energy_nmm(f64::NAN, L0, K, ET).is_nan());
        let params = LigamentParameters::new(L0, K, ET).unwrap();
        assert!(ligament_state(&[Point3::origin()], &params).is_err());
        assert!(
            ligament_state(
                &[Point3::origin(), Point3::new(f64::NAN, 0.0, 0.0)],
                &params
            )
            .is_err()
        );
        // Coinciding end points: slack, no force, no stiffness, no NaN.
        let lig = straight_ligament(&Point3::origin(), &Point3::origin(), &params).unwrap();
        assert_eq!(lig.state.force_n, 0.0);
        assert_eq!(lig.stiffness_n_per_mm, Matrix3::zeros());
        assert!(lig.force_on_first_n.iter().all(|v| *v == 0.0));
    }

    #[test]
    fn default_table_has_the_15_bundles() {
        let table = default_parameters();
        assert_eq!(table.len(), 15);
        let get = |n: &str| table.iter().find(|b| b.name == n).unwrap();
        assert_eq!(get("aPCL").stiffness_n_per_strain, 4500.0);
        assert_eq!(get("aPCL").reference_strain, -0.24);
        assert_eq!(get("OPL").reference_strain, 0.0705);
        let mut names: Vec<_> = table.iter().map(|b| b.name).collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), 15);
    }
}
