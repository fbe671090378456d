//! Mesh input: every bundled test mesh loads or is rejected for the right reason, generated surfaces round-trip through every format, and each validation error is reachable.

use crate::common::encoders;

use glam::DVec3;
use solver::corpus;
use solver::input::formats::{MeshFormat, RawMesh, ReadError, obj_bytes, read_mesh};
use solver::input::validate::{
    InputError, SurfaceKind, ValidationError, ValidationLimits, valid_mesh_from_bytes,
    validated_mesh,
};
use solver::mesh::TriMesh;

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/meshes");

fn data_file(name: &str) -> Vec<u8> {
    std::fs::read(format!("{DATA}/{name}")).unwrap_or_else(|e| panic!("cannot read {name}: {e}"))
}

fn load(name: &str) -> Result<solver::input::validate::ValidMesh, InputError> {
    valid_mesh_from_bytes(&data_file(name), Some(name), &ValidationLimits::default())
}

fn validate(mesh: TriMesh) -> Result<solver::input::validate::ValidMesh, ValidationError> {
    validated_mesh(
        RawMesh {
            mesh,
            warnings: Vec::new(),
        },
        &ValidationLimits::default(),
    )
}

#[test]
fn disk_meshes_load_as_disks() {
    for name in ["hemisphere.obj", "spothead.obj", "face.obj", "cowhead.obj"] {
        let valid = load(name).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(valid.kind, SurfaceKind::Disk, "{name}");
        assert_eq!(valid.topology.boundary_loops.len(), 1, "{name}");
        assert_eq!(valid.topology.euler_characteristic(), 1, "{name}");
        assert_eq!(
            valid.topology.n_vertices_referenced,
            valid.mesh.n_vertices(),
            "{name}"
        );
    }
}

#[test]
fn box_is_triangulated_then_rejected_as_closed() {
    let bytes = data_file("box.obj");
    let raw = read_mesh(&bytes, MeshFormat::Obj).unwrap();
    assert!(
        raw.warnings.iter().any(|w| w.contains("triangulated")),
        "{:?}",
        raw.warnings
    );
    // An n-corner face becomes n - 2 triangles.
    let text = String::from_utf8_lossy(&bytes);
    let expected: usize = text
        .lines()
        .filter(|l| l.starts_with("f "))
        .map(|l| l.split_whitespace().count() - 3)
        .sum();
    assert!(
        expected > text.lines().filter(|l| l.starts_with("f ")).count(),
        "box.obj is expected to have polygons"
    );
    assert_eq!(raw.mesh.n_faces(), expected);
    // A closed box is a sphere to the pipeline: accepted, designed with cones.
    let valid = validated_mesh(raw, &ValidationLimits::default()).unwrap();
    assert_eq!(valid.kind, SurfaceKind::Sphere);
    assert!(valid.topology.boundary_loops.is_empty());
}

#[test]
fn punctured_torus_is_rejected_as_genus_one_with_a_boundary() {
    let err = load("punctured-torus.obj").unwrap_err();
    assert_eq!(
        err,
        InputError::Invalid(ValidationError::UnsupportedTopology {
            kind: SurfaceKind::Other {
                genus: 1,
                boundary_loops: 1
            }
        })
    );
    assert!(
        err.to_string().contains("genus 1 with 1 boundary loop"),
        "{err}"
    );
}

#[test]
fn triple_vierbein_is_rejected_as_non_manifold() {
    let err = load("triple_vierbein.obj").unwrap_err();
    assert!(
        matches!(
            err,
            InputError::Invalid(
                ValidationError::NonManifoldEdge { .. } | ValidationError::NonManifoldVertex { .. }
            )
        ),
        "{err}"
    );
    assert!(err.code().starts_with("non_manifold"));
}

