//! Deployed triangle size against the conformal scale, per triangle: prints the ratio by how many openings hold a triangle's corners and draws the flat linkage coloured by it.
//!
//! `cargo run -p solver --example size_map -- SURFACE [--triangles N] [--svg FILE]
//! [--no-repair] [--epsilon E] [--sim] [--colour equilateral]`, where SURFACE is an OBJ file
//! in millimetres, a corpus surface (`auxetic example --list`, clean triangulation) or one of
//! `double_dome`, `two_bump`, `cap`, `paraboloid` (generated here). With `--colour
//! equilateral` the drawing shows each triangle's equilateral error against its target instead.
//! The ratio of a triangle is its mean deployed side over half the flat lattice spacing times
//! e^-u at its lattice face's centroid (`solver::linkage::sizes`); 1 means the deployed state
//! follows the conformal map there.

use glam::{DVec2, DVec3};
use solver::analysis::analysis;
use solver::corpus;
use solver::input::validate::{ValidationLimits, valid_mesh_from_bytes};
use solver::linkage::deployed::deployed_positions;
use solver::linkage::design::linkage_design;
use solver::linkage::kagome::kagome_linkage;
use solver::linkage::lattice::triangle_lattice;
use solver::linkage::lift::{FlatLocator, lifted_points};
use solver::linkage::sizes::{
    conformal_sides, corner_openings, lattice_face_corners, size_ratios, size_ratios_per_triangle,
};
use solver::mesh::TriMesh;
use solver::mesh::closest_point::SurfaceIndex;
use solver::mesh::topology::topology;
use solver::params::DesignParams;
use solver::progress::Monitor;
use std::collections::BTreeMap;
use std::f64::consts::PI;
use std::fmt::Write;

/// Two domes of footprint radius 50 mm, 90 mm apart and 30 mm high, merged by a smooth
/// maximum over the union of their footprints, which is star-shaped from the origin: the ring
/// disk is stretched along each ray to the footprint's boundary.
fn double_dome(rings: usize) -> TriMesh {
    let (points, faces) = corpus::unit_disk(rings);
    let (radius, centre, height) = (50.0, 45.0, 30.0);
    // Distance along direction d from the origin to the circle of `radius` about (c, 0).
    let reach = |d: DVec2, c: f64| {
        let b = d.x * c;
        b + (b * b - (c * c - radius * radius)).sqrt()
    };
    let positions = points
        .iter()
        .map(|p| {
            let r = p.length();
            let d = if r > 0.0 { *p / r } else { DVec2::X };
            let q = d * r * reach(d, centre).max(reach(d, -centre));
            let f = |c: f64| {
                (1.0 - (q - DVec2::new(c, 0.0)).length_squared() / (radius * radius)).max(0.0)
            };
            let z = height * (f(centre).powi(2) + f(-centre).powi(2)).sqrt();
            DVec3::new(q.x, q.y, z)
        })
        .collect();
    TriMesh::new(positions, faces)
}

fn surface(name: &str) -> TriMesh {
    match name {
        "double_dome" => double_dome(28),
        "two_bump" => corpus::two_bump_dome(200.0, 24),
        "cap" => corpus::sphere_cap(100.0, PI / 3.0, 24),
        "paraboloid" => corpus::paraboloid_dome(100.0, 30.0, 24),
        // A dome of radius 50 mm and height 30 mm with a dent 4 mm deep at its top, and one
        // with a valley 3 mm deep across it: both need repair.
        "dimple" => corpus::height_field(28, 50.0, |x, y| {
            let r2 = x * x + y * y;
            30.0 * (1.0 - r2 / 2500.0) - 4.0 * (-r2 / 200.0).exp()
        }),
        "crease" => corpus::height_field(28, 50.0, |x, y| {
            30.0 * (1.0 - (x * x + y * y) / 2500.0) - 3.0 * (-y * y / 18.0).exp()
        }),
        name if corpus::surface(name).is_some() => corpus::surface(name)
            .map(|s| s.mesh(corpus::Triangulation::Clean))
            .unwrap_or_else(|| unreachable!()),
        path => {
            let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{path}: {e}"));
            valid_mesh_from_bytes(&bytes, Some(path), &ValidationLimits::default())
                .unwrap_or_else(|e| panic!("{path}: {e}"))
                .mesh
        }
    }
}

