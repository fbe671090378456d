//! The flat rest state of the linkage: rotating-triangle initial guess at constant lattice spacing, then rigid, non-overlapping projection.

use crate::linkage::kagome::{Kagome, TriangleOfPair};
use crate::linkage::lattice::Lattice;
use crate::linkage::quality::{mirrored_triangles, overlapping_pairs, rest_edge_error};
use crate::linkage::sizes::mean_sides;
use crate::params::SolverParams;
use crate::progress::{Monitor, Stage, StageError, Stop};
use crate::projective::{
    ConstraintSet, Projection, ProjectiveSolver, SolveOptions, SolveReport, SolverError,
    WrapsSolverError,
};
use crate::targets::REST_EDGE_ERROR_MAX;
use glam::{DVec2, DVec3};

/// Weights of the rest-state solve: rigidity dominates, hinge gaps must open, closeness to
/// the initial guess only keeps the free mechanism from drifting.
const WEIGHT_RIGID: f64 = 100.0;
const WEIGHT_HINGE: f64 = 100.0;
const WEIGHT_CLOSENESS: f64 = 1e-3;
/// Smallest admissible gap angle at a hinge (radians): a hair above zero so that two
/// triangles closed onto each other keep a numerically clean separation.
const HINGE_ANGLE_MIN: f64 = 1e-4;

#[derive(Clone, Debug, PartialEq)]
pub struct Rest2dReport {
    /// The constant lattice spacing H of the initial guess.
    pub spacing: f64,
    pub side_min: f64,
    pub side_max: f64,
    pub phases: Vec<SolveReport>,
    pub iterations: usize,
    pub converged: bool,
    pub edge_error: f64,
    pub overlapping_pairs: usize,
    pub mirrored: usize,
}

#[derive(Debug, thiserror::Error)]
pub enum Rest2dError {
    #[error("{0}")]
    ScaleRange(Box<SizeRange>),
    #[error("the rest-state solver failed: {0}")]
    Solver(SolverError),
    #[error("{got} deployed positions for {expected} linkage vertices")]
    Positions { expected: usize, got: usize },
}

/// One deployed triangle named in an error: its index, mean side and where it is.
#[derive(Clone, Debug, PartialEq)]
pub struct TriangleAt {
    pub triangle: usize,
    pub side_mm: f64,
    /// Centroid of the deployed triangle, on (or near) the target surface.
    pub centroid_mm: DVec3,
    /// The target surface's vertex nearest to the centroid, when the caller knows the target.
    pub surface_vertex: Option<usize>,
}

impl std::fmt::Display for TriangleAt {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let c = self.centroid_mm;
        write!(
            f,
            "{:.3} mm (triangle {} at ({:.1}, {:.1}, {:.1}) mm",
            self.side_mm, self.triangle, c.x, c.y, c.z
        )?;
        if let Some(v) = self.surface_vertex {
            write!(f, ", near surface vertex {v}")?;
        }
        write!(f, ")")
    }
}

/// The deployed triangles' sizes span more than the linkage can realise: the smallest and the
/// largest, and what the surface itself asks for.
#[derive(Clone, Debug, PartialEq)]
pub struct SizeRange {
    pub smallest: TriangleAt,
    pub largest: TriangleAt,
    /// The surface's conformal scale ratio and the limit it was checked against, when the
    /// caller knows them: they tell whether the spread comes from the surface or the solver.
    pub scale_ratio: Option<(f64, f64)>,
}

impl SizeRange {
    /// Largest over smallest deployed side.
    pub fn factor(&self) -> f64 {
        self.largest.side_mm / self.smallest.side_mm
    }
}

impl std::fmt::Display for SizeRange {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "the deployed triangles' sides range from {} to {}, a factor {:.2}, more than the \
             factor 2 between a fully closed and a fully open linkage",
            self.smallest,
            self.largest,
            self.factor()
        )?;
        match self.scale_ratio {
            // The analysis has already refused surfaces above the limit, and the limit is
            // below 2, so a spread beyond 2 never comes from the surface's own scale: fewer
            // cones or a lower limit cannot be the remedy.
            Some((ratio, ratio_max)) => write!(
                f,
                "; the surface's conformal scale varies only by a factor {ratio:.3} (limit \
                 {ratio_max}), so the spread is not the surface's but the deployed-state \
                 optimisation's, which let triangles there depart from their conformal size. \
                 Lowering `scale_ratio_max` or adding cones would not change it; no parameter \
                 is known to fix it reliably (a finer lattice, a higher `triangles_target`, \
                 avoids it on some surfaces): please report it with the mesh and parameters"
            ),
            None => Ok(()),
        }
    }
}