#[test]
fn inverted_triangles_are_reoriented_then_rejected_for_their_holes() {
    let bytes = data_file("inverted_triangles.obj");
    let raw = read_mesh(&bytes, MeshFormat::Obj).unwrap();
    assert!(matches!(
        solver::mesh::topology::topology(&raw.mesh),
        Err(solver::mesh::topology::TopologyError::InconsistentOrientation { .. })
    ));
    let oriented = solver::mesh::topology::consistently_oriented(&raw.mesh).unwrap();
    assert!(oriented.flipped > 0 && 2 * oriented.flipped <= raw.mesh.n_faces());
    // Every face is either kept or turned, never changed otherwise.
    for (new, old) in oriented.faces.iter().zip(&raw.mesh.faces) {
        let (mut a, mut b) = (*new, *old);
        a.sort_unstable();
        b.sort_unstable();
        assert_eq!(a, b);
    }
    let fixed = TriMesh::new(raw.mesh.positions.clone(), oriented.faces);
    let topology = solver::mesh::topology::topology(&fixed).unwrap();
    // Once oriented, the file turns out to be a disk with holes, which is rejected as such.
    let loops = topology.boundary_loops.len();
    assert!(loops > 1);
    let err = validated_mesh(raw, &ValidationLimits::default()).unwrap_err();
    assert_eq!(
        err,
        ValidationError::UnsupportedTopology {
            kind: SurfaceKind::Other {
                genus: 0,
                boundary_loops: loops
            }
        }
    );
    assert!(err.to_string().contains(&format!("{loops} holes")), "{err}");
}

#[test]
fn generated_disks_pass_unchanged() {
    for mesh in [
        corpus::flat_disk(1.0, 6),
        corpus::sphere_cap(1.0, 1.0, 8),
        corpus::saddle(1.0, 2.0, 8),
        corpus::cylinder_patch(1.0, 1.5, 2.0, 8),
        corpus::enneper_patch(1.0, 8),
    ] {
        let valid = validate(mesh.clone()).unwrap();
        assert_eq!(valid.mesh, mesh);
        assert!(valid.warnings.is_empty(), "{:?}", valid.warnings);
    }
}

/// The same triangles, compared by corner positions, since soups are renumbered when welded.
fn assert_same_surface(read: &TriMesh, original: &TriMesh, tolerance: f64, what: &str) {
    assert_eq!(read.n_faces(), original.n_faces(), "{what}");
    assert_eq!(read.n_vertices(), original.n_vertices(), "{what}");
    for f in 0..read.n_faces() {
        for (p, q) in read.face_corners(f).iter().zip(original.face_corners(f)) {
            assert!(
                (*p - q).length() <= tolerance,
                "{what}: face {f}: {p} vs {q}"
            );
        }
    }
}

#[test]
fn generated_surfaces_round_trip_through_every_format() {
    let f32_tolerance = 1e-6;
    for mesh in [
        corpus::sphere_cap(1.0, 1.2, 6),
        corpus::saddle(2.0, 3.0, 5),
        corpus::two_bump_dome(2.0, 5),
    ] {
        let cases: Vec<(&str, Vec<u8>, MeshFormat, f64)> = vec![
            (
                "obj",
                obj_bytes(&mesh.positions, &mesh.faces),
                MeshFormat::Obj,
                0.0,
            ),
            (
                "stl ascii",
                encoders::stl_ascii(&mesh),
                MeshFormat::Stl,
                f32_tolerance,
            ),
            (
                "stl binary",
                encoders::stl_binary(&mesh),
                MeshFormat::Stl,
                f32_tolerance,
            ),
            (
                "ply ascii",
                encoders::ply_ascii(&mesh),
                MeshFormat::Ply,
                0.0,
            ),
            (
                "ply binary le double",
                encoders::ply_binary(&mesh, false, true),
                MeshFormat::Ply,
                0.0,
            ),
            (
                "ply binary be double",
                encoders::ply_binary(&mesh, true, true),
                MeshFormat::Ply,
                0.0,
            ),
            (
                "ply binary be float",
                encoders::ply_binary(&mesh, true, false),
                MeshFormat::Ply,
                f32_tolerance,
            ),
            ("glb", encoders::glb(&mesh), MeshFormat::Glb, f32_tolerance),
            (
                "gltf embedded",
                encoders::gltf_embedded(&mesh),
                MeshFormat::Gltf,
                f32_tolerance,
            ),
        ];
        for (what, bytes, format, tolerance) in cases {
            assert_eq!(
                MeshFormat::detect(None, &bytes),
                Ok(format),
                "{what}: sniffing"
            );
            let raw = read_mesh(&bytes, format).unwrap_or_else(|e| panic!("{what}: {e}"));
            assert_same_surface(&raw.mesh, &mesh, tolerance, what);
            let valid = validated_mesh(raw, &ValidationLimits::default())
                .unwrap_or_else(|e| panic!("{what}: {e}"));
            assert_eq!(valid.kind, SurfaceKind::Disk, "{what}");
        }
    }
}

