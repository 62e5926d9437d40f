//! The computation of one experiment cell: a (run, K) HMM fitted once and
//! scored for every demo count and test task; and the per-run baselines.

use std::time::Instant;

use anyhow::Context as _;
use hmm_core::emission::{Covariance, Kind};
use hmm_core::{BernoulliHmm, FitConfig, Hmm, HmmFitConfig, Learn, Par, Recording, Sequence, StopReason, fit};
use htm::Task;
use labels::{
    BayesFloor, BehaviourModel, Decision, Fallback, count_errors, count_errors_weighted, due_within, per_step_weights,
};
use obsgen::{DatasetSeeds, Signatures, Trajectory, draw_with_replacement, seed, simulate_many};
use serde::{Deserialize, Serialize};
use task_hmm::{
    Behaviours, Durations, Ending, Pooling, Predictor, SignatureInit, SignatureKind, StatePrior, TaskFitConfig, TaskHmm,
};

use super::config::Config;

/// The tasks and settings shared by every cell.
pub(crate) struct Prepared {
    pub cfg: Config,
    pub fingerprint: u64,
    /// The build of the running executable (`mod.rs`, `build_id`).
    pub build: String,
    pub train: Task,
    pub tests: Vec<Task>,
    pub behaviours: Vec<String>,
    /// Transfer warnings (interchangeable leaves of the training task that a
    /// test task tells apart).
    pub warnings: Vec<String>,
}

/// Mean errors of one predictor on one test task.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub(crate) struct Score {
    pub test_task: String,
    pub predictor: String,
    pub demos: Option<usize>,
    /// The total deviation rate per step of the test trajectories.
    #[serde(default)]
    pub test_deviation: f64,
    /// Mean over the run's test trajectories of FP + FN summed over steps.
    pub errors: f64,
}

/// What one cell produced (saved as JSON so that a later call resumes).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub(crate) struct CellResult {
    pub fingerprint: u64,
    /// The build of xtask that computed it (a hash of the executable): a
    /// later call of another build computes the cell again.
    #[serde(default)]
    pub build: String,
    pub run: usize,
    /// `None` for the per-run baselines (Bayes floor, no information) and
    /// for the task-structured HMM.
    pub states: Option<usize>,
    /// The cell of the task-structured HMM (`task_hmm`) of its run.
    #[serde(default)]
    pub task_hmm: bool,
    /// With `task_hmm`: the robust model (states for people who deviate).
    #[serde(default)]
    pub robust: bool,
    /// With `task_hmm`: the task learned from the frames (`task_hmm_induced`).
    #[serde(default)]
    pub induced: bool,
    /// The total deviation rate per step of the training trajectories
    /// (`None`: the baselines, which use none).
    #[serde(default)]
    pub train_deviation: Option<f64>,
    pub log_likelihood: Option<f64>,
    pub em_iterations: Option<usize>,
    pub em_stop: Option<String>,
    /// Sequences the last E-step computed in exact log space.
    #[serde(default)]
    pub log_space_sequences: Option<usize>,
    pub seconds: f64,
    pub scores: Vec<Score>,
}

/// Test sequences and their label rows (`labels[i][t][u]`).
/// The test trajectories of one task at one rate: sequences, label rows,
/// and each frame's step (`None`: the start row, pauses, foreign actions).
struct TestSet {
    /// 0/1 frames: the paper's, or real ones binarised at 0.5 (Gaussian
    /// features with nothing lost); empty for frames with lost values.
    seqs: Vec<Sequence>,
    /// The frames as the sensors give them, for other than the paper's
    /// observations (`Config::binary_frames`); empty otherwise.
    recs: Vec<Recording>,
    labels: Vec<Vec<Vec<bool>>>,
    steps: Vec<Vec<Option<usize>>>,
}

/// What predictions are scored on: the behaviours of the frame `delay`
/// frames ahead (errors per trajectory), or those due at any of the next
/// frames of a horizon (errors per leaf step, `labels::per_step_weights`).
#[derive(Debug, Clone, Copy)]
enum Target {
    Delay(usize),
    Horizon(usize),
}

fn target(cfg: &Config) -> Target {
    cfg.horizon.map_or(Target::Delay(cfg.delay), |h| Target::Horizon(h.frames))
}

/// The data of one run, regenerated identically by every cell of the run.
struct RunData {
    signatures: Signatures,
    train: Vec<Trajectory>,
    train_seqs: Vec<Sequence>,
    /// As [`TestSet::recs`].
    train_recs: Vec<Recording>,
    /// Per test task, per test deviation rate: sequences and label rows.
    tests: Vec<Vec<TestSet>>,
    /// Per test task: unlabeled adaptation sequences, for the test tasks
    /// other than the training task when adaptation is on.
    adapt: Vec<Option<Vec<Sequence>>>,
}

pub(crate) fn run_seed(p: &Prepared, run: usize) -> u64 {
    seed::derive(p.cfg.seed, &[run as u64])
}

fn to_sequence(t: &Trajectory) -> anyhow::Result<Sequence> {
    Ok(Sequence::new(t.n_features, t.frames.clone())?)
}