/// Where each linkage triangle lies in the flat lattice plane: its lattice face's corners and
/// orientation, and on a periodic sheet (a tube) the shift of each of its vertices from the
/// vertex's home copy, a multiple of the period; a disk has no shifts.
#[derive(Clone, Debug, PartialEq)]
pub struct RestPlacement {
    pub face_corners: Vec<[DVec2; 3]>,
    pub face_up: Vec<bool>,
    /// Per triangle and corner slot (slot k is the vertex between face corners k and k + 1),
    /// in lattice units; empty without a period.
    pub slot_shifts: Vec<[DVec2; 3]>,
    /// The period in lattice units (zero without one).
    pub period: DVec2,
    pub lattice_spacing: f64,
}

impl RestPlacement {
    /// The placement of a disk lattice: every face where the lattice has it, no shifts.
    pub fn of_lattice(lattice: &Lattice) -> Self {
        Self {
            face_corners: lattice
                .faces
                .iter()
                .map(|f| f.map(|v| lattice.positions[v]))
                .collect(),
            face_up: lattice.face_up.clone(),
            slot_shifts: Vec::new(),
            period: DVec2::ZERO,
            lattice_spacing: lattice.spacing,
        }
    }

    /// Shift of slot k of triangle f in lattice units.
    pub fn shift(&self, f: usize, k: usize) -> DVec2 {
        self.slot_shifts.get(f).map_or(DVec2::ZERO, |s| s[k])
    }

    pub fn is_periodic(&self) -> bool {
        !self.slot_shifts.is_empty()
    }
}

/// The rotating-triangle initial guess (design brief section 2 step 8) and its spacing H.
pub fn rest_initial_guess(
    kagome: &Kagome,
    placement: &RestPlacement,
    deployed: &[DVec3],
    pre_open: f64,
) -> Result<(Vec<DVec2>, f64, f64, f64), Rest2dError> {
    let sides = mean_sides(deployed, &kagome.triangles);
    let (mut smallest, mut largest) = (0usize, 0usize);
    for (f, &s) in sides.iter().enumerate() {
        // A NaN side is taken as the smallest, so it is reported.
        if s.is_nan() || s < sides[smallest] {
            smallest = f;
        }
        if s > sides[largest] {
            largest = f;
        }
    }
    let side_min = sides.get(smallest).copied().unwrap_or(0.0);
    let side_max = sides.get(largest).copied().unwrap_or(0.0);
    if !(side_min > 0.0 && side_max <= 2.0 * side_min) {
        let at = |f: usize| TriangleAt {
            triangle: f,
            side_mm: sides.get(f).copied().unwrap_or(0.0),
            centroid_mm: kagome.triangles.get(f).map_or(DVec3::ZERO, |t| {
                (deployed[t[0]] + deployed[t[1]] + deployed[t[2]]) / 3.0
            }),
            surface_vertex: None,
        };
        return Err(Rest2dError::ScaleRange(Box::new(SizeRange {
            smallest: at(smallest),
            largest: at(largest),
            scale_ratio: None,
        })));
    }
    let spacing = side_max + pre_open.clamp(0.0, 1.0) * (2.0 * side_min - side_max);
    let scale = spacing / placement.lattice_spacing;
    let mut sum = vec![DVec2::ZERO; kagome.n_vertices()];
    let mut count = vec![0usize; kagome.n_vertices()];
    for (f, t) in kagome.triangles.iter().enumerate() {
        let corners = placement.face_corners[f].map(|p| p * scale);
        let centre = (corners[0] + corners[1] + corners[2]) / 3.0;
        let s = sides[f];
        // Spacing = 2 s cos(angle): fully open at 0, fully closed at 60 degrees.
        let angle = (spacing / (2.0 * s)).clamp(0.5, 1.0).acos();
        let turn = DVec2::from_angle(if placement.face_up[f] { angle } else { -angle });
        let grow = 2.0 * s / spacing;
        for (k, &v) in t.iter().enumerate() {
            // Linkage vertex k of face (a, b, c) is the midpoint of corner k and corner k + 1;
            // on a periodic sheet it is averaged in its home copy.
            let mid = 0.5 * (corners[k] + corners[(k + 1) % 3]);
            sum[v] += centre + turn.rotate(mid - centre) * grow - placement.shift(f, k) * scale;
            count[v] += 1;
        }
    }
    let guess = sum
        .iter()
        .zip(&count)
        .map(|(s, &c)| if c > 0 { *s / c as f64 } else { *s })
        .collect();
    Ok((guess, spacing, side_min, side_max))
}

