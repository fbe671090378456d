//! End-to-end checks of the linkage stages (lattice, lift, Kagome, deployed and rest states) on generated surfaces.

use crate::common::flat_maps;

use flat_maps::{shallow_dome, sphere_cap_60};
use glam::{DVec2, DVec3};
use solver::corpus;
use solver::linkage::design::{LinkageDesign, linkage_design};
use solver::linkage::kagome::kagome_linkage;
use solver::linkage::lattice::triangle_lattice;
use solver::linkage::lift::{FlatLocator, lifted_points};
use solver::linkage::linkage_json_bytes;
use solver::mesh::TriMesh;
use solver::mesh::closest_point::SurfaceIndex;
use solver::params::DesignParams;
use solver::progress::{Monitor, Stage};
use solver::projective::{ConstraintSet, Projection, ProjectiveSolver, SolveOptions};
use solver::targets::{
    COCIRCULARITY_ERROR_MAX, EQUILATERAL_ERROR_MAX, REST_EDGE_ERROR_MAX, SIZE_RATIO_MAX,
    SURFACE_DISTANCE_MAX,
};
use std::f64::consts::PI;

/// A least-squares conformal map (Levy et al. 2002) with two boundary vertices pinned: the
/// energy E_D(u) + E_D(v) - Area(u, v) with the cotan Dirichlet energy. The xy projection of
/// the elongated two-bump dome is far from conformal, so the test flattens it with this until
/// the BFF stage is merged.
fn conformal_flattening(mesh: &TriMesh) -> Vec<DVec2> {
    use faer::Side;
    use faer::linalg::solvers::SolveCore;
    use faer::sparse::{SparseColMat, Triplet};
    let n = mesh.n_vertices();
    let topo = solver::mesh::topology::topology(mesh).unwrap();
    let boundary = &topo.boundary_loops[0];
    let pins = [boundary[0], boundary[boundary.len() / 2]];
    // Unknowns: u of the free vertices, then v.
    let mut free_index = vec![usize::MAX; n];
    let mut n_free = 0;
    for (v, index) in free_index.iter_mut().enumerate() {
        if !pins.contains(&v) {
            *index = n_free;
            n_free += 1;
        }
    }
    let pinned = |v: usize| mesh.positions[v].truncate();
    let mut triplets = Vec::new();
    let mut rhs = vec![0.0; 2 * n_free];
    // Adds q * z_i z_j (symmetrised) to the quadratic form, z_k = coordinate c_k of vertex v_k.
    let mut add = |(vi, ci): (usize, usize), (vj, cj): (usize, usize), q: f64| {
        for ((va, ca), (vb, cb)) in [((vi, ci), (vj, cj)), ((vj, cj), (vi, ci))] {
            let row = free_index[va];
            if row == usize::MAX {
                continue;
            }
            let r = row + ca * n_free;
            if free_index[vb] == usize::MAX {
                let p = pinned(vb);
                rhs[r] -= 0.5 * q * if cb == 0 { p.x } else { p.y };
            } else {
                triplets.push(Triplet::new(r, free_index[vb] + cb * n_free, 0.5 * q));
            }
        }
    };
    for &[a, b, c] in &mesh.faces {
        for (i, j, k) in [(a, b, c), (b, c, a), (c, a, b)] {
            let (pi, pj, pk) = (mesh.positions[i], mesh.positions[j], mesh.positions[k]);
            let cot = (pi - pk).dot(pj - pk) / (pi - pk).cross(pj - pk).length();
            // Dirichlet energy: (cot / 4) (z_i - z_j)^2 per corner, for u and for v.
            let w = 0.25 * cot;
            for coord in 0..2 {
                add((i, coord), (i, coord), w);
                add((j, coord), (j, coord), w);
                add((i, coord), (j, coord), -2.0 * w);
            }
        }
    }
    for w in 0..boundary.len() {
        let (i, j) = (boundary[w], boundary[(w + 1) % boundary.len()]);
        // -Area: -0.5 (u_i v_j - u_j v_i).
        add((i, 0), (j, 1), -0.5);
        add((j, 0), (i, 1), 0.5);
    }
    let matrix =
        SparseColMat::<usize, f64>::try_new_from_triplets(2 * n_free, 2 * n_free, &triplets)
            .unwrap();
    let llt = matrix.sp_cholesky(Side::Lower).unwrap();
    let mut sol = faer::Mat::<f64>::from_fn(2 * n_free, 1, |i, _| rhs[i]);
    llt.solve_in_place_with_conj(faer::Conj::No, sol.as_mut());
    (0..n)
        .map(|v| {
            if free_index[v] == usize::MAX {
                pinned(v)
            } else {
                DVec2::new(sol[(free_index[v], 0)], sol[(free_index[v] + n_free, 0)])
            }
        })
        .collect()
}