/// The task-structured model's signatures of features of `family`: one
/// block per block of mixed features.
fn signature_blocks(family: &obsgen::Features, f: usize) -> Vec<(SignatureKind, usize)> {
    let kind = |family: &obsgen::Features| match family {
        obsgen::Features::Binary => SignatureKind::Bernoulli,
        obsgen::Features::Categorical { .. } => SignatureKind::Categorical,
        obsgen::Features::Poisson { .. } => SignatureKind::Poisson,
        _ => SignatureKind::Gaussian,
    };
    match family {
        obsgen::Features::Mixed(blocks) => blocks.iter().map(|(n, b)| (kind(b), *n)).collect(),
        one => vec![(kind(one), f)],
    }
}

/// The emission kind of the HMM of features of `family` (`f` of them): one
/// family, or one block per run of features of one family (neighbouring
/// blocks of one family merged: Gaussian features of different spreads are
/// one diagonal Gaussian).
fn emission_kind(family: &obsgen::Features, f: usize) -> Kind {
    let mut kinds: Vec<Kind> = Vec::new();
    for j in 0..f {
        let one = match *family.family(j) {
            obsgen::Features::Categorical { symbols, .. } => Kind::Categorical { symbols: vec![symbols] },
            obsgen::Features::Poisson { .. } => Kind::Poisson { features: 1 },
            obsgen::Features::Binary => Kind::Bernoulli { features: 1 },
            _ => Kind::Gaussian { covariance: Covariance::Diag, features: 1, min_covar: 1e-3 },
        };
        match (kinds.last_mut(), one) {
            (Some(Kind::Categorical { symbols }), Kind::Categorical { symbols: s }) => symbols.extend(s),
            (Some(Kind::Poisson { features }), Kind::Poisson { .. })
            | (Some(Kind::Bernoulli { features }), Kind::Bernoulli { .. })
            | (Some(Kind::Gaussian { features, .. }), Kind::Gaussian { .. }) => *features += 1,
            (_, one) => kinds.push(one),
        }
    }
    if kinds.len() == 1 { kinds.pop().expect("one block") } else { Kind::Independent(kinds) }
}

/// The 0/1 sequences of trajectories: the paper's frames; real ones
/// binarised at 0.5 (the paper's reduction, when nothing is lost); none
/// for frames with lost values.
fn sequences(p: &Prepared, traj: &[Trajectory]) -> anyhow::Result<Vec<Sequence>> {
    if p.cfg.binary_frames() {
        return traj.iter().map(to_sequence).collect();
    }
    // Which families the features are does not depend on the run.
    let family = p.cfg.family(0);
    let counts = (0..p.cfg.features)
        .any(|j| matches!(family.family(j), obsgen::Features::Categorical { .. } | obsgen::Features::Poisson { .. }));
    if !p.cfg.observation.dropout.is_empty() || counts {
        return Ok(Vec::new());
    }
    traj.iter()
        .map(|t| Ok(Sequence::new(t.n_features, t.values.iter().map(|&v| u8::from(v > 0.5)).collect())?))
        .collect()
}

/// The frames as the sensors give them (other than the paper's).
fn recordings(p: &Prepared, traj: &[Trajectory]) -> anyhow::Result<Vec<Recording>> {
    if p.cfg.binary_frames() {
        return Ok(Vec::new());
    }
    traj.iter().map(|t| Ok(Recording::new(t.n_features, t.values.clone())?)).collect()
}

/// `task_hmm_adapted`: for each test rate above 0, the robust model's rates
/// re-fitted on `deviations.adapt` unlabeled trajectories of the training
/// task deviating at that rate (another person, the same task), its
/// behaviours estimated from the same demos, scored at that rate only.
fn adapted_scores(
    p: &Prepared,
    run: usize,
    data: &RunData,
    fitted: &TaskHmm,
    cfg: &TaskFitConfig,
    how: &TaskHmmScoring<'_>,
) -> anyhow::Result<Vec<Score>> {
    let rs = run_seed(p, run);
    let mut scores = Vec::new();
    for (ri, &rate) in p.cfg.deviations.test.iter().enumerate() {
        if rate == 0.0 {
            continue;
        }
        let obs = p.cfg.obs(run, rate);
        let traj =
            simulate_many(&p.train, &data.signatures, &obs, p.cfg.deviations.adapt, seed::derive(rs, &[7, ri as u64]))?;
        let adapted = if p.cfg.binary_frames() {
            let seqs = traj.iter().map(to_sequence).collect::<anyhow::Result<Vec<_>>>()?;
            fitted.adapt_deviations(&p.train, &seqs, cfg)
        } else {
            fitted.adapt_deviations(&p.train, &recordings(p, &traj)?, cfg)
        }
        .with_context(|| format!("run {run}: adapting the rates to test rate {rate}"))?;
        scores.extend(task_hmm_scores(p, run, data, &adapted.model, "task_hmm_adapted", Some(ri), how)?);
    }
    Ok(scores)
}

/// How the task-structured model's behaviours are estimated and pooled.
struct TaskHmmScoring<'a> {
    train_labels: &'a [Vec<Vec<bool>>],
    state_prior: StatePrior,
    pooling: Pooling,
}

