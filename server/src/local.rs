//! `auxetic analyze`, `design` and `example`: the pipeline run locally on one file, with progress on a terminal or as JSON lines, and the built-in corpus written out.

use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::AtomicBool;

use anyhow::Context;
use clap::Args;

/// The common parameters as flags; `--params FILE` gives the rest as JSON (flags win).
#[derive(Args, Clone, Debug, Default)]
pub struct ParamFlags {
    /// JSON file of design parameters (the API's `params`).
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// inflation or gravity.
    #[arg(long)]
    pub deployment: Option<String>,
    /// Number of rigid triangles wanted.
    #[arg(long)]
    pub triangles_target: Option<u64>,
    #[arg(long)]
    pub lattice_rotation_deg: Option<f64>,
    /// mm, cm, m or in.
    #[arg(long)]
    pub input_units: Option<String>,
    #[arg(long)]
    pub scale_ratio_max: Option<f64>,
    #[arg(long)]
    pub pre_open: Option<f64>,
    /// Print progress and the result as JSON lines on stdout.
    #[arg(long)]
    pub json: bool,
}

/// What `auxetic design` reads: a mesh file, or a tube description (`--tube`).
pub enum InputFile {
    Mesh(PathBuf),
    Tube(PathBuf),
}

/// Exit status of `analyze` and `design`: 0 done (feasible), 1 infeasible, 2 bad input,
/// 3 the pipeline failed on valid input (a bug to report).
pub enum Exit {
    Ok,
    Infeasible,
    BadInput,
    Failed,
}

impl Exit {
    pub fn code(self) -> i32 {
        match self {
            Exit::Ok => 0,
            Exit::Infeasible => 1,
            Exit::BadInput => 2,
            Exit::Failed => 3,
        }
    }
}

fn wire_params(flags: &ParamFlags) -> anyhow::Result<api::DesignParams> {
    let mut wire = match &flags.params {
        Some(path) => {
            let bytes =
                std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
            server::params::parse_wire_params(&bytes)?
        }
        None => api::DesignParams::default(),
    };
    let quoted = |s: &str| serde_json::Value::String(s.to_string());
    if let Some(d) = &flags.deployment {
        wire.deployment =
            Some(serde_json::from_value(quoted(d)).with_context(|| {
                format!("--deployment must be inflation or gravity, got {d:?}")
            })?);
    }
    if let Some(u) = &flags.input_units {
        wire.input_units = Some(
            serde_json::from_value(quoted(u))
                .with_context(|| format!("--input-units must be mm, cm, m or in, got {u:?}"))?,
        );
    }
    wire.triangles_target = flags.triangles_target.or(wire.triangles_target);
    wire.lattice_rotation_deg = flags.lattice_rotation_deg.or(wire.lattice_rotation_deg);
    wire.scale_ratio_max = flags.scale_ratio_max.or(wire.scale_ratio_max);
    wire.pre_open = flags.pre_open.or(wire.pre_open);
    Ok(wire)
}

