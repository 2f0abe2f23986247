//! Tests of the rewards, the predictions and the search.

use crate::TestResult;

use super::*;
use crate::graph::Key;
use crate::math::camera::CameraConfig;
use crate::math::geometry::{Pose2, Viewpoint};
use crate::math::simplex::inverse_logit;
use crate::math::simplex::lg::{Accuracy, LogisticGaussian};
use crate::models::ClassifierUncertaintyModel;
use crate::planning::predict::{sample_categorical, sample_normal};
use crate::Result;
use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand::{Rng, RngExt};
use std::sync::Arc;

/// ∫ f(x) N(x; μ, s²) dx by the trapezoid rule on ±12 s (error far
/// below the tolerances used).
fn expect_1d(mu: f64, s: f64, f: impl Fn(f64) -> f64) -> f64 {
    let n = 200_000;
    let (a, b) = (mu - 12.0 * s, mu + 12.0 * s);
    let h = (b - a) / n as f64;
    (0..=n)
        .map(|i| {
            let x = a + i as f64 * h;
            let w = if i == 0 || i == n { 0.5 } else { 1.0 };
            let z = (x - mu) / s;
            w * f(x) * (-0.5 * z * z).exp() / (s * (2.0 * std::f64::consts::PI).sqrt())
        })
        .sum::<f64>()
        * h
}

#[test]
fn rewards_by_hand_on_two_classes() -> TestResult {
    // R2 of a categorical belief: −H(p).
    let p = Categorical(vec![0.8, 0.2]);
    let by_hand = 0.8 * 0.8f64.ln() + 0.2 * 0.2f64.ln();
    let objects: Vec<Box<dyn ClassPosterior>> = vec![Box::new(p.clone())];
    let exact = R2.reward(&objects, Accuracy::PLANNING);
    assert!((exact.value - by_hand).abs() < 1e-15 && exact.error == 0.0);
    // A logistic-Gaussian, m = 2: H(λ) = H(lλ) + E(lλ) − 2 E ln(1 + e^{lλ}),
    // E(λ_0) = E[σ(lλ)], by dense quadrature here.
    let (mu, var): (f64, f64) = (1.0, 0.5);
    let s = var.sqrt();
    let h_logit = 0.5 * (2.0 * std::f64::consts::PI * std::f64::consts::E * var).ln();
    let e_lse = expect_1d(mu, s, |x| (1.0 + x.exp()).ln());
    let h = h_logit + mu - 2.0 * e_lse;
    let e0 = expect_1d(mu, s, |x| 1.0 / (1.0 + (-x).exp()));
    let lg = LogisticGaussian::new(vec![mu], DMatrix::from_element(1, 1, var))?;
    let objects: Vec<Box<dyn ClassPosterior>> = vec![Box::new(lg.clone()), Box::new(lg)];
    // Each reward within its error of the reference, at a coarse and the
    // planning accuracy.
    let h_mean = -(e0 * e0.ln() + (1.0 - e0) * (1.0 - e0).ln());
    let coarse = Accuracy {
        tolerance: 1e-2,
        max_evaluations: 1 << 14,
    };
    for accuracy in [coarse, Accuracy::PLANNING] {
        let r1 = R1 { r_max: 500.0 }.reward(&objects, accuracy);
        let r2 = R2.reward(&objects, accuracy);
        for (r, exact) in [(&r1, -2.0 * h), (&r2, -2.0 * h_mean)] {
            let off = (r.value - exact).abs();
            assert!(off <= r.error + 1e-9, "{r:?} vs {exact}");
            assert!(r.error <= 10.0 * accuracy.tolerance, "{r:?}");
        }
    }
    // The cap R_max.
    let capped = R1 { r_max: 0.1 }.reward(&objects, Accuracy::PLANNING);
    assert!((capped.value - 0.2).abs() < 1e-15);
    assert_eq!(RewardSpec::R1.build(3.0).name(), "r1");
    Ok(())
}

