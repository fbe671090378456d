//! Cut-pattern geometry of a linkage's rest state, computed once and written by both the SVG and the DXF writer.
//!
//! Every cut is a closed path of straight segments and circular arcs (each vertex carries
//! the DXF bulge of the segment that leaves it), so both file formats receive exactly the
//! same geometry. Coordinates are sheet millimetres with the origin at the lower-left corner
//! of the pattern's sheet and y pointing up.
//!
//! Both joint styles share one construction: a *gap cycle* is a closed chain of triangle
//! edges, each traversed counter-clockwise in its own triangle, so the kept triangle lies to
//! the left and the removed gap to the right. The cut path runs along every edge offset by
//! half the kerf to the right (away from the kept part). Where two consecutive edges belong
//! to the same triangle (a free corner) the path turns around the corner on an arc of radius
//! half the kerf, which is exact kerf compensation. Where they belong to two triangles (a
//! hinge) the path goes around a kept disc centred at the hinge; the discs on the two sides of
//! a hinge are `hinge_width_mm` across together, which leaves a material bridge of that width
//! (`fit` sizes them so that no disc reaches another and no path crosses itself or another).
//! If the gap next to the hinge is narrower than the kerf, the two offset edges meet before
//! they reach the disc and the bridge is simply the uncut material up to that point.

use super::ExportError;
use super::fit::{self, FabricationSettings};
use crate::linkage::Linkage;
use crate::params::{FabricationParams, JointStyle, is_hex_colour};
use glam::DVec2;
use std::collections::{BTreeMap, BTreeSet};
use std::f64::consts::{PI, TAU};

/// Free space left around the pattern on its sheet.
pub const SHEET_MARGIN_MM: f64 = 2.0;

/// Offset edges shorter than this between their two ends count as collapsed.
const LENGTH_EPS_MM: f64 = 1e-6;

/// Hinges whose two triangles meet at a smaller angle than this have no gap to cut.
pub(super) const GAP_ANGLE_MIN_RAD: f64 = 1e-6;

/// One vertex of a closed path; the segment from it to the next vertex is a circular arc
/// with `bulge = tan(sweep / 4)` (positive: counter-clockwise), or straight when it is 0.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PathVertex {
    pub point: DVec2,
    pub bulge: f64,
}

/// A closed cut or score path; the last vertex connects back to the first.
#[derive(Clone, Debug, PartialEq)]
pub struct ClosedPath {
    pub vertices: Vec<PathVertex>,
}

/// A round hole, cut on the cut layer.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Circle {
    pub centre: DVec2,
    pub radius_mm: f64,
}

/// An open cut path of a pattern cut on a tube: the segment from each vertex to the next is
/// as in `ClosedPath`, and the last vertex lies one circumference (`Seam::circumference_mm`)
/// to the side of the first, which is the same point on the tube, so the cut closes there.
#[derive(Clone, Debug, PartialEq)]
pub struct OpenPath {
    pub vertices: Vec<PathVertex>,
}

/// Where a pattern for a rotary tube laser wraps round: x is the distance around the rolled
/// tube and y the distance along it, and the lines x = `x_mm` and x = `x_mm` +
/// `circumference_mm` are the same line on the tube (drawn on the seam layer, never cut).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Seam {
    pub x_mm: f64,
    pub circumference_mm: f64,
    /// The extent of the lines along the tube.
    pub y_min_mm: f64,
    pub y_max_mm: f64,
}

/// An engraved text label centred at `centre`.
#[derive(Clone, Debug, PartialEq)]
pub struct Label {
    pub text: String,
    pub centre: DVec2,
    pub height_mm: f64,
}

/// The whole cut pattern on one sheet.
#[derive(Clone, Debug, PartialEq)]
pub struct Pattern {
    pub width_mm: f64,
    pub height_mm: f64,
    /// Sheet position = rest position + `offset_mm` (the pattern is translated, never turned or mirrored).
    pub offset_mm: DVec2,
    pub cut: Vec<ClosedPath>,
    pub holes: Vec<Circle>,
    /// A tube's rim cuts, which go once round the tube (empty for a flat sheet).
    pub rims: Vec<OpenPath>,
    /// Nothing is scored yet; the layer is always written so machine set-ups can rely on it.
    pub score: Vec<ClosedPath>,
    pub engrave: Vec<Label>,
    /// Separate pieces of material: 1 sheet piece for bridge joints (per outline), one per triangle for rings.
    pub parts: usize,
    /// Per triangle, how far it was moved from its rest position before `offset_mm` (ring
    /// joints spread the separate triangles apart so their cuts never meet; zero for bridges).
    pub part_shift_mm: Vec<DVec2>,
    /// The kerf, hinge width and hole diameter used, given or chosen.
    pub settings: FabricationSettings,
    /// For a pattern cut on a tube, where it wraps round; None for a flat sheet.
    pub seam: Option<Seam>,
}

