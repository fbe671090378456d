//! Fabrication output: the cut pattern as SVG and DXF, the deployed linkage as glTF binary, and the fabrication figures of the report.

pub mod dxf;
pub mod fit;
pub mod glb;
pub mod pattern;
pub mod svg;
pub mod tube_pattern;

pub use fit::{FabricationSettings, Setting, Tightest};
pub use glb::deployed_glb_bytes;
pub use pattern::{GapKind, Pattern, cut_pattern};

/// Why an artifact could not be written. Every variant names what to change.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ExportError {
    #[error("the linkage cannot be exported: {reason}")]
    MalformedLinkage { reason: String },
    #[error("parameter `{field}` {reason}")]
    InvalidParameter { field: &'static str, reason: String },
    #[error(
        "{gap} near vertex {vertex} is too narrow to cut with a kerf of {kerf_mm} mm and the hinge bridges: \
         open the rest state further (raise `pre_open`), reduce `fabrication.hinge_width_mm` or `fabrication.kerf_mm`, \
         or use `fabrication.joint` = \"ring\""
    )]
    GapTooNarrow {
        gap: GapKind,
        vertex: usize,
        kerf_mm: f64,
    },
    #[error(
        "{at} is too small for its ring holes: holes of {hole_diameter_mm} mm with {material_mm} mm of \
         material around them need sides of about {required_side_mm:.4} mm; the largest hole that fits every \
         triangle is {hole_diameter_largest_mm:.6} mm (`fabrication.hole_diameter_mm`; leave it out to have it \
         chosen), or use fewer triangles (`triangles_target`)"
    )]
    TriangleTooSmallForHoles {
        at: Tightest,
        hole_diameter_mm: f64,
        material_mm: f64,
        required_side_mm: f64,
        hole_diameter_largest_mm: f64,
    },
    #[error(
        "a hinge bridge of {hinge_width_mm} mm does not fit at {at}: the largest that fits every hinge is \
         {largest_mm:.6} mm (`fabrication.hinge_width_mm`; leave it out to have it chosen), or open the rest \
         state further (raise `pre_open`)"
    )]
    HingeTooWide {
        hinge_width_mm: f64,
        largest_mm: f64,
        at: Tightest,
    },
    #[error(
        "a kerf of {kerf_mm} mm is too wide for the openings at {at}: the largest kerf that leaves room for \
         the bridges is {largest_mm:.6} mm (`fabrication.kerf_mm`), or open the rest state further (raise \
         `pre_open`) or use fewer triangles"
    )]
    KerfTooWide {
        kerf_mm: f64,
        largest_mm: f64,
        at: Tightest,
    },
    #[error(
        "a hinge width of {hinge_width_mm} mm with a kerf of {kerf_mm} mm leaves webs of material thinner than \
         the kerf plus its margin beside the bridges: the hinge width must be at least {smallest_mm:.6} mm \
         (3 kerfs), or the kerf at most a third of the hinge width"
    )]
    HingeNarrowerThanKerfs {
        hinge_width_mm: f64,
        kerf_mm: f64,
        smallest_mm: f64,
    },
    #[error(
        "`fabrication.hole_diameter_mm` ({hole_diameter_mm} mm) must be larger than `fabrication.kerf_mm` ({kerf_mm} mm)"
    )]
    HoleSmallerThanKerf { hole_diameter_mm: f64, kerf_mm: f64 },
    #[error(
        "the pattern needs {width_mm:.1} x {height_mm:.1} mm (margins included) but the sheet is {sheet_width_mm} x \
         {sheet_height_mm} mm: enlarge `fabrication.sheet_size_mm` or scale the design down (`scale`)"
    )]
    PatternTooLarge {
        width_mm: f64,
        height_mm: f64,
        sheet_width_mm: f64,
        sheet_height_mm: f64,
    },
    #[error("{what} has {got} entries but the linkage has {expected} vertices")]
    LengthMismatch {
        what: &'static str,
        got: usize,
        expected: usize,
    },
    #[error("{what} contains a non-finite number")]
    NonFinite { what: &'static str },
    #[error("the DXF writer failed: {reason}")]
    Dxf { reason: String },
    #[error("the glTF writer failed: {reason}")]
    Glb { reason: String },
}

impl ExportError {
    /// Stable snake_case code for the API and the command line's JSON output.
    pub fn code(&self) -> &'static str {
        "fabrication_failed"
    }
}

/// Fabrication figures for `report.json`.
#[derive(Clone, Debug, PartialEq, serde::Serialize, utoipa::ToSchema)]
pub struct FabricationSummary {
    /// Sheets needed; patterns that do not fit one sheet are rejected, so this is 1.
    pub sheets: usize,
    /// Separate pieces of material (1 for a bridge sheet, one per triangle for rings).
    pub parts: usize,
    pub sheet_width_mm: f64,
    pub sheet_height_mm: f64,
    /// Total path length on the cut layer, holes included.
    pub cut_length_mm: f64,
    /// Area of the parts: outline minus openings and holes, after kerf compensation.
    pub material_area_mm2: f64,
    /// Kerf, hinge width and hole diameter as used: each with its value, whether it was
    /// chosen (the user gave none) and why.
    #[serde(flatten)]
    pub settings: FabricationSettings,
}

/// The fabrication figures of an already computed pattern.
pub fn summary_of(pattern: &Pattern) -> FabricationSummary {
    FabricationSummary {
        sheets: 1,
        parts: pattern.parts,
        sheet_width_mm: pattern.width_mm,
        sheet_height_mm: pattern.height_mm,
        cut_length_mm: pattern.cut_length_mm(),
        material_area_mm2: pattern.material_area_mm2(),
        settings: pattern.settings.clone(),
    }
}

/// Formats a coordinate for the text formats: fixed precision (1 nanometre, so kerf arcs of
/// a few micrometres keep their shape) so output is byte-identical for identical input, with
/// negative zero printed as zero.
pub(crate) fn format_mm(x: f64) -> String {
    let s = format!("{x:.6}");
    if s == "-0.000000" {
        "0.000000".into()
    } else {
        s
    }
}
