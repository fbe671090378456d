//! Triangulations of the flat parameter domains of the corpus surfaces, each in a clean and in a CAD-like variant.
//!
//! A clean triangulation has nearly uniform, well-shaped triangles. A CAD-like one is what a
//! design tool exports for the same patch: a tensor or polar grid with graded spacing (the
//! step varies tenfold), long thin triangles where the grading is anisotropic, fans of
//! slivers around poles and fan-triangulated blocks. Both are deterministic functions of the
//! domain, so a surface evaluated on either lies exactly on the same analytic surface.

use glam::DVec2;
use std::f64::consts::PI;

/// Which triangulation of a corpus surface.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Triangulation {
    /// Nearly uniform, well-shaped triangles.
    Clean,
    /// Graded density (tenfold), slivers and fans, as design tools export.
    CadLike,
}

impl Triangulation {
    pub const ALL: [Triangulation; 2] = [Triangulation::Clean, Triangulation::CadLike];

    pub fn name(self) -> &'static str {
        match self {
            Triangulation::Clean => "clean",
            Triangulation::CadLike => "cad",
        }
    }
}

/// A flat parameter domain; lengths are about millimetres on the final surface, so that the
/// triangulations' spacings are close to the surface's edge lengths.
#[derive(Clone, Debug, PartialEq)]
pub enum Domain {
    /// The disk of `radius` around the origin, or the sector of it between the angles
    /// `gap / 2` and `2 pi - gap / 2` (a surface of revolution slit open from its rim to its
    /// pole) when `gap` is positive. Points are given in polar form (rho in [0, 1], angle).
    /// `ring_radius_mm` samples, at equal steps of rho from 0 to 1, the radius the ring at rho
    /// has on the surface, so that rings get as many vertices as their length needs.
    Polar {
        radius: f64,
        gap: f64,
        ring_radius_mm: Vec<f64>,
    },
    /// A union of the `blocks` of a grid of `columns` by `rows` blocks of `block` mm each
    /// (a rectangle, an L, a notched rectangle); points in mm from the lower left corner.
    Blocks {
        columns: usize,
        rows: usize,
        block: DVec2,
        /// Row-major, `rows` rows of `columns` flags.
        present: Vec<bool>,
    },
}

/// A triangulated parameter domain: points and counter-clockwise faces.
#[derive(Clone, Debug, PartialEq)]
pub struct DomainMesh {
    pub points: Vec<DVec2>,
    pub faces: Vec<[usize; 3]>,
}

/// Edge length of the clean triangulations, in mm of the parameter domain.
const CLEAN_SPACING: f64 = 2.8;
/// Smallest and largest grid step of the CAD-like triangulations (tenfold apart).
const CAD_STEP_MIN: f64 = 0.8;
const CAD_STEP_MAX: f64 = 8.0;
/// Vertex spacing along the rim of a CAD-like polar grid; inner rings keep the rim's count.
const CAD_RIM_STEP: f64 = 3.6;

impl Domain {
    pub fn triangulation(&self, kind: Triangulation) -> DomainMesh {
        match (self, kind) {
            (
                Domain::Polar {
                    radius,
                    gap,
                    ring_radius_mm,
                },
                Triangulation::Clean,
            ) => {
                let rings = (radius / CLEAN_SPACING).round().max(2.0) as usize;
                let radii: Vec<f64> = (1..=rings).map(|k| k as f64 / rings as f64).collect();
                let span = 2.0 * PI - gap;
                let counts: Vec<usize> = radii
                    .iter()
                    .map(|&rho| {
                        let length = span * sampled(ring_radius_mm, rho);
                        ((length / CLEAN_SPACING).round() as usize).max(3)
                    })
                    .collect();
                polar_mesh(&radii, &counts, *gap)
            }
            (
                Domain::Polar {
                    radius,
                    gap,
                    ring_radius_mm,
                },
                Triangulation::CadLike,
            ) => {
                // Rings graded from coarse at the pole to fine at the rim; a constant count of
                // vertices per ring, so the inner rings are fans of slivers.
                let steps = graded_steps(*radius, CAD_STEP_MAX, CAD_STEP_MIN);
                let mut radii = Vec::with_capacity(steps.len());
                let mut r = 0.0;
                for s in &steps {
                    r += s;
                    radii.push(r / radius);
                }
                let span = 2.0 * PI - gap;
                let rim_mm = sampled(ring_radius_mm, 1.0);
                let count = ((span * rim_mm / CAD_RIM_STEP).round() as usize).max(8);
                polar_mesh(&radii, &vec![count; radii.len()], *gap)
            }
            (
                Domain::Blocks {
                    columns,
                    rows,
                    block,
                    present,
                },
                kind,
            ) => blocks_mesh(*columns, *rows, *block, present, kind),
        }
    }
}

