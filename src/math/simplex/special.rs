//! Special functions for the Dirichlet distribution (6.98)-(6.101): ln Γ,
//! the digamma function ψ = (ln Γ)', the trigamma function ψ' and the inverse
//! of ψ used by the fixed-point fit (6.100).
//!
//! All take `x > 0`. At `x = 0` they return the limit (`+∞` for ln Γ and ψ',
//! `−∞` for ψ); for negative or NaN arguments they return NaN.

/// `ln √(2π)`.
const LN_SQRT_2PI: f64 = 0.918_938_533_204_672_8;

/// Lanczos coefficients for g = 7, n = 9.
const LANCZOS_G: f64 = 7.0;
const LANCZOS: [f64; 9] = [
    0.999_999_999_999_809_9,
    676.520_368_121_885_1,
    -1_259.139_216_722_402_8,
    771.323_428_777_653_1,
    -176.615_029_162_140_6,
    12.507_343_278_686_905,
    -0.138_571_095_265_720_12,
    9.984_369_578_019_572e-6,
    1.505_632_735_149_311_6e-7,
];

/// Argument from which the asymptotic series of ψ and ψ' are used; smaller
/// arguments are shifted up by the recurrences ψ(x) = ψ(x+1) − 1/x and
/// ψ'(x) = ψ'(x+1) + 1/x². At 10 the first omitted term is below 1e-15.
const ASYMPTOTIC_FROM: f64 = 10.0;

/// ln Γ(x) for x > 0, by the Lanczos approximation (g = 7, n = 9); arguments
/// below ½ use ln Γ(x) = ln Γ(x+1) − ln x. About 1e-15 absolute error near the
/// zeros x = 1, 2 and ~1e-14 relative elsewhere.
pub fn ln_gamma(x: f64) -> f64 {
    if x.is_nan() || x < 0.0 {
        return f64::NAN;
    }
    if x == 0.0 {
        return f64::INFINITY;
    }
    if x == f64::INFINITY {
        return f64::INFINITY;
    }
    if x < 0.5 {
        return ln_gamma(x + 1.0) - x.ln();
    }
    // Γ(z) with z = x: Lanczos in the shifted variable y = z − 1.
    let y = x - 1.0;
    let t = y + LANCZOS_G + 0.5;
    let a = LANCZOS[1..]
        .iter()
        .enumerate()
        .fold(LANCZOS[0], |acc, (k, &c)| acc + c / (y + (k + 1) as f64));
    LN_SQRT_2PI + (y + 0.5) * t.ln() - t + a.ln()
}

/// Digamma ψ(x) = d/dx ln Γ(x) for x > 0: recurrence up to x ≥ 10, then the
/// asymptotic series ψ(x) ~ ln x − 1/(2x) − Σ_k B_{2k} / (2k x^{2k}).
pub fn digamma(x: f64) -> f64 {
    if x.is_nan() || x < 0.0 {
        return f64::NAN;
    }
    if x == 0.0 {
        return f64::NEG_INFINITY;
    }
    let mut x = x;
    let mut acc = 0.0;
    while x < ASYMPTOTIC_FROM {
        acc -= 1.0 / x;
        x += 1.0;
    }
    let r = 1.0 / (x * x);
    // −B_{2k}/(2k) for k = 1..6, evaluated by Horner in 1/x².
    let series = r
        * (-1.0 / 12.0
            + r * (1.0 / 120.0
                + r * (-1.0 / 252.0
                    + r * (1.0 / 240.0 + r * (-1.0 / 132.0 + r * (691.0 / 32_760.0))))));
    acc + x.ln() - 0.5 / x + series
}

/// Trigamma ψ'(x) for x > 0: recurrence up to x ≥ 10, then the asymptotic
/// series ψ'(x) ~ 1/x + 1/(2x²) + Σ_k B_{2k} / x^{2k+1}.
pub fn trigamma(x: f64) -> f64 {
    if x.is_nan() || x < 0.0 {
        return f64::NAN;
    }
    if x == 0.0 {
        return f64::INFINITY;
    }
    let mut x = x;
    let mut acc = 0.0;
    while x < ASYMPTOTIC_FROM {
        acc += 1.0 / (x * x);
        x += 1.0;
    }
    let r = 1.0 / (x * x);
    // B_{2k} for k = 1..7, by Horner in 1/x².
    let series = r
        * (1.0 / 6.0
            + r * (-1.0 / 30.0
                + r * (1.0 / 42.0
                    + r * (-1.0 / 30.0
                        + r * (5.0 / 66.0 + r * (-691.0 / 2_730.0 + r * (7.0 / 6.0)))))));
    acc + (1.0 + 0.5 / x + series) / x
}

