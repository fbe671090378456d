//! Benchmark: reading and validating a generated 100k-face mesh in every format; prints seconds per stage.

use solver::corpus;
use solver::input::formats::{MeshFormat, obj_bytes, read_mesh};
use solver::input::validate::{ValidationLimits, validated_mesh};
use std::time::Instant;

/// Best of a few runs, in seconds.
fn seconds<T>(runs: usize, mut f: impl FnMut() -> T) -> f64 {
    (0..runs)
        .map(|_| {
            let start = Instant::now();
            std::hint::black_box(f());
            start.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

fn main() {
    // 6 rings^2 faces: 130 rings give about 100k faces.
    let mesh = corpus::sphere_cap(1.0, 1.2, 130);
    let obj = obj_bytes(&mesh.positions, &mesh.faces);
    println!(
        "mesh: {} vertices, {} faces, OBJ {} bytes",
        mesh.n_vertices(),
        mesh.n_faces(),
        obj.len()
    );
    println!(
        "obj_bytes: {:.3} s",
        seconds(3, || obj_bytes(&mesh.positions, &mesh.faces))
    );
    println!(
        "read_mesh OBJ: {:.3} s",
        seconds(3, || read_mesh(&obj, MeshFormat::Obj))
    );
    let raw = match read_mesh(&obj, MeshFormat::Obj) {
        Ok(raw) => raw,
        Err(e) => {
            eprintln!("cannot read the generated OBJ: {e}");
            std::process::exit(1);
        }
    };
    let limits = ValidationLimits::default();
    println!(
        "validated_mesh: {:.3} s",
        seconds(3, || validated_mesh(raw.clone(), &limits))
    );

    // A binary STL of the same surface, to time the welding of a triangle soup.
    let mut stl = vec![0u8; 80];
    stl.extend((mesh.n_faces() as u32).to_le_bytes());
    for f in 0..mesh.n_faces() {
        stl.extend([0u8; 12]);
        for p in mesh.face_corners(f) {
            for c in p.to_array() {
                stl.extend((c as f32).to_le_bytes());
            }
        }
        stl.extend([0, 0]);
    }
    println!(
        "read_mesh binary STL (welding): {:.3} s",
        seconds(3, || read_mesh(&stl, MeshFormat::Stl))
    );
}
