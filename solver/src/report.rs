//! `analysis.json` and `report.json` as typed values: one struct per section, an enum for every stop reason, their JSON Schema derived for the OpenAPI document.
//!
//! Integrators parse these files, so the keys are a contract: a section is a struct whose
//! fields are its keys, and a new figure is a new field of the section it belongs to. Numbers
//! that are not finite are written as `null` (serde_json's rule), which is why the figures
//! that can be undefined are `Option`s here.

use crate::analysis::feasibility::ScaleExtreme;
use crate::analysis::remesh::RemeshReport;
use crate::analysis::repair::RepairReport;
use crate::analysis::{AnalysisResult, CurvatureSummary};
use crate::export::FabricationSummary;
use crate::input::tube::TubeEnds;
use crate::linkage::design::{LinkageDesign, LinkageQuality};
use crate::params::Deployment;
use crate::pipeline::refine::RefinementSection;
use crate::simulation::{self, Simulation, SimulationStop};
use glam::DVec3;
use serde::Serialize;
use utoipa::ToSchema;

/// `analysis.json`: the verdict of part one and the figures it rests on.
#[derive(Clone, Debug, PartialEq, Serialize, ToSchema)]
pub struct AnalysisReport {
    /// The scale ratio is within its limit, the mean curvature is positive inside (after
    /// repair) and no flat triangle is flipped.
    pub feasible: bool,
    /// `scale.ratio`; `null` when the scale field is not finite.
    pub scale_ratio: Option<f64>,
    /// Wall-clock seconds per stage; the only figures that differ between identical runs.
    pub timings_s: AnalysisTimings,
    #[serde(flatten)]
    pub surface: SurfaceSections,
    /// What a person should know, input validation's first; each says what to do.
    pub warnings: Vec<String>,
}

/// `report.json`: whether the deployment check proved the design, the fixed keys of DESIGN.md
/// section 3 (`feasible`, `scale_ratio`, `triangles`, `timings_s`, `quality`, `simulation`,
/// `fabrication`), then the analysis's sections and every warning.
#[derive(Clone, Debug, PartialEq, Serialize, ToSchema)]
pub struct DesignReport {
    /// The deployment check found a stable equilibrium within the deviation limit
    /// (`simulation.verified`); false when it was skipped.
    pub verified: bool,
    pub feasible: bool,
    pub scale_ratio: Option<f64>,
    /// Triangles of the linkage (of the sheet, for a tube).
    pub triangles: usize,
    pub timings_s: DesignTimings,
    pub quality: LinkageQuality,
    pub simulation: SimulationSection,
    /// The rounds that moved the target towards the shape its linkage deploys to, and how far
    /// the delivered surface (`target.obj`) lies from the analysed one.
    pub refinement: RefinementSection,
    pub fabrication: FabricationSummary,
    #[serde(flatten)]
    pub surface: SurfaceSections,
    /// A tube's figures; `null` for a disk.
    pub tube: Option<TubeSection>,
    /// How the lattice sits on the cones and the seams it leaves; `null` without cones.
    pub cone_lattice: Option<ConeLatticeSection>,
    pub warnings: Vec<String>,
}

/// The sections both reports share: what part one measured on the surface.
#[derive(Clone, Debug, PartialEq, Serialize, ToSchema)]
pub struct SurfaceSections {
    pub input: InputSection,
    pub orientation: OrientationSection,
    pub curvature: CurvatureSection,
    /// What the isotropic remeshing did to the input; `null` when it is off, and for a tube.
    pub remesh: Option<RemeshReport>,
    /// `null` when the repair is off.
    pub repair: Option<RepairReport>,
    pub scale: ScaleSection,
    pub flattening: FlatteningSection,
    /// The cones the user placed, where they snapped and the cut through them; `null`
    /// without cones.
    pub cones: Option<ConesSection>,
}