/// A diverging colour for log ratio t in [-1, 1]: blue below, white at 0, red above.
fn colour(t: f64) -> String {
    let t = t.clamp(-1.0, 1.0);
    let (r, g, b) = if t < 0.0 {
        (1.0 + t, 1.0 + t, 1.0)
    } else {
        (1.0, 1.0 - t, 1.0 - t)
    };
    format!(
        "#{:02x}{:02x}{:02x}",
        (255.0 * r) as u8,
        (255.0 * g) as u8,
        (255.0 * b) as u8
    )
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let name = args
        .first()
        .cloned()
        .unwrap_or_else(|| "double_dome".into());
    let value = |flag: &str| {
        args.iter()
            .position(|a| a == flag)
            .and_then(|i| args.get(i + 1).cloned())
    };
    let mut params = DesignParams {
        triangles_target: value("--triangles")
            .and_then(|v| v.parse().ok())
            .unwrap_or(2000),
        ..DesignParams::default()
    };
    params.repair.enabled = !args.iter().any(|a| a == "--no-repair");
    if let Some(e) = value("--epsilon").and_then(|v| v.parse().ok()) {
        params.repair.epsilon = e;
    }
    let mesh = surface(&name);
    let topo = topology(&mesh).expect("a manifold");
    let result = analysis(&mesh, &topo, &params, &Monitor::silent()).expect("analysis");
    println!(
        "{name}: {} vertices, scale ratio {:.4}, feasible {}, repair {:?}",
        result.mesh.n_vertices(),
        result.scale.ratio,
        result.feasible,
        result.repair.map(|r| (r.vertices_moved, r.converged))
    );
    let (target, flat) = (&result.mesh, &result.flattening.positions);
    let locator = FlatLocator::new(target, flat).expect("locator");
    let lattice = triangle_lattice(
        target,
        flat,
        &locator,
        params.triangles_target,
        params.lattice_rotation_deg,
        &Monitor::silent(),
    )
    .expect("lattice");
    let kagome = kagome_linkage(&lattice).expect("kagome");
    let conformal = conformal_sides(
        target,
        &locator,
        &lattice_face_corners(&lattice),
        lattice.spacing,
        &result.flattening.log_scale,
    );
    let initial = lifted_points(target, &locator, &kagome.vertex_flat).expect("lift");
    let surface = SurfaceIndex::new(target);
    let (deployed, report) = deployed_positions(
        &kagome,
        &initial,
        &conformal,
        &surface,
        target.bbox_diagonal(),
        &params.solver,
        &Monitor::silent(),
    )
    .expect("deployed");
    println!(
        "{} triangles, spacing {:.3}, equilateral {:.2e}, co-circular {:.2e}, surface {:.2e}, iterations {}, lifted {:?}, deployed {:?}",
        kagome.triangles.len(),
        lattice.spacing,
        report.equilateral_error,
        report.cocircularity_error,
        report.surface_distance,
        report.iterations,
        size_ratios(&initial, &kagome.triangles, &conformal),
        size_ratios(&deployed, &kagome.triangles, &conformal),
    );
    let ratios = size_ratios_per_triangle(&deployed, &kagome.triangles, &conformal);
    let held = corner_openings(&kagome);
    let mut classes: BTreeMap<[u8; 3], (usize, f64, f64)> = BTreeMap::new();
    for (h, r) in held.iter().zip(&ratios) {
        let mut key = *h;
        key.sort_unstable();
        let e = classes.entry(key).or_insert((0, f64::INFINITY, 0.0));
        e.0 += 1;
        e.1 = e.1.min(*r);
        e.2 = e.2.max(*r);
    }
    println!("openings holding the corners: count, ratio min, ratio max");
    for (k, (n, lo, hi)) in &classes {
        println!("  {k:?}: {n:5} {lo:.3} {hi:.3}");
    }
    if args.iter().any(|a| a == "--sim") {
        let design = match linkage_design(
            &result.mesh,
            &result.flattening.positions,
            &result.flattening.log_scale,
            &params,
            &Monitor::silent(),
        ) {
            Ok(d) => d,
            Err(e) => {
                println!("linkage: {e}");
                return;
            }
        };
        println!(
            "rest: sides {:.3}..{:.3}, quality {:?}",
            design.quality.side_min, design.quality.side_max, design.quality.sizes
        );
        let surface = solver::mesh::closest_point::SurfaceIndex::new(&result.mesh);
        match solver::simulation::simulation(
            &design.linkage,
            &surface,
            result.mesh.bbox_diagonal(),
            params.solver.iterations_max_simulation,
            &Monitor::silent(),
        ) {
            Ok(sim) => println!(
                "simulation: converged {} ({}), {} steps, deviation max {:.2e} mean {:.2e}",
                sim.converged,
                sim.stopped.words(),
                sim.steps,
                sim.deviation_max,
                sim.deviation_mean
            ),
            Err(e) => println!("simulation: {e}"),
        }
    }
    if let Some(path) = value("--svg") {
        let flat = &kagome.vertex_flat;
        let (lo, hi) = flat.iter().fold(
            (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY)),
            |(lo, hi), p| (lo.min(*p), hi.max(*p)),
        );
        let size = hi - lo;
        let mut svg = String::new();
        let _ = writeln!(
            svg,
            r#"<svg xmlns="http://www.w3.org/2000/svg" viewBox="{} {} {} {}" width="1600">"#,
            lo.x - 0.02 * size.x,
            -hi.y - 0.02 * size.y,
            1.04 * size.x,
            1.04 * size.y
        );
        // With `--colour equilateral`, each triangle's equilateral error against the target:
        // white at a tenth of it, full red at ten times it.
        let by_equilateral = value("--colour").as_deref() == Some("equilateral");
        let errors = solver::linkage::quality::equilateral_errors(&deployed, &kagome.triangles);
        let shade = |k: usize| {
            if by_equilateral {
                (errors[k] / solver::targets::EQUILATERAL_ERROR_MAX)
                    .log10()
                    .max(-1.0)
            } else {
                ratios[k].ln() / 1.5f64.ln()
            }
        };
        if by_equilateral {
            let worst = (0..errors.len()).max_by(|&a, &b| errors[a].total_cmp(&errors[b]));
            if let Some(w) = worst {
                let c = kagome.triangles[w]
                    .map(|v| deployed[v])
                    .iter()
                    .sum::<DVec3>()
                    / 3.0;
                println!(
                    "equilateral worst {:.2e} at triangle {w}, deployed centroid {c:.2}",
                    errors[w]
                );
            }
        }
        for (k, t) in kagome.triangles.iter().enumerate() {
            let pts: Vec<String> = t
                .iter()
                .map(|&v| format!("{:.4},{:.4}", flat[v].x, -flat[v].y))
                .collect();
            let _ = writeln!(
                svg,
                r#"<polygon points="{}" fill="{}" stroke="black" stroke-width="{:.4}"/>"#,
                pts.join(" "),
                colour(shade(k)),
                0.002 * size.x
            );
        }
        let ring = &result.topology.boundary_loops[0];
        let pts: Vec<String> = ring
            .iter()
            .map(|&v| {
                let p = result.flattening.positions[v];
                format!("{:.4},{:.4}", p.x, -p.y)
            })
            .collect();
        let _ = writeln!(
            svg,
            r#"<polygon points="{}" fill="none" stroke="green" stroke-width="{:.4}"/>"#,
            pts.join(" "),
            0.003 * size.x
        );
        svg.push_str("</svg>\n");
        std::fs::write(&path, svg).expect("write svg");
        println!("wrote {path} (blue: smaller than conformal, red: larger; full colour at 1.5x)");
    }
}
