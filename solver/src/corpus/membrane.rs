//! The height of a pressurised membrane over a footprint made of grid blocks: -Laplace(u) = 1 inside, u = 0 on the outline, as a smooth function of position.
//!
//! This is the small-slope shape an inflated sheet takes over a frame of any outline (a
//! rectangle, an L, a notched rectangle), corners and re-entrant corners included. It is
//! solved once by finite differences on a 1 mm grid (conjugate gradients, a fixed order of
//! operations, so the result is deterministic) and evaluated anywhere by bicubic
//! (Catmull-Rom) interpolation, which is smooth between grid nodes: a triangulation's vertices
//! then sample a smooth surface, not the grid's facets.

use glam::DVec2;

/// Nodes of padding around the footprint's bounding box, for the interpolation's stencil.
const PAD: usize = 2;

/// The solved membrane: node values on a padded grid, normalised to a maximum of 1.
#[derive(Clone, Debug)]
pub struct Membrane {
    step: f64,
    nx: usize,
    ny: usize,
    values: Vec<f64>,
}

impl Membrane {
    /// Solves the membrane over the blocks marked `present` (row-major, `rows` by `columns`,
    /// each `block` mm; block sides whole millimetres).
    pub fn new(columns: usize, rows: usize, block: DVec2, present: &[bool]) -> Self {
        // One step of about 1 mm for both axes keeps the five-point stencil isotropic; the
        // blocks' sides are whole multiples of it.
        let step = block.x / block.x.round().max(1.0);
        let cells_x = (columns as f64 * (block.x / step).round()) as usize;
        let cells_y = (rows as f64 * (block.y / step).round()) as usize;
        let (nx, ny) = (cells_x + 1 + 2 * PAD, cells_y + 1 + 2 * PAD);
        let cell_inside = |ci: isize, cj: isize| -> bool {
            if ci < 0 || cj < 0 || ci as usize >= cells_x || cj as usize >= cells_y {
                return false;
            }
            let bx = ((ci as f64 + 0.5) * step / block.x) as usize;
            let by = ((cj as f64 + 0.5) * step / block.y) as usize;
            present[by.min(rows - 1) * columns + bx.min(columns - 1)]
        };
        // A node is free when all four cells around it are inside the footprint.
        let id = |i: usize, j: usize| j * nx + i;
        let mut free = vec![false; nx * ny];
        let mut on_outline = vec![false; nx * ny];
        for j in 0..ny {
            for i in 0..nx {
                let (ci, cj) = (i as isize - PAD as isize, j as isize - PAD as isize);
                let around = [(ci - 1, cj - 1), (ci, cj - 1), (ci - 1, cj), (ci, cj)]
                    .map(|(a, b)| cell_inside(a, b));
                let inside = around.iter().filter(|&&x| x).count();
                free[id(i, j)] = inside == 4;
                on_outline[id(i, j)] = inside > 0 && inside < 4;
            }
        }
        let apply = |u: &[f64], out: &mut [f64]| {
            for j in 1..ny - 1 {
                for i in 1..nx - 1 {
                    let k = id(i, j);
                    if !free[k] {
                        continue;
                    }
                    let mut s = 4.0 * u[k];
                    for n in [k - 1, k + 1, k - nx, k + nx] {
                        if free[n] {
                            s -= u[n];
                        }
                    }
                    out[k] = s;
                }
            }
        };
        // Conjugate gradients on the free nodes for A u = step^2 (A the five-point stencil).
        let n = nx * ny;
        let mut u = vec![0.0; n];
        let mut r: Vec<f64> = free
            .iter()
            .map(|&f| if f { step * step } else { 0.0 })
            .collect();
        let mut p = r.clone();
        let mut ap = vec![0.0; n];
        let mut rr: f64 = r.iter().map(|x| x * x).sum();
        let rr0 = rr;
        for _ in 0..4 * (nx + ny) * 4 {
            if rr <= 1e-24 * rr0 {
                break;
            }
            apply(&p, &mut ap);
            let alpha = rr / p.iter().zip(&ap).map(|(a, b)| a * b).sum::<f64>();
            for k in 0..n {
                u[k] += alpha * p[k];
                r[k] -= alpha * ap[k];
            }
            let rr_new: f64 = r.iter().map(|x| x * x).sum();
            let beta = rr_new / rr;
            rr = rr_new;
            for k in 0..n {
                p[k] = r[k] + beta * p[k];
            }
        }
        // Outside the outline the values continue oddly (minus the mirror image across the
        // outline), so the interpolation is smooth up to the outline and zero on it.
        let mut values = u.clone();
        for j in 1..ny - 1 {
            for i in 1..nx - 1 {
                let k = id(i, j);
                if free[k] || on_outline[k] {
                    continue;
                }
                let mut sum = 0.0;
                let mut count = 0;
                for (di, dj) in [(1isize, 0isize), (-1, 0), (0, 1), (0, -1)] {
                    let (bi, bj) = (i as isize + di, j as isize + dj);
                    let (mi, mj) = (i as isize + 2 * di, j as isize + 2 * dj);
                    if mi < 0 || mj < 0 || mi as usize >= nx || mj as usize >= ny {
                        continue;
                    }
                    if on_outline[id(bi as usize, bj as usize)] {
                        sum -= u[id(mi as usize, mj as usize)];
                        count += 1;
                    }
                }
                if count > 0 {
                    values[k] = sum / count as f64;
                }
            }
        }
        let max = u.iter().copied().fold(0.0, f64::max).max(f64::MIN_POSITIVE);
        for v in &mut values {
            *v /= max;
        }
        Self {
            step,
            nx,
            ny,
            values,
        }
    }

