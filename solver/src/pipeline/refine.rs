//! Refinement of a design's target into the shape its own linkage deploys to: the check's displacement carried onto the target, and the surface designed again.
//!
//! The paper's argument needs H > 0, but that does not make every surface one a pressurised
//! linkage holds: where the membrane force the load needs turns compressive in one direction
//! (around a lifted dimple, in the valley between two domes), the openings there close a
//! little and the sheet settles beside the design, by up to 1.5% of the diagonal on the
//! repaired corpus surfaces. No choice of the repair's epsilon fixed that (README, "The
//! repair's epsilon"). The equilibrium the check finds is, however, a shape the load does
//! hold: moving the target towards it and designing again converges in a few rounds to a
//! surface whose linkage deploys to itself, a form-finding loop with the check as its oracle.
//! The delivered surface then differs from the analysed one, and `report.json` `refinement`
//! says by how much.

use crate::analysis::{AnalysisResult, analysis};
use crate::error::DesignError;
use crate::linkage::design::{LinkageDesign, linkage_design};
use crate::linkage::lift::FlatLocator;
use crate::mesh::TriMesh;
use crate::mesh::closest_point::SurfaceIndex;
use crate::mesh::operators::vertex_normals;
use crate::params::DesignParams;
use crate::progress::{Monitor, Stop};
use crate::simulation::{Simulation, SimulationError, simulation};
use crate::targets::REFINED_DEVIATION_MAX;
use glam::{DVec2, DVec3};
use serde::Serialize;
use std::borrow::Cow;
use utoipa::ToSchema;

/// Each round moves the target by the first of these multiples of the check's displacement
/// whose target passes the analysis. The equilibrium of a linkage designed for the moved
/// target moves on again, by less, in the same direction (the load lifts a repaired dimple a
/// little further each round), so a full step alone converges slowly: on the corpus at 2000
/// triangles, twice the displacement reached the deviation limit in one to three rounds where
/// once the displacement took three to six. A step too long for the analysis (the scale ratio
/// grows as a dimple is lifted) is halved.
const RELAXATIONS: [f64; 3] = [2.0, 1.0, 0.5];

/// What the refinement did, for `report.json` `refinement`.
#[derive(Clone, Debug, PartialEq, Serialize, ToSchema)]
pub struct RefinementSection {
    /// `solver.refine_rounds_max`.
    pub rounds_max: usize,
    /// Every design made, the first (round 0) included.
    pub rounds: Vec<RefinementRound>,
    /// The round whose design is delivered: the one whose equilibrium lies nearest its design
    /// (the last round run, unless that one was no better).
    pub round_delivered: usize,
    pub stopped: RefinementStop,
    /// Largest distance of the delivered target's vertices (`target.obj`) from the analysed
    /// surface, in mm and over the bbox diagonal; 0 when the first design is delivered.
    pub target_moved_max_mm: f64,
    pub target_moved_max: f64,
}

/// One design and its check.
#[derive(Clone, Debug, PartialEq, Serialize, ToSchema)]
pub struct RefinementRound {
    pub round: usize,
    /// The scale ratio of the round's target.
    pub scale_ratio: Option<f64>,
    pub equilateral_error: f64,
    pub cocircularity_error: f64,
    /// The check's outcome: a stable equilibrium, and how far it lies from the round's design
    /// (over the bbox diagonal of the analysed surface; `null` when the check was not run).
    pub converged: bool,
    pub stable: bool,
    pub deviation_max: Option<f64>,
    pub deviation_mean: Option<f64>,
    /// Largest distance of the round's target from the analysed surface, over its diagonal.
    pub target_moved_max: f64,
}

/// Why the refinement ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum RefinementStop {
    /// The first design's check held.
    NotNeeded,
    /// A refined design's check held within `targets::REFINED_DEVIATION_MAX`, half the limit.
    Verified,
    /// `solver.refine_rounds_max` rounds ran without a check that held (0: refinement off).
    RoundsMax,
    /// A check ended without a stable equilibrium, so there was no shape to move towards.
    NoStableEquilibrium,
    /// A round's equilibrium lay further from its design than the best round's did.
    NoImprovement,
    /// A moved target did not pass the analysis (its scale ratio or curvature).
    TargetInfeasible,
    /// A moved target's linkage could not be made.
    LinkageFailed,
    /// The check was not run (`solver.iterations_max_simulation` is 0).
    NoCheck,
    /// A tube is designed once: its rims are its balloon's and stay where they are.
    Tube,
    /// A disk with cones is designed once: moving its target through the lattice needs the
    /// lattice across the cuts, which the refinement does not follow yet.
    Cones,
}

