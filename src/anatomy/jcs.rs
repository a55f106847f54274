//! The Grood & Suntay joint coordinate system of the tibiofemoral joint (paper §2.1.2; Grood
//! & Suntay 1983, J Biomech Eng 105:136–144).
//!
//! Three joint axes: the femoral X axis X_F (fixed in the femur), the tibial Z axis Z_T (fixed
//! in the tibia) and the floating axis F = Z_T × X_F / |Z_T × X_F|, perpendicular to both.
//! Flexion–extension turns about X_F, abduction–adduction about F, external–internal rotation
//! about Z_T. The joint translation H runs from the femoral to the tibial origin; its
//! components in the (non-orthogonal) basis (X_F, F, Z_T) are the joint translations S1, S2,
//! S3, and its projections onto the three axes are the clinical translations q1, q2, q3
//! (q2 = S2 always, because F is perpendicular to the other two).
//!
//! With the bone frames of [`super::frames`] (right-handed, X to the subject's right, Y
//! anterior, Z proximal, on either knee) the relative rotation of the tibia in the femoral
//! frame is exactly an X–Y–Z Cardan sequence,
//!
//! ```text
//! R_Fᵀ R_T = R_x(a) · R_y(b) · R_z(c),
//! ```
//!
//! whose intermediate Y axis is the floating axis F, and b is the paper's ab/adduction angle
//! π/2 − β, β being the angle between X_F and Z_T. The singular pose is b = ±90° (X_F ∥ Z_T),
//! where F, and with it the split between flexion and rotation, is undefined: it is an error.
//!
//! # Sign conventions
//!
//! The clinical coordinates mean the same on a left and a right knee, so a knee and its mirror
//! image give the same numbers. They follow from the raw Cardan angles a, b, c and the raw
//! components S1, S2, S3 by the side flag:
//!
//! | coordinate (translation alias)    | positive: tibia relative to femur  | axis | right | left |
//! |-----------------------------------|------------------------------------|------|-------|------|
//! | `flexion`                         | knee bends, distal tibia posterior | X_F  | −a    | −a   |
//! | `abduction`                       | valgus, distal tibia lateral       | F    | −b    | +b   |
//! | `external_rotation`               | tibial tuberosity turns lateral    | Z_T  | −c    | +c   |
//! | `s1_mm` (`medial_lateral_mm`)     | tibial origin lateral              | X_F  | +S1   | −S1  |
//! | `s2_mm` (`anterior_posterior_mm`) | tibial origin anterior             | F    | +S2   | +S2  |
//! | `s3_mm` (`superior_inferior_mm`)  | tibial origin superior             | Z_T  | +S3   | +S3  |
//!
//! a, b, c are the raw Cardan angles above and S1, S2, S3 the raw components of H. The
//! aliases are the fields of [`AnatomicalTranslations`], from the projections q1, q2, q3 with
//! the same signs (+q1 on a right knee, −q1 on a left one; q2 and q3 as they are).
//!
//! Why: X points to the subject's right on both knees, so a sagittal-plane motion (flexion,
//! anterior drawer, superior shift) has one sign for both, while a motion towards or about
//! "lateral" changes sign with the side, as in Grood & Suntay's side-dependent formulas.
//! Flexion is a rotation about −X_F (with Z proximal and Y anterior, turning about +X would
//! swing the distal tibia anteriorly). Angles are radians; the `_deg` methods are for output.

use super::frames::{BoneFrame, lateral_sign};
use crate::model::Side;
use crate::{Error, Result};
use nalgebra::{Isometry3, Rotation3, Vector3};
use serde::{Deserialize, Serialize};

/// |Z_T × X_F| below which the pose is singular (abduction within ~1e-9 rad of ±90°).
const SINGULAR_SINE: f64 = 1e-9;

/// The six Grood & Suntay joint coordinates, in the clinical signs of the module table.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct JointCoordinates {
    /// Flexion (+) / extension (−) about X_F, radians.
    pub flexion: f64,
    /// Abduction (valgus, +) / adduction (varus, −) about the floating axis, radians.
    pub abduction: f64,
    /// External (+) / internal (−) rotation of the tibia about Z_T, radians.
    pub external_rotation: f64,
    /// S1: component of H along X_F in the basis (X_F, F, Z_T), lateral positive, mm.
    pub s1_mm: f64,
    /// S2: component of H along F, anterior positive, mm.
    pub s2_mm: f64,
    /// S3: component of H along Z_T, superior positive, mm.
    pub s3_mm: f64,
}

