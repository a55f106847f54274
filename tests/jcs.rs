//! The Grood & Suntay joint coordinate system end to end: bone frames from landmarks in LPS
//! world coordinates, the six joint coordinates and their inverse, and the invariances that
//! make the numbers mean the same thing on any knee (paper §2.1.1–2.1.2; Grood & Suntay 1983,
//! J Biomech Eng 105:136–144).

use kneesim::anatomy::frames::BoneFrame;
use kneesim::anatomy::jcs::{
    JointCoordinates, clinical_translations, joint_coordinates, joint_coordinates_of_bodies,
    tibia_body_pose, tibia_pose,
};
use kneesim::model::Side;
use nalgebra::{Isometry3, Point3, Rotation3, Translation3, Unit, UnitQuaternion, Vector3};

// ---------------------------------------------------------------------------------------------
// Helpers

/// SplitMix64: a small deterministic generator, so that failures reproduce.
struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [lo, hi).
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        let unit = (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        lo + (hi - lo) * unit
    }

    fn vector(&mut self, half_width: f64) -> Vector3<f64> {
        Vector3::new(
            self.uniform(-half_width, half_width),
            self.uniform(-half_width, half_width),
            self.uniform(-half_width, half_width),
        )
    }

    /// A rotation uniform over SO(3) (a unit quaternion from the 4-ball by rejection).
    fn rotation(&mut self) -> Rotation3<f64> {
        loop {
            let q = nalgebra::Quaternion::new(
                self.uniform(-1.0, 1.0),
                self.uniform(-1.0, 1.0),
                self.uniform(-1.0, 1.0),
                self.uniform(-1.0, 1.0),
            );
            let n = q.norm();
            if n > 0.05 && n <= 1.0 {
                return UnitQuaternion::from_quaternion(q).to_rotation_matrix();
            }
        }
    }

    fn isometry(&mut self, half_width: f64) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::from(self.vector(half_width)),
            UnitQuaternion::from_rotation_matrix(&self.rotation()),
        )
    }

    fn frame(&mut self) -> BoneFrame {
        BoneFrame::new(Point3::from(self.vector(200.0)), self.rotation())
    }

    /// Coordinates away from the singular pose and from the ±180° wrap of the angles.
    fn coords(&mut self) -> JointCoordinates {
        let wrap = 179f64.to_radians();
        JointCoordinates {
            flexion: self.uniform(-wrap, wrap),
            abduction: self.uniform(-80f64.to_radians(), 80f64.to_radians()),
            external_rotation: self.uniform(-wrap, wrap),
            s1_mm: self.uniform(-50.0, 50.0),
            s2_mm: self.uniform(-50.0, 50.0),
            s3_mm: self.uniform(-80.0, 20.0),
        }
    }
}

fn p(x: f64, y: f64, z: f64) -> Point3<f64> {
    Point3::new(x, y, z)
}

/// Largest difference between two sets of coordinates (radians and millimetres alike).
fn coord_diff(a: &JointCoordinates, b: &JointCoordinates) -> f64 {
    [
        a.flexion - b.flexion,
        a.abduction - b.abduction,
        a.external_rotation - b.external_rotation,
        a.s1_mm - b.s1_mm,
        a.s2_mm - b.s2_mm,
        a.s3_mm - b.s3_mm,
    ]
    .iter()
    .fold(0.0, |m, d| m.max(d.abs()))
}

fn assert_coords_close(a: &JointCoordinates, b: &JointCoordinates, tol: f64, what: &str) {
    let d = coord_diff(a, b);
    assert!(d < tol, "{what}: differ by {d:e}\n  {a:?}\n  {b:?}");
}

fn assert_close(a: f64, b: f64, tol: f64, what: &str) {
    assert!((a - b).abs() < tol, "{what}: {a} vs {b}");
}

fn assert_proper_frame(f: &BoneFrame) {
    let m = f.rotation.matrix();
    assert!((m.transpose() * m - nalgebra::Matrix3::identity()).norm() < 1e-12);
    assert!((m.determinant() - 1.0).abs() < 1e-12, "right-handed");
}

fn rotation_about(axis: Vector3<f64>, angle: f64) -> Rotation3<f64> {
    Rotation3::from_axis_angle(&Unit::new_normalize(axis), angle)
}

// ---------------------------------------------------------------------------------------------
// A synthetic knee in LPS world coordinates (x = patient's left, y = posterior, z = superior).

