//! Mesh files and topology on analytic meshes (cube, tetrahedron, icosphere): exact
//! measures, round-trips through every writer and reader, topology defects, bad input, and
//! fuzzing of the readers with random and mutated files.

use kneesim::mesh::TriMesh;
use kneesim::mesh::io::{
    MeshFormat, parse_obj, parse_ply, parse_stl, read_mesh, write_mesh, write_obj, write_ply_ascii,
    write_ply_binary, write_stl_ascii, write_stl_binary,
};
use kneesim::mesh::topology::{TopologyReport, check};
use nalgebra::{Point3, Vector3};
use proptest::prelude::*;
use std::collections::HashMap;
use std::f64::consts::PI;
use std::path::Path;

// --- Analytic meshes ---------------------------------------------------------------------

/// The unit cube centred on the origin, 12 outward triangles (exact area 6 and volume 1).
fn cube() -> TriMesh {
    let vertices = (0..8)
        .map(|i| {
            let c = |bit: u32| if i & (1 << bit) != 0 { 0.5 } else { -0.5 };
            Point3::new(c(0), c(1), c(2))
        })
        .collect();
    #[rustfmt::skip]
    let triangles = vec![
        [0, 2, 3], [0, 3, 1], // z = -1/2
        [4, 5, 7], [4, 7, 6], // z = +1/2
        [0, 1, 5], [0, 5, 4], // y = -1/2
        [2, 6, 7], [2, 7, 3], // y = +1/2
        [0, 4, 6], [0, 6, 2], // x = -1/2
        [1, 3, 7], [1, 7, 5], // x = +1/2
    ];
    TriMesh::new(vertices, triangles)
}

/// The corner tetrahedron 0, e_x, e_y, e_z (volume 1/6, area 3/2 + √3/2).
fn tetrahedron() -> TriMesh {
    TriMesh::new(
        vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(0.0, 1.0, 0.0),
            Point3::new(0.0, 0.0, 1.0),
        ],
        vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
    )
}