/// c ~ Cat(softmax(l-λ)) with l-λ sampled has the law Cat(E(λ)).
#[test]
fn sampled_classes_follow_the_expected_lambda() -> TestResult {
    let mut rng = rand::rngs::StdRng::seed_from_u64(5);
    let lg = LogisticGaussian::new(vec![0.7], DMatrix::from_element(1, 1, 2.0))?;
    let e0 = lg.expected_lambda(Accuracy::REPORTING).value[0];
    let n = 40_000;
    let mut zeros = 0;
    for _ in 0..n {
        let ll = DVector::from_element(1, 0.7)
            + sample_normal(&DMatrix::from_element(1, 1, 2.0), &mut rng)?;
        if sample_categorical(&inverse_logit(ll.as_slice()), &mut rng) == 0 {
            zeros += 1;
        }
    }
    let freq = zeros as f64 / n as f64;
    let se = (e0 * (1.0 - e0) / n as f64).sqrt();
    assert!((freq - e0).abs() < 4.0 * se, "{freq} vs {e0} ± {se}");
    Ok(())
}

/// Predicted vectors lγ ~ N(h_c, Σ_c) (WEU, MH): sample moments of the
/// model's likelihood at a viewpoint, m = 3.
#[test]
fn predicted_vectors_have_the_model_moments() -> TestResult {
    let model = crate::models::SimMClass::new(3)?;
    let vp = Viewpoint {
        psi: 0.4,
        theta: 0.0,
    };
    let lik = model.likelihood(1, &vp)?;
    let mut rng = rand::rngs::StdRng::seed_from_u64(9);
    let n = 50_000;
    let draws: Vec<DVector<f64>> = (0..n)
        .map(|_| Ok(&lik.mean + sample_normal(&lik.cov, &mut rng)?))
        .collect::<Result<_>>()?;
    let mean = draws.iter().fold(DVector::zeros(2), |a, x| a + x) / n as f64;
    let cov = draws.iter().fold(DMatrix::zeros(2, 2), |a, x| {
        a + (x - &mean) * (x - &mean).transpose()
    }) / (n - 1) as f64;
    for i in 0..2 {
        let se = (lik.cov[(i, i)] / n as f64).sqrt();
        assert!(
            (mean[i] - lik.mean[i]).abs() < 4.0 * se,
            "mean {mean} vs {}",
            lik.mean
        );
        for j in 0..2 {
            let se =
                ((lik.cov[(i, i)] * lik.cov[(j, j)] + lik.cov[(i, j)].powi(2)) / n as f64).sqrt();
            assert!(
                (cov[(i, j)] - lik.cov[(i, j)]).abs() < 4.0 * se,
                "cov {cov} vs {}",
                lik.cov
            );
        }
    }
    Ok(())
}

/// The first 6 steps of the five-object study simulated with seed 3
/// (`tests/it/simulate.rs` checks that the fixture is exactly that).
const FIVE_OBJECTS_SEED3: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/fixtures/five-objects-seed3-6steps.measurements.jsonl"
);

/// A belief 6 steps into the five-object study, for prediction tests; the
/// study's camera is the default one (10 m, 120°).
fn jlp_state(iterations: usize) -> std::result::Result<JlpPrediction, Box<dyn std::error::Error>> {
    use crate::beliefs::infer::{BeliefForm, JlpInference, JlpOptions};
    let log =
        crate::io::measurement_log::MeasurementLog::read(std::path::Path::new(FIVE_OBJECTS_SEED3))?;
    let options = JlpOptions {
        form: BeliefForm::Latest,
        ..JlpOptions::default()
    };
    let mut inference = JlpInference::new(&log.header, &options)?;
    for step in &log.steps[..6] {
        inference.step(step)?;
    }
    let context = JlpContext::of(
        &inference,
        &log.header.noise,
        CameraConfig::default(),
        options.epsilon,
        iterations,
    );
    let objects = log.header.prior.objects.iter().map(|o| o.id).collect();
    Ok(JlpPrediction::current(
        &inference,
        6,
        objects,
        Arc::new(context),
    )?)
}

