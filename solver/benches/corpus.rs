//! Designs every corpus surface in both triangulations at 500, 2000 and 8000 triangles with the default parameters and prints one table row per run: verdict, scale ratio, deployed sizes, quality against the targets, simulation, time, or the error.
//!
//! `cargo bench -p solver --bench corpus` runs everything; `-- 500 2000` only those sizes,
//! `-- --surface vase --surface bowl` only those surfaces, `-- --triangulation cad` one
//! triangulation. Rows are printed as they finish, as a Markdown table.

use solver::corpus::{Surface, Triangulation, surfaces};
use solver::params::DesignParams;
use solver::pipeline::{DesignError, analyze, design};
use solver::progress::Monitor;
use solver::report::SimulationSection;
use solver::targets::{
    COCIRCULARITY_ERROR_MAX, DEVIATION_MAX, EQUILATERAL_ERROR_MAX, REST_EDGE_ERROR_MAX,
    SURFACE_DISTANCE_MAX,
};
use std::time::Instant;

fn main() {
    let mut sizes: Vec<usize> = Vec::new();
    let mut names: Vec<String> = Vec::new();
    let mut kinds: Vec<Triangulation> = Vec::new();
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--surface" => names.extend(args.next()),
            "--triangulation" => match args.next().as_deref() {
                Some("clean") => kinds.push(Triangulation::Clean),
                Some("cad") => kinds.push(Triangulation::CadLike),
                other => eprintln!("unknown triangulation {other:?} (clean or cad)"),
            },
            // `cargo bench` passes --bench to every bench binary.
            other => sizes.extend(other.parse::<usize>().ok()),
        }
    }
    if sizes.is_empty() {
        sizes = vec![500, 2000, 8000];
    }
    if kinds.is_empty() {
        kinds = Triangulation::ALL.to_vec();
    }
    let chosen: Vec<Surface> = surfaces()
        .into_iter()
        .filter(|s| names.is_empty() || names.iter().any(|n| n == s.name))
        .collect();
    println!(
        "targets: equilateral {EQUILATERAL_ERROR_MAX}, co-circular {COCIRCULARITY_ERROR_MAX}, \
         surface {SURFACE_DISTANCE_MAX}, rest edges {REST_EDGE_ERROR_MAX}, deviation {DEVIATION_MAX}; \
         threads {}",
        rayon::current_num_threads()
    );
    println!(
        "| surface | mesh | vertices | expected | verdict | repaired | scale ratio | target | triangles | side max/min | equilateral | co-circular | surface | rest edges | overlaps | mirrored | deviation | converged | refined | s | outcome |"
    );
    println!("|{}", " --- |".repeat(21));
    for s in &chosen {
        for &kind in &kinds {
            let obj = s.obj_bytes(kind);
            let params = DesignParams {
                deployment: s.deployment,
                ..DesignParams::default()
            };
            let vertices = s.mesh(kind).n_vertices();
            let (verdict, repaired, ratio) =
                match analyze(&obj, Some("c.obj"), &params, &Monitor::silent()) {
                    Ok(a) => (
                        if a.feasible { "feasible" } else { "infeasible" }.to_string(),
                        a.report.surface.repair.map_or(0, |r| r.vertices_moved),
                        a.report.surface.scale.ratio.unwrap_or(f64::NAN),
                    ),
                    Err(e) => (format!("error {}", e.code()), 0, f64::NAN),
                };
            for &n in &sizes {
                let params = DesignParams {
                    triangles_target: n,
                    ..params.clone()
                };
                let clock = Instant::now();
                let result = design(&obj, Some("c.obj"), &params, &Monitor::silent());
                let seconds = clock.elapsed().as_secs_f64();
                let head = format!(
                    "| {} | {} | {vertices} | {} | {verdict} | {repaired} | {ratio:.3} | {n} |",
                    s.name,
                    kind.name(),
                    s.verdict.name(),
                );
                match result {
                    Ok(d) => {
                        let q = &d.report.quality;
                        let mark = |v: f64, limit: f64| {
                            if v <= limit {
                                format!("{v:.1e}")
                            } else {
                                format!("**{v:.1e}**")
                            }
                        };
                        // An unconverged check says how it ended and where its steps went.
                        let (deviation_max, converged) = match &d.report.simulation {
                            SimulationSection::Run(run) if run.converged => (
                                run.deviation_max,
                                format!(
                                    "true, {}, {} + {} steps",
                                    match &run.stability {
                                        Some(s) if s.stable => "stable",
                                        _ => "unstable",
                                    },
                                    run.start_steps,
                                    run.steps
                                ),
                            ),
                            SimulationSection::Run(run) => (
                                run.deviation_max,
                                format!(
                                    "false: {} after {} start + {} steps",
                                    run.stopped.words(),
                                    run.start_steps,
                                    run.steps
                                ),
                            ),
                            SimulationSection::Skipped(_) => (f64::NAN, "skipped".to_string()),
                        };
                        let warnings = d.report.warnings.len();
                        // Which refinement round was delivered, of how many, and how far
                        // its target moved from the analysed surface.
                        let r = &d.report.refinement;
                        let refined = match (r.round_delivered, r.rounds.len() - 1) {
                            (_, 0) => "-".to_string(),
                            (0, ran) => format!("none of {ran} kept"),
                            (kept, ran) => {
                                format!("{kept} of {ran}, {:.2} mm", r.target_moved_max_mm)
                            }
                        };
                        println!(
                            "{head} {} | {:.2} | {} | {} | {} | {} | {} | {} | {} | {} | {refined} | {seconds:.1} | ok, {warnings} warnings |",
                            q.triangles,
                            q.side_max / q.side_min,
                            mark(q.equilateral_error, EQUILATERAL_ERROR_MAX),
                            mark(q.cocircularity_error, COCIRCULARITY_ERROR_MAX),
                            mark(q.surface_distance, SURFACE_DISTANCE_MAX),
                            mark(q.rest_edge_error, REST_EDGE_ERROR_MAX),
                            q.overlapping_pairs,
                            q.mirrored,
                            mark(deviation_max, DEVIATION_MAX),
                            converged,
                        );
                    }
                    Err(e) => {
                        let message = match &e {
                            DesignError::Infeasible(_) => "infeasible".to_string(),
                            other => other.to_string(),
                        };
                        println!(
                            "{head} | | | | | | | | | | | {seconds:.1} | **{}**: {} |",
                            e.code(),
                            message.replace('|', "/")
                        );
                    }
                }
            }
        }
    }
}