/// An icosahedron subdivided `levels` times (each triangle into four), projected onto the
/// sphere of radius `r` about the origin: 20·4^levels triangles.
fn icosphere(r: f64, levels: u32) -> TriMesh {
    let t = (1.0 + 5f64.sqrt()) / 2.0;
    #[rustfmt::skip]
    let corners = [
        (-1.0, t, 0.0), (1.0, t, 0.0), (-1.0, -t, 0.0), (1.0, -t, 0.0),
        (0.0, -1.0, t), (0.0, 1.0, t), (0.0, -1.0, -t), (0.0, 1.0, -t),
        (t, 0.0, -1.0), (t, 0.0, 1.0), (-t, 0.0, -1.0), (-t, 0.0, 1.0),
    ];
    let on_sphere = |v: Vector3<f64>| Point3::from(v.normalize() * r);
    let mut vertices: Vec<_> = corners
        .iter()
        .map(|&(x, y, z)| on_sphere(Vector3::new(x, y, z)))
        .collect();
    #[rustfmt::skip]
    let mut triangles = vec![
        [0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11],
        [1, 5, 9], [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8],
        [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9],
        [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1],
    ];
    for _ in 0..levels {
        let mut midpoints = HashMap::new();
        let mut midpoint = |a: u32, b: u32| {
            *midpoints.entry((a.min(b), a.max(b))).or_insert_with(|| {
                let m = (vertices[a as usize].coords + vertices[b as usize].coords) / 2.0;
                vertices.push(on_sphere(m));
                vertices.len() as u32 - 1
            })
        };
        triangles = triangles
            .iter()
            .flat_map(|&[a, b, c]| {
                let (ab, bc, ca) = (midpoint(a, b), midpoint(b, c), midpoint(c, a));
                [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
            })
            .collect();
    }
    TriMesh::new(vertices, triangles)
}

/// `a` and `b` as one mesh, `b` moved by `offset`.
fn join(a: &TriMesh, b: &TriMesh, offset: Vector3<f64>) -> TriMesh {
    let mut out = a.clone();
    let n = a.vertices.len() as u32;
    out.vertices.extend(b.vertices.iter().map(|p| p + offset));
    out.triangles
        .extend(b.triangles.iter().map(|t| t.map(|v| v + n)));
    out
}

/// A mesh with knee-like coordinates far from the origin and digits that need all of f64.
fn sample_mesh() -> TriMesh {
    let mut mesh = icosphere(23.7, 2);
    mesh.transform(|p| p + Vector3::new(-71.123456789, 130.98765, -412.000001));
    mesh
}

fn to_bytes(write: impl FnOnce(&mut Vec<u8>) -> std::io::Result<()>) -> Vec<u8> {
    let mut bytes = Vec::new();
    write(&mut bytes).expect("writing to memory");
    bytes
}

/// The triangles as corner positions (independent of vertex numbering).
fn corners(mesh: &TriMesh) -> Vec<[Point3<f64>; 3]> {
    (0..mesh.triangles.len()).map(|t| mesh.corners(t)).collect()
}

/// What every reader guarantees of a mesh it returns.
fn assert_valid(mesh: &TriMesh) {
    assert!(!mesh.triangles.is_empty());
    let n = mesh.vertices.len();
    assert!(mesh.triangles.iter().flatten().all(|&v| (v as usize) < n));
    assert!(
        mesh.vertices
            .iter()
            .all(|p| p.coords.iter().all(|c| c.is_finite()))
    );
}

// --- Measures ----------------------------------------------------------------------------

#[test]
fn cube_and_tetrahedron_measures_are_exact() {
    let cube = cube();
    assert_eq!(cube.area_mm2(), 6.0);
    assert_eq!(cube.signed_volume_mm3(), 1.0);
    assert_eq!(check(&cube).signed_volume_mm3, 1.0);
    let tet = tetrahedron();
    assert_eq!(tet.area_mm2(), 1.5 + 3f64.sqrt() / 2.0);
    assert_eq!(tet.signed_volume_mm3(), 1.0 / 6.0);
    assert_eq!(check(&tet).signed_volume_mm3, 1.0 / 6.0);
}

#[test]
fn icosphere_volume_and_area_approach_the_sphere() {
    let r: f64 = 2.5;
    let (ball, sphere) = (4.0 / 3.0 * PI * r.powi(3), 4.0 * PI * r * r);
    let mut last_error = f64::INFINITY;
    for levels in 0..=5 {
        let mesh = icosphere(r, levels);
        assert_eq!(mesh.triangles.len(), 20 << (2 * levels));
        let volume = check(&mesh).signed_volume_mm3;
        assert!(volume < ball, "an inscribed polyhedron is smaller");
        let error = (ball - volume) / ball;
        assert!(
            error < last_error / 3.0,
            "level {levels}: {error} vs {last_error}"
        );
        last_error = error;
        assert!(mesh.area_mm2() < sphere);
    }
    assert!(last_error < 1e-3, "{last_error}");
}

// --- Round-trips -------------------------------------------------------------------------

#[test]
fn exact_round_trips_through_ply_and_obj() {
    let mesh = sample_mesh();
    assert_eq!(
        parse_ply(&to_bytes(|b| write_ply_binary(&mesh, b))).unwrap(),
        mesh
    );
    assert_eq!(
        parse_ply(&to_bytes(|b| write_ply_ascii(&mesh, b))).unwrap(),
        mesh
    );
    assert_eq!(parse_obj(&to_bytes(|b| write_obj(&mesh, b))).unwrap(), mesh);
}

#[test]
fn stl_round_trips_are_f32_exact_and_welded() {
    let mesh = sample_mesh();
    let mut as_f32 = mesh.clone();
    as_f32.transform(|p| p.map(|c| c as f32 as f64));
    let binary = parse_stl(&to_bytes(|b| write_stl_binary(&mesh, b))).unwrap();
    let ascii = parse_stl(&to_bytes(|b| write_stl_ascii(&mesh, b))).unwrap();
    assert_eq!(ascii, binary, "ASCII and binary STL of one mesh read equal");
    assert_eq!(corners(&binary), corners(&as_f32));
    // Welding restores the shared vertices, so the surface is closed again.
    assert_eq!(binary.vertices.len(), mesh.vertices.len());
    assert!(check(&binary).is_closed_manifold_outward());
}

#[test]
fn binary_stl_whose_header_says_solid_reads_as_binary() {
    let mesh = cube();
    let mut bytes = to_bytes(|b| write_stl_binary(&mesh, b));
    bytes[..80].fill(b' ');
    bytes[..15].copy_from_slice(b"solid cube.stl ");
    assert_eq!(corners(&parse_stl(&bytes).unwrap()), corners(&mesh));
}

#[test]
fn files_round_trip_by_extension_without_leftovers() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = sample_mesh();
    for name in ["a.ply", "b.PLY", "c.obj", "d.Obj"] {
        let path = dir.path().join(name);
        write_mesh(&mesh, &path).unwrap();
        assert_eq!(read_mesh(&path).unwrap(), mesh, "{name}");
    }
    for name in ["e.stl", "f.STL"] {
        let path = dir.path().join(name);
        write_mesh(&mesh, &path).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(bytes.len(), 84 + 50 * mesh.triangles.len(), "binary STL");
        assert_eq!(
            read_mesh(&path).unwrap().triangles.len(),
            mesh.triangles.len()
        );
    }
    // Overwriting works, and only the six files are there: no temporary files left.
    write_mesh(&cube(), &dir.path().join("a.ply")).unwrap();
    assert_eq!(read_mesh(&dir.path().join("a.ply")).unwrap(), cube());
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 6);
}

