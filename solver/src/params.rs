//! Design parameters of one run, their defaults and their admissible ranges.

use crate::input::tube::TubeEnds;

/// How the linkage is pushed to maximal expansion.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Deployment {
    #[default]
    Inflation,
    Gravity,
}

impl Deployment {
    pub fn name(self) -> &'static str {
        match self {
            Deployment::Inflation => "inflation",
            Deployment::Gravity => "gravity",
        }
    }
}

/// Which side of the input surface is the outward (inflated) side.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum OrientationChoice {
    /// The side with positive total mean curvature.
    #[default]
    Auto,
    /// The face orientation as given in the file.
    AsGiven,
    /// The opposite of the file's face orientation.
    Flipped,
}

/// Length unit of the input coordinates.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum InputUnits {
    #[default]
    Millimetres,
    Centimetres,
    Metres,
    Inches,
}

impl InputUnits {
    /// The unit's name as the parameters spell it.
    pub fn name(self) -> &'static str {
        match self {
            InputUnits::Millimetres => "mm",
            InputUnits::Centimetres => "cm",
            InputUnits::Metres => "m",
            InputUnits::Inches => "in",
        }
    }

    pub fn millimetres_per_unit(self) -> f64 {
        match self {
            InputUnits::Millimetres => 1.0,
            InputUnits::Centimetres => 10.0,
            InputUnits::Metres => 1000.0,
            InputUnits::Inches => 25.4,
        }
    }
}

/// How the rigid triangles are joined in the fabricated sheet.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum JointStyle {
    /// One sheet; openings are cut out, leaving material bridges at the hinges.
    #[default]
    Bridge,
    /// Separate triangles with holes for rings or pins near the hinge corners.
    Ring,
}

#[derive(Clone, Debug, PartialEq)]
pub struct RepairParams {
    pub enabled: bool,
    /// Lower bound on mean curvature after repair, relative to 1 / bbox diagonal.
    pub epsilon: f64,
    pub iterations_max: usize,
}