/// The cones of a disk or closed surface as the analysis placed them (`analysis::cones`).
#[derive(Clone, Debug, PartialEq, Serialize, ToSchema)]
pub struct ConesSection {
    /// The cones were placed automatically (`"cones": "auto"`, or a closed surface given
    /// none), not by the user.
    pub automatic: bool,
    pub cones: Vec<ConeSite>,
    /// Vertices on the cut (from the cones to the boundary, or the tree through them on a
    /// closed surface), and its length on the surface.
    pub cut_vertices: usize,
    pub seam_length_mm: f64,
    /// Largest difference between a cut edge's two flat copies after the rotation across the
    /// cut, in mm (rounding only: the two sides are congruent by construction).
    pub seam_mismatch_flat_mm: f64,
    /// The scale verdict leaves out the vertices this close to a cone's image (half the
    /// lattice spacing, flat mm), where the scale follows the mesh's resolution.
    pub scale_excluded_radius_mm: f64,
}

/// One cone: where it was asked for, the vertex it snapped to, its flat angle.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, ToSchema)]
pub struct ConeSite {
    pub vertex: usize,
    pub position_mm: [f64; 3],
    pub asked_mm: [f64; 3],
    pub snap_distance_mm: f64,
    pub angle_deg: f64,
}

/// How the lattice sits on a disk's cones and what its seams are (`linkage::cones`).
#[derive(Clone, Debug, PartialEq, Serialize, ToSchema)]
pub struct ConeLatticeSection {
    /// The degree of the lattice vertex at each cone: 5 at 300 degrees, 4 at 240.
    pub cone_degrees: Vec<usize>,
    pub lattice_spacing_flat_mm: f64,
    /// The conformal scale ratio measured on the lattice's faces (largest over smallest
    /// conformal side), which near a cone depends on the lattice's resolution.
    pub scale_ratio_lattice: f64,
    /// Pairs of sheet vertices (`linkage.json` `seams`) that the deployed state joins.
    pub seam_pairs: usize,
    /// The rotations across the seams, in degrees, each once.
    pub seam_turns_deg: Vec<f64>,
    /// Whether every seam's rotation allows joining its pairs while the sheet is closed: a
    /// turn by 120 degrees keeps up and down triangles apart, 60 (at a 300 degree cone) swaps
    /// them. A necessary condition only: the rest state does not yet place the pairs of a
    /// 120 degree seam where they meet.
    pub joinable_closed: bool,
    /// Largest distance between the two vertices of a seam pair when deployed, in mm.
    pub seam_gap_deployed_max_mm: f64,
    /// Each seam (`linkage.json` `seam_paths`): how its pairs meet when deployed and how far
    /// apart they lie in the flat sheet.
    pub seams: Vec<SeamFigures>,
    /// A closed surface: its cone images were moved onto lattice nodes (`linkage::snap`);
    /// null on a disk, whose one or two cones are nodes by the lattice's choice.
    pub snap: Option<SnapSection>,
}

/// What moving a closed surface's cone images onto lattice nodes moved, in lattice spacings.
#[derive(Clone, Debug, PartialEq, Serialize, ToSchema)]
pub struct SnapSection {
    pub cone_shift_max_spacings: f64,
    pub shift_max_spacings: f64,
}

/// One seam's pairs: the mismatch where they join and the distance the sheet closes there.
#[derive(Clone, Debug, PartialEq, Serialize, ToSchema)]
pub struct SeamFigures {
    pub cones: Vec<usize>,
    pub pairs: usize,
    pub rotation_deg: f64,
    /// Largest distance between a pair's two vertices in the deployed state, in mm.
    pub deployed_gap_max_mm: f64,
    /// Smallest and largest distance between a pair's two vertices at rest, in mm.
    pub rest_gap_min_mm: f64,
    pub rest_gap_max_mm: f64,
}

