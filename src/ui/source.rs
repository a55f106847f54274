//! Where the viewer's states come from, and the worker thread that produces them.
//!
//! [`State`] and [`Trajectory`] carry the fields of the simulation result type
//! (`crate::trajectory`, landing with the solver) that the viewer reads, under the same names,
//! so that the viewer switches to the real type by changing one `use`. Until the solver lands
//! the states come from [`PrescribedFlexion`]: the tibia placed at each commanded flexion by
//! the Grood & Suntay inverse ([`tibia_body_pose`]), the other five joint coordinates held at
//! their MRI values, with the ligament law and the contact law evaluated at that pose.
//!
//! Whatever computes states (prescribed kinematics now, the equilibrium solver later) runs
//! behind one small interface, a [`Worker`]: a thread that sends [`SourceEvent`]s over a
//! channel, one state at a time, so the UI shows each as soon as it exists and never waits.

use std::sync::Arc;
use std::sync::mpsc::{Receiver, Sender, TryRecvError, channel};
use std::thread::JoinHandle;

use nalgebra::{Isometry3, Point3, Vector3};

use crate::anatomy::frames::BoneFrame;
use crate::anatomy::jcs::{
    AnatomicalTranslations, JointCoordinates, clinical_translations, joint_coordinates,
    tibia_body_pose,
};
use crate::mechanics::contact::{BodyPoses, Compartment, DepthRate, TibiofemoralContact};
use crate::mechanics::ligament::{LigamentParameters, ligament_state, path_length_mm};
use crate::model::{Body, KneeModel, Side};
use crate::{Error, Result};

/// One ligament at one state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LigamentSample {
    pub length_mm: f64,
    /// (L − L0)/L0 (paper Eq. 2); negative while slack.
    pub strain: f64,
    pub force_n: f64,
}

/// The knee at one step: joint coordinates, body poses, ligament readouts and per-vertex
/// penetration (the subset of `trajectory::State` the viewer shows).
#[derive(Debug, Clone, PartialEq)]
pub struct State {
    pub step: usize,
    pub coordinates: JointCoordinates,
    pub translations: AnatomicalTranslations,
    /// Femur and tibia relative to the MRI pose (what `trajectory::State::body_poses` gives).
    pub poses: BodyPoses,
    /// Indexed like [`Trajectory::ligaments`].
    pub ligaments: Vec<LigamentSample>,
    /// Penetration of each tibial plate vertex (mm), medial then lateral
    /// ([`Compartment::index`]), in the model mesh's vertex order.
    pub penetration_mm: Option<[Vec<f32>; 2]>,
}

impl State {
    /// The five dependent motions (paper §2.3.6), in [`crate::analysis::Motion::ALL`] order:
    /// abduction and external rotation in degrees, the three translations in mm.
    pub fn dependent_motions(&self) -> [f64; 5] {
        [
            self.coordinates.abduction_deg(),
            self.coordinates.external_rotation_deg(),
            self.translations.medial_lateral_mm,
            self.translations.anterior_posterior_mm,
            self.translations.superior_inferior_mm,
        ]
    }
}

/// A run of states.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    pub side: Side,
    pub ligaments: Vec<String>,
    pub states: Vec<State>,
}

impl Trajectory {
    pub fn ligament_index(&self, name: &str) -> Option<usize> {
        self.ligaments.iter().position(|n| n == name)
    }

    /// Smallest and largest flexion of the states (degrees), `None` without states.
    pub fn flexion_range_deg(&self) -> Option<(f64, f64)> {
        let mut flexions = self.states.iter().map(|s| s.coordinates.flexion_deg());
        let first = flexions.next()?;
        Some(flexions.fold((first, first), |(lo, hi), f| (lo.min(f), hi.max(f))))
    }

    /// The knee at `flexion_deg`: linearly interpolated between the two consecutive states
    /// whose flexions bracket it (the first such pair, i.e. the first flexing pass), or the
    /// nearest state outside the range. Poses are interpolated as rigid motions (translation
    /// lerp, rotation slerp); penetration is the nearer state's. `None` without states.
    pub fn at_flexion(&self, flexion_deg: f64) -> Option<State> {
        let flexion = |s: &State| s.coordinates.flexion_deg();
        let bracket = self.states.windows(2).find(|w| {
            let (a, b) = (flexion(&w[0]), flexion(&w[1]));
            a.min(b) <= flexion_deg && flexion_deg <= a.max(b) && a != b
        });
        let Some([a, b]) = bracket else {
            let nearest = self.states.iter().min_by(|s, t| {
                (flexion(s) - flexion_deg)
                    .abs()
                    .total_cmp(&(flexion(t) - flexion_deg).abs())
            })?;
            return Some(nearest.clone());
        };
        let t = (flexion_deg - flexion(a)) / (flexion(b) - flexion(a));
        Some(interpolate(a, b, t))
    }
}

