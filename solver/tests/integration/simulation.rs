//! The deployment simulation on generated domes: the optimised linkage is an equilibrium under its load, and a wrong one is caught.

use crate::common::flat_maps;

use glam::{DVec2, DVec3};
use solver::analysis::annulus::periodic_flattening;
use solver::input::tube::{self, TubeEnds};
use solver::linkage::design::periodic_linkage_design;
use solver::linkage::kagome::kagome_linkage;
use solver::linkage::rest::rest_positions;
use solver::linkage::{Linkage, LinkageError};
use solver::mesh::TriMesh;
use solver::mesh::closest_point::SurfaceIndex;
use solver::mesh::topology::topology;
use solver::params::{Deployment, DesignParams};
use solver::progress::{Monitor, Stop};
use solver::report::SimulationSection;
use solver::simulation::{Simulation, SimulationError, SimulationStop, Start, simulation};
use solver::targets::{DEVIATION_MAX, REST_EDGE_ERROR_MAX};
use std::sync::atomic::AtomicBool;

fn designed(surface: (TriMesh, Vec<DVec2>), deployment: Deployment) -> (TriMesh, Linkage) {
    let (mesh, flat) = surface;
    let params = DesignParams {
        triangles_target: 600,
        deployment,
        ..DesignParams::default()
    };
    let design = flat_maps::design_on_map(&mesh, &flat, &params);
    (mesh, design.linkage)
}

fn simulated(mesh: &TriMesh, linkage: &Linkage) -> Simulation {
    let surface = SurfaceIndex::new(mesh);
    simulation(
        linkage,
        &surface,
        mesh.bbox_diagonal(),
        4000,
        &Monitor::silent(),
    )
    .unwrap()
}

/// The figures every correct design must show.
fn assert_equilibrium(name: &str, sim: &Simulation) {
    let figures = serde_json::to_string(&SimulationSection::of(Ok(sim))).unwrap();
    // Printed so that `cargo test -- --nocapture` shows the figures the README quotes.
    println!("{name}: {figures}");
    assert!(sim.converged, "{name}: no equilibrium: {figures}");
    assert_eq!(sim.stopped, SimulationStop::Equilibrium);
    assert!(
        sim.residual_relative <= sim.residual_tolerance,
        "{name}: {figures}"
    );
    let stability = sim
        .stability
        .as_ref()
        .expect("a converged run reports stability");
    assert!(stability.stable, "{name}: unstable: {figures}");
    assert!(stability.eigenvalue_min > 0.0, "{name}: {figures}");
    assert!(sim.verified(), "{name}: {figures}");
    assert!(
        sim.start_deviation_max > 10.0 * DEVIATION_MAX,
        "{name}: the run must start away from the answer: {figures}"
    );
    assert!(
        sim.deviation_max <= DEVIATION_MAX,
        "{name}: equilibrium too far from the design: {figures}"
    );
    assert!(sim.deviation_mean <= sim.deviation_max);
    let worst = (sim.equilibrium[sim.worst_vertex] - sim.worst_designed).length();
    assert!(worst > 0.0 && sim.worst_equilibrium == sim.equilibrium[sim.worst_vertex]);
    assert!(
        sim.target_distance_max <= DEVIATION_MAX,
        "{name}: {figures}"
    );
    // The load stretches the sheet by about a millionth.
    assert!(sim.edge_strain_max < 1e-5, "{name}: {figures}");
    assert!(sim.frames.len() >= 3, "{name}: {figures}");
    assert_eq!(sim.frames.last(), Some(&sim.equilibrium));
    assert_ne!(sim.frames.first(), Some(&sim.equilibrium));
}

#[test]
fn optimised_domes_are_equilibria_under_inflation() {
    for (name, surface) in [
        ("60 degree sphere cap", flat_maps::sphere_cap_60()),
        ("shallow paraboloid", flat_maps::shallow_dome()),
    ] {
        let (mesh, linkage) = designed(surface, Deployment::Inflation);
        let sim = simulated(&mesh, &linkage);
        assert_eq!(sim.load, Deployment::Inflation);
        assert_equilibrium(name, &sim);
    }
}

