//! The whole pipeline as one function: input bytes (a mesh file or a tube description) and parameters in, artifacts and report out.

pub mod refine;
mod tube;

use crate::analysis::cones::{ConeError, snapped_cones};
use crate::analysis::orientation::{hanging_check, oriented_mesh};
use crate::analysis::{AnalysisResult, analysis};
use crate::export::dxf::dxf_of_pattern;
use crate::export::svg::svg_of_pattern;
use crate::export::tube_pattern::{tube_cut_pattern, tube_flat_pattern};
use crate::export::{cut_pattern, deployed_glb_bytes, summary_of};
use crate::input::formats::RawMesh;
use crate::input::formats::obj_bytes;
use crate::input::tube::{TubeSurface, tube_spec_from_bytes, tube_surface};
use crate::input::validate::{
    InputError, ValidMesh, ValidationLimits, valid_mesh_from_bytes, validated_mesh,
};
use crate::linkage::cones::{ConeFigures, cone_linkage_design};
use crate::linkage::design::{LinkageDesign, linkage_design, periodic_linkage_design};
use crate::linkage::linkage_json_bytes;
use crate::linkage::rest::Rest2dError;
use crate::mesh::closest_point::SurfaceIndex;
use crate::mesh::operators::{cotan_laplacian, mean_curvature_signed, mixed_area_mass};
use crate::params::{Deployment, DesignParams};
use crate::progress::{Monitor, Stage};
use crate::report::{AnalysisReport, DesignReport, SkipReason, json_bytes};
use crate::simulation::Simulation;
use crate::targets::{
    COCIRCULARITY_ERROR_MAX, DEVIATION_MAX, EQUILATERAL_ERROR_MAX, REST_EDGE_ERROR_MAX,
    SIZE_RATIO_MAX, SURFACE_DISTANCE_MAX,
};
use glam::DVec3;
use refine::{Round, refined, refinement_warning};
use std::borrow::Cow;
use std::time::Instant;

pub use crate::error::DesignError;

/// The artifacts every design writes, by name (DESIGN.md's file contract).
pub const DESIGN_ARTIFACTS: [&str; 6] = [
    "linkage.json",
    "pattern.svg",
    "pattern.dxf",
    "deployed.glb",
    "target.obj",
    "report.json",
];
/// The artifacts a tube's design writes besides: the flat-sheet variant of its pattern.
pub const TUBE_ARTIFACTS: [&str; 2] = ["pattern_flat.svg", "pattern_flat.dxf"];
/// The one artifact whose bytes differ between two runs of the same design: its timings.
pub const TIMED_ARTIFACT: &str = "report.json";

/// One output file of a design; `name` is part of the API (for example `pattern.svg`).
#[derive(Clone, Debug, PartialEq)]
pub struct Artifact {
    pub name: &'static str,
    pub media_type: &'static str,
    pub bytes: Vec<u8>,
}

/// A finished design: every artifact, `report.json` among them, that report as a value, and
/// what its deployment check proved.
#[derive(Clone, Debug)]
pub struct Design {
    pub artifacts: Vec<Artifact>,
    pub verification: Verification,
    pub report: DesignReport,
}

/// Whether the deployment check proved the design (`report.json` `verified`), and if not,
/// the warning that says why; for a job's status, so an unverified design is never taken
/// for a verified one.
#[derive(Clone, Debug, PartialEq)]
pub struct Verification {
    pub verified: bool,
    pub warning: Option<String>,
}