/// Sampled worlds follow the belief: object i's sampled pose averages
/// to the mean of `Key::Object(objects[i])` (the joint sample is
/// stacked robot first, then the objects in order).
#[test]
fn sampled_worlds_follow_the_belief() -> TestResult {
    let state = jlp_state(2)?;
    let mut rng = rand::rngs::StdRng::seed_from_u64(4);
    let n = 4000;
    let mut sums = vec![[0.0; 2]; state.objects.len()];
    let mut robot = [0.0; 2];
    for _ in 0..n {
        let (x, poses, _) = state.sample_world(&mut rng)?;
        robot[0] += x.x / n as f64;
        robot[1] += x.y / n as f64;
        for (s, p) in sums.iter_mut().zip(&poses) {
            s[0] += p.x / n as f64;
            s[1] += p.y / n as f64;
        }
    }
    let values = state.belief.values();
    let check = |key: Key, got: [f64; 2]| -> TestResult {
        let mean = values.pose(key)?;
        let cov = state.belief.marginal(key)?;
        for (i, m) in [mean.x, mean.y].iter().enumerate() {
            let se = (cov[(i, i)] / n as f64).sqrt();
            assert!(
                (got[i] - m).abs() < 5.0 * se + 1e-12,
                "{key}: {got:?} vs {mean:?}"
            );
        }
        Ok(())
    };
    check(Key::Robot(state.step), robot)?;
    for (o, s) in state.objects.iter().zip(&sums) {
        check(Key::Object(*o), *s)?;
    }
    Ok(())
}

/// The predicted update with one and two Gauss–Newton iterations
/// against the converged re-solve of the same sampled measurements (20
/// cases, 6 steps into the five-object study, object poses still
/// uncertain by ~1 m).
#[test]
fn linearised_prediction_agrees_with_the_full_solve() -> TestResult {
    let full = jlp_state(50)?;
    let motion = Pose2::new(1.0, 0.0, 0.0);
    for (iterations, tolerance) in [(1, 3e-2), (2, 1e-4)] {
        let linear = jlp_state(iterations)?;
        let mut worst_mean: f64 = 0.0;
        let mut worst_cov: f64 = 0.0;
        for seed in 0..20 {
            let a = linear.predict(&motion, &mut rand::rngs::StdRng::seed_from_u64(seed))?;
            let b = full.predict(&motion, &mut rand::rngs::StdRng::seed_from_u64(seed))?;
            for (k, kb) in a.llambda.values().zip(b.llambda.values()) {
                assert_eq!(k, kb);
                let (ma, mb) = (a.belief.values().vector(*k)?, b.belief.values().vector(*k)?);
                worst_mean = worst_mean.max((ma - mb).abs().max() / mb.abs().max().max(1.0));
                let (ca, cb) = (a.belief.marginal(*k)?, b.belief.marginal(*k)?);
                worst_cov = worst_cov.max((&ca - &cb).abs().max() / cb.abs().max());
            }
        }
        eprintln!("{iterations} iteration(s) vs full: l-λ mean {worst_mean:.1e}, covariance {worst_cov:.1e} (relative)");
        assert!(
            worst_mean < tolerance && worst_cov < tolerance,
            "{worst_mean} {worst_cov}"
        );
    }
    Ok(())
}

/// A deterministic toy: action a at depth d earns TABLE[d][a], except
/// that action 1 first unlocks a large reward later.
#[derive(Clone)]
struct Toy {
    history: Vec<usize>,
    last: f64,
}

const TABLE: [[f64; 3]; 3] = [[0.6, 0.1, 0.3], [0.2, 0.5, 0.4], [0.1, 0.3, 0.2]];

fn toy_reward(history: &[usize]) -> f64 {
    let d = history.len() - 1;
    let a = history[d];
    let bonus = if history[0] == 1 && d == 2 && a == 2 {
        0.9
    } else {
        0.0
    };
    TABLE[d][a] + bonus
}