/// The scores of `fitted` (the training task's model) as `name`: its
/// leaves laid out on every test task (transfer where it differs), its
/// behaviours estimated from each demo count's demos, scored at every test
/// rate, or at test rate index `only` alone; on the paper's 0/1 frames, or
/// on the frames as the sensors give them.
fn task_hmm_scores(
    p: &Prepared,
    run: usize,
    data: &RunData,
    fitted: &TaskHmm,
    name: &str,
    only: Option<usize>,
    how: &TaskHmmScoring<'_>,
) -> anyhow::Result<Vec<Score>> {
    let models = p
        .tests
        .iter()
        .map(|t| Ok(Some(fitted.on(t).with_context(|| format!("task_hmm on `{}`", t.name()))?)))
        .collect::<anyhow::Result<Vec<_>>>()?;
    scores_on(&Scored { p, run, data, name, only }, fitted, &models, how)
}

/// The scores of `fitted`'s behaviours on `models` (one per test task,
/// `None`: not scored), on the paper's 0/1 frames or on the frames as the
/// sensors give them.
fn scores_on(
    at: &Scored<'_>,
    fitted: &TaskHmm,
    models: &[Option<TaskHmm>],
    how: &TaskHmmScoring<'_>,
) -> anyhow::Result<Vec<Score>> {
    let data = at.data;
    if at.p.cfg.binary_frames() {
        task_hmm_scores_of(at, fitted, models, how, &data.train_seqs, |set| &set.seqs)
    } else {
        task_hmm_scores_of(at, fitted, models, how, &data.train_recs, |set| &set.recs)
    }
}

/// How the tree of a test task is found from its unlabeled trajectories.
#[derive(Clone, Copy)]
enum TreeSearch {
    /// `task_hmm_rearranged`: among rearrangements of the training task's
    /// (`task_hmm::rearrange`), from `task_hmm.rearrange` trajectories
    /// (seed path `[8, j]`).
    Rearranged,
    /// `task_hmm_induced_tree`: built up over the learned leaves from every
    /// order of them (`task_hmm::induce_tree`), from `task_hmm.induce_tree`
    /// trajectories (seed path `[9, j]`).
    Induced,
}

impl TreeSearch {
    /// The predictor row of the trees it finds.
    fn predictor(self) -> &'static str {
        match self {
            TreeSearch::Rearranged => "task_hmm_rearranged",
            TreeSearch::Induced => "task_hmm_induced_tree",
        }
    }

    /// The tree named `name` that `recordings` follow, over `fitted`'s
    /// leaves (from `train`'s tree when rearranging).
    fn run<S: hmm_core::Frames>(
        self,
        fitted: &TaskHmm,
        train: &htm::Task,
        name: &str,
        recordings: &[S],
    ) -> Result<task_hmm::Arrangement, task_hmm::TaskHmmError> {
        match self {
            TreeSearch::Rearranged => task_hmm::rearrange(fitted.leaves(), train, name, recordings, 20, Par::Seq),
            TreeSearch::Induced => task_hmm::induce_tree(fitted.leaves(), name, recordings, 40, Par::Seq),
        }
    }
}

/// For each test task other than the training task, its tree found from
/// unlabeled trajectories of it as `search` says, the learned leaves laid
/// out on the tree found, scored as `task_hmm` is.
fn found_tree_scores(
    p: &Prepared,
    run: usize,
    data: &RunData,
    fitted: &TaskHmm,
    how: &TaskHmmScoring<'_>,
    search: TreeSearch,
) -> anyhow::Result<Vec<Score>> {
    let models = found_trees(p, run, data, fitted, search)?;
    scores_on(&Scored { p, run, data, name: search.predictor(), only: None }, fitted, &models, how)
}

/// The model of each test task other than the training task (`None`
/// there): `fitted`'s leaves on the tree found from unlabeled trajectories
/// of it as `search` says.
fn found_trees(
    p: &Prepared,
    run: usize,
    data: &RunData,
    fitted: &TaskHmm,
    search: TreeSearch,
) -> anyhow::Result<Vec<Option<TaskHmm>>> {
    let rs = run_seed(p, run);
    let obs = p.cfg.obs(run, 0.0);
    let name = search.predictor();
    let (n, path) = match search {
        TreeSearch::Rearranged => (p.cfg.task_hmm.rearrange, 8),
        TreeSearch::Induced => (p.cfg.task_hmm.induce_tree, 9),
    };
    let mut models = Vec::new();
    for (j, task) in p.tests.iter().enumerate() {
        if task.name() == p.train.name() {
            models.push(None);
            continue;
        }
        let traj = simulate_many(task, &data.signatures, &obs, n, seed::derive(rs, &[path, j as u64]))?;
        let found = if p.cfg.binary_frames() {
            let seqs = traj.iter().map(to_sequence).collect::<anyhow::Result<Vec<_>>>()?;
            search.run(fitted, &p.train, task.name(), &seqs)
        } else {
            search.run(fitted, &p.train, task.name(), &recordings(p, &traj)?)
        }
        .with_context(|| format!("run {run}: the tree of `{}` ({name})", task.name()))?;
        models.push(Some(fitted.on(&found.task)?));
    }
    Ok(models)
}