impl Default for RepairParams {
    fn default() -> Self {
        Self {
            enabled: true,
            epsilon: 0.05,
            iterations_max: 200,
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct SolverParams {
    pub iterations_max_3d: usize,
    pub iterations_max_2d: usize,
    /// Newton steps of the deployment check, a safety net (it normally reaches equilibrium
    /// in tens); 0 skips it, and the design is then reported unverified.
    pub iterations_max_simulation: usize,
    /// Rounds of refinement after a check that finds a stable equilibrium off the design: the
    /// target is moved towards that equilibrium and designed again, until the check holds
    /// (`pipeline::refine`); 0 delivers the first design as it is.
    pub refine_rounds_max: usize,
    /// Stop when the relative change of positions per iteration falls below this.
    pub tolerance: f64,
    /// Weights of equation 2 of the paper: co-circular openings, equilateral triangles, closeness to the surface.
    pub weight_expand: f64,
    pub weight_equilateral: f64,
    pub weight_surface: f64,
}

impl Default for SolverParams {
    fn default() -> Self {
        Self {
            iterations_max_3d: 600,
            iterations_max_2d: 600,
            iterations_max_simulation: 400,
            refine_rounds_max: 6,
            tolerance: 1e-7,
            weight_expand: 100.0,
            weight_equilateral: 100.0,
            weight_surface: 1.0,
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct OperationColours {
    pub cut: String,
    pub score: String,
    pub engrave: String,
}

impl Default for OperationColours {
    fn default() -> Self {
        Self {
            cut: "#ff0000".into(),
            score: "#0000ff".into(),
            engrave: "#000000".into(),
        }
    }
}

/// Fabrication settings. The three sizes are optional: `None` lets the pattern choose a value
/// that fits the design's triangles (`export::pattern::fabrication_settings`), and `report.json`
/// says which value it chose and why.
#[derive(Clone, Debug, PartialEq)]
pub struct FabricationParams {
    pub joint: JointStyle,
    /// Bridge joints: width of the material bridge at every hinge, measured through the hinge
    /// from cut to cut. Ring joints: the material left around every hole and between parts.
    pub hinge_width_mm: Option<f64>,
    /// Width of the material the cutter removes; every cut path is offset by half of it.
    pub kerf_mm: Option<f64>,
    /// Ring joints only: diameter of the holes for the rings or pins.
    pub hole_diameter_mm: Option<f64>,
    /// Usable sheet size as [width, height].
    pub sheet_size_mm: [f64; 2],
    pub colours: OperationColours,
    pub engrave_labels: bool,
}

impl Default for FabricationParams {
    fn default() -> Self {
        Self {
            joint: JointStyle::Bridge,
            hinge_width_mm: None,
            kerf_mm: None,
            hole_diameter_mm: None,
            sheet_size_mm: [1000.0, 600.0],
            colours: OperationColours::default(),
            engrave_labels: true,
        }
    }
}

/// Everything that shapes one design run. `Default` gives the documented defaults.
#[derive(Clone, Debug, PartialEq)]
pub struct DesignParams {
    pub deployment: Deployment,
    pub orientation: OrientationChoice,
    /// Number of rigid linkage triangles wanted.
    pub triangles_target: usize,
    pub lattice_rotation_deg: f64,
    pub input_units: InputUnits,
    /// Extra factor applied after the unit conversion.
    pub scale: f64,
    /// Largest admissible exp(max u - min u); the mechanism's hard limit is 2.
    pub scale_ratio_max: f64,
    /// Remesh the input isotropically at a resolution tied to the lattice before anything
    /// else reads it (`analysis::remesh`), so that the design does not depend on how the input
    /// was triangulated; off, every stage works on the input's own triangles. Disks only: a
    /// tube keeps its triangles.
    pub remesh: bool,
    pub repair: RepairParams,
    /// 0: as closed as the largest triangles allow; 1: as open as the smallest allow.
    pub pre_open: f64,
    pub solver: SolverParams,
    pub fabrication: FabricationParams,
    /// Largest input mesh accepted, in faces.
    pub faces_max: usize,
    /// How the rims of a tube develop in the flat pattern (a tube file's `ends` wins).
    pub tube_ends: TubeEnds,
    /// Cone singularities the user places on a disk (`analysis::cones`); empty for none.
    pub cones: Vec<ConeSpec>,
    /// Place cones automatically where the scale ratio needs them (`cones` must be empty).
    pub cones_auto: bool,
}

/// A cone singularity asked for by the user: a point near the surface, snapped to the nearest
/// interior vertex, and the flat angle around it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ConeSpec {
    pub position_mm: [f64; 3],
    /// The total flat angle around the cone: 300 degrees opens a pentagon, 240 a square.
    pub angle_deg: f64,
}

/// Flat angles a cone may have: multiples of 60 degrees (so the lattice maps onto itself
/// across the cut) in [240, 360). At 180 degrees and below the opening at the cone is a
/// triangle of three rigid sides, which can never change shape and locks the linkage.
pub const CONE_ANGLES_DEG: [f64; 2] = [240.0, 300.0];
/// Most cones on one disk: one or two are made lattice nodes exactly by choosing the
/// lattice's origin, rotation and spacing; the others are snapped to their nearest nodes
/// (`linkage::snap`), which bends the map near them.
pub const CONES_MAX: usize = 4;
/// Most cones on a closed surface: their defects sum to 720 degrees, so twelve 300 degree
/// cones, or six 240 degree ones, or a mix.
pub const CONES_MAX_CLOSED: usize = 12;

impl Default for DesignParams {
    fn default() -> Self {
        Self {
            deployment: Deployment::Inflation,
            orientation: OrientationChoice::Auto,
            triangles_target: 2000,
            lattice_rotation_deg: 0.0,
            input_units: InputUnits::Millimetres,
            scale: 1.0,
            scale_ratio_max: 1.8,
            remesh: true,
            repair: RepairParams::default(),
            pre_open: 0.5,
            solver: SolverParams::default(),
            fabrication: FabricationParams::default(),
            faces_max: 1_000_000,
            tube_ends: TubeEnds::KeepLength,
            cones: Vec::new(),
            cones_auto: false,
        }
    }
}

/// A parameter outside its admissible range; `field` is the dotted JSON path.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("parameter `{field}` {reason}")]
pub struct ParamError {
    pub field: &'static str,
    pub reason: String,
}

impl ParamError {
    /// Stable snake_case code for the API and the command line's JSON output.
    pub fn code(&self) -> &'static str {
        "invalid_parameters"
    }
}

fn require(
    ok: bool,
    field: &'static str,
    reason: impl FnOnce() -> String,
) -> Result<(), ParamError> {
    if ok {
        Ok(())
    } else {
        Err(ParamError {
            field,
            reason: reason(),
        })
    }
}

fn finite_in(value: f64, lo: f64, hi: f64, field: &'static str) -> Result<(), ParamError> {
    require(
        value.is_finite() && value >= lo && value <= hi,
        field,
        || format!("must be a number between {lo} and {hi}, got {value}"),
    )
}

/// Limits shared by the command line and the API.
pub const TRIANGLES_TARGET_MIN: usize = 8;
pub const TRIANGLES_TARGET_MAX: usize = 1_000_000;
/// Most refinement rounds a design may ask for; each costs a design and a check.
pub const REFINE_ROUNDS_LIMIT: usize = 20;

/// Smallest length one input coordinate unit may stand for (`input_units` times `scale`): a
/// micrometre. Below it every fabricated feature is far under the hinge width, and at extremes
/// like 1e-300 the areas underflow and the factorisations fail.
pub const MILLIMETRES_PER_UNIT_MIN: f64 = 1e-3;
/// Largest length one input coordinate unit may stand for: a kilometre, larger than any sheet
/// that is cut, and far from the overflow that factors like 1e308 cause.
pub const MILLIMETRES_PER_UNIT_MAX: f64 = 1e6;

impl DesignParams {
    /// Checks the cones: at most `CONES_MAX`, finite positions, angles from `CONE_ANGLES_DEG`.
    fn validate_cones(&self) -> Result<(), ParamError> {
        require(!self.cones_auto || self.cones.is_empty(), "cones", || {
            "is either a list of cones or \"auto\", not both".to_string()
        })?;
        // How many a surface takes depends on its kind (two on a disk), checked where the
        // surface is known (`analysis::cones::snapped_cones`).
        require(self.cones.len() <= CONES_MAX_CLOSED, "cones", || {
            format!(
                "may hold at most {CONES_MAX_CLOSED} cones (a closed surface's defects sum to \
                 720 degrees; a disk takes at most {CONES_MAX}), got {}",
                self.cones.len()
            )
        })?;
        for (i, c) in self.cones.iter().enumerate() {
            require(c.position_mm.iter().all(|x| x.is_finite()), "cones", || {
                format!(
                    "[{i}].position_mm must be three finite numbers, got {:?}",
                    c.position_mm
                )
            })?;
            require(CONE_ANGLES_DEG.contains(&c.angle_deg), "cones", || {
                format!(
                    "[{i}].angle_deg must be 240 or 300 (a multiple of 60 in [240, 360): at 180 \
                     and below the opening at the cone is a rigid triangle that locks the \
                     linkage), got {}",
                    c.angle_deg
                )
            })?;
        }
        Ok(())
    }

    /// Millimetres per input coordinate unit.
    pub fn millimetres_per_unit(&self) -> f64 {
        self.input_units.millimetres_per_unit() * self.scale
    }

    /// Checks every range; the first offending field is named in the error.
    pub fn validate(&self) -> Result<(), ParamError> {
        require(
            (TRIANGLES_TARGET_MIN..=TRIANGLES_TARGET_MAX).contains(&self.triangles_target),
            "triangles_target",
            || {
                format!(
                    "must be between {TRIANGLES_TARGET_MIN} and {TRIANGLES_TARGET_MAX}, got {}",
                    self.triangles_target
                )
            },
        )?;
        finite_in(
            self.lattice_rotation_deg,
            -360.0,
            360.0,
            "lattice_rotation_deg",
        )?;
        let mm_per_unit = self.millimetres_per_unit();
        require(
            self.scale.is_finite()
                && (MILLIMETRES_PER_UNIT_MIN..=MILLIMETRES_PER_UNIT_MAX).contains(&mm_per_unit),
            "scale",
            || {
                format!(
                    "must make one coordinate unit between {MILLIMETRES_PER_UNIT_MIN:e} mm and \
                     {MILLIMETRES_PER_UNIT_MAX:e} mm (with input_units {}, scale from {:e} to {:e}), got {}",
                    self.input_units.name(),
                    MILLIMETRES_PER_UNIT_MIN / self.input_units.millimetres_per_unit(),
                    MILLIMETRES_PER_UNIT_MAX / self.input_units.millimetres_per_unit(),
                    self.scale
                )
            },
        )?;
        self.validate_cones()?;
        require(
            self.scale_ratio_max.is_finite()
                && self.scale_ratio_max > 1.0
                && self.scale_ratio_max < 2.0,
            "scale_ratio_max",
            || {
                format!(
                    "must be greater than 1 and less than 2 (the linkage expands at most twofold), got {}",
                    self.scale_ratio_max
                )
            },
        )?;
        finite_in(self.repair.epsilon, 0.0, 10.0, "repair.epsilon")?;
        require(
            (1..=100_000).contains(&self.repair.iterations_max),
            "repair.iterations_max",
            || {
                format!(
                    "must be between 1 and 100000, got {}",
                    self.repair.iterations_max
                )
            },
        )?;
        finite_in(self.pre_open, 0.0, 1.0, "pre_open")?;
        for (value, field) in [
            (self.solver.iterations_max_3d, "solver.iterations_max_3d"),
            (self.solver.iterations_max_2d, "solver.iterations_max_2d"),
        ] {
            require((1..=100_000).contains(&value), field, || {
                format!("must be between 1 and 100000, got {value}")
            })?;
        }
        // 0 skips the deployment simulation (for large designs, where it is the slowest stage).
        let steps = self.solver.iterations_max_simulation;
        require(steps <= 100_000, "solver.iterations_max_simulation", || {
            format!("must be between 0 (no simulation) and 100000, got {steps}")
        })?;
        let rounds = self.solver.refine_rounds_max;
        require(
            rounds <= REFINE_ROUNDS_LIMIT,
            "solver.refine_rounds_max",
            || format!("must be between 0 (no refinement) and {REFINE_ROUNDS_LIMIT}, got {rounds}"),
        )?;
        require(
            self.solver.tolerance.is_finite()
                && self.solver.tolerance > 0.0
                && self.solver.tolerance < 1.0,
            "solver.tolerance",
            || {
                format!(
                    "must be between 0 and 1 (exclusive), got {}",
                    self.solver.tolerance
                )
            },
        )?;
        for (value, field) in [
            (self.solver.weight_expand, "solver.weight_expand"),
            (self.solver.weight_equilateral, "solver.weight_equilateral"),
            (self.solver.weight_surface, "solver.weight_surface"),
        ] {
            require(
                value.is_finite() && value > 0.0 && value <= 1e6,
                field,
                || format!("must be a positive number up to 1e6, got {value}"),
            )?;
        }
        let fab = &self.fabrication;
        // Micrometre bridges and kerfs (fibre lasers cutting stents) must be expressible.
        for (value, lo, hi, field) in [
            (
                fab.hinge_width_mm,
                1e-4,
                100.0,
                "fabrication.hinge_width_mm",
            ),
            (fab.kerf_mm, 0.0, 10.0, "fabrication.kerf_mm"),
            (
                fab.hole_diameter_mm,
                1e-4,
                100.0,
                "fabrication.hole_diameter_mm",
            ),
        ] {
            if let Some(v) = value {
                finite_in(v, lo, hi, field)?;
            }
        }
        for (value, field) in [
            (fab.sheet_size_mm[0], "fabrication.sheet_size_mm[0]"),
            (fab.sheet_size_mm[1], "fabrication.sheet_size_mm[1]"),
        ] {
            finite_in(value, 1.0, 100_000.0, field)?;
        }
        for (colour, field) in [
            (&fab.colours.cut, "fabrication.colours.cut"),
            (&fab.colours.score, "fabrication.colours.score"),
            (&fab.colours.engrave, "fabrication.colours.engrave"),
        ] {
            require(is_hex_colour(colour), field, || {
                format!("must be a colour like #ff0000, got {colour:?}")
            })?;
        }
        require(self.faces_max >= 1, "faces_max", || {
            "must be at least 1".into()
        })?;
        Ok(())
    }
}

/// Whether `s` is a `#rrggbb` colour.
pub fn is_hex_colour(s: &str) -> bool {
    s.len() == 7 && s.starts_with('#') && s[1..].chars().all(|c| c.is_ascii_hexdigit())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid() {
        DesignParams::default().validate().unwrap();
    }

    #[test]
    fn out_of_range_names_the_field() {
        let p = DesignParams {
            scale_ratio_max: 2.5,
            ..DesignParams::default()
        };
        assert_eq!(p.validate().unwrap_err().field, "scale_ratio_max");
        let mut p = DesignParams::default();
        p.fabrication.colours.cut = "red".into();
        assert_eq!(p.validate().unwrap_err().field, "fabrication.colours.cut");
        let p = DesignParams {
            pre_open: f64::NAN,
            ..DesignParams::default()
        };
        assert_eq!(p.validate().unwrap_err().field, "pre_open");
        let mut p = DesignParams::default();
        p.solver.refine_rounds_max = REFINE_ROUNDS_LIMIT + 1;
        assert_eq!(p.validate().unwrap_err().field, "solver.refine_rounds_max");
    }

    #[test]
    fn scale_is_bounded_in_millimetres_per_unit() {
        for scale in [1e308, 1e-300, 0.0, -1.0, f64::INFINITY, f64::NAN, 1e-4, 2e6] {
            let p = DesignParams {
                scale,
                ..DesignParams::default()
            };
            let e = p.validate().unwrap_err();
            assert_eq!(e.field, "scale", "scale {scale}");
            assert!(e.reason.contains("mm"), "{}", e.reason);
        }
        for scale in [1e-3, 1.0, 1e6] {
            let p = DesignParams {
                scale,
                ..DesignParams::default()
            };
            p.validate().unwrap();
        }
        // The bound is on the length of a unit: metres allow a thousand times less scale.
        let metres = DesignParams {
            input_units: InputUnits::Metres,
            scale: 1e6,
            ..DesignParams::default()
        };
        assert_eq!(metres.validate().unwrap_err().field, "scale");
        let metres = DesignParams {
            input_units: InputUnits::Metres,
            scale: 1e-6,
            ..DesignParams::default()
        };
        metres.validate().unwrap();
    }
}