#[test]
fn far_from_the_origin_the_tolerance_is_the_rounding_floor_and_the_answer_the_same() {
    // The same paraboloid design moved 100 bbox diagonals away: its coordinates are 100 times
    // larger, so the spring forces are known to about 100 times less, and no Newton step can
    // lower the residual below that. The check asks for that floor, not for the impossible,
    // and finds the same equilibrium.
    let (mesh, linkage) = designed(flat_maps::shallow_dome(), Deployment::Inflation);
    let near = simulated(&mesh, &linkage);
    let offset = DVec3::new(1.0, 2.0, 2.0) / 3.0 * 100.0 * mesh.bbox_diagonal();
    let moved_mesh = TriMesh::new(
        mesh.positions.iter().map(|&p| p + offset).collect(),
        mesh.faces.clone(),
    );
    let moved = linkage
        .with_positions(
            linkage
                .vertices_deployed
                .iter()
                .map(|&p| p + offset)
                .collect(),
            linkage.vertices_rest.clone(),
        )
        .unwrap();
    let far = simulated(&moved_mesh, &moved);
    assert_equilibrium("paraboloid far from the origin", &far);
    assert!(
        far.residual_tolerance > 10.0 * near.residual_tolerance,
        "tolerance {} far, {} near",
        far.residual_tolerance,
        near.residual_tolerance
    );
    assert!(
        (far.deviation_max - near.deviation_max).abs() < 0.1 * DEVIATION_MAX,
        "deviation {} far, {} near",
        far.deviation_max,
        near.deviation_max
    );
}

/// The 60 degree cap turned upside down, designed for gravity, and its deployment check.
fn hanging_cap() -> (TriMesh, Linkage, Simulation) {
    let (mesh, linkage) = designed(
        flat_maps::upside_down(flat_maps::sphere_cap_60()),
        Deployment::Gravity,
    );
    let sim = simulated(&mesh, &linkage);
    (mesh, linkage, sim)
}

#[test]
fn a_hanging_cap_is_an_equilibrium_under_gravity() {
    let (mesh, linkage, sim) = hanging_cap();
    assert_eq!(sim.load, Deployment::Gravity);
    assert_equilibrium("hanging sphere cap", &sim);
    // The sheet hangs: the equilibrium lies below its anchors.
    let anchor_z = linkage
        .anchors
        .iter()
        .map(|&a| linkage.vertices_deployed[a].z)
        .fold(f64::INFINITY, f64::min);
    let lowest = sim
        .equilibrium
        .iter()
        .map(|p| p.z)
        .fold(f64::INFINITY, f64::min);
    assert!(lowest < anchor_z - 0.1 * mesh.bbox_diagonal());
}