fn lerp(a: f64, b: f64, t: f64) -> f64 {
    a + (b - a) * t
}

fn interpolate(a: &State, b: &State, t: f64) -> State {
    let (ca, cb) = (&a.coordinates, &b.coordinates);
    let (ta, tb) = (&a.translations, &b.translations);
    let pose = |p: &Isometry3<f64>, q: &Isometry3<f64>| p.lerp_slerp(q, t);
    State {
        step: if t < 0.5 { a.step } else { b.step },
        coordinates: JointCoordinates {
            flexion: lerp(ca.flexion, cb.flexion, t),
            abduction: lerp(ca.abduction, cb.abduction, t),
            external_rotation: lerp(ca.external_rotation, cb.external_rotation, t),
            s1_mm: lerp(ca.s1_mm, cb.s1_mm, t),
            s2_mm: lerp(ca.s2_mm, cb.s2_mm, t),
            s3_mm: lerp(ca.s3_mm, cb.s3_mm, t),
        },
        translations: AnatomicalTranslations {
            medial_lateral_mm: lerp(ta.medial_lateral_mm, tb.medial_lateral_mm, t),
            anterior_posterior_mm: lerp(ta.anterior_posterior_mm, tb.anterior_posterior_mm, t),
            superior_inferior_mm: lerp(ta.superior_inferior_mm, tb.superior_inferior_mm, t),
        },
        poses: BodyPoses {
            femur: pose(&a.poses.femur, &b.poses.femur),
            tibia: pose(&a.poses.tibia, &b.poses.tibia),
        },
        ligaments: a
            .ligaments
            .iter()
            .zip(&b.ligaments)
            .map(|(la, lb)| LigamentSample {
                length_mm: lerp(la.length_mm, lb.length_mm, t),
                strain: lerp(la.strain, lb.strain, t),
                force_n: lerp(la.force_n, lb.force_n, t),
            })
            .collect(),
        penetration_mm: if t < 0.5 {
            a.penetration_mm.clone()
        } else {
            b.penetration_mm.clone()
        },
    }
}

/// A bone's anatomical frame from `model.toml`'s `[frames.NAME]`.
pub fn model_frame(model: &KneeModel, name: &str) -> Result<BoneFrame> {
    let entry = model
        .file
        .frames
        .get(name)
        .ok_or_else(|| Error::invalid(format!("model.toml has no [frames.{name}]")))?;
    BoneFrame::from_axes(
        Point3::from(entry.origin_mm),
        Vector3::from(entry.x_axis),
        Vector3::from(entry.y_axis),
        Vector3::from(entry.z_axis),
    )
    .map_err(|e| Error::invalid(format!("model.toml [frames.{name}]: {e}")))
}

/// States of prescribed passive flexion: the femur fixed at its MRI pose, the tibia placed by
/// the joint coordinates of the MRI pose with the flexion replaced (no equilibrium: the
/// stand-in until the solver lands), ligaments and contact evaluated there.
pub struct PrescribedFlexion {
    side: Side,
    femur_frame: BoneFrame,
    tibia_frame: BoneFrame,
    mri_coordinates: JointCoordinates,
    /// Per model ligament: its path (body, MRI-pose point) and its law, `None` when the
    /// ligament is disabled in the model (no force).
    ligaments: Vec<(Vec<(Body, Point3<f64>)>, Option<LigamentParameters>)>,
    contact: TibiofemoralContact,
}