/// Linear interpolation of `samples` taken at equal steps over [0, 1].
fn sampled(samples: &[f64], t: f64) -> f64 {
    let n = samples.len() - 1;
    let x = t.clamp(0.0, 1.0) * n as f64;
    let i = (x.floor() as usize).min(n.saturating_sub(1));
    let f = x - i as f64;
    samples[i] * (1.0 - f) + samples[(i + 1).min(n)] * f
}

/// Steps that cover `length` exactly, growing geometrically from about `first` to about
/// `last` (either may be the larger); at least two steps.
fn graded_steps(length: f64, first: f64, last: f64) -> Vec<f64> {
    // With n steps the geometric sequence from `first` to `last` sums to about
    // n (last - first) / ln(last / first); pick n for `length`, then rescale.
    let mean = if (last - first).abs() < 1e-12 {
        first
    } else {
        (last - first) / (last / first).ln()
    };
    let n = ((length / mean).round() as usize).max(2);
    let ratio = (last / first).powf(1.0 / (n - 1) as f64);
    let raw: Vec<f64> = (0..n).map(|i| first * ratio.powi(i as i32)).collect();
    let sum: f64 = raw.iter().sum();
    raw.iter().map(|s| s * length / sum).collect()
}

/// Triangles between two rings (or arcs) walked counter-clockwise, `a` inside `b`, each a list
/// of (vertex, t) with t increasing from 0 to 1 at the same angles for both: the walk always
/// advances the ring whose next edge starts first, which keeps the triangles short.
fn stitch(a: &[(usize, f64)], b: &[(usize, f64)], faces: &mut Vec<[usize; 3]>) {
    let (mut i, mut o) = (0usize, 0usize);
    while i + 1 < a.len() || o + 1 < b.len() {
        let next_a = if i + 1 < a.len() {
            0.5 * (a[i].1 + a[i + 1].1)
        } else {
            f64::INFINITY
        };
        let next_b = if o + 1 < b.len() {
            0.5 * (b[o].1 + b[o + 1].1)
        } else {
            f64::INFINITY
        };
        if next_b <= next_a {
            faces.push([a[i].0, b[o].0, b[o + 1].0]);
            o += 1;
        } else {
            faces.push([a[i].0, b[o].0, a[i + 1].0]);
            i += 1;
        }
    }
}

/// Concentric rings at `radii` (fractions of 1, increasing, the last 1) with `counts`
/// vertices each around a centre vertex; points are (rho, angle). With `gap` > 0 the rings
/// are open arcs from `gap / 2` to `2 pi - gap / 2` (both ends are vertices).
fn polar_mesh(radii: &[f64], counts: &[usize], gap: f64) -> DomainMesh {
    let open = gap > 0.0;
    let (start, span) = if open {
        (0.5 * gap, 2.0 * PI - gap)
    } else {
        (0.0, 2.0 * PI)
    };
    let mut points = vec![DVec2::ZERO];
    let mut rings: Vec<Vec<(usize, f64)>> = Vec::with_capacity(radii.len());
    for (&rho, &n) in radii.iter().zip(counts) {
        let mut ring = Vec::with_capacity(n + 1);
        let first = points.len();
        let steps = if open { n - 1 } else { n };
        for j in 0..n {
            let t = j as f64 / steps as f64;
            points.push(DVec2::new(rho, start + span * t));
            ring.push((first + j, t));
        }
        if !open {
            ring.push((first, 1.0));
        }
        rings.push(ring);
    }
    let mut faces = Vec::new();
    let centre = [(0usize, 0.0), (0usize, 1.0)];
    // The centre is a single vertex: the first ring is a fan around it.
    for w in rings[0].windows(2) {
        faces.push([centre[0].0, w[0].0, w[1].0]);
    }
    for k in 1..rings.len() {
        stitch(&rings[k - 1], &rings[k], &mut faces);
    }
    DomainMesh { points, faces }
}