/// The elongated two-bump dome (length 200 mm) at half its height, with a least-squares
/// conformal flattening (two pinned vertices; at full height this map's scale range exceeds
/// the factor 2 the linkage can expand). The full height runs through the real pipeline in
/// `two_bump_dome_at_full_height_through_the_pipeline_meets_every_target`.
fn two_bump() -> (TriMesh, Vec<DVec2>) {
    let mut mesh = corpus::two_bump_dome(200.0, 20);
    for p in &mut mesh.positions {
        p.z *= 0.5;
    }
    let flat = conformal_flattening(&mesh);
    (mesh, flat)
}

fn params(triangles: usize) -> DesignParams {
    DesignParams {
        triangles_target: triangles,
        ..DesignParams::default()
    }
}

fn check_quality(name: &str, design: &LinkageDesign, target: usize) {
    let q = &design.quality;
    println!("{name}: {:?}", q);
    let count_error = (q.triangles as f64 - target as f64).abs() / target as f64;
    assert!(
        count_error < 0.03,
        "{name}: {} triangles for a target of {target}",
        q.triangles
    );
    assert!(
        q.equilateral_error < EQUILATERAL_ERROR_MAX,
        "{name}: equilateral error {}",
        q.equilateral_error
    );
    assert!(
        q.cocircularity_error < COCIRCULARITY_ERROR_MAX,
        "{name}: co-circularity {}",
        q.cocircularity_error
    );
    assert!(
        q.surface_distance < SURFACE_DISTANCE_MAX,
        "{name}: surface distance {}",
        q.surface_distance
    );
    assert!(
        q.coverage_spacings < 2.0,
        "{name}: coverage {}",
        q.coverage_spacings
    );
    assert!(
        q.rest_edge_error < REST_EDGE_ERROR_MAX,
        "{name}: rest edge error {}",
        q.rest_edge_error
    );
    assert_eq!(q.overlapping_pairs, 0, "{name}: overlapping rest triangles");
    assert_eq!(q.mirrored, 0, "{name}: mirrored rest triangles");
    // Every deployed triangle has the side the conformal map gives it, within a few percent,
    // so the deployed sides range as much as the conformal scale does and no more.
    assert!(
        q.sizes.worst < SIZE_RATIO_MAX,
        "{name}: deployed over conformal side {:?}",
        q.sizes
    );
    assert!(
        q.sizes.deployed_side_range < SIZE_RATIO_MAX * q.sizes.conformal_side_range,
        "{name}: deployed sides range {:?}",
        q.sizes
    );
    // Combinatorial invariants: every vertex in one or two triangles, anchors are the single ones.
    let l = &design.linkage;
    let mut uses = vec![0usize; l.n_vertices()];
    for t in &l.triangles {
        for &v in t {
            uses[v] += 1;
        }
    }
    assert!(uses.iter().all(|&u| u == 1 || u == 2));
    let singles: Vec<usize> = (0..uses.len()).filter(|&v| uses[v] == 1).collect();
    assert_eq!(singles, l.anchors);
    assert!(l.openings.iter().all(|o| o.len() == 6));
    // Rest triangles counter-clockwise.
    for t in &l.triangles {
        let [a, b, c] = t.map(|v| l.vertices_rest[v]);
        assert!((b - a).perp_dot(c - a) > 0.0);
    }
}

#[test]
fn conformal_flattening_of_a_sphere_cap_matches_stereographic_shape() {
    // Sanity check of the test's own flattening: the flat map of a cap is a disk, so the
    // boundary lies on a circle around its centroid.
    let mesh = corpus::sphere_cap(100.0, PI / 3.0, 12);
    let flat = conformal_flattening(&mesh);
    let topo = solver::mesh::topology::topology(&mesh).unwrap();
    let ring: Vec<DVec2> = topo.boundary_loops[0].iter().map(|&v| flat[v]).collect();
    let centre = ring.iter().copied().sum::<DVec2>() / ring.len() as f64;
    let radii: Vec<f64> = ring.iter().map(|p| (*p - centre).length()).collect();
    let (lo, hi) = radii.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &r| {
        (lo.min(r), hi.max(r))
    });
    assert!((hi - lo) / hi < 0.02, "boundary radii from {lo} to {hi}");
}