impl JointCoordinates {
    /// Coordinates from angles in degrees and translations in millimetres.
    pub fn from_deg(
        flexion_deg: f64,
        abduction_deg: f64,
        external_rotation_deg: f64,
        s1_mm: f64,
        s2_mm: f64,
        s3_mm: f64,
    ) -> Self {
        JointCoordinates {
            flexion: flexion_deg.to_radians(),
            abduction: abduction_deg.to_radians(),
            external_rotation: external_rotation_deg.to_radians(),
            s1_mm,
            s2_mm,
            s3_mm,
        }
    }

    pub fn flexion_deg(&self) -> f64 {
        self.flexion.to_degrees()
    }

    pub fn abduction_deg(&self) -> f64 {
        self.abduction.to_degrees()
    }

    pub fn external_rotation_deg(&self) -> f64 {
        self.external_rotation.to_degrees()
    }
}

/// The clinical translations: projections of H onto X_F, F and Z_T, in the frames' own signs
/// (q1 towards the subject's right, q2 anterior, q3 proximal), mm.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ClinicalTranslations {
    /// H · X_F: towards the subject's right (lateral on a right knee, medial on a left).
    pub q1_mm: f64,
    /// H · F: anterior (the drawer); equal to S2.
    pub q2_mm: f64,
    /// H · Z_T: along the tibial axis, proximal.
    pub q3_mm: f64,
}

/// The clinical translations in side-independent signs (see the module table), mm.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct AnatomicalTranslations {
    /// Lateral (+) / medial (−) shift of the tibia (thrust).
    pub medial_lateral_mm: f64,
    /// Anterior (+) / posterior (−) shift of the tibia (drawer).
    pub anterior_posterior_mm: f64,
    /// Superior (+) / inferior (−) shift of the tibia along its axis.
    pub superior_inferior_mm: f64,
}

impl ClinicalTranslations {
    /// The same translations with signs that mean the same on both knees.
    pub fn anatomical(&self, side: Side) -> AnatomicalTranslations {
        AnatomicalTranslations {
            medial_lateral_mm: lateral_sign(side) * self.q1_mm,
            anterior_posterior_mm: self.q2_mm,
            superior_inferior_mm: self.q3_mm,
        }
    }
}

/// The joint axes of a pose: X_F, the unit floating axis F and Z_T, with |Z_T × X_F|.
struct JointAxes {
    x_f: Vector3<f64>,
    f: Vector3<f64>,
    z_t: Vector3<f64>,
    /// |Z_T × X_F| = cos b.
    cos_b: f64,
}

fn joint_axes(femur: &BoneFrame, tibia: &BoneFrame) -> Result<JointAxes> {
    let finite = |b: &BoneFrame| {
        b.origin.coords.iter().all(|c| c.is_finite())
            && b.rotation.matrix().iter().all(|c| c.is_finite())
    };
    if !finite(femur) || !finite(tibia) {
        return Err(Error::invalid(
            "joint coordinates: a bone frame is not finite",
        ));
    }
    let x_f = femur.axis_x();
    let z_t = tibia.axis_z();
    let f = z_t.cross(&x_f);
    let cos_b = f.norm();
    if cos_b < SINGULAR_SINE {
        return Err(Error::invalid(
            "joint coordinates: singular pose, the femoral X axis is parallel to the tibial \
             Z axis (abduction ±90°), so the floating axis is undefined",
        ));
    }
    Ok(JointAxes {
        x_f,
        f: f / cos_b,
        z_t,
        cos_b,
    })
}

/// The six joint coordinates of the tibia relative to the femur.
///
/// Errors at the singular pose (X_F parallel to Z_T) and for non-finite frames. Both frames
/// are assumed right-handed orthonormal as built by [`BoneFrame`]'s constructors.
pub fn joint_coordinates(
    femur: &BoneFrame,
    tibia: &BoneFrame,
    side: Side,
) -> Result<JointCoordinates> {
    let JointAxes { x_f, f, z_t, cos_b } = joint_axes(femur, tibia)?;
    // F = R_F R_x(a) ŷ = cos a · Y_F + sin a · Z_F.
    let a = f.dot(&femur.axis_z()).atan2(f.dot(&femur.axis_y()));
    // Z_T = sin b · X_F + cos b · (R_F R_x(a) ẑ), with cos b = |Z_T × X_F| > 0.
    let sin_b = z_t.dot(&x_f);
    let b = sin_b.atan2(cos_b);
    // F = R_T R_z(−c) ŷ = sin c · X_T + cos c · Y_T.
    let c = f.dot(&tibia.axis_x()).atan2(f.dot(&tibia.axis_y()));
    // H = S1 X_F + S2 F + S3 Z_T; F is perpendicular to X_F and Z_T, X_F · Z_T = sin b.
    let h = tibia.origin - femur.origin;
    let (hx, hz) = (h.dot(&x_f), h.dot(&z_t));
    let det = cos_b * cos_b;
    let s1 = (hx - sin_b * hz) / det;
    let s3 = (hz - sin_b * hx) / det;
    let side_sign = lateral_sign(side);
    Ok(JointCoordinates {
        flexion: -a,
        abduction: -side_sign * b,
        external_rotation: -side_sign * c,
        s1_mm: side_sign * s1,
        s2_mm: h.dot(&f),
        s3_mm: s3,
    })
}

