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
use rand::Rng;
use rand::SeedableRng;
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
    assert!((R2.reward(&objects) - by_hand).abs() < 1e-15);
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
    let r1 = R1 { r_max: 500.0 }.reward(&objects);
    assert!((r1 - 2.0 * (-h)).abs() < 1e-7, "{r1} vs {}", -2.0 * h);
    let r2 = R2.reward(&objects);
    let h_mean = -(e0 * e0.ln() + (1.0 - e0) * (1.0 - e0).ln());
    assert!(
        (r2 + 2.0 * h_mean).abs() < 1e-7,
        "{r2} vs {}",
        -2.0 * h_mean
    );
    // The cap R_max.
    assert!((R1 { r_max: 0.1 }.reward(&objects) - 0.2).abs() < 1e-15);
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
    fn reward(&self, objects: &[Box<dyn ClassPosterior>]) -> f64 {
        objects[0].expected_lambda()[0]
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
    };
    let d = decide(&root, &actions, &ToyReward, &mcts, &mut rng)?;
    assert_eq!(d.action, 1, "{:?}", d.values);
    assert!(
        (d.values[1] - best.0).abs() < 0.2,
        "{:?} vs {}",
        d.values,
        best.0
    );
    let myopic = Planner::Myopic { samples: 1 };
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
