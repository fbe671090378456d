//! Design parameters as sent over the wire: every field optional, defaults documented.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// How the linkage is pushed to maximal expansion.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Deployment {
    Inflation,
    Gravity,
}

/// How the rims of a tube develop in the flat pattern.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum TubeEnds {
    /// The first rim keeps its length; the second follows from the conformal map.
    KeepLength,
    /// Both rims develop straight: a near rectangle for a straight tube.
    Straight,
}

/// Which side of the input surface is the outward (inflated) side.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Orientation {
    /// The side with positive total mean curvature.
    Auto,
    /// The face orientation as given in the file.
    AsGiven,
    /// The opposite of the file's face orientation.
    Flipped,
}

/// Length unit of the input coordinates.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
pub enum InputUnits {
    #[serde(rename = "mm")]
    Millimetres,
    #[serde(rename = "cm")]
    Centimetres,
    #[serde(rename = "m")]
    Metres,
    #[serde(rename = "in")]
    Inches,
}

/// How the rigid triangles are joined in the fabricated sheet.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum JointStyle {
    /// One sheet; openings cut out, material bridges at the hinges.
    Bridge,
    /// Separate triangles with holes for rings or pins.
    Ring,
}

/// Feasibility repair (mean-curvature flow where H <= 0).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct RepairParams {
    #[schema(default = true)]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub enabled: Option<bool>,
    /// Lower bound on mean curvature after repair, relative to 1 / bbox diagonal; 0 to 10.
    #[schema(default = 0.05, minimum = 0.0, maximum = 10.0)]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub epsilon: Option<f64>,
    #[schema(default = 200, minimum = 1, maximum = 100000)]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub iterations_max: Option<u64>,
}

/// Iteration caps, tolerance and weights of the optimisation stages.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SolverParams {
    #[schema(default = 600, minimum = 1, maximum = 100000)]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub iterations_max_3d: Option<u64>,
    #[schema(default = 600, minimum = 1, maximum = 100000)]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub iterations_max_2d: Option<u64>,
    /// Newton steps of the deployment check, a safety net (a check normally reaches equilibrium in tens); 0 skips it, and the design is then reported unverified.
    #[schema(default = 400, minimum = 0, maximum = 100000)]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub iterations_max_simulation: Option<u64>,
    /// Rounds of refinement when the check finds a stable equilibrium off the design: the target is moved towards that equilibrium and designed again until the check holds (report.json `refinement` says how far the delivered surface moved); 0 delivers the first design as it is.
    #[schema(default = 6, minimum = 0, maximum = 20)]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub refine_rounds_max: Option<u64>,
    /// Stop when the relative change of positions per iteration falls below this; 0 < t < 1.
    #[schema(default = 1e-7, exclusive_minimum = 0.0, exclusive_maximum = 1.0)]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tolerance: Option<f64>,
    #[schema(default = 100.0)]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weight_expand: Option<f64>,
    #[schema(default = 100.0)]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weight_equilateral: Option<f64>,
    #[schema(default = 1.0)]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weight_surface: Option<f64>,
}

/// Stroke colour per fabrication operation, as `#rrggbb`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct OperationColours {
    #[schema(default = "#ff0000")]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cut: Option<String>,
    #[schema(default = "#0000ff")]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub score: Option<String>,
    #[schema(default = "#000000")]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub engrave: Option<String>,
}

/// Fabrication output settings.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct FabricationParams {
    #[schema(default = "bridge")]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub joint: Option<JointStyle>,
    /// Bridge joints: width of the material bridge at every hinge, from cut to cut through the
    /// hinge; ring joints: the material left round every hole and between parts. At least 3
    /// kerfs. When omitted it is chosen from the triangle sizes so that it fits every hinge
    /// (0.15 of the smallest triangle side for bridges, 0.08 for rings, less where an opening
    /// is tight); `report.json` `fabrication.hinge_width_mm` gives the value and why. A given
    /// value that does not fit fails the job naming the tightest triangle and the largest value
    /// that fits.
    #[schema(minimum = 0.0001, maximum = 100.0)]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hinge_width_mm: Option<f64>,
    /// Width the cutter removes; cut paths are offset by half of it. When omitted it is chosen
    /// from the triangle sizes: 0.1 mm (a CO2 laser) unless the smallest triangle side is below
    /// 2.5 mm, then 1/25 of that side (a fibre laser's kerf at stent scale), and less where the
    /// openings are too narrow; `report.json` `fabrication.kerf_mm` gives the value and why.
    #[schema(minimum = 0.0, maximum = 10.0)]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kerf_mm: Option<f64>,
    /// Ring joints only: diameter of the ring or pin holes. When omitted it is chosen as 0.8 of
    /// the largest hole the smallest triangle holds with the margin; `report.json`
    /// `fabrication.hole_diameter_mm` gives the value and why.
    #[schema(minimum = 0.0001, maximum = 100.0)]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hole_diameter_mm: Option<f64>,
    /// Usable sheet size as [width, height], each 1 to 100000.
    #[schema(default = json!([1000.0, 600.0]))]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sheet_size_mm: Option<[f64; 2]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub colours: Option<OperationColours>,
    #[schema(default = true)]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub engrave_labels: Option<bool>,
}