#[test]
fn obj_round_trip_is_exact_and_deterministic() {
    let mesh = corpus::enneper_patch(1.0, 7);
    let bytes = obj_bytes(&mesh.positions, &mesh.faces);
    assert_eq!(bytes, obj_bytes(&mesh.positions, &mesh.faces));
    let raw = read_mesh(&bytes, MeshFormat::Obj).unwrap();
    assert_eq!(raw.mesh, mesh);
    let flat: Vec<DVec3> = mesh
        .positions
        .iter()
        .map(|p| DVec3::new(p.x, p.y, 0.0))
        .collect();
    let text = String::from_utf8(obj_bytes(&flat, &mesh.faces)).unwrap();
    assert!(
        text.lines()
            .filter(|l| l.starts_with("v "))
            .all(|l| l.ends_with(" 0.0"))
    );
}

#[test]
fn format_detection_prefers_the_extension_then_sniffs() {
    let mesh = corpus::flat_disk(1.0, 2);
    let obj = obj_bytes(&mesh.positions, &mesh.faces);
    assert_eq!(MeshFormat::detect(Some("x.STL"), &obj), Ok(MeshFormat::Stl));
    assert_eq!(
        MeshFormat::detect(Some("upload.bin"), &obj),
        Ok(MeshFormat::Obj)
    );
    assert_eq!(
        MeshFormat::detect(None, &encoders::glb(&mesh)),
        Ok(MeshFormat::Glb)
    );
    let err = MeshFormat::detect(Some("notes.txt"), b"hello world").unwrap_err();
    assert_eq!(err.code(), "unknown_format");
    assert!(err.to_string().contains("notes.txt"));
}

#[test]
fn external_gltf_buffers_are_rejected_clearly() {
    let bytes = encoders::gltf_external(&corpus::flat_disk(1.0, 2));
    let err = read_mesh(&bytes, MeshFormat::Gltf).unwrap_err();
    assert_eq!(
        err,
        ReadError::ExternalBuffer {
            uri: "mesh.bin".into()
        }
    );
    assert!(err.to_string().contains(".glb"));
}

#[test]
fn gltf_primitive_modes_other_than_triangles_are_rejected() {
    let mesh = corpus::flat_disk(1.0, 2);
    let text = String::from_utf8(encoders::gltf_embedded(&mesh))
        .unwrap()
        .replace("\"mode\":4", "\"mode\":5");
    assert!(text.contains("\"mode\":5"));
    let err = read_mesh(text.as_bytes(), MeshFormat::Gltf).unwrap_err();
    assert!(
        matches!(err, ReadError::UnsupportedPrimitiveMode { .. }),
        "{err}"
    );
    assert_eq!(err.code(), "unsupported_primitive_mode");
}

fn triangle_fan() -> TriMesh {
    corpus::flat_disk(1.0, 2)
}

#[test]
fn validation_error_empty() {
    assert_eq!(
        validate(TriMesh::default()).unwrap_err(),
        ValidationError::NoVertices
    );
    let no_faces = TriMesh::new(vec![DVec3::ZERO], vec![]);
    assert_eq!(validate(no_faces).unwrap_err(), ValidationError::NoFaces);
    assert_eq!(
        read_mesh(b"", MeshFormat::Obj).unwrap_err(),
        ReadError::Empty
    );
    assert_eq!(
        read_mesh(b"v 0 0 0\n", MeshFormat::Obj).unwrap_err(),
        ReadError::NoFaces
    );
}

