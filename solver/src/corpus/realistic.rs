//! The realistic corpus: named design surfaces of about 100 mm (vases, bells, multi-domes, towers, shells with corners, bumps, hanging sheets), each in a clean and a CAD-like triangulation, with the verdict each should get.
//!
//! Every surface is an analytic map from a flat parameter domain (`domain`), so both
//! triangulations put their vertices exactly on the same surface and differ only in how it is
//! cut into triangles. Sizes are what design tools export: about 900 to 3400 vertices, edges
//! from 0.8 to about 8.6 mm in the CAD-like variant. Surfaces of revolution are reparametrised
//! by arc length of their profile, so a clean triangulation is uniform on the surface, not only
//! in the parameter domain.

use crate::corpus::domain::{Domain, Triangulation};
use crate::corpus::membrane::Membrane;
use crate::input::formats::obj_bytes;
use crate::mesh::TriMesh;
use crate::params::Deployment;
use glam::{DVec2, DVec3};
use std::f64::consts::PI;

/// What the pipeline should conclude about a surface at the default parameters.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verdict {
    /// Feasible as given: positive mean curvature everywhere, scale ratio within the limit.
    Feasible,
    /// Has regions of mean curvature at or below the repair threshold (a dimple, a saddle
    /// valley); feasible after the repair.
    NeedsRepair,
}

impl Verdict {
    pub fn name(self) -> &'static str {
        match self {
            Verdict::Feasible => "feasible",
            Verdict::NeedsRepair => "needs repair",
        }
    }
}

/// How a surface is made from its parameter domain.
#[derive(Clone, Copy, Debug)]
enum Shape {
    /// A profile curve t in [0, 1] -> (r, z) turned around the z axis. On a polar domain the
    /// profile starts on the axis (r(0) = 0, a pole) and rho is its arc length fraction; on a
    /// one-block domain of `width` by `height` mm the block's x is the angle and y the arc
    /// length fraction (a tube cut open along a seam).
    Revolution { profile: fn(f64) -> (f64, f64) },
    /// A map of the unit disk (rho, angle) to the surface.
    Disk { point: fn(f64, f64) -> DVec3 },
    /// A membrane over a block footprint: the point (x, y, z(x, y, m)) where m is the
    /// membrane's normalised height there.
    Membrane { height: fn(DVec2, f64) -> f64 },
}

/// One named corpus surface.
#[derive(Clone, Debug)]
pub struct Surface {
    pub name: &'static str,
    /// One line: what it is and what it exercises.
    pub description: &'static str,
    pub deployment: Deployment,
    pub verdict: Verdict,
    shape: Shape,
    /// The footprint of a `Disk` shape in mm (its radius, for ring lengths) or the domain of
    /// the other shapes: see `domain`.
    layout: Layout,
}

#[derive(Clone, Copy, Debug)]
enum Layout {
    /// A polar domain; `gap` radians are left open along a seam (0: a whole disk); `radius_mm`
    /// is the rim radius of a `Disk` shape (revolutions measure their own).
    Polar { gap: f64, radius_mm: f64 },
    /// A tube cut open along a seam, the seam's opening `gap` radians wide.
    Tube { gap: f64 },
    /// Blocks of `block` mm, `columns` by `rows`, present where `mask` has a 1 (row-major,
    /// bottom row first, at most 8 by 8).
    Blocks {
        columns: usize,
        rows: usize,
        block: f64,
        mask: u64,
    },
}

/// Samples of a profile per unit of t, for its arc length table.
const PROFILE_SAMPLES: usize = 1024;

/// A profile's arc length table: t at equal steps, cumulative length.
struct ArcLength {
    lengths: Vec<f64>,
}

impl ArcLength {
    fn new(profile: fn(f64) -> (f64, f64)) -> Self {
        let mut lengths = Vec::with_capacity(PROFILE_SAMPLES + 1);
        let mut total = 0.0;
        let mut previous = DVec2::from(profile(0.0));
        lengths.push(0.0);
        for k in 1..=PROFILE_SAMPLES {
            let p = DVec2::from(profile(k as f64 / PROFILE_SAMPLES as f64));
            total += (p - previous).length();
            lengths.push(total);
            previous = p;
        }
        Self { lengths }
    }

    fn total(&self) -> f64 {
        self.lengths[PROFILE_SAMPLES]
    }

