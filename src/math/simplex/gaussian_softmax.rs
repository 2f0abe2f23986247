//! Gaussian expectations of the softmax family with error control: for
//! x ~ N(μ, Σ) in R^{m−1} (a logit with the last class as reference), the
//! expected log-normaliser `E ln(1 + Σ_j e^{x_j})` of (6.78) and the moments
//! E(λ), E(λλᵀ) of λ = softmax([x, 0]) (6.79), each to a requested absolute
//! tolerance within a work limit, with an error estimate. The
//! logistic-Gaussian distribution (`lg`) is their only user.
//!
//! The integrands are smooth, but behave like their hard-max limits
//! (`max(0, x)`, the indicator of the largest class) with bends of width ≈ 1
//! logit unit along the hyperplanes x_i = 0 and x_i = x_j. Under a wide
//! Gaussian those bends are narrow in whitened coordinates, which is what
//! defeats a fixed Gauss–Hermite rule. The schemes:
//!
//! - **along a line** ([`line_expectation`]), x = a + b t with t ~ N(0, 1):
//!   the upper envelope of the m lines ℓ_i(t) = a_i + b_i t is found exactly;
//!   on each of its segments the hard-max part has a closed-form Gaussian
//!   expectation (Φ and φ at the breakpoints) and the remainder, which
//!   decays like e^{−gap} away from the bends, is integrated by composite
//!   Gauss–Legendre with panels sized by the slopes. Exact to ~1e-12 for
//!   any slope (tested against brute force to 1e-10). With all slopes ≤ 1
//!   plain Gauss–Hermite of order 32 is used. This is m = 2.
//! - **grid** on the eigen-axes of Σ: a Gauss–Hermite combination rule
//!   (tensor products of 1-D rules whose orders follow [`ORDERS`], summed
//!   with the inclusion–exclusion coefficients of their index set). The
//!   order an axis needs grows like its variance (a bend seen at standard
//!   deviation s needs ≈ c·s² nodes), so each axis gets its own target.
//! - **line × grid**: the line scheme along the widest eigen-axis, exact,
//!   under a grid over the others. Integrating along that axis first turns
//!   each bend whose normal has a component along it into a feature whose
//!   width does not shrink with that axis' variance.
//! - **plane** (m = 3 only): the line scheme along a direction q transversal
//!   to the three bends, under a one-dimensional outer integral over the
//!   orthogonal direction w, split and graded at the projection w* of the
//!   point where the three bends meet (a feature of width ≈ 1/σ).
//!
//! **Error control.** A scheme is a sequence of levels of growing cost. The
//! value at a level is compared with the one below; the error estimate is
//! [`SAFETY`] times their difference (plus the line scheme's floor), and
//! levels are raised until it is below the tolerance or the next level
//! would exceed the work limit, in which case the result says so. A level
//! more than three steps under the bends' resolution gives no estimate (∞):
//! the caller bounds the error by other means. The
//! scheme is chosen per Gaussian by its predicted cost (measured: the line
//! scheme's cost along the widest axis is counted at the mean).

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
/// Tensor nodes (or plane-rule outer nodes) of relative weight below this are skipped.
const PRUNE_WEIGHT: f64 = 1e-14;
/// Grids whose first two levels cost at most this many evaluations are
/// used without weighing the line families.
const LINE_FAMILY_FROM: f64 = 2000.0;
/// Candidate inner directions tried by the plane rule (angles in [0, π)).
const NESTED_ANGLES: usize = 96;
/// The 1-D Gauss–Hermite orders of the grid levels (×≈1.5 per level).
const ORDERS: [usize; 15] = [1, 3, 5, 7, 11, 17, 25, 37, 55, 83, 125, 187, 281, 421, 511];
/// The error estimate is this multiple of the change from the level below.
pub(crate) const SAFETY: f64 = 2.0;
/// Below this level (orders this many steps of [`ORDERS`] under the ones
/// that resolve the bends) no error estimate is given: the caller falls
/// back on proved bounds.
const LOWEST_TRUSTED_LEVEL: i32 = -3;
/// The levels' targets resolve the bends to this tolerance, or to the one
/// asked if coarser: the finest at which the tests confirmed the estimate
/// from level −3 up (H to 1e-4 at m = 10 integrates E ln Z to 1e-5).
const LADDER_TOLERANCE: f64 = 1e-5;
/// Error of the line scheme per unit weight (its tested accuracy).
pub(crate) const LINE_ERROR: f64 = 1e-10;

/// What to integrate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Quantity {
    /// `[E ln(1 + Σ_j e^{x_j})]`.
    LogNormaliser,
    /// `[E λ_0 … E λ_{m−1}]`.
    Mean,
    /// `[E λ_0 … E λ_{m−1}, E λ_i λ_j (row-major, lower triangle filled)]`.
    Moments,
}

impl Quantity {
    /// Length of the output buffer for m classes.
    pub(crate) fn len(self, m: usize) -> usize {
        match self {
            Quantity::LogNormaliser => 1,
            Quantity::Mean => m,
            Quantity::Moments => m + m * m,
        }
    }
}

