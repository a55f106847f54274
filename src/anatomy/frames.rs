//! Anatomical bone frames of the femur and the tibia (paper §2.1.1, after Grood & Suntay 1983,
//! J Biomech Eng 105:136–144).
//!
//! Every frame is right-handed and, whichever knee it is, points the same way anatomically:
//!
//! | axis | direction                  | right knee | left knee |
//! |------|----------------------------|------------|-----------|
//! | X    | towards the subject's right | lateral    | medial    |
//! | Y    | anterior                   | anterior   | anterior  |
//! | Z    | proximal                   | proximal   | proximal  |
//!
//! Z is the bone's long axis (femur: Ofem → hip centre; tibia: ankle centre → Otib). X is the
//! medial → lateral landmark direction (femur: Mppc → Lppc; tibia: Mctc → Lctc) with its
//! component along Z removed, negated on a left knee so that it still points to the
//! subject's right; Y = Z × X. Read literally, the paper's cross-product order
//! (X = Z × Y) would make X point medially on a right knee and the frame left-handed; we
//! keep the anatomical directions of the table instead, which is what the joint coordinate
//! system of [`super::jcs`] needs to give the same numbers for mirrored knees.
//!
//! In LPS world coordinates (x towards the patient's left) "the subject's right" is −x, so a
//! typical frame has X ≈ −x, Y ≈ −y and Z ≈ +z.

use crate::model::Side;
use crate::{Error, Result};
use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// Smallest length, in the input's units, that two landmarks may be apart.
const MIN_SEPARATION: f64 = 1e-9;

/// Smallest sine of the angle between the medial–lateral direction and the long axis.
const MIN_SINE: f64 = 1e-6;

/// A bone's anatomical frame: world = origin + rotation · local.
///
/// The columns of `rotation` are the X, Y and Z axes in world coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoneFrame {
    pub origin: Point3<f64>,
    pub rotation: Rotation3<f64>,
}

/// +1 where lateral is +X (right knee), −1 where it is −X (left knee).
pub(crate) fn lateral_sign(side: Side) -> f64 {
    match side {
        Side::Right => 1.0,
        Side::Left => -1.0,
    }
}

impl BoneFrame {
    /// A frame from its origin and rotation (columns = X, Y, Z in world coordinates).
    pub fn new(origin: Point3<f64>, rotation: Rotation3<f64>) -> Self {
        BoneFrame { origin, rotation }
    }

    /// The femoral frame (paper §2.1.1): origin `ofem`, Z from `ofem` towards `proximal`
    /// (the hip centre Chip, or any point up the femoral shaft), X from the medial
    /// (`mppc`) to the lateral (`lppc`) posterior condyle, made perpendicular to Z and
    /// pointed to the subject's right.
    pub fn femur(
        ofem: Point3<f64>,
        proximal: Point3<f64>,
        mppc: Point3<f64>,
        lppc: Point3<f64>,
        side: Side,
    ) -> Result<Self> {
        Self::from_landmarks("femoral", ofem, proximal - ofem, lppc - mppc, side)
    }

    /// The tibial frame (paper §2.1.1): origin `otib`, Z from `distal` (the ankle centre
    /// Cank, or any point down the tibial shaft) towards `otib`, X from the medial (`mctc`)
    /// to the lateral (`lctc`) tibial condyle centre, made perpendicular to Z and pointed to
    /// the subject's right.
    pub fn tibia(
        otib: Point3<f64>,
        distal: Point3<f64>,
        mctc: Point3<f64>,
        lctc: Point3<f64>,
        side: Side,
    ) -> Result<Self> {
        Self::from_landmarks("tibial", otib, otib - distal, lctc - mctc, side)
    }

