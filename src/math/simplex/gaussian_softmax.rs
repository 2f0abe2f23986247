//! Gaussian expectations of the softmax family: for x ~ N(μ, Σ) in R^{m−1}
//! (a logit with the last class as reference), the expected log-normaliser
//! `E ln(1 + Σ_j e^{x_j})` of (6.78) and the moments E(λ), E(λλᵀ) of
//! λ = softmax([x, 0]) (6.79). The logistic-Gaussian distribution
//! (`lg`) is their only user.
//!
//! The integrands are smooth, but behave like their hard-max limits
//! (`max(0, x)`, the indicator of the largest class) with bends of width ≈ 1
//! logit unit along the hyperplanes x_i = 0 and x_i = x_j. Under a wide
//! Gaussian those bends are narrow in whitened coordinates, which is what
//! defeats a fixed Gauss–Hermite rule. Two schemes:
//!
//! - **along a line** ([`line_expectation`]), x = a + b t with t ~ N(0, 1):
//!   the upper envelope of the m lines ℓ_i(t) = a_i + b_i t is found exactly;
//!   on each of its segments the hard-max part has a closed-form Gaussian
//!   expectation (Φ and φ at the breakpoints) and the remainder, which
//!   decays like e^{−gap} away from the bends, is integrated by composite
//!   Gauss–Legendre with panels sized by the slopes. Exact to ~1e-12 for
//!   any slope. With all slopes ≤ 1 plain Gauss–Hermite of order 32 is used.
//! - **m = 3** (two logits), large variance: a *nested* rule — the line
//!   scheme along a direction q transversal to the three bends, under a
//!   one-dimensional outer integral over the orthogonal direction w.
//!   Integrating along q first turns each bend into a feature of width
//!   √(1 + α²)/|β| in w (α, β: the bend normal's components along q and w
//!   in whitened coordinates), which does not shrink with the variance; only the projection w* of the point
//!   where the three bends meet (lλ = 0) keeps a feature of width ≈ 1/σ, so
//!   the outer integral is split there and uses Gauss–Legendre panels graded
//!   towards it.
//! - **any m ≥ 3**: a pruned tensor Gauss–Hermite grid on the eigen-axes of
//!   Σ (order ≈ 5 + cσ² per axis, under an evaluation budget). For m = 3 it
//!   is used while its orders fit the budget, the nested rule beyond. For m ≥ 4 the bends meet along
//!   lines and planes, which no split of a tensor grid follows; the tensor
//!   rule is used, and its accuracy degrades once eigenvalues exceed ≈ 3
//!   (stated on `LogisticGaussian::entropy` in `lg`).

use crate::math::simplex::log_normaliser;
use crate::math::simplex::quadrature::{composite_legendre, gauss_hermite, MAX_ORDER};

/// Beyond a gap of this many logit units a class contributes < e^{-36} ≈ 2e-16.
const GAP_CUTOFF: f64 = 36.0;
/// Half-width of the window in t ~ N(0, 1) where remainders are integrated
/// (φ(9.5) ≈ 3e-20).
const T_WINDOW: f64 = 9.5;
/// Lines whose slopes are all ≤ this use plain Gauss–Hermite of order
/// [`GH_ORDER_LINE`] (the integrand is analytic in a strip of half-width ≥ π).
const GH_SLOPE_LINE: f64 = 1.0;
const GH_ORDER_LINE: usize = 32;
/// Gauss–Legendre order of the remainder panels.
const PANEL_ORDER: usize = 10;
/// Tensor nodes (or nested outer nodes) of relative weight below this are skipped.
const PRUNE_WEIGHT: f64 = 1e-14;
/// Integrand evaluations of one steep line integral (measured: ≈ 6 µs).
const LINE_EVALS: usize = 300;
/// Candidate inner directions tried by the nested rule (angles in [0, π)).
const NESTED_ANGLES: usize = 96;

/// What to integrate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Quantity {
    /// `[E ln(1 + Σ_j e^{x_j})]`.
    LogNormaliser,
    /// `[E λ_0 … E λ_{m−1}, E λ_i λ_j (row-major, lower triangle filled)]`.
    Moments,
}

