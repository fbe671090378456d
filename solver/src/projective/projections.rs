//! The projection operators of the projective solver: each constraint's feasible set and the closest point of it to the current positions.

use crate::mesh::closest_point::SurfaceIndex;
use glam::{DMat3, DVec2, DVec3};
use std::f64::consts::PI;
use std::sync::atomic::{AtomicUsize, Ordering};

/// The feasible set of one constraint.
#[derive(Clone, Debug, PartialEq)]
pub enum Projection {
    /// The vertices (a polygon in cyclic order) lie on one circle, and so in one plane.
    Circle,
    /// Three vertices form an equilateral triangle of any size that is counter-clockwise seen
    /// from the side `normal` points to (in 2D the normal is ignored and +z is used), so a
    /// triangle is never mirrored relative to the surface it sits on.
    Equilateral { normal: DVec3 },
    /// Three vertices form a rotated and translated copy of `reference`, never mirrored (2D only).
    RigidTriangle { reference: [DVec2; 3] },
    /// The vertices at root-mean-square distance `radius` from their centroid, shape left
    /// free: the size of a polygon (an equilateral triangle of side s has radius s / sqrt 3).
    Spread { radius: f64 },
    /// Two vertices at distance `length` (2D or 3D): the edge constraint of a rigid triangle
    /// in the deployment simulation.
    Distance { length: f64 },
    /// One vertex at a fixed point.
    Closeness { target: DVec3 },
    /// One vertex at its closest point on the solver's surface.
    ClosestOnSurface,
    /// Three vertices (hinge, next, previous) where the counter-clockwise angle at the hinge
    /// from the edge to `next` to the edge to `previous` is at least `min_angle` (2D only):
    /// the gap between two triangles meeting at a hinge stays open, so they do not overlap.
    HingeAngle { min_angle: f64 },
}

impl Projection {
    pub(super) fn name(&self) -> &'static str {
        match self {
            Projection::Circle => "circle",
            Projection::Equilateral { .. } => "equilateral",
            Projection::RigidTriangle { .. } => "rigid_triangle",
            Projection::Closeness { .. } => "closeness",
            Projection::ClosestOnSurface => "closest_on_surface",
            Projection::HingeAngle { .. } => "hinge_angle",
            Projection::Distance { .. } => "distance",
            Projection::Spread { .. } => "spread",
        }
    }

    /// Shape constraints act on mean-centred vertices; point constraints on absolute positions.
    pub(super) fn is_centred(&self) -> bool {
        !matches!(
            self,
            Projection::Closeness { .. } | Projection::ClosestOnSurface
        )
    }

    pub(super) fn arity_ok(&self, k: usize) -> bool {
        match self {
            Projection::Circle => k >= 3,
            Projection::Spread { .. } => k >= 2,
            Projection::Distance { .. } => k == 2,
            Projection::Equilateral { .. }
            | Projection::RigidTriangle { .. }
            | Projection::HingeAngle { .. } => k == 3,
            Projection::Closeness { .. } | Projection::ClosestOnSurface => k == 1,
        }
    }
}

pub(super) fn point(x: &[f64], dim: usize, v: usize) -> DVec3 {
    if dim == 2 {
        DVec3::new(x[2 * v], x[2 * v + 1], 0.0)
    } else {
        DVec3::new(x[3 * v], x[3 * v + 1], x[3 * v + 2])
    }
}