    /// The profile parameter t at which the arc length is `fraction` of the total.
    fn parameter_at(&self, fraction: f64) -> f64 {
        let target = fraction.clamp(0.0, 1.0) * self.total();
        let k = self
            .lengths
            .partition_point(|&l| l < target)
            .clamp(1, PROFILE_SAMPLES);
        let (l0, l1) = (self.lengths[k - 1], self.lengths[k]);
        let f = if l1 > l0 {
            (target - l0) / (l1 - l0)
        } else {
            0.0
        };
        (k as f64 - 1.0 + f) / PROFILE_SAMPLES as f64
    }
}

impl Surface {
    /// The parameter domain of the surface.
    fn domain(&self) -> Domain {
        match (self.layout, self.shape) {
            (Layout::Polar { gap, .. }, Shape::Revolution { profile }) => {
                let arc = ArcLength::new(profile);
                Domain::Polar {
                    radius: arc.total(),
                    gap,
                    ring_radius_mm: (0..=64)
                        .map(|k| profile(arc.parameter_at(k as f64 / 64.0)).0)
                        .collect(),
                }
            }
            (Layout::Polar { gap, radius_mm }, _) => Domain::Polar {
                radius: radius_mm,
                gap,
                ring_radius_mm: (0..=64).map(|k| radius_mm * k as f64 / 64.0).collect(),
            },
            (Layout::Tube { gap }, shape) => {
                let Shape::Revolution { profile } = shape else {
                    unreachable!("a tube is a surface of revolution")
                };
                let arc = ArcLength::new(profile);
                let mean_radius = (0..=64).map(|k| profile(k as f64 / 64.0).0).sum::<f64>() / 65.0;
                Domain::Blocks {
                    columns: 1,
                    rows: 1,
                    block: DVec2::new((2.0 * PI - gap) * mean_radius, arc.total()),
                    present: vec![true],
                }
            }
            (
                Layout::Blocks {
                    columns,
                    rows,
                    block,
                    mask,
                },
                _,
            ) => Domain::Blocks {
                columns,
                rows,
                block: DVec2::splat(block),
                present: (0..rows * columns).map(|k| mask >> k & 1 == 1).collect(),
            },
        }
    }

    /// The surface in the given triangulation, in millimetres.
    pub fn mesh(&self, triangulation: Triangulation) -> TriMesh {
        let domain = self.domain();
        let flat = domain.triangulation(triangulation);
        let positions: Vec<DVec3> = match (self.shape, &domain) {
            (Shape::Revolution { profile }, Domain::Polar { .. }) => {
                let arc = ArcLength::new(profile);
                flat.points
                    .iter()
                    .map(|p| {
                        let (r, z) = profile(arc.parameter_at(p.x));
                        DVec3::new(r * p.y.cos(), r * p.y.sin(), z)
                    })
                    .collect()
            }
            (Shape::Revolution { profile }, Domain::Blocks { block, .. }) => {
                let Layout::Tube { gap } = self.layout else {
                    unreachable!("a surface of revolution on blocks is a tube")
                };
                let arc = ArcLength::new(profile);
                flat.points
                    .iter()
                    .map(|p| {
                        let angle = 0.5 * gap + (2.0 * PI - gap) * p.x / block.x;
                        let (r, z) = profile(arc.parameter_at(p.y / block.y));
                        DVec3::new(r * angle.cos(), r * angle.sin(), z)
                    })
                    .collect()
            }
            (Shape::Disk { point }, _) => flat.points.iter().map(|p| point(p.x, p.y)).collect(),
            (
                Shape::Membrane { height },
                Domain::Blocks {
                    columns,
                    rows,
                    block,
                    present,
                },
            ) => {
                let membrane = Membrane::new(*columns, *rows, *block, present);
                flat.points
                    .iter()
                    .map(|&p| DVec3::new(p.x, p.y, height(p, membrane.height(p))))
                    .collect()
            }
            (Shape::Membrane { .. }, Domain::Polar { .. }) => {
                unreachable!("membranes are solved on block footprints")
            }
        };
        TriMesh::new(positions, flat.faces)
    }
}