/// How an expectation was computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scheme {
    /// m = 2: exact along the one line.
    Line,
    /// The Gauss–Hermite combination rule on all eigen-axes, at `level`.
    Grid { level: i32 },
    /// The line scheme along the widest eigen-axis under a grid on the others.
    LineGrid { level: i32 },
    /// m = 3: the line scheme under a graded outer rule, at `level`.
    Plane { level: i32 },
}

impl std::fmt::Display for Scheme {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Scheme::Line => write!(f, "line"),
            Scheme::Grid { level } => write!(f, "grid level {level}"),
            Scheme::LineGrid { level } => write!(f, "line × grid level {level}"),
            Scheme::Plane { level } => write!(f, "plane level {level}"),
        }
    }
}

/// An expectation with its error estimate.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Integral {
    /// `quantity.len(m)` values.
    pub values: Vec<f64>,
    /// Estimated absolute error of every value.
    pub error: f64,
    /// Integrand evaluations spent.
    pub evaluations: usize,
    pub scheme: Scheme,
}

/// A Gaussian N(μ, Σ) given by its mean and eigen-axes, ready to integrate.
pub(crate) struct GaussianSoftmax<'a> {
    pub mean: &'a [f64],
    /// (standard deviation s_k, unit eigenvector v_k), largest first.
    pub axes: &'a [(f64, Vec<f64>)],
}

/// A family of schemes, indexed by level.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Family {
    Grid,
    LineGrid,
    Plane,
}