/// What [`task_hmm_scores`] scores, and as what.
struct Scored<'a> {
    p: &'a Prepared,
    run: usize,
    data: &'a RunData,
    name: &'a str,
    only: Option<usize>,
}

/// The scores of `fitted`'s behaviours on the models `models` (one per
/// test task, `None`: not scored).
fn task_hmm_scores_of<S: hmm_core::Frames + Clone>(
    at: &Scored<'_>,
    fitted: &TaskHmm,
    models: &[Option<TaskHmm>],
    how: &TaskHmmScoring<'_>,
    train: &[S],
    test_of: impl Fn(&TestSet) -> &[S],
) -> anyhow::Result<Vec<Score>> {
    let Scored { p, run, data, name, only } = *at;
    let rs = run_seed(p, run);
    let rule = decision(&p.cfg);
    let mut scores = Vec::new();
    for &d in &p.cfg.demos {
        let demos = demos(train, how.train_labels, rs, d);
        let b = Behaviours::estimate(fitted, p.behaviours.clone(), &demos, fallback(&p.cfg), how.state_prior)?;
        for ((task, sets), model) in p.tests.iter().zip(&data.tests).zip(models) {
            let Some(model) = model else { continue };
            let predictor = Predictor::new(model.clone(), &b, how.pooling)
                .with_context(|| format!("task_hmm behaviours on `{}`", task.name()))?;
            let horizon = match target(&p.cfg) {
                Target::Horizon(h) => Some(predictor.horizon(h)),
                Target::Delay(_) => None,
            };
            for (ri, (set, &rate)) in sets.iter().zip(&p.cfg.deviations.test).enumerate() {
                if only.is_some_and(|o| o != ri) {
                    continue;
                }
                let preds = test_of(set).iter().map(|s| match &horizon {
                    Some(h) => Ok(predictor.predict_within(s, h)?),
                    None => Ok(predictor.predict(s, p.cfg.delay)?),
                });
                scores.push(Score {
                    test_task: task.name().to_owned(),
                    predictor: name.into(),
                    demos: Some(d),
                    test_deviation: rate,
                    errors: mean_errors(preds, set, target(&p.cfg), rule)?,
                });
            }
        }
    }
    Ok(scores)
}

/// The data of run `run` with training deviation rate index `train`
/// (training set, demos and adaptation sets; the test sets at every test
/// rate, each from the seed path of its task); the adaptation sets only
/// `with_adapt` (the baselines do not use them).
fn run_data(p: &Prepared, run: usize, train: usize, with_adapt: bool) -> anyhow::Result<RunData> {
    let rs = run_seed(p, run);
    let obs = p.cfg.obs(run, p.cfg.deviations.train[train]);
    let tasks: Vec<&Task> = std::iter::once(&p.train).chain(&p.tests).collect();
    let signatures = Signatures::for_tasks(&tasks, p.cfg.features, &mut seed::rng(seed::derive(rs, &[0])))?;
    let train = simulate_many(&p.train, &signatures, &obs, p.cfg.train_size, seed::derive(rs, &[1]))?;
    let train_seqs = sequences(p, &train)?;
    let train_recs = recordings(p, &train)?;
    let mut tests = Vec::new();
    let mut adapt = Vec::new();
    for (j, task) in p.tests.iter().enumerate() {
        adapt.push(if with_adapt && p.cfg.adapt.trajectories > 0 && task.name() != p.train.name() {
            let traj =
                simulate_many(task, &signatures, &obs, p.cfg.adapt.trajectories, seed::derive(rs, &[5, j as u64]))?;
            Some(traj.iter().map(to_sequence).collect::<anyhow::Result<Vec<_>>>()?)
        } else {
            None
        });
        let mut at_rates = Vec::new();
        for &rate in &p.cfg.deviations.test {
            let seed = seed::derive(rs, &[2, j as u64]);
            let traj = simulate_many(task, &signatures, &p.cfg.obs(run, rate), p.cfg.test_trajectories, seed)?;
            let seqs = sequences(p, &traj)?;
            let recs = recordings(p, &traj)?;
            let labels = traj.iter().map(|t| t.labels(task, &p.behaviours)).collect();
            let steps = traj.iter().map(|t| t.frame_step.clone()).collect();
            at_rates.push(TestSet { seqs, recs, labels, steps });
        }
        tests.push(at_rates);
    }
    Ok(RunData { signatures, train, train_seqs, train_recs, tests, adapt })
}

fn decision(cfg: &Config) -> Decision {
    if cfg.decision == "argmax" { Decision::Argmax(cfg.threshold) } else { Decision::Threshold(cfg.threshold) }
}

fn fallback(cfg: &Config) -> Fallback {
    match cfg.fallback.parse::<f64>() {
        Ok(v) => Fallback::Value(v),
        Err(_) => Fallback::Marginal,
    }
}

/// Mean errors of per-sequence probability rows against the test set's
/// truth for `target`.
fn mean_errors(
    predictions: impl Iterator<Item = anyhow::Result<Vec<Vec<f64>>>>,
    set: &TestSet,
    target: Target,
    rule: Decision,
) -> anyhow::Result<f64> {
    let mut total = 0.0;
    for ((pred, labels), steps) in predictions.zip(&set.labels).zip(&set.steps) {
        let offers: Vec<Vec<bool>> = pred?.iter().map(|r| rule.decide(r)).collect();
        total += match target {
            Target::Delay(d) => count_errors(&offers, labels.get(d..).unwrap_or(&[])) as f64,
            Target::Horizon(h) => count_errors_weighted(&offers, &due_within(labels, h), &per_step_weights(steps)),
        };
    }
    Ok(total / set.labels.len() as f64)
}