#[test]
fn validation_error_too_many_faces() {
    let mesh = triangle_fan();
    let n = mesh.n_faces();
    let err = validated_mesh(
        RawMesh {
            mesh,
            warnings: vec![],
        },
        &ValidationLimits { faces_max: n - 1 },
    )
    .unwrap_err();
    assert_eq!(
        err,
        ValidationError::TooManyFaces {
            faces: n,
            limit: n - 1
        }
    );
    assert_eq!(err.code(), "too_many_faces");
}

#[test]
fn validation_error_index_out_of_range() {
    let mut mesh = triangle_fan();
    let n = mesh.n_vertices();
    mesh.faces[4][1] = n + 3;
    assert_eq!(
        validate(mesh).unwrap_err(),
        ValidationError::IndexOutOfRange {
            face: 4,
            vertex: n + 3,
            vertices: n
        }
    );
}

#[test]
fn validation_error_non_finite_coordinate() {
    let mut mesh = triangle_fan();
    mesh.positions[5].y = f64::NAN;
    let err = validate(mesh.clone()).unwrap_err();
    assert!(
        matches!(err, ValidationError::NonFiniteCoordinate { vertex: 5, .. }),
        "{err}"
    );
    mesh.positions[5].y = f64::INFINITY;
    assert_eq!(validate(mesh).unwrap_err().code(), "non_finite_coordinate");
}

#[test]
fn validation_error_coordinate_overflow_names_the_vertex() {
    // 1e308 is finite, but every squared length through it is infinite: the error must say
    // so, not report a zero-area face with an infinite bounding box.
    for huge in [1e308, -1e200, 1e13] {
        let mut mesh = triangle_fan();
        mesh.positions[3].z = huge;
        let err = validate(mesh).unwrap_err();
        assert!(
            matches!(err, ValidationError::CoordinateOverflow { vertex: 3, z, .. } if z == huge),
            "{err}"
        );
        assert_eq!(err.code(), "coordinate_overflow");
        assert!(err.to_string().contains("vertex 3"), "{err}");
        assert!(!err.to_string().contains("inf"), "{err}");
    }
    // Large but computable coordinates pass: the whole fan moved far from the origin.
    let mut mesh = triangle_fan();
    for p in &mut mesh.positions {
        p.x += 1e9;
    }
    validate(mesh).unwrap();
}

#[test]
fn validation_error_degenerate_faces() {
    let mut mesh = triangle_fan();
    mesh.faces[2][2] = mesh.faces[2][0];
    let vertex = mesh.faces[2][0];
    assert_eq!(
        validate(mesh).unwrap_err(),
        ValidationError::RepeatedVertexInFace { face: 2, vertex }
    );

    // A sliver: one corner moved onto the line through the other two.
    let mut mesh = triangle_fan();
    let [a, b, c] = mesh.faces[9];
    mesh.positions[c] = 0.5 * (mesh.positions[a] + mesh.positions[b]);
    let err = validate(mesh).unwrap_err();
    assert!(
        matches!(err, ValidationError::ZeroAreaFace { face: 9, .. }),
        "{err}"
    );
    assert_eq!(err.code(), "zero_area_face");
}

#[test]
fn validation_error_duplicate_face() {
    let mut mesh = triangle_fan();
    let [a, b, c] = mesh.faces[3];
    mesh.faces.push([b, c, a]);
    let last = mesh.faces.len() - 1;
    assert_eq!(
        validate(mesh).unwrap_err(),
        ValidationError::DuplicateFace {
            first: 3,
            second: last
        }
    );
}