impl PlanningBelief for Toy {
    fn predict(&self, motion: &Pose2, _: &mut dyn Rng) -> Result<Self> {
        let mut history = self.history.clone();
        history.push(motion.x as usize);
        let last = toy_reward(&history);
        Ok(Toy { history, last })
    }
    fn class_posteriors(&self) -> Result<Vec<Box<dyn ClassPosterior>>> {
        Ok(vec![Box::new(Categorical(vec![
            self.last,
            1.0 - self.last,
        ]))])
    }
}

/// Reads the toy's step reward back.
struct ToyReward;
impl Reward for ToyReward {
    fn name(&self) -> String {
        "toy".into()
    }
    fn reward(&self, objects: &[Box<dyn ClassPosterior>], accuracy: Accuracy) -> WithError<f64> {
        let p = objects[0].expected_lambda(accuracy);
        WithError {
            value: p.value[0],
            error: p.error,
            evaluations: p.evaluations,
        }
    }
}

#[test]
fn mcts_finds_the_exhaustive_optimum_and_myopic_the_greedy_action() -> TestResult {
    let actions: Vec<Pose2> = (0..3).map(|a| Pose2::new(a as f64, 0.0, 0.0)).collect();
    // Exhaustive search over the 27 sequences.
    let mut best = (f64::NEG_INFINITY, 0);
    for a in 0..3 {
        for b in 0..3 {
            for c in 0..3 {
                let h = [a, b, c];
                let total: f64 = (1..=3).map(|d| toy_reward(&h[..d])).sum();
                if total > best.0 {
                    best = (total, a);
                }
            }
        }
    }
    assert_eq!(
        best.1, 1,
        "the toy's optimum starts with the unlocking action"
    );
    let root = Toy {
        history: Vec::new(),
        last: 0.0,
    };
    let mut rng = rand::rngs::StdRng::seed_from_u64(1);
    let mcts = Planner::Mcts {
        horizon: 3,
        samples: 1,
        simulations: 3000,
        exploration: 1.0,
        tie: search::DEFAULT_TIE,
    };
    let d = decide(&root, &actions, &ToyReward, &mcts, &mut rng)?;
    assert_eq!(d.action, 1, "{:?}", d.values);
    // Exact rewards: no error, and the leader is apart.
    assert!(d.errors.iter().all(|&e| e == 0.0), "{:?}", d.errors);
    assert_eq!(d.settlement, Settlement::Settled);
    assert!(
        (d.values[1] - best.0).abs() < 0.2,
        "{:?} vs {}",
        d.values,
        best.0
    );
    let myopic = Planner::Myopic {
        samples: 1,
        tie: search::DEFAULT_TIE,
    };
    assert_eq!(
        decide(&root, &actions, &ToyReward, &myopic, &mut rng)?.action,
        0
    );
    assert!(decide(&root, &[], &ToyReward, &myopic, &mut rng).is_err());
    Ok(())
}

/// A belief with its own moves (as on an image graph): only action 2
/// exists at the root, so the planner's set is ignored there.
#[derive(Clone)]
struct OnGraph(
    Toy,
    Arc<std::sync::Mutex<std::collections::BTreeSet<Vec<usize>>>>,
);
impl PlanningBelief for OnGraph {
    fn predict(&self, motion: &Pose2, rng: &mut dyn Rng) -> Result<Self> {
        let next = self.0.predict(motion, rng)?;
        if let Ok(mut seen) = self.1.lock() {
            seen.insert(next.history.clone());
        }
        Ok(OnGraph(next, self.1.clone()))
    }
    fn class_posteriors(&self) -> Result<Vec<Box<dyn ClassPosterior>>> {
        self.0.class_posteriors()
    }
    fn available_actions(&self) -> Option<Vec<Pose2>> {
        self.0
            .history
            .is_empty()
            .then(|| vec![Pose2::new(2.0, 0.0, 0.0)])
    }
}

