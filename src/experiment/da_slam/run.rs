//! Running a DA study: every run's scenario, every method on it, the rows,
//! the summaries, the paired comparisons, the figures and the recording.

use super::config::{DaMethod, DaSlamExperiment, DaWorld, RunSpec};
use super::plots::{alpha_sweep_plot, bars_plot, components_plot, metrics_plot};
use super::results::{
    paired_rows, run_metrics, summarise, ObjectRow, RunMetrics, Snapshot, StepRow, SummaryRow,
};
use crate::beliefs::da::{DaBelief, DaOptions};
use crate::experiment::study::{
    PairedRow, Progress, StudyContext, StudyKind, StudyOverrides, Written,
};
use crate::math::geometry::Pose2;
use crate::math::random::stream_seed;
use crate::models::{ProbabilityGaussian, SemanticModel};
use crate::viz::record::{DaFrame, DaRecorder};
use crate::worlds::da::DaScenario;
use crate::Result;
use std::sync::Arc;

/// What a DA study found.
#[derive(Debug, Clone)]
pub struct DaReport {
    pub summary: Vec<SummaryRow>,
    pub paired: Vec<PairedRow>,
}

/// The rows of one method on one run, and its snapshots when kept.
pub struct MethodRun {
    rows: Vec<StepRow>,
    snapshots: Vec<Snapshot>,
    /// (true object, associated right) per detection.
    associations: Vec<(u32, bool)>,
}

/// The semantic model of a run: (3.19) at the run's α, or the real scene's.
fn semantic_model(
    experiment: &DaSlamExperiment,
    alpha: Option<f64>,
) -> Result<Arc<dyn SemanticModel>> {
    Ok(match &experiment.world {
        DaWorld::Simulated(w) => Arc::new(ProbabilityGaussian::new(
            alpha.unwrap_or(0.25),
            w.classifier_k,
            "alpha",
        )?),
        DaWorld::Real(w) => w.semantic_model(),
    })
}

/// One method along one scenario.
fn run_method(
    scenario: &DaScenario,
    model: Arc<dyn SemanticModel>,
    options: DaOptions,
    method: &DaMethod,
    spec: &RunSpec,
    index: usize,
    keep: bool,
) -> Result<MethodRun> {
    let options = DaOptions {
        semantics: method.semantics,
        ..options
    };
    let m = model.num_classes();
    let mut belief = DaBelief::new(
        model,
        &vec![1.0; m],
        scenario.camera,
        scenario.robot_prior.clone(),
        &scenario.object_priors,
        options,
    )?;
    let mut rows = Vec::with_capacity(scenario.steps.len());
    let mut snapshots = Vec::new();
    let mut true_history: Vec<Vec<u32>> = Vec::new();
    let mut associations = Vec::new();
    let mut detected = std::collections::BTreeSet::new();
    for (k, step) in scenario.steps.iter().enumerate() {
        let mut detections = step.detections.clone();
        if !method.semantics {
            for d in &mut detections {
                d.semantic = None;
            }
        }
        let started = std::time::Instant::now();
        let report = belief
            .step(
                step.odometry,
                scenario.motion_sigmas,
                &detections,
                stream_seed(spec.seed, &[index as u64, k as u64]),
            )
            .map_err(|e| {
                e.context(format!(
                    "{}, method {}, step {}",
                    scenario.label,
                    method.name,
                    k + 1
                ))
            })?;
        let seconds = started.elapsed().as_secs_f64();
        true_history.push(step.truth.clone());
        let histories = belief.da_marginal();
        // + 0.0 turns the −0 of a single history into 0.
        let weights: Vec<f64> = histories.iter().map(|h| h.1).collect();
        let entropy = crate::math::simplex::shannon_entropy(&weights) + 0.0;
        let (heaviest_history, heaviest_weight) = histories
            .first()
            .map_or((None, f64::NAN), |h| (Some(&h.0), h.1));
        let mut correct = 0;
        for (marginal, truth) in belief.association_marginals().iter().zip(&step.truth) {
            let right = marginal
                .iter()
                .max_by(|a, b| a.1.total_cmp(b.1))
                .is_some_and(|(o, _)| o == truth);
            correct += usize::from(right);
            associations.push((*truth, right));
        }
        detected.extend(step.truth.iter().copied());
        let class_true: Vec<f64> = scenario
            .objects
            .iter()
            .filter(|o| detected.contains(&o.id))
            .map(|o| {
                belief
                    .class_marginal(o.id)
                    .get(o.class)
                    .copied()
                    .unwrap_or(f64::NAN)
            })
            .collect();
        let mixture = belief.robot_mixture()?;
        let truth = step.true_robot;
        let error = |p: &Pose2| (p.x - truth.x).hypot(p.y - truth.y);
        let (_, best, cov) = &mixture[0];
        rows.push(StepRow {
            world: scenario.label.clone(),
            alpha: spec.alpha,
            method: method.name.clone(),
            run: spec.seed,
            step: k + 1,
            detections: detections.len(),
            components: mixture.len(),
            da_entropy: entropy,
            da_heaviest_weight: heaviest_weight,
            da_heaviest_true: heaviest_history == Some(&true_history),
            da_correct_share: if detections.is_empty() {
                f64::NAN
            } else {
                correct as f64 / detections.len() as f64
            },
            class_true_mean: crate::experiment::study::stats::mean_std(&class_true).0,
            det_sigma: cov[(0, 0)] * cov[(1, 1)] - cov[(0, 1)] * cov[(1, 0)],
            error_wmax: error(best),
            error_wavg: mixture.iter().map(|(w, p, _)| w * error(p)).sum(),
            pruned: report.pruned,
            failed_branches: report.failed,
            capped: report.capped,
            unconverged: report.unconverged,
            step_seconds: seconds,
        });
        if keep {
            snapshots.push(Snapshot {
                step: k + 1,
                components: mixture,
                histories,
                true_history: true_history.clone(),
                da_entropy: entropy,
                true_robot: truth,
            });
        }
    }
    Ok(MethodRun {
        rows,
        snapshots,
        associations,
    })
}

