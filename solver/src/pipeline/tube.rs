//! The `tube` section of a tube design's `report.json`: the figures a stent engineer needs to decide whether the stent can be delivered and deployed.

use crate::analysis::annulus::PeriodicFlattening;
use crate::export::Pattern;
use crate::export::tube_pattern::SeamJoints;
use crate::input::tube::TubeSurface;
use crate::linkage::Linkage;
use crate::linkage::design::{LinkageDesign, PeriodicFigures};
use crate::linkage::lift::{FlatLocator, lifted_point};
use crate::report::{CentrelineSection, FlatSheetSection, TubeSection, finite};
use glam::{DVec2, DVec3};
use std::f64::consts::PI;

/// Rows of the flat strip whose loops around the tube are measured for the deployed diameter,
/// and points per loop.
const DIAMETER_ROWS: usize = 64;
const DIAMETER_SAMPLES: usize = 256;

/// The deployed tube's circumference along flat rows of the strip, as diameters (circumference
/// over pi), smallest and largest. Each row is a horizontal line across one period of the
/// strip, sampled evenly and lifted to the target; rows that leave the strip anywhere (near a
/// rim that does not develop straight) are skipped.
pub fn deployed_diameter_range_mm(strip: &PeriodicFlattening) -> Option<[f64; 2]> {
    let locator = FlatLocator::new(&strip.cut_mesh, &strip.positions).ok()?;
    let period = strip.period;
    let (lo, hi) = strip.positions.iter().fold(
        (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY)),
        |(lo, hi), p| (lo.min(*p), hi.max(*p)),
    );
    let mut range: Option<[f64; 2]> = None;
    for row in 0..DIAMETER_ROWS {
        let y = lo.y + (hi.y - lo.y) * (row as f64 + 0.5) / DIAMETER_ROWS as f64;
        let lifted: Option<Vec<DVec3>> = (0..DIAMETER_SAMPLES)
            .map(|k| {
                let p = DVec2::new(lo.x, y) + period * (k as f64 / DIAMETER_SAMPLES as f64);
                // The strip is one period wide, but its cut is not straight: a point left of
                // it lies one period to the right.
                [0.0, 1.0, -1.0]
                    .into_iter()
                    .find_map(|m| locator.locate(p + period * m))
                    .map(|loc| lifted_point(&strip.cut_mesh, &loc))
            })
            .collect();
        let Some(points) = lifted else { continue };
        let circumference: f64 = (0..points.len())
            .map(|k| (points[(k + 1) % points.len()] - points[k]).length())
            .sum();
        let d = circumference / PI;
        range = Some(range.map_or([d, d], |[a, b]| [a.min(d), b.max(d)]));
    }
    range
}

/// Each triangle's local expansion from the rest state to the deployed state: twice its side
/// (the lattice spacing of fully opened triangles) over the rest spacing H.
fn expansion_range(linkage: &Linkage, rest_spacing: f64) -> [f64; 2] {
    linkage
        .triangles
        .iter()
        .map(|t| {
            let p = t.map(|v| linkage.vertices_deployed[v]);
            let side =
                ((p[1] - p[0]).length() + (p[2] - p[1]).length() + (p[0] - p[2]).length()) / 3.0;
            2.0 * side / rest_spacing
        })
        .fold([f64::INFINITY, f64::NEG_INFINITY], |[a, b], x| {
            [a.min(x), b.max(x)]
        })
}

/// Why the triangle count is not `triangles_target`: the period around the tube must be a
/// lattice vector, which fixes the spacing to a whole number of cells around.
fn count_note(p: &PeriodicFigures, triangles: usize, triangles_target: usize) -> String {
    let c = p.chirality;
    let change = 100.0 * (triangles as f64 / triangles_target.max(1) as f64 - 1.0);
    format!(
        "the period around the tube ({:.4} mm flat) must be the lattice vector ({}, {}), so the \
         lattice spacing is the period over sqrt(a^2 + ab + b^2) = {:.4} mm instead of the \
         {:.4} mm that `triangles_target` asks for, and the lattice has whole rows along the \
         axis; that gives {triangles} triangles instead of {triangles_target} ({change:+.1}%)",
        p.period_flat.length(),
        c.a,
        c.b,
        p.spacing_flat,
        p.spacing_target_flat,
    )
}

/// The `tube` section: chirality and period, the rolled tube (the rest state rolled up) and
/// the deployed one, the least and largest local expansion between them, the seams, why the
/// triangle count differs from the target, and for a tube file the centreline it came from;
/// `None` for a design that is not a tube.
pub fn tube_section(
    strip: &PeriodicFlattening,
    design: &LinkageDesign,
    triangles_target: usize,
    centreline: Option<&TubeSurface>,
    flat_sheet: Option<FlatSheetSection>,
) -> Option<TubeSection> {
    let p = design.periodic.as_ref()?;
    let linkage = &design.linkage;
    let period_rest = p.period_rest.length();
    let rolled_diameter = period_rest / PI;
    let (y_lo, y_hi) = linkage
        .vertices_rest
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v.y), hi.max(v.y))
        });
    let deployed = deployed_diameter_range_mm(strip);
    let [expansion_min, expansion_max] = expansion_range(linkage, design.quality.rest_spacing);
    let triangles = linkage.triangles.len();
    Some(TubeSection {
        chirality: [p.chirality.a, p.chirality.b],
        ends: strip.ends,
        period_mm: period_rest,
        period_flat_mm: p.period_flat.length(),
        lattice_spacing_flat_mm: p.spacing_flat,
        lattice_spacing_target_flat_mm: p.spacing_target_flat,
        rolled_diameter_mm: rolled_diameter,
        rolled_length_mm: y_hi - y_lo,
        deployed_diameter_min_mm: deployed.map(|d| d[0]),
        deployed_diameter_max_mm: deployed.map(|d| d[1]),
        diameter_expansion_min: deployed.map(|d| d[0] / rolled_diameter),
        diameter_expansion_max: deployed.map(|d| d[1] / rolled_diameter),
        expansion_ratio_min: expansion_min,
        expansion_ratio_max: expansion_max,
        seams: linkage.seams.len(),
        seam_gap_deployed_max_mm: p.seam_gap_deployed_max,
        seam_gap_rest_max_mm: p.seam_gap_rest_max,
        triangles_target,
        triangles,
        triangle_count: count_note(p, triangles, triangles_target),
        flat_sheet,
        // A straight centreline bends nowhere: its smallest bend radius is infinite, `null`.
        centreline: centreline.map(|t| CentrelineSection {
            length_mm: t.figures.length_mm,
            radius_min_mm: t.figures.radius_min_mm,
            radius_max_mm: t.figures.radius_max_mm,
            bend_radius_min_mm: finite(t.figures.bend_radius_min_mm),
            bend_radii_min: finite(t.figures.bend_radii_min),
            radius_slope_max: t.figures.radius_slope_max,
            scale_ratio_estimate: t.figures.scale_ratio_estimate,
            segments_around: t.resolution.segments_around,
            rings: t.resolution.bands + 1,
        }),
    })
}

/// The figures of the flat-sheet variant (`pattern_flat.svg`).
pub fn flat_sheet_section(flat: &Pattern, joints: SeamJoints) -> FlatSheetSection {
    FlatSheetSection {
        seam_pairs_tagged: joints.pairs,
        joint_hole_diameter_mm: joints.hole_diameter_mm,
        joint_holes: flat.holes.len(),
        width_mm: flat.width_mm,
        height_mm: flat.height_mm,
    }
}