/// A design with its analysis and check, as one round made it.
pub(super) struct Round<'a> {
    /// Borrowed for the first design, whose analysis is the pipeline's own: most designs are
    /// never refined, and a copy of a fine surface's analysis is not free.
    pub analysis: Cow<'a, AnalysisResult>,
    pub linkage: LinkageDesign,
    pub simulation: Option<Simulation>,
}

impl Round<'_> {
    fn holds(&self) -> bool {
        self.simulation.as_ref().is_some_and(Simulation::verified)
    }

    fn stable_equilibrium(&self) -> Option<&Simulation> {
        self.simulation
            .as_ref()
            .filter(|s| s.at_stable_equilibrium())
    }

    /// The round's figures; `target_moved_max` is its target's distance from the analysed
    /// surface, over the diagonal.
    fn record(&self, round: usize, target_moved_max: f64) -> RefinementRound {
        let q = &self.linkage.quality;
        let sim = self.simulation.as_ref();
        RefinementRound {
            round,
            scale_ratio: Some(self.analysis.scale.ratio).filter(|r| r.is_finite()),
            equilateral_error: q.equilateral_error,
            cocircularity_error: q.cocircularity_error,
            converged: sim.is_some_and(|s| s.converged),
            stable: self.stable_equilibrium().is_some(),
            deviation_max: sim.map(|s| s.deviation_max).filter(|d| d.is_finite()),
            deviation_mean: sim.map(|s| s.deviation_mean).filter(|d| d.is_finite()),
            target_moved_max,
        }
    }
}

/// Largest distance of `mesh`'s vertices from the analysed surface, in mm.
fn moved_max_mm(mesh: &TriMesh, analysed: &SurfaceIndex) -> f64 {
    mesh.positions
        .iter()
        .map(|&p| analysed.distance(p))
        .fold(0.0, f64::max)
}

/// The check of `linkage`, or None when it is off. Distances to the target are measured
/// against the analysed surface in every round, so that `simulation.target_distance_max` says
/// how near the physical result comes to the surface the user sent (repaired).
pub(super) fn checked(
    linkage: &LinkageDesign,
    analysed: &SurfaceIndex,
    diagonal: f64,
    params: &DesignParams,
    monitor: &Monitor,
) -> Result<Option<Simulation>, Stop<SimulationError>> {
    match params.solver.iterations_max_simulation {
        0 => Ok(None),
        steps_max => simulation(&linkage.linkage, analysed, diagonal, steps_max, monitor).map(Some),
    }
}

/// Refines `first` (a disk's design and its check) when its check does not hold, until a
/// round's holds within half the limit, and returns the round to deliver (the one nearest its
/// design) with what the refinement did. `analysed` is the analysed surface and `diagonal` its
/// bbox diagonal. Only a cancellation is an error: a round that fails ends the refinement with
/// the best round so far.
pub(super) fn refined<'a>(
    first: Round<'a>,
    analysed: &SurfaceIndex,
    diagonal: f64,
    params: &DesignParams,
    monitor: &Monitor,
) -> Result<(Round<'a>, RefinementSection), DesignError> {
    let rounds_max = params.solver.refine_rounds_max;
    let mut rounds = vec![first.record(0, 0.0)];
    // Later rounds keep the analysed mesh's triangles: it is already remeshed, and the
    // repair still holds every moved target to H >= epsilon.
    let round_params = DesignParams {
        remesh: false,
        ..params.clone()
    };
    // Each round starts from the best round so far, which is always the latest: a round
    // that is no better ends the refinement.
    let mut best = (0, first);
    let deviation = |r: &Round| {
        r.stable_equilibrium()
            .map_or(f64::INFINITY, |s| s.deviation_max)
    };
    let stopped = loop {
        let latest = &best.1;
        if best.0 == 0 && latest.holds() {
            break RefinementStop::NotNeeded;
        }
        if latest.holds() && deviation(latest) <= REFINED_DEVIATION_MAX {
            break RefinementStop::Verified;
        }
        if latest.simulation.is_none() {
            break RefinementStop::NoCheck;
        }
        if latest.linkage.periodic.is_some() {
            break RefinementStop::Tube;
        }
        if latest.linkage.cones.is_some() {
            break RefinementStop::Cones;
        }
        let Some(check) = latest.stable_equilibrium() else {
            break RefinementStop::NoStableEquilibrium;
        };
        if rounds.len() > rounds_max {
            break RefinementStop::RoundsMax;
        }
        monitor.check()?;
        let next = match next_round(latest, check, &round_params, analysed, diagonal, monitor)? {
            Ok(round) => round,
            Err(stop) => break stop,
        };
        let moved = moved_max_mm(&next.analysis.mesh, analysed) / diagonal;
        rounds.push(next.record(rounds.len(), moved));
        if next.stable_equilibrium().is_none() {
            break RefinementStop::NoStableEquilibrium;
        }
        if deviation(&next) >= deviation(&best.1) {
            break RefinementStop::NoImprovement;
        }
        best = (rounds.len() - 1, next);
    };
    let (round_delivered, delivered) = best;
    let target_moved_max = rounds[round_delivered].target_moved_max;
    Ok((
        delivered,
        RefinementSection {
            rounds_max,
            rounds,
            round_delivered,
            stopped,
            target_moved_max_mm: target_moved_max * diagonal,
            target_moved_max,
        },
    ))
}