#[test]
fn failed_writes_leave_nothing_behind() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("knee.obj");
    let mut broken = cube();
    broken.triangles[3][0] = 8; // out of range
    let e = write_mesh(&broken, &path).unwrap_err().to_string();
    assert!(e.starts_with(&path.display().to_string()), "{e}");
    assert!(e.contains("triangle 3 refers to vertex 8"), "{e}");
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);

    write_mesh(&cube(), &path).unwrap();
    assert!(write_mesh(&TriMesh::default(), &path).is_err());
    assert_eq!(read_mesh(&path).unwrap(), cube(), "the old file is kept");
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);

    let missing_dir = dir.path().join("no/such/dir/knee.stl");
    let e = write_mesh(&cube(), &missing_dir).unwrap_err().to_string();
    assert!(e.starts_with(&missing_dir.display().to_string()), "{e}");
}

#[test]
fn atomic_write_helper_is_reusable() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("notes.txt");
    kneesim::output::write_atomically(&path, |w| writeln!(w, "hello")).unwrap();
    assert_eq!(std::fs::read_to_string(&path).unwrap(), "hello\n");
}

// --- Bad input ---------------------------------------------------------------------------

#[test]
fn file_errors_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let off = dir.path().join("knee.off");
    let e = read_mesh(&off).unwrap_err().to_string();
    assert!(e.starts_with(&off.display().to_string()), "{e}");
    assert!(e.contains("unknown mesh format"), "{e}");
    assert!(
        write_mesh(&cube(), &off)
            .unwrap_err()
            .to_string()
            .contains("unknown mesh format")
    );
    let missing = dir.path().join("missing.stl");
    let e = read_mesh(&missing).unwrap_err().to_string();
    assert!(
        e.starts_with(&missing.display().to_string()) && e.contains("No such file"),
        "{e}"
    );
    assert_eq!(
        MeshFormat::from_path(Path::new("x.StL")).unwrap(),
        MeshFormat::Stl
    );
}

