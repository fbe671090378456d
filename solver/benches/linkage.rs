//! Per-stage wall time and peak memory of the whole design pipeline on a generated dome at 2k, 8k, 32k and 100k linkage triangles (run with RAYON_NUM_THREADS=1 for one core).
//!
//! `cargo bench -p solver --bench linkage -- 8000` runs only the sizes given.
//!
//! Peak memory is the peak resident set size (`VmHWM` of /proc/self/status) of a child
//! process that runs one size, reset at the start of every stage through
//! /proc/self/clear_refs. A counting global allocator would give live heap bytes instead,
//! but the workspace forbids unsafe code and `GlobalAlloc` needs it; the resident set is
//! also what the machine actually has to provide. One child per size keeps the memory that
//! the allocator retains from a larger run out of the next one. A stage's figure is the
//! peak while it ran, so it includes whatever earlier stages still hold.
//!
//! Stages are delimited by the pipeline's own progress reports: a stage runs from the end
//! of the previous one (its report at fraction 1, or the first report of another stage) to
//! its own end, so set-up work before a stage's first report is counted in that stage.

use serde_json::Value;
use solver::corpus;
use solver::input::formats::obj_bytes;
use solver::params::DesignParams;
use solver::pipeline::design;
use solver::progress::{Monitor, Progress, Stage};
use std::f64::consts::PI;
use std::process::Command;
use std::sync::Mutex;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

/// Environment variable that makes the bench binary run one size and print its rows.
const CHILD: &str = "LINKAGE_BENCH_SIZE";

fn main() {
    if let Some(n) = std::env::var(CHILD).ok().and_then(|v| v.parse().ok()) {
        run_one_size(n);
        return;
    }
    let mut sizes: Vec<usize> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    if sizes.is_empty() {
        sizes = vec![2000, 8000, 32000, 100_000];
    }
    let Ok(exe) = std::env::current_exe() else {
        eprintln!("cannot find the bench binary to run each size in its own process");
        return;
    };
    println!(
        "threads: {} (RAYON_NUM_THREADS={})",
        rayon::current_num_threads(),
        std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| "unset".into())
    );
    println!(
        "{:>8} {:>12} {:>9} {:>10}",
        "target", "stage", "wall_s", "peak_MiB"
    );
    let mut summaries = Vec::new();
    for n in sizes {
        match Command::new(&exe).env(CHILD, n.to_string()).output() {
            Ok(out) => {
                for line in String::from_utf8_lossy(&out.stdout).lines() {
                    match line.strip_prefix("summary ") {
                        Some(s) => summaries.push(s.to_string()),
                        None => println!("{line}"),
                    }
                }
                if !out.status.success() {
                    println!(
                        "{n:>8} failed: {}",
                        String::from_utf8_lossy(&out.stderr).trim()
                    );
                }
            }
            Err(e) => println!("{n:>8} could not start: {e}"),
        }
    }
    println!();
    println!(
        "{:>8} {:>9} {:>8} {:>11} {:>6} {:>6} {:>8} {:>8} {:>9} {:>9} {:>9} {:>9} {:>9} {:>6} {:>8} {:>6} {:>6} {:>9} {:>9} {:>9}",
        "target",
        "triangles",
        "total_s",
        "3d+2d_s",
        "it_3d",
        "it_2d",
        "peak_MiB",
        "equi",
        "cocirc",
        "surface",
        "coverage",
        "rest_edge",
        "overlaps",
        "steps",
        "sim_s",
        "equil",
        "stable",
        "resid",
        "sim_dev",
        "sim_dist"
    );
    for s in summaries {
        println!("{s}");
    }
}

/// Time and peak resident memory of each stage, from the progress reports.
struct StageClock {
    open: Option<Stage>,
    window_start: Instant,
    /// (stage, seconds, peak KiB) in the order the stages ended.
    rows: Vec<(Stage, f64, u64)>,
}

impl StageClock {
    fn on_progress(&mut self, p: &Progress) {
        if self.open != Some(p.stage) {
            if let Some(open) = self.open {
                self.close(open);
            }
            self.open = Some(p.stage);
        }
        if p.fraction >= 1.0 {
            self.close(p.stage);
            self.open = None;
        }
    }

