//! What one exported frame shows — body poses, ligament tensions, per-vertex penetration of
//! the tibial plates, its flexion angle and protocol step — computed from a model at a pose.
//! GPU-free: the renderer turns a [`FrameContent`] into pixels (`export::render`).

use std::str::FromStr;

use nalgebra::{Point3, Vector3};

use crate::anatomy::frames::BoneFrame;
use crate::anatomy::jcs;
use crate::mechanics::contact::{BodyPoses, DepthRate, TibiofemoralContact};
use crate::mechanics::ligament::{LigamentParameters, ligament_state, path_length_mm};
use crate::model::{Body, KneeModel};
use crate::{Error, Result, bail};

/// Most frames one sweep may ask for: a typo like `0:90:0.0001` should fail, not fill a disk.
pub const MAX_FRAMES: usize = 100_000;

/// `--flexion FROM:TO:STEP`: flexion angles from FROM towards TO in steps of STEP degrees,
/// TO included when a whole number of steps reaches it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlexionSweep {
    pub from_deg: f64,
    pub to_deg: f64,
    /// Size of one step, > 0; the direction comes from FROM and TO.
    pub step_deg: f64,
}

impl FromStr for FlexionSweep {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        let parts: Vec<&str> = s.split(':').collect();
        let [from, to, step] = parts[..] else {
            bail!("flexion sweep '{s}' is not FROM:TO:STEP in degrees (e.g. 0:90:5)");
        };
        let number = |what: &str, text: &str| -> Result<f64> {
            match text.trim().parse::<f64>() {
                Ok(v) if v.is_finite() => Ok(v),
                _ => bail!("flexion sweep '{s}': {what} '{text}' is not a number of degrees"),
            }
        };
        let sweep = FlexionSweep {
            from_deg: number("FROM", from)?,
            to_deg: number("TO", to)?,
            step_deg: number("STEP", step)?,
        };
        if sweep.step_deg <= 0.0 {
            bail!("flexion sweep '{s}': STEP must be > 0 degrees");
        }
        let count = sweep.count_f64();
        if count > MAX_FRAMES as f64 {
            bail!("flexion sweep '{s}' makes {count:.0} frames; at most {MAX_FRAMES}");
        }
        Ok(sweep)
    }
}

impl FlexionSweep {
    fn count_f64(&self) -> f64 {
        // A hair of tolerance so that 0:90:0.1 includes 90 despite rounding.
        ((self.to_deg - self.from_deg).abs() / self.step_deg + 1e-9).floor() + 1.0
    }

    /// The angles, in degrees.
    pub fn angles_deg(&self) -> Vec<f64> {
        let direction = if self.to_deg < self.from_deg {
            -1.0
        } else {
            1.0
        };
        (0..self.count_f64() as usize)
            .map(|i| self.from_deg + direction * self.step_deg * i as f64)
            .collect()
    }
}

/// One exported frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameContent {
    /// Protocol step (0-based).
    pub step: usize,
    pub flexion_deg: f64,
    /// The protocol line of the overlay, e.g. `step 3/10 · flexing`.
    pub caption: String,
    pub poses: BodyPoses,
    /// Tension of each of the model's ligaments (N), in `model.file.ligaments` order.
    pub ligament_forces_n: Vec<f64>,
    /// Penetration of each vertex of the medial and lateral tibial plates (mm), indexed by
    /// `mechanics::contact::Compartment::index`, in the model's mesh vertex order.
    pub penetration_mm: [Vec<f32>; 2],
}

/// The anatomical frames of a model's femur and tibia at the MRI pose, from `model.toml`.
pub fn model_bone_frames(model: &KneeModel) -> Result<[BoneFrame; 2]> {
    // The lead's `trajectory::ModelFrames::of` replaces this once it lands.
    let frame = |name: &str| -> Result<BoneFrame> {
        let entry = model.file.frames.get(name).ok_or_else(|| {
            Error::invalid(format!(
                "the model has no {name} frame in model.toml (re-import it)"
            ))
        })?;
        BoneFrame::from_axes(
            Point3::from(entry.origin_mm),
            Vector3::from(entry.x_axis),
            Vector3::from(entry.y_axis),
            Vector3::from(entry.z_axis),
        )
        .map_err(|e| Error::invalid(format!("model.toml {name} frame: {e}")))
    };
    Ok([frame("femur")?, frame("tibia")?])
}

/// What a frame needs from the model's mechanics: the contact model (for penetration) and
/// each ligament's law (for tension), built once per export.
#[derive(Debug)]
pub struct FrameMechanics {
    contact: TibiofemoralContact,
    /// `None` for a disabled ligament (it carries no force).
    ligaments: Vec<Option<LigamentParameters>>,
    frames: [BoneFrame; 2],
}

impl FrameMechanics {
    pub fn new(model: &KneeModel) -> Result<FrameMechanics> {
        let ligaments = model
            .file
            .ligaments
            .iter()
            .map(|ligament| {
                if !ligament.enabled {
                    return Ok(None);
                }
                let path: Vec<Point3<f64>> = ligament
                    .path
                    .iter()
                    .map(|a| Point3::from(a.position_mm))
                    .collect();
                // The MRI pose is the knee at full extension, where paper Eq. 3 fixes the
                // slack length L0 = L_e / (1 + ε_ref).
                LigamentParameters::from_model(ligament, path_length_mm(&path)).map(Some)
            })
            .collect::<Result<_>>()?;
        Ok(FrameMechanics {
            contact: TibiofemoralContact::from_model(model)?,
            ligaments,
            frames: model_bone_frames(model)?,
        })
    }