#[derive(Clone, Copy)]
struct Knee {
    side: Side,
    ofem: Point3<f64>,
    chip: Point3<f64>,
    mppc: Point3<f64>,
    lppc: Point3<f64>,
    otib: Point3<f64>,
    cank: Point3<f64>,
    mctc: Point3<f64>,
    lctc: Point3<f64>,
}

impl Knee {
    /// A right knee, near extension: its lateral side is the patient's right, −x in LPS; the
    /// hip centre is medial (+x), anterior (−y) and far proximal of the femoral origin.
    fn right() -> Self {
        Knee {
            side: Side::Right,
            ofem: p(0.0, 12.0, 0.0),
            chip: p(40.0, -15.0, 420.0),
            mppc: p(22.0, 20.0, -5.0),
            lppc: p(-24.0, 18.0, -4.0),
            otib: p(1.0, 2.0, -15.0),
            cank: p(-6.0, 15.0, -400.0),
            mctc: p(20.0, 3.0, -16.0),
            lctc: p(-21.0, 4.0, -15.0),
        }
    }

    /// The mirror image through the sagittal plane (x → −x): a left knee.
    fn mirrored(&self) -> Self {
        let m = |q: Point3<f64>| p(-q.x, q.y, q.z);
        Knee {
            side: match self.side {
                Side::Right => Side::Left,
                Side::Left => Side::Right,
            },
            ofem: m(self.ofem),
            chip: m(self.chip),
            mppc: m(self.mppc),
            lppc: m(self.lppc),
            otib: m(self.otib),
            cank: m(self.cank),
            mctc: m(self.mctc),
            lctc: m(self.lctc),
        }
    }

    /// The same knee with the tibia's landmarks moved rigidly.
    fn with_tibia_moved(&self, motion: &Isometry3<f64>) -> Self {
        Knee {
            otib: motion * self.otib,
            cank: motion * self.cank,
            mctc: motion * self.mctc,
            lctc: motion * self.lctc,
            ..*self
        }
    }

    /// Every landmark scaled about the world origin.
    fn scaled(&self, s: f64) -> Self {
        let k = |q: Point3<f64>| Point3::from(q.coords * s);
        Knee {
            ofem: k(self.ofem),
            chip: k(self.chip),
            mppc: k(self.mppc),
            lppc: k(self.lppc),
            otib: k(self.otib),
            cank: k(self.cank),
            mctc: k(self.mctc),
            lctc: k(self.lctc),
            ..*self
        }
    }

    fn femur(&self) -> BoneFrame {
        BoneFrame::femur(self.ofem, self.chip, self.mppc, self.lppc, self.side).unwrap()
    }

    fn tibia(&self) -> BoneFrame {
        BoneFrame::tibia(self.otib, self.cank, self.mctc, self.lctc, self.side).unwrap()
    }

    fn coords(&self) -> JointCoordinates {
        joint_coordinates(&self.femur(), &self.tibia(), self.side).unwrap()
    }
}

/// A flexed, abducted, rotated and shifted pose of the tibia of `Knee::right()`.
fn right_knee_in_a_general_pose() -> Knee {
    let motion = Isometry3::from_parts(
        Translation3::new(3.0, -4.0, 2.5),
        UnitQuaternion::from_axis_angle(
            &Unit::new_normalize(Vector3::new(0.9, 0.45, -0.35)),
            50f64.to_radians(),
        ),
    );
    Knee::right().with_tibia_moved(&motion)
}

fn lateral_of(side: Side, frame: &BoneFrame) -> Vector3<f64> {
    match side {
        Side::Right => frame.axis_x(),
        Side::Left => -frame.axis_x(),
    }
}

// ---------------------------------------------------------------------------------------------
// Frames