/// The tibial frame placed by six joint coordinates relative to `femur`: the inverse of
/// [`joint_coordinates`]. R_T = R_F · R_x(a) · R_y(b) · R_z(c) with the raw angles of the
/// module table, and origin O_F + S1 X_F + S2 F + S3 Z_T.
///
/// Any coordinates give a frame; they come back unchanged from [`joint_coordinates`] when
/// flexion and external rotation are in (−π, π] and |abduction| < π/2.
pub fn tibia_pose(femur: &BoneFrame, coords: &JointCoordinates, side: Side) -> BoneFrame {
    let side_sign = lateral_sign(side);
    let a = -coords.flexion;
    let b = -side_sign * coords.abduction;
    let c = -side_sign * coords.external_rotation;
    let after_flexion = femur.rotation * Rotation3::from_axis_angle(&Vector3::x_axis(), a);
    let floating = after_flexion * Vector3::y();
    let rotation = after_flexion
        * Rotation3::from_axis_angle(&Vector3::y_axis(), b)
        * Rotation3::from_axis_angle(&Vector3::z_axis(), c);
    let x_f = femur.axis_x();
    let z_t = rotation * Vector3::z();
    let h = x_f * (side_sign * coords.s1_mm) + floating * coords.s2_mm + z_t * coords.s3_mm;
    BoneFrame {
        origin: femur.origin + h,
        rotation,
    }
}

/// The clinical translations q1, q2, q3 (projections of H onto X_F, F, Z_T). Errors at the
/// singular pose, where F is undefined.
pub fn clinical_translations(femur: &BoneFrame, tibia: &BoneFrame) -> Result<ClinicalTranslations> {
    let axes = joint_axes(femur, tibia)?;
    let h = tibia.origin - femur.origin;
    Ok(ClinicalTranslations {
        q1_mm: h.dot(&axes.x_f),
        q2_mm: h.dot(&axes.f),
        q3_mm: h.dot(&axes.z_t),
    })
}

/// [`joint_coordinates`] of two rigid bodies: each bone frame is fixed in its body (given in
/// body coordinates) and each body has a world pose.
pub fn joint_coordinates_of_bodies(
    femur_pose: &Isometry3<f64>,
    femur_frame_local: &BoneFrame,
    tibia_pose: &Isometry3<f64>,
    tibia_frame_local: &BoneFrame,
    side: Side,
) -> Result<JointCoordinates> {
    joint_coordinates(
        &femur_frame_local.transformed(femur_pose),
        &tibia_frame_local.transformed(tibia_pose),
        side,
    )
}