/// One straight or circular segment of a path, for length, area and extent computations.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Segment {
    pub start: DVec2,
    pub end: DVec2,
    pub bulge: f64,
}

impl Segment {
    /// Signed sweep angle of the arc (0 for a straight segment).
    pub fn sweep(&self) -> f64 {
        4.0 * self.bulge.atan()
    }

    /// Centre and radius of the arc, or `None` for a straight or zero-length segment.
    pub fn arc_centre_radius(&self) -> Option<(DVec2, f64)> {
        let chord = self.end - self.start;
        let c = chord.length();
        if self.bulge == 0.0 || c == 0.0 {
            return None;
        }
        let b = self.bulge;
        let centre = 0.5 * (self.start + self.end) + chord.perp() * (0.25 * (1.0 / b - b));
        Some((centre, c * (1.0 + b * b) / (4.0 * b.abs())))
    }

    pub fn length(&self) -> f64 {
        match self.arc_centre_radius() {
            Some((_, r)) => r * self.sweep().abs(),
            None => (self.end - self.start).length(),
        }
    }

    /// This segment's contribution to the enclosed signed area (shoelace term plus the circular segment).
    pub fn signed_area(&self) -> f64 {
        let chord_term = 0.5 * self.start.perp_dot(self.end);
        match self.arc_centre_radius() {
            Some((_, r)) => {
                let t = self.sweep().abs();
                chord_term + self.bulge.signum() * 0.5 * r * r * (t - t.sin())
            }
            None => chord_term,
        }
    }

    /// Points along the segment (start included, end excluded), `per_turn` per full turn of arc.
    pub fn sample(&self, per_turn: usize) -> Vec<DVec2> {
        match self.arc_centre_radius() {
            Some((centre, r)) => {
                let sweep = self.sweep();
                let n = ((sweep.abs() / TAU) * per_turn as f64).ceil().max(1.0) as usize;
                let a0 = (self.start - centre).to_angle();
                (0..n)
                    .map(|i| centre + r * DVec2::from_angle(a0 + sweep * i as f64 / n as f64))
                    .collect()
            }
            None => vec![self.start],
        }
    }
}

/// The segments between consecutive vertices, and from the last back to the first when
/// `closed`.
fn segments_of(vertices: &[PathVertex], closed: bool) -> impl Iterator<Item = Segment> + '_ {
    let n = vertices.len();
    let count = if closed { n } else { n.saturating_sub(1) };
    (0..count).map(move |i| {
        let (a, b) = (vertices[i], vertices[(i + 1) % n]);
        Segment {
            start: a.point,
            end: b.point,
            bulge: a.bulge,
        }
    })
}

impl OpenPath {
    pub fn segments(&self) -> impl Iterator<Item = Segment> + '_ {
        segments_of(&self.vertices, false)
    }

    pub fn length(&self) -> f64 {
        self.segments().map(|s| s.length()).sum()
    }

    pub(super) fn translated(&self, by: DVec2) -> OpenPath {
        OpenPath {
            vertices: translated_vertices(&self.vertices, by),
        }
    }
}

fn translated_vertices(vertices: &[PathVertex], by: DVec2) -> Vec<PathVertex> {
    vertices
        .iter()
        .map(|v| PathVertex {
            point: v.point + by,
            bulge: v.bulge,
        })
        .collect()
}

impl ClosedPath {
    pub fn segments(&self) -> impl Iterator<Item = Segment> + '_ {
        segments_of(&self.vertices, true)
    }

    pub fn length(&self) -> f64 {
        self.segments().map(|s| s.length()).sum()
    }

    /// Positive when counter-clockwise (an outer boundary), negative for a hole.
    pub fn signed_area(&self) -> f64 {
        self.segments().map(|s| s.signed_area()).sum()
    }

    pub(super) fn translated(&self, by: DVec2) -> ClosedPath {
        ClosedPath {
            vertices: translated_vertices(&self.vertices, by),
        }
    }
}

impl Pattern {
    /// Total length the cutter travels on the cut layer, arcs, holes and rims included.
    pub fn cut_length_mm(&self) -> f64 {
        self.cut.iter().map(ClosedPath::length).sum::<f64>()
            + self.rims.iter().map(OpenPath::length).sum::<f64>()
            + self.holes.iter().map(|h| TAU * h.radius_mm).sum::<f64>()
    }