impl Quantity {
    /// Length of the output buffer for m classes.
    pub(crate) fn len(self, m: usize) -> usize {
        match self {
            Quantity::LogNormaliser => 1,
            Quantity::Moments => m + m * m,
        }
    }
}

/// A Gaussian N(μ, Σ) given by its mean and eigen-axes, ready to integrate.
pub(crate) struct GaussianSoftmax<'a> {
    pub mean: &'a [f64],
    /// (standard deviation s_k, unit eigenvector v_k), any order.
    pub axes: &'a [(f64, Vec<f64>)],
    /// Maximal number of integrand evaluations.
    pub budget: usize,
}

/// How a d ≥ 2 expectation is computed.
#[derive(Debug, Clone, PartialEq)]
enum Plan {
    /// Tensor Gauss–Hermite: x-space displacement per unit z of each axis, and orders.
    Tensor {
        axes: Vec<Vec<f64>>,
        orders: Vec<usize>,
    },
    /// d = 2: the line scheme along `line` (x-space per unit t) at the outer
    /// nodes μ + w·`outer`, with weights that already include φ(w).
    Nested {
        line: Vec<f64>,
        outer: Vec<f64>,
        nodes: Vec<(f64, f64)>,
    },
}

impl GaussianSoftmax<'_> {
    /// E[quantity], written into `out` (length `quantity.len(m)`).
    pub(crate) fn expectation(&self, quantity: Quantity, out: &mut [f64]) {
        let d = self.mean.len();
        let m = d + 1;
        out.iter_mut().for_each(|v| *v = 0.0);
        let mut scratch = Scratch::new(m);
        if d == 1 {
            let b = [self.axes[0].0 * self.axes[0].1[0]];
            line_expectation(quantity, self.mean, &b, 1.0, out, &mut scratch);
            return;
        }
        match self.plan(quantity) {
            Plan::Tensor { axes, orders } => walk_tensor(self.mean, &axes, &orders, |x, w| {
                add_full(quantity, x, w, out, &mut scratch)
            }),
            Plan::Nested { line, outer, nodes } => {
                let mut a = vec![0.0; d];
                for (w, weight) in nodes {
                    for i in 0..d {
                        a[i] = self.mean[i] + w * outer[i];
                    }
                    line_expectation(quantity, &a, &line, weight, out, &mut scratch);
                }
            }
        }
    }

    /// The scheme [`Self::expectation`] uses, for diagnostics.
    pub(crate) fn describe(&self, quantity: Quantity) -> String {
        if self.mean.len() == 1 {
            return "line".into();
        }
        match self.plan(quantity) {
            Plan::Tensor { orders, .. } => format!("tensor {orders:?}"),
            Plan::Nested { nodes, .. } => format!("nested ({} outer nodes)", nodes.len()),
        }
    }

    /// The columns s_k v_k of L (Σ = L Lᵀ) in x-space.
    fn columns(&self) -> Vec<Vec<f64>> {
        self.axes
            .iter()
            .map(|(s, v)| v.iter().map(|c| s * c).collect())
            .collect()
    }

    /// Chooses the scheme: the tensor rule when its orders fit the budget
    /// (it is the cheaper one then), else for d = 2 the nested rule if it
    /// fits, else the tensor rule shrunk to the budget.
    fn plan(&self, quantity: Quantity) -> Plan {
        let d = self.mean.len();
        let l = self.columns();
        let mut orders: Vec<usize> = self
            .axes
            .iter()
            .map(|(s, _)| order_for(quantity, d, *s))
            .collect();
        let fits = orders.iter().all(|&n| n < MAX_ORDER) && cost(&orders) <= self.budget as f64;
        if !fits && d == 2 {
            if let Some(plan) = self.nested_plan(&l) {
                if matches!(&plan, Plan::Nested { nodes, .. } if nodes.len() * LINE_EVALS <= self.budget)
                {
                    return plan;
                }
            }
        }
        fit_budget(&mut orders, self.budget);
        Plan::Tensor { axes: l, orders }
    }

    /// The nested rule for d = 2: inner and outer directions (x-space) and
    /// the outer nodes with weights.
    fn nested_plan(&self, l: &[Vec<f64>]) -> Option<Plan> {
        // x = μ + L z; a bend normal n becomes Lᵀn in z.
        let to_z = |n: [f64; 2]| {
            [
                l[0][0] * n[0] + l[0][1] * n[1],
                l[1][0] * n[0] + l[1][1] * n[1],
            ]
        };
        let normals = [to_z([1.0, 0.0]), to_z([0.0, 1.0]), to_z([1.0, -1.0])];
        let to_x = |z: [f64; 2]| {
            vec![
                l[0][0] * z[0] + l[1][0] * z[1],
                l[0][1] * z[0] + l[1][1] * z[1],
            ]
        };
        // Inner direction q maximising the narrowest outer bend width |α/β|.
        let (q, width) = (0..NESTED_ANGLES)
            .map(|k| {
                let a = std::f64::consts::PI * k as f64 / NESTED_ANGLES as f64;
                let (q, u) = ([a.cos(), a.sin()], [-a.sin(), a.cos()]);
                let width = normals
                    .iter()
                    .map(|n| {
                        let (alpha, beta) = (n[0] * q[0] + n[1] * q[1], n[0] * u[0] + n[1] * u[1]);
                        (1.0 + alpha * alpha).sqrt() / beta.abs().max(1e-300)
                    })
                    .fold(f64::INFINITY, f64::min);
                (q, width)
            })
            .max_by(|a, b| a.1.total_cmp(&b.1))?;
        let u = [-q[1], q[0]];
        let (line, outer) = (to_x(q), to_x(u));
        // w* where the line through μ + w·outer along `line` meets lλ = 0.
        let det = outer[0] * line[1] - outer[1] * line[0];
        let w_star = (-self.mean[0] * line[1] + self.mean[1] * line[0]) / det;
        // Feature width at w*: one logit unit in x per |outer| per unit w.
        let eps = 1.0 / outer[0].hypot(outer[1]).max(1.0);
        let panel = (0.5 * width).min(0.5);
        let nodes = graded_normal_nodes(w_star, eps, panel);
        Some(Plan::Nested { line, outer, nodes })
    }
}