impl GaussianSoftmax<'_> {
    /// E[quantity] to the absolute `tolerance` (on every value), spending at
    /// most `max_evaluations` integrand evaluations (the coarsest level, one
    /// evaluation per axis order 1, is computed whatever the limit).
    ///
    /// First the classes out of the race are dropped: with r the class of
    /// largest mean logit and y_j = x_j − x_r, dropping class j changes
    /// ln Z by at most E ln(1 + e^{y_j}) and each λ_i (λ_iλ_k: twice) by at
    /// most E σ(y_j), one-dimensional expectations the line scheme computes
    /// exactly. Classes are dropped, smallest bound first, while the bounds
    /// sum to at most a quarter of the tolerance (only those with
    /// E(y_j) < −3 sd(y_j) are tried); the rest is integrated with r as the
    /// reference class, the bounds added to the error.
    pub(crate) fn integrate(
        &self,
        quantity: Quantity,
        tolerance: f64,
        max_evaluations: usize,
    ) -> Integral {
        let d = self.mean.len();
        let m = d + 1;
        let mean = |j: usize| if j < d { self.mean[j] } else { 0.0 };
        let cov = |i: usize, j: usize| -> f64 {
            if i == d || j == d {
                return 0.0;
            }
            self.axes.iter().map(|(s, v)| s * s * v[i] * v[j]).sum()
        };
        let r = (0..m)
            .rev()
            .fold(d, |best, j| if mean(j) > mean(best) { j } else { best });
        let mut scratch = Scratch::new(2);
        let mut candidates: Vec<(usize, f64)> = Vec::new();
        for j in (0..m).filter(|&j| j != r) {
            let (a, var) = (mean(j) - mean(r), cov(j, j) + cov(r, r) - 2.0 * cov(j, r));
            let sd = var.max(0.0).sqrt();
            if a >= -3.0 * sd || a >= -3.0 {
                continue;
            }
            // ln(1 + e^y) for ln Z; σ(y) (the first entry of E λ at m = 2) for
            // the moments, twice for the products.
            let (integrand, factor) = match quantity {
                Quantity::LogNormaliser => (Quantity::LogNormaliser, 1.0),
                Quantity::Mean => (Quantity::Mean, 1.0),
                Quantity::Moments => (Quantity::Mean, 2.0),
            };
            let mut out = [0.0; 2];
            line_expectation(integrand, &[a], &[sd], 1.0, &mut out, &mut scratch);
            let bound = factor * out[0];
            candidates.push((j, bound + LINE_ERROR));
        }
        candidates.sort_by(|a, b| a.1.total_cmp(&b.1));
        let mut dropped_error = 0.0;
        let mut dropped = vec![false; m];
        let mut tail = Vec::new();
        for (j, bound) in candidates {
            if dropped_error + bound <= 0.25 * tolerance {
                dropped_error += bound;
                dropped[j] = true;
            } else if quantity == Quantity::LogNormaliser {
                tail.push(j);
            }
        }
        if r == d && !dropped.iter().any(|&x| x) && tail.is_empty() {
            let mut result = self.integrate_all(quantity, tolerance, max_evaluations);
            result.evaluations += scratch.evaluations;
            return result;
        }
        let y = |j: usize| mean(j) - mean(r);
        let y_cov = |i: usize, j: usize| cov(i, j) - cov(i, r) - cov(j, r) + cov(r, r);
        // E[quantity] over the classes `kept` and r (the reference).
        let reduce = |kept: &[usize], tolerance: f64, budget: usize| -> Integral {
            let k = kept.len();
            if k == 0 {
                let mut only = vec![0.0; quantity.len(1)];
                if quantity != Quantity::LogNormaliser {
                    only[0] = 1.0;
                    if quantity == Quantity::Moments {
                        only[1] = 1.0;
                    }
                }
                return Integral {
                    values: only,
                    error: 0.0,
                    evaluations: 0,
                    scheme: Scheme::Line,
                };
            }
            let y_mean: Vec<f64> = kept.iter().map(|&j| y(j)).collect();
            let axes = eigen_axes(nalgebra::DMatrix::from_fn(k, k, |a, b| {
                y_cov(kept[a], kept[b])
            }));
            GaussianSoftmax {
                mean: &y_mean,
                axes: &axes,
            }
            .integrate_all(quantity, tolerance, budget)
        };
        // The kept classes other than r, then r as the reference.
        let race: Vec<usize> = (0..m)
            .filter(|&j| j != r && !dropped[j] && !tail.contains(&j))
            .collect();
        let tolerance = tolerance - dropped_error;
        let (kept, inner) = if tail.is_empty() {
            let inner = reduce(&race, tolerance, max_evaluations);
            (race, inner)
        } else {
            // The race classes within half the limit, then the tail's share
            // if its outer grid fits what is left. Where that misses the
            // tolerance (or does not fit), the tail classes are integrated
            // with the race within what is left, and the smaller error kept.
            let inner = reduce(&race, tolerance, max_evaluations / 2);
            let mut spent = inner.evaluations;
            let race_means: Vec<f64> = race.iter().map(|&j| y(j)).collect();
            let tail_means: Vec<f64> = tail.iter().map(|&j| y(j)).collect();
            let index = |i: usize| {
                if i < race.len() {
                    race[i]
                } else {
                    tail[i - race.len()]
                }
            };
            let correction = TailCorrection::new(
                &race_means,
                &tail_means,
                |a, b| y_cov(index(a), index(b)),
                tolerance,
            );
            let left = max_evaluations.saturating_sub(spent);
            let split = correction.fits(left as f64).then(|| {
                let c = correction.integrate(tolerance - inner.error, left);
                spent += c.evaluations;
                Integral {
                    values: vec![inner.values[0] + c.values[0]],
                    error: inner.error + c.error,
                    evaluations: 0,
                    scheme: inner.scheme,
                }
            });
            let all: Vec<usize> = (0..m).filter(|&j| j != r && !dropped[j]).collect();
            let (kept, mut best) = match split {
                Some(split) if split.error <= tolerance => (race, split),
                split => {
                    let full = reduce(&all, tolerance, max_evaluations.saturating_sub(spent));
                    spent += full.evaluations;
                    match split {
                        Some(split) if split.error < full.error => (race, split),
                        _ => (all, full),
                    }
                }
            };
            best.evaluations = spent;
            (kept, best)
        };
        let k = kept.len();
        let mut values = vec![0.0; quantity.len(m)];
        let (reduced, error, evaluations, scheme) =
            (inner.values, inner.error, inner.evaluations, inner.scheme);
        // Reduced index i < k is class kept[i]; index k is r.
        let full = |i: usize| if i < k { kept[i] } else { r };
        match quantity {
            Quantity::LogNormaliser => values[0] = mean(r) + reduced[0],
            Quantity::Mean | Quantity::Moments => {
                for i in 0..=k {
                    values[full(i)] = reduced[i];
                }
                if quantity == Quantity::Moments {
                    for i in 0..=k {
                        for j in 0..=i {
                            let (a, b) = (full(i), full(j));
                            let (hi, lo) = if a >= b { (a, b) } else { (b, a) };
                            values[m + hi * m + lo] = reduced[k + 1 + i * (k + 1) + j];
                        }
                    }
                }
            }
        }
        Integral {
            values,
            error: error + dropped_error,
            evaluations: evaluations + scratch.evaluations,
            scheme,
        }
    }

    /// [`Self::integrate`] over every class, with the last as reference.
    fn integrate_all(
        &self,
        quantity: Quantity,
        tolerance: f64,
        max_evaluations: usize,
    ) -> Integral {
        let d = self.mean.len();
        let m = d + 1;
        let mut scratch = Scratch::new(m);
        let mut out = vec![0.0; quantity.len(m)];
        if d == 1 {
            let b = [self.axes[0].0 * self.axes[0].1[0]];
            line_expectation(quantity, self.mean, &b, 1.0, &mut out, &mut scratch);
            return Integral {
                values: out,
                error: LINE_ERROR,
                evaluations: scratch.evaluations,
                scheme: Scheme::Line,
            };
        }
        // One ladder for every tolerance finer than LADDER_TOLERANCE: a
        // finer one climbs the same levels further, so asking for more never
        // stops at coarser, untrusted levels than asking for less would.
        let targets = self.target_levels(quantity, tolerance.max(LADDER_TOLERANCE));
        let budget = max_evaluations as f64;
        let terms = Terms::new(&targets, max_evaluations as f64);
        let (family, start, line_cost) = self.choose(quantity, &terms, budget, &mut scratch);
        let Climbed {
            values: previous,
            mut error,
            level,
        } = climb(
            start,
            tolerance,
            budget,
            &mut scratch,
            |level| self.cost(family, level, &terms, line_cost),
            &mut |level, scratch| self.evaluate(quantity, family, level, &terms, &mut out, scratch),
        );
        if level < LOWEST_TRUSTED_LEVEL {
            // Too coarse for the bends: the change between levels says
            // nothing about the error (measured: it missed by 2× at level −8).
            error = f64::INFINITY;
        }
        let scheme = match family {
            Family::Grid => Scheme::Grid { level },
            Family::LineGrid => Scheme::LineGrid { level },
            Family::Plane => Scheme::Plane { level },
        };
        Integral {
            values: previous,
            error,
            evaluations: scratch.evaluations,
            scheme,
        }
    }

    /// Per axis, the index into [`ORDERS`] of the Gauss–Hermite order that
    /// resolves a bend seen at the axis' standard deviation s to the
    /// tolerance: n ≈ 3 + c·s²·(ln(1/tol)/ln 10⁷)², from the analyticity
    /// strip of half-width π/s (the error of an n-point rule decays like
    /// e^{−(π/s)√(2n)}), with c measured against converged rules (E ln Z:
    /// c = 5; the step-like softmax moments: c = 12).
    fn target_levels(&self, quantity: Quantity, tolerance: f64) -> Vec<usize> {
        let c = match quantity {
            Quantity::LogNormaliser => 5.0,
            Quantity::Mean | Quantity::Moments => 12.0,
        };
        let digits = (tolerance.clamp(1e-14, 1e-1).ln() / 1e-7f64.ln()).powi(2);
        self.axes
            .iter()
            .map(|(s, _)| {
                let n = 3.0 + c * s * s * digits;
                ORDERS
                    .iter()
                    .position(|&o| o as f64 >= n)
                    .unwrap_or(ORDERS.len() - 1)
            })
            .collect()
    }

    /// Evaluations of one line integral along the widest axis through the
    /// mean (the line × grid and plane rules' unit of cost).
    fn line_cost(&self, quantity: Quantity, scratch: &mut Scratch) -> f64 {
        let (s, v) = &self.axes[0];
        let b: Vec<f64> = v.iter().map(|c| s * c).collect();
        let mut sink = vec![0.0; quantity.len(self.mean.len() + 1)];
        let before = scratch.evaluations;
        line_expectation(quantity, self.mean, &b, 1.0, &mut sink, scratch);
        (scratch.evaluations - before) as f64
    }

    /// The family whose levels −1 and 0 (0: every axis at its target) cost
    /// least, and the level to start from: −2, or lower while the first three
    /// levels would exceed the work limit (at least one level is computed).
    /// Also returns the cost of one line (∞ where no line family is weighed).
    fn choose(
        &self,
        quantity: Quantity,
        terms: &Terms,
        budget: f64,
        scratch: &mut Scratch,
    ) -> (Family, i32, f64) {
        let d = self.mean.len();
        let pair_at = |f: Family, level: i32, line_cost: f64| {
            self.cost(f, level, terms, line_cost) + self.cost(f, level + 1, terms, line_cost)
        };
        // A line costs tens to hundreds of evaluations: the line families
        // are only weighed against a grid that is larger than that.
        let mut families = vec![Family::Grid];
        let mut line_cost = f64::INFINITY;
        if self.axes[0].0 > GH_SLOPE_LINE
            && !(pair_at(Family::Grid, -1, line_cost) <= LINE_FAMILY_FROM)
        {
            line_cost = self.line_cost(quantity, scratch);
            families.push(Family::LineGrid);
            if d == 2 {
                families.push(Family::Plane);
            }
        }
        let pair = |f: Family, level: i32| pair_at(f, level, line_cost);
        let family = families
            .into_iter()
            .min_by(|a, b| pair(*a, -1).total_cmp(&pair(*b, -1)))
            .unwrap_or(Family::Grid);
        // Upwards from the coarsest (every order 1; the plane rule's widest
        // panels), so that no large grid is built in vain.
        let widest = |first: usize| terms.targets[first..].iter().copied().max().unwrap_or(0);
        let lowest = match family {
            Family::Grid => -(widest(0) as i32),
            Family::LineGrid => -(widest(1) as i32),
            Family::Plane => -2,
        };
        let triple =
            |level: i32| pair(family, level) + self.cost(family, level + 2, terms, line_cost);
        (family, start_level(lowest, budget, triple), line_cost)
    }

    /// Predicted evaluations of a family at a level (∞ beyond the rules).
    fn cost(&self, family: Family, level: i32, terms: &Terms, line_cost: f64) -> f64 {
        match family {
            Family::Grid => terms
                .get(0, level)
                .map_or(f64::INFINITY, |t| terms_cost(&t)),
            Family::LineGrid => terms
                .get(1, level)
                .map_or(f64::INFINITY, |t| terms_cost(&t) * line_cost),
            Family::Plane => {
                plane_nodes(self, level).map_or(f64::INFINITY, |n| n.nodes.len() as f64 * line_cost)
            }
        }
    }

    /// The values of one family at one level (a fresh buffer).
    fn evaluate(
        &self,
        quantity: Quantity,
        family: Family,
        level: i32,
        terms: &Terms,
        out: &mut [f64],
        s: &mut Scratch,
    ) -> Vec<f64> {
        out.iter_mut().for_each(|v| *v = 0.0);
        let columns = self.columns();
        match family {
            Family::Grid => {
                for (coefficient, orders) in terms
                    .get(0, level)
                    .as_deref()
                    .map_or(&[][..], |t| t.as_slice())
                {
                    let coefficient = *coefficient;
                    walk_tensor(self.mean, &columns, orders, |x, w| {
                        add_full(quantity, x, coefficient * w, out, s)
                    });
                }
            }
            Family::LineGrid => {
                let line = columns[0].clone();
                for (coefficient, orders) in terms
                    .get(1, level)
                    .as_deref()
                    .map_or(&[][..], |t| t.as_slice())
                {
                    let coefficient = *coefficient;
                    walk_tensor(self.mean, &columns[1..], orders, |x, w| {
                        line_expectation(quantity, x, &line, coefficient * w, out, s)
                    });
                }
            }
            Family::Plane => {
                if let Some(plan) = plane_nodes(self, level) {
                    let d = self.mean.len();
                    let mut a = vec![0.0; d];
                    for (w, weight) in plan.nodes {
                        for i in 0..d {
                            a[i] = self.mean[i] + w * plan.outer[i];
                        }
                        line_expectation(quantity, &a, &plan.line, weight, out, s);
                    }
                }
            }
        }
        out.to_vec()
    }

    /// The columns s_k v_k of L (Σ = L Lᵀ) in x-space.
    fn columns(&self) -> Vec<Vec<f64>> {
        self.axes
            .iter()
            .map(|(s, v)| v.iter().map(|c| s * c).collect())
            .collect()
    }
}