impl Surface {
    /// The surface as an OBJ file (millimetres), its name, triangulation, deployment and
    /// expected verdict in the header comments.
    pub fn obj_bytes(&self, triangulation: Triangulation) -> Vec<u8> {
        let mesh = self.mesh(triangulation);
        let mut out = format!(
            "# auxetic example {} ({} triangulation): {}\n# units mm; deployment {}; expected verdict at the default parameters: {}\n",
            self.name,
            triangulation.name(),
            self.description,
            self.deployment.name(),
            self.verdict.name()
        )
        .into_bytes();
        out.extend(obj_bytes(&mesh.positions, &mesh.faces));
        out
    }
}

/// Every corpus surface, in a fixed order.
pub fn surfaces() -> Vec<Surface> {
    vec![
        Surface {
            name: "vase",
            description: "tall bulging vase, 110 mm, a tube cut open along a seam",
            deployment: Deployment::Inflation,
            verdict: Verdict::Feasible,
            shape: Shape::Revolution { profile: vase },
            layout: Layout::Tube { gap: 0.12 },
        },
        Surface {
            name: "lampshade",
            description: "conical lampshade, 44 to 28 mm radius, a developable tube cut open along a seam",
            deployment: Deployment::Inflation,
            verdict: Verdict::Feasible,
            shape: Shape::Revolution { profile: lampshade },
            layout: Layout::Tube { gap: 0.12 },
        },
        Surface {
            name: "bowl",
            description: "deep elliptic bowl, 108 mm across, slit open from rim to pole",
            deployment: Deployment::Inflation,
            verdict: Verdict::Feasible,
            shape: Shape::Revolution { profile: bowl },
            layout: Layout::Polar {
                gap: 0.5,
                radius_mm: 0.0,
            },
        },
        Surface {
            name: "bell",
            description: "bell, 62 mm tall, with a round crown and a flared rim, slit open from rim to crown",
            deployment: Deployment::Inflation,
            verdict: Verdict::Feasible,
            shape: Shape::Revolution { profile: bell },
            layout: Layout::Polar {
                gap: 0.4,
                radius_mm: 0.0,
            },
        },
        Surface {
            name: "double_dome",
            description: "two merged domes on a flat peanut-shaped footprint, 120 by 76 mm",
            deployment: Deployment::Inflation,
            verdict: Verdict::NeedsRepair,
            shape: Shape::Disk { point: double_dome },
            layout: Layout::Polar {
                gap: 0.0,
                radius_mm: 55.0,
            },
        },
        Surface {
            name: "triple_dome",
            description: "three domes on a flat trefoil footprint, 118 mm across",
            deployment: Deployment::Inflation,
            verdict: Verdict::NeedsRepair,
            shape: Shape::Disk { point: triple_dome },
            layout: Layout::Polar {
                gap: 0.0,
                radius_mm: 55.0,
            },
        },
        Surface {
            name: "tower_dimpled",
            description: "round tower, 96 mm wide and 38 mm tall, with a dimple in its crown",
            deployment: Deployment::Inflation,
            verdict: Verdict::NeedsRepair,
            shape: Shape::Revolution { profile: tower },
            layout: Layout::Polar {
                gap: 0.0,
                radius_mm: 0.0,
            },
        },
        Surface {
            name: "tower_square_dimpled",
            description: "tall membrane, 36 mm, on a square 88 mm footprint with an off-centre dimple in its crown",
            deployment: Deployment::Inflation,
            verdict: Verdict::NeedsRepair,
            shape: Shape::Membrane {
                height: square_tower,
            },
            layout: Layout::Blocks {
                columns: 4,
                rows: 4,
                block: 22.0,
                mask: 0xffff,
            },
        },
        Surface {
            name: "shell_rectangular",
            description: "inflated shell on a 120 by 80 mm rectangle, leaning to one end",
            deployment: Deployment::Inflation,
            verdict: Verdict::Feasible,
            shape: Shape::Membrane {
                height: rectangular_shell,
            },
            layout: Layout::Blocks {
                columns: 3,
                rows: 2,
                block: 40.0,
                mask: 0b111_111,
            },
        },
        Surface {
            name: "shell_l_shaped",
            description: "inflated shell on an L-shaped 108 mm footprint with a re-entrant corner",
            deployment: Deployment::Inflation,
            verdict: Verdict::NeedsRepair,
            shape: Shape::Membrane { height: l_shell },
            layout: Layout::Blocks {
                columns: 4,
                rows: 4,
                block: 27.0,
                // Bottom two rows whole, top two rows only in the left two columns.
                mask: 0b0011_0011_1111_1111,
            },
        },
        Surface {
            name: "shell_notched",
            description: "inflated shell on a 120 by 72 mm rectangle with a slot cut into one long side",
            deployment: Deployment::Inflation,
            verdict: Verdict::NeedsRepair,
            shape: Shape::Membrane {
                height: notched_shell,
            },
            layout: Layout::Blocks {
                columns: 5,
                rows: 3,
                block: 24.0,
                // The middle column is missing in the top two rows.
                mask: 0b11011_11011_11111,
            },
        },
        Surface {
            name: "bump_offset",
            description: "low dome on a 110 by 80 mm ellipse with a high bump off its centre",
            deployment: Deployment::Inflation,
            verdict: Verdict::NeedsRepair,
            shape: Shape::Disk { point: offset_bump },
            layout: Layout::Polar {
                gap: 0.0,
                radius_mm: 48.0,
            },
        },
        Surface {
            name: "bump_leaning",
            description: "hill leaning to one side on a 100 mm disk, its top off the centre",
            deployment: Deployment::Inflation,
            verdict: Verdict::Feasible,
            shape: Shape::Disk {
                point: leaning_bump,
            },
            layout: Layout::Polar {
                gap: 0.0,
                radius_mm: 50.0,
            },
        },
        Surface {
            name: "dome_dimpled",
            description: "paraboloid dome on a 100 mm disk with a dimple off its top",
            deployment: Deployment::Inflation,
            verdict: Verdict::NeedsRepair,
            shape: Shape::Disk {
                point: dimpled_dome,
            },
            layout: Layout::Polar {
                gap: 0.0,
                radius_mm: 50.0,
            },
        },
        Surface {
            name: "sheet_square_hanging",
            description: "sheet hanging 26 mm deep from a flat square 100 mm frame (gravity)",
            deployment: Deployment::Gravity,
            verdict: Verdict::Feasible,
            shape: Shape::Membrane {
                height: hanging_square,
            },
            layout: Layout::Blocks {
                columns: 4,
                rows: 4,
                block: 25.0,
                mask: 0xffff,
            },
        },
        Surface {
            name: "sheet_oval_hanging",
            description: "sheet sagging unevenly from a flat 120 by 90 mm oval frame (gravity)",
            deployment: Deployment::Gravity,
            verdict: Verdict::Feasible,
            shape: Shape::Disk {
                point: hanging_oval,
            },
            layout: Layout::Polar {
                gap: 0.0,
                radius_mm: 52.0,
            },
        },
    ]
}

