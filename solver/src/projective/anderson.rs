//! Anderson acceleration of the projective solver's fixed-point iteration: the history of residual and image differences.

use faer::{Mat, Side};

/// Anderson acceleration's memory: the last `m` differences of residuals f = G(x) - x and of
/// images G(x), in buffers reused across iterations, with the Gram matrix of the residual
/// differences kept up to date (one new row per iteration instead of all of it).
pub(super) struct AndersonHistory {
    m: usize,
    /// Oldest first.
    d_f: Vec<Vec<f64>>,
    d_g: Vec<Vec<f64>>,
    /// gram[i][j] = d_f[i] . d_f[j] for j <= i.
    gram: Vec<Vec<f64>>,
    f_prev: Vec<f64>,
    g_prev: Vec<f64>,
    has_prev: bool,
    /// Buffers of dropped columns, reused for new ones.
    spare: Vec<Vec<f64>>,
}

impl AndersonHistory {
    pub(super) fn new(m: usize, len: usize) -> Self {
        Self {
            m,
            d_f: Vec::with_capacity(m + 1),
            d_g: Vec::with_capacity(m + 1),
            gram: Vec::with_capacity(m + 1),
            f_prev: vec![0.0; len],
            g_prev: vec![0.0; len],
            has_prev: false,
            spare: Vec::new(),
        }
    }

    /// Forgets every difference (after a rejected step); the current iterate starts anew.
    pub(super) fn clear(&mut self) {
        self.spare.append(&mut self.d_f);
        self.spare.append(&mut self.d_g);
        self.gram.clear();
    }

    fn buffer(&mut self, len: usize) -> Vec<f64> {
        self.spare.pop().unwrap_or_else(|| vec![0.0; len])
    }

    /// Records the image `g` and residual `f` of this iteration and writes the accelerated
    /// iterate g - dG gamma into `out`; false (and `out` untouched) when there is no history
    /// yet or the least-squares problem is degenerate.
    pub(super) fn accelerated(&mut self, g: &[f64], f: &[f64], out: &mut [f64]) -> bool {
        if self.has_prev {
            let (mut df, mut dg) = (self.buffer(f.len()), self.buffer(g.len()));
            for ((d, a), b) in df.iter_mut().zip(f).zip(&self.f_prev) {
                *d = a - b;
            }
            for ((d, a), b) in dg.iter_mut().zip(g).zip(&self.g_prev) {
                *d = a - b;
            }
            if self.d_f.len() == self.m {
                self.spare.push(self.d_f.remove(0));
                self.spare.push(self.d_g.remove(0));
                self.gram.remove(0);
                for row in &mut self.gram {
                    row.remove(0);
                }
            }
            let mut row: Vec<f64> = self.d_f.iter().map(|c| dot(c, &df)).collect();
            row.push(dot(&df, &df));
            self.gram.push(row);
            self.d_f.push(df);
            self.d_g.push(dg);
        }
        self.has_prev = true;
        self.f_prev.copy_from_slice(f);
        self.g_prev.copy_from_slice(g);
        let Some(gamma) = self.coefficients(f) else {
            return false;
        };
        out.copy_from_slice(g);
        for (col, &gj) in self.d_g.iter().zip(&gamma) {
            for (c, d) in out.iter_mut().zip(col) {
                *c -= gj * d;
            }
        }
        out.iter().all(|v| v.is_finite())
    }

    /// The least-squares coefficients gamma minimising |f - dF gamma| (normal equations with
    /// a relative Tikhonov term; the systems are at most a few columns, so faer's dense
    /// solver is not worth its setup here).
    fn coefficients(&self, f: &[f64]) -> Option<Vec<f64>> {
        let k = self.d_f.len();
        if k == 0 {
            return None;
        }
        let mut gram = Mat::<f64>::zeros(k, k);
        let mut rhs = Mat::<f64>::zeros(k, 1);
        for i in 0..k {
            for j in 0..=i {
                gram[(i, j)] = self.gram[i][j];
                gram[(j, i)] = self.gram[i][j];
            }
            rhs[(i, 0)] = dot(&self.d_f[i], f);
        }
        let trace: f64 = (0..k).map(|i| gram[(i, i)]).sum();
        if !(trace.is_finite() && trace > 0.0) {
            return None;
        }
        for i in 0..k {
            gram[(i, i)] += 1e-10 * trace;
        }
        let llt = gram.llt(Side::Lower).ok()?;
        let sol = faer::linalg::solvers::Solve::solve(&llt, &rhs);
        let gamma: Vec<f64> = (0..k).map(|i| sol[(i, 0)]).collect();
        gamma.iter().all(|g| g.is_finite()).then_some(gamma)
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}