    /// Tension of each ligament (N) with the bodies at `poses`; 0 for a disabled one.
    pub fn ligament_forces_n(&self, model: &KneeModel, poses: &BodyPoses) -> Result<Vec<f64>> {
        model
            .file
            .ligaments
            .iter()
            .zip(&self.ligaments)
            .map(|(ligament, params)| {
                let Some(params) = params else {
                    return Ok(0.0);
                };
                let path: Vec<Point3<f64>> = ligament
                    .path
                    .iter()
                    .map(|a| {
                        let pose = match a.body {
                            Body::Femur => &poses.femur,
                            Body::Tibia | Body::Fibula => &poses.tibia,
                        };
                        pose * Point3::from(a.position_mm)
                    })
                    .collect();
                ligament_state(&path, params)
                    .map(|s| s.force_n)
                    .map_err(|e| Error::invalid(format!("ligament '{}': {e}", ligament.name)))
            })
            .collect()
    }

    /// Per-vertex penetration of both tibial plates (mm) at `poses`, from the contact model
    /// (quasi-static; about 1 ms).
    pub fn penetration_mm(&mut self, poses: &BodyPoses) -> Result<[Vec<f32>; 2]> {
        let patches = self.contact.evaluate(
            poses,
            &Point3::origin(),
            [DepthRate::Static, DepthRate::Static],
        )?;
        Ok(patches.map(|p| p.penetration_mm.iter().map(|&d| d as f32).collect()))
    }

    /// HOOK(solver): the poses at `flexion_deg` with the other five joint coordinates held
    /// at their MRI-pose values and the femur fixed — a rotation of the tibia about the
    /// femoral X axis, not an equilibrium. Replace by the solver's passive-flexion states
    /// (`kneesim::solver`) when it lands; `kneesim render --flexion` says it is this.
    pub fn poses_at_flexion(&self, model: &KneeModel, flexion_deg: f64) -> Result<BodyPoses> {
        let [femur, tibia] = &self.frames;
        let side = model.file.side;
        let mut coordinates = jcs::joint_coordinates(femur, tibia, side)?;
        coordinates.flexion = flexion_deg.to_radians();
        let identity = nalgebra::Isometry3::identity();
        Ok(BodyPoses {
            femur: identity,
            tibia: jcs::tibia_body_pose(&identity, femur, tibia, &coordinates, side),
        })
    }

    /// The MRI pose's flexion angle (degrees).
    pub fn mri_flexion_deg(&self, model: &KneeModel) -> Result<f64> {
        let [femur, tibia] = &self.frames;
        Ok(jcs::joint_coordinates(femur, tibia, model.file.side)?.flexion_deg())
    }

    /// A frame at `poses`, ligament tensions and penetration computed there.
    pub fn frame_at(
        &mut self,
        model: &KneeModel,
        poses: BodyPoses,
        step: usize,
        flexion_deg: f64,
        caption: String,
    ) -> Result<FrameContent> {
        Ok(FrameContent {
            step,
            flexion_deg,
            caption,
            ligament_forces_n: self.ligament_forces_n(model, &poses)?,
            penetration_mm: self.penetration_mm(&poses)?,
            poses,
        })
    }

    /// The frames of a flexion sweep at the [`FrameMechanics::poses_at_flexion`] poses.
    pub fn sweep_frames(
        &mut self,
        model: &KneeModel,
        sweep: &FlexionSweep,
    ) -> Result<Vec<FrameContent>> {
        let angles = sweep.angles_deg();
        let total = angles.len();
        angles
            .iter()
            .enumerate()
            .map(|(step, &flexion_deg)| {
                let poses = self.poses_at_flexion(model, flexion_deg)?;
                let caption = format!("step {}/{total} · rigid flexion", step + 1);
                self.frame_at(model, poses, step, flexion_deg, caption)
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sweeps_include_their_end_and_go_either_way() {
        let s: FlexionSweep = "0:90:45".parse().unwrap();
        assert_eq!(s.angles_deg(), vec![0.0, 45.0, 90.0]);
        let s: FlexionSweep = "90:0:30".parse().unwrap();
        assert_eq!(s.angles_deg(), vec![90.0, 60.0, 30.0, 0.0]);
        let s: FlexionSweep = "0:1:0.1".parse().unwrap();
        assert_eq!(s.angles_deg().len(), 11);
        let s: FlexionSweep = "10:20:3".parse().unwrap();
        assert_eq!(s.angles_deg(), vec![10.0, 13.0, 16.0, 19.0]);
        let s: FlexionSweep = "30:30:5".parse().unwrap();
        assert_eq!(s.angles_deg(), vec![30.0]);
    }

    #[test]
    fn bad_sweeps_are_one_line_errors() {
        for (text, needle) in [
            ("0:90", "FROM:TO:STEP"),
            ("0:90:5:1", "FROM:TO:STEP"),
            ("a:90:5", "FROM 'a'"),
            ("0:inf:5", "TO 'inf'"),
            ("0:90:0", "STEP must be > 0"),
            ("0:90:-5", "STEP must be > 0"),
            ("0:90:0.00001", "at most"),
        ] {
            let e = text.parse::<FlexionSweep>().unwrap_err().to_string();
            assert!(e.contains(needle), "{text}: {e}");
            assert!(!e.contains('\n'), "{e}");
        }
    }
}