/// In LPS the subject's right is −x, anterior is −y, proximal is +z. Both the right knee and
/// its mirror (a left knee) must have X_F and X_T towards −x: lateral on the right knee,
/// medial on the left one.
#[test]
fn frames_point_to_the_subjects_right_anterior_and_proximal_on_both_knees() {
    let right = Knee::right();
    let left = right.mirrored();
    for knee in [right, left] {
        for (bone, frame, ml) in [
            ("femur", knee.femur(), knee.lppc - knee.mppc),
            ("tibia", knee.tibia(), knee.lctc - knee.mctc),
        ] {
            let tag = format!("{} {bone}", knee.side.name());
            assert_proper_frame(&frame);
            assert!(
                frame.axis_x().x < -0.99,
                "{tag}: X to −x_LPS: {:?}",
                frame.axis_x()
            );
            assert!(
                frame.axis_y().y < -0.95,
                "{tag}: Y anterior: {:?}",
                frame.axis_y()
            );
            assert!(
                frame.axis_z().z > 0.99,
                "{tag}: Z proximal: {:?}",
                frame.axis_z()
            );
            let x_along_ml = frame.axis_x().dot(&ml.normalize());
            match knee.side {
                Side::Right => assert!(x_along_ml > 0.99, "{tag}: X lateral"),
                Side::Left => assert!(x_along_ml < -0.99, "{tag}: X medial"),
            }
        }
        // Z is exactly along the landmark long axes, the origins are the landmarks.
        let (f, t) = (knee.femur(), knee.tibia());
        assert!((f.axis_z() - (knee.chip - knee.ofem).normalize()).norm() < 1e-12);
        assert!((t.axis_z() - (knee.otib - knee.cank).normalize()).norm() < 1e-12);
        assert_eq!(f.origin, knee.ofem);
        assert_eq!(t.origin, knee.otib);
    }
    // The mirrored frame is the mirror image with X flipped back to the subject's right:
    // X' = −M X, Y' = M Y, Z' = M Z with M = diag(−1, 1, 1).
    let (fr, fl) = (right.femur(), left.femur());
    let m = |v: Vector3<f64>| Vector3::new(-v.x, v.y, v.z);
    assert!((fl.axis_x() + m(fr.axis_x())).norm() < 1e-12);
    assert!((fl.axis_y() - m(fr.axis_y())).norm() < 1e-12);
    assert!((fl.axis_z() - m(fr.axis_z())).norm() < 1e-12);
}

#[test]
fn degenerate_landmarks_are_errors_not_nan() {
    let k = Knee::right();
    assert!(BoneFrame::femur(k.ofem, k.ofem, k.mppc, k.lppc, Side::Right).is_err());
    assert!(BoneFrame::femur(k.ofem, k.chip, k.mppc, k.mppc, Side::Right).is_err());
    assert!(BoneFrame::tibia(k.otib, k.otib, k.mctc, k.lctc, Side::Left).is_err());
    // The condyle centres one above the other, along the tibial axis.
    let above = k.mctc + (k.otib - k.cank);
    let err = BoneFrame::tibia(k.otib, k.cank, k.mctc, above, Side::Right).unwrap_err();
    assert!(err.to_string().contains("parallel"), "{err}");
    let inf = p(f64::INFINITY, 0.0, 0.0);
    assert!(BoneFrame::tibia(k.otib, k.cank, inf, k.lctc, Side::Right).is_err());
}

// ---------------------------------------------------------------------------------------------
// Inverse and round trips

#[test]
fn coordinates_round_trip_through_the_tibia_pose_for_1000_random_poses_on_both_sides() {
    let mut rng = Rng(0x6A0D_5EED);
    let mut worst: f64 = 0.0;
    for i in 0..1000 {
        let side = if i % 2 == 0 { Side::Right } else { Side::Left };
        let femur = rng.frame();
        let coords = rng.coords();
        let tibia = tibia_pose(&femur, &coords, side);
        assert_proper_frame(&tibia);
        let back = joint_coordinates(&femur, &tibia, side).unwrap();
        worst = worst.max(coord_diff(&coords, &back));
        assert_coords_close(&coords, &back, 1e-9, &format!("pose {i} ({})", side.name()));
    }
    assert!(worst < 1e-11, "worst round-trip error {worst:e}");
}

/// The other direction: any tibial frame (not singular) is reproduced from its coordinates.
#[test]
fn random_tibial_frames_are_rebuilt_from_their_coordinates() {
    let mut rng = Rng(42);
    let mut checked = 0;
    while checked < 500 {
        let side = if checked % 2 == 0 {
            Side::Left
        } else {
            Side::Right
        };
        let (femur, tibia) = (rng.frame(), rng.frame());
        if femur.axis_x().dot(&tibia.axis_z()).abs() > 80f64.to_radians().sin() {
            continue;
        }
        let coords = joint_coordinates(&femur, &tibia, side).unwrap();
        let rebuilt = tibia_pose(&femur, &coords, side);
        assert!((rebuilt.origin - tibia.origin).norm() < 1e-9);
        assert!((rebuilt.rotation.matrix() - tibia.rotation.matrix()).norm() < 1e-12);
        checked += 1;
    }
}

