//! Kerf, hinge width and hole diameter: the values the user left open, chosen to fit the design's triangles, and the limits every given value is checked against.
//!
//! A bridge is the material joining two triangles at their hinge. Its cut paths go round a
//! kept region on each side of the hinge (in the two gaps that meet there); the bridge is as
//! wide as the two kept radii together, measured through the hinge. A kept radius may reach
//! at most `ROOM_FRACTION` of the way from the hinge to the nearest other edge of its gap
//! (less the half kerf), so the kept regions of different hinges never meet and no cut path
//! can cross itself. Where one side has little room (the centre of a nearly closed opening,
//! where three hinges crowd together), the bridge moves into the other side (the narrow tip
//! of the neighbouring opening), which has room for the whole width.
//!
//! Every web of material between two cut paths is then at least `kerf + WEB_MARGIN_OF_KERF *
//! kerf` wide between their centre lines: at a bridge the thinnest web crosses a triangle's
//! 60 degree corner where the cuts leave its edges, at least sqrt(3)/2 of the larger kept
//! radius plus the half kerf, that is sqrt(3)/4 (w + k) >= sqrt(3) k for a bridge of at least
//! `HINGE_WIDTH_MIN_KERFS` kerfs; ring parts keep the hinge width plus a kerf apart.

use super::ExportError;
use super::pattern::{GAP_ANGLE_MIN_RAD, GapEdge, GapKind, ccw_angle};
use crate::linkage::Linkage;
use crate::params::{FabricationParams, JointStyle};
use glam::DVec2;
use std::collections::BTreeMap;

/// A kept region may reach this fraction of the distance from its hinge to the nearest other
/// edge of its gap, so two regions, or a region and an edge, always keep a slot between them.
pub const ROOM_FRACTION: f64 = 0.45;

/// Every web of material between two cuts keeps at least this many kerfs of material.
pub const WEB_MARGIN_OF_KERF: f64 = 0.5;

/// Bridges and ring margins narrower than this many kerfs would leave a web thinner than the
/// kerf plus its margin at the triangle corners beside them.
pub const HINGE_WIDTH_MIN_KERFS: f64 = 3.0;

/// The kerf of a CO2 laser cutting sheet material, used when the triangles are large enough.
pub const KERF_DEFAULT_MM: f64 = 0.1;

/// Below 25 kerfs of triangle side the default kerf shrinks with the triangles (fibre and
/// ultra-short-pulse lasers, which cut stents with kerfs of micrometres).
const KERF_PER_SIDE: f64 = 1.0 / 25.0;

/// Default bridge width relative to the smallest triangle side: stiff enough to hold the
/// sheet together, thin enough to bend before the triangles do.
const BRIDGE_PER_SIDE: f64 = 0.15;

/// Default ring margin (material round holes and between parts) relative to the smallest side.
const RING_MARGIN_PER_SIDE: f64 = 0.08;

/// Chosen values stay this fraction below the limit they were chosen under.
const SAFETY: f64 = 0.8;

/// One fabrication size as used, and where it came from.
#[derive(Clone, Debug, PartialEq, serde::Serialize, utoipa::ToSchema)]
pub struct Setting {
    pub value_mm: f64,
    /// True when the user gave no value and the pattern chose this one.
    pub chosen: bool,
    /// Why this value: "given", or the rule that chose it.
    pub why: String,
}

impl Setting {
    fn given(value_mm: f64) -> Self {
        Self {
            value_mm,
            chosen: false,
            why: "given".into(),
        }
    }

    fn chosen(value_mm: f64, why: String) -> Self {
        Self {
            value_mm,
            chosen: true,
            why,
        }
    }
}

/// The fabrication sizes a pattern was cut with, for `report.json`.
#[derive(Clone, Debug, PartialEq, serde::Serialize, utoipa::ToSchema)]
pub struct FabricationSettings {
    pub kerf_mm: Setting,
    pub hinge_width_mm: Setting,
    /// Ring joints only.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hole_diameter_mm: Option<Setting>,
    /// Every two cut paths are at least this far apart (centre line to centre line): the kerf
    /// plus the web of material that must remain.
    pub cut_spacing_min_mm: f64,
    /// Bridge joints: the largest distance of a bridge's middle from its hinge, where the
    /// opening next to it had no room for a centred bridge (0 when every bridge is centred).
    pub bridge_offset_max_mm: f64,
}