/// The verdict of a deployment check, or of its absence (the `Err` says why).
fn verification_of(simulated: Result<&Simulation, SkipReason>) -> Verification {
    let warning = match simulated {
        Ok(sim) if !sim.converged => Some(format!(
            "NOT VERIFIED: the deployment check found no equilibrium ({} after {} Newton steps, \
             force residual {:.1e} of the load); its figures describe the last step",
            sim.stopped.words(),
            sim.start_steps + sim.steps,
            sim.residual_relative
        )),
        Ok(sim) if !sim.at_stable_equilibrium() => Some(format!(
            "NOT VERIFIED: the deployment check found an unstable equilibrium (smallest \
             eigenvalue of its Hessian {:.3e} of the load's stiffness): the sheet would not \
             hold this shape",
            sim.stability
                .as_ref()
                .map_or(f64::NAN, |s| s.eigenvalue_min_relative)
        )),
        Ok(sim) if sim.deviation_max > DEVIATION_MAX => Some(format!(
            "NOT VERIFIED: the simulated deployment deviates from the designed shape by {:.5} \
             of the bbox diagonal (limit {DEVIATION_MAX}), most at vertex {} (designed at \
             {:?} mm, settles at {:?} mm)",
            sim.deviation_max,
            sim.worst_vertex,
            sim.worst_designed.to_array(),
            sim.worst_equilibrium.to_array()
        )),
        Ok(_) => None,
        Err(skipped) => Some(format!(
            "NOT VERIFIED: the deployment check was skipped ({})",
            skipped.words()
        )),
    };
    Verification {
        verified: warning.is_none(),
        warning,
    }
}

/// What submission-time checking learned about an input: enough to accept or reject a job
/// before it is queued.
#[derive(Clone, Debug, PartialEq)]
pub struct InputSummary {
    pub n_vertices: usize,
    pub n_faces: usize,
}

/// The outcome of `analyze`: the feasibility verdict and the files `auxetic analyze --out` writes
/// (`target.obj`, `flat.obj`, `analysis.json`), plus a human-readable summary and the report
/// that `analysis.json` holds.
#[derive(Clone, Debug)]
pub struct Analysis {
    pub feasible: bool,
    pub summary: String,
    pub artifacts: Vec<Artifact>,
    pub report: AnalysisReport,
}

/// What a design starts from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Source<'a> {
    /// A mesh file (format from `file_name`'s extension, else the content), in
    /// `params.input_units` times `params.scale`.
    Mesh {
        bytes: &'a [u8],
        file_name: Option<&'a str>,
    },
    /// A tube description (`input::tube`): a centreline and radii in millimetres, from which
    /// the pipeline builds the tube mesh itself; units and scale do not apply.
    Tube(&'a [u8]),
}

/// `check_source` for a mesh file.
pub fn check_input(
    input: &[u8],
    file_name: Option<&str>,
    params: &DesignParams,
) -> Result<InputSummary, DesignError> {
    check_source(
        Source::Mesh {
            bytes: input,
            file_name,
        },
        params,
    )
}

/// Cheap checks run when a job is submitted: parameters, parsing and validation of the mesh,
/// or every check of a tube description and its mesh. Everything that can make a design fail
/// on bad input fails here first.
pub fn check_source(source: Source, params: &DesignParams) -> Result<InputSummary, DesignError> {
    let (valid, _, _) = valid_source(source, params)?;
    // Cones are snapped again after the remeshing, which keeps the outline, so a cone
    // nearest to the boundary here is nearest to it there.
    if !params.cones.is_empty() || params.cones_auto {
        if valid.topology.boundary_loops.len() == 2 {
            return Err(ConeError::Tube.into());
        }
        if !params.cones.is_empty() {
            snapped_cones(&valid.mesh, &valid.topology, &params.cones)?;
        }
    }
    if params.deployment == Deployment::Gravity {
        // Orienting costs about as much as validating; it lets a surface that cannot hang be
        // refused at submission instead of failing on a worker.
        let oriented = oriented_mesh(&valid.mesh, &valid.topology, params.orientation)?;
        hanging_check(&oriented.mesh)?;
    }
    Ok(InputSummary {
        n_vertices: valid.mesh.n_vertices(),
        n_faces: valid.mesh.n_faces(),
    })
}