impl PrescribedFlexion {
    /// Slack lengths from the lengths at 0° flexion (paper Eq. 3: the reference strain is the
    /// strain at full extension).
    pub fn new(model: &KneeModel) -> Result<PrescribedFlexion> {
        let side = model.file.side;
        let femur_frame = model_frame(model, "femur")?;
        let tibia_frame = model_frame(model, "tibia")?;
        let mri_coordinates = joint_coordinates(&femur_frame, &tibia_frame, side)?;
        let mut source = PrescribedFlexion {
            side,
            femur_frame,
            tibia_frame,
            mri_coordinates,
            ligaments: Vec::new(),
            contact: TibiofemoralContact::from_model(model)?,
        };
        let extension = source.poses_at(0.0);
        for ligament in &model.file.ligaments {
            let path: Vec<_> = ligament
                .path
                .iter()
                .map(|a| (a.body, Point3::from(a.position_mm)))
                .collect();
            let params = if ligament.enabled {
                let length = path_length_mm(&posed_path(&path, &extension));
                Some(LigamentParameters::from_model(ligament, length)?)
            } else {
                None
            };
            source.ligaments.push((path, params));
        }
        Ok(source)
    }

    fn coordinates_at(&self, flexion_deg: f64) -> JointCoordinates {
        JointCoordinates {
            flexion: flexion_deg.to_radians(),
            ..self.mri_coordinates
        }
    }

    fn poses_at(&self, flexion_deg: f64) -> BodyPoses {
        let femur = Isometry3::identity();
        let tibia = tibia_body_pose(
            &femur,
            &self.femur_frame,
            &self.tibia_frame,
            &self.coordinates_at(flexion_deg),
            self.side,
        );
        BodyPoses { femur, tibia }
    }

    /// The state at `flexion_deg`, numbered `step`.
    pub fn state(&mut self, step: usize, flexion_deg: f64) -> Result<State> {
        let coordinates = self.coordinates_at(flexion_deg);
        let poses = self.poses_at(flexion_deg);
        let ligaments = self
            .ligaments
            .iter()
            .map(|(path, params)| {
                let points = posed_path(path, &poses);
                Ok(match params {
                    Some(params) => {
                        let s = ligament_state(&points, params)?;
                        LigamentSample {
                            length_mm: s.length_mm,
                            strain: s.strain,
                            force_n: s.force_n,
                        }
                    }
                    None => LigamentSample {
                        length_mm: path_length_mm(&points),
                        ..LigamentSample::default()
                    },
                })
            })
            .collect::<Result<Vec<_>>>()?;
        let tibia_world = self.tibia_frame.transformed(&poses.tibia);
        let translations =
            clinical_translations(&self.femur_frame, &tibia_world)?.anatomical(self.side);
        let contact = self.contact.evaluate(
            &poses,
            &tibia_world.origin,
            [DepthRate::Static, DepthRate::Static],
        )?;
        let penetration = Compartment::ALL.map(|c| {
            contact[c.index()]
                .penetration_mm
                .iter()
                .map(|&d| d as f32)
                .collect()
        });
        Ok(State {
            step,
            coordinates,
            translations,
            poses,
            ligaments,
            penetration_mm: Some(penetration),
        })
    }
}

fn posed_path(path: &[(Body, Point3<f64>)], poses: &BodyPoses) -> Vec<Point3<f64>> {
    path.iter()
        .map(|(body, p)| match body {
            Body::Femur => poses.femur * p,
            Body::Tibia | Body::Fibula => poses.tibia * p,
        })
        .collect()
}

/// `count` flexion angles from `from_deg` to `to_deg`, both included.
pub fn flexion_steps_deg(from_deg: f64, to_deg: f64, count: usize) -> Vec<f64> {
    match count {
        0 => Vec::new(),
        1 => vec![from_deg],
        n => (0..n)
            .map(|i| lerp(from_deg, to_deg, i as f64 / (n - 1) as f64))
            .collect(),
    }
}

/// What a [`Worker`] reports.
#[derive(Debug, Clone, PartialEq)]
pub enum SourceEvent {
    /// The next state, in order.
    State(State),
    /// No more states.
    Finished,
    /// The work stopped with this one-line error.
    Failed(String),
}

/// A thread computing states and sending them, one at a time, over a channel.
pub struct Worker {
    events: Receiver<SourceEvent>,
    thread: Option<JoinHandle<()>>,
    finished: bool,
}