/// Panel edges on [lo, hi]: split at each anchor inside, with widths
/// growing ×1.6 away from it from `first` up to `widest`, and at most
/// `widest` elsewhere (the caller's composite rule subdivides).
fn graded_edges(lo: f64, hi: f64, anchors: &[f64], first: f64, widest: f64) -> Vec<f64> {
    let mut edges = vec![lo, hi];
    for &anchor in anchors.iter().filter(|a| **a >= lo && **a <= hi) {
        edges.push(anchor);
        for dir in [-1.0, 1.0] {
            let (mut h, mut x) = (first.min(widest), anchor);
            while h < widest {
                x += dir * h;
                if x <= lo || x >= hi {
                    break;
                }
                edges.push(x);
                h *= 1.6;
            }
        }
    }
    edges.sort_by(f64::total_cmp);
    edges
}

/// Nodes and weights for E[g(w)], w ~ N(0, 1), on [−T, T] by Gauss–Legendre
/// panels of width ≤ `panel`, split at `w_star` and graded towards it from
/// width `eps / 2`.
fn graded_normal_nodes(w_star: f64, eps: f64, panel: f64) -> Vec<(f64, f64)> {
    let mut nodes = Vec::new();
    for pair in graded_edges(-T_WINDOW, T_WINDOW, &[w_star], 0.5 * eps, panel).windows(2) {
        composite_legendre(pair[0], pair[1], panel, PANEL_ORDER, |w, wt| {
            nodes.push((w, wt * std_normal_pdf(w)))
        });
    }
    nodes
}

/// Gauss–Hermite order for a bend seen at standard deviation `s` (in
/// whitened units per logit unit): 5 + c·s², with c measured against
/// converged rules for an error ≈ 1e-7: E ln Z needs c = 8 in 2-D (the
/// error oscillates with the order; c = 5 missed by 10× on one case) and
/// c = 5 in 3-D/4-D where the cost grows like the fourth power; the
/// step-like softmax moments need c = 12.
fn order_for(quantity: Quantity, dim: usize, s: f64) -> usize {
    let c = match (quantity, dim) {
        (Quantity::LogNormaliser, 2) => 8.0,
        (Quantity::LogNormaliser, _) => 5.0,
        (Quantity::Moments, _) => 12.0,
    };
    ((5.0 + c * s * s).ceil() as usize).clamp(1, MAX_ORDER)
}