impl RefinementStop {
    /// Why the refinement ended, in words for a warning.
    pub fn words(self) -> &'static str {
        match self {
            RefinementStop::NotNeeded => "the first design's check held",
            RefinementStop::Verified => {
                "a refined design's check held within half the deviation limit"
            }
            RefinementStop::RoundsMax => "solver.refine_rounds_max rounds ran",
            RefinementStop::NoStableEquilibrium => {
                "a check found no stable equilibrium to move the target towards"
            }
            RefinementStop::NoImprovement => {
                "a round's equilibrium lay no nearer its design than the round before"
            }
            RefinementStop::TargetInfeasible => "a moved target did not pass the analysis",
            RefinementStop::LinkageFailed => "a moved target's linkage could not be made",
            RefinementStop::NoCheck => "the check is off",
            RefinementStop::Tube => "a tube is not refined",
            RefinementStop::Cones => "a disk with cones is not refined yet",
        }
    }
}

/// The warning a refinement earns: a delivered surface that is not the analysed one, or a
/// refinement that ran and did not make the check hold.
pub fn refinement_warning(section: &RefinementSection) -> Option<String> {
    let refined = section.rounds.len() > 1;
    let delivered = section.rounds.get(section.round_delivered)?;
    if section.round_delivered > 0 {
        Some(format!(
            "the target was refined so that the linkage deploys to its design (round {} of {} kept, {}): the delivered surface (target.obj) lies up to {:.3} mm ({:.2e} of the bbox diagonal) from the analysed surface, and the check's equilibrium deviates {:.2e} from the design, against {:.2e} for the first design",
            section.round_delivered,
            section.rounds.len() - 1,
            section.stopped.words(),
            section.target_moved_max_mm,
            section.target_moved_max,
            delivered.deviation_max.unwrap_or(f64::NAN),
            section.rounds[0].deviation_max.unwrap_or(f64::NAN),
        ))
    } else if refined {
        Some(format!(
            "the refinement ran {} rounds and none deployed nearer its design than the first ({}); the first design is delivered",
            section.rounds.len() - 1,
            section.stopped.words(),
        ))
    } else {
        None
    }
}

/// The round after `latest`, whose check found the stable equilibrium `check`: its target
/// moved by the first of `RELAXATIONS` whose target passes the analysis, designed and checked.
/// The inner result is the reason to stop; the outer error is a cancellation.
fn next_round<'a>(
    latest: &Round,
    check: &Simulation,
    params: &DesignParams,
    analysed: &SurfaceIndex,
    diagonal: f64,
    monitor: &Monitor,
) -> Result<Result<Round<'a>, RefinementStop>, DesignError> {
    let Some(shifts) = normal_shifts(&latest.analysis, &latest.linkage, &check.equilibrium) else {
        return Ok(Err(RefinementStop::LinkageFailed));
    };
    let mesh = &latest.analysis.mesh;
    for relaxation in RELAXATIONS {
        let positions = mesh
            .positions
            .iter()
            .zip(&shifts)
            .map(|(&x, &shift)| x + relaxation * shift)
            .collect();
        let moved = TriMesh::new(positions, mesh.faces.clone());
        match round_of(
            &moved,
            &latest.analysis,
            params,
            analysed,
            diagonal,
            monitor,
        )? {
            Err(RefinementStop::TargetInfeasible) => continue,
            outcome => return Ok(outcome),
        }
    }
    Ok(Err(RefinementStop::TargetInfeasible))
}