/// The eigen-axes of a covariance: (standard deviation, unit direction),
/// largest first (none for a 0×0 matrix).
pub(crate) fn eigen_axes(cov: nalgebra::DMatrix<f64>) -> Vec<(f64, Vec<f64>)> {
    if cov.is_empty() {
        return Vec::new();
    }
    let eig = cov.symmetric_eigen();
    let mut axes: Vec<(f64, Vec<f64>)> = (0..eig.eigenvalues.len())
        .map(|i| {
            (
                eig.eigenvalues[i].max(0.0).sqrt(),
                eig.eigenvectors.column(i).iter().copied().collect(),
            )
        })
        .collect();
    axes.sort_by(|a, b| b.0.total_cmp(&a.0));
    axes
}

/// The tail classes' share of E ln(1 + Σ_j e^{y_j}), the expected
/// log-normaliser of (6.78), in logits y relative to
/// the leading class: `E ln Z(y) − E ln Z(y_K)` for the race classes K (means
/// `race`) and the tail classes T (means `tail`, each far below the leader),
/// with `cov(a, b)` the covariance of y over the race then the tail indices.
///
/// With L = ln Z(y_K), `ln Z(y) − L = ln(1 + Σ_T e^{u_j})`, u_j = y_j − L.
/// Its first-order part Σ_T ln(1 + e^{u_j}) exceeds it by at most
/// Σ_{j<k} ln(1 + e^{u_j + u_k}) (since ln(1 + Σ a) ≤ Σ ln(1 + a) and
/// ln(1+a) + ln(1+b) − ln(1+a+b) = ln(1 + ab/(1+a+b)) ≤ ln(1 + ab), by
/// induction over the classes); the result is the first-order part less half
/// that bound, its error half the bound plus the outer rule's. Given y_K,
/// each y_j (and each y_j + y_k) is Gaussian, so its term is the line scheme
/// at m = 2 (exact); the outer expectation over y_K is a Gauss–Hermite grid
/// on y_K's eigen-axes, raised level by level as in the grid family.
struct TailCorrection<'a> {
    race: &'a [f64],
    terms: Vec<TailTerm>,
    axes: Vec<(f64, Vec<f64>)>,
    targets: Vec<usize>,
    /// Evaluations per outer node: one ln Z and one line per term (the
    /// lines' cost at the mean).
    node_cost: f64,
}