#[test]
fn beliefs_may_bring_their_own_actions() -> TestResult {
    let actions: Vec<Pose2> = (0..3).map(|a| Pose2::new(a as f64, 0.0, 0.0)).collect();
    let seen = Arc::new(std::sync::Mutex::new(std::collections::BTreeSet::new()));
    let root = OnGraph(
        Toy {
            history: Vec::new(),
            last: 0.0,
        },
        seen.clone(),
    );
    let mut rng = rand::rngs::StdRng::seed_from_u64(2);
    let mcts = Planner::Mcts {
        horizon: 3,
        samples: 1,
        simulations: 200,
        exploration: 1.0,
        tie: search::DEFAULT_TIE,
    };
    let d = decide(&root, &actions, &ToyReward, &mcts, &mut rng)?;
    assert_eq!((d.action, d.values.len()), (0, 1));
    // After the forced move 2 (0.3) the returns lie between the worst
    // continuation (0.2 + 0.1) and the best (0.5 + 0.3); the mean over
    // the simulations sits inside.
    assert!(
        d.values[0] > 0.6 && d.values[0] <= 1.1 + 1e-12,
        "{:?}",
        d.values
    );
    // Below the root, the planner's whole set is used again.
    let seen = seen.lock().map_err(|e| e.to_string())?;
    for a in 0..3 {
        assert!(
            seen.contains(&vec![2, a]),
            "depth-1 action {a} never tried: {seen:?}"
        );
    }
    assert!(seen.iter().all(|h| h[0] == 2));
    Ok(())
}

/// A belief whose one object's class posterior after action a is the
/// a-th of a list (the root: none seen).
#[derive(Clone)]
struct Fixed(Arc<Vec<LogisticGaussian>>, Option<usize>);

impl PlanningBelief for Fixed {
    fn predict(&self, motion: &Pose2, _: &mut dyn Rng) -> Result<Self> {
        Ok(Fixed(self.0.clone(), Some(motion.x as usize)))
    }
    fn class_posteriors(&self) -> Result<Vec<Box<dyn ClassPosterior>>> {
        let a = self.1.unwrap_or(0);
        Ok(vec![Box::new(self.0[a].clone())])
    }
}

