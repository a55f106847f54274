//! The states of a simulation as VTK XML PolyData (`.vtp`) for ParaView and VTK-based tools:
//! per state one file per structure, posed, and one of the ligaments, with a ParaView
//! collection `knee.pvd` that holds them as the blocks of one time series. GPU-free.
//!
//! Format: VTK's XML file formats (VTK User's Guide, 11th ed., ch. 19 "VTK File Formats",
//! XML PolyData and the `Collection` file ParaView reads): little-endian raw appended data,
//! each array preceded by its byte count as a `UInt32` (`header_type="UInt32"`). Raw rather
//! than ASCII because the embedded knee is ~60 000 vertices a state (2.7 MB raw, ~6 MB as
//! text).
//!
//! Contents, in world coordinates (patient LPS millimetres, as every kneesim input):
//! - `STRUCTURE_NNNNN.vtp`: the structure's triangles at the state's pose; the tibial plates
//!   carry point data `penetration_mm` and `pressure_mpa` (the contact model at that pose,
//!   as `kneesim render --heatmap` shows them; Σ pressure × vertex area is the compartment's
//!   contact force).
//! - `ligaments_NNNNN.vtp`: one polyline per enabled ligament through its attachments, with
//!   cell data `ligament` (its row in `ligaments.csv`), `force_n` and `strain`.
//! - every file has field data `flexion_deg` and `step` (the protocol step).
//! - `states.csv`: per time step of the collection its protocol step, cycle, phase, flexion
//!   and whether it converged; `ligaments.csv`: each ligament's index and name.

use std::io::{self, Write};
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Point3};

use super::content::{StatesArgs, ligament_columns, with_contact_fields};
use crate::mesh::TriMesh;
use crate::model::KneeModel;
use crate::output::{check_output_dir, write_atomically, write_directory_atomically};
use crate::state::BodyPoses;
use crate::state::{ModelFrames, PlateFields, State};
use crate::structures::Compartment;
use crate::table::CsvText;
use crate::trajectory::Trajectory;
use crate::{Error, Result, bail};

/// `kneesim vtp`: posed meshes and ligaments of each state for ParaView.
#[derive(Debug, Clone, clap::Args)]
pub struct VtpArgs {
    #[command(flatten)]
    pub states: StatesArgs,
    /// Write every Nth state only (the first always): a 897-state simulation is ~2.4 GB at
    /// every state.
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub every: usize,
    /// Output directory (created; an earlier kneesim output there is replaced).
    #[arg(short, long, value_name = "DIR")]
    pub output: PathBuf,
}

/// What `kneesim vtp` wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct VtpReport {
    pub dir: PathBuf,
    /// Time steps written (states).
    pub states: usize,
    /// `.vtp` files written.
    pub files: usize,
}

/// The collection file ParaView opens.
pub const COLLECTION_FILE: &str = "knee.pvd";

/// Run `kneesim vtp`: load the model with `load_model(args.states.model)`, solve the sweep (or read
/// the simulation), write the files. `solving` and `progress` get (done, total) of the
/// solved angles and the written states.
pub fn run(
    args: &VtpArgs,
    load_model: impl FnOnce(Option<&Path>) -> Result<KneeModel>,
    solving: &dyn Fn(usize, usize),
    progress: &dyn Fn(usize, usize),
) -> Result<VtpReport> {
    if args.every == 0 {
        return Err(Error::file(
            &args.output,
            "--every 0: give a step of 1 or more",
        ));
    }
    check_output_dir(&args.output, &args.states.inputs())?;
    let model = args.states.load_model(load_model)?;
    let trajectory = args.states.states(&model, solving)?;
    write_series(&model, &trajectory, args.every, &args.output, progress)
}