    /// Area of the material that remains as parts: outer paths count positive, openings and
    /// holes negative. On a tube the material between the rims is the region between the
    /// two rim cuts joined by straight lines at their ends: those lines are one circumference
    /// apart, so the region is one whole turn of the tube.
    pub fn material_area_mm2(&self) -> f64 {
        let between_rims = if self.rims.len() == 2 {
            let mut vertices = Vec::new();
            for rim in &self.rims {
                vertices.extend_from_slice(&rim.vertices);
                if let Some(last) = vertices.last_mut() {
                    last.bulge = 0.0;
                }
            }
            ClosedPath { vertices }.signed_area()
        } else {
            0.0
        };
        between_rims + self.cut.iter().map(ClosedPath::signed_area).sum::<f64>()
            - self
                .holes
                .iter()
                .map(|h| PI * h.radius_mm * h.radius_mm)
                .sum::<f64>()
    }
}

/// A directed triangle edge, counter-clockwise in triangle `tri`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) struct GapEdge {
    pub tri: usize,
    pub from: usize,
    pub to: usize,
}

/// Which gap a cycle bounds, for error messages.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GapKind {
    Opening(usize),
    Outline,
    Triangle(usize),
}

impl std::fmt::Display for GapKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            GapKind::Opening(i) => write!(f, "opening {i}"),
            GapKind::Outline => write!(f, "the sheet outline"),
            GapKind::Triangle(t) => write!(f, "the outline of triangle {t}"),
        }
    }
}

fn malformed(reason: String) -> ExportError {
    ExportError::MalformedLinkage { reason }
}

/// The triangles of every vertex, once every rest triangle is counter-clockwise and not
/// degenerate (a mirrored triangle cannot be cut); `Linkage::new` has checked the indices,
/// the coordinates and the valence.
fn vertex_triangles(linkage: &Linkage) -> Result<Vec<Vec<usize>>, ExportError> {
    let mut of_vertex = vec![Vec::new(); linkage.n_vertices()];
    for (t, tri) in linkage.triangles.iter().enumerate() {
        let [a, b, c] = tri.map(|v| linkage.vertices_rest[v]);
        let area2 = (b - a).perp_dot(c - a);
        let scale = (b - a).length_squared().max((c - a).length_squared());
        if area2.partial_cmp(&(1e-12 * scale)) != Some(std::cmp::Ordering::Greater) {
            return Err(malformed(format!(
                "rest triangle {t} is not counter-clockwise or is degenerate (signed area {})",
                0.5 * area2
            )));
        }
        for &v in tri {
            of_vertex[v].push(t);
        }
    }
    Ok(of_vertex)
}