/// The errors of offering nothing: the truth's positives for `target`.
fn no_information(set: &TestSet, target: Target) -> f64 {
    let mut total = 0.0;
    for (labels, steps) in set.labels.iter().zip(&set.steps) {
        total += match target {
            Target::Delay(d) => labels.get(d..).unwrap_or(&[]).iter().flatten().filter(|&&x| x).count() as f64,
            Target::Horizon(h) => {
                let truth = due_within(labels, h);
                let none = vec![vec![false; labels.first().map_or(0, Vec::len)]; truth.len()];
                count_errors_weighted(&none, &truth, &per_step_weights(steps))
            }
        };
    }
    total / set.labels.len() as f64
}

/// The label rows of every training trajectory.
fn train_labels(p: &Prepared, data: &RunData) -> Vec<Vec<Vec<bool>>> {
    data.train.iter().map(|t| t.labels(&p.train, &p.behaviours)).collect()
}

/// The `d` labeled demos of a run (drawn with replacement from the training
/// set, seed path `[3, d]`), with their frames from `train` (the paper's 0/1
/// sequences or the recordings): the same for every predictor.
fn demos<'a, S>(
    train: &'a [S],
    labels: &'a [Vec<Vec<bool>>],
    run_seed: u64,
    d: usize,
) -> Vec<(&'a S, &'a [Vec<bool>])> {
    let picks = draw_with_replacement(train.len(), d, &mut seed::rng(DatasetSeeds::demos(run_seed, d)));
    picks.iter().map(|&i| (&train[i], labels[i].as_slice())).collect()
}

/// Fits the HMM of `(run, states)` on the training data of training rate
/// `train` and scores it for every demo count, test task and test rate.
pub(crate) fn compute_cell(p: &Prepared, run: usize, states: usize, train: usize) -> anyhow::Result<CellResult> {
    let t0 = Instant::now();
    let data = run_data(p, run, train, true)?;
    if p.cfg.binary_frames() {
        return bernoulli_cell(p, run, states, train, &data, "hmm", t0);
    }
    // Other observations: the HMM of their family (`hmm`), and the paper's
    // Bernoulli HMM on the frames binarised at 0.5 where nothing is lost
    // (`hmm_binarised`).
    let mut cell = family_cell(p, run, states, train, &data)?;
    if !data.train_seqs.is_empty() {
        cell.scores.extend(bernoulli_cell(p, run, states, train, &data, "hmm_binarised", t0)?.scores);
    }
    cell.seconds = t0.elapsed().as_secs_f64();
    Ok(cell)
}

/// The HMM of the observations' family (hmm-core's `Hmm`: diagonal
/// Gaussians for Gaussian features, categorical emissions with a Dirichlet
/// prior of `1 + em.emission_floor` for categorical ones, Poisson rates
/// with hmmlearn's `lambdas_prior` at `em.emission_floor` for counts,
/// Bernoulli emissions for binary ones with lost values) fitted from the
/// flat start of that family
/// (`em.init = "segmental"`: `Hmm::segmental`) or its data-driven start
/// (`Hmm::initial`), `em.restarts` restarts seeded from path `[4, K]`, the
/// best final log-likelihood kept, with the paper's behaviour estimate
/// over it.
fn family_cell(p: &Prepared, run: usize, states: usize, train: usize, data: &RunData) -> anyhow::Result<CellResult> {
    let rs = run_seed(p, run);
    let em = &p.cfg.em;
    let f = p.cfg.features;
    let kind = emission_kind(&p.cfg.family(run), f);
    let mut priors = hmm_core::emission::Priors::default();
    priors.bernoulli_floor = em.emission_floor;
    // Categorical rows and Poisson rates: no symbol or count impossible
    // (the floor's counterpart).
    priors.categorical = 1.0 + em.emission_floor;
    priors.poisson = (em.emission_floor, 0.0);
    let cfg =
        HmmFitConfig::new().with_max_iterations(em.max_iterations).with_tolerance(em.tolerance).with_priors(priors);
    let mut best: Option<hmm_core::HmmFit> = None;
    let seed = seed::derive(rs, &[4, states as u64]);
    for r in 0..em.restarts.max(1) as u64 {
        let init = if em.init == "segmental" {
            Hmm::segmental(&kind, states, &data.train_recs, seed, r, &priors)
        } else {
            Hmm::initial(&kind, states, &data.train_recs, seed::derive(seed, &[r]))
        }
        .with_context(|| format!("run {run}, K = {states}: the start"))?;
        let fit = init.fit(&data.train_recs, &cfg).with_context(|| format!("run {run}, K = {states}: EM failed"))?;
        let ll = *fit.trace.last().expect("a trace");
        if best.as_ref().is_none_or(|b| ll > *b.trace.last().expect("a trace")) {
            best = Some(fit);
        }
    }
    let fitted = best.expect("at least one restart");
    let model = &fitted.model;
    let train_labels = train_labels(p, data);
    let mut scores = Vec::new();
    for &d in &p.cfg.demos {
        let demos = demos(&data.train_recs, &train_labels, rs, d);
        let bm = BehaviourModel::estimate(model, p.behaviours.clone(), &demos, fallback(&p.cfg))?;
        for (task, sets) in p.tests.iter().zip(&data.tests) {
            scores.extend(hmm_scores(p, &bm, model, task, sets, |set| &set.recs, "hmm", d)?);
        }
    }
    Ok(CellResult {
        fingerprint: p.fingerprint,
        build: p.build.clone(),
        run,
        states: Some(states),
        task_hmm: false,
        robust: false,
        induced: false,
        train_deviation: Some(p.cfg.deviations.train[train]),
        log_likelihood: fitted.trace.last().copied(),
        em_iterations: Some(fitted.trace.len() - 1),
        em_stop: Some(stop_name(fitted.stop).into()),
        log_space_sequences: None,
        seconds: 0.0,
        scores,
    })
}