/// Write every `every`th state of `trajectory` on `model` into `dir` (replaced atomically: a
/// failure leaves nothing half-written).
pub fn write_series(
    model: &KneeModel,
    trajectory: &Trajectory,
    every: usize,
    dir: &Path,
    progress: &dyn Fn(usize, usize),
) -> Result<VtpReport> {
    if trajectory.states.is_empty() {
        bail!("the simulation has no states to write");
    }
    let trajectory = with_contact_fields(model, trajectory)?;
    let trajectory = trajectory.as_ref();
    let columns = ligament_columns(model, trajectory)?;
    let frames = ModelFrames::of(model)?;
    let chosen: Vec<usize> = (0..trajectory.states.len()).step_by(every.max(1)).collect();
    let mut files = 0;
    write_directory_atomically(dir, |tmp| {
        let mut collection = Vec::new();
        for (t, &i) in chosen.iter().enumerate() {
            let state = &trajectory.states[i];
            let poses = state.body_poses(&frames);
            let Some(contact) = &state.plates else {
                bail!("step {}: the state has no contact fields", state.step);
            };
            let field = [
                ("flexion_deg", state.flexion_deg()),
                ("step", state.step as f64),
            ];
            for (&structure, mesh) in &model.meshes {
                let plate = Compartment::ALL
                    .iter()
                    .find(|c| c.structure() == structure)
                    .map(|c| &contact[c.index()]);
                let piece = mesh_piece(mesh, poses.of_structure(structure), plate, field);
                let file = format!("{}_{t:05}.vtp", structure.name());
                write_atomically(&tmp.join(&file), |w| piece.write(w))?;
                collection.push((t, structure.name().to_string(), file));
            }
            let piece = ligament_piece(model, &columns, state, &poses, field);
            let file = format!("ligaments_{t:05}.vtp");
            write_atomically(&tmp.join(&file), |w| piece.write(w))?;
            collection.push((t, "ligaments".to_string(), file));
            files = collection.len();
            progress(t + 1, chosen.len());
        }
        write_atomically(&tmp.join(COLLECTION_FILE), |w| {
            write_collection(w, &collection)
        })?;
        let mut states = CsvText::new([
            "timestep",
            "step",
            "cycle",
            "phase",
            "flexion_deg",
            "converged",
        ]);
        for (t, &i) in chosen.iter().enumerate() {
            let s = &trajectory.states[i];
            states.row(&[
                &t,
                &s.step,
                &s.cycle,
                &s.phase.name(),
                &s.flexion_deg(),
                &s.converged,
            ]);
        }
        let states = states.finish();
        write_atomically(&tmp.join("states.csv"), |w| w.write_all(states.as_bytes()))?;
        let mut names = CsvText::new(["ligament", "name"]);
        for (k, l) in model.file.ligaments.iter().enumerate() {
            names.row(&[&k, &l.name]);
        }
        let names = names.finish();
        write_atomically(&tmp.join("ligaments.csv"), |w| {
            w.write_all(names.as_bytes())
        })
    })?;
    Ok(VtpReport {
        dir: dir.to_path_buf(),
        states: chosen.len(),
        files,
    })
}

/// `mesh` at `pose`, with a tibial plate's contact fields.
fn mesh_piece<'a>(
    mesh: &TriMesh,
    pose: &Isometry3<f64>,
    plate: Option<&PlateFields>,
    field: [(&'a str, f64); 2],
) -> PolyData<'a> {
    let point_data = match plate {
        Some(plate) => vec![
            ("penetration_mm", plate.penetration_mm.clone()),
            ("pressure_mpa", plate.pressure_mpa.clone()),
        ],
        None => Vec::new(),
    };
    PolyData {
        points: mesh.vertices.iter().map(|v| to_f32(&(pose * v))).collect(),
        cells: Cells::Polys(mesh.triangles.iter().map(|t| t.to_vec()).collect()),
        point_data,
        cell_data: Vec::new(),
        field,
    }
}

/// One polyline per ligament the state carries (the model's ligament `k` in state column
/// `columns[k]`) along its path (wrapped over bone where the model wraps it) at `poses`, with its index, force and strain.
fn ligament_piece<'a>(
    model: &KneeModel,
    columns: &[Option<usize>],
    state: &State,
    poses: &BodyPoses,
    field: [(&'a str, f64); 2],
) -> PolyData<'a> {
    let mut points = Vec::new();
    let mut lines = Vec::new();
    let (mut index, mut force_n, mut strain) = (Vec::new(), Vec::new(), Vec::new());
    for (k, (ligament, column)) in model.file.ligaments.iter().zip(columns).enumerate() {
        let Some(sample) = column.and_then(|c| state.ligaments.get(c)) else {
            continue;
        };
        let first = points.len() as u32;
        let polyline = crate::mechanics::wrap::posed_polyline(&model.file, ligament, poses);
        points.extend(polyline.iter().map(to_f32));
        lines.push((first..points.len() as u32).collect());
        index.push(k as f32);
        force_n.push(sample.force_n as f32);
        strain.push(sample.strain as f32);
    }
    PolyData {
        points,
        cells: Cells::Lines(lines),
        point_data: Vec::new(),
        cell_data: vec![
            ("ligament", index),
            ("force_n", force_n),
            ("strain", strain),
        ],
        field,
    }
}

fn to_f32(p: &Point3<f64>) -> [f32; 3] {
    [p.x as f32, p.y as f32, p.z as f32]
}

/// The cells of a piece: triangles (or any polygons), or polylines, as point indices.
#[derive(Debug, Clone, PartialEq)]
pub enum Cells {
    Polys(Vec<Vec<u32>>),
    Lines(Vec<Vec<u32>>),
}