    fn from_landmarks(
        bone: &str,
        origin: Point3<f64>,
        long_axis: Vector3<f64>,
        medial_to_lateral: Vector3<f64>,
        side: Side,
    ) -> Result<Self> {
        if !origin.coords.iter().all(|c| c.is_finite()) {
            return Err(Error::invalid(format!(
                "{bone} frame: origin is not finite"
            )));
        }
        let z = unit(long_axis).ok_or_else(|| {
            Error::invalid(format!(
                "{bone} frame: the long-axis landmarks coincide (or are not finite)"
            ))
        })?;
        let ml_len = medial_to_lateral.norm();
        if !(ml_len.is_finite() && ml_len > MIN_SEPARATION) {
            return Err(Error::invalid(format!(
                "{bone} frame: the medial and lateral landmarks coincide (or are not finite)"
            )));
        }
        let across = medial_to_lateral - z * medial_to_lateral.dot(&z);
        if across.norm() <= MIN_SINE * ml_len {
            return Err(Error::invalid(format!(
                "{bone} frame: the medial–lateral direction is parallel to the long axis"
            )));
        }
        let x = across.normalize() * lateral_sign(side);
        let y = z.cross(&x);
        Ok(BoneFrame {
            origin,
            rotation: Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z])),
        })
    }

    /// A frame from three approximate axes: Z is kept in direction, X is made perpendicular
    /// to it (Gram–Schmidt), Y = Z × X. `y` only has to agree in handedness: the error is
    /// returned when (x, y, z) is left-handed or degenerate (a zero or non-finite axis, X
    /// parallel to Z, or Y in the X–Z plane).
    pub fn from_axes(
        origin: Point3<f64>,
        x: Vector3<f64>,
        y: Vector3<f64>,
        z: Vector3<f64>,
    ) -> Result<Self> {
        if !origin.coords.iter().all(|c| c.is_finite()) {
            return Err(Error::invalid("bone frame: origin is not finite"));
        }
        let (Some(xu), Some(yu), Some(zu)) = (unit(x), unit(y), unit(z)) else {
            return Err(Error::invalid("bone frame: an axis is zero or not finite"));
        };
        let across = xu - zu * xu.dot(&zu);
        if across.norm() <= MIN_SINE {
            return Err(Error::invalid("bone frame: the X axis is parallel to Z"));
        }
        let triple = xu.cross(&yu).dot(&zu);
        if triple <= MIN_SINE {
            return Err(Error::invalid(if triple < -MIN_SINE {
                "bone frame: the axes are left-handed"
            } else {
                "bone frame: the axes are coplanar"
            }));
        }
        let x = across.normalize();
        let y = zu.cross(&x);
        Ok(BoneFrame {
            origin,
            rotation: Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, zu])),
        })
    }

    /// The X axis (the subject's right) in world coordinates.
    pub fn axis_x(&self) -> Vector3<f64> {
        self.rotation.matrix().column(0).into_owned()
    }

    /// The Y axis (anterior) in world coordinates.
    pub fn axis_y(&self) -> Vector3<f64> {
        self.rotation.matrix().column(1).into_owned()
    }

    /// The Z axis (proximal) in world coordinates.
    pub fn axis_z(&self) -> Vector3<f64> {
        self.rotation.matrix().column(2).into_owned()
    }

    /// A point given in this frame, in world coordinates.
    pub fn to_world(&self, local: &Point3<f64>) -> Point3<f64> {
        self.origin + self.rotation * local.coords
    }

    /// A world point, in this frame's coordinates.
    pub fn to_local(&self, world: &Point3<f64>) -> Point3<f64> {
        Point3::from(self.rotation.inverse() * (world - self.origin))
    }

    /// A direction given in this frame, in world coordinates.
    pub fn vector_to_world(&self, local: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * local
    }

    /// A world direction, in this frame's coordinates.
    pub fn vector_to_local(&self, world: &Vector3<f64>) -> Vector3<f64> {
        self.rotation.inverse() * world
    }

    /// The frame as the rigid map local → world.
    pub fn as_isometry(&self) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::from(self.origin.coords),
            UnitQuaternion::from_rotation_matrix(&self.rotation),
        )
    }

    /// This frame carried by a rigid motion: `self` fixed in a body whose pose is `pose`
    /// gives the returned frame in world coordinates.
    pub fn transformed(&self, pose: &Isometry3<f64>) -> BoneFrame {
        BoneFrame {
            origin: pose * self.origin,
            rotation: pose.rotation.to_rotation_matrix() * self.rotation,
        }
    }
}