/// One line integral of the tail: E ln(1 + e^{c − classes·L}) for c the sum
/// of `classes` tail logits (one class, or a pair's bound), Gaussian given
/// y_K with mean `offset + beta·y_K` and sd `sd`.
struct TailTerm {
    offset: f64,
    beta: Vec<f64>,
    sd: f64,
    classes: usize,
}

impl TailTerm {
    /// The line's offset at the race point `y` (ln Z(y) = `ln_z`).
    fn at(&self, y: &[f64], ln_z: f64) -> f64 {
        self.offset + self.beta.iter().zip(y).map(|(b, v)| b * v).sum::<f64>()
            - self.classes as f64 * ln_z
    }
}

impl<'a> TailCorrection<'a> {
    fn new(
        race: &'a [f64],
        tail: &[f64],
        cov: impl Fn(usize, usize) -> f64,
        tolerance: f64,
    ) -> Self {
        let k = race.len();
        let race_cov = nalgebra::DMatrix::from_fn(k, k, &cov);
        let inverse = race_cov.clone().try_inverse();
        let mut terms = Vec::new();
        let mut add_term = |pick: &[usize]| {
            let cross =
                nalgebra::DVector::from_fn(k, |a, _| pick.iter().map(|&j| cov(a, k + j)).sum());
            let var: f64 = pick
                .iter()
                .flat_map(|&i| pick.iter().map(move |&j| (i, j)))
                .map(|(i, j)| cov(k + i, k + j))
                .sum();
            let beta = inverse
                .as_ref()
                .map_or_else(|| nalgebra::DVector::zeros(k), |inv| inv * &cross);
            let sd = (var - cross.dot(&beta)).max(0.0).sqrt();
            let offset = pick.iter().map(|&j| tail[j]).sum::<f64>()
                - beta.dot(&nalgebra::DVector::from_column_slice(race));
            terms.push(TailTerm {
                offset,
                beta: beta.iter().copied().collect(),
                sd,
                classes: pick.len(),
            });
        };
        for j in 0..tail.len() {
            add_term(&[j]);
        }
        for j in 0..tail.len() {
            for l in j + 1..tail.len() {
                add_term(&[j, l]);
            }
        }
        // (No race class but the leader: no axes, one node.)
        let axes = eigen_axes(race_cov);
        let outer = GaussianSoftmax {
            mean: race,
            axes: &axes,
        };
        let targets = outer.target_levels(Quantity::LogNormaliser, tolerance.max(LADDER_TOLERANCE));
        let mut scratch = Scratch::new(2);
        let mut sink = [0.0; 2];
        for term in &terms {
            // At the race mean, with ln Z taken as 0: a representative line.
            line_expectation(
                Quantity::LogNormaliser,
                &[term.at(race, 0.0)],
                &[term.sd],
                1.0,
                &mut sink,
                &mut scratch,
            );
        }
        let node_cost = 1.0 + scratch.evaluations as f64;
        TailCorrection {
            race,
            terms,
            axes,
            targets,
            node_cost,
        }
    }