/// A triangle with the given side lengths laid out counter-clockwise: corner 0 at the
/// origin, corner 1 on the x axis.
fn flat_reference(l01: f64, l12: f64, l20: f64) -> [DVec2; 3] {
    let x = (l01 * l01 + l20 * l20 - l12 * l12) / (2.0 * l01);
    let y = (l20 * l20 - x * x).max(0.0).sqrt();
    [DVec2::ZERO, DVec2::new(l01, 0.0), DVec2::new(x, y)]
}

/// The rest state: from the initial guess, every triangle a rigid copy of its deployed
/// triangle, every hinge gap open, weak closeness to the guess; a second phase re-centres the
/// closeness on the first phase's result so it no longer biases the lengths. Then checked
/// globally for overlaps and mirrored triangles.
pub fn rest_positions(
    kagome: &Kagome,
    lattice: &Lattice,
    deployed: &[DVec3],
    pre_open: f64,
    params: &SolverParams,
    monitor: &Monitor,
) -> Result<(Vec<DVec2>, Rest2dReport), Stop<Rest2dError>> {
    let placement = RestPlacement::of_lattice(lattice);
    placed_rest_positions(kagome, &placement, deployed, pre_open, params, monitor)
}

/// The rest state of a linkage placed by `placement`. On a periodic sheet the positions are
/// the home copies, every constraint sees its vertices where its triangle's copy puts them
/// (shifted by periods), so the sheet stays exactly periodic and closes into a tube; the
/// figures are measured on the placed copies, overlaps across the seam included.
pub fn placed_rest_positions(
    kagome: &Kagome,
    placement: &RestPlacement,
    deployed: &[DVec3],
    pre_open: f64,
    params: &SolverParams,
    monitor: &Monitor,
) -> Result<(Vec<DVec2>, Rest2dReport), Stop<Rest2dError>> {
    let n = kagome.n_vertices();
    if deployed.len() != n {
        return Err(Rest2dError::Positions {
            expected: n,
            got: deployed.len(),
        }
        .into());
    }
    let (guess, spacing, side_min, side_max) =
        rest_initial_guess(kagome, placement, deployed, pre_open)?;
    let scale = spacing / placement.lattice_spacing;
    let shift = |f: usize, k: usize| (placement.shift(f, k) * scale).extend(0.0);
    let mut cs = ConstraintSet::new();
    for (f, t) in kagome.triangles.iter().enumerate() {
        let l = |a: usize, b: usize| (deployed[t[a]] - deployed[t[b]]).length();
        let projection = Projection::RigidTriangle {
            reference: flat_reference(l(0, 1), l(1, 2), l(2, 0)),
        };
        if placement.is_periodic() {
            cs.push_shifted(
                projection,
                WEIGHT_RIGID,
                t,
                &[shift(f, 0), shift(f, 1), shift(f, 2)],
            );
        } else {
            cs.push(projection, WEIGHT_RIGID, t);
        }
    }
    // A gap lies between the triangle holding (hinge, next) and the one holding
    // (hinge, previous); on a periodic sheet the second is placed next to the first.
    let pairs = TriangleOfPair::new(&kagome.triangles);
    for g in &kagome.hinge_gaps {
        let projection = Projection::HingeAngle {
            min_angle: HINGE_ANGLE_MIN,
        };
        let [hinge, next, previous] = *g;
        match (pairs.get(hinge, next), pairs.get(hinge, previous)) {
            (Some((f1, h1, n1)), Some((f2, h2, p2))) if placement.is_periodic() => {
                let across = shift(f1, h1) - shift(f2, h2);
                cs.push_shifted(
                    projection,
                    WEIGHT_HINGE,
                    g,
                    &[shift(f1, h1), shift(f1, n1), shift(f2, p2) + across],
                );
            }
            _ => {
                cs.push(projection, WEIGHT_HINGE, g);
            }
        }
    }
    for (v, p) in guess.iter().enumerate() {
        cs.push(
            Projection::Closeness {
                target: p.extend(0.0),
            },
            WEIGHT_CLOSENESS,
            &[v],
        );
    }
    let mut solver = ProjectiveSolver::new(2, n, cs, None)?;
    let mut x: Vec<f64> = guess.iter().flat_map(|p| p.to_array()).collect();
    let options = SolveOptions {
        iterations_max: params.iterations_max_2d,
        tolerance: params.tolerance,
        anderson_history: crate::linkage::deployed::ANDERSON_HISTORY,
        stage: Stage::Optimize2d,
    };
    let mut phases = vec![solver.solve(&mut x, &options, monitor)?];
    let to_points =
        |x: &[f64]| -> Vec<DVec2> { x.chunks_exact(2).map(|c| DVec2::new(c[0], c[1])).collect() };
    let mut rest = to_points(&x);
    let figures =
        |rest: &[DVec2]| placed_figures(kagome, placement, rest, deployed, scale, side_min);
    if figures(&rest).0 > 0.5 * REST_EDGE_ERROR_MAX {
        solver.retarget_closeness(&x);
        phases.push(solver.solve(&mut x, &options, monitor)?);
        rest = to_points(&x);
    }
    let (edge_error, overlapping_pairs, mirrored) = figures(&rest);
    let report = Rest2dReport {
        spacing,
        side_min,
        side_max,
        iterations: phases.iter().map(|r| r.iterations).sum(),
        converged: phases.last().is_some_and(|r| r.converged),
        phases,
        edge_error,
        overlapping_pairs,
        mirrored,
    };
    monitor.report(Stage::Optimize2d, 1.0, None, None);
    Ok((rest, report))
}