/// The gap cycles of the bridge style: every listed opening, oriented so its edges run
/// counter-clockwise in their triangles, then every chain of the remaining (outer) edges.
fn bridge_gap_cycles(
    linkage: &Linkage,
    of_vertex: &[Vec<usize>],
) -> Result<Vec<(GapKind, Vec<GapEdge>)>, ExportError> {
    let mut edge_triangle: BTreeMap<(usize, usize), usize> = BTreeMap::new();
    for (t, tri) in linkage.triangles.iter().enumerate() {
        for k in 0..3 {
            if edge_triangle
                .insert((tri[k], tri[(k + 1) % 3]), t)
                .is_some()
            {
                return Err(malformed(format!(
                    "the edge {}-{} appears twice with the same direction",
                    tri[k],
                    tri[(k + 1) % 3]
                )));
            }
        }
    }
    let mut used: BTreeMap<(usize, usize), usize> = BTreeMap::new();
    let mut cycles = Vec::new();
    for (o, opening) in linkage.openings.iter().enumerate() {
        let n = opening.len();
        if n < 3 {
            return Err(malformed(format!(
                "opening {o} has {n} vertices; an opening needs at least 3"
            )));
        }
        let forward = edge_triangle.contains_key(&(opening[0], opening[1]));
        let cycle: Vec<usize> = if forward {
            opening.clone()
        } else {
            opening.iter().rev().copied().collect()
        };
        let mut edges = Vec::with_capacity(n);
        for i in 0..n {
            let (from, to) = (cycle[i], cycle[(i + 1) % n]);
            let Some(&tri) = edge_triangle.get(&(from, to)) else {
                return Err(malformed(format!(
                    "opening {o}: vertices {from} and {to} are not an edge of one triangle"
                )));
            };
            if let Some(other) = used.insert((from, to), o) {
                return Err(malformed(format!(
                    "the triangle edge {from}-{to} borders both opening {other} and opening {o}"
                )));
            }
            edges.push(GapEdge { tri, from, to });
        }
        cycles.push((GapKind::Opening(o), edges));
    }

    // The remaining edges face the outside. From an edge ending at vertex v, the outside
    // continues along the edge leaving v in the other triangle at v (a hinge) or in the same
    // triangle (a free corner).
    let next_edge = |e: GapEdge| -> Option<GapEdge> {
        let tri = of_vertex[e.to]
            .iter()
            .copied()
            .find(|&t| t != e.tri)
            .unwrap_or(e.tri);
        let corners = linkage.triangles[tri];
        let k = corners.iter().position(|&v| v == e.to)?;
        Some(GapEdge {
            tri,
            from: e.to,
            to: corners[(k + 1) % 3],
        })
    };
    let mut visited: BTreeSet<(usize, usize)> = BTreeSet::new();
    for (&(from, to), &tri) in &edge_triangle {
        if used.contains_key(&(from, to)) || visited.contains(&(from, to)) {
            continue;
        }
        let start = GapEdge { tri, from, to };
        let mut chain = vec![start];
        visited.insert((from, to));
        let mut e = start;
        loop {
            let Some(next) = next_edge(e) else {
                return Err(malformed(format!(
                    "vertex {} is not a corner of its triangle",
                    e.to
                )));
            };
            if next == start {
                break;
            }
            if used.contains_key(&(next.from, next.to)) || !visited.insert((next.from, next.to)) {
                return Err(malformed(format!(
                    "the outer boundary runs into edge {}-{}, which already bounds an opening; the openings do not match the triangles",
                    next.from, next.to
                )));
            }
            chain.push(next);
            e = next;
        }
        cycles.push((GapKind::Outline, chain));
    }
    Ok(cycles)
}

/// Counter-clockwise angle from `a` to `b` in [0, 2 pi).
pub(super) fn ccw_angle(a: DVec2, b: DVec2) -> f64 {
    let t = a.perp_dot(b).atan2(a.dot(b));
    if t < 0.0 { t + TAU } else { t }
}

/// Where the cut path leaves one edge and joins the next, around their shared vertex.
struct Junction {
    /// Distance from the end of the incoming edge (backwards) at which the path leaves it.
    back_on_incoming: f64,
    /// Distance from the start of the outgoing edge at which the path joins it.
    forward_on_outgoing: f64,
    vertices: Vec<PathVertex>,
}