/// The figures of every seam path of `linkage`.
fn seam_figures(linkage: &crate::linkage::Linkage) -> Vec<SeamFigures> {
    linkage
        .seam_paths
        .iter()
        .map(|path| {
            let (mut deployed, mut rest_min, mut rest_max) = (0.0f64, f64::INFINITY, 0.0f64);
            for &k in &path.pairs {
                let [a, b] = linkage.seams[k];
                deployed = deployed
                    .max(linkage.vertices_deployed[a].distance(linkage.vertices_deployed[b]));
                let rest = linkage.vertices_rest[a].distance(linkage.vertices_rest[b]);
                rest_min = rest_min.min(rest);
                rest_max = rest_max.max(rest);
            }
            SeamFigures {
                cones: path.cones.clone(),
                pairs: path.pairs.len(),
                rotation_deg: path.rotation_deg,
                deployed_gap_max_mm: deployed,
                rest_gap_min_mm: if path.pairs.is_empty() { 0.0 } else { rest_min },
                rest_gap_max_mm: rest_max,
            }
        })
        .collect()
}

/// Seconds spent in each stage of part one.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, ToSchema)]
pub struct AnalysisTimings {
    pub orient: f64,
    pub remesh: f64,
    pub curvature: f64,
    pub repair: f64,
    pub flatten: f64,
    pub scale: f64,
}

/// Seconds spent in each stage of a design (`flatten` includes the scale verdict, `lattice`
/// the lift).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, ToSchema)]
pub struct DesignTimings {
    pub orient: f64,
    pub remesh: f64,
    pub curvature: f64,
    pub repair: f64,
    pub flatten: f64,
    pub lattice: f64,
    pub optimize_3d: f64,
    pub optimize_2d: f64,
    /// The deployment check of the first design.
    pub simulate: f64,
    /// The refinement rounds after the first design, each an analysis, a design and a check
    /// (`refinement`); the lattice and optimisation timings are the delivered design's.
    pub refine: f64,
    pub export: f64,
}

/// The target surface's size (after the remeshing, and after the repair, which keeps the
/// connectivity).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, ToSchema)]
pub struct InputSection {
    pub vertices: usize,
    pub faces: usize,
    /// What the surface is, which decides how it is cut open: a disk (one boundary loop), a
    /// tube (two) or a closed surface (none, cut along a tree through its cones).
    pub kind: SurfaceKindName,
    pub boundary_loops: usize,
}

/// The kinds of surface the pipeline takes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum SurfaceKindName {
    Disk,
    Tube,
    Closed,
}

/// Whether the input was flipped so that its outward (inflated) side has positive total mean
/// curvature.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, ToSchema)]
pub struct OrientationSection {
    pub flipped: bool,
    pub total_mean_curvature: f64,
}

/// Curvature of the oriented input before repair, and whether the target (repaired, if the
/// repair ran) has H > 0 at every interior vertex.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, ToSchema)]
pub struct CurvatureSection {
    #[serde(flatten)]
    pub summary: CurvatureSummary,
    pub feasible: bool,
}

/// The conformal scale verdict: exp(max u - min u) against its limit, and where the sheet
/// grows least and most.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, ToSchema)]
pub struct ScaleSection {
    /// Infinite (written `null`) when the scale field is not finite.
    pub ratio: Option<f64>,
    pub ratio_max: f64,
    pub feasible: bool,
    pub u_min_at: ScaleSite,
    pub u_max_at: ScaleSite,
}

/// An extreme of the log conformal scale u and where it sits.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, ToSchema)]
pub struct ScaleSite {
    pub vertex: usize,
    pub position: [f64; 3],
    /// `null` on an empty or non-finite scale field.
    pub log_scale: Option<f64>,
}

/// How the surface was flattened, and the distortion of the flat map.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, ToSchema)]
pub struct FlatteningSection {
    pub method: FlatteningMethod,
    /// Area-weighted mean and largest ratio of the singular values of the map's Jacobian
    /// (1 is conformal).
    pub quasi_conformal_mean: f64,
    pub quasi_conformal_max: f64,
    pub flipped_triangles: usize,
    /// The periodic strip of a tube; `null` for a disk.
    pub periodic: Option<PeriodicSection>,
}