/// `v` normalised, or `None` when it is (nearly) zero or not finite.
fn unit(v: Vector3<f64>) -> Option<Vector3<f64>> {
    let n = v.norm();
    (n.is_finite() && n > MIN_SEPARATION).then(|| v / n)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(x: f64, y: f64, z: f64) -> Point3<f64> {
        Point3::new(x, y, z)
    }

    fn assert_vec_close(a: Vector3<f64>, b: Vector3<f64>, tol: f64) {
        assert!((a - b).norm() < tol, "{a:?} vs {b:?}");
    }

    fn assert_proper_rotation(f: &BoneFrame) {
        let m = f.rotation.matrix();
        assert!((m.transpose() * m - Matrix3::identity()).norm() < 1e-12);
        assert!((m.determinant() - 1.0).abs() < 1e-12);
    }

    /// A right knee in RAS-like coordinates (x right = lateral, y anterior, z up): the
    /// frame's axes are the world axes up to the tilt of the landmarks.
    #[test]
    fn femur_frame_of_a_right_knee_in_ras_points_right_anterior_proximal() {
        let f = BoneFrame::femur(
            p(0.0, 0.0, 0.0),
            p(0.0, 0.0, 400.0),
            p(-20.0, -10.0, 5.0),
            p(25.0, -10.0, 5.0),
            Side::Right,
        )
        .unwrap();
        assert_proper_rotation(&f);
        assert_vec_close(f.axis_x(), Vector3::x(), 1e-12);
        assert_vec_close(f.axis_y(), Vector3::y(), 1e-12);
        assert_vec_close(f.axis_z(), Vector3::z(), 1e-12);
    }

    /// The medial → lateral direction is only projected: its component along Z is dropped,
    /// Z keeps the direction of the shaft.
    #[test]
    fn tibia_frame_keeps_z_and_projects_the_medial_lateral_direction() {
        let f = BoneFrame::tibia(
            p(0.0, 0.0, 0.0),
            p(0.0, -30.0, -400.0),
            p(-20.0, 0.0, -3.0),
            p(20.0, 0.0, 3.0),
            Side::Right,
        )
        .unwrap();
        assert_proper_rotation(&f);
        let z = Vector3::new(0.0, 30.0, 400.0).normalize();
        assert_vec_close(f.axis_z(), z, 1e-12);
        let ml = Vector3::new(40.0, 0.0, 6.0);
        let x = (ml - z * ml.dot(&z)).normalize();
        assert_vec_close(f.axis_x(), x, 1e-12);
        assert_vec_close(f.axis_y(), z.cross(&x), 1e-12);
        assert!(f.axis_y().y > 0.99, "Y is anterior: {:?}", f.axis_y());
    }

    /// A left knee in RAS: lateral is −x, yet X still points to +x (the subject's right,
    /// medial on this knee) and Y still anterior.
    #[test]
    fn left_knee_x_points_to_the_subjects_right_which_is_medial() {
        let f = BoneFrame::femur(
            p(0.0, 0.0, 0.0),
            p(0.0, 0.0, 400.0),
            p(20.0, -10.0, 5.0),
            p(-25.0, -10.0, 5.0),
            Side::Left,
        )
        .unwrap();
        assert_proper_rotation(&f);
        assert_vec_close(f.axis_x(), Vector3::x(), 1e-12);
        assert_vec_close(f.axis_y(), Vector3::y(), 1e-12);
    }

    #[test]
    fn degenerate_landmarks_are_errors() {
        let o = p(0.0, 0.0, 0.0);
        let up = p(0.0, 0.0, 400.0);
        let m = p(-20.0, 0.0, 0.0);
        let l = p(20.0, 0.0, 0.0);
        let msg = |r: Result<BoneFrame>| r.unwrap_err().to_string();
        assert!(msg(BoneFrame::femur(o, o, m, l, Side::Right)).contains("long-axis"));
        assert!(msg(BoneFrame::femur(o, up, m, m, Side::Right)).contains("coincide"));
        let along = msg(BoneFrame::tibia(o, p(0.0, 0.0, -400.0), o, up, Side::Left));
        assert!(along.contains("parallel"), "{along}");
        let nan = BoneFrame::femur(o, p(f64::NAN, 0.0, 1.0), m, l, Side::Right);
        assert!(nan.is_err());
    }

    #[test]
    fn from_axes_reorthonormalises_from_z_then_x() {
        let z = Vector3::new(0.1, 0.0, 2.0);
        let x = Vector3::new(3.0, 0.2, 0.5);
        let y = Vector3::new(0.0, 1.0, 0.3);
        let f = BoneFrame::from_axes(p(1.0, 2.0, 3.0), x, y, z).unwrap();
        assert_proper_rotation(&f);
        let zu = z.normalize();
        assert_vec_close(f.axis_z(), zu, 1e-12);
        assert_vec_close(f.axis_x(), (x - zu * x.dot(&zu)).normalize(), 1e-12);
        assert!(f.axis_y().dot(&y.normalize()) > 0.9);
    }

    #[test]
    fn from_axes_rejects_left_handed_and_degenerate_axes() {
        let o = p(0.0, 0.0, 0.0);
        let (x, y, z) = (Vector3::x(), Vector3::y(), Vector3::z());
        let err = |r: Result<BoneFrame>| r.unwrap_err().to_string();
        assert!(err(BoneFrame::from_axes(o, x, -y, z)).contains("left-handed"));
        assert!(err(BoneFrame::from_axes(o, z, y, z)).contains("parallel"));
        assert!(err(BoneFrame::from_axes(o, x, x, z)).contains("coplanar"));
        assert!(err(BoneFrame::from_axes(o, x, Vector3::zeros(), z)).contains("zero"));
    }

    #[test]
    fn world_and_local_are_inverse_and_match_the_isometry() {
        let rotation = Rotation3::from_axis_angle(&Vector3::z_axis(), 0.5)
            * Rotation3::from_axis_angle(&Vector3::x_axis(), -0.3);
        let f = BoneFrame::new(p(10.0, -5.0, 2.0), rotation);
        let local = p(1.0, 2.0, 3.0);
        let world = f.to_world(&local);
        assert_vec_close(
            world.coords,
            p(10.0, -5.0, 2.0).coords + rotation * local.coords,
            1e-12,
        );
        assert_vec_close(f.to_local(&world).coords, local.coords, 1e-12);
        assert_vec_close((f.as_isometry() * local).coords, world.coords, 1e-12);
        // X of the frame is the world image of the local unit x.
        assert_vec_close(f.vector_to_world(&Vector3::x()), f.axis_x(), 1e-15);
        assert_vec_close(f.vector_to_local(&f.axis_y()), Vector3::y(), 1e-12);
        // A pure translation of the body moves the origin only.
        let moved = f.transformed(&Isometry3::translation(1.0, 0.0, 0.0));
        assert_vec_close(moved.origin.coords, Vector3::new(11.0, -5.0, 2.0), 1e-12);
        assert_eq!(moved.rotation, f.rotation);
    }
}