#[test]
fn shallow_dome_meets_every_target() {
    // The deployed state holds triangles to the sides of a conformal map, which the xy
    // projection is not (2% off on this dome), so the dome is flattened conformally.
    let (mesh, _) = shallow_dome();
    let flat = conformal_flattening(&mesh);
    let design = flat_maps::design_on_map(&mesh, &flat, &params(800));
    check_quality("shallow dome", &design, 800);
}

#[test]
fn sphere_cap_meets_every_target_and_is_deterministic() {
    let (mesh, flat) = sphere_cap_60();
    let p = DesignParams {
        lattice_rotation_deg: 10.0,
        ..params(1200)
    };
    let a = flat_maps::design_on_map(&mesh, &flat, &p);
    check_quality("sphere cap", &a, 1200);
    let b = flat_maps::design_on_map(&mesh, &flat, &p);
    assert_eq!(
        linkage_json_bytes(&a.linkage),
        linkage_json_bytes(&b.linkage)
    );
}

#[test]
fn two_bump_dome_meets_every_target() {
    let (mesh, flat) = two_bump();
    let design = flat_maps::design_on_map(
        &mesh,
        &flat,
        &DesignParams {
            pre_open: 0.2,
            ..params(1000)
        },
    );
    check_quality("two-bump dome", &design, 1000);
}

/// The full-height dome needs a finer lattice than the domes above: its scale ratio after
/// repair and BFF is 1.49, and with 1000 triangles (flat spacing about 6 mm) the anchor
/// triangles at the two pointed ends of the ellipse, where the boundary turns on a radius of
/// 25 mm and the surface meets the ground steeply, shrink from side 3.1 to 1.8 mm in the
/// deployed-state solve (equilateral error 1.7%, co-circularity 0.7%), so the side range
/// exceeds the factor 2 and the rest stage rejects it; 3000 triangles still miss (0.56% and
/// 0.33%); 6000 triangles meet every target.
#[test]
fn two_bump_dome_at_full_height_through_the_pipeline_meets_every_target() {
    // The real pipeline: orientation, curvature repair and Boundary First Flattening
    // (`analysis`), then the linkage stages on the repaired surface.
    let mesh = corpus::two_bump_dome(200.0, 24);
    let topology = solver::mesh::topology::topology(&mesh).unwrap();
    let p = DesignParams {
        pre_open: 0.2,
        ..params(6000)
    };
    let analysis = solver::analysis::analysis(&mesh, &topology, &p, &Monitor::silent()).unwrap();
    assert!(analysis.feasible, "scale ratio {}", analysis.scale.ratio);
    let design = linkage_design(
        &analysis.mesh,
        &analysis.flattening.positions,
        &analysis.flattening.log_scale,
        &p,
        &Monitor::silent(),
    )
    .unwrap();
    check_quality("two-bump dome, full height", &design, 6000);
}

/// Coarse lattices: with 500 and 1000 triangles on the full-height two-bump dome (flat
/// spacing 6 to 9 mm against bumps of 50 mm) and 300 on the stereographically flattened cap,
/// the deployed triangles keep their conformal sides within a few percent, so the side range
/// is the conformal ratio and the rest state accepts it. Without the size term of the deployed
/// state the up and down triangles of the two-bump dome breathe apart (sides from 1.8 to 3.1
/// mm at 1000 triangles) and the rest state refuses the range.
#[test]
fn deployed_sizes_follow_the_conformal_scale_at_coarse_lattices() {
    let mesh = corpus::two_bump_dome(200.0, 24);
    let topology = solver::mesh::topology::topology(&mesh).unwrap();
    let analysis =
        solver::analysis::analysis(&mesh, &topology, &params(500), &Monitor::silent()).unwrap();
    let (cap, cap_flat) = sphere_cap_60();
    let cap_scale = flat_maps::log_scale_of_map(&cap, &cap_flat);
    let cases = [
        (
            &analysis.mesh,
            &analysis.flattening.positions,
            &analysis.flattening.log_scale,
            500,
        ),
        (
            &analysis.mesh,
            &analysis.flattening.positions,
            &analysis.flattening.log_scale,
            1000,
        ),
        (&cap, &cap_flat, &cap_scale, 300),
    ];
    for (mesh, flat, log_scale, n) in cases {
        let design = linkage_design(mesh, flat, log_scale, &params(n), &Monitor::silent())
            .unwrap_or_else(|e| panic!("{n} triangles: {e}"));
        let s = design.quality.sizes;
        println!("{n} triangles: {s:?}");
        assert!(s.worst < SIZE_RATIO_MAX, "{n} triangles: {s:?}");
        assert!(
            s.deployed_side_range < SIZE_RATIO_MAX * s.conformal_side_range,
            "{n} triangles: {s:?}"
        );
    }
}