/// The corpus surface called `name`.
pub fn surface(name: &str) -> Option<Surface> {
    surfaces().into_iter().find(|s| s.name == name)
}

fn vase(t: f64) -> (f64, f64) {
    (30.0 + 8.0 * (PI * t).sin() - 6.0 * t, 110.0 * t)
}

fn lampshade(t: f64) -> (f64, f64) {
    (44.0 - 16.0 * t, 66.0 * t)
}

/// An elliptic bowl: a quarter ellipse of half axes 54 (across) and 40 (deep), rim up.
fn bowl(t: f64) -> (f64, f64) {
    let a = t * 0.42 * PI;
    (54.0 * a.sin(), 40.0 * (1.0 - a.cos()))
}

/// A bell from its crown (t = 0, on the axis) to its flared rim.
fn bell(t: f64) -> (f64, f64) {
    (
        (20.0 + 30.0 * t * t * t) * (5.0 * t).tanh(),
        62.0 * (1.0 - t * t),
    )
}

/// A round tower: a super-ellipse with a flat-ish crown and steep sides, from the crown's
/// centre (t = 0) to the base rim, with a dimple 3 mm deep in the crown.
fn tower(t: f64) -> (f64, f64) {
    let a = t * 0.5 * PI;
    let (s, c) = (a.sin(), a.cos());
    let r = 48.0 * s.powf(2.0 / 3.0);
    let crown = 38.0 * c.powf(2.0 / 3.0);
    (r, crown - 3.0 * (-(r / 9.0).powi(2)).exp())
}

fn gaussian(d2: f64, sigma: f64) -> f64 {
    (-d2 / (2.0 * sigma * sigma)).exp()
}