/// Parameters checked, then the mesh read (or the tube built) and validated under the
/// parameters' limits, in millimetres; with the parameters the run uses (a tube file's `ends`
/// replaces `tube_ends`) and, for a tube description, what its checks measured.
fn valid_source(
    source: Source,
    params: &DesignParams,
) -> Result<(ValidMesh, DesignParams, Option<TubeSurface>), DesignError> {
    params.validate()?;
    let limits = ValidationLimits {
        faces_max: params.faces_max,
    };
    match source {
        Source::Mesh { bytes, file_name } => {
            let mut valid = valid_mesh_from_bytes(bytes, file_name, &limits)?;
            let mm_per_unit = params.millimetres_per_unit();
            for p in &mut valid.mesh.positions {
                *p *= mm_per_unit;
            }
            Ok((valid, params.clone(), None))
        }
        Source::Tube(bytes) => {
            let spec = tube_spec_from_bytes(bytes).map_err(InputError::from)?;
            let tube = tube_surface(
                &spec,
                params.scale_ratio_max,
                params.triangles_target,
                params.faces_max,
            )
            .map_err(InputError::from)?;
            let raw = RawMesh {
                mesh: tube.mesh.clone(),
                warnings: Vec::new(),
            };
            let valid = validated_mesh(raw, &limits).map_err(InputError::from)?;
            let params = DesignParams {
                tube_ends: tube.ends.unwrap_or(params.tube_ends),
                ..params.clone()
            };
            Ok((valid, params, Some(tube)))
        }
    }
}

/// Validation, orientation, repair, flattening and the scale-feasibility verdict.
pub fn analyze(
    input: &[u8],
    file_name: Option<&str>,
    params: &DesignParams,
    monitor: &Monitor,
) -> Result<Analysis, DesignError> {
    let source = Source::Mesh {
        bytes: input,
        file_name,
    };
    let prepared = analysis_of_input(source, params, monitor)?;
    Ok(analysis_outcome(
        &prepared.analysis,
        prepared.input_warnings,
    ))
}

/// Per-vertex fields of an analysed surface, for a viewer that colours it: the repaired target
/// (the frame and units of `target.obj`) with its log conformal scale, its signed mean
/// curvature and the vertices the repair moved.
#[derive(Clone, Debug, PartialEq)]
pub struct SurfaceFields {
    pub positions_mm: Vec<DVec3>,
    pub faces: Vec<[usize; 3]>,
    /// Log conformal scale u: the sheet grows by e^u there, relative to the surface.
    pub log_scale: Vec<f64>,
    /// Signed mean curvature of the repaired surface per millimetre; `None` on the boundary,
    /// where the discrete operator gives no curvature of the surface.
    pub mean_curvature_per_mm: Vec<Option<f64>>,
    /// Vertices whose position the repair changed, ascending.
    pub repaired_vertices: Vec<usize>,
}

/// `analyze` of a mesh file or a tube description, and the per-vertex fields of the surface
/// it analysed.
pub fn analyze_with_fields(
    source: Source,
    params: &DesignParams,
    monitor: &Monitor,
) -> Result<(Analysis, SurfaceFields), DesignError> {
    let Prepared {
        analysis: result,
        input_warnings: warnings,
        ..
    } = analysis_of_input(source, params, monitor)?;
    let mesh = &result.mesh;
    let mass = mixed_area_mass(mesh);
    let h = mean_curvature_signed(mesh, &result.topology, &cotan_laplacian(mesh), &mass);
    let boundary = result.topology.boundary_vertex_flags(mesh.n_vertices());
    let fields = SurfaceFields {
        positions_mm: mesh.positions.clone(),
        faces: mesh.faces.clone(),
        log_scale: result.flattening.log_scale.clone(),
        mean_curvature_per_mm: h
            .iter()
            .zip(&boundary)
            .map(|(&h, &on_boundary)| (!on_boundary).then_some(h))
            .collect(),
        repaired_vertices: (0..mesh.n_vertices())
            .filter(|&v| result.unrepaired_positions[v] != mesh.positions[v])
            .collect(),
    };
    Ok((analysis_outcome(&result, warnings), fields))
}