/// The hanging cap's membrane statics: a spherical shell of radius R hung from its rim under
/// its own weight w per area carries the meridional force w R / (1 + cos phi) and the hoop
/// force w R (cos phi - 1 / (1 + cos phi)) per length (phi from the pole; tension positive).
/// The hoop force falls from w R / 2 at the pole and turns compressive where
/// cos phi (1 + cos phi) = 1, at phi = 51.8 degrees; pressure puts a sphere in uniform tension
/// instead. A compressive hoop force closes a maximally expanded linkage along its mechanism,
/// which is why the gravity check finds ten times the inflation figure on the same cap, with
/// the worst vertex near that ring. Here the equilibrium's edge forces (spring strains) are
/// read back: the mean strain of the edges along the hoop direction falls from band to band
/// away from the pole, is tensile inside 45 degrees and compressive beyond 55, and the worst
/// vertex lies near the ring where it changes sign.
#[test]
fn the_hanging_caps_hoop_force_turns_compressive_where_the_membrane_statics_says() {
    let (_, linkage, sim) = hanging_cap();
    assert!(sim.converged);
    let x = &sim.equilibrium;
    let rest = &linkage.vertices_rest;
    // The cap is centred on the origin with its pole at -z: phi is the angle from -z.
    let polar_deg = |p: DVec3| (-p.z / p.length()).acos().to_degrees();
    let (mut inner, mut outer) = (Vec::new(), Vec::new());
    let mut bands = [(0.0, 0usize); 7];
    for t in &linkage.triangles {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            let length_rest = (rest[a] - rest[b]).length();
            let d = x[a] - x[b];
            let strain = (d.length() - length_rest) / length_rest;
            let middle = 0.5 * (x[a] + x[b]);
            let hoop = DVec3::Z.cross(middle).normalize();
            if d.normalize().dot(hoop).abs() < 0.9 {
                continue;
            }
            let phi = polar_deg(middle);
            let band = ((phi / 10.0) as usize).min(6);
            bands[band].0 += strain;
            bands[band].1 += 1;
            if phi < 45.0 {
                inner.push(strain);
            } else if phi > 55.0 {
                outer.push(strain);
            }
        }
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let profile: Vec<String> = bands
        .iter()
        .enumerate()
        .filter(|(_, (_, n))| *n > 0)
        .map(|(k, (sum, n))| {
            format!(
                "{}-{} deg: {:.2e} ({n})",
                10 * k,
                10 * k + 10,
                sum / *n as f64
            )
        })
        .collect();
    println!("hoop strain by polar angle: {}", profile.join(", "));
    let worst = polar_deg(sim.worst_designed);
    println!("worst vertex at {worst:.1} degrees from the pole");
    assert!(!inner.is_empty() && !outer.is_empty());
    let means: Vec<f64> = bands
        .iter()
        .filter(|(_, n)| *n >= 10)
        .map(|(sum, n)| sum / *n as f64)
        .collect();
    assert!(
        means.windows(2).all(|w| w[1] < w[0]),
        "the hoop strain does not fall away from the pole: {profile:?}"
    );
    assert!(mean(&inner) > 0.0, "inner hoop strain {:.2e}", mean(&inner));
    assert!(mean(&outer) < 0.0, "outer hoop strain {:.2e}", mean(&outer));
    assert!(
        (40.0..=60.0).contains(&worst),
        "worst vertex at {worst} degrees"
    );
}

#[test]
fn the_simulation_is_deterministic() {
    let (mesh, linkage) = designed(flat_maps::sphere_cap_60(), Deployment::Inflation);
    let a = simulated(&mesh, &linkage);
    let b = simulated(&mesh, &linkage);
    assert_eq!(a, b);
}

/// The largest distance of an opening's vertices from their best-fit circle, over the mean
/// edge length of the linkage.
fn cocircularity(points: &[DVec3], opening: &[usize], mean_edge: f64) -> f64 {
    let pts: Vec<DVec3> = opening.iter().map(|&v| points[v]).collect();
    let c = pts.iter().sum::<DVec3>() / pts.len() as f64;
    let centred: Vec<DVec3> = pts.iter().map(|p| *p - c).collect();
    let fitted = solver::projective::circle_projection(&centred, 3);
    centred
        .iter()
        .zip(&fitted)
        .map(|(a, b)| (*a - *b).length())
        .fold(0.0, f64::max)
        / mean_edge
}