/// R_Fᵀ R_T built by hand as R_x(a) R_y(b) R_z(c) (flexion, then the floating axis, then
/// the tibial axis) is what `joint_coordinates` decodes, with the module's signs.
#[test]
fn relative_rotation_is_an_xyz_cardan_sequence() {
    let femur = Knee::right().femur();
    let (a, b, c) = (-0.6, 0.25, 0.9);
    let relative = Rotation3::from_axis_angle(&Vector3::x_axis(), a)
        * Rotation3::from_axis_angle(&Vector3::y_axis(), b)
        * Rotation3::from_axis_angle(&Vector3::z_axis(), c);
    let tibia = BoneFrame::new(p(5.0, 5.0, -30.0), femur.rotation * relative);
    for (side, sign) in [(Side::Right, 1.0), (Side::Left, -1.0)] {
        let jc = joint_coordinates(&femur, &tibia, side).unwrap();
        assert_close(jc.flexion, -a, 1e-12, "flexion = −a");
        assert_close(jc.abduction, -sign * b, 1e-12, "abduction = ∓b");
        assert_close(
            jc.external_rotation,
            -sign * c,
            1e-12,
            "external rotation = ∓c",
        );
        let rebuilt = tibia_pose(&femur, &jc, side);
        assert!((rebuilt.rotation.matrix() - tibia.rotation.matrix()).norm() < 1e-12);
    }
}

// ---------------------------------------------------------------------------------------------
// Single-axis motions, built anatomically (not from the sign table)

/// The rotation that turns `from` towards `towards` (both perpendicular to the axis) by
/// `angle`.
fn turning(from: Vector3<f64>, towards: Vector3<f64>, angle: f64) -> Rotation3<f64> {
    rotation_about(from.cross(&towards), angle)
}

/// The tibia starts aligned with the femur with its origin at `d` (lateral, anterior,
/// superior mm) from the femoral origin, and is then turned about the femoral origin.
fn turned_tibia(femur: &BoneFrame, side: Side, d: [f64; 3], turn: Rotation3<f64>) -> BoneFrame {
    let offset = lateral_of(side, femur) * d[0] + femur.axis_y() * d[1] + femur.axis_z() * d[2];
    BoneFrame::new(femur.origin + turn * offset, turn * femur.rotation)
}

const D: [f64; 3] = [2.0, 5.0, -40.0];

#[test]
fn thirty_degrees_of_flexion_alone() {
    for knee in [Knee::right(), Knee::right().mirrored()] {
        let femur = knee.femur();
        let t = 30f64.to_radians();
        // Flexion swings the distal tibia (−Z) posteriorly (−Y).
        let turn = turning(-femur.axis_z(), -femur.axis_y(), t);
        let tibia = turned_tibia(&femur, knee.side, D, turn);
        let jc = joint_coordinates(&femur, &tibia, knee.side).unwrap();
        let expected = JointCoordinates::from_deg(30.0, 0.0, 0.0, 2.0, 5.0, -40.0);
        assert_coords_close(&jc, &expected, 1e-12, knee.side.name());
        assert_close(jc.flexion_deg(), 30.0, 1e-10, "flexion in degrees");
        // The tibial origin, carried round: anterior 5 cos t − 40 sin t, superior
        // −5 sin t − 40 cos t in the femoral frame.
        let local = femur.to_local(&tibia.origin);
        assert_close(local.y, 5.0 * t.cos() - 40.0 * t.sin(), 1e-12, "anterior");
        assert_close(local.z, -5.0 * t.sin() - 40.0 * t.cos(), 1e-12, "superior");
        let q = clinical_translations(&femur, &tibia)
            .unwrap()
            .anatomical(knee.side);
        assert_close(q.medial_lateral_mm, 2.0, 1e-12, "q lateral");
        assert_close(q.anterior_posterior_mm, 5.0, 1e-12, "q anterior");
        assert_close(q.superior_inferior_mm, -40.0, 1e-12, "q superior");
    }
}