/// The scores of `model` with the behaviour model `bm` (from `demos`
/// demos) as `predictor` on one test task's sets (one per test rate), its
/// recordings those `data_of` picks, for the config's target.
#[allow(clippy::too_many_arguments)]
fn hmm_scores<M: labels::StateModel>(
    p: &Prepared,
    bm: &BehaviourModel,
    model: &M,
    task: &Task,
    sets: &[TestSet],
    data_of: impl Fn(&TestSet) -> &[M::Data],
    predictor: &str,
    demos: usize,
) -> anyhow::Result<Vec<Score>> {
    let horizon = match target(&p.cfg) {
        Target::Horizon(h) => Some(bm.horizon(model, h)?),
        Target::Delay(_) => None,
    };
    let mut scores = Vec::new();
    for (set, &rate) in sets.iter().zip(&p.cfg.deviations.test) {
        let preds = data_of(set).iter().map(|s| match &horizon {
            Some(h) => Ok(bm.predict_within(model, s, h)?),
            None => Ok(bm.predict(model, s, p.cfg.delay)?),
        });
        scores.push(Score {
            test_task: task.name().to_owned(),
            predictor: predictor.into(),
            demos: Some(demos),
            test_deviation: rate,
            errors: mean_errors(preds, set, target(&p.cfg), decision(&p.cfg))?,
        });
    }
    Ok(scores)
}

/// The paper's Bernoulli HMM of `(run, states)` on `data`'s 0/1 sequences,
/// scored as `name` (and `{name}_adapted` where adaptation is on).
fn bernoulli_cell(
    p: &Prepared,
    run: usize,
    states: usize,
    train: usize,
    data: &RunData,
    name: &str,
    t0: Instant,
) -> anyhow::Result<CellResult> {
    let rs = run_seed(p, run);
    let em = &p.cfg.em;
    let init_seed = seed::derive(rs, &[4, states as u64]);
    let fit_cfg = FitConfig::new(states)
        .with_max_iterations(em.max_iterations)
        .with_tolerance(em.tolerance)
        .with_restarts(em.restarts)
        .with_emission_floor(em.emission_floor)
        .with_pseudocounts(em.emission_pseudocount, em.transition_pseudocount, em.start_pseudocount)
        .with_parallelism(Par::Seq);
    let fit_cfg = match em.init.as_str() {
        "data" => fit_cfg.with_data_init(init_seed, em.init_frames),
        "segmental" => fit_cfg.with_segmental_init(init_seed),
        _ => fit_cfg.with_seed(init_seed),
    };
    let fitted = fit(&data.train_seqs, &fit_cfg).with_context(|| format!("run {run}, K = {states}: EM failed"))?;
    let model = &fitted.model;
    // Start and transitions re-fitted on each adaptation set, emissions kept.
    let adapted: Vec<Option<BernoulliHmm>> = data
        .adapt
        .iter()
        .map(|set| {
            set.as_ref()
                .map(|seqs| {
                    let cfg = FitConfig::new(states)
                        .with_initial_model(model.clone())
                        .with_learn(Learn { start: true, transitions: true, emission: false })
                        .with_max_iterations(p.cfg.adapt.max_iterations)
                        .with_tolerance(em.tolerance)
                        .with_emission_floor(em.emission_floor)
                        .with_pseudocounts(0.0, em.transition_pseudocount, em.start_pseudocount)
                        .with_parallelism(Par::Seq);
                    fit(seqs, &cfg)
                        .map(|r| r.model)
                        .with_context(|| format!("run {run}, K = {states}: adaptation EM failed"))
                })
                .transpose()
        })
        .collect::<anyhow::Result<_>>()?;
    let train_labels = train_labels(p, data);
    let mut scores = Vec::new();
    for &d in &p.cfg.demos {
        let demos = demos(&data.train_seqs, &train_labels, rs, d);
        let bm = BehaviourModel::estimate(model, p.behaviours.clone(), &demos, fallback(&p.cfg))?;
        for ((task, sets), adapted) in p.tests.iter().zip(&data.tests).zip(&adapted) {
            // The trained HMM, and its adapted form where there is one.
            let adapted_name = format!("{name}_adapted");
            let predictors = std::iter::once((name, model)).chain(adapted.as_ref().map(|m| (adapted_name.as_str(), m)));
            for (predictor, m) in predictors {
                scores.extend(hmm_scores(p, &bm, m, task, sets, |set| &set.seqs, predictor, d)?);
            }
        }
    }
    let stop = stop_name(fitted.stop);
    Ok(CellResult {
        fingerprint: p.fingerprint,
        build: p.build.clone(),
        run,
        states: Some(states),
        task_hmm: false,
        robust: false,
        induced: false,
        train_deviation: Some(p.cfg.deviations.train[train]),
        log_likelihood: Some(fitted.log_likelihood),
        em_iterations: Some(fitted.iterations),
        em_stop: Some(stop.into()),
        log_space_sequences: Some(fitted.log_space_sequences),
        seconds: t0.elapsed().as_secs_f64(),
        scores,
    })
}