/// Part one of a run and what it started from.
struct Prepared {
    analysis: AnalysisResult,
    input_warnings: Vec<String>,
    /// The parameters of the run (`valid_source`).
    params: DesignParams,
    tube: Option<TubeSurface>,
}

/// Reads and validates the input in millimetres and runs part one.
fn analysis_of_input(
    source: Source,
    params: &DesignParams,
    monitor: &Monitor,
) -> Result<Prepared, DesignError> {
    monitor.check()?;
    let (valid, params, tube) = valid_source(source, params)?;
    monitor.report(Stage::Validate, 1.0, None, None);
    let analysis = analysis(&valid.mesh, &valid.topology, &params, monitor)?;
    Ok(Prepared {
        analysis,
        input_warnings: valid.warnings,
        params,
        tube,
    })
}

/// The artifacts and summary text of part one. Validation warnings come first in the report.
fn analysis_outcome(result: &AnalysisResult, input_warnings: Vec<String>) -> Analysis {
    let summary = analysis_summary(result, &input_warnings);
    let mut warnings = input_warnings;
    warnings.extend(result.warnings.iter().cloned());
    let report = AnalysisReport::of(result, warnings);
    // A tube's flat map is its periodic strip, the tube cut open along `cut_path`; a disk
    // with cones is cut open from each cone to the boundary.
    let (flat_positions, flat_faces) = match (&result.periodic, &result.cones) {
        (Some(strip), _) => (&strip.positions, &strip.cut_mesh.faces),
        (None, Some(cut)) => (&cut.positions, &cut.cut_mesh.faces),
        (None, None) => (&result.flattening.positions, &result.mesh.faces),
    };
    let flat: Vec<DVec3> = flat_positions
        .iter()
        .map(|p| DVec3::new(p.x, p.y, 0.0))
        .collect();
    let artifacts = vec![
        Artifact {
            name: "target.obj",
            media_type: "model/obj",
            bytes: obj_bytes(&result.mesh.positions, &result.mesh.faces),
        },
        Artifact {
            name: "flat.obj",
            media_type: "model/obj",
            bytes: obj_bytes(&flat, flat_faces),
        },
        Artifact {
            name: "analysis.json",
            media_type: "application/json",
            bytes: json_bytes(&report),
        },
    ];
    Analysis {
        feasible: result.feasible,
        summary,
        artifacts,
        report,
    }
}

/// A few lines a person reads on the terminal: topology, curvature, repair, scale, verdict.
fn analysis_summary(result: &AnalysisResult, input_warnings: &[String]) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    let c = &result.curvature;
    let _ = writeln!(
        out,
        "surface: {}, {} vertices, {} faces, area {:.4} mm^2",
        if result.periodic.is_some() {
            "tube"
        } else {
            "disk"
        },
        result.mesh.n_vertices(),
        result.mesh.n_faces(),
        c.area
    );
    let _ = writeln!(
        out,
        "orientation: {} (total mean curvature {:.4})",
        if result.flipped {
            "flipped so that the inflated side is outward"
        } else {
            "as given"
        },
        result.total_mean_curvature
    );
    let _ = writeln!(
        out,
        "mean curvature: min {:.4e}, max {:.4e}, mean {:.4e} per mm; {} interior vertices with H <= 0",
        c.mean_min, c.mean_max, c.mean_mean, c.vertices_nonpositive_mean
    );
    let _ = writeln!(
        out,
        "gaussian curvature: min {:.4e}, max {:.4e} per mm^2",
        c.gaussian_min, c.gaussian_max
    );
    match &result.repair {
        Some(r) => {
            let _ = writeln!(
                out,
                "repair: {} vertices moved, max displacement {:.3e} and mean {:.3e} of the bbox diagonal, {} iterations{}",
                r.vertices_moved,
                r.displacement_max_rel,
                r.displacement_mean_rel,
                r.iterations,
                if r.converged {
                    ""
                } else {
                    " (did not reach H >= epsilon)"
                }
            );
        }
        None => {
            let _ = writeln!(out, "repair: off");
        }
    }
    let s = &result.scale;
    let _ = writeln!(
        out,
        "scale ratio: {:.4} (limit {:.4}); least expanded at vertex {} {:?}, most at vertex {} {:?}",
        s.ratio,
        s.ratio_max,
        s.u_min_at.vertex,
        s.u_min_at.position.to_array(),
        s.u_max_at.vertex,
        s.u_max_at.position.to_array()
    );
    for w in input_warnings.iter().chain(&result.warnings) {
        let _ = writeln!(out, "warning: {w}");
    }
    let _ = write!(
        out,
        "verdict: {}",
        if result.feasible {
            "feasible"
        } else {
            "infeasible"
        }
    );
    out
}