/// Inverse of the digamma function: the x > 0 with ψ(x) = y, as needed by the
/// Dirichlet fixed point (6.100). Minka's initialisation, x₀ = eʸ + ½ for
/// y ≥ −2.22 and x₀ = −1/(y − ψ(1)) otherwise, then five Newton steps
/// x ← x − (ψ(x) − y)/ψ'(x) (a step that would leave x ≤ 0 halves x instead).
/// Returns +∞ for y above ≈ 709.8 (the root exceeds `f64::MAX`) and 0 for y = −∞.
pub fn inverse_digamma(y: f64) -> f64 {
    if y.is_nan() {
        return f64::NAN;
    }
    if y == f64::NEG_INFINITY {
        return 0.0;
    }
    let mut x = if y >= -2.22 {
        y.exp() + 0.5
    } else {
        -1.0 / (y + EULER_GAMMA)
    };
    if !x.is_finite() {
        return f64::INFINITY;
    }
    for _ in 0..5 {
        let next = x - (digamma(x) - y) / trigamma(x);
        x = if next > 0.0 { next } else { 0.5 * x };
    }
    x
}

/// The Euler–Mascheroni constant γ = −ψ(1).
pub const EULER_GAMMA: f64 = 0.577_215_664_901_532_9;

/// P(χ²_k ≤ x), the regularized lower incomplete gamma P(k/2, x/2) by its
/// series Σ_n zⁿ/((a+1)…(a+n)) · zᵃe⁻ᶻ/Γ(a+1), which converges for every
/// z = x/2 ≥ 0 (the terms fall once n > z). Used for the coverage of
/// σ-ellipses in model evaluation.
pub fn chi_square_cdf(k: usize, x: f64) -> f64 {
    if x.is_nan() || k == 0 {
        return f64::NAN;
    }
    if x <= 0.0 {
        return 0.0;
    }
    let (a, z) = (k as f64 / 2.0, x / 2.0);
    let (mut term, mut sum, mut n) = (1.0_f64, 1.0_f64, 0.0_f64);
    while term > 1e-17 * sum && n < 10_000.0 {
        n += 1.0;
        term *= z / (a + n);
        sum += term;
    }
    (a * z.ln() - z - ln_gamma(a + 1.0) + sum.ln())
        .exp()
        .min(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::f64::consts::{LN_2, PI};

    fn close(a: f64, b: f64, rel: f64) -> bool {
        (a - b).abs() <= rel * b.abs().max(1.0)
    }

    #[test]
    fn chi_square_cdf_closed_forms() {
        // k = 1: erf(√(x/2)); k = 2: 1 − e^{−x/2}; k = 4: 1 − e^{−x/2}(1 + x/2).
        for x in [0.1, 1.0, 4.0, 9.0, 30.0] {
            assert!(
                (chi_square_cdf(1, x) - libm::erf((x / 2.0f64).sqrt())).abs() < 1e-13,
                "{x}"
            );
            assert!(
                (chi_square_cdf(2, x) - (1.0 - (-x / 2.0f64).exp())).abs() < 1e-13,
                "{x}"
            );
            let four = 1.0 - (-x / 2.0f64).exp() * (1.0 + x / 2.0);
            assert!((chi_square_cdf(4, x) - four).abs() < 1e-13, "{x}");
        }
        assert_eq!(chi_square_cdf(3, 0.0), 0.0);
        // The 1σ and 2σ coverages of a 1-D Gaussian.
        assert!((chi_square_cdf(1, 1.0) - 0.682_689_492_137_086).abs() < 1e-12);
        assert!((chi_square_cdf(1, 4.0) - 0.954_499_736_103_642).abs() < 1e-12);
    }

    #[test]
    fn ln_gamma_closed_values() {
        assert!(ln_gamma(1.0).abs() < 1e-15, "{}", ln_gamma(1.0));
        assert!(ln_gamma(2.0).abs() < 1e-15, "{}", ln_gamma(2.0));
        assert!(close(ln_gamma(0.5), 0.5 * PI.ln(), 1e-14));
        assert!(close(ln_gamma(10.0), 362_880f64.ln(), 1e-14));
        // ln Γ(n) = ln((n−1)!) up to n = 170.
        let mut ln_fact = 0.0;
        for n in 2..=170 {
            ln_fact += ((n - 1) as f64).ln();
            let v = ln_gamma(n as f64);
            assert!(close(v, ln_fact, 1e-13), "n={n}: {v} vs {ln_fact}");
        }
        assert_eq!(ln_gamma(0.0), f64::INFINITY);
        assert!(ln_gamma(-1.0).is_nan());
    }

    #[test]
    fn ln_gamma_recurrence_and_large_arguments() {
        for &x in &[
            1e-300, 1e-8, 0.01, 0.3, 0.49, 0.51, 1.7, 3.3, 25.5, 1e3, 1e6, 1e12,
        ] {
            let lhs = ln_gamma(x + 1.0);
            let rhs = ln_gamma(x) + f64::ln(x);
            assert!(close(lhs, rhs, 1e-13), "x={x}: {lhs} vs {rhs}");
        }
        // Stirling with two correction terms at 1e8 (error ~1e-33).
        let x: f64 = 1e8;
        let stirling = (x - 0.5) * x.ln() - x + LN_SQRT_2PI + 1.0 / (12.0 * x);
        assert!(close(ln_gamma(x), stirling, 1e-15));
    }

    #[test]
    fn digamma_closed_values() {
        // The recurrence up to 10 cancels terms of size ~3: a few ulp of 3.
        assert!(close(digamma(1.0), -EULER_GAMMA, 3e-15));
        assert!(close(digamma(0.5), -EULER_GAMMA - 2.0 * LN_2, 3e-15));
        let mut psi = -EULER_GAMMA;
        for n in 1..60 {
            psi += 1.0 / n as f64;
            assert!(close(digamma((n + 1) as f64), psi, 1e-14), "n={n}");
        }
        for &x in &[1e-3, 0.2, 0.9, 5.5, 9.5, 9.99, 10.0, 123.4] {
            assert!(
                close(digamma(x), digamma(x + 1.0) - 1.0 / x, 1e-14),
                "x={x}"
            );
        }
        assert_eq!(digamma(0.0), f64::NEG_INFINITY);
        assert!(digamma(-0.5).is_nan());
    }

    #[test]
    fn trigamma_closed_values() {
        assert!(close(trigamma(1.0), PI * PI / 6.0, 1e-15));
        assert!(close(trigamma(0.5), PI * PI / 2.0, 1e-15));
        for &x in &[1e-3, 0.2, 0.9, 5.5, 9.5, 10.0, 123.4, 1e6] {
            let rec = trigamma(x + 1.0) + 1.0 / (x * x);
            assert!(close(trigamma(x), rec, 1e-14), "x={x}");
            // ψ' is the derivative of ψ (central difference, h = 1e-5 x).
            let h = 1e-5 * x;
            let fd = (digamma(x + h) - digamma(x - h)) / (2.0 * h);
            assert!((fd - trigamma(x)).abs() <= 1e-6 * trigamma(x), "x={x}");
        }
    }

    #[test]
    fn inverse_digamma_edges() {
        assert_eq!(inverse_digamma(f64::NEG_INFINITY), 0.0);
        assert_eq!(inverse_digamma(800.0), f64::INFINITY);
        assert!(inverse_digamma(f64::NAN).is_nan());
        let x = inverse_digamma(-EULER_GAMMA);
        assert!((x - 1.0).abs() < 1e-14, "{x}");
    }

    proptest! {
        #[test]
        fn inverse_digamma_inverts_digamma(e in -3.0f64..4.0) {
            let x = 10f64.powf(e);
            let back = inverse_digamma(digamma(x));
            prop_assert!((back - x).abs() <= 1e-12 * x, "x={x}, back={back}");
        }
    }
}