/// The deployed-state problem solved with plain local/global iterations: exact projections
/// (equilateral, closest point) never let the energy rise.
#[test]
fn plain_local_global_energy_never_increases() {
    let (mesh, flat) = sphere_cap_60();
    let locator = FlatLocator::new(&mesh, &flat).unwrap();
    let lattice = triangle_lattice(&mesh, &flat, &locator, 400, 0.0, &Monitor::silent()).unwrap();
    let kagome = kagome_linkage(&lattice).unwrap();
    let initial = lifted_points(&mesh, &locator, &kagome.vertex_flat).unwrap();
    let surface = SurfaceIndex::new(&mesh);
    let mut cs = ConstraintSet::new();
    for t in &kagome.triangles {
        let [a, b, c] = t.map(|v| initial[v]);
        cs.push(
            Projection::Equilateral {
                normal: (b - a).cross(c - a),
            },
            100.0,
            t,
        );
    }
    for v in 0..kagome.n_vertices() {
        cs.push(Projection::ClosestOnSurface, 1.0, &[v]);
    }
    // Perturb the start so there is something to decrease.
    let mut x: Vec<f64> = initial
        .iter()
        .enumerate()
        .flat_map(|(i, p)| (*p + DVec3::splat(((i * 7919) % 13) as f64 * 0.05)).to_array())
        .collect();
    let mut solver = ProjectiveSolver::new(3, kagome.n_vertices(), cs, Some(&surface)).unwrap();
    let opts = SolveOptions {
        iterations_max: 200,
        tolerance: 1e-12,
        anderson_history: 0,
        stage: Stage::Optimize3d,
    };
    let report = solver.solve(&mut x, &opts, &Monitor::silent()).unwrap();
    assert!(report.energies.len() > 10);
    let mut previous = report.energy_initial;
    for &e in &report.energies {
        assert!(
            e <= previous * (1.0 + 1e-12) + 1e-18,
            "energy rose from {previous} to {e}"
        );
        previous = e;
    }
    assert!(report.energy_final < 0.01 * report.energy_initial);
}

/// Anderson acceleration reaches the plain solver's final energy in fewer iterations.
#[test]
fn anderson_acceleration_needs_fewer_iterations() {
    let (mesh, flat) = sphere_cap_60();
    let locator = FlatLocator::new(&mesh, &flat).unwrap();
    let lattice = triangle_lattice(&mesh, &flat, &locator, 400, 0.0, &Monitor::silent()).unwrap();
    let kagome = kagome_linkage(&lattice).unwrap();
    let initial = lifted_points(&mesh, &locator, &kagome.vertex_flat).unwrap();
    let surface = SurfaceIndex::new(&mesh);
    let build = || {
        let mut cs = ConstraintSet::new();
        for o in &kagome.openings {
            cs.push(Projection::Circle, 100.0, o);
        }
        for t in &kagome.triangles {
            let [a, b, c] = t.map(|v| initial[v]);
            cs.push(
                Projection::Equilateral {
                    normal: (b - a).cross(c - a),
                },
                100.0,
                t,
            );
        }
        for v in 0..kagome.n_vertices() {
            cs.push(Projection::ClosestOnSurface, 1.0, &[v]);
        }
        ProjectiveSolver::new(3, kagome.n_vertices(), cs, Some(&surface)).unwrap()
    };
    let x0: Vec<f64> = initial.iter().flat_map(|p| p.to_array()).collect();
    let run = |history: usize| {
        let mut x = x0.clone();
        let opts = SolveOptions {
            iterations_max: 600,
            tolerance: 1e-9,
            anderson_history: history,
            stage: Stage::Optimize3d,
        };
        build().solve(&mut x, &opts, &Monitor::silent()).unwrap()
    };
    let plain = run(0);
    let accelerated = run(6);
    println!(
        "plain: {} iterations, energy {}; anderson: {} iterations, energy {}",
        plain.iterations, plain.energy_final, accelerated.iterations, accelerated.energy_final
    );
    // The accelerated solver is never above the plain one's energy when it stops, and the
    // first iteration where it reaches the plain final energy comes well before the plain end.
    let reach = accelerated
        .energies
        .iter()
        .position(|&e| e <= plain.energy_final * (1.0 + 1e-6))
        .map_or(usize::MAX, |i| i + 1);
    assert!(
        reach < plain.iterations / 2,
        "anderson reached the plain energy at {reach}, plain took {}",
        plain.iterations
    );
}