#[test]
fn a_linkage_with_one_opening_not_cocircular_is_caught() {
    let (mesh, flat) = flat_maps::sphere_cap_60();
    let params = DesignParams {
        triangles_target: 600,
        ..DesignParams::default()
    };
    let design = flat_maps::design_on_map(&mesh, &flat, &params);
    let (linkage, lattice) = (design.linkage, design.lattice);
    let deployed = &linkage.vertices_deployed;
    let mean_edge = linkage
        .triangles
        .iter()
        .map(|t| (deployed[t[0]] - deployed[t[1]]).length())
        .sum::<f64>()
        / linkage.triangles.len() as f64;
    // The opening nearest the pole.
    let centre = |o: &Vec<usize>| o.iter().map(|&v| deployed[v]).sum::<DVec3>() / o.len() as f64;
    let opening = linkage
        .openings
        .iter()
        .min_by(|a, b| {
            centre(a)
                .truncate()
                .length()
                .total_cmp(&centre(b).truncate().length())
        })
        .unwrap()
        .clone();
    assert!(cocircularity(deployed, &opening, mean_edge) < 0.002);

    // Dent that opening: one corner moves two fifths of the way towards its centre, which
    // deforms the two triangles there; the 2D stage then makes rest triangles that are rigid
    // copies of these, so the linkage is consistent but not maximally expanded there.
    let c = centre(&opening);
    let mut wrong_deployed = deployed.clone();
    wrong_deployed[opening[0]] += (c - deployed[opening[0]]) * 0.4;
    let kagome = kagome_linkage(&lattice).unwrap();
    let (wrong_rest, report) = rest_positions(
        &kagome,
        &lattice,
        &wrong_deployed,
        params.pre_open,
        &params.solver,
        &Monitor::silent(),
    )
    .unwrap();
    assert!(report.edge_error < REST_EDGE_ERROR_MAX, "{report:?}");
    let closed = cocircularity(&wrong_deployed, &opening, mean_edge);
    assert!(closed > 0.02, "{closed}");
    let wrong = linkage.with_positions(wrong_deployed, wrong_rest).unwrap();

    let sim = simulated(&mesh, &wrong);
    assert!(sim.converged, "{:?}", SimulationSection::of(Ok(&sim)));
    assert!(!sim.verified());
    assert!(
        sim.deviation_max > DEVIATION_MAX,
        "the wrong linkage must fail the check: {:?}",
        SimulationSection::of(Ok(&sim))
    );
    // The load opens the dented opening towards its largest area, a cyclic polygon ...
    let after = cocircularity(&sim.equilibrium, &opening, mean_edge);
    assert!(
        after < closed,
        "co-circularity {closed} before, {after} after"
    );
    // ... and the check says where: the worst vertex it reports is at the dent.
    let worst = sim.worst_vertex;
    let d = |v: usize| (sim.equilibrium[v] - wrong.vertices_deployed[v]).length();
    assert!((0..wrong.n_vertices()).all(|v| d(v) <= d(worst)));
    assert_eq!(sim.worst_designed, wrong.vertices_deployed[worst]);
    let from_dent = (deployed[worst] - deployed[opening[0]]).length();
    assert!(
        from_dent < 3.0 * mean_edge,
        "worst vertex {worst} is {from_dent} mm from the dent"
    );
}

#[test]
fn cancellation_and_bad_linkages_are_typed_errors() {
    let (mesh, linkage) = designed(flat_maps::sphere_cap_60(), Deployment::Inflation);
    let surface = SurfaceIndex::new(&mesh);
    let diagonal = mesh.bbox_diagonal();
    let cancel = AtomicBool::new(true);
    let ignore = |_: &solver::progress::Progress| {};
    let monitor = Monitor::new(&ignore, &cancel);
    assert!(matches!(
        simulation(&linkage, &surface, diagonal, 10, &monitor),
        Err(Stop::Cancelled(_))
    ));
    let mut unanchored = linkage.clone();
    unanchored.anchors.clear();
    assert!(matches!(
        simulation(&unanchored, &surface, diagonal, 10, &Monitor::silent()),
        Err(Stop::Failed(SimulationError::NoAnchors))
    ));
    // A rest state of another size is not a linkage, so it never reaches the simulation.
    assert_eq!(
        linkage.with_positions(
            linkage.vertices_deployed.clone(),
            linkage.vertices_rest[1..].to_vec()
        ),
        Err(LinkageError::Mismatch {
            rest: linkage.n_vertices() - 1,
            deployed: linkage.n_vertices(),
        })
    );
    assert!(matches!(
        simulation(&linkage, &surface, f64::NAN, 10, &Monitor::silent()),
        Err(Stop::Failed(SimulationError::Scale(_)))
    ));
    // A step cap too small for equilibrium is a reported result, not an error.
    let capped = simulation(&linkage, &surface, diagonal, 3, &Monitor::silent()).unwrap();
    assert!(!capped.converged && capped.start_steps + capped.steps == 3);
    assert_eq!(capped.stopped, SimulationStop::StepCap);
    assert!(capped.stability.is_none() && !capped.verified());
}