/// One run of a DA study: every method's run, and the scenario.
pub type DaRun = (Vec<MethodRun>, DaScenario);

/// The DA-aware SLAM study (docs/design.md#da-aware-slam): its units are the
/// runs at each α (simulation) or along each path (the real scene).
impl StudyKind for DaSlamExperiment {
    type Unit = RunSpec;
    type Run = DaRun;
    type Report = DaReport;
    const KIND: &'static str = "DA-aware semantic SLAM (Ch. 3)";

    fn name(&self) -> &str {
        &self.name
    }

    fn runs_and_seed(&self) -> (usize, u64) {
        (self.study.runs, self.study.seed)
    }

    fn units(&self, seeds: &[u64]) -> Vec<RunSpec> {
        self.runs(seeds)
    }

    fn prepare(&self, first: &RunSpec) -> Result<Progress> {
        self.scenario(first)?;
        Ok(Progress::RUNS)
    }

    fn parallel(&self, _: &StudyOverrides) -> bool {
        true
    }

    fn run_unit(&self, spec: &RunSpec, context: &StudyContext) -> Result<DaRun> {
        let scenario = self.scenario(spec)?;
        let model = semantic_model(self, spec.alpha)?;
        // Snapshots of the first run of each α or path.
        let keep = spec.seed == context.seed;
        let methods = self
            .study
            .methods
            .iter()
            .enumerate()
            .map(|(j, method)| {
                run_method(
                    &scenario,
                    model.clone(),
                    self.study.belief,
                    method,
                    spec,
                    j,
                    keep,
                )
            })
            .collect::<Result<Vec<_>>>()?;
        context.tick();
        Ok((methods, scenario))
    }

    fn finish(
        &self,
        runs: Vec<(RunSpec, DaRun)>,
        context: &StudyContext,
        written: &mut Written,
    ) -> Result<DaReport> {
        write_outputs(self, runs, context, written)
    }

    fn table(&self, report: &DaReport) -> String {
        da_table(report)
    }
}