/// Fits the task-structured HMM of run `run` on the training trajectories
/// and scores it for every demo count and test task: per state on the
/// training task itself (with `pooling = "auto"`), per leaf on the others
/// (transfer, no data of them used).
///
/// `robust`: the model with states for people who deviate, reported as
/// `task_hmm_robust` beside the strict one (`task_hmm.deviations =
/// "compare"`) or as `task_hmm` (`true`).
pub(crate) fn compute_task_hmm(p: &Prepared, run: usize, train: usize, robust: bool) -> anyhow::Result<CellResult> {
    let t0 = Instant::now();
    let data = run_data(p, run, train, false)?;
    let s = &p.cfg.task_hmm;
    let cfg = task_fit_config(p, run, robust);
    let name = if robust && s.deviations == "compare" { "task_hmm_robust" } else { "task_hmm" };
    let fitted = if p.cfg.binary_frames() {
        task_hmm::fit(&p.train, &data.train_seqs, &cfg)
    } else {
        task_hmm::fit(&p.train, &data.train_recs, &cfg)
    }
    .with_context(|| format!("run {run}: fitting the task-structured HMM"))?;
    let train_labels = train_labels(p, &data);
    let how = task_hmm_scoring(p, &train_labels);
    let mut scores = task_hmm_scores(p, run, &data, &fitted.model, name, None, &how)?;
    if robust && p.cfg.deviations.adapt > 0 {
        scores.extend(adapted_scores(p, run, &data, &fitted.model, &cfg, &how)?);
    }
    if !robust && s.rearrange > 0 {
        scores.extend(found_tree_scores(p, run, &data, &fitted.model, &how, TreeSearch::Rearranged)?);
    }
    if !robust && s.induce_tree > 0 {
        scores.extend(found_tree_scores(p, run, &data, &fitted.model, &how, TreeSearch::Induced)?);
    }
    Ok(CellResult {
        fingerprint: p.fingerprint,
        build: p.build.clone(),
        run,
        states: None,
        task_hmm: true,
        robust,
        induced: false,
        train_deviation: Some(p.cfg.deviations.train[train]),
        log_likelihood: Some(fitted.log_likelihood),
        em_iterations: Some(fitted.iterations),
        em_stop: Some(stop_name(fitted.stop).into()),
        log_space_sequences: None,
        seconds: t0.elapsed().as_secs_f64(),
        scores,
    })
}

/// Rounds of [`task_hmm::induce_task`] at most.
const INDUCE_ROUNDS: usize = 6;

/// The task of run `run` learned from its unlabeled training frames alone
/// (`task_hmm::induce_task`, as many leaves as the training task has: the
/// number is the one thing told), the strict model fitted on it scored as
/// `task_hmm_induced` on the training task's test sets; on every other test
/// task with `task_hmm.induce_tree`, the tree of that task built up over the
/// learned leaves as `task_hmm_induced_tree` builds it. No task file is
/// read by the model.
pub(crate) fn compute_induced_task(p: &Prepared, run: usize, train: usize) -> anyhow::Result<CellResult> {
    let t0 = Instant::now();
    let data = run_data(p, run, train, false)?;
    let cfg = task_fit_config(p, run, false);
    let (n, name) = (p.train.n_leaves(), p.train.name());
    let got = if p.cfg.binary_frames() {
        task_hmm::induce_task(n, name, &data.train_seqs, &cfg, INDUCE_ROUNDS)
    } else {
        task_hmm::induce_task(n, name, &data.train_recs, &cfg, INDUCE_ROUNDS)
    }
    .with_context(|| format!("run {run}: learning the task from the training frames"))?;
    let fitted = &got.fit.model;
    let mut models = if p.cfg.task_hmm.induce_tree > 0 {
        found_trees(p, run, &data, fitted, TreeSearch::Induced)?
    } else {
        vec![None; p.tests.len()]
    };
    for (m, task) in models.iter_mut().zip(&p.tests) {
        if task.name() == p.train.name() {
            *m = Some(fitted.clone());
        }
    }
    let train_labels = train_labels(p, &data);
    let how = task_hmm_scoring(p, &train_labels);
    let scores =
        scores_on(&Scored { p, run, data: &data, name: "task_hmm_induced", only: None }, fitted, &models, &how)?;
    Ok(CellResult {
        fingerprint: p.fingerprint,
        build: p.build.clone(),
        run,
        states: None,
        task_hmm: true,
        robust: false,
        induced: true,
        train_deviation: Some(p.cfg.deviations.train[train]),
        log_likelihood: Some(got.fit.log_likelihood),
        em_iterations: Some(got.fit.iterations),
        em_stop: Some(stop_name(got.fit.stop).into()),
        log_space_sequences: None,
        seconds: t0.elapsed().as_secs_f64(),
        scores,
    })
}