/// Which flattening made the flat map.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum FlatteningMethod {
    /// Boundary First Flattening of a disk.
    BoundaryFirst,
    /// A tube cut open into a strip whose two cut sides differ by the period.
    PeriodicStrip,
    /// A disk with cones cut open from each cone to the boundary, Boundary First Flattening
    /// of the cut disk with prescribed cone angles.
    BoundaryFirstWithCones,
}

/// A tube's periodic strip: how its rims develop, the period and the cut.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, ToSchema)]
pub struct PeriodicSection {
    pub ends: TubeEnds,
    /// Length of the flat period (the translation between the two cut sides).
    pub period_mm: f64,
    /// The flat metric's rotation around the tube that the flattening removed, in radians.
    pub rotation_around_rad: f64,
    /// The log conformal scale on the second rim (0 on the first).
    pub second_rim_log_scale: f64,
    /// Vertices on the path along which the tube was cut open.
    pub cut_vertices: usize,
}

/// `report.json` `tube`: the figures a stent engineer needs to decide whether the stent can be
/// delivered and deployed.
#[derive(Clone, Debug, PartialEq, Serialize, ToSchema)]
pub struct TubeSection {
    /// The lattice vector (a, b) that is the period around the tube.
    pub chirality: [i64; 2],
    pub ends: TubeEnds,
    /// The period around the tube at rest, and flat.
    pub period_mm: f64,
    pub period_flat_mm: f64,
    /// Lattice spacing in the flat strip, and what `triangles_target` asked for.
    pub lattice_spacing_flat_mm: f64,
    pub lattice_spacing_target_flat_mm: f64,
    /// The rest state rolled up into a tube: its diameter (the rest period over pi) and length.
    pub rolled_diameter_mm: f64,
    pub rolled_length_mm: f64,
    /// Smallest and largest diameter of the deployed tube along the strip, and each over the
    /// rolled diameter; `null` when no row of the strip could be measured.
    pub deployed_diameter_min_mm: Option<f64>,
    pub deployed_diameter_max_mm: Option<f64>,
    pub diameter_expansion_min: Option<f64>,
    pub diameter_expansion_max: Option<f64>,
    /// Least and largest local expansion of a triangle from rest to deployed.
    pub expansion_ratio_min: f64,
    pub expansion_ratio_max: f64,
    /// Seams of the linkage (where the strip closes), and their largest gap deployed and at rest.
    pub seams: usize,
    pub seam_gap_deployed_max_mm: f64,
    pub seam_gap_rest_max_mm: f64,
    pub triangles_target: usize,
    pub triangles: usize,
    /// Why `triangles` differs from `triangles_target`, in words.
    pub triangle_count: String,
    /// The centreline of a tube description; `null` for a tube mesh.
    pub centreline: Option<CentrelineSection>,
    /// The flat-sheet variant (`pattern_flat.svg`, `pattern_flat.dxf`): the sheet cut open
    /// along the seam, to be rolled and joined.
    pub flat_sheet: Option<FlatSheetSection>,
}

/// The flat-sheet pattern of a tube: a joint hole at both copies of every seam hinge, and the
/// pair's tag `S<k>` engraved beside each (k its index in `linkage.json` `seams`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, ToSchema)]
pub struct FlatSheetSection {
    pub seam_pairs_tagged: usize,
    pub joint_hole_diameter_mm: f64,
    pub joint_holes: usize,
    pub width_mm: f64,
    pub height_mm: f64,
}

/// What the checks of a tube description measured on its centreline, and the tube mesh's
/// resolution.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, ToSchema)]
pub struct CentrelineSection {
    pub length_mm: f64,
    pub radius_min_mm: f64,
    pub radius_max_mm: f64,
    /// Smallest bend radius, and over the local tube radius; `null` for a straight centreline,
    /// which bends nowhere.
    pub bend_radius_min_mm: Option<f64>,
    pub bend_radii_min: Option<f64>,
    /// Largest |dr/ds|.
    pub radius_slope_max: f64,
    /// What the flattening's scale ratio will be to first order.
    pub scale_ratio_estimate: f64,
    pub segments_around: usize,
    pub rings: usize,
}