/// Writes the projection of one constraint into `out` (`dim` numbers per vertex) and returns
/// its unweighted squared distance |A x_c - P(x_c)|^2. The constraint sees vertex j at its
/// position plus `shifts[j]` (no shift when `shifts` is empty); the projection written is
/// for the unshifted positions, so the global step needs no change.
#[allow(clippy::too_many_arguments)]
pub(super) fn project(
    p: &Projection,
    verts: &[usize],
    shifts: &[DVec3],
    x: &[f64],
    dim: usize,
    surface: Option<&SurfaceIndex>,
    hint: &AtomicUsize,
    out: &mut [f64],
) -> f64 {
    let k = verts.len();
    let write = |out: &mut [f64], j: usize, q: DVec3| {
        out[j * dim] = q.x;
        out[j * dim + 1] = q.y;
        if dim == 3 {
            out[j * dim + 2] = q.z;
        }
    };
    let shift = |j: usize| shifts.get(j).copied().unwrap_or(DVec3::ZERO);
    let at = |j: usize| point(x, dim, verts[j]) + shift(j);
    if !p.is_centred() {
        let xv = at(0);
        let q = match p {
            Projection::Closeness { target } => {
                if dim == 2 {
                    DVec3::new(target.x, target.y, 0.0)
                } else {
                    *target
                }
            }
            _ => surface
                .and_then(|s| s.closest_point_near(xv, hint.load(Ordering::Relaxed)))
                .inspect(|s| hint.store(s.face, Ordering::Relaxed))
                .map_or(xv, |s| s.point),
        };
        write(out, 0, q - shift(0));
        return (xv - q).length_squared();
    }
    let mean = (0..k).map(at).sum::<DVec3>() / k as f64;
    let centred = |j: usize| at(j) - mean;
    let mut residual = 0.0;
    match p {
        Projection::Circle => {
            // Openings are hexagons (longer polygons at cones), so a stack buffer usually
            // holds them and the local step allocates nothing.
            const STACK: usize = 8;
            let (mut pts_stack, mut proj_stack) = ([DVec3::ZERO; STACK], [DVec3::ZERO; STACK]);
            let (mut pts_heap, mut proj_heap) = (Vec::new(), Vec::new());
            let (pts, projected): (&mut [DVec3], &mut [DVec3]) = if k <= STACK {
                (&mut pts_stack[..k], &mut proj_stack[..k])
            } else {
                pts_heap.resize(k, DVec3::ZERO);
                proj_heap.resize(k, DVec3::ZERO);
                (&mut pts_heap, &mut proj_heap)
            };
            for (j, p) in pts.iter_mut().enumerate() {
                *p = centred(j);
            }
            circle_projection_into(pts, dim, projected);
            let pm = projected.iter().sum::<DVec3>() / k as f64;
            for (j, q) in projected.iter().enumerate() {
                let q = *q - pm;
                residual += (pts[j] - q).length_squared();
                write(out, j, q);
            }
        }
        Projection::Equilateral { normal } => {
            let pts = [centred(0), centred(1), centred(2)];
            let n_ref = if dim == 2 { DVec3::Z } else { *normal };
            let q = equilateral_projection(pts, n_ref);
            for j in 0..3 {
                residual += (pts[j] - q[j]).length_squared();
                write(out, j, q[j]);
            }
        }
        Projection::RigidTriangle { reference } => {
            let pts = [centred(0), centred(1), centred(2)];
            let rc = (reference[0] + reference[1] + reference[2]) / 3.0;
            let r = [reference[0] - rc, reference[1] - rc, reference[2] - rc];
            let (mut s, mut c) = (0.0, 0.0);
            for j in 0..3 {
                c += r[j].x * pts[j].x + r[j].y * pts[j].y;
                s += r[j].x * pts[j].y - r[j].y * pts[j].x;
            }
            let rot = if s == 0.0 && c == 0.0 {
                DVec2::X
            } else {
                DVec2::new(c, s).normalize()
            };
            for j in 0..3 {
                let q = rot.rotate(r[j]);
                let q = DVec3::new(q.x, q.y, 0.0);
                residual += (pts[j] - q).length_squared();
                write(out, j, q);
            }
        }
        Projection::HingeAngle { min_angle } => {
            let pts = [centred(0), centred(1), centred(2)];
            let q = hinge_projection(pts, *min_angle);
            for j in 0..3 {
                residual += (pts[j] - q[j]).length_squared();
                write(out, j, q[j]);
            }
        }
        Projection::Distance { length } => {
            // Centred endpoints are c and -c; the closest pair at distance `length` keeps the
            // direction (any direction if the endpoints coincide).
            let (p0, p1) = (centred(0), centred(1));
            let d = p1 - p0;
            let dir = if d.length_squared() > 0.0 {
                d.normalize()
            } else {
                DVec3::X
            };
            let q = [-dir * (0.5 * length), dir * (0.5 * length)];
            residual = (p0 - q[0]).length_squared() + (p1 - q[1]).length_squared();
            write(out, 0, q[0]);
            write(out, 1, q[1]);
        }
        Projection::Spread { radius } => {
            // The closest point of the sphere of radius sqrt(k) * radius in the space of the
            // k centred points: a uniform scaling about the centroid.
            let rms = ((0..k).map(|j| centred(j).length_squared()).sum::<f64>() / k as f64).sqrt();
            let factor = if rms > 0.0 { radius / rms } else { 1.0 };
            for j in 0..k {
                let q = centred(j) * factor;
                residual += (centred(j) - q).length_squared();
                write(out, j, q);
            }
        }
        Projection::Closeness { .. } | Projection::ClosestOnSurface => {}
    }
    if !shifts.is_empty() {
        // The row of vertex j is x_j - mean(x); its target is the projection less the
        // centred shift.
        let mean_shift = shifts.iter().sum::<DVec3>() / k as f64;
        for (j, s) in shifts.iter().enumerate() {
            let d = *s - mean_shift;
            out[j * dim] -= d.x;
            out[j * dim + 1] -= d.y;
            if dim == 3 {
                out[j * dim + 2] -= d.z;
            }
        }
    }
    residual
}