/// Where a size does not fit: the triangle at the tightest spot, for error messages.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tightest {
    pub triangle: usize,
    /// Its shortest side.
    pub side_mm: f64,
    /// Its centroid in the deployed state (the input's frame, millimetres).
    pub position_mm: [f64; 3],
}

impl std::fmt::Display for Tightest {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let [x, y, z] = self.position_mm;
        write!(
            f,
            "triangle {} (side {:.4} mm, deployed at ({x:.3}, {y:.3}, {z:.3}) mm)",
            self.triangle, self.side_mm
        )
    }
}

fn shortest_side(linkage: &Linkage, t: usize) -> f64 {
    let c = linkage.triangles[t].map(|v| linkage.vertices_rest[v]);
    (0..3)
        .map(|k| (c[(k + 1) % 3] - c[k]).length())
        .fold(f64::INFINITY, f64::min)
}

/// The index and shortest side of the smallest rest triangle.
fn smallest_triangle(linkage: &Linkage) -> (usize, f64) {
    (0..linkage.triangles.len())
        .map(|t| (t, shortest_side(linkage, t)))
        .fold(
            (0, f64::INFINITY),
            |best, x| if x.1 < best.1 { x } else { best },
        )
}

pub(super) fn tightest(linkage: &Linkage, triangle: usize) -> Tightest {
    let p = linkage.triangles[triangle]
        .iter()
        .map(|&v| {
            linkage
                .vertices_deployed
                .get(v)
                .copied()
                .unwrap_or_default()
        })
        .fold(glam::DVec3::ZERO, |s, p| s + p)
        / 3.0;
    Tightest {
        triangle,
        side_mm: shortest_side(linkage, triangle),
        position_mm: p.to_array(),
    }
}

/// One side of a hinge: the junction of a gap cycle at the hinge vertex.
#[derive(Clone, Copy, Debug)]
struct Side {
    cycle: usize,
    junction: usize,
    /// Distance from the hinge to the nearest edge of this gap that does not end at the hinge.
    clearance_mm: f64,
    /// The largest kerf whose offset edges meet no further than half way along the shorter
    /// of the two edges at the hinge (a narrow gap's cut stops where it is a kerf wide).
    kerf_max_mm: f64,
}

/// The room for a bridge at one hinge.
#[derive(Clone, Copy, Debug)]
pub(super) struct Hinge {
    /// The smaller of its two triangles, named in errors.
    triangle: usize,
    sides: [Side; 2],
}

impl Hinge {
    /// The room of each side for a kept radius, given the kerf.
    fn rooms(&self, kerf_mm: f64) -> [f64; 2] {
        self.sides
            .map(|s| ROOM_FRACTION * s.clearance_mm - 0.5 * kerf_mm)
    }

    /// The widest kerf that still leaves room (possibly none) on both sides.
    fn kerf_max(&self) -> f64 {
        self.sides
            .iter()
            .map(|s| (2.0 * ROOM_FRACTION * s.clearance_mm).min(s.kerf_max_mm))
            .fold(f64::INFINITY, f64::min)
    }
}

pub(super) fn distance_to_segment(p: DVec2, a: DVec2, b: DVec2) -> f64 {
    let ab = b - a;
    let t = ((p - a).dot(ab) / ab.length_squared().max(f64::MIN_POSITIVE)).clamp(0.0, 1.0);
    (p - a - t * ab).length()
}