#[test]
fn bad_files_give_specific_one_line_errors() {
    let stl = to_bytes(|b| write_stl_binary(&tetrahedron(), b));
    let with_float = |at: usize, v: f32| {
        let mut bytes = stl.clone();
        bytes[at..at + 4].copy_from_slice(&v.to_le_bytes());
        bytes
    };
    let mut huge_count = stl.clone();
    huge_count[80..84].copy_from_slice(&1_000_000_000u32.to_le_bytes());
    let mut zero = stl[..84].to_vec();
    zero[80..84].fill(0);
    let ascii = to_bytes(|b| write_stl_ascii(&tetrahedron(), b));
    let end = ascii.windows(8).rposition(|w| w == b"endfacet").unwrap() + 8;
    let ascii_cut = ascii[..end].to_vec();
    let ply = String::from_utf8(to_bytes(|b| write_ply_ascii(&tetrahedron(), b))).unwrap();
    let obj = String::from_utf8(to_bytes(|b| write_obj(&tetrahedron(), b))).unwrap();

    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        (
            "nan.stl",
            with_float(84 + 16, f32::NAN),
            "non-finite vertex coordinate",
        ),
        (
            "inf.stl",
            with_float(84 + 50 + 24, f32::INFINITY),
            "non-finite vertex coordinate",
        ),
        ("zero.stl", zero, "STL has no triangles"),
        (
            "ascii-zero.stl",
            b"solid a\nendsolid a\n".to_vec(),
            "STL has no triangles",
        ),
        (
            "ascii-cut.stl",
            ascii_cut,
            "file ends without 'endsolid' (truncated?)",
        ),
        (
            "cut.stl",
            stl[..200].to_vec(),
            "4 triangles need 284 bytes, found 200 bytes",
        ),
        (
            "count.stl",
            huge_count,
            "1000000000 triangles need 50000000084 bytes, found 284",
        ),
        ("empty.stl", vec![], "empty STL file"),
        ("empty.obj", vec![], "empty OBJ file"),
        ("empty.ply", vec![], "empty PLY file"),
        (
            "range.obj",
            obj.replace("f 1 2 4", "f 1 2 5").into_bytes(),
            "vertex index 5 out of range",
        ),
        (
            "number.obj",
            obj.replace("v 0.0", "v 0.x").into_bytes(),
            "malformed number \"0.x\"",
        ),
        (
            "range.ply",
            ply.replace("3 0 1 3", "3 0 1 4").into_bytes(),
            "vertex index 4 out of range 0..4",
        ),
        (
            "number.ply",
            ply.replace("1.0 0.0 0.0", "1.0 0.0 0..0").into_bytes(),
            "malformed double value \"0..0\"",
        ),
        (
            "format.ply",
            ply.replace("format ascii", "format utf8").into_bytes(),
            "unknown PLY format \"utf8\"",
        ),
        (
            "type.ply",
            ply.replace("double x", "real x").into_bytes(),
            "unknown PLY type \"real\"",
        ),
        (
            "header.ply",
            ply.replace("end_header", "end").into_bytes(),
            "unexpected header line \"end\"",
        ),
        (
            "no-end.ply",
            b"ply\nformat ascii 1.0\nelement vertex 0\n".to_vec(),
            "PLY header has no 'end_header' line",
        ),
    ];
    let dir = tempfile::tempdir().unwrap();
    for (name, bytes, expected) in cases {
        let path = dir.path().join(name);
        std::fs::write(&path, &bytes).unwrap();
        let e = read_mesh(&path).expect_err(name).to_string();
        assert!(e.starts_with(&path.display().to_string()), "{name}: {e}");
        assert!(e.contains(expected), "{name}: {e:?} lacks {expected:?}");
        assert!(!e.contains('\n'), "{name}: one line: {e:?}");
    }
}

// --- Topology ----------------------------------------------------------------------------