impl Worker {
    /// Run `job` on its own thread; it sends states through the sender it is given. Its
    /// error, or its end, is reported after the states it sent. `wake` is called after every
    /// event (e.g. to repaint the UI).
    pub fn spawn(
        job: impl FnOnce(&dyn Fn(State) -> bool) -> Result<()> + Send + 'static,
        wake: impl Fn() + Send + 'static,
    ) -> Worker {
        let (sender, events) = channel();
        let thread = std::thread::Builder::new()
            .name("kneesim states".into())
            .spawn(move || {
                let send = |event, sender: &Sender<SourceEvent>| {
                    let delivered = sender.send(event).is_ok();
                    wake();
                    delivered
                };
                let result = job(&|state| send(SourceEvent::State(state), &sender));
                send(
                    match result {
                        Ok(()) => SourceEvent::Finished,
                        Err(e) => SourceEvent::Failed(e.to_string()),
                    },
                    &sender,
                );
            })
            .ok();
        if thread.is_none() {
            // Without a thread there is nothing to wait for; say so as an event.
            let (sender, failed) = channel();
            let _ = sender.send(SourceEvent::Failed(
                "could not start a worker thread".into(),
            ));
            return Worker {
                events: failed,
                thread: None,
                finished: false,
            };
        }
        Worker {
            events,
            thread,
            finished: false,
        }
    }

    /// Prescribed flexion of `model` at `flexion_deg`, one state per angle.
    pub fn prescribed_flexion(
        model: Arc<KneeModel>,
        flexion_deg: Vec<f64>,
        wake: impl Fn() + Send + 'static,
    ) -> Worker {
        Worker::spawn(
            move |send| {
                let mut source = PrescribedFlexion::new(&model)?;
                for (step, &angle) in flexion_deg.iter().enumerate() {
                    if !send(source.state(step, angle)?) {
                        break; // nobody listens any more
                    }
                }
                Ok(())
            },
            wake,
        )
    }

    /// The events that have arrived, without waiting.
    pub fn poll(&mut self) -> Vec<SourceEvent> {
        let mut events = Vec::new();
        loop {
            match self.events.try_recv() {
                Ok(event) => {
                    self.finished |= !matches!(event, SourceEvent::State(_));
                    events.push(event);
                }
                Err(TryRecvError::Empty) => break,
                Err(TryRecvError::Disconnected) => {
                    self.finished = true;
                    break;
                }
            }
        }
        events
    }

    /// Whether the last event (end or error) has been polled.
    pub fn is_finished(&self) -> bool {
        self.finished
    }

    /// Wait for the thread to end (after [`Worker::poll`] has seen its end, this is immediate).
    pub fn join(&mut self) {
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

impl std::fmt::Debug for Worker {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Worker")
            .field("finished", &self.finished)
            .finish_non_exhaustive()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(step: usize, flexion_deg: f64, force_n: f64) -> State {
        State {
            step,
            coordinates: JointCoordinates::from_deg(flexion_deg, 0.0, 0.0, 0.0, 0.0, 0.0),
            translations: AnatomicalTranslations::default(),
            poses: BodyPoses {
                femur: Isometry3::identity(),
                tibia: Isometry3::translation(0.0, 0.0, -flexion_deg),
            },
            ligaments: vec![LigamentSample {
                length_mm: 30.0,
                strain: 0.0,
                force_n,
            }],
            penetration_mm: None,
        }
    }

    #[test]
    fn interpolates_between_bracketing_states() {
        let trajectory = Trajectory {
            side: Side::Right,
            ligaments: vec!["aACL".into()],
            states: vec![
                state(0, 0.0, 0.0),
                state(1, 10.0, 100.0),
                state(2, 20.0, 50.0),
            ],
        };
        let s = trajectory.at_flexion(12.5).unwrap();
        assert!((s.coordinates.flexion_deg() - 12.5).abs() < 1e-9);
        assert!((s.ligaments[0].force_n - 87.5).abs() < 1e-9);
        assert!((s.poses.tibia.translation.z + 12.5).abs() < 1e-9);
        // Outside the range: the nearest state.
        assert_eq!(trajectory.at_flexion(-5.0).unwrap().step, 0);
        assert_eq!(trajectory.at_flexion(90.0).unwrap().step, 2);
        assert_eq!(trajectory.flexion_range_deg(), Some((0.0, 20.0)));
    }

    #[test]
    fn steps_include_both_ends() {
        assert_eq!(flexion_steps_deg(0.0, 90.0, 4), vec![0.0, 30.0, 60.0, 90.0]);
        assert_eq!(flexion_steps_deg(5.0, 90.0, 1), vec![5.0]);
    }
}