/// The deployment simulation's figures, or why it did not run.
#[derive(Clone, Debug, PartialEq, Serialize, ToSchema)]
#[serde(untagged)]
pub enum SimulationSection {
    /// Boxed: a run's figures are many, a skip's one reason.
    Run(Box<SimulationRun>),
    Skipped(SimulationSkipped),
}

/// What the deployment check found (positions other than the worst vertex's are not part of
/// the report).
#[derive(Clone, Debug, PartialEq, Serialize, ToSchema)]
pub struct SimulationRun {
    /// Always true here; false in `SimulationSkipped`.
    pub run: bool,
    /// How the check solves, and where it starts, in words.
    pub method: String,
    pub start: String,
    /// The equilibrium was rigidly aligned with the design before it was measured: true for
    /// a tube, which nothing holds in place.
    pub aligned_rigidly: bool,
    /// Seam pairs joined into one hinge each.
    pub seams_merged: usize,
    pub load: Deployment,
    /// The check proved the design: a stable equilibrium within the deviation limit.
    pub verified: bool,
    pub converged: bool,
    pub stopped: SimulationStop,
    /// Newton steps under load, those that made the start rigid, and the factorisations of
    /// both.
    pub steps: usize,
    pub start_steps: usize,
    pub factorisations: usize,
    /// Force residual on the free vertices over the load on them, and its tolerance; `null`
    /// when not finite.
    pub residual_relative: Option<f64>,
    pub residual_tolerance: f64,
    /// `null` when the run did not converge.
    pub stability: Option<StabilitySection>,
    /// Largest and mean vertex distance between equilibrium and the designed deployed state,
    /// over the target's bbox diagonal.
    pub deviation_max: f64,
    pub deviation_mean: f64,
    pub worst_vertex: WorstVertex,
    pub target_distance_max: f64,
    pub target_distance_mean: f64,
    pub edge_strain_max: f64,
    pub start_deviation_max: f64,
    /// Animation frames in `deployed.glb`.
    pub frames: usize,
}

/// The definiteness of the exact Hessian at the equilibrium.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, ToSchema)]
pub struct StabilitySection {
    pub stable: bool,
    /// Smallest eigenvalue, absolute and over the load's stiffness; `null` when not finite.
    pub eigenvalue_min: Option<f64>,
    pub eigenvalue_min_relative: Option<f64>,
    pub lanczos_steps: usize,
}

/// The vertex that deviates most: its designed position and where it settles, in mm.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, ToSchema)]
pub struct WorstVertex {
    pub index: usize,
    pub designed_mm: [f64; 3],
    pub equilibrium_mm: [f64; 3],
}

/// The simulation was not run.
#[derive(Clone, Debug, PartialEq, Serialize, ToSchema)]
pub struct SimulationSkipped {
    /// Always false.
    pub run: bool,
    pub reason: SkipReason,
}

/// Why the simulation was not run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, ToSchema)]
pub enum SkipReason {
    #[serde(rename = "solver.iterations_max_simulation is 0")]
    NoSteps,
}

impl SkipReason {
    /// The reason in words, as `report.json` writes it.
    pub fn words(self) -> &'static str {
        match self {
            SkipReason::NoSteps => "solver.iterations_max_simulation is 0",
        }
    }
}

pub(crate) fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

fn site(e: &ScaleExtreme) -> ScaleSite {
    ScaleSite {
        vertex: e.vertex,
        position: e.position.to_array(),
        log_scale: finite(e.log_scale),
    }
}

/// A position as `[x, y, z]`, for `serialize_with`.
pub(crate) fn xyz<S: serde::Serializer>(p: &DVec3, serializer: S) -> Result<S::Ok, S::Error> {
    p.to_array().serialize(serializer)
}