/// The world pose of the tibia body that puts the joint at `coords`, given the femur body's
/// pose and both bone frames in body coordinates: the inverse of
/// [`joint_coordinates_of_bodies`].
pub fn tibia_body_pose(
    femur_pose: &Isometry3<f64>,
    femur_frame_local: &BoneFrame,
    tibia_frame_local: &BoneFrame,
    coords: &JointCoordinates,
    side: Side,
) -> Isometry3<f64> {
    let tibia_world = tibia_pose(&femur_frame_local.transformed(femur_pose), coords, side);
    tibia_world.as_isometry() * tibia_frame_local.as_isometry().inverse()
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;
    use std::f64::consts::FRAC_PI_2;

    fn rx(a: f64) -> Rotation3<f64> {
        Rotation3::from_axis_angle(&Vector3::x_axis(), a)
    }
    fn ry(b: f64) -> Rotation3<f64> {
        Rotation3::from_axis_angle(&Vector3::y_axis(), b)
    }
    fn rz(c: f64) -> Rotation3<f64> {
        Rotation3::from_axis_angle(&Vector3::z_axis(), c)
    }

    fn femur() -> BoneFrame {
        BoneFrame::new(Point3::new(4.0, -7.0, 30.0), rz(0.4) * rx(-0.2) * ry(0.1))
    }

    /// The JCS is the X–Y–Z Cardan sequence: a tibia built from R_x(a) R_y(b) R_z(c) by
    /// hand reads back as flexion −a, abduction ∓b, external rotation ∓c, and its floating
    /// axis is the once-rotated Y axis; π/2 − β equals b.
    #[test]
    fn the_jcs_is_the_xyz_cardan_sequence() {
        let (a, b, c) = (0.7, -0.3, 1.1);
        let fem = femur();
        let tib = BoneFrame::new(Point3::origin(), fem.rotation * rx(a) * ry(b) * rz(c));
        let right = joint_coordinates(&fem, &tib, Side::Right).unwrap();
        assert!((right.flexion + a).abs() < 1e-12);
        assert!((right.abduction + b).abs() < 1e-12);
        assert!((right.external_rotation + c).abs() < 1e-12);
        let left = joint_coordinates(&fem, &tib, Side::Left).unwrap();
        assert!((left.flexion + a).abs() < 1e-12);
        assert!((left.abduction - b).abs() < 1e-12);
        assert!((left.external_rotation - c).abs() < 1e-12);

        let axes = joint_axes(&fem, &tib).unwrap();
        assert!((axes.f - fem.rotation * rx(a) * Vector3::y()).norm() < 1e-12);
        let beta = fem.axis_x().dot(&tib.axis_z()).acos();
        assert!((FRAC_PI_2 - beta - b).abs() < 1e-12);
    }

    /// Under abduction the basis (X_F, F, Z_T) is oblique: q1 = S1 + S3 sin b and
    /// q3 = S3 + S1 sin b, while q2 = S2.
    #[test]
    fn joint_and_clinical_translations_differ_when_abducted() {
        let fem = femur();
        let coords = JointCoordinates::from_deg(25.0, 20.0, -5.0, 3.0, 4.0, -30.0);
        let tib = tibia_pose(&fem, &coords, Side::Right);
        let q = clinical_translations(&fem, &tib).unwrap();
        let sin_b = (-20f64).to_radians().sin(); // right knee: b = −abduction
        assert!((q.q1_mm - (3.0 + -30.0 * sin_b)).abs() < 1e-12, "{q:?}");
        assert!((q.q2_mm - 4.0).abs() < 1e-12);
        assert!((q.q3_mm - (-30.0 + 3.0 * sin_b)).abs() < 1e-12);
        assert!(q.q1_mm > 13.0, "q1 = 3 + 30 sin 20° = 13.26: {}", q.q1_mm);
        let back = joint_coordinates(&fem, &tib, Side::Right).unwrap();
        assert!((back.s1_mm - 3.0).abs() < 1e-12 && (back.s3_mm + 30.0).abs() < 1e-12);
        // On a left knee the thrust changes sign with the frame's X, not in anatomy.
        let anat = q.anatomical(Side::Left);
        assert_eq!(anat.medial_lateral_mm, -q.q1_mm);
        assert_eq!(anat.anterior_posterior_mm, q.q2_mm);
        assert_eq!(anat.superior_inferior_mm, q.q3_mm);
    }

    #[test]
    fn singular_pose_is_an_error_not_nan() {
        let fem = femur();
        // Z_T along X_F: abduction of exactly 90°.
        let tib = BoneFrame::new(Point3::origin(), fem.rotation * ry(FRAC_PI_2));
        let err = joint_coordinates(&fem, &tib, Side::Right).unwrap_err();
        assert!(err.to_string().contains("singular"), "{err}");
        assert!(clinical_translations(&fem, &tib).is_err());
        let nan = BoneFrame::new(Point3::new(f64::NAN, 0.0, 0.0), fem.rotation);
        assert!(joint_coordinates(&fem, &nan, Side::Left).is_err());
    }

    #[test]
    fn degree_helpers_convert() {
        let c = JointCoordinates::from_deg(90.0, -45.0, 30.0, 1.0, 2.0, 3.0);
        assert!((c.flexion - FRAC_PI_2).abs() < 1e-15);
        assert!((c.abduction_deg() + 45.0).abs() < 1e-12);
        assert!((c.external_rotation_deg() - 30.0).abs() < 1e-12);
        assert!((c.flexion_deg() - 90.0).abs() < 1e-12);
        assert_eq!((c.s1_mm, c.s2_mm, c.s3_mm), (1.0, 2.0, 3.0));
    }
}