/// Runs `f` with a monitor that draws a progress bar on a terminal or prints JSON lines.
fn with_progress<T>(json: bool, f: impl FnOnce(&solver::progress::Monitor) -> T) -> T {
    let bar = (!json && std::io::stderr().is_terminal()).then(|| {
        let bar = indicatif::ProgressBar::new(1000);
        bar.set_style(
            indicatif::ProgressStyle::with_template("{spinner} {msg:>12} [{bar:40}] {percent:>3}%")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        bar
    });
    let last_stage = Mutex::new(None);
    let callback = |p: &solver::progress::Progress| {
        if json {
            let Ok(mut last) = last_stage.lock() else {
                return;
            };
            // One line per stage change and per iteration report keeps the output bounded.
            if *last != Some(p.stage) || p.iteration.is_some_and(|i| i % 50 == 0) {
                *last = Some(p.stage);
                let line = serde_json::json!({"type": "progress", "stage": p.stage.name(), "fraction": p.fraction, "iteration": p.iteration, "residual": p.residual.filter(|r| r.is_finite())});
                println!("{line}");
            }
        } else if let Some(bar) = &bar {
            bar.set_message(p.stage.name());
            bar.set_position((p.fraction * 1000.0) as u64);
        }
    };
    let cancel = AtomicBool::new(false);
    let monitor = solver::progress::Monitor::new(&callback, &cancel);
    let result = f(&monitor);
    if let Some(bar) = bar {
        bar.finish_and_clear();
    }
    result
}

fn write_artifacts(dir: &Path, artifacts: &[solver::pipeline::Artifact]) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    for a in artifacts {
        let path = dir.join(a.name);
        std::fs::write(&path, &a.bytes)
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(())
}

fn report_error(json: bool, e: &solver::pipeline::DesignError) {
    if json {
        println!(
            "{}",
            serde_json::json!({"type": "error", "code": e.code(), "message": e.to_string()})
        );
    } else {
        eprintln!("auxetic: {} ({})", e, e.code());
    }
}

/// The exit status for a pipeline error: bad input and parameters are the user's to fix.
fn exit_for(e: &solver::pipeline::DesignError) -> Exit {
    use solver::pipeline::DesignError;
    match e {
        DesignError::Params(_) | DesignError::Input(_) => Exit::BadInput,
        DesignError::Infeasible(_) => Exit::Infeasible,
        _ => Exit::Failed,
    }
}

fn read_input(input: &Path) -> anyhow::Result<(Vec<u8>, Option<String>)> {
    let bytes = std::fs::read(input).with_context(|| format!("cannot read {}", input.display()))?;
    Ok((
        bytes,
        input.file_name().map(|n| n.to_string_lossy().into_owned()),
    ))
}

/// What the pipeline reads: the input file's bytes, its name, and the solver parameters.
type PipelineInput = (Vec<u8>, Option<String>, solver::params::DesignParams);

/// The pipeline's input, or `None` (after saying why on stderr, or as an `error` line with
/// `--json`) when the parameters are invalid.
fn pipeline_input(
    input: &Path,
    flags: &ParamFlags,
    faces_max: usize,
) -> anyhow::Result<Option<PipelineInput>> {
    let (bytes, name) = read_input(input)?;
    match server::params::solver_params(&wire_params(flags)?, faces_max) {
        Ok(params) => Ok(Some((bytes, name, params))),
        Err(e) => {
            // The same `error` line as a pipeline error, so `--json` readers see every refusal.
            if flags.json {
                println!(
                    "{}",
                    serde_json::json!({"type": "error", "code": "invalid_parameters", "field": e.field, "message": e.to_string()})
                );
            } else {
                eprintln!("auxetic: {e}");
            }
            Ok(None)
        }
    }
}

/// `auxetic analyze INPUT [--out DIR] [--json]`.
pub fn analyze(
    input: &Path,
    out: Option<&Path>,
    flags: &ParamFlags,
    faces_max: usize,
) -> anyhow::Result<Exit> {
    let Some((bytes, name, params)) = pipeline_input(input, flags, faces_max)? else {
        return Ok(Exit::BadInput);
    };
    let result = with_progress(flags.json, |m| {
        solver::pipeline::analyze(&bytes, name.as_deref(), &params, m)
    });
    match result {
        Ok(analysis) => {
            if let Some(dir) = out {
                write_artifacts(dir, &analysis.artifacts)?;
            }
            if flags.json {
                let report = &analysis.report;
                println!(
                    "{}",
                    serde_json::json!({"type": "result", "feasible": analysis.feasible, "analysis": report, "summary": analysis.summary})
                );
            } else {
                println!(
                    "{}",
                    if analysis.summary.is_empty() {
                        if analysis.feasible {
                            "feasible"
                        } else {
                            "infeasible"
                        }
                    } else {
                        &analysis.summary
                    }
                );
            }
            std::io::stdout().flush()?;
            Ok(if analysis.feasible {
                Exit::Ok
            } else {
                Exit::Infeasible
            })
        }
        Err(e) => {
            report_error(flags.json, &e);
            Ok(exit_for(&e))
        }
    }
}

/// `auxetic design INPUT --out DIR [--params FILE] [flags]`, or `--tube FILE` for INPUT.
pub fn design(
    input: &InputFile,
    out: &Path,
    flags: &ParamFlags,
    faces_max: usize,
) -> anyhow::Result<Exit> {
    let path = match input {
        InputFile::Mesh(p) | InputFile::Tube(p) => p,
    };
    let Some((bytes, name, params)) = pipeline_input(path, flags, faces_max)? else {
        return Ok(Exit::BadInput);
    };
    let source = match input {
        InputFile::Mesh(_) => solver::pipeline::Source::Mesh {
            bytes: &bytes,
            file_name: name.as_deref(),
        },
        InputFile::Tube(_) => solver::pipeline::Source::Tube(&bytes),
    };
    let result = with_progress(flags.json, |m| {
        solver::pipeline::design_source(source, &params, m)
    });
    match result {
        Ok(design) => {
            write_artifacts(out, &design.artifacts)?;
            let names: Vec<&str> = design.artifacts.iter().map(|a| a.name).collect();
            let v = &design.verification;
            if flags.json {
                println!(
                    "{}",
                    serde_json::json!({"type": "result", "out": out.display().to_string(), "artifacts": names,
                        "verified": v.verified, "warning": v.warning})
                );
            } else {
                eprintln!(
                    "auxetic: wrote {} artifacts to {}: {}",
                    names.len(),
                    out.display(),
                    names.join(", ")
                );
                if let Some(w) = &v.warning {
                    eprintln!("auxetic: {w}");
                }
                if let Some(w) =
                    solver::pipeline::refine::refinement_warning(&design.report.refinement)
                {
                    eprintln!("auxetic: {w}");
                }
            }
            Ok(Exit::Ok)
        }
        Err(e) => {
            // An infeasible surface still gets its analysis written, so the user sees where.
            if let solver::pipeline::DesignError::Infeasible(analysis) = &e {
                write_artifacts(out, &analysis.artifacts)?;
            }
            report_error(flags.json, &e);
            Ok(exit_for(&e))
        }
    }
}

/// `auxetic example NAME [--triangulation clean|cad] [-o FILE]` and `auxetic example --list`.
/// An unknown name is bad input (exit 2) and lists the names.
pub fn example(
    name: Option<&str>,
    list: bool,
    triangulation: &str,
    out: Option<&Path>,
) -> anyhow::Result<Exit> {
    use solver::corpus::{Triangulation, surfaces};
    if list {
        let mut stdout = std::io::stdout().lock();
        for s in surfaces() {
            writeln!(
                stdout,
                "{:<22} {} [{}; {}]",
                s.name,
                s.description,
                s.deployment.name(),
                s.verdict.name()
            )?;
        }
        return Ok(Exit::Ok);
    }
    let kind = match triangulation {
        "cad" => Triangulation::CadLike,
        _ => Triangulation::Clean,
    };
    let Some(surface) = name.and_then(solver::corpus::surface) else {
        let names: Vec<&str> = surfaces().iter().map(|s| s.name).collect();
        eprintln!(
            "auxetic: no corpus surface is called `{}`; the corpus has {}",
            name.unwrap_or_default(),
            names.join(", ")
        );
        return Ok(Exit::BadInput);
    };
    let bytes = surface.obj_bytes(kind);
    match out {
        Some(path) => std::fs::write(path, &bytes)
            .with_context(|| format!("cannot write {}", path.display()))?,
        None => {
            let mut stdout = std::io::stdout().lock();
            stdout.write_all(&bytes)?;
            stdout.flush()?;
        }
    }
    Ok(Exit::Ok)
}