/// On problems whose exact rewards are known (converged references), the
/// decision is the exact argmax whenever the exact gap exceeds the tie
/// tolerance, and within the tolerance of it when reported a tie. The
/// actions' posteriors differ by gaps from 10⁻⁵ to 10⁻², spanning the
/// errors at the search's accuracy, so that most need refinement.
#[test]
fn settled_decisions_are_the_exact_argmax() -> TestResult {
    let tie = 1e-4;
    let reference = Accuracy {
        tolerance: 1e-7,
        max_evaluations: 1 << 22,
    };
    let mut rng = rand::rngs::StdRng::seed_from_u64(7);
    let (mut settled, mut ties, mut close, mut refined) = (0, 0, 0, 0);
    for trial in 0..12 {
        // m = 3, eigenvalues up to ~20: wide enough that the search's
        // accuracy leaves errors near 1e-4.
        let scale = 2.0 + trial as f64;
        let posteriors: Vec<LogisticGaussian> = (0..4)
            .map(|_| {
                let shrink = 1.0 + 10f64.powf(rng.random_range(-5.0..-2.0));
                let cov = DMatrix::from_row_slice(2, 2, &[scale, 0.4, 0.4, 0.7 * scale]) / shrink;
                LogisticGaussian::new(vec![0.5, -0.3], cov)
            })
            .collect::<Result<_>>()?;
        let exact: Vec<f64> = posteriors
            .iter()
            .map(|lg| {
                let h = lg.entropy(reference);
                assert!(h.met, "reference not converged: {h:?}");
                -h.value
            })
            .collect();
        let mut sorted = exact.clone();
        sorted.sort_by(|a, b| b.total_cmp(a));
        let best = sorted[0];
        let gap = sorted[0] - sorted[1];
        let actions: Vec<Pose2> = (0..4).map(|a| Pose2::new(a as f64, 0.0, 0.0)).collect();
        let root = Fixed(Arc::new(posteriors), None);
        let planner = Planner::Myopic { samples: 2, tie };
        let d = decide(&root, &actions, &R1 { r_max: 500.0 }, &planner, &mut rng)?;
        for (v, (e, x)) in d.values.iter().zip(d.errors.iter().zip(&exact)) {
            assert!((v - x).abs() <= *e + 1e-12, "{v} ± {e} vs exact {x}");
        }
        // The same search without refinement (everything a tie).
        let unrefined = Planner::Myopic {
            samples: 2,
            tie: f64::MAX,
        };
        let first = decide(&root, &actions, &R1 { r_max: 500.0 }, &unrefined, &mut rng)?;
        if d.errors[d.action] < first.errors[d.action] {
            refined += 1;
        }
        match d.settlement {
            Settlement::Settled => {
                settled += 1;
                assert_eq!(exact[d.action], best, "trial {trial}: {d:?} vs {exact:?}");
            }
            Settlement::Tie => {
                ties += 1;
                assert!(
                    best - exact[d.action] <= tie,
                    "trial {trial}: {d:?} vs {exact:?}"
                );
            }
            Settlement::Unsettled => panic!("trial {trial} unsettled: {d:?}"),
        }
        if gap > tie {
            assert_eq!(
                d.settlement,
                Settlement::Settled,
                "trial {trial}, gap {gap}"
            );
        }
        if gap < 1e-3 {
            close += 1;
        }
    }
    // The trials span both outcomes, gaps near the search's errors, and
    // decisions that needed refinement.
    assert!(
        settled > 0 && ties > 0 && close > 3 && refined > 1,
        "{settled} {ties} {close} {refined}"
    );
    Ok(())
}

/// Two actions of equal exact value are a tie, not a settled leader.
#[test]
fn equal_values_are_a_tie() -> TestResult {
    let lg = LogisticGaussian::new(vec![0.2, 0.1], DMatrix::identity(2, 2) * 3.0)?;
    let root = Fixed(Arc::new(vec![lg.clone(), lg]), None);
    let actions: Vec<Pose2> = (0..2).map(|a| Pose2::new(a as f64, 0.0, 0.0)).collect();
    let mut rng = rand::rngs::StdRng::seed_from_u64(1);
    let planner = Planner::Myopic {
        samples: 1,
        tie: 1e-6,
    };
    let d = decide(&root, &actions, &R1 { r_max: 500.0 }, &planner, &mut rng)?;
    assert_eq!(d.settlement, Settlement::Tie, "{d:?}");
    assert!(d.errors.iter().all(|&e| e <= 1e-6), "{d:?}");
    Ok(())
}

/// R2's error bound against brute force: per entry, the largest change of
/// q ln q over a fine grid of the interval (the bound is that maximum, to
/// the grid's resolution); and no vector within the error moves H more.
#[test]
fn shannon_entropy_error_is_the_largest_change() -> TestResult {
    use crate::math::simplex::shannon_entropy;
    use crate::planning::reward::shannon_entropy_error;
    let f = |q: f64| if q > 0.0 { q * q.ln() } else { 0.0 };
    let mut rng = rand::rngs::StdRng::seed_from_u64(3);
    for _ in 0..200 {
        let m = rng.random_range(2..6);
        let raw: Vec<f64> = (0..m)
            .map(|_| rng.random_range(0.0..1.0f64).powi(3))
            .collect();
        let total: f64 = raw.iter().sum();
        let p: Vec<f64> = raw.iter().map(|v| v / total).collect();
        let e = 10f64.powf(rng.random_range(-6.0..-0.5));
        let bound = shannon_entropy_error(&p, e);
        let brute: f64 = p
            .iter()
            .map(|&v| {
                let (low, high) = ((v - e).max(0.0), (v + e).min(1.0));
                (0..=20_000)
                    .map(|k| low + (high - low) * k as f64 / 20_000.0)
                    .map(|q| (f(q) - f(v)).abs())
                    .fold(0.0, f64::max)
            })
            .sum();
        // The grid misses the maximum by at most its step times the slope.
        assert!(
            bound >= brute && bound - brute <= 1e-3 * bound + 1e-12,
            "{p:?} ± {e}: {bound} vs {brute}"
        );
        for _ in 0..20 {
            let q: Vec<f64> = p
                .iter()
                .map(|&v| (v + rng.random_range(-e..e)).clamp(0.0, 1.0))
                .collect();
            let change = (shannon_entropy(&q) - shannon_entropy(&p)).abs();
            assert!(change <= bound + 1e-15, "{change} > {bound}");
        }
    }
    Ok(())
}