#[test]
fn ten_degrees_of_abduction_alone() {
    for knee in [Knee::right(), Knee::right().mirrored()] {
        let femur = knee.femur();
        let t = 10f64.to_radians();
        // Valgus: the distal tibia (−Z) moves laterally.
        let turn = turning(-femur.axis_z(), lateral_of(knee.side, &femur), t);
        let tibia = turned_tibia(&femur, knee.side, D, turn);
        assert!(
            (-tibia.axis_z()).dot(&lateral_of(knee.side, &femur)) > 0.17,
            "the distal tibia points laterally"
        );
        let jc = joint_coordinates(&femur, &tibia, knee.side).unwrap();
        // Oblique basis: S1 = d1 / cos t, S3 = d3 + d1 tan t.
        let expected =
            JointCoordinates::from_deg(0.0, 10.0, 0.0, 2.0 / t.cos(), 5.0, -40.0 + 2.0 * t.tan());
        assert_coords_close(&jc, &expected, 1e-12, knee.side.name());
        // Projections: on the fixed femoral X axis the distal 40 mm swing out by 40 sin t;
        // on the tibial axis nothing changes.
        let q = clinical_translations(&femur, &tibia)
            .unwrap()
            .anatomical(knee.side);
        assert_close(
            q.medial_lateral_mm,
            2.0 * t.cos() + 40.0 * t.sin(),
            1e-12,
            "thrust",
        );
        assert_close(q.anterior_posterior_mm, 5.0, 1e-12, "drawer");
        assert_close(q.superior_inferior_mm, -40.0, 1e-12, "distraction");
    }
}

#[test]
fn fifteen_degrees_of_external_rotation_alone() {
    for knee in [Knee::right(), Knee::right().mirrored()] {
        let femur = knee.femur();
        let t = 15f64.to_radians();
        // The tibial tuberosity (+Y) turns laterally.
        let turn = turning(femur.axis_y(), lateral_of(knee.side, &femur), t);
        let tibia = turned_tibia(&femur, knee.side, D, turn);
        let jc = joint_coordinates(&femur, &tibia, knee.side).unwrap();
        let expected = JointCoordinates::from_deg(
            0.0,
            0.0,
            15.0,
            2.0 * t.cos() + 5.0 * t.sin(),
            5.0 * t.cos() - 2.0 * t.sin(),
            -40.0,
        );
        assert_coords_close(&jc, &expected, 1e-12, knee.side.name());
    }
}

// ---------------------------------------------------------------------------------------------
// Invariances

#[test]
fn a_mirrored_knee_has_the_same_six_coordinates() {
    let right = right_knee_in_a_general_pose();
    let left = right.mirrored();
    let (cr, cl) = (right.coords(), left.coords());
    // A general pose: every coordinate is far from zero, so a sign error would show.
    for (name, v) in [
        ("flexion", cr.flexion),
        ("abduction", cr.abduction),
        ("rotation", cr.external_rotation),
        ("s1", cr.s1_mm),
        ("s2", cr.s2_mm),
        ("s3", cr.s3_mm),
    ] {
        assert!(v.abs() > 1e-2, "{name} = {v} is not informative");
    }
    // The motion turns the tibia about an axis towards the patient's left (flexion),
    // posterior (distal tibia lateral on a right knee: valgus) and inferior (tuberosity
    // towards the patient's right: external rotation of a right knee).
    assert!(cr.flexion_deg() > 30.0, "flexed: {cr:?}");
    assert!(cr.abduction_deg() > 5.0, "abducted: {cr:?}");
    assert!(
        cr.external_rotation_deg() > 15.0,
        "externally rotated: {cr:?}"
    );
    assert_coords_close(&cr, &cl, 1e-9, "right vs mirrored left");
    let qr = clinical_translations(&right.femur(), &right.tibia()).unwrap();
    let ql = clinical_translations(&left.femur(), &left.tibia()).unwrap();
    assert_close(qr.q1_mm, -ql.q1_mm, 1e-9, "raw q1 flips with the mirror");
    let (ar, al) = (qr.anatomical(Side::Right), ql.anatomical(Side::Left));
    assert_close(ar.medial_lateral_mm, al.medial_lateral_mm, 1e-9, "thrust");
    assert_close(
        ar.anterior_posterior_mm,
        al.anterior_posterior_mm,
        1e-9,
        "drawer",
    );
    assert_close(
        ar.superior_inferior_mm,
        al.superior_inferior_mm,
        1e-9,
        "distraction",
    );
}