/// The kerf-compensated cut path of one gap cycle; `bridge_radii[i]` is the kept radius
/// at the hinge where edge `i` ends (unused at free corners).
fn gap_cycle_path(
    kind: GapKind,
    edges: &[GapEdge],
    rest: &[DVec2],
    kerf_half: f64,
    bridge_radii: &[f64],
) -> Result<ClosedPath, ExportError> {
    let n = edges.len();
    let dir = |e: &GapEdge| (rest[e.to] - rest[e.from]).normalize_or_zero();
    let len = |e: &GapEdge| (rest[e.to] - rest[e.from]).length();
    let right = |d: DVec2| DVec2::new(d.y, -d.x);
    let mut junctions = Vec::with_capacity(n);
    for i in 0..n {
        let (e_in, e_out) = (&edges[i], &edges[(i + 1) % n]);
        let v = rest[e_in.to];
        let (d_in, d_out) = (dir(e_in), dir(e_out));
        let (n_in, n_out) = (right(d_in), right(d_out));
        let junction = if e_in.tri == e_out.tri {
            // A free corner: go round it at exactly half the kerf.
            let sweep = ccw_angle(n_in, n_out);
            let vertices = if kerf_half > 0.0 {
                vec![
                    PathVertex {
                        point: v + kerf_half * n_in,
                        bulge: (sweep / 4.0).tan(),
                    },
                    PathVertex {
                        point: v + kerf_half * n_out,
                        bulge: 0.0,
                    },
                ]
            } else {
                vec![PathVertex {
                    point: v,
                    bulge: 0.0,
                }]
            };
            Junction {
                back_on_incoming: 0.0,
                forward_on_outgoing: 0.0,
                vertices,
            }
        } else {
            // A hinge: keep a disc of radius `bridge_radii[i]` around it on this side; the
            // kerf-offset path touches the offset circle of that radius plus the half kerf.
            let gap = ccw_angle(-d_in, d_out);
            if gap < GAP_ANGLE_MIN_RAD {
                // The two triangles touch along their edges: there is nothing to cut out here.
                return Err(ExportError::GapTooNarrow {
                    gap: kind,
                    vertex: e_in.to,
                    kerf_mm: 2.0 * kerf_half,
                });
            }
            let r = bridge_radii[i] + kerf_half;
            let along_circle = (r * r - kerf_half * kerf_half).max(0.0).sqrt();
            let half = 0.5 * gap;
            let along_miter = if half >= 0.5 * PI {
                f64::NEG_INFINITY
            } else {
                kerf_half / half.tan()
            };
            if along_miter <= along_circle {
                let sweep = gap - 2.0 * (kerf_half / r).asin();
                Junction {
                    back_on_incoming: along_circle,
                    forward_on_outgoing: along_circle,
                    vertices: vec![
                        PathVertex {
                            point: v - along_circle * d_in + kerf_half * n_in,
                            bulge: (sweep / 4.0).tan(),
                        },
                        PathVertex {
                            point: v + along_circle * d_out + kerf_half * n_out,
                            bulge: 0.0,
                        },
                    ],
                }
            } else {
                // The gap is narrower than the kerf at the disc: the offset edges meet further
                // out, and the material up to there is the bridge.
                let miter_distance = kerf_half / half.sin();
                if !miter_distance.is_finite() || !along_miter.is_finite() {
                    return Err(ExportError::GapTooNarrow {
                        gap: kind,
                        vertex: e_in.to,
                        kerf_mm: 2.0 * kerf_half,
                    });
                }
                let bisector = DVec2::from_angle(half).rotate(-d_in);
                Junction {
                    back_on_incoming: along_miter,
                    forward_on_outgoing: along_miter,
                    vertices: vec![PathVertex {
                        point: v + miter_distance * bisector,
                        bulge: 0.0,
                    }],
                }
            }
        };
        junctions.push(junction);
    }
    // Every offset edge must keep a positive length between the junctions at its two ends,
    // otherwise the gap is too narrow for the kerf and the bridges and the path would fold over.
    for i in 0..n {
        let before = &junctions[(i + n - 1) % n];
        let after = &junctions[i];
        if before.forward_on_outgoing + after.back_on_incoming > len(&edges[i]) - LENGTH_EPS_MM {
            return Err(ExportError::GapTooNarrow {
                gap: kind,
                vertex: edges[i].from,
                kerf_mm: 2.0 * kerf_half,
            });
        }
    }
    Ok(ClosedPath {
        vertices: junctions.into_iter().flat_map(|j| j.vertices).collect(),
    })
}

/// Holes of the ring style in one triangle: one per hinge corner, on the corner's bisector
/// and far enough in that `material_mm` of material surrounds each hole on every side;
/// `None` when they do not fit.
pub(super) fn ring_holes(
    corners: [DVec2; 3],
    is_hinge: [bool; 3],
    hole_radius: f64,
    material_mm: f64,
) -> Option<Vec<DVec2>> {
    let clearance = hole_radius + material_mm;
    let mut centres = Vec::new();
    for k in 0..3 {
        if !is_hinge[k] {
            continue;
        }
        let a = corners[k];
        let (to_b, to_c) = (
            (corners[(k + 1) % 3] - a).normalize_or_zero(),
            (corners[(k + 2) % 3] - a).normalize_or_zero(),
        );
        let bisector = (to_b + to_c).normalize_or_zero();
        let half_angle = 0.5 * to_b.angle_to(to_c).abs();
        if bisector == DVec2::ZERO || half_angle <= 0.0 {
            return None;
        }
        centres.push(a + bisector * (clearance / half_angle.sin()));
    }
    for (i, &c) in centres.iter().enumerate() {
        for k in 0..3 {
            let (a, b) = (corners[k], corners[(k + 1) % 3]);
            let inside_distance = (b - a).normalize_or_zero().perp_dot(c - a);
            if inside_distance < clearance - 1e-9 {
                return None;
            }
        }
        if centres[..i]
            .iter()
            .any(|&o| (o - c).length() < 2.0 * hole_radius + material_mm - 1e-9)
        {
            return None;
        }
    }
    Some(centres)
}