    fn close(&mut self, stage: Stage) {
        let seconds = self.window_start.elapsed().as_secs_f64();
        let peak = peak_resident_kib();
        match self.rows.iter_mut().find(|r| r.0 == stage) {
            Some(row) => {
                row.1 += seconds;
                row.2 = row.2.max(peak);
            }
            None => self.rows.push((stage, seconds, peak)),
        }
        reset_peak_resident();
        self.window_start = Instant::now();
    }
}

/// `VmHWM` of this process in KiB (0 where /proc is unavailable).
fn peak_resident_kib() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("VmHWM:"))
                .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        })
        .unwrap_or(0)
}

/// Makes the peak resident set the current one (Linux 4.0 and later).
fn reset_peak_resident() {
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

fn run_one_size(n: usize) {
    // A 60 degree spherical cap (scale ratio 4/3, well inside the limit) of radius 100 mm at
    // 2k triangles, growing with the triangle count so the triangles keep one size (about
    // 4.5 mm) that the default joints and kerf can cut; a smaller cap at 100k triangles
    // would fail in fabrication output, not in the solver.
    let radius = 100.0 * (n as f64 / 2000.0).sqrt().max(1.0);
    let mesh = corpus::sphere_cap(radius, PI / 3.0, 60);
    let input = obj_bytes(&mesh.positions, &mesh.faces);
    drop(mesh);
    let mut params = DesignParams {
        triangles_target: n,
        ..DesignParams::default()
    };
    // The pattern of the largest cap is about a metre across; one sheet that holds it keeps
    // sheet packing out of the measurement.
    params.fabrication.sheet_size_mm = [4000.0, 4000.0];
    reset_peak_resident();
    let start = Instant::now();
    let clock = Mutex::new(StageClock {
        open: None,
        window_start: start,
        rows: Vec::new(),
    });
    let callback = |p: &Progress| {
        if let Ok(mut c) = clock.lock() {
            c.on_progress(p);
        }
    };
    let cancel = AtomicBool::new(false);
    let result = design(
        &input,
        Some("dome.obj"),
        &params,
        &Monitor::new(&callback, &cancel),
    );
    let total = start.elapsed().as_secs_f64();
    let mut clock = clock.into_inner().unwrap_or_else(|e| e.into_inner());
    if let Some(open) = clock.open.take() {
        clock.close(open);
    }
    let mut peak_all = 0;
    for (stage, seconds, peak) in &clock.rows {
        peak_all = peak_all.max(*peak);
        println!(
            "{:>8} {:>12} {:>9.3} {:>10.1}",
            n,
            stage.name(),
            seconds,
            *peak as f64 / 1024.0
        );
    }
    let design = match result {
        Ok(d) => d,
        Err(e) => {
            eprintln!("{e}");
            std::process::exit(1);
        }
    };
    // The report as JSON, so that a figure the run did not produce (a skipped simulation's)
    // prints as "-" or "null" like the file has it.
    let report = serde_json::to_value(&design.report).unwrap_or(Value::Null);
    let q = &report["quality"];
    let t = &report["timings_s"];
    let sim = &report["simulation"];
    let f = |v: &Value| v.as_f64().unwrap_or(f64::NAN);
    let u = |v: &Value| v.as_u64().map_or("-".to_string(), |n| n.to_string());
    println!(
        "summary {:>8} {:>9} {:>8.2} {:>11.3} {:>6} {:>6} {:>8.1} {:>8.2e} {:>9.2e} {:>9.2e} {:>9.2} {:>9.2e} {:>9} {:>6} {:>8.2} {:>6} {:>6} {:>9.2e} {:>9.2e} {:>9.2e}",
        n,
        u(&q["triangles"]),
        total,
        f(&t["optimize_3d"]) + f(&t["optimize_2d"]),
        u(&q["iterations_3d"]),
        u(&q["iterations_2d"]),
        peak_all as f64 / 1024.0,
        f(&q["equilateral_error"]),
        f(&q["cocircularity_error"]),
        f(&q["surface_distance"]),
        f(&q["coverage_spacings"]),
        f(&q["rest_edge_error"]),
        u(&q["overlapping_pairs"]),
        u(&sim["steps"]),
        f(&t["simulate"]),
        sim["converged"],
        sim["stability"]["stable"],
        f(&sim["residual_relative"]),
        f(&sim["deviation_max"]),
        f(&sim["target_distance_max"])
    );
}