/// The rows, summaries, paired comparisons, figures and the recording.
fn write_outputs(
    experiment: &DaSlamExperiment,
    runs: Vec<(RunSpec, DaRun)>,
    context: &StudyContext,
    written: &mut Written,
) -> Result<DaReport> {
    let study = &experiment.study;
    let seed = context.seed;
    let (specs, results): (Vec<RunSpec>, Vec<DaRun>) = runs.into_iter().unzip();
    let results: Vec<(usize, Vec<MethodRun>, DaScenario)> = results
        .into_iter()
        .enumerate()
        .map(|(i, (m, s))| (i, m, s))
        .collect();
    let mut rows: Vec<StepRow> = Vec::new();
    for (_, methods, _) in &results {
        for m in methods {
            rows.extend(m.rows.iter().cloned());
        }
    }
    // Summaries per (α, method), and each method against the first baseline.
    let baseline = study.methods.iter().find(|m| !m.semantics);
    let mut summary = Vec::new();
    let mut paired = Vec::new();
    for alpha in experiment.alphas() {
        let per_method: Vec<Vec<RunMetrics>> = study
            .methods
            .iter()
            .map(|m| {
                results
                    .iter()
                    .filter(|(i, _, _)| specs[*i].alpha == alpha)
                    .map(|(_, methods, _)| {
                        let j = study
                            .methods
                            .iter()
                            .position(|x| x.name == m.name)
                            .unwrap_or(0);
                        run_metrics(&methods[j].rows.iter().collect::<Vec<_>>())
                    })
                    .collect()
            })
            .collect();
        for (j, m) in study.methods.iter().enumerate() {
            let mut seconds: Vec<f64> = rows
                .iter()
                .filter(|r| r.alpha == alpha && r.method == m.name)
                .map(|r| r.step_seconds)
                .collect();
            summary.push(summarise(alpha, &m.name, &per_method[j], &mut seconds));
        }
        if let Some(b) = baseline {
            let jb = study
                .methods
                .iter()
                .position(|x| x.name == b.name)
                .unwrap_or(0);
            for (j, m) in study
                .methods
                .iter()
                .enumerate()
                .filter(|(_, m)| m.semantics)
            {
                paired.extend(paired_rows(
                    alpha,
                    &m.name,
                    &b.name,
                    &per_method[j],
                    &per_method[jb],
                    seed,
                ));
            }
        }
    }
    let objects = object_rows(experiment, &specs, &results);
    let out = &context.layout.out;
    let figures = context.figures();
    written.csv(context.layout.steps_csv(), &rows)?;
    written.csv(context.layout.summary_csv(), &summary)?;
    written.csv(context.layout.paired_csv(), &paired)?;
    written.csv(context.layout.objects_csv(), &objects)?;
    let failed: usize = rows.iter().map(|r| r.failed_branches).sum();
    if failed > 0 {
        written.warn(format!(
            "{failed} data-association hypotheses had a numerically singular update and were given weight 0 \
             (the `failed_branches` column of steps.csv)"
        ));
    }
    let capped = summary.iter().filter(|s| s.capped_runs > 0).count();
    if capped > 0 {
        written.warn(format!(
            "the component cap ({}) was hit: see the `capped` column of steps.csv",
            study.belief.max_components
        ));
    }
    if experiment.alphas().len() > 1 {
        let path = out.join("alpha-sweep.png");
        written.figure(
            &path,
            &alpha_sweep_plot(&experiment.name, &summary),
            figures,
        );
    }
    let names: Vec<String> = study.methods.iter().map(|m| m.name.clone()).collect();
    let target = context.recording();
    let mut recorded = false;
    for (i, methods, scenario) in &results {
        let spec = &specs[*i];
        if spec.seed != seed {
            continue;
        }
        let tag = match spec.alpha {
            Some(a) => format!("alpha-{a}"),
            None => format!("path-{}", spec.path + 1),
        };
        let method_rows: Vec<&[StepRow]> = methods.iter().map(|m| m.rows.as_slice()).collect();
        let path = out.join(format!("metrics-{tag}-run-{seed}.png"));
        written.figure(
            &path,
            &metrics_plot(&scenario.label, &names, &method_rows),
            figures,
        );
        let snapshots: Vec<&[Snapshot]> = methods.iter().map(|m| m.snapshots.as_slice()).collect();
        let steps: Vec<usize> = if study.snapshots.is_empty() {
            vec![scenario.steps.len()]
        } else {
            study
                .snapshots
                .iter()
                .copied()
                .filter(|s| (1..=scenario.steps.len()).contains(s))
                .collect()
        };
        if !steps.is_empty() {
            let path = out.join(format!("da-bars-{tag}-run-{seed}.png"));
            written.figure(&path, &bars_plot(&names, &snapshots, &steps), figures);
            let path = out.join(format!("components-{tag}-run-{seed}.png"));
            written.figure(
                &path,
                &components_plot(scenario, &names, &snapshots, &steps),
                figures,
            );
        }
        // One recording: the first run of the first α or path.
        if !recorded {
            recorded = true;
            if let Some(mut recorder) = DaRecorder::open(&target, &experiment.name, seed, &names)? {
                let objects: Vec<(u32, Pose2)> =
                    scenario.objects.iter().map(|o| (o.id, o.pose)).collect();
                recorder.log_objects(&objects)?;
                for (name, snaps) in names.iter().zip(&snapshots) {
                    for s in snaps.iter() {
                        recorder.log_step(
                            name,
                            &DaFrame {
                                step: s.step,
                                components: &s.components,
                                histories: &s.histories,
                                da_entropy: s.da_entropy,
                                true_robot: s.true_robot,
                            },
                        )?;
                    }
                }
                if let Some(path) = recorder.finish()? {
                    written.file(path);
                }
            }
        }
    }
    Ok(DaReport { summary, paired })
}