impl SurfaceSections {
    /// The sections of an analysed surface.
    pub fn of(a: &AnalysisResult) -> Self {
        let s = &a.scale;
        SurfaceSections {
            input: InputSection {
                vertices: a.mesh.n_vertices(),
                faces: a.mesh.n_faces(),
                kind: match a.topology.boundary_loops.len() {
                    0 => SurfaceKindName::Closed,
                    2 => SurfaceKindName::Tube,
                    _ => SurfaceKindName::Disk,
                },
                boundary_loops: a.topology.boundary_loops.len(),
            },
            orientation: OrientationSection {
                flipped: a.flipped,
                total_mean_curvature: a.total_mean_curvature,
            },
            curvature: CurvatureSection {
                summary: a.curvature,
                feasible: a.curvature_feasible,
            },
            remesh: a.remesh,
            repair: a.repair,
            scale: ScaleSection {
                ratio: finite(s.ratio),
                ratio_max: s.ratio_max,
                feasible: s.feasible,
                u_min_at: site(&s.u_min_at),
                u_max_at: site(&s.u_max_at),
            },
            flattening: FlatteningSection {
                method: match (&a.periodic, &a.cones) {
                    (Some(_), _) => FlatteningMethod::PeriodicStrip,
                    (None, Some(_)) => FlatteningMethod::BoundaryFirstWithCones,
                    (None, None) => FlatteningMethod::BoundaryFirst,
                },
                quasi_conformal_mean: a.distortion.quasi_conformal_mean,
                quasi_conformal_max: a.distortion.quasi_conformal_max,
                flipped_triangles: a.distortion.flipped_triangles,
                periodic: a.periodic.as_ref().map(|p| PeriodicSection {
                    ends: p.ends,
                    period_mm: p.period.length(),
                    rotation_around_rad: p.rotation_around,
                    second_rim_log_scale: p.second_rim_log_scale,
                    cut_vertices: p.cut_path.len(),
                }),
            },
            cones: a.cones.as_ref().map(|c| ConesSection {
                automatic: a.cones_automatic,
                cones: c
                    .cones
                    .iter()
                    .map(|k| ConeSite {
                        vertex: k.vertex,
                        position_mm: k.position_mm.to_array(),
                        asked_mm: k.asked_mm.to_array(),
                        snap_distance_mm: k.snap_distance_mm,
                        angle_deg: k.angle_deg,
                    })
                    .collect(),
                cut_vertices: c.cut_paths.iter().map(Vec::len).sum(),
                seam_length_mm: c.seam_length_mm(&a.mesh),
                seam_mismatch_flat_mm: c.seam_mismatch_flat_mm,
                scale_excluded_radius_mm: a.scale_excluded_radius_mm,
            }),
        }
    }
}

impl AnalysisReport {
    /// The report of part one; `warnings` come in the order they should be read.
    pub fn of(a: &AnalysisResult, warnings: Vec<String>) -> Self {
        let t = &a.timings;
        AnalysisReport {
            feasible: a.feasible,
            scale_ratio: finite(a.scale.ratio),
            timings_s: AnalysisTimings {
                orient: t.orient_s,
                remesh: t.remesh_s,
                curvature: t.curvature_s,
                repair: t.repair_s,
                flatten: t.flatten_s,
                scale: t.scale_s,
            },
            surface: SurfaceSections::of(a),
            warnings,
        }
    }
}

