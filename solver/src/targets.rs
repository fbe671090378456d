//! The product's quality targets in one place: the limits a design is measured against and warned about.
//!
//! Each figure is relative (to the mean edge length or the bounding-box diagonal, as its
//! name's figure is defined in `linkage::quality` and `simulation`), so the targets hold at
//! every scale. The stages aim below them (usually at half) so that a design meets them with
//! a margin; `report.json` warns when a figure misses its target.

/// Largest relative deviation of a deployed triangle from equilateral: DESIGN.md section 2
/// step 7, "triangles equilateral within 0.5%".
pub const EQUILATERAL_ERROR_MAX: f64 = 0.005;

/// Largest co-circularity error of a deployed opening, relative to the mean edge length:
/// DESIGN.md section 2 step 7, "openings co-circular within 0.2% of edge length".
pub const COCIRCULARITY_ERROR_MAX: f64 = 0.002;

/// Largest distance of a deployed vertex to the target surface, relative to the bounding-box
/// diagonal: DESIGN.md section 2 step 7, "vertices within 0.05% of the bbox diagonal".
pub const SURFACE_DISTANCE_MAX: f64 = 0.0005;

/// Largest relative difference between rest and deployed edge lengths: DESIGN.md section 2
/// step 8, "rest and deployed edge lengths equal within 0.05%".
pub const REST_EDGE_ERROR_MAX: f64 = 0.0005;

/// Largest distance of the simulated equilibrium to the optimised deployed state, relative to
/// the bounding-box diagonal: DESIGN.md section 5, "within 0.001" (the paper's worst case is
/// 0.0018).
pub const DEVIATION_MAX: f64 = 1e-3;

/// The deviation a refinement aims at once it moves the target (`pipeline::refine`): half the
/// limit, so that a refined design's proof does not rest on the last few percent of the check's
/// own accuracy (it agreed with an independent solve to about 10% on the dimple, issue 10).
/// A first design that meets `DEVIATION_MAX` is not refined.
pub const REFINED_DEVIATION_MAX: f64 = 0.5 * DEVIATION_MAX;

/// Largest ratio (or inverse ratio) of a deployed triangle's side to the side the conformal
/// map gives it (`linkage::sizes`): issue 9, "within a few percent of 1". The linkage's
/// expansion range is spent on the conformal scale ratio, so a deployed state that strays
/// further leaves the rest state less room than the analysis promised.
pub const SIZE_RATIO_MAX: f64 = 1.05;