    fn cost(&self, grids: &Terms, level: i32) -> f64 {
        grids
            .get(0, level)
            .map_or(f64::INFINITY, |t| terms_cost(&t) * self.node_cost)
    }

    /// The cost of levels `level` … `level` + 2.
    fn three_levels(&self, grids: &Terms, level: i32) -> f64 {
        (level..=level + 2).map(|l| self.cost(grids, l)).sum()
    }

    /// Whether levels −2, −1 and 0 fit within `budget` evaluations.
    fn fits(&self, budget: f64) -> bool {
        self.three_levels(&Terms::new(&self.targets, budget), -2) <= budget
    }

    fn integrate(&self, tolerance: f64, max_evaluations: usize) -> Integral {
        let budget = max_evaluations as f64;
        let grids = Terms::new(&self.targets, budget);
        let columns = GaussianSoftmax {
            mean: self.race,
            axes: &self.axes,
        }
        .columns();
        let mut evaluate = |level: i32, scratch: &mut Scratch| -> Vec<f64> {
            // [first-order part − half the pair bound, half the pair bound]
            let mut sums = [0.0; 2];
            let mut out = [0.0; 2];
            for (coefficient, orders) in grids
                .get(0, level)
                .as_deref()
                .map_or(&[][..], |t| t.as_slice())
            {
                walk_tensor(self.race, &columns, orders, |y, w| {
                    let ln_z = log_normaliser(y);
                    scratch.evaluations += 1;
                    for term in &self.terms {
                        out[0] = 0.0;
                        line_expectation(
                            Quantity::LogNormaliser,
                            &[term.at(y, ln_z)],
                            &[term.sd],
                            coefficient * w,
                            &mut out,
                            scratch,
                        );
                        if term.classes == 1 {
                            sums[0] += out[0];
                        } else {
                            sums[0] -= 0.5 * out[0];
                            sums[1] += 0.5 * out[0];
                        }
                    }
                });
            }
            sums.to_vec()
        };
        let lowest = -(self.targets.iter().copied().max().unwrap_or(0) as i32);
        let level = start_level(lowest, budget, |level| self.three_levels(&grids, level));
        let mut scratch = Scratch::new(2);
        let climbed = climb(
            level,
            tolerance,
            budget,
            &mut scratch,
            |l| self.cost(&grids, l),
            &mut evaluate,
        );
        let error = if climbed.level < LOWEST_TRUSTED_LEVEL {
            f64::INFINITY
        } else {
            climbed.error
        };
        Integral {
            values: vec![climbed.values[0]],
            error: error + climbed.values[1] + self.terms.len() as f64 * LINE_ERROR,
            evaluations: scratch.evaluations,
            scheme: Scheme::Grid {
                level: climbed.level,
            },
        }
    }
}

/// The level a ladder starts from: −2, so that levels −2 … 0 give the two
/// changes the estimate needs, or lower (down to `lowest`) while those three
/// levels (`three(level)`: the cost of level … level + 2) exceed the budget.
fn start_level(lowest: i32, budget: f64, three: impl Fn(i32) -> f64) -> i32 {
    let mut level = lowest.min(-2);
    while level < -2 && three(level + 1) <= budget {
        level += 1;
    }
    level
}

/// A ladder's last level: its values, error estimate and level.
struct Climbed {
    values: Vec<f64>,
    error: f64,
    level: i32,
}