fn cost(orders: &[usize]) -> f64 {
    orders.iter().map(|&n| n as f64).product::<f64>()
}

/// Shrinks the largest orders until their product fits `budget`.
fn fit_budget(orders: &mut [usize], budget: usize) {
    let budget = budget.max(1) as f64;
    while cost(orders) > budget {
        let Some(i) = (0..orders.len()).max_by_key(|&i| orders[i]) else {
            return;
        };
        if orders[i] <= 2 {
            return;
        }
        orders[i] = (orders[i] * 7 / 8).max(2);
    }
}

/// Walks the pruned tensor Gauss–Hermite grid x = origin + Σ_k z_k axes[k]
/// depth-first, calling `f(x, w)` at every kept node.
fn walk_tensor(
    origin: &[f64],
    axes: &[Vec<f64>],
    orders: &[usize],
    mut f: impl FnMut(&[f64], f64),
) {
    let d = origin.len();
    let levels = axes.len();
    if levels == 0 {
        f(origin, 1.0);
        return;
    }
    let rules: Vec<_> = orders.iter().map(|&n| gauss_hermite(n)).collect();
    // offsets[k][i·d..] = z_i · axes[k]: the node's displacement on axis k.
    let offsets: Vec<Vec<f64>> = rules
        .iter()
        .zip(axes)
        .map(|(rule, axis)| {
            rule.nodes
                .iter()
                .flat_map(|z| axis.iter().map(move |v| z * v))
                .collect()
        })
        .collect();
    // Largest weight product of the axes after k: prunes whole sub-grids.
    let mut tail_max = vec![1.0; levels + 1];
    for k in (0..levels).rev() {
        tail_max[k] = tail_max[k + 1] * rules[k].weights.iter().fold(0.0_f64, |a, &b| a.max(b));
    }
    let threshold = PRUNE_WEIGHT * tail_max[0];
    let mut points = vec![0.0; (levels + 1) * d];
    points[..d].copy_from_slice(origin);
    let mut weights = vec![1.0; levels + 1];
    let mut index = vec![0usize; levels];
    let mut k = 0;
    loop {
        if index[k] == orders[k] {
            if k == 0 {
                break;
            }
            index[k] = 0;
            k -= 1;
            index[k] += 1;
            continue;
        }
        let i = index[k];
        let w = weights[k] * rules[k].weights[i];
        if w * tail_max[k + 1] < threshold {
            index[k] += 1;
            continue;
        }
        let (head, tail) = points.split_at_mut((k + 1) * d);
        let (parent, child) = (&head[k * d..], &mut tail[..d]);
        for ((c, p), o) in child
            .iter_mut()
            .zip(parent)
            .zip(&offsets[k][i * d..(i + 1) * d])
        {
            *c = p + o;
        }
        if k + 1 == levels {
            f(child, w);
            index[k] += 1;
        } else {
            weights[k + 1] = w;
            k += 1;
        }
    }
}

/// Reusable buffers of the integrand evaluations.
struct Scratch {
    /// Softmax values (or their remainders) per class.
    probabilities: Vec<f64>,
    /// e^{−gap} of each class below the envelope.
    exp_gaps: Vec<f64>,
    /// Offsets and slopes of the m lines ℓ_i(t) = offsets_i + slopes_i t.
    offsets: Vec<f64>,
    slopes: Vec<f64>,
    /// A logit point of m − 1 entries.
    point: Vec<f64>,
}

impl Scratch {
    fn new(m: usize) -> Self {
        let z = vec![0.0; m];
        Self {
            probabilities: z.clone(),
            exp_gaps: z.clone(),
            offsets: z.clone(),
            slopes: z,
            point: vec![0.0; m - 1],
        }
    }
}

