//! Normalised Gaussian network (seed eq. 16, Doya 2000):
//! a_i(x) = exp(−‖s ∘ (x − c_i)‖²), b_i(x) = a_i(x) / Σ_j a_j(x).
//! Centres on a regular grid over a box (the data range); s = 1/spacing per
//! dimension. The b_i sum to one everywhere (a partition of unity), so the
//! network extrapolates by its nearest centres instead of decaying to zero.

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NgNet {
    /// Lower corner of the grid, per state dimension.
    pub lo: Vec<f64>,
    /// Upper corner.
    pub hi: Vec<f64>,
    /// Centres per dimension (≥ 1).
    pub per_dim: usize,
}

impl NgNet {
    /// A grid of `per_dim` centres per dimension over [lo, hi] (a degenerate
    /// dimension, hi ≤ lo, is widened by ±1e-3 so s stays finite).
    pub fn new(lo: Vec<f64>, hi: Vec<f64>, per_dim: usize) -> Self {
        let (lo, hi): (Vec<f64>, Vec<f64>) =
            lo.iter().zip(&hi).map(|(&l, &h)| if h > l { (l, h) } else { (l - 1e-3, l + 1e-3) }).unzip();
        Self { lo, hi, per_dim: per_dim.max(1) }
    }

    pub fn dims(&self) -> usize {
        self.lo.len()
    }

    /// Number of basis functions, per_dim^dims.
    pub fn len(&self) -> usize {
        self.per_dim.pow(self.dims() as u32)
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn spacing(&self, d: usize) -> f64 {
        if self.per_dim > 1 {
            (self.hi[d] - self.lo[d]) / (self.per_dim - 1) as f64
        } else {
            self.hi[d] - self.lo[d]
        }
    }

    /// Centre of basis `i` (row-major over the grid, first dimension slowest).
    pub fn centre(&self, i: usize) -> Vec<f64> {
        let mut c = vec![0.0; self.dims()];
        let mut rest = i;
        for d in (0..self.dims()).rev() {
            let j = rest % self.per_dim;
            rest /= self.per_dim;
            c[d] = if self.per_dim > 1 {
                self.lo[d] + j as f64 * self.spacing(d)
            } else {
                0.5 * (self.lo[d] + self.hi[d])
            };
        }
        c
    }

    /// b(x): the normalised activations (eq. 16). Computed in log space with
    /// the largest exponent subtracted, so far-away x still gives a valid
    /// partition of unity instead of 0/0.
    ///
    /// # Panics
    /// If `x.len() != self.dims()`.
    pub fn basis(&self, x: &[f64]) -> Vec<f64> {
        assert_eq!(x.len(), self.dims(), "ngnet: state has {} components, expected {}", x.len(), self.dims());
        let n = self.len();
        // The exponent is separable: log a_i = Σ_d −(s_d (x_d − c_id))².
        let per: Vec<Vec<f64>> = (0..self.dims())
            .map(|d| {
                let s = 1.0 / self.spacing(d);
                (0..self.per_dim)
                    .map(|j| {
                        let c = if self.per_dim > 1 {
                            self.lo[d] + j as f64 * self.spacing(d)
                        } else {
                            0.5 * (self.lo[d] + self.hi[d])
                        };
                        let z = s * (x[d] - c);
                        -z * z
                    })
                    .collect()
            })
            .collect();
        let mut log_a = vec![0.0; n];
        for (i, la) in log_a.iter_mut().enumerate() {
            let mut rest = i;
            for d in (0..self.dims()).rev() {
                *la += per[d][rest % self.per_dim];
                rest /= self.per_dim;
            }
        }
        let m = log_a.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let mut b: Vec<f64> = log_a.iter().map(|l| (l - m).exp()).collect();
        let s: f64 = b.iter().sum();
        b.iter_mut().for_each(|v| *v /= s);
        b
    }

    /// z(x): each component mapped affinely from [lo, hi] to [−1, 1] (not
    /// clipped: beyond the box z keeps growing), the features of the
    /// actor's linear term.
    pub fn normalised(&self, x: &[f64]) -> Vec<f64> {
        x.iter().zip(self.lo.iter().zip(&self.hi)).map(|(v, (l, h))| (2.0 * v - l - h) / (h - l)).collect()
    }

    /// Σ w_i b_i(x).
    pub fn eval(&self, w: &[f64], x: &[f64]) -> f64 {
        dot(w, &self.basis(x))
    }

    /// The weights whose network best reproduces `f` on this box: least
    /// squares over a grid of 2·per_dim + 1 points per dimension (the
    /// centres and the midpoints between them, plus half a spacing outside),
    /// with a tiny ridge for the near-collinear Gaussian basis. Used to carry
    /// a policy onto the next iteration's grid (warm start).
    pub fn fit(&self, f: impl Fn(&[f64]) -> f64) -> Vec<f64> {
        let n = self.len();
        let m = 2 * self.per_dim + 1;
        let dims = self.dims();
        let mut ata = vec![0.0; n * n];
        let mut aty = vec![0.0; n];
        for idx in 0..m.pow(dims as u32) {
            let mut rest = idx;
            let mut x = vec![0.0; dims];
            for d in (0..dims).rev() {
                let j = (rest % m) as f64;
                rest /= m;
                let h = if self.per_dim > 1 { self.spacing(d) / 2.0 } else { (self.hi[d] - self.lo[d]) / 2.0 };
                x[d] = self.lo[d] - h + j * (self.hi[d] - self.lo[d] + 2.0 * h) / (m - 1) as f64;
            }
            let b = self.basis(&x);
            let y = f(&x);
            for i in 0..n {
                aty[i] += b[i] * y;
                for j in 0..=i {
                    ata[i * n + j] += b[i] * b[j];
                }
            }
        }
        let trace: f64 = (0..n).map(|i| ata[i * n + i]).sum();
        for i in 0..n {
            ata[i * n + i] += 1e-9 * trace / n as f64;
        }
        solve_spd(&mut ata, &mut aty, n);
        aty
    }
}

/// Solves A x = b in place for a symmetric positive definite A given by its
/// lower triangle (row-major n × n): Cholesky, then two triangular solves.
fn solve_spd(a: &mut [f64], b: &mut [f64], n: usize) {
    for j in 0..n {
        let mut d = a[j * n + j];
        for k in 0..j {
            d -= a[j * n + k] * a[j * n + k];
        }
        let d = d.max(1e-300).sqrt();
        a[j * n + j] = d;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= a[i * n + k] * a[j * n + k];
            }
            a[i * n + j] = s / d;
        }
    }
    for i in 0..n {
        let s: f64 = (0..i).map(|k| a[i * n + k] * b[k]).sum();
        b[i] = (b[i] - s) / a[i * n + i];
    }
    for i in (0..n).rev() {
        let s: f64 = (i + 1..n).map(|k| a[k * n + i] * b[k]).sum();
        b[i] = (b[i] - s) / a[i * n + i];
    }
}

pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn normalised_maps_the_box_to_minus_one_one_and_goes_on_beyond_it() {
        let net = NgNet::new(vec![-0.2, 1.0], vec![0.0, 3.0], 4);
        for (x, z) in [([-0.2, 1.0], -1.0), ([0.0, 3.0], 1.0), ([-0.1, 2.0], 0.0), ([0.2, 5.0], 3.0)] {
            for v in net.normalised(&x) {
                assert!((v - z).abs() < 1e-12, "{x:?} → {v}, expected {z}");
            }
        }
    }

    #[test]
    fn fit_reproduces_a_network_on_a_shifted_grid() {
        // A smooth target from one net, carried onto a wider, shifted net.
        let old = NgNet::new(vec![-0.1, -0.5], vec![0.0, 0.5], 5);
        let w: Vec<f64> = (0..old.len()).map(|i| -0.05 + 0.01 * (i as f64).sin()).collect();
        let new = NgNet::new(vec![-0.12, -0.6], vec![0.01, 0.45], 5);
        let w2 = new.fit(|x| old.eval(&w, x));
        let mut worst: f64 = 0.0;
        for i in 0..=20 {
            for j in 0..=20 {
                let x = [-0.1 + 0.1 * i as f64 / 20.0, -0.5 + j as f64 / 20.0];
                worst = worst.max((new.eval(&w2, &x) - old.eval(&w, &x)).abs());
            }
        }
        let spread = w.iter().cloned().fold(f64::MIN, f64::max) - w.iter().cloned().fold(f64::MAX, f64::min);
        assert!(worst < 0.1 * spread, "worst error {worst} vs weight spread {spread}");
        // the same net: the fit returns (nearly) the weights themselves
        let same = old.fit(|x| old.eval(&w, x));
        for (a, b) in same.iter().zip(&w) {
            assert!((a - b).abs() < 1e-4, "{a} vs {b}");
        }
    }

    #[test]
    fn partition_of_unity_inside_and_far_outside() {
        let net = NgNet::new(vec![-0.1, -1.0, 0.0], vec![0.1, 1.0, 0.3], 5);
        assert_eq!(net.len(), 125);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        for _ in 0..200 {
            let x: Vec<f64> =
                (0..3).map(|d| net.lo[d] + (net.hi[d] - net.lo[d]) * (3.0 * rng.random::<f64>() - 1.0)).collect();
            let b = net.basis(&x);
            assert!((b.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            assert!(b.iter().all(|v| *v >= 0.0));
        }
        let b = net.basis(&[50.0, -80.0, 9.0]);
        assert!((b.iter().sum::<f64>() - 1.0).abs() < 1e-12, "far away still normalised");
    }

    #[test]
    fn matches_direct_formula_and_peaks_at_centres() {
        let net = NgNet::new(vec![0.0, -2.0], vec![1.0, 2.0], 4);
        let x = [0.37, 0.8];
        let a: Vec<f64> = (0..net.len())
            .map(|i| {
                let c = net.centre(i);
                let z0 = (x[0] - c[0]) * 3.0; // spacing 1/3
                let z1 = (x[1] - c[1]) * 0.75; // spacing 4/3
                (-(z0 * z0 + z1 * z1)).exp()
            })
            .collect();
        let s: f64 = a.iter().sum();
        for (bi, ai) in net.basis(&x).iter().zip(&a) {
            assert!((bi - ai / s).abs() < 1e-14);
        }
        let c5 = net.centre(5);
        let b = net.basis(&c5);
        let imax = (0..b.len()).max_by(|&i, &j| b[i].total_cmp(&b[j])).unwrap();
        assert_eq!(imax, 5);
    }
}