/// Raises levels one at a time from `start` (computed first, whatever its
/// cost) while the next level's predicted `cost` fits the budget, until the
/// error estimate is within the tolerance. The estimate is [`SAFETY`] times
/// the larger of the last two changes between levels (∞ before two), plus
/// [`LINE_ERROR`]: one small change can be two coarse levels agreeing by
/// chance.
fn climb(
    start: i32,
    tolerance: f64,
    budget: f64,
    scratch: &mut Scratch,
    cost: impl Fn(i32) -> f64,
    evaluate: &mut impl FnMut(i32, &mut Scratch) -> Vec<f64>,
) -> Climbed {
    let mut level = start;
    let mut previous = evaluate(level, scratch);
    let (mut error, mut last_change) = (f64::INFINITY, f64::INFINITY);
    while scratch.evaluations as f64 + cost(level + 1) <= budget {
        let current = evaluate(level + 1, scratch);
        let change = previous
            .iter()
            .zip(&current)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0_f64, f64::max);
        error = SAFETY * change.max(last_change) + LINE_ERROR;
        last_change = change;
        previous = current;
        level += 1;
        if error <= tolerance {
            break;
        }
    }
    Climbed {
        values: previous,
        error,
        level,
    }
}

/// The grid terms of one integration, by (first axis, level), each built
/// once: the sparse grids' coefficients cost more than their cheapest levels.
struct Terms<'a> {
    targets: &'a [usize],
    /// Sparse index sets whose tensors hold more nodes than this are not built.
    max_nodes: f64,
    built: std::cell::RefCell<std::collections::HashMap<(usize, i32), BuiltTerms>>,
}

type GridTerms = Vec<(f64, Vec<usize>)>;
type BuiltTerms = Option<std::rc::Rc<GridTerms>>;

impl<'a> Terms<'a> {
    fn new(targets: &'a [usize], max_nodes: f64) -> Self {
        Terms {
            targets,
            max_nodes,
            built: Default::default(),
        }
    }

    /// The terms over the axes from `first` on at `level` (`None` past the
    /// largest order or beyond `max_nodes`).
    fn get(&self, first: usize, level: i32) -> BuiltTerms {
        self.built
            .borrow_mut()
            .entry((first, level))
            .or_insert_with(|| {
                grid_terms(&self.targets[first..], level, self.max_nodes).map(std::rc::Rc::new)
            })
            .clone()
    }
}

/// Up to this many axes the grid is the full tensor box; beyond, sparse.
const TENSOR_AXES: usize = 4;

/// The terms (coefficient, per-axis orders) of the grid at `level` (0:
/// every axis at its target t_k; the levels differ by one entry of
/// [`ORDERS`] on the widest axis). `None` past the largest order.
///
/// Up to [`TENSOR_AXES`] axes, the tensor box l_k ≤ t_k + level. Beyond,
/// Smolyak's combination technique on the anisotropic index set
/// {l : Σ_k l_k / t_k ≤ 1 + level / T} (T the largest target; an axis with
/// t_k = 0 stays at order 1), so each axis alone reaches its target at
/// level 0, with coefficients Σ_{e ∈ {0,1}^d} (−1)^{|e|} [l + e ∈ I].
/// A sparse index set whose tensors hold more than `max_nodes` nodes in all
/// is not built (`None`): it is past the work limit (its terms of non-zero
/// coefficient are a subset).
fn grid_terms(targets: &[usize], level: i32, max_nodes: f64) -> Option<GridTerms> {
    if targets.len() <= TENSOR_AXES {
        let mut orders = Vec::with_capacity(targets.len());
        for &t in targets {
            let l = (t as i32 + level).max(0) as usize;
            orders.push(*ORDERS.get(l)?);
        }
        return Some(vec![(1.0, orders)]);
    }
    let top = targets.iter().copied().max().unwrap_or(0);
    if top == 0 {
        return Some(vec![(1.0, vec![1; targets.len()])]);
    }
    // The widest axis reaches index top + level, in integers: the float
    // top·reach can round below an integer that `inside`'s slack admits.
    let widest = top as i32 + level;
    if widest < 0 || widest >= ORDERS.len() as i32 {
        return None;
    }
    let reach = 1.0 + level as f64 / top as f64;
    let inside = |l: &[usize]| -> bool {
        let mut used = 0.0;
        for (&lk, &t) in l.iter().zip(targets) {
            if lk > 0 {
                if t == 0 {
                    return false;
                }
                used += lk as f64 / t as f64;
            }
        }
        used <= reach + 1e-12
    };
    let d = targets.len();
    let mut indices: Vec<Vec<usize>> = Vec::new();
    let mut l = vec![0usize; d];
    // Depth-first over the downward-closed set; false once it is too large.
    fn collect(
        k: usize,
        l: &mut Vec<usize>,
        inside: &dyn Fn(&[usize]) -> bool,
        out: &mut Vec<Vec<usize>>,
        nodes: &mut f64,
        cap: f64,
    ) -> bool {
        if k == l.len() {
            *nodes += l.iter().map(|&i| ORDERS[i] as f64).product::<f64>();
            out.push(l.clone());
            return *nodes <= cap;
        }
        loop {
            if !collect(k + 1, l, inside, out, nodes, cap) {
                return false;
            }
            l[k] += 1;
            if !inside(l) {
                l[k] = 0;
                return true;
            }
        }
    }
    if !collect(0, &mut l, &inside, &mut indices, &mut 0.0, max_nodes) {
        return None;
    }
    let mut terms = Vec::new();
    let mut probe = vec![0usize; d];
    for index in &indices {
        // Only axes that can step up inside I matter (I is downward closed),
        // and if all of them can together the signed sum cancels to 0.
        let free: Vec<usize> = (0..d)
            .filter(|&k| {
                probe.copy_from_slice(index);
                probe[k] += 1;
                inside(&probe)
            })
            .collect();
        probe.copy_from_slice(index);
        free.iter().for_each(|&k| probe[k] += 1);
        if !free.is_empty() && inside(&probe) {
            continue;
        }
        let mut coefficient = 0i64;
        for e in 0..(1u32 << free.len()) {
            probe.copy_from_slice(index);
            for (bit, &k) in free.iter().enumerate() {
                probe[k] += ((e >> bit) & 1) as usize;
            }
            if inside(&probe) {
                coefficient += if e.count_ones() % 2 == 0 { 1 } else { -1 };
            }
        }
        if coefficient != 0 {
            terms.push((
                coefficient as f64,
                index.iter().map(|&i| ORDERS[i]).collect(),
            ));
        }
    }
    Some(terms)
}