#[test]
fn closed_shapes_are_closed_manifold_outward() {
    for (name, mesh) in [
        ("cube", cube()),
        ("tetrahedron", tetrahedron()),
        ("sphere", icosphere(10.0, 3)),
    ] {
        let r = check(&mesh);
        assert!(r.is_closed_manifold_outward(), "{name}: {r:?}");
        assert_eq!(
            (r.components, r.holes, r.vertices),
            (1, 0, mesh.vertices.len()),
            "{name}"
        );
        assert_eq!(r.summary(), "closed, manifold, outward", "{name}");
    }
}

#[test]
fn one_missing_triangle_is_one_hole_of_three_edges() {
    for mut mesh in [cube(), icosphere(1.0, 2)] {
        mesh.triangles.remove(5);
        let r = check(&mesh);
        assert_eq!((r.holes, r.boundary_edges), (1, 3), "{r:?}");
        assert_eq!((r.non_manifold_edges, r.non_manifold_vertices), (0, 0));
        assert!(!r.is_closed_manifold_outward());
        assert_eq!(r.summary(), "1 hole, 3 boundary edges, manifold");
    }
}

#[test]
fn two_missing_triangles_far_apart_are_two_holes() {
    let mut mesh = icosphere(1.0, 2);
    let far = mesh.triangles.len() - 1;
    mesh.triangles.swap_remove(far);
    mesh.triangles.swap_remove(0);
    let r = check(&mesh);
    assert_eq!((r.holes, r.boundary_edges), (2, 6));
}

#[test]
fn one_flipped_triangle_gives_inconsistent_edges() {
    let mut mesh = icosphere(1.0, 1);
    mesh.triangles[7].swap(0, 1);
    let r = check(&mesh);
    assert_eq!(r.inconsistently_oriented_edges, 3);
    assert_eq!(r.boundary_edges, 0);
    assert!(!r.is_closed_manifold_outward());
}

#[test]
fn flipped_mesh_has_negative_volume() {
    let mut mesh = cube();
    mesh.flip();
    let r = check(&mesh);
    assert_eq!(r.signed_volume_mm3, -1.0);
    assert_eq!(r.inconsistently_oriented_edges, 0);
    assert!(!r.is_closed_manifold_outward());
    assert_eq!(r.summary(), "closed, manifold, inward (negative volume)");
}

#[test]
fn tetrahedra_sharing_one_vertex_make_it_non_manifold() {
    let mut mirrored = tetrahedron();
    mirrored.transform(|p| Point3::from(-p.coords));
    mirrored.flip(); // a mirror turns the surface inside out
    let mut mesh = join(&tetrahedron(), &mirrored, Vector3::zeros());
    // Weld the second tetrahedron's apex (vertex 4, at the origin) onto vertex 0.
    for v in mesh.triangles.iter_mut().flatten() {
        if *v == 4 {
            *v = 0;
        }
    }
    let r = check(&mesh);
    assert_eq!(r.non_manifold_vertices, 1);
    assert_eq!(
        (r.non_manifold_edges, r.boundary_edges, r.components),
        (0, 0, 2)
    );
    assert!(!r.is_closed_manifold_outward());
}

#[test]
fn three_triangles_on_one_edge_make_it_non_manifold() {
    let mut mesh = cube();
    mesh.vertices.push(Point3::new(0.0, -2.0, -2.0));
    mesh.triangles.push([0, 1, 8]); // a fin on the cube's edge 0–1
    let r = check(&mesh);
    assert_eq!(r.non_manifold_edges, 1);
    assert_eq!(r.boundary_edges, 2);
    assert!(
        r.summary().contains("1 non-manifold edge"),
        "{}",
        r.summary()
    );
}

#[test]
fn disjoint_cubes_are_two_components() {
    let mesh = join(&cube(), &cube(), Vector3::new(3.0, 0.0, 0.0));
    let r = check(&mesh);
    assert_eq!(r.components, 2);
    assert!(r.is_closed_manifold_outward());
    assert_eq!(r.signed_volume_mm3, 2.0);
}