/// A predicted JLP belief shares its parent's class posterior for an
/// object its step left bit-identical, with what it computed; every
/// reward equals one of fresh logistic-Gaussians of the belief's own
/// marginals, bit for bit.
#[test]
fn predicted_beliefs_share_unchanged_posteriors() -> TestResult {
    let root = jlp_state(2)?;
    let mut rng = rand::rngs::StdRng::seed_from_u64(5);
    let reward = R1 { r_max: 500.0 };
    let mut belief = root.predict(&Pose2::new(1.0, 0.0, 0.0), &mut rng)?;
    let (mut shared, mut fresh) = (0, 0);
    for depth in 0..12 {
        let posteriors = belief.class_posteriors()?;
        let values = belief.belief.values();
        let rebuilt: Vec<Box<dyn ClassPosterior>> = belief
            .objects
            .iter()
            .map(|o| match belief.llambda.get(o) {
                Some(&k) => Ok(Box::new(LogisticGaussian::new(
                    values.vector(k)?.iter().copied().collect(),
                    belief.belief.marginal(k)?,
                )?) as Box<dyn ClassPosterior>),
                None => belief.context.shared.prior_posterior(),
            })
            .collect::<Result<_>>()?;
        // Each object's first ask: free where inherited, and the same bits.
        for (p, r) in posteriors.iter().zip(&rebuilt) {
            let (first, own) = (p.entropy(Accuracy::PLANNING), r.entropy(Accuracy::PLANNING));
            assert_eq!((first.value, first.error), (own.value, own.error));
            if first.evaluations == 0 && own.evaluations > 0 {
                shared += 1;
            } else {
                fresh += 1;
            }
        }
        let (a, b) = (
            reward.reward(&posteriors, Accuracy::PLANNING),
            reward.reward(&rebuilt, Accuracy::PLANNING),
        );
        assert_eq!((a.value, a.error), (b.value, b.error), "depth {depth}");
        let turn = if depth % 3 == 0 { 0.6 } else { 0.0 };
        belief = belief.predict(&Pose2::new(1.0, 0.0, turn), &mut rng)?;
    }
    // Both happen along the path: steps that see nothing, and steps
    // that see an object or move the pose estimate of a seen one.
    assert!(shared > 0 && fresh > 0, "{shared} {fresh}");
    Ok(())
}

/// A tie tolerance that is negative or not finite is refused, naming the
/// field.
#[test]
fn a_bad_tie_tolerance_names_its_field() {
    for tie in [-1e-3, f64::NAN, f64::INFINITY] {
        let planners = [
            Planner::Myopic { samples: 5, tie },
            Planner::Mcts {
                horizon: 3,
                samples: 2,
                simulations: 10,
                exploration: 1.0,
                tie,
            },
        ];
        for planner in planners {
            match planner.validate("study.planner") {
                Err(crate::Error::Invalid { field, .. }) => {
                    assert_eq!(field, "study.planner.tie")
                }
                other => panic!("{tie}: {other:?}"),
            }
        }
    }
    assert!(Planner::default().validate("study.planner").is_ok());
}