/// One VTK PolyData piece with scalar point and cell data and one-value field data.
#[derive(Debug, Clone, PartialEq)]
pub struct PolyData<'a> {
    pub points: Vec<[f32; 3]>,
    pub cells: Cells,
    pub point_data: Vec<(&'a str, Vec<f32>)>,
    pub cell_data: Vec<(&'a str, Vec<f32>)>,
    pub field: [(&'a str, f64); 2],
}

impl PolyData<'_> {
    /// The `.vtp` file: the XML header, then the raw appended arrays.
    pub fn write(&self, w: &mut dyn Write) -> io::Result<()> {
        let (tag, cells) = match &self.cells {
            Cells::Polys(c) => ("Polys", c),
            Cells::Lines(c) => ("Lines", c),
        };
        let connectivity: Vec<i32> = cells.iter().flatten().map(|&i| i as i32).collect();
        let offsets: Vec<i32> = cells
            .iter()
            .scan(0i32, |end, c| {
                *end += c.len() as i32;
                Some(*end)
            })
            .collect();
        let mut appended = Appended::default();
        writeln!(w, r#"<?xml version="1.0"?>"#)?;
        writeln!(
            w,
            r#"<VTKFile type="PolyData" version="1.0" byte_order="LittleEndian" header_type="UInt32">"#
        )?;
        writeln!(w, "<PolyData>")?;
        writeln!(w, "<FieldData>")?;
        for (name, value) in self.field {
            writeln!(
                w,
                r#"<DataArray type="Float64" Name="{name}" NumberOfTuples="1" format="ascii">{value}</DataArray>"#
            )?;
        }
        writeln!(w, "</FieldData>")?;
        let count = |t: &str| if t == tag { cells.len() } else { 0 };
        writeln!(
            w,
            r#"<Piece NumberOfPoints="{}" NumberOfVerts="0" NumberOfLines="{}" NumberOfStrips="0" NumberOfPolys="{}">"#,
            self.points.len(),
            count("Lines"),
            count("Polys")
        )?;
        let data = |w: &mut dyn Write,
                    section: &str,
                    arrays: &[(&str, Vec<f32>)],
                    appended: &mut Appended| {
            if arrays.is_empty() {
                return Ok(());
            }
            writeln!(w, "<{section}>")?;
            for (name, values) in arrays {
                let offset = appended.push(values.iter().flat_map(|v| v.to_le_bytes()));
                writeln!(
                    w,
                    r#"<DataArray type="Float32" Name="{name}" format="appended" offset="{offset}"/>"#
                )?;
            }
            writeln!(w, "</{section}>")
        };
        data(w, "PointData", &self.point_data, &mut appended)?;
        data(w, "CellData", &self.cell_data, &mut appended)?;
        let offset = appended.push(self.points.iter().flatten().flat_map(|v| v.to_le_bytes()));
        writeln!(
            w,
            r#"<Points><DataArray type="Float32" NumberOfComponents="3" format="appended" offset="{offset}"/></Points>"#
        )?;
        writeln!(w, "<{tag}>")?;
        for (name, values) in [("connectivity", &connectivity), ("offsets", &offsets)] {
            let offset = appended.push(values.iter().flat_map(|v| v.to_le_bytes()));
            writeln!(
                w,
                r#"<DataArray type="Int32" Name="{name}" format="appended" offset="{offset}"/>"#
            )?;
        }
        writeln!(w, "</{tag}>")?;
        writeln!(w, "</Piece>")?;
        writeln!(w, "</PolyData>")?;
        write!(w, r#"<AppendedData encoding="raw">_"#)?;
        w.write_all(&appended.bytes)?;
        writeln!(w, "\n</AppendedData>")?;
        writeln!(w, "</VTKFile>")
    }
}

/// The appended data block: each array's byte count (`UInt32`) then its bytes.
#[derive(Default)]
struct Appended {
    bytes: Vec<u8>,
}

impl Appended {
    /// Append one array; its offset from the block's start.
    fn push(&mut self, data: impl Iterator<Item = u8>) -> usize {
        let offset = self.bytes.len();
        self.bytes.extend([0; 4]);
        self.bytes.extend(data);
        let size = (self.bytes.len() - offset - 4) as u32;
        self.bytes[offset..offset + 4].copy_from_slice(&size.to_le_bytes());
        offset
    }
}

/// The ParaView collection: per (time step, block name, file) one `DataSet`, the blocks of a
/// time step numbered as `part`s in order.
fn write_collection(w: &mut dyn Write, datasets: &[(usize, String, String)]) -> io::Result<()> {
    writeln!(w, r#"<?xml version="1.0"?>"#)?;
    writeln!(
        w,
        r#"<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">"#
    )?;
    writeln!(w, "<Collection>")?;
    let mut part = 0;
    let mut previous = None;
    for (t, name, file) in datasets {
        part = if previous == Some(*t) { part + 1 } else { 0 };
        previous = Some(*t);
        writeln!(
            w,
            r#"<DataSet timestep="{t}" part="{part}" name="{name}" file="{file}"/>"#
        )?;
    }
    writeln!(w, "</Collection>")?;
    writeln!(w, "</VTKFile>")
}