/// The largest hole radius that fits every triangle with `material_mm` round it (bisection
/// on `ring_holes`, which fits or not monotonically in the radius).
pub(super) fn ring_hole_radius_largest(
    parts: &[([DVec2; 3], [bool; 3])],
    material_mm: f64,
    upper: f64,
) -> f64 {
    let fits = |r: f64| {
        parts
            .iter()
            .all(|&(c, h)| ring_holes(c, h, r, material_mm).is_some())
    };
    let (mut lo, mut hi) = (0.0, upper);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if fits(mid) { lo = mid } else { hi = mid }
    }
    lo
}

/// The translation that puts everything cut `SHEET_MARGIN_MM` inside the lower-left corner
/// of the sheet, and the sheet size that holds it with the same margin all round; an error
/// when that is larger than `sheet_size_mm`. Arcs count with their bulge, sampled finely.
pub(super) fn sheet_placement(
    cut: &[ClosedPath],
    rims: &[OpenPath],
    holes: &[Circle],
    sheet_size_mm: [f64; 2],
) -> Result<(DVec2, DVec2), ExportError> {
    let mut lo = DVec2::splat(f64::INFINITY);
    let mut hi = DVec2::splat(f64::NEG_INFINITY);
    let segments = cut
        .iter()
        .flat_map(ClosedPath::segments)
        .chain(rims.iter().flat_map(OpenPath::segments));
    for seg in segments {
        for p in seg.sample(256).into_iter().chain([seg.end]) {
            lo = lo.min(p);
            hi = hi.max(p);
        }
    }
    for h in holes {
        lo = lo.min(h.centre - h.radius_mm);
        hi = hi.max(h.centre + h.radius_mm);
    }
    let offset_mm = DVec2::splat(SHEET_MARGIN_MM) - lo;
    let size = hi - lo + DVec2::splat(2.0 * SHEET_MARGIN_MM);
    let [sheet_w, sheet_h] = sheet_size_mm;
    if !(size.x <= sheet_w && size.y <= sheet_h) {
        return Err(ExportError::PatternTooLarge {
            width_mm: size.x,
            height_mm: size.y,
            sheet_width_mm: sheet_w,
            sheet_height_mm: sheet_h,
        });
    }
    Ok((offset_mm, size))
}

/// Label height that keeps `digits` characters inside the triangle's incircle.
pub(super) fn label_height(corners: [DVec2; 3], digits: usize) -> f64 {
    let [a, b, c] = corners;
    let perimeter = (b - a).length() + (c - b).length() + (a - c).length();
    let inradius = (b - a).perp_dot(c - a).abs() / perimeter.max(f64::MIN_POSITIVE);
    // Digits are about 0.6 of the height wide; the text box's diagonal stays within 1.4 inradii.
    1.4 * inradius / (1.0 + (0.6 * digits as f64).powi(2)).sqrt()
}

/// Smallest distance between two disjoint triangles, or 0 when they overlap or touch.
fn triangle_clearance(a: [DVec2; 3], b: [DVec2; 3]) -> f64 {
    let inside =
        |p: DVec2, t: [DVec2; 3]| (0..3).all(|k| (t[(k + 1) % 3] - t[k]).perp_dot(p - t[k]) > 0.0);
    let crosses = |p: DVec2, q: DVec2, r: DVec2, s: DVec2| {
        let o = |a: DVec2, b: DVec2, c: DVec2| (b - a).perp_dot(c - a);
        o(p, q, r) * o(p, q, s) <= 0.0 && o(r, s, p) * o(r, s, q) <= 0.0
    };
    if a.iter().any(|&p| inside(p, b)) || b.iter().any(|&p| inside(p, a)) {
        return 0.0;
    }
    let mut best = f64::INFINITY;
    for i in 0..3 {
        for j in 0..3 {
            let (p, q, r, t) = (a[i], a[(i + 1) % 3], b[j], b[(j + 1) % 3]);
            if crosses(p, q, r, t) {
                return 0.0;
            }
            let to_segment = |x: DVec2, u: DVec2, v: DVec2| {
                let h = ((x - u).dot(v - u) / (v - u).length_squared().max(f64::MIN_POSITIVE))
                    .clamp(0.0, 1.0);
                (x - u - h * (v - u)).length()
            };
            best = best.min(to_segment(p, r, t)).min(to_segment(r, p, q));
        }
    }
    best
}