/// Every hinge of the bridge pattern with its two sides, from the gap cycles.
pub(super) fn hinges(
    linkage: &Linkage,
    of_vertex: &[Vec<usize>],
    kinds: &[GapKind],
    cycles: &[Vec<GapEdge>],
    fab: &FabricationParams,
) -> Result<Vec<Hinge>, ExportError> {
    let rest = &linkage.vertices_rest;
    let mut sides: BTreeMap<usize, Vec<Side>> = BTreeMap::new();
    for (c, edges) in cycles.iter().enumerate() {
        let n = edges.len();
        for i in 0..n {
            let (e_in, e_out) = (&edges[i], &edges[(i + 1) % n]);
            if e_in.tri == e_out.tri {
                continue;
            }
            let v = e_in.to;
            let p = rest[v];
            let clearance_mm = edges
                .iter()
                .filter(|e| e.from != v && e.to != v)
                .map(|e| distance_to_segment(p, rest[e.from], rest[e.to]))
                .fold(f64::INFINITY, f64::min);
            let (d_in, d_out) = (rest[e_in.to] - rest[e_in.from], rest[e_out.to] - p);
            let gap = ccw_angle(-d_in, d_out);
            if gap < GAP_ANGLE_MIN_RAD {
                // The two triangles touch along their edges: there is nothing to cut out here.
                return Err(ExportError::GapTooNarrow {
                    gap: kinds[c],
                    vertex: v,
                    kerf_mm: fab.kerf_mm.unwrap_or(KERF_DEFAULT_MM),
                });
            }
            let shorter = d_in.length().min(d_out.length());
            let kerf_max_mm = if gap >= std::f64::consts::PI {
                f64::INFINITY
            } else {
                shorter * (0.5 * gap).tan()
            };
            sides.entry(v).or_default().push(Side {
                cycle: c,
                junction: i,
                clearance_mm,
                kerf_max_mm,
            });
        }
    }
    sides
        .into_iter()
        .map(|(vertex, s)| {
            let [a, b] = s[..] else {
                return Err(ExportError::MalformedLinkage {
                    reason: format!(
                        "hinge {vertex} borders {} gaps; a hinge has a gap on each side",
                        s.len()
                    ),
                });
            };
            let triangle = of_vertex[vertex]
                .iter()
                .copied()
                .min_by(|&x, &y| shortest_side(linkage, x).total_cmp(&shortest_side(linkage, y)))
                .unwrap_or(0);
            Ok(Hinge {
                triangle,
                sides: [a, b],
            })
        })
        .collect()
}

/// The hinge minimising `f`, with its value.
fn tightest_hinge(hinges: &[Hinge], f: impl Fn(&Hinge) -> f64) -> Option<(&Hinge, f64)> {
    hinges
        .iter()
        .map(|h| (h, f(h)))
        .min_by(|a, b| a.1.total_cmp(&b.1))
}

/// The kerf a user left open: a CO2 laser's unless the triangles are small, and never more
/// than `upper` allows (scaled by `SAFETY`).
fn default_kerf(side_min: f64, upper: f64) -> (f64, String) {
    let by_side = KERF_PER_SIDE * side_min;
    let limited = SAFETY * upper;
    if limited < KERF_DEFAULT_MM.min(by_side) {
        (
            limited,
            format!(
                "{SAFETY} of the widest kerf ({upper:.6} mm) that leaves a bridge at the tightest \
                 hinge; a cutter with this kerf or less is needed"
            ),
        )
    } else if by_side < KERF_DEFAULT_MM {
        (
            by_side,
            format!(
                "1/25 of the smallest triangle side ({side_min:.6} mm): a fine laser's kerf at \
                 this scale; a cutter with this kerf or less is needed"
            ),
        )
    } else {
        (
            KERF_DEFAULT_MM,
            format!("{KERF_DEFAULT_MM} mm, a CO2 laser's kerf"),
        )
    }
}

