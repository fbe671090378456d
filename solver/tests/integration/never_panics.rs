//! Property tests: no input bytes make a reader or validation panic; every failure is a typed error with a code.
//!
//! The inputs are random bytes and valid files of every format mutated by byte flips,
//! truncations, inserted garbage and absurd counts in headers.

use crate::common::encoders;

use proptest::prelude::*;
use solver::corpus;
use solver::input::formats::{MeshFormat, RawMesh, obj_bytes, read_mesh};
use solver::input::validate::{ValidationLimits, valid_mesh_from_bytes, validated_mesh};
use solver::mesh::TriMesh;

const FORMATS: [MeshFormat; 5] = [
    MeshFormat::Obj,
    MeshFormat::Stl,
    MeshFormat::Ply,
    MeshFormat::Gltf,
    MeshFormat::Glb,
];

/// Feeds the bytes to detection, every reader, validation and the combined entry point.
/// Reaching the end is the property: a panic fails the test.
fn exercise(bytes: &[u8]) {
    let limits = ValidationLimits { faces_max: 100_000 };
    for format in FORMATS {
        match read_mesh(bytes, format) {
            Ok(raw) => match validated_mesh(raw, &limits) {
                Ok(valid) => assert_eq!(
                    valid.topology.n_vertices_referenced,
                    valid.mesh.n_vertices()
                ),
                Err(e) => assert!(!e.code().is_empty() && !e.to_string().is_empty()),
            },
            Err(e) => assert!(!e.code().is_empty() && !e.to_string().is_empty()),
        }
    }
    let _ = MeshFormat::detect(None, bytes);
    for name in ["m.obj", "m.stl", "m.ply", "m.gltf", "m.glb", "m.bin"] {
        if let Err(e) = valid_mesh_from_bytes(bytes, Some(name), &limits) {
            assert!(!e.code().is_empty());
        }
    }
}

/// One valid file per encoding, of a small generated surface.
fn seed_files() -> Vec<Vec<u8>> {
    let mesh = corpus::sphere_cap(1.0, 1.0, 2);
    let mut box_like = obj_bytes(&mesh.positions, &mesh.faces);
    box_like.extend(b"f 1 2 3 4\nf -1 -2 -3 -4 -5\nvt 0 0\nl 1 2\n");
    vec![
        obj_bytes(&mesh.positions, &mesh.faces),
        box_like,
        encoders::stl_ascii(&mesh),
        encoders::stl_binary(&mesh),
        encoders::ply_ascii(&mesh),
        encoders::ply_binary(&mesh, false, true),
        encoders::ply_binary(&mesh, true, false),
        encoders::glb(&mesh),
        encoders::gltf_embedded(&mesh),
    ]
}

#[derive(Clone, Debug)]
enum Mutation {
    Flip {
        at: usize,
        value: u8,
    },
    Truncate {
        at: usize,
    },
    Insert {
        at: usize,
        garbage: Vec<u8>,
    },
    /// Replaces a run of digits with a huge number (header counts, indices, lengths).
    HugeNumber {
        nth: usize,
        digits: &'static str,
    },
    /// Overwrites four bytes with a little-endian u32 (binary counts and lengths).
    Word {
        at: usize,
        value: u32,
    },
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        (any::<usize>(), any::<u8>()).prop_map(|(at, value)| Mutation::Flip { at, value }),
        any::<usize>().prop_map(|at| Mutation::Truncate { at }),
        (any::<usize>(), prop::collection::vec(any::<u8>(), 1..16))
            .prop_map(|(at, garbage)| Mutation::Insert { at, garbage }),
        (
            any::<usize>(),
            prop::sample::select(vec![
                "1000000000000",
                "18446744073709551615",
                "4294967295",
                "-1",
                "0",
                "99999999999999999999999"
            ])
        )
            .prop_map(|(nth, digits)| Mutation::HugeNumber { nth, digits }),
        (
            any::<usize>(),
            prop::sample::select(vec![0u32, 1, 0x7fff_ffff, u32::MAX, 12, 84])
        )
            .prop_map(|(at, value)| Mutation::Word { at, value }),
    ]
}