impl SimulationSection {
    /// The figures of a run, or why there was none.
    pub fn of(simulated: Result<&Simulation, SkipReason>) -> Self {
        match simulated {
            Err(reason) => SimulationSection::Skipped(SimulationSkipped { run: false, reason }),
            Ok(s) => SimulationSection::Run(Box::new(SimulationRun {
                run: true,
                method: simulation::METHOD.into(),
                start: s.start.words(),
                aligned_rigidly: s.aligned,
                seams_merged: s.seams_merged,
                load: s.load,
                verified: s.verified(),
                converged: s.converged,
                stopped: s.stopped,
                steps: s.steps,
                start_steps: s.start_steps,
                factorisations: s.factorisations,
                residual_relative: finite(s.residual_relative),
                residual_tolerance: s.residual_tolerance,
                stability: s.stability.as_ref().map(|st| StabilitySection {
                    stable: st.stable,
                    eigenvalue_min: finite(st.eigenvalue_min),
                    eigenvalue_min_relative: finite(st.eigenvalue_min_relative),
                    lanczos_steps: st.lanczos_steps,
                }),
                deviation_max: s.deviation_max,
                deviation_mean: s.deviation_mean,
                worst_vertex: WorstVertex {
                    index: s.worst_vertex,
                    designed_mm: s.worst_designed.to_array(),
                    equilibrium_mm: s.worst_equilibrium.to_array(),
                },
                target_distance_max: s.target_distance_max,
                target_distance_mean: s.target_distance_mean,
                edge_strain_max: s.edge_strain_max,
                start_deviation_max: s.start_deviation_max,
                frames: s.frames.len(),
            })),
        }
    }
}

impl DesignReport {
    /// The report of a design from what each stage measured; `analysis` is the analysed
    /// surface's, `linkage` and `simulated` the delivered round's, and `[simulate_s,
    /// refine_s, export_s]` the timings the pipeline itself takes. `tube` is `None`: a
    /// tube's section is the pipeline's to add.
    #[allow(clippy::too_many_arguments)]
    pub fn of(
        analysis: &AnalysisResult,
        linkage: &LinkageDesign,
        simulated: Result<&Simulation, SkipReason>,
        refinement: RefinementSection,
        verified: bool,
        fabrication: FabricationSummary,
        warnings: Vec<String>,
        [simulate_s, refine_s, export_s]: [f64; 3],
    ) -> Self {
        let t = &analysis.timings;
        let lt = &linkage.timings;
        DesignReport {
            verified,
            feasible: analysis.feasible,
            scale_ratio: finite(analysis.scale.ratio),
            triangles: linkage.linkage.triangles.len(),
            timings_s: DesignTimings {
                orient: t.orient_s,
                remesh: t.remesh_s,
                curvature: t.curvature_s,
                repair: t.repair_s,
                flatten: t.flatten_s + t.scale_s,
                lattice: lt.lattice_s + lt.lift_s,
                optimize_3d: lt.optimize_3d_s,
                optimize_2d: lt.optimize_2d_s,
                simulate: simulate_s,
                refine: refine_s,
                export: export_s,
            },
            quality: linkage.quality.clone(),
            simulation: SimulationSection::of(simulated),
            refinement,
            fabrication,
            surface: SurfaceSections::of(analysis),
            tube: None,
            cone_lattice: linkage.cones.as_ref().map(|c| {
                let seams = seam_figures(&linkage.linkage);
                ConeLatticeSection {
                    cone_degrees: c.cone_degrees.clone(),
                    lattice_spacing_flat_mm: c.spacing_flat,
                    scale_ratio_lattice: c.scale_ratio_lattice,
                    seam_pairs: linkage.linkage.seams.len(),
                    seam_turns_deg: c.seam_turns_distinct_deg(),
                    joinable_closed: c.joinable_closed(),
                    seam_gap_deployed_max_mm: seams
                        .iter()
                        .map(|s| s.deployed_gap_max_mm)
                        .fold(0.0, f64::max),
                    seams,
                    snap: c.snap.map(|f| SnapSection {
                        cone_shift_max_spacings: f.cone_shift_max_spacings,
                        shift_max_spacings: f.shift_max_spacings,
                    }),
                }
            }),
            warnings,
        }
    }
}

/// A report as its file's bytes: pretty JSON and a final newline.
pub fn json_bytes(report: &impl Serialize) -> Vec<u8> {
    let mut bytes = serde_json::to_vec_pretty(report).unwrap_or_default();
    bytes.push(b'\n');
    bytes
}