#[test]
fn coordinates_are_invariant_under_rigid_motions_of_the_whole_knee() {
    let mut rng = Rng(7);
    for knee in [
        right_knee_in_a_general_pose(),
        right_knee_in_a_general_pose().mirrored(),
    ] {
        let (femur, tibia) = (knee.femur(), knee.tibia());
        let reference = joint_coordinates(&femur, &tibia, knee.side).unwrap();
        for _ in 0..100 {
            let motion = rng.isometry(500.0);
            let jc = joint_coordinates(
                &femur.transformed(&motion),
                &tibia.transformed(&motion),
                knee.side,
            )
            .unwrap();
            assert_coords_close(&jc, &reference, 1e-9, "after a rigid motion");
        }
        // The same motion applied to the landmarks before the frames are built.
        let motion = rng.isometry(500.0);
        let m = |q: Point3<f64>| motion * q;
        let f = BoneFrame::femur(
            m(knee.ofem),
            m(knee.chip),
            m(knee.mppc),
            m(knee.lppc),
            knee.side,
        )
        .unwrap();
        let t = BoneFrame::tibia(
            m(knee.otib),
            m(knee.cank),
            m(knee.mctc),
            m(knee.lctc),
            knee.side,
        )
        .unwrap();
        let jc = joint_coordinates(&f, &t, knee.side).unwrap();
        assert_coords_close(&jc, &reference, 1e-9, "landmarks moved");
    }
}

#[test]
fn a_change_of_units_scales_only_the_translations() {
    let knee = right_knee_in_a_general_pose();
    let mm = knee.coords();
    let metres = knee.scaled(1e-3).coords();
    assert_close(metres.flexion, mm.flexion, 1e-12, "flexion");
    assert_close(metres.abduction, mm.abduction, 1e-12, "abduction");
    assert_close(
        metres.external_rotation,
        mm.external_rotation,
        1e-12,
        "rotation",
    );
    assert_close(metres.s1_mm, mm.s1_mm * 1e-3, 1e-12, "s1");
    assert_close(metres.s2_mm, mm.s2_mm * 1e-3, 1e-12, "s2");
    assert_close(metres.s3_mm, mm.s3_mm * 1e-3, 1e-12, "s3");
}

// ---------------------------------------------------------------------------------------------
// Bodies and the singular pose

#[test]
fn coordinates_of_bodies_match_the_world_frames_and_invert() {
    let mut rng = Rng(2024);
    for side in [Side::Right, Side::Left] {
        let (femur_local, tibia_local) = (rng.frame(), rng.frame());
        let femur_pose = rng.isometry(300.0);
        let coords = rng.coords();
        let tibia_pose_world =
            tibia_body_pose(&femur_pose, &femur_local, &tibia_local, &coords, side);
        let jc = joint_coordinates_of_bodies(
            &femur_pose,
            &femur_local,
            &tibia_pose_world,
            &tibia_local,
            side,
        )
        .unwrap();
        assert_coords_close(&jc, &coords, 1e-9, "bodies round trip");
        // The tibial frame carried by its body pose is the frame `tibia_pose` places.
        let femur_world = femur_local.transformed(&femur_pose);
        let expected = tibia_pose(&femur_world, &coords, side);
        let carried = tibia_local.transformed(&tibia_pose_world);
        assert!((carried.origin - expected.origin).norm() < 1e-9);
        assert!((carried.rotation.matrix() - expected.rotation.matrix()).norm() < 1e-12);
    }
}

#[test]
fn the_singular_pose_is_an_error_not_nan() {
    let femur = Knee::right().femur();
    for side in [Side::Right, Side::Left] {
        // 90° of abduction: Z_T along X_F, exactly and within rounding.
        for abduction_deg in [90.0, -90.0] {
            let coords = JointCoordinates::from_deg(20.0, abduction_deg, 10.0, 1.0, 2.0, 3.0);
            let tibia = tibia_pose(&femur, &coords, side);
            let err = joint_coordinates(&femur, &tibia, side).unwrap_err();
            assert!(err.to_string().contains("singular"), "{err}");
            assert!(clinical_translations(&femur, &tibia).is_err());
        }
        // Just short of it, the coordinates are still finite and exact enough.
        let near = JointCoordinates::from_deg(20.0, 89.9, 10.0, 1.0, 2.0, 3.0);
        let back = joint_coordinates(&femur, &tibia_pose(&femur, &near, side), side).unwrap();
        assert_coords_close(&back, &near, 1e-8, "0.1° from singular");
    }
}