#[test]
fn validation_error_non_manifold_edge() {
    let mut mesh = triangle_fan();
    let [a, b, _] = mesh.faces[0];
    mesh.positions.push(DVec3::new(0.0, 0.0, 1.0));
    let apex = mesh.positions.len() - 1;
    mesh.faces.push([a, b, apex]);
    let (lo, hi) = (a.min(b), a.max(b));
    assert_eq!(
        validate(mesh).unwrap_err(),
        ValidationError::NonManifoldEdge {
            a: lo,
            b: hi,
            faces: 3
        }
    );
}

#[test]
fn validation_error_non_manifold_vertex() {
    // Two disks sharing one boundary vertex: one piece, but pinched.
    let disk = triangle_fan();
    let n = disk.n_vertices();
    let touching = disk
        .positions
        .iter()
        .position(|p| (p.x - 1.0).abs() < 1e-12 && p.y.abs() < 1e-12)
        .unwrap();
    let mut mesh = disk.clone();
    mesh.positions.extend(
        disk.positions
            .iter()
            .map(|p| DVec3::new(2.0 - p.x, p.y, p.z)),
    );
    mesh.faces.extend(disk.faces.iter().map(|f| {
        let g = f.map(|v| if v == touching { touching } else { v + n });
        [g[0], g[2], g[1]]
    }));
    let err = validate(mesh).unwrap_err();
    // The second disk's copy of the shared vertex is now unreferenced and dropped first.
    assert_eq!(
        err,
        ValidationError::NonManifoldVertex {
            vertex: touching,
            fans: 2
        }
    );
}

#[test]
fn validation_error_non_orientable() {
    // A Moebius strip: a band of quads whose ends are glued with a half twist.
    let (segments, mut positions, mut faces) = (12usize, Vec::new(), Vec::new());
    for i in 0..segments {
        let t = std::f64::consts::TAU * i as f64 / segments as f64;
        for s in [-0.3, 0.3] {
            let (r, z) = (1.0 + s * (t / 2.0).cos(), s * (t / 2.0).sin());
            positions.push(DVec3::new(r * t.cos(), r * t.sin(), z));
        }
    }
    for i in 0..segments {
        let (a, b) = (2 * i, 2 * i + 1);
        let (c, d) = if i + 1 < segments {
            (2 * i + 2, 2 * i + 3)
        } else {
            (1, 0)
        };
        faces.push([a, c, b]);
        faces.push([b, c, d]);
    }
    let err = validate(TriMesh::new(positions, faces)).unwrap_err();
    assert!(
        matches!(err, ValidationError::NonOrientable { .. }),
        "{err}"
    );
}

#[test]
fn inconsistent_orientation_is_repaired_towards_the_majority() {
    let mesh = triangle_fan();
    let mut broken = mesh.clone();
    for f in [1, 7, 12] {
        let [a, b, c] = broken.faces[f];
        broken.faces[f] = [a, c, b];
    }
    let valid = validate(broken).unwrap();
    assert_eq!(valid.mesh, mesh);
    assert_eq!(valid.warnings.len(), 1);
    assert!(
        valid.warnings[0].starts_with("3 of"),
        "{}",
        valid.warnings[0]
    );
}

#[test]
fn validation_error_several_components() {
    let disk = triangle_fan();
    let n = disk.n_vertices();
    let mut mesh = disk.clone();
    mesh.positions.extend(
        disk.positions
            .iter()
            .map(|p| *p + DVec3::new(5.0, 0.0, 0.0)),
    );
    mesh.faces
        .extend(disk.faces.iter().map(|f| f.map(|v| v + n)));
    assert_eq!(
        validate(mesh).unwrap_err(),
        ValidationError::SeveralComponents { components: 2 }
    );
}