/// Ring joints cut every triangle separately, so neighbours that touch in the rest state
/// (at hinges, or along whole edges when closed) must be moved apart: every triangle moves
/// away from the pattern centre in proportion to its distance, which keeps the assembly
/// order readable. The spread grows until every pair of triangles is `clearance_mm` apart.
fn ring_part_shifts(linkage: &Linkage, clearance_mm: f64) -> Result<Vec<DVec2>, ExportError> {
    let rest = &linkage.vertices_rest;
    let corners: Vec<[DVec2; 3]> = linkage
        .triangles
        .iter()
        .map(|t| t.map(|v| rest[v]))
        .collect();
    let centroids: Vec<DVec2> = corners.iter().map(|c| (c[0] + c[1] + c[2]) / 3.0).collect();
    let centre = centroids.iter().fold(DVec2::ZERO, |s, &c| s + c) / centroids.len().max(1) as f64;
    let inradius_min = corners
        .iter()
        .map(|[a, b, c]| {
            (*b - *a).perp_dot(*c - *a).abs()
                / ((*b - *a).length() + (*c - *b).length() + (*a - *c).length())
        })
        .fold(f64::INFINITY, f64::min);
    // Neighbouring centroids are at least two inradii apart, so this spread opens every gap
    // by about the clearance; the check below doubles it where that is not enough.
    let mut spread = clearance_mm / (2.0 * inradius_min).max(f64::MIN_POSITIVE);
    for _ in 0..8 {
        let shifts: Vec<DVec2> = centroids.iter().map(|&c| spread * (c - centre)).collect();
        let moved: Vec<[DVec2; 3]> = corners
            .iter()
            .zip(&shifts)
            .map(|(c, &d)| c.map(|p| p + d))
            .collect();
        let boxes: Vec<
            rstar::primitives::GeomWithData<rstar::primitives::Rectangle<[f64; 2]>, usize>,
        > = moved
            .iter()
            .enumerate()
            .map(|(t, c)| {
                let lo = c[0].min(c[1]).min(c[2]);
                let hi = c[0].max(c[1]).max(c[2]);
                rstar::primitives::GeomWithData::new(
                    rstar::primitives::Rectangle::from_corners(lo.to_array(), hi.to_array()),
                    t,
                )
            })
            .collect();
        let tree = rstar::RTree::bulk_load(boxes);
        let separated = moved.iter().enumerate().all(|(t, c)| {
            let lo = c[0].min(c[1]).min(c[2]) - DVec2::splat(clearance_mm);
            let hi = c[0].max(c[1]).max(c[2]) + DVec2::splat(clearance_mm);
            tree.locate_in_envelope_intersecting(rstar::AABB::from_corners(
                lo.to_array(),
                hi.to_array(),
            ))
            .filter(|other| other.data > t)
            .all(|other| triangle_clearance(*c, moved[other.data]) >= clearance_mm)
        });
        if separated {
            return Ok(shifts);
        }
        spread *= 2.0;
    }
    Err(malformed(
        "its rest triangles overlap, so they cannot be laid out as separate parts".into(),
    ))
}