/// The settings of a bridge pattern and every hinge's kept radius on each side
/// (`radii[cycle][junction]`, zero at free corners).
pub(super) fn bridge_settings(
    linkage: &Linkage,
    hinges: &[Hinge],
    cycles: &[Vec<GapEdge>],
    fab: &FabricationParams,
) -> Result<(FabricationSettings, Vec<Vec<f64>>), ExportError> {
    let (_, side_min) = smallest_triangle(linkage);
    let Some((_, kerf_max)) = tightest_hinge(hinges, Hinge::kerf_max) else {
        // No hinge at all: every triangle is its own part and only the kerf matters.
        let kerf = match fab.kerf_mm {
            Some(k) => Setting::given(k),
            None => {
                let (k, why) = default_kerf(side_min, f64::INFINITY);
                Setting::chosen(k, why)
            }
        };
        let spacing = (1.0 + WEB_MARGIN_OF_KERF) * kerf.value_mm;
        let width = match fab.hinge_width_mm {
            Some(w) => Setting::given(w),
            None => Setting::chosen(0.0, "the linkage has no hinges".into()),
        };
        return Ok((
            FabricationSettings {
                kerf_mm: kerf,
                hinge_width_mm: width,
                hole_diameter_mm: None,
                cut_spacing_min_mm: spacing,
                bridge_offset_max_mm: 0.0,
            },
            cycles.iter().map(|c| vec![0.0; c.len()]).collect(),
        ));
    };
    // The widest bridge every hinge holds with kerf k is min over hinges of (P - k).
    let room_sum = |h: &Hinge| ROOM_FRACTION * (h.sides[0].clearance_mm + h.sides[1].clearance_mm);
    let (tight_sum, p_min) = tightest_hinge(hinges, room_sum).unwrap_or((&hinges[0], 0.0));
    let kerf = match fab.kerf_mm {
        Some(k) => {
            if let Some(w) = fab
                .hinge_width_mm
                .filter(|&w| w < HINGE_WIDTH_MIN_KERFS * k)
            {
                return Err(ExportError::HingeNarrowerThanKerfs {
                    hinge_width_mm: w,
                    kerf_mm: k,
                    smallest_mm: HINGE_WIDTH_MIN_KERFS * k,
                });
            }
            // The largest kerf that leaves room on both sides of every hinge and, with the
            // bridge (given, or at least 3 kerfs), still fits every hinge.
            let (h_room, room_largest) =
                tightest_hinge(hinges, Hinge::kerf_max).unwrap_or((tight_sum, 0.0));
            // (A given bridge too wide for the kerf is the bridge's error, below.)
            let bridge_largest = match fab.hinge_width_mm {
                Some(w) => w / HINGE_WIDTH_MIN_KERFS,
                None => p_min / (1.0 + HINGE_WIDTH_MIN_KERFS),
            };
            let (h, largest) = if room_largest <= bridge_largest {
                (h_room, room_largest)
            } else {
                (tight_sum, bridge_largest)
            };
            if k > largest {
                return Err(ExportError::KerfTooWide {
                    kerf_mm: k,
                    largest_mm: largest.max(0.0),
                    at: tightest(linkage, h.triangle),
                });
            }
            Setting::given(k)
        }
        None => {
            let upper = match fab.hinge_width_mm {
                Some(w) => kerf_max.min(p_min - w).min(w / HINGE_WIDTH_MIN_KERFS),
                None => kerf_max.min(p_min / (1.0 + HINGE_WIDTH_MIN_KERFS)),
            };
            if upper.is_nan() || upper <= 0.0 {
                // Only a given hinge width can leave no kerf at all (degenerate gaps are
                // reported by the path construction).
                let w = fab.hinge_width_mm.unwrap_or(0.0);
                return Err(ExportError::HingeTooWide {
                    hinge_width_mm: w,
                    largest_mm: (p_min - KERF_DEFAULT_MM.min(KERF_PER_SIDE * side_min)).max(0.0),
                    at: tightest(linkage, tight_sum.triangle),
                });
            }
            let (k, why) = default_kerf(side_min, upper);
            Setting::chosen(k, why)
        }
    };
    let k = kerf.value_mm;
    let width_largest = p_min - k;
    let width_smallest = HINGE_WIDTH_MIN_KERFS * k;
    let width = match fab.hinge_width_mm {
        Some(w) => {
            if w > width_largest {
                return Err(ExportError::HingeTooWide {
                    hinge_width_mm: w,
                    largest_mm: width_largest.max(0.0),
                    at: tightest(linkage, tight_sum.triangle),
                });
            }
            if w < width_smallest {
                return Err(ExportError::HingeNarrowerThanKerfs {
                    hinge_width_mm: w,
                    kerf_mm: k,
                    smallest_mm: width_smallest,
                });
            }
            Setting::given(w)
        }
        None => {
            let by_side = BRIDGE_PER_SIDE * side_min;
            let limited = SAFETY * width_largest;
            if by_side <= limited && by_side >= width_smallest {
                Setting::chosen(
                    by_side,
                    format!("{BRIDGE_PER_SIDE} of the smallest triangle side ({side_min:.6} mm)"),
                )
            } else if limited >= width_smallest && limited < by_side {
                Setting::chosen(
                    limited,
                    format!(
                        "{SAFETY} of the widest bridge ({width_largest:.6} mm) that fits the \
                         tightest hinge, at {}",
                        tightest(linkage, tight_sum.triangle)
                    ),
                )
            } else {
                // The chosen kerf guarantees room for this.
                Setting::chosen(
                    width_smallest,
                    format!(
                        "{HINGE_WIDTH_MIN_KERFS} kerfs, the narrowest bridge that keeps every web \
                         of material at least the kerf plus its margin"
                    ),
                )
            }
        }
    };
    let w = width.value_mm;
    let mut radii: Vec<Vec<f64>> = cycles.iter().map(|c| vec![0.0; c.len()]).collect();
    let mut offset_max: f64 = 0.0;
    for h in hinges {
        let rooms = h.rooms(k);
        // The side with less room takes what it can of half the width, the other the rest.
        let small = usize::from(rooms[1] < rooms[0]);
        let t_small = (0.5 * w).min(rooms[small]).max(0.0);
        let t_large = w - t_small;
        offset_max = offset_max.max(0.5 * (t_large - t_small));
        let (s, l) = (h.sides[small], h.sides[1 - small]);
        radii[s.cycle][s.junction] = t_small;
        radii[l.cycle][l.junction] = t_large;
    }
    Ok((
        FabricationSettings {
            kerf_mm: kerf,
            hinge_width_mm: width,
            hole_diameter_mm: None,
            cut_spacing_min_mm: (1.0 + WEB_MARGIN_OF_KERF) * k,
            bridge_offset_max_mm: offset_max,
        },
        radii,
    ))
}