#[test]
fn a_tube_and_a_closed_surface_are_accepted() {
    let tube = corpus::cylinder_patch(1.0, std::f64::consts::TAU, 2.0, 8);
    // The generated patch repeats the seam vertices; weld them to close the tube.
    let tube = weld(&tube);
    let valid = validate(tube).unwrap();
    assert_eq!(valid.kind, SurfaceKind::Annulus);
    assert_eq!(valid.topology.boundary_loops.len(), 2);

    let sphere = weld(&corpus::sphere_cap(1.0, std::f64::consts::FRAC_PI_2, 6));
    let mut closed = sphere.clone();
    let n = sphere.n_vertices();
    closed
        .positions
        .extend(sphere.positions.iter().map(|p| DVec3::new(p.x, p.y, -p.z)));
    let boundary: Vec<usize> = (0..n)
        .filter(|&v| sphere.positions[v].z.abs() < 1e-9)
        .collect();
    let lower = |v: usize| if boundary.contains(&v) { v } else { v + n };
    closed.faces.extend(
        sphere
            .faces
            .iter()
            .map(|f| [lower(f[0]), lower(f[2]), lower(f[1])]),
    );
    let valid = validate(closed).unwrap();
    assert_eq!(valid.kind, SurfaceKind::Sphere);
}

/// Merges vertices closer than 1e-9 (test helper for closing generated patches).
fn weld(mesh: &TriMesh) -> TriMesh {
    let mut map = Vec::with_capacity(mesh.n_vertices());
    let mut positions: Vec<DVec3> = Vec::new();
    for p in &mesh.positions {
        let found = positions.iter().position(|q| (*q - *p).length() < 1e-9);
        map.push(found.unwrap_or_else(|| {
            positions.push(*p);
            positions.len() - 1
        }));
    }
    TriMesh::new(
        positions,
        mesh.faces.iter().map(|f| f.map(|v| map[v])).collect(),
    )
}

#[test]
fn unreferenced_vertices_are_dropped_with_a_warning() {
    let mut mesh = triangle_fan();
    mesh.positions.insert(0, DVec3::splat(f64::NAN));
    for f in &mut mesh.faces {
        *f = f.map(|v| v + 1);
    }
    mesh.positions.push(DVec3::splat(9.0));
    let valid = validate(mesh).unwrap();
    assert_eq!(valid.mesh, triangle_fan());
    assert_eq!(
        valid.warnings,
        vec!["2 vertices not used by any face were dropped".to_string()]
    );
}

#[test]
fn every_error_has_a_distinct_code() {
    let codes = [
        ValidationError::NoVertices.code(),
        ValidationError::NoFaces.code(),
        ValidationError::TooManyFaces { faces: 0, limit: 0 }.code(),
        ValidationError::IndexOutOfRange {
            face: 0,
            vertex: 0,
            vertices: 0,
        }
        .code(),
        ValidationError::NonFiniteCoordinate {
            vertex: 0,
            x: 0.0,
            y: 0.0,
            z: 0.0,
        }
        .code(),
        ValidationError::CoordinateOverflow {
            vertex: 0,
            x: 0.0,
            y: 0.0,
            z: 0.0,
            limit: 0.0,
        }
        .code(),
        ValidationError::RepeatedVertexInFace { face: 0, vertex: 0 }.code(),
        ValidationError::ZeroAreaFace {
            face: 0,
            area: 0.0,
            diagonal: 0.0,
        }
        .code(),
        ValidationError::DuplicateFace {
            first: 0,
            second: 0,
        }
        .code(),
        ValidationError::NonManifoldEdge {
            a: 0,
            b: 0,
            faces: 0,
        }
        .code(),
        ValidationError::NonManifoldVertex { vertex: 0, fans: 0 }.code(),
        ValidationError::NonOrientable { face: 0 }.code(),
        ValidationError::InconsistentOrientation {
            a: 0,
            b: 0,
            face_a: 0,
            face_b: 0,
        }
        .code(),
        ValidationError::SeveralComponents { components: 0 }.code(),
        ValidationError::UnsupportedTopology {
            kind: SurfaceKind::Sphere,
        }
        .code(),
    ];
    let mut sorted = codes.to_vec();
    sorted.sort_unstable();
    sorted.dedup();
    assert_eq!(sorted.len(), codes.len());
    assert!(
        codes
            .iter()
            .all(|c| c.chars().all(|ch| ch.is_ascii_lowercase() || ch == '_'))
    );
}