/// Orthonormal e1, e2 with (e1, e2, n) right-handed, for a unit n.
fn plane_basis(n: DVec3) -> (DVec3, DVec3) {
    let helper = if n.x.abs() < 0.9 { DVec3::X } else { DVec3::Y };
    let e1 = (helper - n * n.dot(helper)).normalize();
    (e1, n.cross(e1))
}

/// Circle fit (ShapeOp): the plane by Newell's normal of the polygon, an algebraic (Kasa)
/// circle in that plane, and every point moved to its closest point on that circle.
/// Input and output are centred.
pub fn circle_projection(pts: &[DVec3], dim: usize) -> Vec<DVec3> {
    let mut out = vec![DVec3::ZERO; pts.len()];
    circle_projection_into(pts, dim, &mut out);
    out
}

/// `circle_projection` written into `out` (as long as `pts`), so the local step needs no
/// allocation per opening.
fn circle_projection_into(pts: &[DVec3], dim: usize, out: &mut [DVec3]) {
    let k = pts.len();
    let flattened = |out: &mut [DVec3], n: DVec3| {
        for (o, p) in out.iter_mut().zip(pts) {
            *o = *p - n * p.dot(n);
        }
    };
    let n = if dim == 2 {
        DVec3::Z
    } else {
        let newell: DVec3 = (0..k).map(|i| pts[i].cross(pts[(i + 1) % k])).sum();
        if newell.length_squared() <= 0.0 {
            out.copy_from_slice(pts);
            return;
        }
        newell.normalize()
    };
    let (e1, e2) = plane_basis(n);
    let uv = |p: &DVec3| DVec2::new(p.dot(e1), p.dot(e2));
    // Kasa: minimise sum (u^2 + v^2 + D u + E v + F)^2 over D, E, F.
    let mut m = DMat3::ZERO;
    let mut b = DVec3::ZERO;
    for q in pts.iter().map(uv) {
        let row = DVec3::new(q.x, q.y, 1.0);
        m += DMat3::from_cols(row * row.x, row * row.y, row * row.z);
        b -= row * q.length_squared();
    }
    if m.determinant().abs() <= 1e-300 {
        flattened(out, n);
        return;
    }
    let sol = m.inverse() * b;
    let centre = DVec2::new(-0.5 * sol.x, -0.5 * sol.y);
    let r2 = centre.length_squared() - sol.z;
    if !(r2.is_finite() && r2 > 0.0) {
        flattened(out, n);
        return;
    }
    let r = r2.sqrt();
    for (o, q) in out.iter_mut().zip(pts.iter().map(uv)) {
        let d = q - centre;
        let on = if d.length_squared() > 0.0 {
            centre + d.normalize() * r
        } else {
            centre + DVec2::X * r
        };
        *o = e1 * on.x + e2 * on.y;
    }
}

/// The closest counter-clockwise (about `n_ref`) equilateral triangle to the centred triangle
/// `pts`, in the triangle's own plane: writing the corners as complex numbers z_k, the
/// centred triangle splits orthogonally into a ccw part alpha w^k and a cw part beta w^-k
/// (w = exp(2 pi i / 3)); the ccw part is the projection.
pub fn equilateral_projection(pts: [DVec3; 3], n_ref: DVec3) -> [DVec3; 3] {
    let n_ref = if n_ref.length_squared() > 0.0 {
        n_ref.normalize()
    } else {
        DVec3::Z
    };
    let own = (pts[1] - pts[0]).cross(pts[2] - pts[0]);
    let n = if own.length_squared() > 1e-24 * (pts[1] - pts[0]).length_squared().powi(2) {
        let own = own.normalize();
        if own.dot(n_ref) < 0.0 { -own } else { own }
    } else {
        n_ref
    };
    let (e1, e2) = plane_basis(n);
    // The cube roots of unity w^j, j = 0, 1, 2.
    let h = 0.75f64.sqrt();
    let roots = [DVec2::X, DVec2::new(-0.5, h), DVec2::new(-0.5, -h)];
    let mut alpha = DVec2::ZERO;
    for (p, w) in pts.iter().zip(roots) {
        let z = DVec2::new(p.dot(e1), p.dot(e2));
        alpha += DVec2::new(w.x, -w.y).rotate(z);
    }
    alpha /= 3.0;
    roots.map(|w| {
        let z = w.rotate(alpha);
        e1 * z.x + e2 * z.y
    })
}