/// A straight 3 mm tube's linkage (its design target) and the rest period's length.
fn cylinder_linkage(triangles_target: usize) -> (TriMesh, Linkage, f64) {
    let (r, n) = (1.5, 128);
    let mesh = tube::cylinder(r, 6.0, n);
    let flat = periodic_flattening(
        &mesh,
        &topology(&mesh).unwrap(),
        TubeEnds::KeepLength,
        &Monitor::silent(),
    )
    .unwrap();
    let params = DesignParams {
        triangles_target,
        ..DesignParams::default()
    };
    let design = periodic_linkage_design(&mesh, &flat, &params, &Monitor::silent()).unwrap();
    let period = design.periodic.as_ref().unwrap().period_rest.length();
    (mesh, design.linkage, period)
}

/// Distance of every point from the z axis (the cylinder's), smallest and largest.
fn radius_range(points: &[DVec3]) -> (f64, f64) {
    points
        .iter()
        .map(|p| p.truncate().length())
        .fold((f64::INFINITY, 0.0), |(lo, hi), r| (lo.min(r), hi.max(r)))
}

#[test]
fn a_tube_inflates_from_its_rolled_rest_state_to_the_design_on_its_balloon() {
    let (mesh, linkage, period) = cylinder_linkage(800);
    assert!(linkage.anchors.is_empty() && !linkage.seams.is_empty());
    let sim = simulated(&mesh, &linkage);
    assert_equilibrium("cylinder", &sim);
    assert!(sim.aligned);
    assert_eq!(sim.start, Start::Rolled);
    assert_eq!(sim.seams_merged, linkage.seams.len());
    // The seam pairs are one hinge: they end where the other copy ends.
    for &[a, b] in &linkage.seams {
        assert_eq!(sim.equilibrium[a], sim.equilibrium[b]);
    }
    // The run starts from the crimped stent: the rest state rolled onto a cylinder whose
    // circumference is the rest period (shown in the design's frame), and ends on the
    // deployed tube of radius 1.5 mm (its ring polygon's, within the hexagons' sag).
    let rolled = period / (2.0 * std::f64::consts::PI);
    let (lo, hi) = radius_range(&sim.frames[0]);
    assert!(
        lo > 0.97 * rolled && hi < 1.03 * rolled,
        "the first frame spans radii {lo} to {hi}, the rolled radius is {rolled}"
    );
    let (lo, hi) = radius_range(sim.frames.last().unwrap());
    assert!(
        lo > 1.45 && hi < 1.51,
        "the last frame spans radii {lo} to {hi}"
    );
    assert!(rolled < 0.8 * lo, "the stent expands: {rolled} to {lo}");
    assert_eq!(sim.frames.last(), Some(&sim.equilibrium));
}

#[test]
fn a_tube_under_gravity_is_refused() {
    let (mesh, mut linkage, _) = cylinder_linkage(300);
    linkage.deployment = Deployment::Gravity;
    let surface = SurfaceIndex::new(&mesh);
    assert!(matches!(
        simulation(
            &linkage,
            &surface,
            mesh.bbox_diagonal(),
            10,
            &Monitor::silent()
        ),
        Err(Stop::Failed(SimulationError::GravityUnsupported))
    ));
}