/// out += w · f(x) for the full integrand at the logit x.
fn add_full(quantity: Quantity, x: &[f64], w: f64, out: &mut [f64], s: &mut Scratch) {
    match quantity {
        Quantity::LogNormaliser => out[0] += w * log_normaliser(x),
        Quantity::Moments => {
            crate::math::simplex::inverse_logit_into(x, &mut s.probabilities);
            let m = s.probabilities.len();
            for i in 0..m {
                let wp = w * s.probabilities[i];
                out[i] += wp;
                for j in 0..=i {
                    out[m + i * m + j] += wp * s.probabilities[j];
                }
            }
        }
    }
}

pub(crate) fn std_normal_cdf(t: f64) -> f64 {
    0.5 * libm::erfc(-t / std::f64::consts::SQRT_2)
}

fn std_normal_pdf(t: f64) -> f64 {
    if t.is_infinite() {
        return 0.0;
    }
    (-0.5 * t * t).exp() / (2.0 * std::f64::consts::PI).sqrt()
}

/// out += weight · E_t[f(a + b t)], t ~ N(0, 1): the line scheme of the
/// module doc. Lines ℓ_i = a_i + b_i t for the first m−1 classes, ℓ = 0 for
/// the reference class.
fn line_expectation(
    quantity: Quantity,
    a: &[f64],
    b: &[f64],
    weight: f64,
    out: &mut [f64],
    s: &mut Scratch,
) {
    let d = a.len();
    let m = d + 1;
    if b.iter().all(|v| v.abs() <= GH_SLOPE_LINE) {
        let rule = gauss_hermite(GH_ORDER_LINE);
        let mut x = std::mem::take(&mut s.point);
        for (&t, &w) in rule.nodes.iter().zip(&rule.weights) {
            for i in 0..d {
                x[i] = a[i] + b[i] * t;
            }
            add_full(quantity, &x, weight * w, out, s);
        }
        s.point = x;
        return;
    }
    s.offsets[..d].copy_from_slice(a);
    s.slopes[..d].copy_from_slice(b);
    s.offsets[d] = 0.0;
    s.slopes[d] = 0.0;
    // Upper envelope from t = −∞: start with the smallest slope (largest
    // offset on ties), then follow the first crossing by a steeper line.
    let mut top = 0;
    for j in 1..m {
        if s.slopes[j] < s.slopes[top]
            || (s.slopes[j] == s.slopes[top] && s.offsets[j] > s.offsets[top])
        {
            top = j;
        }
    }
    let mut start = f64::NEG_INFINITY;
    loop {
        let (la, lb) = (&s.offsets, &s.slopes);
        let mut next = f64::INFINITY;
        let mut next_top = top;
        for j in 0..m {
            if lb[j] > lb[top] {
                let t = ((la[top] - la[j]) / (lb[j] - lb[top])).max(start);
                if t < next || (t == next && lb[j] > lb[next_top]) {
                    next = t;
                    next_top = j;
                }
            }
        }
        segment(quantity, top, start, next, weight, out, s);
        if next_top == top || next == f64::INFINITY {
            break;
        }
        start = next;
        top = next_top;
    }
}