/// `design_source` for a mesh file.
pub fn design(
    input: &[u8],
    file_name: Option<&str>,
    params: &DesignParams,
    monitor: &Monitor,
) -> Result<Design, DesignError> {
    let source = Source::Mesh {
        bytes: input,
        file_name,
    };
    design_source(source, params, monitor)
}

/// Runs the whole pipeline on a mesh file or a tube description and returns the artifacts.
/// An infeasible surface is `DesignError::Infeasible` carrying the analysis, so callers can
/// still hand out `analysis.json`.
pub fn design_source(
    source: Source,
    params: &DesignParams,
    monitor: &Monitor,
) -> Result<Design, DesignError> {
    let Prepared {
        analysis,
        input_warnings,
        params,
        tube,
        ..
    } = analysis_of_input(source, params, monitor)?;
    let params = &params;
    if !analysis.feasible {
        return Err(DesignError::Infeasible(Box::new(analysis_outcome(
            &analysis,
            input_warnings,
        ))));
    }
    let first = match (&analysis.periodic, &analysis.cones) {
        (Some(strip), _) => periodic_linkage_design(&analysis.mesh, strip, params, monitor),
        (None, Some(cut)) => cone_linkage_design(&analysis.mesh, cut, params, monitor),
        (None, None) => linkage_design(
            &analysis.mesh,
            &analysis.flattening.positions,
            &analysis.flattening.log_scale,
            params,
            monitor,
        ),
    }
    .map_err(|e| located_on_surface(e, &analysis))?;

    let clock = Instant::now();
    let diagonal = analysis.mesh.bbox_diagonal();
    let analysed = SurfaceIndex::new(&analysis.mesh);
    let simulated = refine::checked(&first, &analysed, diagonal, params, monitor)?;
    let simulate_s = clock.elapsed().as_secs_f64();

    let clock = Instant::now();
    let first = Round {
        analysis: Cow::Borrowed(&analysis),
        linkage: first,
        simulation: simulated,
    };
    let (
        Round {
            analysis: delivered,
            linkage,
            simulation: simulated,
        },
        refinement,
    ) = refined(first, &analysed, diagonal, params, monitor)?;
    let refine_s = clock.elapsed().as_secs_f64();
    let surface = if refinement.round_delivered == 0 {
        analysed
    } else {
        SurfaceIndex::new(&delivered.mesh)
    };

    let clock = Instant::now();
    monitor.report(Stage::Export, 0.0, None, None);
    let target_obj = obj_bytes(&delivered.mesh.positions, &delivered.mesh.faces);
    let linkage_json = linkage_json_bytes(&linkage.linkage);
    monitor.check()?;
    // A tube is cut unrolled on a rotary laser, with no seam in the material.
    // A disk with cones is cut as a sheet open along its seams, with the same joint hole
    // and tag at both copies of every seam hinge.
    let pattern = match (&linkage.periodic, &linkage.cones) {
        (Some(p), _) => tube_cut_pattern(&linkage.linkage, p.period_rest, &params.fabrication)?,
        (None, Some(_)) => tube_flat_pattern(&linkage.linkage, &params.fabrication)?.0,
        (None, None) => cut_pattern(&linkage.linkage, &params.fabrication)?,
    };
    let pattern_svg = svg_of_pattern(&pattern, &params.fabrication.colours).into_bytes();
    let pattern_dxf = dxf_of_pattern(&pattern, &params.fabrication)?;
    // A tube may also be cut from flat sheet and rolled: the sheet open along its seam, with
    // joint holes and tags at both copies of every seam hinge.
    let flat = match &linkage.periodic {
        Some(_) => {
            let (flat, joints) = tube_flat_pattern(&linkage.linkage, &params.fabrication)?;
            Some((
                svg_of_pattern(&flat, &params.fabrication.colours).into_bytes(),
                dxf_of_pattern(&flat, &params.fabrication)?,
                tube::flat_sheet_section(&flat, joints),
            ))
        }
        None => None,
    };
    monitor.report(Stage::Export, 0.5, None, None);
    let distances_mm: Vec<f64> = linkage
        .linkage
        .vertices_deployed
        .iter()
        .map(|&p| surface.distance(p))
        .collect();
    let deployed_glb = deployed_glb_bytes(
        &linkage.linkage,
        &delivered.mesh,
        &distances_mm,
        simulated.as_ref().map_or(&[][..], |s| &s.frames),
    )?;
    let export_s = clock.elapsed().as_secs_f64();
    let verification = verification_of(simulated.as_ref().ok_or(SkipReason::NoSteps));
    let mut warnings = design_warnings(&analysis, &linkage, &verification, input_warnings);
    warnings.extend(refinement_warning(&refinement));
    warnings.extend(linkage.cones.as_ref().and_then(cone_seam_warning));
    let report = DesignReport {
        tube: analysis.periodic.as_ref().and_then(|strip| {
            tube::tube_section(
                strip,
                &linkage,
                params.triangles_target,
                tube.as_ref(),
                flat.as_ref().map(|f| f.2),
            )
        }),
        ..DesignReport::of(
            &analysis,
            &linkage,
            simulated.as_ref().ok_or(SkipReason::NoSteps),
            refinement,
            verification.verified,
            summary_of(&pattern),
            warnings,
            [simulate_s, refine_s, export_s],
        )
    };
    let report_bytes = json_bytes(&report);
    monitor.report(Stage::Export, 1.0, None, None);
    let mut artifacts = vec![
        Artifact {
            name: "linkage.json",
            media_type: "application/json",
            bytes: linkage_json,
        },
        Artifact {
            name: "pattern.svg",
            media_type: "image/svg+xml",
            bytes: pattern_svg,
        },
        Artifact {
            name: "pattern.dxf",
            media_type: "application/dxf",
            bytes: pattern_dxf,
        },
        Artifact {
            name: "deployed.glb",
            media_type: "model/gltf-binary",
            bytes: deployed_glb,
        },
        Artifact {
            name: "target.obj",
            media_type: "model/obj",
            bytes: target_obj,
        },
        Artifact {
            name: "report.json",
            media_type: "application/json",
            bytes: report_bytes,
        },
    ];
    if let Some((svg, dxf, _)) = flat {
        artifacts.extend([
            Artifact {
                name: "pattern_flat.svg",
                media_type: "image/svg+xml",
                bytes: svg,
            },
            Artifact {
                name: "pattern_flat.dxf",
                media_type: "application/dxf",
                bytes: dxf,
            },
        ]);
    }
    Ok(Design {
        verification,
        report,
        artifacts,
    })
}