/// The counter-clockwise angle at `hinge` from the edge to `next` to the edge to `previous`,
/// in (-pi/3, 5 pi/3]: two rigid equilateral triangles leave gaps summing to 4 pi/3 at a
/// hinge, so a feasible gap is in [0, 4 pi/3] and anything below -pi/3 is a wrap-around.
pub fn hinge_angle(hinge: DVec2, next: DVec2, previous: DVec2) -> f64 {
    let (u, w) = (next - hinge, previous - hinge);
    let a = u.perp_dot(w).atan2(u.dot(w));
    if a <= -PI / 3.0 { a + 2.0 * PI } else { a }
}

/// Opens a too-small hinge gap to `min_angle` by turning both arms by half the deficit.
fn hinge_projection(pts: [DVec3; 3], min_angle: f64) -> [DVec3; 3] {
    let h = pts[0].truncate();
    let (a, b) = (pts[1].truncate(), pts[2].truncate());
    let angle = hinge_angle(h, a, b);
    if angle >= min_angle {
        return pts;
    }
    let half = 0.5 * (min_angle - angle);
    let a2 = h + DVec2::from_angle(-half).rotate(a - h);
    let b2 = h + DVec2::from_angle(half).rotate(b - h);
    let mut q = [pts[0], a2.extend(0.0), b2.extend(0.0)];
    let m = (q[0] + q[1] + q[2]) / 3.0;
    for v in &mut q {
        *v -= m;
    }
    q
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn equilateral_projection_is_exact_on_equilateral_and_unmirrors() {
        let tri = [
            DVec3::new(1.0, 0.0, 0.0),
            DVec3::new(-0.5, 0.75f64.sqrt(), 0.0),
            DVec3::new(-0.5, -0.75f64.sqrt(), 0.0),
        ];
        let q = equilateral_projection(tri, DVec3::Z);
        for j in 0..3 {
            assert!((q[j] - tri[j]).length() < 1e-14);
        }
        // A mirrored (clockwise) triangle projects to a counter-clockwise one.
        let mirrored = [tri[0], tri[2], tri[1]];
        let q = equilateral_projection(mirrored, DVec3::Z);
        let n = (q[1] - q[0]).cross(q[2] - q[0]);
        assert!(n.z >= 0.0);
        // A tilted, distorted triangle projects to an equilateral triangle.
        let t = [
            DVec3::new(0.9, 0.1, 0.3),
            DVec3::new(-0.4, 0.8, -0.1),
            DVec3::new(-0.5, -0.9, -0.2),
        ];
        let mean = (t[0] + t[1] + t[2]) / 3.0;
        let t = [t[0] - mean, t[1] - mean, t[2] - mean];
        let q = equilateral_projection(t, DVec3::Z);
        let sides = [
            (q[0] - q[1]).length(),
            (q[1] - q[2]).length(),
            (q[2] - q[0]).length(),
        ];
        assert!((sides[0] - sides[1]).abs() < 1e-12 && (sides[1] - sides[2]).abs() < 1e-12);
    }

    #[test]
    fn circle_projection_keeps_points_on_a_circle() {
        let pts: Vec<DVec3> = (0..6)
            .map(|j| {
                let a = j as f64 * PI / 3.0 + 0.1 * (j % 2) as f64;
                DVec3::new(2.0 * a.cos(), 2.0 * a.sin(), 0.0)
            })
            .collect();
        let mean = pts.iter().sum::<DVec3>() / 6.0;
        let pts: Vec<DVec3> = pts.iter().map(|p| *p - mean).collect();
        let q = circle_projection(&pts, 3);
        for (a, b) in pts.iter().zip(&q) {
            assert!((*a - *b).length() < 1e-12);
        }
    }
}