/// How the task-structured models of `p` estimate and pool behaviours.
fn task_hmm_scoring<'a>(p: &Prepared, train_labels: &'a [Vec<Vec<bool>>]) -> TaskHmmScoring<'a> {
    let s = &p.cfg.task_hmm;
    let state_prior = s.state_prior.parse::<f64>().map_or(StatePrior::Estimated, StatePrior::Visits);
    let pooling = match s.pooling.as_str() {
        "per_leaf" => Pooling::PerLeaf,
        "per_state" => Pooling::PerState,
        _ => Pooling::Auto,
    };
    TaskHmmScoring { train_labels, state_prior, pooling }
}

/// The fit settings of the task-structured model of run `run` (`robust`:
/// with states for people who deviate, whose likelihood reads each
/// recording as one whole task, as every simulated one is).
fn task_fit_config(p: &Prepared, run: usize, robust: bool) -> TaskFitConfig {
    let rs = run_seed(p, run);
    let s = &p.cfg.task_hmm;
    TaskFitConfig::new()
        .with_start_row(p.cfg.observation.start_row)
        .with_durations(s.duration_states.parse::<Durations>().unwrap_or_default())
        .with_restarts(s.restarts)
        .with_max_iterations(s.max_iterations)
        .with_tolerance(s.tolerance)
        .with_emission_floor(s.emission_floor)
        .with_seed(seed::derive(rs, &[6]))
        .with_init(if s.init == "data" { SignatureInit::Data { frames: s.init_frames } } else { SignatureInit::Random })
        .with_deviations(robust)
        .with_ending(Ending::WithTask)
        .with_parallelism(Par::Seq)
        .with_signature_blocks(signature_blocks(&p.cfg.family(run), p.cfg.features))
}

fn stop_name(stop: StopReason) -> &'static str {
    match stop {
        StopReason::Converged { .. } => "converged",
        StopReason::MaxIterations => "max_iterations",
        _ => "other",
    }
}

/// The Bayes floors and the no-information count of one run, at every
/// test rate: `bayes_floor` knows the test trajectories' deviation rates,
/// `bayes_floor_strict` (with a `[deviations]` sweep) the task alone.
pub(crate) fn compute_baselines(p: &Prepared, run: usize) -> anyhow::Result<CellResult> {
    let t0 = Instant::now();
    let data = run_data(p, run, 0, false)?;
    let rule = decision(&p.cfg);
    let mut scores = Vec::new();
    for (task, sets) in p.tests.iter().zip(&data.tests) {
        let per_leaf = data.signatures.for_leaves(task)?;
        for (set, &rate) in sets.iter().zip(&p.cfg.deviations.test) {
            let mut floors = vec![("bayes_floor", p.cfg.obs(run, rate))];
            if p.cfg.deviations.any() {
                floors.push(("bayes_floor_strict", p.cfg.obs(run, 0.0)));
            }
            for (name, obs) in floors {
                let floor = BayesFloor::new(task, &per_leaf, &p.behaviours, &obs)?;
                let horizon = match target(&p.cfg) {
                    Target::Horizon(h) => Some(floor.horizon(h)),
                    Target::Delay(_) => None,
                };
                let errors = if p.cfg.binary_frames() {
                    let preds = set.seqs.iter().map(|s| match &horizon {
                        Some(h) => Ok(floor.predict_within(s, h)?),
                        None => Ok(floor.predict(s, p.cfg.delay)?),
                    });
                    mean_errors(preds, set, target(&p.cfg), rule)?
                } else {
                    let preds = set.recs.iter().map(|r| match &horizon {
                        Some(h) => Ok(floor.predict_within_recording(r, h)?),
                        None => Ok(floor.predict_recording(r, p.cfg.delay)?),
                    });
                    mean_errors(preds, set, target(&p.cfg), rule)?
                };
                scores.push(Score {
                    test_task: task.name().to_owned(),
                    predictor: name.into(),
                    demos: None,
                    test_deviation: rate,
                    errors,
                });
            }
            scores.push(Score {
                test_task: task.name().to_owned(),
                predictor: "no_information".into(),
                demos: None,
                test_deviation: rate,
                errors: no_information(set, target(&p.cfg)),
            });
        }
    }
    Ok(CellResult {
        fingerprint: p.fingerprint,
        build: p.build.clone(),
        run,
        states: None,
        task_hmm: false,
        robust: false,
        induced: false,
        train_deviation: None,
        log_likelihood: None,
        em_iterations: None,
        em_stop: None,
        log_space_sequences: None,
        seconds: t0.elapsed().as_secs_f64(),
        scores,
    })
}