/// A linkage error with what only the pipeline knows added: for a deployed size range the
/// linkage cannot realise, the surface's own scale ratio (which tells whether the surface or
/// the solver is to blame) and the target vertices nearest to the triangles it names.
fn located_on_surface(e: DesignError, analysis: &AnalysisResult) -> DesignError {
    match e {
        DesignError::Rest2d(Rest2dError::ScaleRange(mut range)) => {
            range.scale_ratio = Some((analysis.scale.ratio, analysis.scale.ratio_max));
            for at in [&mut range.smallest, &mut range.largest] {
                at.surface_vertex = analysis.mesh.nearest_vertex(at.centroid_mm);
            }
            DesignError::Rest2d(Rest2dError::ScaleRange(range))
        }
        other => other,
    }
}

/// The warning for seams that cannot be joined while the sheet is closed.
fn cone_seam_warning(cones: &ConeFigures) -> Option<String> {
    let odd = cones.pairs_not_joinable_closed();
    (odd > 0).then(|| {
        format!(
            "{odd} seam pairs turn by 60 degrees (a 300 degree cone), which takes up triangles to \
             down triangles: they cannot be joined while the sheet is closed; join them as the \
             sheet opens, or use 240 degree cones, whose seams turn by 120 degrees and join closed"
        )
    })
}