#[test]
fn large_mesh_is_checked_quickly() {
    let mesh = icosphere(40.0, 7); // 327 680 triangles
    let start = std::time::Instant::now();
    let r = check(&mesh);
    let elapsed = start.elapsed();
    assert!(r.is_closed_manifold_outward(), "{r:?}");
    // Generous: O(n log n) takes well under a second here even on a loaded machine.
    assert!(elapsed.as_secs_f64() < 5.0, "{elapsed:?}");
}

// --- Fuzzing: any bytes give Ok or Err, never a panic --------------------------------------

/// Parse `bytes` as every format; whatever comes back Ok is a valid mesh that can be checked.
fn parse_all(bytes: &[u8]) {
    for mesh in [parse_stl(bytes), parse_obj(bytes), parse_ply(bytes)]
        .into_iter()
        .flatten()
    {
        assert_valid(&mesh);
        let _: TopologyReport = check(&mesh);
    }
}

/// Valid files of a small mesh in every format the writers produce.
fn valid_files() -> Vec<Vec<u8>> {
    let mesh = icosphere(1.0, 0);
    vec![
        to_bytes(|b| write_stl_binary(&mesh, b)),
        to_bytes(|b| write_stl_ascii(&mesh, b)),
        to_bytes(|b| write_obj(&mesh, b)),
        to_bytes(|b| write_ply_ascii(&mesh, b)),
        to_bytes(|b| write_ply_binary(&mesh, b)),
        // Big-endian with float coordinates and int indices, written by hand.
        {
            let mut b = b"ply\nformat binary_big_endian 1.0\nelement vertex 4\nproperty float x\n\
                property float y\nproperty float z\nelement face 4\n\
                property list uchar int vertex_indices\nend_header\n"
                .to_vec();
            for p in tetrahedron().vertices {
                for c in p.coords.iter() {
                    b.extend_from_slice(&(*c as f32).to_be_bytes());
                }
            }
            for t in tetrahedron().triangles {
                b.push(3);
                for v in t {
                    b.extend_from_slice(&(v as i32).to_be_bytes());
                }
            }
            b
        },
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn random_bytes_never_panic(
        prefix in prop::sample::select(vec![
            "", "solid ", "solid x\nfacet normal 0 0 0\nouter loop\n",
            "ply\nformat ascii 1.0\n", "ply\nformat binary_little_endian 1.0\n",
            "ply\nformat binary_big_endian 1.0\nelement vertex 3\n", "v 0 0 0\n",
        ]),
        body in prop::collection::vec(any::<u8>(), 0..600),
    ) {
        let mut bytes = prefix.as_bytes().to_vec();
        bytes.extend_from_slice(&body);
        parse_all(&bytes);
    }

    #[test]
    fn mutated_valid_files_never_panic(
        file in 0usize..6,
        flips in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 0..6),
        cut in prop::option::of(any::<prop::sample::Index>()),
    ) {
        let mut bytes = valid_files().swap_remove(file);
        for (at, byte) in flips {
            let i = at.index(bytes.len());
            bytes[i] = byte;
        }
        if let Some(cut) = cut {
            bytes.truncate(cut.index(bytes.len()));
        }
        parse_all(&bytes);
    }

    #[test]
    fn mutated_text_tokens_never_panic(
        file in prop::sample::select(vec![1usize, 2, 3]),
        at in any::<prop::sample::Index>(),
        token in prop::sample::select(vec![
            "-1", "0", "4294967295", "4294967296", "99999999999999999999", "nan", "-inf",
            "1e999", "", "\n", "3", "255", "-0", "x", "//", "end_header", "element", "list",
        ]),
    ) {
        let text = String::from_utf8(valid_files().swap_remove(file)).unwrap();
        let words: Vec<&str> = text.split(' ').collect();
        let i = at.index(words.len());
        let mutated: Vec<&str> = words
            .iter()
            .enumerate()
            .map(|(j, w)| if j == i { token } else { w })
            .collect();
        parse_all(mutated.join(" ").as_bytes());
    }
}