/// One refinement round on a moved target: its analysis, design and check. The inner result
/// is the reason to stop when the target fails the analysis or its linkage cannot be made;
/// the outer error is a cancellation.
fn round_of<'a>(
    moved: &TriMesh,
    previous: &AnalysisResult,
    params: &DesignParams,
    analysed: &SurfaceIndex,
    diagonal: f64,
    monitor: &Monitor,
) -> Result<Result<Round<'a>, RefinementStop>, DesignError> {
    let analysis = match analysis(moved, &previous.topology, params, monitor) {
        Ok(a) if a.feasible => a,
        Ok(_) => return Ok(Err(RefinementStop::TargetInfeasible)),
        Err(e) if e.is_cancelled() => return Err(e),
        Err(_) => return Ok(Err(RefinementStop::TargetInfeasible)),
    };
    let linkage = match linkage_design(
        &analysis.mesh,
        &analysis.flattening.positions,
        &analysis.flattening.log_scale,
        params,
        monitor,
    ) {
        Ok(l) => l,
        Err(e) if e.is_cancelled() => return Err(e),
        Err(_) => return Ok(Err(RefinementStop::LinkageFailed)),
    };
    let simulation = match checked(&linkage, analysed, diagonal, params, monitor) {
        Ok(s) => s,
        Err(Stop::Cancelled(c)) => return Err(c.into()),
        // The check's own failures (no anchors, a bad scale) are the first round's too, so
        // a later round cannot meet one that the first did not.
        Err(Stop::Failed(_)) => return Ok(Err(RefinementStop::NoStableEquilibrium)),
    };
    Ok(Ok(Round {
        analysis: Cow::Owned(analysis),
        linkage,
        simulation,
    }))
}

/// The check's displacement carried onto the target of `analysis`, one move per vertex, or
/// None when the design has no lattice edges to carry it (a tube's). A round moves the target
/// by a multiple of it (`RELAXATIONS`).
///
/// The displacement is known at the linkage's vertices, which sit on the midpoints of the
/// lattice's edges. Each lattice vertex takes the mean of its edges' displacements, and each
/// target vertex the lattice's piecewise-linear interpolation at its flat position: a
/// continuous field, where weighting the nearest linkage vertices left bumps between them
/// that the next design read as curvature (its equilateral error tripled on the dimpled
/// tower). Only the normal part moves a vertex: the tangential part only slides vertices
/// along the surface, which the next flattening reparametrises anyway, and it would shear the
/// target's triangles. Boundary vertices stay: the outline is the user's, and the check holds
/// the anchors on it fixed.
fn normal_shifts(
    analysis: &AnalysisResult,
    design: &LinkageDesign,
    equilibrium: &[DVec3],
) -> Option<Vec<DVec3>> {
    let lattice = &design.lattice;
    let deployed = &design.linkage.vertices_deployed;
    if design.vertex_lattice_edge.len() != deployed.len() || equilibrium.len() != deployed.len() {
        return None;
    }
    let mut sum = vec![DVec3::ZERO; lattice.positions.len()];
    let mut count = vec![0usize; lattice.positions.len()];
    for ((edge, e), d) in design
        .vertex_lattice_edge
        .iter()
        .zip(equilibrium)
        .zip(deployed)
    {
        for &v in edge {
            sum[v] += *e - *d;
            count[v] += 1;
        }
    }
    let at_lattice: Vec<DVec3> = sum
        .iter()
        .zip(&count)
        .map(|(s, &c)| if c > 0 { *s / c as f64 } else { DVec3::ZERO })
        .collect();
    let flat_lattice = TriMesh::new(
        lattice.positions.iter().map(|p| p.extend(0.0)).collect(),
        lattice.faces.clone(),
    );
    let locator = FlatLocator::new(&flat_lattice, &lattice.positions).ok()?;
    let mesh = &analysis.mesh;
    let boundary = analysis.topology.boundary_vertex_flags(mesh.n_vertices());
    let normals = vertex_normals(mesh);
    let shifts = analysis
        .flattening
        .positions
        .iter()
        .enumerate()
        .map(|(v, &flat)| {
            if boundary[v] {
                return DVec3::ZERO;
            }
            let shift = displacement_at(&locator, lattice.faces.as_slice(), &at_lattice, flat);
            normals[v] * shift.dot(normals[v])
        })
        .collect();
    Some(shifts)
}

/// The lattice's piecewise-linear interpolation of `at_lattice` at flat point `p` (a point
/// outside the lattice takes its nearest face's value on the face's edge).
fn displacement_at(
    locator: &FlatLocator,
    faces: &[[usize; 3]],
    at_lattice: &[DVec3],
    p: DVec2,
) -> DVec3 {
    locator.locate_nearest(p).map_or(DVec3::ZERO, |(loc, _)| {
        let f = faces[loc.face];
        (0..3).map(|k| at_lattice[f[k]] * loc.barycentric[k]).sum()
    })
}
