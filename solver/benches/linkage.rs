//! Per-stage wall time of the linkage stages on a spherical dome at several sizes (run with RAYON_NUM_THREADS=1 for one core).

use glam::DVec2;
use solver::linkage_design::linkage_design;
use solver::params::DesignParams;
use solver::progress::Monitor;
use solver::surfaces;
use std::f64::consts::PI;

fn main() {
    // `cargo bench --bench linkage -- 100000` adds sizes; the default covers the brief's table.
    let mut sizes: Vec<usize> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    if sizes.is_empty() {
        sizes = vec![2000, 8000, 32000];
    }
    let r = 100.0;
    let mesh = surfaces::sphere_cap(r, PI / 3.0, 60);
    // Stereographic projection: an exact conformal flattening of the cap.
    let flat: Vec<DVec2> = mesh
        .positions
        .iter()
        .map(|p| p.truncate() * (r / (r + p.z)))
        .collect();
    println!("threads: {}", rayon::current_num_threads());
    println!(
        "{:>8} {:>9} {:>10} {:>8} {:>13} {:>6} {:>13} {:>6} {:>10} {:>9} {:>9} {:>9} {:>9}",
        "target",
        "triangles",
        "lattice_s",
        "lift_s",
        "optimize_3d_s",
        "it_3d",
        "optimize_2d_s",
        "it_2d",
        "3d+2d_s",
        "equi",
        "cocirc",
        "surface",
        "rest_edge"
    );
    for n in sizes {
        let params = DesignParams {
            triangles_target: n,
            ..DesignParams::default()
        };
        match linkage_design(&mesh, &flat, &params, &Monitor::silent()) {
            Ok(d) => {
                let (t, q) = (d.timings, &d.quality);
                println!(
                    "{:>8} {:>9} {:>10.3} {:>8.3} {:>13.3} {:>6} {:>13.3} {:>6} {:>10.3} {:>9.2e} {:>9.2e} {:>9.2e} {:>9.2e}",
                    n,
                    q.triangles,
                    t.lattice_s,
                    t.lift_s,
                    t.optimize_3d_s,
                    q.iterations_3d,
                    t.optimize_2d_s,
                    q.iterations_2d,
                    t.optimize_3d_s + t.optimize_2d_s,
                    q.equilateral_error,
                    q.cocircularity_error,
                    q.surface_distance,
                    q.rest_edge_error
                );
            }
            Err(e) => println!("{n:>8} failed: {e}"),
        }
    }
}