fn double_dome(rho: f64, angle: f64) -> DVec3 {
    let (ux, uy) = (rho * angle.cos(), rho * angle.sin());
    // A waist between the two lobes; the footprint stays a smooth disk image.
    let waist = 1.0 - 0.3 * gaussian(ux * ux, 0.22);
    let (x, y) = (60.0 * ux, 38.0 * uy * waist);
    let bumps = gaussian((x - 28.0).powi(2) + y * y, 18.0)
        + 0.85 * gaussian((x + 28.0).powi(2) + y * y, 16.0);
    DVec3::new(x, y, (1.0 - rho * rho) * (10.0 + 26.0 * bumps))
}

fn triple_dome(rho: f64, angle: f64) -> DVec3 {
    let reach = 50.0 * (1.0 + 0.18 * (3.0 * angle).cos());
    let (x, y) = (rho * reach * angle.cos(), rho * reach * angle.sin());
    let heights = [24.0, 20.0, 17.0];
    let mut z = 9.0;
    for (k, h) in heights.iter().enumerate() {
        let a = 2.0 * PI * k as f64 / 3.0;
        let (cx, cy) = (30.0 * a.cos(), 30.0 * a.sin());
        z += h * gaussian((x - cx).powi(2) + (y - cy).powi(2), 14.0);
    }
    DVec3::new(x, y, (1.0 - rho * rho) * z)
}

fn offset_bump(rho: f64, angle: f64) -> DVec3 {
    let (x, y) = (55.0 * rho * angle.cos(), 40.0 * rho * angle.sin());
    let bump = gaussian((x - 18.0).powi(2) + (y - 8.0).powi(2), 16.0);
    DVec3::new(x, y, (1.0 - rho * rho) * (10.0 + 16.0 * bump))
}

fn leaning_bump(rho: f64, angle: f64) -> DVec3 {
    let (x, y) = (50.0 * rho * angle.cos(), 50.0 * rho * angle.sin());
    let lean = (0.9 * x / 50.0 + 0.3 * y / 50.0).exp() / 0.9f64.exp();
    DVec3::new(x, y, 30.0 * (1.0 - rho * rho) * lean)
}

fn dimpled_dome(rho: f64, angle: f64) -> DVec3 {
    let (x, y) = (50.0 * rho * angle.cos(), 50.0 * rho * angle.sin());
    let dimple = gaussian((x - 12.0).powi(2) + (y + 6.0).powi(2), 6.0);
    DVec3::new(x, y, 32.0 * (1.0 - rho * rho) - 3.5 * dimple)
}

fn hanging_oval(rho: f64, angle: f64) -> DVec3 {
    let (x, y) = (60.0 * rho * angle.cos(), 45.0 * rho * angle.sin());
    DVec3::new(x, y, -24.0 * (1.0 - rho * rho) * (1.0 + 0.25 * x / 60.0))
}

fn square_tower(p: DVec2, m: f64) -> f64 {
    let dimple = gaussian((p.x - 52.0).powi(2) + (p.y - 40.0).powi(2), 6.0);
    36.0 * m - 3.0 * dimple * m
}

fn rectangular_shell(p: DVec2, m: f64) -> f64 {
    24.0 * m * (1.0 + 0.2 * (p.x - 60.0) / 60.0)
}

fn l_shell(_p: DVec2, m: f64) -> f64 {
    24.0 * m
}

fn notched_shell(_p: DVec2, m: f64) -> f64 {
    22.0 * m
}

fn hanging_square(_p: DVec2, m: f64) -> f64 {
    -26.0 * m
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::topology::topology;

    #[test]
    fn every_surface_is_a_disk_of_design_tool_size_in_both_triangulations() {
        let all = surfaces();
        assert!(all.len() >= 15);
        for s in &all {
            for t in Triangulation::ALL {
                let mesh = s.mesh(t);
                let topo = topology(&mesh).unwrap_or_else(|e| panic!("{} {t:?}: {e}", s.name));
                assert_eq!(topo.boundary_loops.len(), 1, "{} {t:?}", s.name);
                let n = mesh.n_vertices();
                assert!((700..=3600).contains(&n), "{} {t:?}: {n} vertices", s.name);
                let d = mesh.bbox_diagonal();
                assert!(
                    (90.0..=200.0).contains(&d),
                    "{} {t:?}: diagonal {d}",
                    s.name
                );
                assert!(mesh.positions.iter().all(|p| p.is_finite()));
                assert_eq!(s.mesh(t), mesh, "{} {t:?} is deterministic", s.name);
            }
        }
    }
}