/// `objects.csv`: per α, method and true object, the share of its
/// detections associated right over every run and path.
fn object_rows(
    experiment: &DaSlamExperiment,
    specs: &[RunSpec],
    results: &[(usize, Vec<MethodRun>, DaScenario)],
) -> Vec<ObjectRow> {
    use std::collections::BTreeMap;
    let mut rows = Vec::new();
    for alpha in experiment.alphas() {
        for (j, method) in experiment.study.methods.iter().enumerate() {
            let mut counts: BTreeMap<u32, (usize, usize, String)> = BTreeMap::new();
            for (_, methods, scenario) in
                results.iter().filter(|(i, _, _)| specs[*i].alpha == alpha)
            {
                for (object, right) in &methods[j].associations {
                    let class = scenario
                        .objects
                        .iter()
                        .find(|o| o.id == *object)
                        .and_then(|o| scenario.classes.get(o.class).cloned())
                        .unwrap_or_default();
                    let e = counts.entry(*object).or_insert((0, 0, class));
                    e.0 += 1;
                    e.1 += usize::from(*right);
                }
            }
            for (object, (n, right, class)) in counts {
                rows.push(ObjectRow {
                    alpha,
                    method: method.name.clone(),
                    object,
                    class,
                    detections: n,
                    correct_share: right as f64 / n as f64,
                });
            }
        }
    }
    rows
}

/// The printed table: per α (or the real scene) and method, the final
/// metrics, and the paired differences against the baseline.
pub fn da_table(report: &DaReport) -> String {
    let mut s = String::new();
    s.push_str("alpha  method        runs  H(w)_k  H(w)_K  detΣ_K      x̃max_K  x̃avg_K  comps_k  DA-correct  resolved-at  resolved-from  resolved-true\n");
    for r in &report.summary {
        s.push_str(&format!(
            "{:<6} {:<13} {:>4}  {:>6.3}  {:>6.3}  {:>10.3e}  {:>7.3}  {:>7.3}  {:>7.1}  {:>10.3}  {:>11.1}  {:>13.1}  {:>13}\n",
            r.alpha.map_or("-".into(), |a| a.to_string()),
            r.method,
            r.runs,
            r.da_entropy_mean_over_k,
            r.da_entropy_last,
            r.det_sigma_last,
            r.error_wmax_last,
            r.error_wavg_last,
            r.components_mean_over_k,
            r.da_correct_share,
            r.resolved_first_step,
            r.resolved_from_step,
            format!("{}/{}", r.resolved_true_runs, r.runs),
        ));
    }
    if !report.paired.is_empty() {
        s.push_str("\npaired differences (method − baseline, mean and 95 % bootstrap interval; < 0 is better):\n");
        for p in &report.paired {
            s.push_str(&format!(
                "{:<6} {:<12} − {:<10} {:<24} {:>+10.4} [{:+.4}, {:+.4}]  lower in {}/{}\n",
                p.scope.strip_prefix("alpha=").unwrap_or("-"),
                p.method,
                p.baseline,
                p.metric,
                p.mean,
                p.low,
                p.high,
                p.lower,
                p.samples
            ));
        }
    }
    s
}