    /// The normalised height (1 at the top, 0 on the outline) at `p` (mm from the footprint's
    /// lower left corner).
    pub fn height(&self, p: DVec2) -> f64 {
        let gx = p.x / self.step + PAD as f64;
        let gy = p.y / self.step + PAD as f64;
        let i = (gx.floor() as isize).clamp(1, self.nx as isize - 3) as usize;
        let j = (gy.floor() as isize).clamp(1, self.ny as isize - 3) as usize;
        let (tx, ty) = (gx - i as f64, gy - j as f64);
        let wx = catmull_rom_weights(tx);
        let wy = catmull_rom_weights(ty);
        let mut z = 0.0;
        for (b, wyb) in wy.iter().enumerate() {
            for (a, wxa) in wx.iter().enumerate() {
                z += wxa * wyb * self.values[(j + b - 1) * self.nx + (i + a - 1)];
            }
        }
        z
    }
}

/// Weights of the four nodes at -1, 0, 1, 2 for a Catmull-Rom spline at t in [0, 1].
fn catmull_rom_weights(t: f64) -> [f64; 4] {
    let (t2, t3) = (t * t, t * t * t);
    [
        0.5 * (-t3 + 2.0 * t2 - t),
        0.5 * (3.0 * t3 - 5.0 * t2 + 2.0),
        0.5 * (-3.0 * t3 + 4.0 * t2 + t),
        0.5 * (t3 - t2),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_square_membrane_is_zero_on_its_outline_and_matches_the_series() {
        let side = 40.0;
        let m = Membrane::new(1, 1, DVec2::splat(side), &[true]);
        for t in [0.0, 7.3, 20.0, 33.1, 40.0] {
            for p in [
                DVec2::new(t, 0.0),
                DVec2::new(0.0, t),
                DVec2::new(side, t),
                DVec2::new(t, side),
            ] {
                assert!(m.height(p).abs() < 1e-9, "{p}: {}", m.height(p));
            }
        }
        // The Fourier series of -Laplace(u) = 1 on a square, normalised by its centre value.
        let series = |x: f64, y: f64| -> f64 {
            let mut s = 0.0;
            for a in (1..60).step_by(2) {
                for b in (1..60).step_by(2) {
                    let (a, b) = (a as f64, b as f64);
                    s += (a * std::f64::consts::PI * x / side).sin()
                        * (b * std::f64::consts::PI * y / side).sin()
                        / (a * b * (a * a + b * b));
                }
            }
            s
        };
        let centre = series(20.0, 20.0);
        for p in [DVec2::new(10.0, 10.0), DVec2::new(5.5, 31.0)] {
            let want = series(p.x, p.y) / centre;
            assert!(
                (m.height(p) - want).abs() < 2e-3,
                "{p}: {} vs {want}",
                m.height(p)
            );
        }
    }
}