fn terms_cost(terms: &[(f64, Vec<usize>)]) -> f64 {
    terms
        .iter()
        .map(|(_, o)| o.iter().map(|&n| n as f64).product::<f64>())
        .sum()
}

/// The plane rule for d = 2 at `level`: inner and outer directions (x-space)
/// and the outer nodes with weights; panels halve per level.
struct PlanePlan {
    line: Vec<f64>,
    outer: Vec<f64>,
    nodes: Vec<(f64, f64)>,
}

fn plane_nodes(g: &GaussianSoftmax<'_>, level: i32) -> Option<PlanePlan> {
    if g.mean.len() != 2 || !(-2..=8).contains(&level) {
        return None;
    }
    let l = g.columns();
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
    let w_star = (-g.mean[0] * line[1] + g.mean[1] * line[0]) / det;
    // Feature width at w*: one logit unit in x per |outer| per unit w.
    let eps = 1.0 / outer[0].hypot(outer[1]).max(1.0);
    let scale = 0.5f64.powi(level + 1);
    let panel = (0.5 * width).min(0.5) * 2.0 * scale;
    let nodes = graded_normal_nodes(w_star, eps * 2.0 * scale, panel);
    Some(PlanePlan { line, outer, nodes })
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
            let weight = wt * std_normal_pdf(w);
            if weight > PRUNE_WEIGHT {
                nodes.push((w, weight))
            }
        });
    }
    nodes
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
    let rules: Vec<_> = orders
        .iter()
        .map(|&n| gauss_hermite(n.min(MAX_ORDER)))
        .collect();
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
        if index[k] == rules[k].nodes.len() {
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
    /// Integrand evaluations so far.
    evaluations: usize,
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
            evaluations: 0,
        }
    }
}

/// out += w · f(x) for the full integrand at the logit x.
fn add_full(quantity: Quantity, x: &[f64], w: f64, out: &mut [f64], s: &mut Scratch) {
    s.evaluations += 1;
    match quantity {
        Quantity::LogNormaliser => out[0] += w * log_normaliser(x),
        Quantity::Mean => {
            crate::math::simplex::inverse_logit_into(x, &mut s.probabilities);
            for (o, p) in out.iter_mut().zip(&s.probabilities) {
                *o += w * p;
            }
        }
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
        Quantity::Mean => out[top] += weight * dcdf,
        Quantity::Moments => {
            out[top] += weight * dcdf;
            out[m + top * m + top] += weight * dcdf;
        }
    }
    s.evaluations += 1;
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
    let (p, e, count) = (&mut s.probabilities, &mut s.exp_gaps, &mut s.evaluations);
    let edges = graded_edges(lo, hi, &[s0, s1], first, 1.0);
    for pair in edges.windows(2) {
        composite_legendre(pair[0], pair[1], 1.0, PANEL_ORDER, |t, wt| {
            let g = weight * wt * std_normal_pdf(t);
            *count += 1;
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
                Quantity::Mean => {
                    let inv = 1.0 / (1.0 + sum);
                    for j in 0..m {
                        out[j] += g * if j == top { -sum * inv } else { e[j] * inv };
                    }
                }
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

    /// A sparse grid whose widest axis would pass the last order is not
    /// built, for every widest target: the float bound 9·(1 + 6/9) rounds to
    /// 14.999…, which once let an index past [`ORDERS`] through (a panic).
    #[test]
    fn a_sparse_grid_past_the_last_order_is_refused() {
        for top in 1..ORDERS.len() {
            let targets = [top, 0, 0, 1.min(top - 1), 0];
            let past = (ORDERS.len() - top) as i32;
            assert!(grid_terms(&targets, past, f64::INFINITY).is_none(), "{top}");
            let last = grid_terms(&targets, past - 1, f64::INFINITY);
            assert!(last.is_some_and(|t| t
                .iter()
                .any(|(_, orders)| orders[0] == ORDERS[ORDERS.len() - 1])));
        }
    }
}