/// The cut pattern of `linkage`'s rest state with the joint style, sizes and sheet of `fab`;
/// sizes left open are chosen to fit (`Pattern::settings` says which and why).
pub fn cut_pattern(linkage: &Linkage, fab: &FabricationParams) -> Result<Pattern, ExportError> {
    let of_vertex = vertex_triangles(linkage)?;
    let rest = &linkage.vertices_rest;
    for (value, field, least) in [
        (fab.kerf_mm, "fabrication.kerf_mm", 0.0),
        (
            fab.hinge_width_mm,
            "fabrication.hinge_width_mm",
            f64::MIN_POSITIVE,
        ),
        (
            fab.hole_diameter_mm,
            "fabrication.hole_diameter_mm",
            f64::MIN_POSITIVE,
        ),
    ] {
        if let Some(v) = value.filter(|v| !(v.is_finite() && *v >= least)) {
            return Err(ExportError::InvalidParameter {
                field,
                reason: format!("must be a positive number, got {v}"),
            });
        }
    }
    for (colour, field) in [
        (&fab.colours.cut, "fabrication.colours.cut"),
        (&fab.colours.score, "fabrication.colours.score"),
        (&fab.colours.engrave, "fabrication.colours.engrave"),
    ] {
        // The colours go verbatim into SVG attributes and are parsed for the DXF layers.
        if !is_hex_colour(colour) {
            return Err(ExportError::InvalidParameter {
                field,
                reason: format!("must be a colour like #ff0000, got {colour:?}"),
            });
        }
    }
    let mut cut = Vec::new();
    let mut holes = Vec::new();
    let (settings, part_shift_mm) = match fab.joint {
        JointStyle::Bridge => {
            let (kinds, cycles): (Vec<GapKind>, Vec<Vec<GapEdge>>) =
                bridge_gap_cycles(linkage, &of_vertex)?.into_iter().unzip();
            let hinges = fit::hinges(linkage, &of_vertex, &kinds, &cycles, fab)?;
            let (settings, radii) = fit::bridge_settings(linkage, &hinges, &cycles, fab)?;
            let kerf_half = 0.5 * settings.kerf_mm.value_mm;
            for ((kind, edges), radii) in kinds.iter().zip(&cycles).zip(&radii) {
                cut.push(gap_cycle_path(*kind, edges, rest, kerf_half, radii)?);
            }
            (settings, vec![DVec2::ZERO; linkage.triangles.len()])
        }
        JointStyle::Ring => {
            let settings = fit::ring_settings(linkage, fab)?;
            let kerf = settings.kerf_mm.value_mm;
            let material_mm = settings.hinge_width_mm.value_mm;
            let hole_diameter = settings
                .hole_diameter_mm
                .as_ref()
                .map_or(0.0, |h| h.value_mm);
            let (kerf_half, hole_radius) = (0.5 * kerf, 0.5 * hole_diameter);
            if !(hole_radius.is_finite() && hole_radius > kerf_half) {
                return Err(ExportError::HoleSmallerThanKerf {
                    hole_diameter_mm: hole_diameter,
                    kerf_mm: kerf,
                });
            }
            // Each part's kerf band plus a web of material as wide as the margin between parts.
            let shifts = ring_part_shifts(linkage, kerf + material_mm)?;
            let parts: Vec<([DVec2; 3], [bool; 3])> = linkage
                .triangles
                .iter()
                .zip(&shifts)
                .map(|(tri, &d)| {
                    (
                        tri.map(|v| rest[v] + d),
                        tri.map(|v| of_vertex[v].len() == 2),
                    )
                })
                .collect();
            for (t, &(corners, is_hinge)) in parts.iter().enumerate() {
                // The part on its own: corners 0, 1, 2 of a local vertex list.
                let edges: Vec<GapEdge> = (0..3)
                    .map(|k| GapEdge {
                        tri: t,
                        from: k,
                        to: (k + 1) % 3,
                    })
                    .collect();
                cut.push(gap_cycle_path(
                    GapKind::Triangle(t),
                    &edges,
                    &corners,
                    kerf_half,
                    &[0.0; 3],
                )?);
                let Some(centres) = ring_holes(corners, is_hinge, hole_radius, material_mm) else {
                    let largest = ring_hole_radius_largest(&parts, material_mm, hole_radius);
                    return Err(ExportError::TriangleTooSmallForHoles {
                        at: fit::tightest(linkage, t),
                        hole_diameter_mm: hole_diameter,
                        material_mm,
                        required_side_mm: fit::ring_side_required(hole_radius, material_mm),
                        hole_diameter_largest_mm: 2.0 * largest,
                    });
                };
                for centre in centres {
                    // The hole is removed material, so its path lies half a kerf inside it.
                    holes.push(Circle {
                        centre,
                        radius_mm: hole_radius - kerf_half,
                    });
                }
            }
            (settings, shifts)
        }
    };
    let parts = match fab.joint {
        JointStyle::Bridge => cut.iter().filter(|p| p.signed_area() > 0.0).count(),
        JointStyle::Ring => linkage.triangles.len(),
    };
    let shifted: Vec<[DVec2; 3]> = linkage
        .triangles
        .iter()
        .zip(&part_shift_mm)
        .map(|(t, &d)| t.map(|v| rest[v] + d))
        .collect();
    let mut engrave = Vec::new();
    if fab.engrave_labels {
        for (t, &corners) in shifted.iter().enumerate() {
            let text = t.to_string();
            let height_mm = label_height(corners, text.len());
            engrave.push(Label {
                text,
                centre: (corners[0] + corners[1] + corners[2]) / 3.0,
                height_mm,
            });
        }
    }

    let (offset_mm, size) = sheet_placement(&cut, &[], &holes, fab.sheet_size_mm)?;
    Ok(Pattern {
        width_mm: size.x,
        height_mm: size.y,
        offset_mm,
        cut: cut.iter().map(|p| p.translated(offset_mm)).collect(),
        holes: holes
            .into_iter()
            .map(|h| Circle {
                centre: h.centre + offset_mm,
                ..h
            })
            .collect(),
        rims: Vec::new(),
        score: Vec::new(),
        engrave: engrave
            .into_iter()
            .map(|l| Label {
                centre: l.centre + offset_mm,
                ..l
            })
            .collect(),
        parts,
        part_shift_mm,
        settings,
        seam: None,
    })
}
