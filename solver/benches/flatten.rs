//! Times every stage of part one (operators, orientation, repair, Cholesky factorisations, BFF solve) on a ~100k-face disk, single-threaded.

use solver::analysis::feasibility::scale_verdict;
use solver::analysis::flatten::{flattening_with_factor, interior_laplacian, map_distortion};
use solver::analysis::orientation::oriented_mesh;
use solver::analysis::repair::repaired_surface;
use solver::corpus;
use solver::mesh::operators::{cotan_laplacian, mean_curvature_signed, mixed_area_mass};
use solver::mesh::topology::topology;
use solver::params::{OrientationChoice, RepairParams};
use solver::progress::Monitor;
use std::time::Instant;

const REPETITIONS: usize = 3;

/// Runs `f` a few times and returns its last result with the fastest and median wall time.
fn timed<T>(mut f: impl FnMut() -> T) -> (T, f64, f64) {
    let mut times = Vec::with_capacity(REPETITIONS);
    let mut last = None;
    for _ in 0..REPETITIONS {
        let clock = Instant::now();
        last = Some(f());
        times.push(clock.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    (
        last.expect("REPETITIONS > 0"),
        times[0],
        times[times.len() / 2],
    )
}

fn main() {
    faer::set_global_parallelism(faer::Par::Seq);
    let mesh = corpus::paraboloid_dome(1.0, 0.5, 130);
    let topo = topology(&mesh).expect("generated disk is manifold");
    let monitor = Monitor::silent();
    println!(
        "paraboloid_dome(1.0, 0.5, 130): {} vertices, {} faces, single-threaded",
        mesh.n_vertices(),
        mesh.n_faces()
    );
    println!("{:<24} {:>10} {:>10}", "stage", "min ms", "median ms");
    let row = |name: &str, min: f64, median: f64| {
        println!("{name:<24} {:>10.2} {:>10.2}", 1e3 * min, 1e3 * median)
    };

    let (laplacian, min, med) = timed(|| cotan_laplacian(&mesh));
    row("laplacian", min, med);
    let (mass, min, med) = timed(|| mixed_area_mass(&mesh));
    row("mass", min, med);
    let (_, min, med) = timed(|| mean_curvature_signed(&mesh, &topo, &laplacian, &mass));
    row("curvature", min, med);
    let (oriented, min, med) =
        timed(|| oriented_mesh(&mesh, &topo, OrientationChoice::Auto).expect("orientable"));
    row("orientation", min, med);
    let (repaired, min, med) = timed(|| {
        repaired_surface(
            &oriented.mesh,
            &oriented.topology,
            &RepairParams::default(),
            &monitor,
        )
        .expect("repair")
    });
    row("repair (dome: checks only)", min, med);

    let target = &repaired.mesh;
    let (system, min, med) = timed(|| interior_laplacian(target, &oriented.topology));
    row("interior block L_II", min, med);
    let (symbolic, min, med) = timed(|| system.symbolic_cholesky().expect("symbolic"));
    row("symbolic factorisation", min, med);
    let (cholesky, min, med) =
        timed(|| system.numeric_cholesky(symbolic.clone()).expect("numeric"));
    row("numeric factorisation", min, med);
    let laplacian = cotan_laplacian(target);
    let (flat, min, med) = timed(|| {
        flattening_with_factor(target, &oriented.topology, &laplacian, &cholesky, &monitor)
            .expect("bff")
    });
    row("BFF solve", min, med);
    let (distortion, min, med) = timed(|| map_distortion(target, &flat.positions));
    row("distortion check", min, med);
    let verdict = scale_verdict(target, &flat.log_scale, &[], 1.8);
    println!(
        "scale ratio {:.4}, quasi-conformal mean {:.5} max {:.5}, flipped {}",
        verdict.ratio,
        distortion.quasi_conformal_mean,
        distortion.quasi_conformal_max,
        distortion.flipped_triangles
    );
}
