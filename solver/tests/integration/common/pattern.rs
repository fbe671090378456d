//! The cut pattern of a linkage written as the pipeline writes it: one `cut_pattern`, then its SVG, DXF or figures.

use solver::export::dxf::dxf_of_pattern;
use solver::export::svg::svg_of_pattern;
use solver::export::{ExportError, FabricationSummary, cut_pattern, summary_of};
use solver::linkage::Linkage;
use solver::params::FabricationParams;

/// `pattern.svg` of the linkage's rest state.
pub fn pattern_svg_bytes(
    linkage: &Linkage,
    fab: &FabricationParams,
) -> Result<Vec<u8>, ExportError> {
    Ok(svg_of_pattern(&cut_pattern(linkage, fab)?, &fab.colours).into_bytes())
}

/// `pattern.dxf` of the linkage's rest state.
pub fn pattern_dxf_bytes(
    linkage: &Linkage,
    fab: &FabricationParams,
) -> Result<Vec<u8>, ExportError> {
    dxf_of_pattern(&cut_pattern(linkage, fab)?, fab)
}

/// `report.json`'s `fabrication` figures of the linkage's pattern.
pub fn fabrication_summary(
    linkage: &Linkage,
    fab: &FabricationParams,
) -> Result<FabricationSummary, ExportError> {
    Ok(summary_of(&cut_pattern(linkage, fab)?))
}
