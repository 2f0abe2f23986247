//! Quadrature rules: Gauss–Hermite (probabilists', for Gaussian
//! expectations) and Gauss–Legendre (for panels on finite intervals).
//!
//! Rules are computed once per order (Golub–Welsch for Hermite, Newton's
//! method on the recurrence for Legendre) and cached for the process.

use std::sync::OnceLock;

/// A one-dimensional quadrature rule: `∫ f ≈ Σ w_i f(x_i)`.
#[derive(Debug, Clone)]
pub struct Rule {
    pub nodes: Vec<f64>,
    pub weights: Vec<f64>,
}

/// Largest order cached by [`gauss_hermite`] and [`gauss_legendre`].
pub const MAX_ORDER: usize = 512;

static HERMITE: [OnceLock<Rule>; MAX_ORDER + 1] = [const { OnceLock::new() }; MAX_ORDER + 1];
static LEGENDRE: [OnceLock<Rule>; MAX_ORDER + 1] = [const { OnceLock::new() }; MAX_ORDER + 1];

/// Gauss–Hermite rule of order `n` (1 ≤ n ≤ [`MAX_ORDER`]) for the standard
/// normal density: `E[f(z)], z ~ N(0, 1) ≈ Σ w_i f(z_i)`, weights summing to 1.
pub fn gauss_hermite(n: usize) -> &'static Rule {
    let n = n.clamp(1, MAX_ORDER);
    HERMITE[n].get_or_init(|| hermite_rule(n))
}

/// Gauss–Legendre rule of order `n` (1 ≤ n ≤ [`MAX_ORDER`]) on [-1, 1].
pub fn gauss_legendre(n: usize) -> &'static Rule {
    let n = n.clamp(1, MAX_ORDER);
    LEGENDRE[n].get_or_init(|| legendre_rule(n))
}

/// Golub–Welsch: the nodes are the eigenvalues of the Jacobi matrix of the
/// probabilists' Hermite recurrence (off-diagonal √k), the weights the
/// squared first components of its eigenvectors. Robust at every order,
/// where Newton iteration from asymptotic guesses skips roots for n ≳ 200.
fn hermite_rule(n: usize) -> Rule {
    let mut jacobi = nalgebra::DMatrix::<f64>::zeros(n, n);
    for k in 1..n {
        let b = (k as f64).sqrt();
        jacobi[(k, k - 1)] = b;
        jacobi[(k - 1, k)] = b;
    }
    let eig = nalgebra::SymmetricEigen::new(jacobi);
    let mut pairs: Vec<(f64, f64)> = (0..n)
        .map(|i| (eig.eigenvalues[i], eig.eigenvectors[(0, i)].powi(2)))
        .collect();
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    // Symmetrise: the rule is exactly symmetric about 0.
    for i in 0..n / 2 {
        let (a, b) = (pairs[i], pairs[n - 1 - i]);
        let (x, w) = (0.5 * (b.0 - a.0), 0.5 * (a.1 + b.1));
        pairs[i] = (-x, w);
        pairs[n - 1 - i] = (x, w);
    }
    if n % 2 == 1 {
        pairs[n / 2].0 = 0.0;
    }
    let total: f64 = pairs.iter().map(|p| p.1).sum();
    Rule {
        nodes: pairs.iter().map(|p| p.0).collect(),
        weights: pairs.iter().map(|p| p.1 / total).collect(),
    }
}