/// The warnings of `report.json`: validation's, the analysis's, then every design figure that
/// missed its target, each with its remedy.
fn design_warnings(
    analysis: &AnalysisResult,
    linkage: &LinkageDesign,
    verification: &Verification,
    input_warnings: Vec<String>,
) -> Vec<String> {
    let mut warnings = input_warnings;
    warnings.extend(analysis.warnings.iter().cloned());
    let q = &linkage.quality;
    if !q.converged_3d {
        warnings.push(format!(
            "the deployed-state optimisation stopped at its iteration cap ({} iterations)",
            q.iterations_3d
        ));
    }
    if !q.converged_2d {
        warnings.push(format!(
            "the rest-state optimisation stopped at its iteration cap ({} iterations)",
            q.iterations_2d
        ));
    }
    // The quality targets of the product; a miss is a warning with the remedy, not an error,
    // because the design may still be good enough for a prototype.
    if q.equilateral_error > EQUILATERAL_ERROR_MAX {
        let site = &q.equilateral_worst;
        let [x, y, z] = site.position_mm;
        // Within four of its own sides of the boundary (the outermost triangles of a lattice
        // clipped to the outline sit one to three sides inside it) the error is the
        // outline's: at a corner the target's curvature grows without bound, and refining does
        // not follow it.
        let remedy = if site.boundary_distance_mm < 4.0 * site.side_mm {
            format!(
                ", {:.2} mm from the boundary: a finer lattice lowers the error only where the surface is smooth, and at a corner of the outline its curvature grows without bound (on the corpus's shells with corners the error stayed or grew from 500 to 2000 triangles); a smoother outline there would lower it",
                site.boundary_distance_mm
            )
        } else {
            ": the lattice is coarse for the surface's curvature there; raise `triangles_target`"
                .to_string()
        };
        warnings.push(format!(
            "the equilateral error {:.5} exceeds its target {EQUILATERAL_ERROR_MAX} at triangle {} near [{x:.3}, {y:.3}, {z:.3}] mm ({} of {} triangles exceed it){remedy}",
            q.equilateral_error, site.triangle, site.triangles_over_target, q.triangles
        ));
    }
    for (value, limit, what) in [
        (
            q.cocircularity_error,
            COCIRCULARITY_ERROR_MAX,
            "co-circularity error",
        ),
        (
            q.surface_distance,
            SURFACE_DISTANCE_MAX,
            "distance to the surface",
        ),
        (q.rest_edge_error, REST_EDGE_ERROR_MAX, "rest-edge error"),
        (
            q.sizes.worst,
            SIZE_RATIO_MAX,
            "ratio of a deployed triangle's side to its conformal side",
        ),
    ] {
        if value > limit {
            warnings.push(format!(
                "the {what} {value:.5} exceeds its target {limit}: the lattice is coarse for this \
                 surface's curvature; raise `triangles_target`"
            ));
        }
    }
    warnings.extend(verification.warning.clone());
    warnings
}