/// Grid lines of one axis: `cells` blocks of `block` mm, each split uniformly (clean) or with
/// a grading that alternates between fine-to-coarse and coarse-to-fine from block to block
/// (CAD-like, `fine_first` for the first block).
fn axis_lines(blocks: usize, block: f64, kind: Triangulation, fine_first: bool) -> Vec<f64> {
    let mut lines = vec![0.0];
    for b in 0..blocks {
        let steps = match kind {
            Triangulation::Clean => {
                let n = ((block / CLEAN_SPACING).round() as usize).max(1);
                vec![block / n as f64; n]
            }
            Triangulation::CadLike => {
                if (b % 2 == 0) == fine_first {
                    graded_steps(block, CAD_STEP_MIN, CAD_STEP_MAX)
                } else {
                    graded_steps(block, CAD_STEP_MAX, CAD_STEP_MIN)
                }
            }
        };
        let origin = b as f64 * block;
        let mut x = origin;
        for s in &steps[..steps.len() - 1] {
            x += s;
            lines.push(x);
        }
        lines.push(origin + block);
    }
    lines
}

/// A union of grid blocks triangulated on its grid lines: alternating diagonals (clean), or a
/// graded tensor grid with one diagonal direction and some 4 by 4 groups of small cells
/// replaced by a fan around their middle vertex (CAD-like).
fn blocks_mesh(
    columns: usize,
    rows: usize,
    block: DVec2,
    present: &[bool],
    kind: Triangulation,
) -> DomainMesh {
    let xs = axis_lines(columns, block.x, kind, true);
    let ys = axis_lines(rows, block.y, kind, false);
    let (nx, ny) = (xs.len() - 1, ys.len() - 1);
    let block_of = |lines: &[f64], i: usize, size: f64, count: usize| {
        ((0.5 * (lines[i] + lines[i + 1]) / size) as usize).min(count - 1)
    };
    let cell_present: Vec<bool> = (0..ny)
        .flat_map(|j| {
            let by = block_of(&ys, j, block.y, rows);
            let xs = &xs;
            (0..nx).map(move |i| present[by * columns + block_of(xs, i, block.x, columns)])
        })
        .collect();
    let node = |i: usize, j: usize| j * (nx + 1) + i;
    let mut faces = Vec::new();
    let mut covered = vec![false; nx * ny];
    if kind == Triangulation::CadLike {
        // Fans over 4 by 4 groups of small cells, every third group: the dense, high-valence
        // fans of a CAD export's trimmed patches.
        for gj in 0..ny / 4 {
            for gi in 0..nx / 4 {
                if (gi + 2 * gj) % 3 != 0 {
                    continue;
                }
                let (i0, j0) = (4 * gi, 4 * gj);
                let small = xs[i0 + 4] - xs[i0] < 4.0 * 2.5 * CAD_STEP_MIN
                    || ys[j0 + 4] - ys[j0] < 4.0 * 2.5 * CAD_STEP_MIN;
                let whole = (j0..j0 + 4).all(|j| (i0..i0 + 4).all(|i| cell_present[j * nx + i]));
                if !small || !whole {
                    continue;
                }
                let mut ring = Vec::with_capacity(16);
                ring.extend((0..4).map(|k| node(i0 + k, j0)));
                ring.extend((0..4).map(|k| node(i0 + 4, j0 + k)));
                ring.extend((0..4).map(|k| node(i0 + 4 - k, j0 + 4)));
                ring.extend((0..4).map(|k| node(i0, j0 + 4 - k)));
                let middle = node(i0 + 2, j0 + 2);
                for k in 0..ring.len() {
                    faces.push([middle, ring[k], ring[(k + 1) % ring.len()]]);
                }
                for j in j0..j0 + 4 {
                    for i in i0..i0 + 4 {
                        covered[j * nx + i] = true;
                    }
                }
            }
        }
    }
    for j in 0..ny {
        for i in 0..nx {
            if !cell_present[j * nx + i] || covered[j * nx + i] {
                continue;
            }
            let (a, b, c, d) = (
                node(i, j),
                node(i + 1, j),
                node(i + 1, j + 1),
                node(i, j + 1),
            );
            let alternate = kind == Triangulation::Clean && (i + j) % 2 == 1;
            if alternate {
                faces.push([a, b, d]);
                faces.push([b, c, d]);
            } else {
                faces.push([a, b, c]);
                faces.push([a, c, d]);
            }
        }
    }
    let points: Vec<DVec2> = (0..=ny)
        .flat_map(|j| {
            let xs = &xs;
            let y = ys[j];
            (0..=nx).map(move |i| DVec2::new(xs[i], y))
        })
        .collect();
    compacted(points, faces)
}