fn legendre_rule(n: usize) -> Rule {
    let nf = n as f64;
    let mut x = vec![0.0; n];
    let mut w = vec![0.0; n];
    for i in 0..n.div_ceil(2) {
        let mut z = (std::f64::consts::PI * (i as f64 + 0.75) / (nf + 0.5)).cos();
        let mut pp = 1.0;
        for _ in 0..100 {
            let (mut p1, mut p2) = (1.0, 0.0);
            for j in 0..n {
                let p3 = p2;
                p2 = p1;
                let jf = j as f64;
                p1 = ((2.0 * jf + 1.0) * z * p2 - jf * p3) / (jf + 1.0);
            }
            pp = nf * (z * p1 - p2) / (z * z - 1.0);
            let dz = p1 / pp;
            z -= dz;
            if dz.abs() <= 1e-15 {
                break;
            }
        }
        x[i] = -z;
        x[n - 1 - i] = z;
        w[i] = 2.0 / ((1.0 - z * z) * pp * pp);
        w[n - 1 - i] = w[i];
    }
    if n % 2 == 1 {
        x[n / 2] = 0.0;
    }
    Rule {
        nodes: x,
        weights: w,
    }
}

/// `∫_a^b f(x) dx` by composite Gauss–Legendre of order `order` on panels of
/// width at most `max_width`. `f` receives `(x, w)` and accumulates itself,
/// so callers can integrate several functions at the same nodes.
pub fn composite_legendre(
    a: f64,
    b: f64,
    max_width: f64,
    order: usize,
    mut f: impl FnMut(f64, f64),
) {
    if b <= a {
        return;
    }
    let rule = gauss_legendre(order);
    let panels = ((b - a) / max_width).ceil().max(1.0) as usize;
    let h = (b - a) / panels as f64;
    for p in 0..panels {
        let centre = a + (p as f64 + 0.5) * h;
        for (&x, &w) in rule.nodes.iter().zip(&rule.weights) {
            f(centre + 0.5 * h * x, 0.5 * h * w);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// E[z^k] for z ~ N(0,1): (k−1)!! for even k, 0 for odd.
    fn normal_moment(k: u32) -> f64 {
        if k % 2 == 1 {
            0.0
        } else {
            (1..k).step_by(2).map(f64::from).product()
        }
    }

    #[test]
    fn hermite_integrates_normal_moments_exactly() {
        for n in [1usize, 2, 3, 5, 10, 20, 40, 100, 300] {
            let rule = gauss_hermite(n);
            assert_eq!(rule.nodes.len(), n);
            for k in 0..(2 * n as u32).min(16) {
                let q: f64 = rule
                    .nodes
                    .iter()
                    .zip(&rule.weights)
                    .map(|(z, w)| w * z.powi(k as i32))
                    .sum();
                let exact = normal_moment(k);
                // Odd moments cancel terms of the size of the next even one.
                let scale = normal_moment(k + k % 2).max(1.0);
                assert!(
                    (q - exact).abs() <= 1e-11 * scale,
                    "n={n} k={k}: {q} vs {exact}"
                );
            }
        }
    }

    #[test]
    fn hermite_integrates_cosine() {
        // E[cos z] = e^{-1/2}.
        let rule = gauss_hermite(30);
        let q: f64 = rule
            .nodes
            .iter()
            .zip(&rule.weights)
            .map(|(z, w)| w * z.cos())
            .sum();
        assert!((q - (-0.5f64).exp()).abs() < 1e-14);
    }

    #[test]
    fn legendre_integrates_polynomials_and_exp() {
        for n in [1usize, 2, 5, 8, 17, 64] {
            let rule = gauss_legendre(n);
            for k in 0..(2 * n as i32) {
                let q: f64 = rule
                    .nodes
                    .iter()
                    .zip(&rule.weights)
                    .map(|(x, w)| w * x.powi(k))
                    .sum();
                let exact = if k % 2 == 1 {
                    0.0
                } else {
                    2.0 / (k as f64 + 1.0)
                };
                assert!((q - exact).abs() < 1e-13, "n={n} k={k}: {q}");
            }
        }
        let mut s = 0.0;
        composite_legendre(-1.0, 3.0, 0.5, 8, |x, w| s += w * x.exp());
        assert!((s - (3f64.exp() - (-1f64).exp())).abs() < 1e-12);
    }
}