fn mutated(mut bytes: Vec<u8>, m: &Mutation) -> Vec<u8> {
    if bytes.is_empty() {
        return bytes;
    }
    let n = bytes.len();
    match m {
        Mutation::Flip { at, value } => bytes[at % n] ^= value | 1,
        Mutation::Truncate { at } => bytes.truncate(at % n),
        Mutation::Insert { at, garbage } => {
            let at = at % n;
            bytes.splice(at..at, garbage.iter().copied());
        }
        Mutation::HugeNumber { nth, digits } => {
            let runs: Vec<(usize, usize)> = {
                let mut runs = Vec::new();
                let mut i = 0;
                while i < n {
                    if bytes[i].is_ascii_digit() {
                        let start = i;
                        while i < n && bytes[i].is_ascii_digit() {
                            i += 1;
                        }
                        runs.push((start, i));
                    } else {
                        i += 1;
                    }
                }
                runs
            };
            if !runs.is_empty() {
                let (start, end) = runs[nth % runs.len()];
                bytes.splice(start..end, digits.bytes());
            }
        }
        Mutation::Word { at, value } => {
            let at = at % n;
            for (k, b) in value.to_le_bytes().into_iter().enumerate() {
                if let Some(slot) = bytes.get_mut(at + k) {
                    *slot = b;
                }
            }
        }
    }
    bytes
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn random_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..600)) {
        exercise(&bytes);
    }

    #[test]
    fn random_bytes_behind_a_format_prefix_never_panic(
        prefix in prop::sample::select(vec![
            &b"glTF\x02\x00\x00\x00"[..], b"ply\nformat ascii 1.0\n", b"ply\nformat binary_big_endian 1.0\nelement vertex 3\n",
            b"solid x\nfacet normal 0 0 1\n", b"{\"asset\":{\"version\":\"2.0\"},", b"v 0 0 0\nv 1 0 0\nf ",
        ]),
        tail in prop::collection::vec(any::<u8>(), 0..300),
    ) {
        let mut bytes = prefix.to_vec();
        bytes.extend(tail);
        exercise(&bytes);
    }

    #[test]
    fn mutated_valid_files_never_panic(file in 0usize..9, mutations in prop::collection::vec(mutation(), 1..4)) {
        let seeds = seed_files();
        let mut bytes = seeds[file % seeds.len()].clone();
        for m in &mutations {
            bytes = mutated(bytes, m);
        }
        exercise(&bytes);
    }

    #[test]
    fn random_meshes_never_panic_validation(
        positions in prop::collection::vec(
            prop::array::uniform3(prop_oneof![-2.0..2.0f64, Just(0.0), Just(f64::NAN), Just(f64::INFINITY), Just(1e300)]), 0..12),
        faces in prop::collection::vec(prop::array::uniform3(0usize..14), 0..20),
    ) {
        let mesh = TriMesh::new(positions.into_iter().map(glam::DVec3::from_array).collect(), faces);
        match validated_mesh(RawMesh { mesh, warnings: vec![] }, &ValidationLimits { faces_max: 15 }) {
            Ok(valid) => prop_assert_eq!(valid.topology.boundary_loops.len(), 1),
            Err(e) => prop_assert!(!e.code().is_empty()),
        }
    }
}

/// Counts that would need terabytes if believed are refused without allocating them.
#[test]
fn absurd_header_counts_are_refused_quickly() {
    let ply = b"ply\nformat binary_little_endian 1.0\nelement vertex 1000000000000\nproperty float x\nproperty float y\n\
property float z\nelement face 1000000000000\nproperty list uint uint vertex_indices\nend_header\n";
    assert_eq!(
        read_mesh(ply, MeshFormat::Ply).unwrap_err().code(),
        "truncated_file"
    );
    let ply = b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n\
element face 1\nproperty list uint uint vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n4294967295 0 1 2\n";
    assert_eq!(
        read_mesh(ply, MeshFormat::Ply).unwrap_err().code(),
        "truncated_file"
    );
    let mut stl = vec![0u8; 80];
    stl.extend(u32::MAX.to_le_bytes());
    assert_eq!(
        read_mesh(&stl, MeshFormat::Stl).unwrap_err().code(),
        "truncated_file"
    );
}

/// Writes `seed_files()` into the per-target corpus folders for the cargo-fuzz targets in `fuzz/`,
/// so the fuzzer starts from the same valid files: under `$SEED_DIR` when `fuzz/seed.sh` sets it,
/// else into a temporary folder. Either way each written seed must read as a mesh with its
/// target's reader, since a seed its target refuses would start the fuzzer from nothing.
#[test]
fn write_fuzz_seed_corpora() {
    let scratch = std::env::temp_dir().join(format!("auxetic-seeds-{}", std::process::id()));
    let dir = std::env::var("SEED_DIR").unwrap_or_else(|_| scratch.display().to_string());
    let targets = [
        ("read_obj", MeshFormat::Obj),
        ("read_obj", MeshFormat::Obj),
        ("read_stl", MeshFormat::Stl),
        ("read_stl", MeshFormat::Stl),
        ("read_ply", MeshFormat::Ply),
        ("read_ply", MeshFormat::Ply),
        ("read_ply", MeshFormat::Ply),
        ("read_glb", MeshFormat::Glb),
        ("read_gltf", MeshFormat::Gltf),
    ];
    for (k, (bytes, (target, format))) in seed_files().iter().zip(targets).enumerate() {
        let folder = format!("{dir}/{target}");
        std::fs::create_dir_all(&folder).unwrap();
        let path = format!("{folder}/generated_{k}");
        std::fs::write(&path, bytes).unwrap();
        let written = std::fs::read(&path).unwrap();
        if let Err(e) = read_mesh(&written, format) {
            panic!("seed {k} for {target} does not read: {e}");
        }
    }
    let _ = std::fs::remove_dir_all(&scratch);
}

/// Inputs found by fuzzing (cargo fuzz, `fuzz/`), kept as regression tests.
#[test]
fn fuzz_regressions() {
    let cases: &[&[u8]] = &[
        // A GLB header declaring a total length below its own 12 bytes: the gltf crate
        // subtracted 12 from it unchecked (found by read_glb and read_gltf).
        b"glTF\x02\x00\x00\x00\x0b\x00\x00\x00\x00\x00\x00\x00JSON{}",
        b"glTF\x0d\x00\x00\x00\x00\x00\x00\x00\x02\x00\x00\x00",
        // A POSITION accessor index past the accessor list: gltf-json's validation indexed
        // with it unchecked (found by read_gltf and read_glb).
        br#"{"accessors":[],"asset":{"version":"2.0"},"meshes":[{"primitives":[{"attributes":{"POSITION":5}}]}]}"#,
    ];
    for case in cases {
        exercise(case);
    }
}