/// Rest-edge error, overlapping pairs and mirrored triangles of the placed rest state. On a
/// periodic sheet each triangle is measured at its placed copy, and overlaps are counted
/// within the strip and between the strip and its copy one period on.
fn placed_figures(
    kagome: &Kagome,
    placement: &RestPlacement,
    rest: &[DVec2],
    deployed: &[DVec3],
    scale: f64,
    side_min: f64,
) -> (f64, usize, usize) {
    let tolerance = 1e-7 * side_min;
    if !placement.is_periodic() {
        return (
            rest_edge_error(rest, deployed, &kagome.triangles),
            overlapping_pairs(rest, &kagome.triangles, tolerance),
            mirrored_triangles(rest, &kagome.triangles),
        );
    }
    let m = kagome.triangles.len();
    let mut soup = Vec::with_capacity(6 * m);
    let mut soup_deployed = Vec::with_capacity(3 * m);
    for (f, t) in kagome.triangles.iter().enumerate() {
        for (k, &v) in t.iter().enumerate() {
            soup.push(rest[v] + placement.shift(f, k) * scale);
            soup_deployed.push(deployed[v]);
        }
    }
    let triangles: Vec<[usize; 3]> = (0..m).map(|f| [3 * f, 3 * f + 1, 3 * f + 2]).collect();
    let within = overlapping_pairs(&soup, &triangles, tolerance);
    let period = placement.period * scale;
    for i in 0..3 * m {
        soup.push(soup[i] + period);
    }
    let twice: Vec<[usize; 3]> = (0..2 * m).map(|f| [3 * f, 3 * f + 1, 3 * f + 2]).collect();
    let union = overlapping_pairs(&soup, &twice, tolerance);
    soup.truncate(3 * m);
    (
        rest_edge_error(&soup, &soup_deployed, &triangles),
        union - within,
        mirrored_triangles(&soup, &triangles),
    )
}

impl StageError for Rest2dError {
    fn code(&self) -> &'static str {
        "linkage_failed"
    }
}

impl WrapsSolverError for Rest2dError {
    fn solver_failed(e: SolverError) -> Self {
        Rest2dError::Solver(e)
    }
}