/// The contribution of one envelope segment [s0, s1] with top line `top`.
fn segment(
    quantity: Quantity,
    top: usize,
    s0: f64,
    s1: f64,
    weight: f64,
    out: &mut [f64],
    s: &mut Scratch,
) {
    let m = s.offsets.len();
    let (la, lb) = (&s.offsets, &s.slopes);
    // Hard-max part: ∫ ℓ_top φ = a (Φ(s1) − Φ(s0)) + b (φ(s0) − φ(s1)).
    let dcdf = std_normal_cdf(s1) - std_normal_cdf(s0);
    match quantity {
        Quantity::LogNormaliser => {
            out[0] +=
                weight * (la[top] * dcdf + lb[top] * (std_normal_pdf(s0) - std_normal_pdf(s1)))
        }
        Quantity::Moments => {
            out[top] += weight * dcdf;
            out[m + top * m + top] += weight * dcdf;
        }
    }
    // Remainder: where some other line is within GAP_CUTOFF of the top.
    let (w0, w1) = (s0.max(-T_WINDOW), s1.min(T_WINDOW));
    if w0 >= w1 {
        return;
    }
    let (mut lo, mut hi, mut steepest) = (f64::INFINITY, f64::NEG_INFINITY, 0.0_f64);
    for j in (0..m).filter(|&j| j != top) {
        let (g0, slope) = (la[top] - la[j], lb[top] - lb[j]);
        let (from, to) = if slope == 0.0 {
            if g0 < GAP_CUTOFF {
                (w0, w1)
            } else {
                continue;
            }
        } else {
            let t_cut = (GAP_CUTOFF - g0) / slope;
            if slope > 0.0 {
                (w0, w1.min(t_cut))
            } else {
                (w0.max(t_cut), w1)
            }
        };
        if from < to {
            lo = lo.min(from);
            hi = hi.max(to);
            steepest = steepest.max(slope.abs());
        }
    }
    if lo >= hi {
        return;
    }
    // Features of width 1/Δ sit at the breakpoints s0, s1 (a neighbour's gap
    // is 0 there and grows like Δ·|t − s|); panels grade away from them.
    let first = if steepest > 0.0 {
        (2.0 / steepest).min(1.0)
    } else {
        1.0
    };
    let (p, e) = (&mut s.probabilities, &mut s.exp_gaps);
    let edges = graded_edges(lo, hi, &[s0, s1], first, 1.0);
    for pair in edges.windows(2) {
        composite_legendre(pair[0], pair[1], 1.0, PANEL_ORDER, |t, wt| {
            let g = weight * wt * std_normal_pdf(t);
            let mut sum = 0.0;
            for j in 0..m {
                e[j] = if j == top {
                    0.0
                } else {
                    (-((la[top] - la[j]) + (lb[top] - lb[j]) * t).max(0.0)).exp()
                };
                sum += e[j];
            }
            match quantity {
                Quantity::LogNormaliser => out[0] += g * sum.ln_1p(),
                Quantity::Moments => {
                    let inv = 1.0 / (1.0 + sum);
                    for j in 0..m {
                        p[j] = e[j] * inv;
                    }
                    p[top] = -sum * inv; // λ_top − 1
                    for i in 0..m {
                        out[i] += g * p[i];
                    }
                    // λ_i λ_j minus its hard-max limit 1{i = j = top}.
                    for i in 0..m {
                        let pi = if i == top { inv } else { p[i] };
                        for j in 0..=i {
                            let pj = if j == top { inv } else { p[j] };
                            let v = if i == top && j == top {
                                -sum * inv * (1.0 + inv)
                            } else {
                                pi * pj
                            };
                            out[m + i * m + j] += g * v;
                        }
                    }
                }
            }
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    /// Brute force: the full integrand against φ on fine panels in t.
    fn brute_line(quantity: Quantity, a: &[f64], b: &[f64]) -> Vec<f64> {
        let m = a.len() + 1;
        let mut out = vec![0.0; quantity.len(m)];
        let mut s = Scratch::new(m);
        let steep = b.iter().fold(1.0_f64, |acc, v| acc.max(v.abs()));
        let mut x = vec![0.0; a.len()];
        composite_legendre(-12.0, 12.0, 0.1 / steep, 10, |t, w| {
            for i in 0..a.len() {
                x[i] = a[i] + b[i] * t;
            }
            add_full(quantity, &x, w * std_normal_pdf(t), &mut out, &mut s);
        });
        out
    }

    #[test]
    fn line_scheme_matches_brute_force() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(9);
        for case in 0..200 {
            let d = 1 + case % 4;
            let scale = [0.5, 3.0, 30.0][case % 3];
            let a: Vec<f64> = (0..d).map(|_| rng.random_range(-20.0..20.0)).collect();
            let b: Vec<f64> = (0..d)
                .map(|_| scale * rng.random_range(-1.0..1.0))
                .collect();
            for quantity in [Quantity::LogNormaliser, Quantity::Moments] {
                let mut out = vec![0.0; quantity.len(d + 1)];
                line_expectation(quantity, &a, &b, 1.0, &mut out, &mut Scratch::new(d + 1));
                let reference = brute_line(quantity, &a, &b);
                for (k, (x, r)) in out.iter().zip(&reference).enumerate() {
                    assert!(
                        (x - r).abs() < 1e-10,
                        "case {case} {quantity:?}[{k}] a={a:?} b={b:?}: {x} vs {r}"
                    );
                }
            }
        }
    }
}