/// Drops the points no face uses and renumbers the faces, keeping the order of the rest.
fn compacted(points: Vec<DVec2>, mut faces: Vec<[usize; 3]>) -> DomainMesh {
    let mut index = vec![usize::MAX; points.len()];
    for f in &faces {
        for &v in f {
            index[v] = 0;
        }
    }
    let mut kept = Vec::new();
    for (v, p) in points.into_iter().enumerate() {
        if index[v] == 0 {
            index[v] = kept.len();
            kept.push(p);
        }
    }
    for f in &mut faces {
        *f = f.map(|v| index[v]);
    }
    DomainMesh {
        points: kept,
        faces,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn signed_area(m: &DomainMesh, f: [usize; 3], polar: bool) -> f64 {
        let p = f.map(|v| {
            let q = m.points[v];
            if polar {
                DVec2::new(q.x * q.y.cos(), q.x * q.y.sin())
            } else {
                q
            }
        });
        0.5 * (p[1] - p[0]).perp_dot(p[2] - p[0])
    }

    /// Every face is counter-clockwise with positive area, and the faces tile the domain.
    fn assert_tiles(domain: &Domain, area: f64) {
        let polar = matches!(domain, Domain::Polar { .. });
        let scale = match domain {
            Domain::Polar { radius, .. } => radius * radius,
            Domain::Blocks { .. } => 1.0,
        };
        for kind in Triangulation::ALL {
            let m = domain.triangulation(kind);
            let mut total = 0.0;
            for &f in &m.faces {
                let a = signed_area(&m, f, polar) * scale;
                assert!(a > 0.0, "{kind:?}: face {f:?} has area {a}");
                total += a;
            }
            assert!(
                (total - area).abs() < 0.01 * area,
                "{kind:?}: area {total} of {area}"
            );
        }
    }

    #[test]
    fn polar_domains_tile_the_disk_and_the_slit_disk() {
        let ring_radius_mm: Vec<f64> = (0..=8).map(|k| 50.0 * k as f64 / 8.0).collect();
        let disk = Domain::Polar {
            radius: 50.0,
            gap: 0.0,
            ring_radius_mm: ring_radius_mm.clone(),
        };
        assert_tiles(&disk, PI * 2500.0);
        // The polygon inscribed in the circle loses a little area; the tolerance covers it.
        let gap = 0.3;
        let slit = Domain::Polar {
            radius: 50.0,
            gap,
            ring_radius_mm,
        };
        assert_tiles(&slit, (PI - 0.5 * gap) * 2500.0);
    }

    #[test]
    fn block_domains_tile_an_l_shape() {
        let block = DVec2::new(40.0, 30.0);
        let domain = Domain::Blocks {
            columns: 2,
            rows: 2,
            block,
            present: vec![true, true, true, false],
        };
        assert_tiles(&domain, 3.0 * block.x * block.y);
    }

    #[test]
    fn cad_like_grids_grade_tenfold_and_have_fans() {
        let steps = graded_steps(60.0, CAD_STEP_MIN, CAD_STEP_MAX);
        let (lo, hi) = steps
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(l, h), &s| (l.min(s), h.max(s)));
        assert!((hi / lo - 10.0).abs() < 0.5, "{lo} .. {hi}");
        assert!((steps.iter().sum::<f64>() - 60.0).abs() < 1e-9);
        let m = Domain::Blocks {
            columns: 2,
            rows: 2,
            block: DVec2::new(50.0, 50.0),
            present: vec![true; 4],
        }
        .triangulation(Triangulation::CadLike);
        let mut valence = vec![0usize; m.points.len()];
        for f in &m.faces {
            for &v in f {
                valence[v] += 1;
            }
        }
        assert_eq!(valence.iter().max(), Some(&16), "a fan middle has 16 faces");
    }
}