/// Everything that shapes one design run. Every field is optional; omitted fields take the
/// documented default. Unknown fields and out-of-range values are rejected naming the field.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct DesignParams {
    #[schema(default = "inflation")]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub deployment: Option<Deployment>,
    #[schema(default = "auto")]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub orientation: Option<Orientation>,
    /// Number of rigid linkage triangles wanted (resolution). The largest value is the
    /// server's limit (`--triangles-max`), which the served document states as `maximum`.
    #[schema(default = 2000, minimum = 8)]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub triangles_target: Option<u64>,
    #[schema(default = 0.0, minimum = -360.0, maximum = 360.0)]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lattice_rotation_deg: Option<f64>,
    #[schema(default = "mm")]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub input_units: Option<InputUnits>,
    /// Extra factor applied after the unit conversion. One coordinate unit (input_units times
    /// scale) must stand for 0.001 mm to 1e6 mm (a kilometre): with mm, scale 0.001 to 1e6;
    /// with m, 1e-6 to 1000.
    #[schema(default = 1.0, minimum = 1e-6, maximum = 1e6)]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale: Option<f64>,
    /// Largest admissible exp(max u - min u); greater than 1 and less than 2.
    #[schema(default = 1.8, exclusive_minimum = 1.0, exclusive_maximum = 2.0)]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale_ratio_max: Option<f64>,
    /// Remesh the input isotropically (edges of about the size that gives four faces per
    /// linkage triangle, at least 8000 and at most 160000 faces, at most twice the input's; the
    /// outline kept) before it is
    /// analysed, so that the design depends on the surface, not on its triangulation.
    /// Disks only (a tube keeps its triangles). `report.json` `remesh` says what was done.
    #[schema(default = true)]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub remesh: Option<bool>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub repair: Option<RepairParams>,
    /// 0: as closed as the largest triangles allow; 1: as open as the smallest allow.
    #[schema(default = 0.5, minimum = 0.0, maximum = 1.0)]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pre_open: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub solver: Option<SolverParams>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fabrication: Option<FabricationParams>,
    /// Tubes only: how the rims develop in the flat pattern (a `tube` part's own `ends` wins).
    #[schema(default = "keep_length")]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tube_ends: Option<TubeEnds>,
    /// Disks and closed surfaces: cone singularities, a list, or `"auto"`. Each listed cone
    /// snaps to the interior vertex nearest to its position (`report.json` `cones` says
    /// which); a cone nearest to the boundary, or two on one vertex, are refused. A disk takes
    /// at most four: a 300 degree cone at the pole brings a hemisphere's scale ratio from 2 to
    /// 1.5, and `"auto"` places 300 degree cones where the scale is smallest, one at a time
    /// while each lowers the ratio, until it is within `scale_ratio_max` or four are placed;
    /// none if the surface is feasible without. A closed surface takes at most twelve, whose
    /// defects (360 minus the angle) must sum to 720 degrees; without a list (or with
    /// `"auto"`) it gets twelve automatic 300 degree cones. Tubes take none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cones: Option<Cones>,
}

/// The cones of a disk or closed surface: listed, or placed automatically.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(untagged)]
pub enum Cones {
    /// Cones placed by the user: at most four on a disk, twelve on a closed surface.
    Listed(Vec<Cone>),
    /// `"auto"`.
    Automatic(AutomaticCones),
}

/// The word `auto`: cones placed by the solver.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum AutomaticCones {
    Auto,
}

/// A cone singularity: where, and the flat angle around it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Cone {
    /// A point on or near the surface, in millimetres (after `input_units` and `scale`).
    #[schema(min_items = 3, max_items = 3)]
    pub position_mm: Vec<f64>,
    /// The flat angle around the cone: 300 opens a pentagon, 240 a square (whose scale grows
    /// fast near it, so it fits only coarse lattices). At 180 and below the opening would be a
    /// rigid triangle that locks the linkage.
    #[schema(minimum = 240.0, maximum = 300.0, multiple_of = 60.0)]
    pub angle_deg: f64,
}