/// Side an equilateral triangle needs for three ring holes of `hole_radius` with `margin`
/// of material round each (pairwise and to the edges).
pub(super) fn ring_side_required(hole_radius: f64, margin: f64) -> f64 {
    2.0 * 3f64.sqrt() * (hole_radius + margin) + 2.0 * hole_radius + margin
}

/// The settings of a ring pattern (holes are checked per triangle by the construction).
pub(super) fn ring_settings(
    linkage: &Linkage,
    fab: &FabricationParams,
) -> Result<FabricationSettings, ExportError> {
    debug_assert_eq!(fab.joint, JointStyle::Ring);
    let (t_min, side_min) = smallest_triangle(linkage);
    // The largest kerf with a margin and a hole that fit the smallest triangle: margin 3 k and
    // hole radius k need about 18.8 k of side.
    let kerf_largest = side_min / (ring_side_required(1.0, HINGE_WIDTH_MIN_KERFS) + 1.0);
    let kerf = match fab.kerf_mm {
        Some(k) => Setting::given(k),
        None => {
            let (k, why) = default_kerf(side_min, kerf_largest);
            Setting::chosen(k, why)
        }
    };
    let k = kerf.value_mm;
    let width_smallest = HINGE_WIDTH_MIN_KERFS * k;
    let width = match fab.hinge_width_mm {
        Some(w) if w < width_smallest => {
            return Err(ExportError::HingeNarrowerThanKerfs {
                hinge_width_mm: w,
                kerf_mm: k,
                smallest_mm: width_smallest,
            });
        }
        Some(w) => Setting::given(w),
        None if RING_MARGIN_PER_SIDE * side_min >= width_smallest => Setting::chosen(
            RING_MARGIN_PER_SIDE * side_min,
            format!("{RING_MARGIN_PER_SIDE} of the smallest triangle side ({side_min:.6} mm)"),
        ),
        None => Setting::chosen(
            width_smallest,
            format!(
                "{HINGE_WIDTH_MIN_KERFS} kerfs, the narrowest margin that keeps every web of \
                 material at least the kerf plus its margin"
            ),
        ),
    };
    let m = width.value_mm;
    let hole = match fab.hole_diameter_mm {
        Some(d) => Setting::given(d),
        None => {
            // The largest radius the smallest triangle holds with this margin.
            let r_max = (side_min - (2.0 * 3f64.sqrt() + 1.0) * m) / (2.0 * 3f64.sqrt() + 2.0);
            if r_max.is_nan() || SAFETY * r_max <= 0.5 * k {
                return Err(ExportError::TriangleTooSmallForHoles {
                    at: tightest(linkage, t_min),
                    hole_diameter_mm: 2.0 * r_max.max(0.0),
                    material_mm: m,
                    required_side_mm: ring_side_required(0.5 * k, m),
                    hole_diameter_largest_mm: 2.0 * r_max.max(0.0),
                });
            }
            Setting::chosen(
                2.0 * SAFETY * r_max,
                format!(
                    "{SAFETY} of the largest hole that the smallest triangle (side \
                     {side_min:.6} mm) holds with the margin"
                ),
            )
        }
    };
    Ok(FabricationSettings {
        kerf_mm: kerf,
        hinge_width_mm: width,
        hole_diameter_mm: Some(hole),
        cut_spacing_min_mm: (1.0 + WEB_MARGIN_OF_KERF) * k,
        bridge_offset_max_mm: 0.0,
    })
}
