//! The experiment configuration file (schema in docs/FORMATS.md).

use std::path::{Path, PathBuf};

use anyhow::bail;
use htm::Loc;
use serde::{Deserialize, Serialize};
use toml::Spanned;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Raw {
    name: Option<String>,
    train_task: Spanned<String>,
    test_tasks: Spanned<Vec<String>>,
    features: Option<Spanned<usize>>,
    train_size: Option<Spanned<usize>>,
    demos: Spanned<Vec<usize>>,
    states: Spanned<Vec<usize>>,
    runs: Option<Spanned<usize>>,
    test_trajectories: Option<Spanned<usize>>,
    delay: Option<usize>,
    threshold: Option<Spanned<f64>>,
    decision: Option<Spanned<String>>,
    seed: Option<u64>,
    results: Option<String>,
    compare_demos: Option<Spanned<usize>>,
    #[serde(default)]
    em: RawEm,
    #[serde(default)]
    labels: RawLabels,
    #[serde(default)]
    adapt: RawAdapt,
    #[serde(default)]
    observation: RawObservation,
    #[serde(default)]
    task_hmm: RawTaskHmm,
    #[serde(default)]
    deviations: RawDeviations,
    #[serde(default)]
    paper: RawPaper,
    horizon: Option<Spanned<RawHorizon>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawHorizon {
    seconds: f64,
    frame_rate: f64,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawDeviations {
    train: Option<Spanned<Vec<f64>>>,
    test: Option<Spanned<Vec<f64>>>,
    kinds: Option<Spanned<Vec<String>>>,
    adapt: Option<Spanned<usize>>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawPaper {
    figure1: Option<Spanned<String>>,
    figure2_transfer: Option<Spanned<String>>,
    figure2_baseline: Option<Spanned<String>>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawObservation {
    start_row: Option<bool>,
    duration: Option<Spanned<RawDuration>>,
    features: Option<Spanned<String>>,
    dropout: Option<Spanned<toml::Value>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDuration {
    kind: String,
    frames: Option<usize>,
    min: Option<usize>,
    max: Option<usize>,
    mean: Option<f64>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawTaskHmm {
    enabled: Option<bool>,
    restarts: Option<Spanned<usize>>,
    max_iterations: Option<Spanned<usize>>,
    tolerance: Option<Spanned<f64>>,
    emission_floor: Option<Spanned<f64>>,
    duration_states: Option<Spanned<toml::Value>>,
    init: Option<Spanned<String>>,
    init_frames: Option<usize>,
    state_prior: Option<Spanned<toml::Value>>,
    pooling: Option<Spanned<String>>,
    deviations: Option<Spanned<toml::Value>>,
    rearrange: Option<usize>,
    induce_tree: Option<usize>,
    tree: Option<Spanned<String>>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawAdapt {
    trajectories: Option<usize>,
    max_iterations: Option<Spanned<usize>>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawEm {
    max_iterations: Option<usize>,
    init: Option<Spanned<String>>,
    init_frames: Option<usize>,
    tolerance: Option<Spanned<f64>>,
    restarts: Option<Spanned<usize>>,
    emission_floor: Option<Spanned<f64>>,
    emission_pseudocount: Option<Spanned<f64>>,
    transition_pseudocount: Option<Spanned<f64>>,
    start_pseudocount: Option<Spanned<f64>>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawLabels {
    fallback: Option<Spanned<toml::Value>>,
    behaviours: Option<Spanned<Vec<String>>>,
}

/// EM settings.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct EmSettings {
    pub max_iterations: usize,
    /// `random`, `data` or `segmental`.
    pub init: String,
    pub init_frames: usize,
    pub tolerance: f64,
    pub restarts: usize,
    pub emission_floor: f64,
    pub emission_pseudocount: f64,
    pub transition_pseudocount: f64,
    pub start_pseudocount: f64,
}

/// The optional adaptation predictor (`hmm_adapted`): before testing on a
/// task other than the training task, start and transitions are re-fitted by
/// EM on unlabeled trajectories of that task, emissions and P(U | H) kept.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct AdaptSettings {
    /// Unlabeled trajectories of each other test task (0: no adaptation).
    pub trajectories: usize,
    pub max_iterations: usize,
}

/// How trajectories are observed (`[observation]`).
#[derive(Debug, Clone, Serialize)]
pub(crate) struct ObservationSettings {
    pub start_row: bool,
    /// Frames per leaf execution: `fixed`, `uniform` or `geometric`.
    pub duration: DurationSetting,
    /// What the features are (obsgen's `Features` text: `binary`,
    /// `gaussian:SD`); absent from the fingerprint when binary.
    #[serde(skip_serializing_if = "is_binary")]
    pub features: String,
    /// Features the sensors lose (obsgen's `Dropout` text: `R` or `R:P`);
    /// absent from the fingerprint when none.
    #[serde(skip_serializing_if = "String::is_empty")]
    pub dropout: String,
    /// With a list of dropouts (`dropout = [0, "0.1:0.5", ...]`): each one
    /// (empty: none), the experiment run once per entry
    /// (`Config::sweep`); `dropout` is then empty. Not in the fingerprint:
    /// each run of the sweep is fingerprinted with its own `dropout`.
    #[serde(skip)]
    pub dropout_sweep: Vec<String>,
}

fn is_binary(f: &str) -> bool {
    f == "binary"
}

/// `gaussian:MIN..MAX` (Gaussian features whose spreads each run draws
/// per feature, uniformly in the range): the range; `None` for any other
/// text.
fn spread_range(f: &str) -> Option<Result<(f64, f64), String>> {
    let range = f.trim().strip_prefix("gaussian:")?;
    let (a, b) = range.split_once("..")?;
    Some(match (a.trim().parse::<f64>(), b.trim().parse::<f64>()) {
        (Ok(a), Ok(b)) => Ok((a, b)),
        _ => Err(format!("`{f}`: a range of spreads is `gaussian:MIN..MAX`")),
    })
}

/// `obsgen::Duration` as written in a config.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub(crate) enum DurationSetting {
    Fixed { frames: usize },
    Uniform { min: usize, max: usize },
    Geometric { mean: f64 },
}

impl DurationSetting {
    pub(crate) fn to_obsgen(self) -> obsgen::Duration {
        match self {
            Self::Fixed { frames } => obsgen::Duration::Fixed(frames),
            Self::Uniform { min, max } => obsgen::Duration::Uniform { min, max },
            Self::Geometric { mean } => obsgen::Duration::Geometric { mean },
        }
    }
}

/// The task-structured predictor (`[task_hmm]`).
#[derive(Debug, Clone, Serialize)]
pub(crate) struct TaskHmmSettings {
    pub enabled: bool,
    pub restarts: usize,
    pub max_iterations: usize,
    pub tolerance: f64,
    pub emission_floor: f64,
    /// `auto`, or the number of duration states per leaf (0: one frame per leaf).
    pub duration_states: String,
    /// `random` or `data`.
    pub init: String,
    pub init_frames: usize,
    /// `auto` (estimated) or a number of pseudo-visits.
    pub state_prior: String,
    /// `auto`, `per_leaf` or `per_state`.
    pub pooling: String,
    /// `false`: the strict model (`task_hmm`); `true`: the robust one, with
    /// states for people who deviate (`task_hmm`); `compare`: both
    /// (`task_hmm` and `task_hmm_robust`).
    pub deviations: String,
    /// Unlabeled trajectories of each test task other than the training
    /// task from which its tree is searched for among rearrangements of the
    /// training task's (`task_hmm_rearranged`: transfer without the test
    /// task's file); 0: none. Left out of the fingerprint when 0.
    #[serde(skip_serializing_if = "is_zero")]
    pub rearrange: usize,
    /// Unlabeled trajectories of each test task other than the training
    /// task from which its tree is built up over the learned leaves from
    /// every order of them (`task_hmm::induce_tree`; `task_hmm_induced_tree`:
    /// transfer without any tree); 0: none. Left out of the fingerprint
    /// when 0.
    #[serde(skip_serializing_if = "is_zero")]
    pub induce_tree: usize,
    /// `given`: the strict and robust models fitted on the training task's
    /// tree; `induced`: the strict model's task itself learned from the
    /// unlabeled training frames, leaves and tree (`task_hmm::induce_task`;
    /// `task_hmm_induced`), with no task file at all; `compare`: both. Left
    /// out of the fingerprint when `given`.
    #[serde(skip_serializing_if = "is_given")]
    pub tree: String,
}

impl TaskHmmSettings {
    /// Whether the task-structured models on the given tree are fitted.
    pub(crate) fn given_tree(&self) -> bool {
        self.tree != "induced"
    }

    /// Whether the task is also learned from the frames (`task_hmm_induced`).
    pub(crate) fn induced_tree(&self) -> bool {
        self.tree != "given"
    }
}

fn is_given(v: &str) -> bool {
    v == "given"
}

/// People who deviate from the task (`[deviations]`): the total rates per
/// step of the training and of the test trajectories, shared equally by
/// `kinds`. Every predictor is fitted once per training rate and scored at
/// every test rate. With `adapt`, the robust task model's rates are also
/// re-fitted, for each test rate above 0, on that many unlabeled
/// trajectories of the training task deviating at that rate
/// (`task_hmm_adapted`: another person, the same task).
#[derive(Debug, Clone, Serialize)]
pub(crate) struct DeviationSettings {
    pub train: Vec<f64>,
    pub test: Vec<f64>,
    pub kinds: Vec<String>,
    /// Left out of the fingerprint when 0, so that configs without it keep
    /// their cached cells.
    #[serde(skip_serializing_if = "is_zero")]
    pub adapt: usize,
}

fn is_zero(v: &usize) -> bool {
    *v == 0
}

impl DeviationSettings {
    /// The per-kind rates of a total rate `r`.
    pub(crate) fn at(&self, r: f64) -> obsgen::Deviations {
        let mut d = obsgen::Deviations::NONE;
        for k in &self.kinds {
            d.set(obsgen::DeviationKind::from_name(k).expect("checked"), r / self.kinds.len() as f64);
        }
        d
    }

    /// Whether the config has a `[deviations]` sweep (anything but rate 0 only).
    pub(crate) fn any(&self) -> bool {
        self.train.iter().chain(&self.test).any(|&r| r > 0.0)
    }
}

/// Which test tasks to compare with the paper's figures (`[paper]`): by
/// test task name, checked once the tasks are loaded.
#[derive(Debug, Clone, Serialize, Default)]
pub(crate) struct PaperSettings {
    pub figure1: Option<String>,
    pub figure2_transfer: Option<String>,
    pub figure2_baseline: Option<String>,
}

/// A validated experiment configuration, with paths resolved.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct Config {
    pub name: String,
    pub config_file: PathBuf,
    pub train_task: PathBuf,
    pub test_tasks: Vec<PathBuf>,
    pub features: usize,
    pub train_size: usize,
    pub demos: Vec<usize>,
    pub states: Vec<usize>,
    pub runs: usize,
    pub test_trajectories: usize,
    pub delay: usize,
    pub threshold: f64,
    /// `threshold` or `argmax`.
    pub decision: String,
    pub seed: u64,
    pub results: PathBuf,
    pub compare_demos: usize,
    pub em: EmSettings,
    /// `marginal` or a probability.
    pub fallback: String,
    /// `labels.behaviours`: label and score only these (default: every
    /// behaviour the tasks name).
    pub behaviours: Option<Vec<String>>,
    /// Where `labels.behaviours` is, for errors found once the tasks are loaded.
    #[serde(skip)]
    pub behaviours_at: String,
    pub adapt: AdaptSettings,
    pub observation: ObservationSettings,
    pub task_hmm: TaskHmmSettings,
    pub deviations: DeviationSettings,
    pub paper: PaperSettings,
    /// `[horizon]`: predict the behaviours due within a time horizon and
    /// count errors per leaf step, instead of the behaviours of the frame
    /// `delay` frames ahead (absent from the fingerprint when unset).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub horizon: Option<HorizonSettings>,
}

/// A prediction horizon in time (`[horizon]`).
#[derive(Debug, Clone, Copy, Serialize)]
pub(crate) struct HorizonSettings {
    pub seconds: f64,
    pub frame_rate: f64,
    /// `round(seconds x frame_rate)`, at least 1.
    pub frames: usize,
}

impl Config {
    pub(crate) fn load(path: &Path) -> anyhow::Result<Self> {
        let text =
            std::fs::read_to_string(path).map_err(|e| anyhow::anyhow!("cannot read config {}: {e}", path.display()))?;
        Self::parse(&text, path)
    }

    /// Validates the text of a config file at `path` (task paths are
    /// resolved against its folder, not read).
    pub(crate) fn parse(text: &str, path: &Path) -> anyhow::Result<Self> {
        let origin = path.display().to_string();
        let raw: Raw = toml::from_str(text).map_err(|e| {
            let loc = Loc::of(&origin, text, e.span().map_or(0, |s| s.start));
            anyhow::anyhow!("{loc}: {}", e.message().trim())
        })?;
        let at = |span: std::ops::Range<usize>| Loc::of(&origin, text, span.start);
        macro_rules! check {
            ($cond:expr, $spanned:expr, $($msg:tt)*) => {
                if !$cond {
                    bail!("{}: {}", at($spanned.span()), format!($($msg)*));
                }
            };
        }
        let base = path.parent().map(Path::to_path_buf).unwrap_or_default();
        let features = raw.features.as_ref().map_or(5, |s| *s.get_ref());
        if let Some(s) = &raw.features {
            check!(*s.get_ref() >= 1, s, "`features` must be at least 1");
        }
        let train_size = raw.train_size.as_ref().map_or(500, |s| *s.get_ref());
        if let Some(s) = &raw.train_size {
            check!(*s.get_ref() >= 1, s, "`train_size` must be at least 1");
        }
        check!(!raw.demos.get_ref().is_empty(), raw.demos, "`demos` must list at least one count");
        check!(raw.demos.get_ref().iter().all(|&d| d >= 1), raw.demos, "every demo count must be at least 1");
        check!(!raw.states.get_ref().is_empty(), raw.states, "`states` must list at least one count");
        check!(raw.states.get_ref().iter().all(|&k| k >= 1), raw.states, "every state count must be at least 1");
        check!(!raw.test_tasks.get_ref().is_empty(), raw.test_tasks, "`test_tasks` must name at least one task file");
        let runs = raw.runs.as_ref().map_or(10, |s| *s.get_ref());
        if let Some(s) = &raw.runs {
            check!(*s.get_ref() >= 1, s, "`runs` must be at least 1");
        }
        let test_trajectories = raw.test_trajectories.as_ref().map_or(1, |s| *s.get_ref());
        if let Some(s) = &raw.test_trajectories {
            check!(*s.get_ref() >= 1, s, "`test_trajectories` must be at least 1");
        }
        let threshold = raw.threshold.as_ref().map_or(0.5, |s| *s.get_ref());
        if let Some(s) = &raw.threshold {
            check!((0.0..1.0).contains(s.get_ref()), s, "`threshold` must be in [0, 1)");
        }
        let decision = raw.decision.as_ref().map_or_else(|| "threshold".to_owned(), |s| s.get_ref().clone());
        if let Some(s) = &raw.decision {
            check!(
                decision == "threshold" || decision == "argmax",
                s,
                "`decision` must be \"threshold\" or \"argmax\""
            );
        }
        let compare_demos = raw.compare_demos.as_ref().map_or(raw.demos.get_ref()[0], |s| *s.get_ref());
        if let Some(s) = &raw.compare_demos {
            check!(raw.demos.get_ref().contains(s.get_ref()), s, "`compare_demos` must be one of `demos`");
        }
        let em = &raw.em;
        let init = em.init.as_ref().map_or_else(|| "random".to_owned(), |s| s.get_ref().clone());
        if let Some(s) = &em.init {
            check!(
                ["random", "data", "segmental"].contains(&init.as_str()),
                s,
                "`em.init` must be \"random\", \"data\" or \"segmental\""
            );
        }
        let tolerance = em.tolerance.as_ref().map_or(1e-4, |s| *s.get_ref());
        if let Some(s) = &em.tolerance {
            check!(s.get_ref().is_finite() && *s.get_ref() >= 0.0, s, "`em.tolerance` must be >= 0");
        }
        let restarts = em.restarts.as_ref().map_or(1, |s| *s.get_ref());
        if let Some(s) = &em.restarts {
            check!(*s.get_ref() >= 1, s, "`em.restarts` must be at least 1");
        }
        let emission_floor = em.emission_floor.as_ref().map_or(1e-3, |s| *s.get_ref());
        if let Some(s) = &em.emission_floor {
            check!((0.0..0.5).contains(s.get_ref()), s, "`em.emission_floor` must be in [0, 0.5)");
        }
        let mut pseudo = [0.0; 3];
        for (i, p) in [&em.emission_pseudocount, &em.transition_pseudocount, &em.start_pseudocount].iter().enumerate() {
            if let Some(s) = p {
                check!(s.get_ref().is_finite() && *s.get_ref() >= 0.0, s, "pseudocounts must be >= 0");
                pseudo[i] = *s.get_ref();
            }
        }
        let fallback = match &raw.labels.fallback {
            None => "marginal".to_owned(),
            Some(s) => match s.get_ref() {
                toml::Value::String(v) if v == "marginal" => v.clone(),
                toml::Value::Float(v) if (0.0..=1.0).contains(v) => v.to_string(),
                toml::Value::Integer(v) if (0..=1).contains(v) => v.to_string(),
                _ => bail!("{}: `labels.fallback` must be \"marginal\" or a probability", at(s.span())),
            },
        };
        if let Some(b) = &raw.labels.behaviours {
            let mut sorted = b.get_ref().clone();
            sorted.sort();
            sorted.dedup();
            check!(
                !b.get_ref().is_empty() && sorted.len() == b.get_ref().len(),
                b,
                "`labels.behaviours` must list at least one behaviour, each once"
            );
        }
        let behaviours_at = raw.labels.behaviours.as_ref().map_or_else(String::new, |b| at(b.span()).to_string());
        let adapt_iterations = raw.adapt.max_iterations.as_ref().map_or(100, |s| *s.get_ref());
        if let Some(s) = &raw.adapt.max_iterations {
            check!(*s.get_ref() >= 1, s, "`adapt.max_iterations` must be at least 1");
        }
        let family = match &raw.observation.features {
            None => "binary".to_owned(),
            Some(f) => {
                let checked = match spread_range(f.get_ref()) {
                    Some(Ok((a, b))) => obsgen::Features::gaussian_spreads(features, a, b, &mut obsgen::seed::rng(0)),
                    Some(Err(e)) => Err(obsgen::ObsError::BadFeatures(e)),
                    None => f.get_ref().parse::<obsgen::Features>(),
                };
                if let Err(e) = checked.and_then(|x| x.validate_for(features)) {
                    bail!("{}: `observation.features`: {e}", at(f.span()));
                }
                f.get_ref().clone()
            }
        };
        // One dropout's text (empty: none lost).
        let one_dropout = |v: &toml::Value| -> anyhow::Result<String> {
            let text = match v {
                toml::Value::String(v) => v.clone(),
                toml::Value::Float(v) => v.to_string(),
                toml::Value::Integer(v) => v.to_string(),
                _ => anyhow::bail!("must be a rate or \"R:P\", or a list of them"),
            };
            match text.parse::<obsgen::Dropout>() {
                Err(e) => Err(e.into()),
                Ok(x) if x.is_none() => Ok(String::new()),
                Ok(_) => Ok(text),
            }
        };
        let (dropout, dropout_sweep) = match &raw.observation.dropout {
            None => (String::new(), Vec::new()),
            Some(d) => {
                let located = |e: anyhow::Error| anyhow::anyhow!("{}: `observation.dropout`: {e}", at(d.span()));
                match d.get_ref() {
                    toml::Value::Array(list) => {
                        let sweep =
                            list.iter().map(&one_dropout).collect::<anyhow::Result<Vec<_>>>().map_err(located)?;
                        let mut seen = sweep.clone();
                        seen.sort();
                        seen.dedup();
                        check!(
                            !sweep.is_empty() && seen.len() == sweep.len(),
                            d,
                            "`observation.dropout` must list at least one dropout, each once"
                        );
                        (String::new(), sweep)
                    }
                    v => (one_dropout(v).map_err(located)?, Vec::new()),
                }
            }
        };
        let any_lost = !dropout.is_empty() || dropout_sweep.iter().any(|d| !d.is_empty());
        if (family != "binary" || any_lost) && raw.adapt.trajectories.unwrap_or(0) > 0 {
            bail!("`adapt.trajectories` adapts the paper's Bernoulli HMM: not with other observations than 0/1");
        }
        let duration = match &raw.observation.duration {
            None => DurationSetting::Fixed { frames: 1 },
            Some(d) => {
                let v = d.get_ref();
                let need = |x: Option<usize>, what: &str| -> anyhow::Result<usize> {
                    x.ok_or_else(|| anyhow::anyhow!("{}: a {} duration needs `{what}`", at(d.span()), v.kind))
                };
                let setting = match v.kind.as_str() {
                    "fixed" => DurationSetting::Fixed { frames: need(v.frames, "frames")? },
                    "uniform" => DurationSetting::Uniform { min: need(v.min, "min")?, max: need(v.max, "max")? },
                    "geometric" => DurationSetting::Geometric {
                        mean: v
                            .mean
                            .ok_or_else(|| anyhow::anyhow!("{}: a geometric duration needs `mean`", at(d.span())))?,
                    },
                    other => bail!(
                        "{}: `observation.duration.kind` is {other:?}; it must be \"fixed\", \"uniform\" or \"geometric\"",
                        at(d.span())
                    ),
                };
                let extra = match setting {
                    DurationSetting::Fixed { .. } => v.min.is_some() || v.max.is_some() || v.mean.is_some(),
                    DurationSetting::Uniform { .. } => v.frames.is_some() || v.mean.is_some(),
                    DurationSetting::Geometric { .. } => v.frames.is_some() || v.min.is_some() || v.max.is_some(),
                };
                check!(!extra, d, "a {} duration takes only its own fields", v.kind);
                if let Err(e) = setting.to_obsgen().validate() {
                    bail!("{}: {e}", at(d.span()));
                }
                setting
            }
        };
        let th = &raw.task_hmm;
        let choice = |v: &Option<Spanned<String>>, options: &[&str], what: &str| -> anyhow::Result<String> {
            match v {
                None => Ok(options[0].to_owned()),
                Some(s) if options.contains(&s.get_ref().as_str()) => Ok(s.get_ref().clone()),
                Some(s) => bail!(
                    "{}: `task_hmm.{what}` must be one of {}",
                    at(s.span()),
                    options.iter().map(|o| format!("{o:?}")).collect::<Vec<_>>().join(", ")
                ),
            }
        };
        if let Some(s) = &th.restarts {
            check!(*s.get_ref() >= 1, s, "`task_hmm.restarts` must be at least 1");
        }
        if let Some(s) = &th.max_iterations {
            check!(*s.get_ref() >= 1, s, "`task_hmm.max_iterations` must be at least 1");
        }
        if let Some(s) = &th.tolerance {
            check!(s.get_ref().is_finite() && *s.get_ref() >= 0.0, s, "`task_hmm.tolerance` must be >= 0");
        }
        if let Some(s) = &th.emission_floor {
            check!((0.0..0.5).contains(s.get_ref()), s, "`task_hmm.emission_floor` must be in [0, 0.5)");
        }
        let task_hmm = TaskHmmSettings {
            enabled: th.enabled.unwrap_or(true),
            restarts: th.restarts.as_ref().map_or(4, |s| *s.get_ref()),
            max_iterations: th.max_iterations.as_ref().map_or(200, |s| *s.get_ref()),
            tolerance: th.tolerance.as_ref().map_or(1e-7, |s| *s.get_ref()),
            emission_floor: th.emission_floor.as_ref().map_or(emission_floor, |s| *s.get_ref()),
            duration_states: match &th.duration_states {
                None => "auto".to_owned(),
                Some(v) => match v.get_ref() {
                    toml::Value::String(x) if x.parse::<task_hmm::Durations>().is_ok() => x.clone(),
                    toml::Value::Integer(n) if (0..=64).contains(n) => n.to_string(),
                    _ => bail!(
                        "{}: `task_hmm.duration_states` must be \"auto\", a number from 0 to 64 or \"phases:P\"",
                        at(v.span())
                    ),
                },
            },
            init: choice(&th.init, &["random", "data"], "init")?,
            init_frames: th.init_frames.unwrap_or(1).max(1),
            state_prior: match &th.state_prior {
                None => "auto".to_owned(),
                Some(v) => match v.get_ref() {
                    toml::Value::String(x) if x == "auto" => x.clone(),
                    toml::Value::Float(x) if x.is_finite() && *x >= 0.0 => x.to_string(),
                    toml::Value::Integer(x) if *x >= 0 => x.to_string(),
                    _ => bail!("{}: `task_hmm.state_prior` must be \"auto\" or a number >= 0", at(v.span())),
                },
            },
            pooling: choice(&th.pooling, &["auto", "per_leaf", "per_state"], "pooling")?,
            deviations: match &th.deviations {
                None => "false".to_owned(),
                Some(v) => match v.get_ref() {
                    toml::Value::Boolean(b) => b.to_string(),
                    toml::Value::String(x) if x == "compare" => x.clone(),
                    _ => bail!("{}: `task_hmm.deviations` must be true, false or \"compare\"", at(v.span())),
                },
            },
            rearrange: th.rearrange.unwrap_or(0),
            induce_tree: th.induce_tree.unwrap_or(0),
            tree: choice(&th.tree, &["given", "induced", "compare"], "tree")?,
        };
        let rd = &raw.deviations;
        let rates = |v: &Option<Spanned<Vec<f64>>>, what: &str| -> anyhow::Result<Vec<f64>> {
            match v {
                None => Ok(vec![0.0]),
                Some(s) => {
                    check!(!s.get_ref().is_empty(), s, "`deviations.{what}` must list at least one rate");
                    check!(
                        s.get_ref().iter().all(|r| (0.0..=1.0).contains(r)),
                        s,
                        "every rate of `deviations.{what}` must be in [0, 1]"
                    );
                    Ok(s.get_ref().clone())
                }
            }
        };
        let all_kinds: Vec<String> = obsgen::DeviationKind::ALL.iter().map(|k| k.name().to_owned()).collect();
        let kinds = match &rd.kinds {
            None => all_kinds,
            Some(s) => {
                let k = s.get_ref();
                let mut sorted = k.clone();
                sorted.sort();
                sorted.dedup();
                check!(
                    !k.is_empty()
                        && sorted.len() == k.len()
                        && k.iter().all(|x| obsgen::DeviationKind::from_name(x).is_some()),
                    s,
                    "`deviations.kinds` must list kinds of deviation, each once: {}",
                    all_kinds.join(", ")
                );
                k.clone()
            }
        };
        let adapt = match &rd.adapt {
            None => 0,
            Some(s) => {
                check!(
                    task_hmm.deviations != "false",
                    s,
                    "`deviations.adapt` adapts the robust task model: set `task_hmm.deviations` to true or \"compare\""
                );
                *s.get_ref()
            }
        };
        let deviations =
            DeviationSettings { train: rates(&rd.train, "train")?, test: rates(&rd.test, "test")?, kinds, adapt };
        let rp = &raw.paper;
        if let (Some(one), None) | (None, Some(one)) = (&rp.figure2_transfer, &rp.figure2_baseline) {
            bail!(
                "{}: Figure 2 is compared as a pair: give both `paper.figure2_transfer` and `paper.figure2_baseline`",
                at(one.span())
            );
        }
        let name = raw.name.clone().unwrap_or_else(|| {
            path.file_stem().map_or_else(|| "experiment".to_owned(), |s| s.to_string_lossy().into_owned())
        });
        let results = raw.results.as_ref().map_or_else(|| PathBuf::from("results").join(&name), PathBuf::from);
        let horizon = match &raw.horizon {
            None => None,
            Some(h) => {
                let v = h.get_ref();
                let ok = |x: f64| x.is_finite() && x > 0.0;
                check!(ok(v.seconds) && ok(v.frame_rate), h, "`horizon.seconds` and `horizon.frame_rate` must be > 0");
                check!(raw.delay.is_none(), h, "give either `delay` (frames) or `[horizon]` (seconds), not both");
                let frames = (v.seconds * v.frame_rate).round().max(1.0) as usize;
                Some(HorizonSettings { seconds: v.seconds, frame_rate: v.frame_rate, frames })
            }
        };
        Ok(Self {
            name,
            config_file: path.to_path_buf(),
            train_task: base.join(raw.train_task.get_ref()),
            test_tasks: raw.test_tasks.get_ref().iter().map(|t| base.join(t)).collect(),
            features,
            train_size,
            demos: raw.demos.get_ref().clone(),
            states: raw.states.get_ref().clone(),
            runs,
            test_trajectories,
            delay: raw.delay.unwrap_or(1),
            threshold,
            decision,
            seed: raw.seed.unwrap_or(0),
            results,
            compare_demos,
            em: EmSettings {
                max_iterations: raw.em.max_iterations.unwrap_or(100),
                init,
                init_frames: raw.em.init_frames.unwrap_or(1).max(1),
                tolerance,
                restarts,
                emission_floor,
                emission_pseudocount: pseudo[0],
                transition_pseudocount: pseudo[1],
                start_pseudocount: pseudo[2],
            },
            fallback,
            behaviours: raw.labels.behaviours.as_ref().map(|b| b.get_ref().clone()),
            behaviours_at,
            adapt: AdaptSettings {
                trajectories: raw.adapt.trajectories.unwrap_or(0),
                max_iterations: adapt_iterations,
            },
            observation: ObservationSettings {
                start_row: raw.observation.start_row.unwrap_or(true),
                duration,
                features: family,
                dropout,
                dropout_sweep,
            },
            task_hmm,
            deviations,
            paper: PaperSettings {
                figure1: raw.paper.figure1.as_ref().map(|s| s.get_ref().clone()),
                figure2_transfer: raw.paper.figure2_transfer.as_ref().map(|s| s.get_ref().clone()),
                figure2_baseline: raw.paper.figure2_baseline.as_ref().map(|s| s.get_ref().clone()),
            },
            horizon,
        })
    }

    /// The experiments of a sweep (`observation.dropout` a list): this
    /// config once per dropout, named `NAME/LABEL` with results in
    /// `RESULTS/LABEL` (`LABEL`: the dropout text, `:` as `_`; `0` for
    /// none); empty without a sweep.
    pub(crate) fn sweep(&self) -> Vec<(String, Config)> {
        self.observation
            .dropout_sweep
            .iter()
            .map(|d| {
                let label = if d.is_empty() { "0".to_owned() } else { d.replace(':', "_") };
                let mut c = self.clone();
                c.observation.dropout = d.clone();
                c.observation.dropout_sweep = Vec::new();
                c.name = format!("{}/{label}", self.name);
                c.results = self.results.join(&label);
                (label, c)
            })
            .collect()
    }

    /// How trajectories of run `run` of people deviating at total rate
    /// `rate` are observed, for obsgen and the floor.
    pub(crate) fn obs(&self, run: usize, rate: f64) -> obsgen::ObsConfig {
        let dropout = if self.observation.dropout.is_empty() { "0" } else { &self.observation.dropout };
        obsgen::ObsConfig::new(self.features)
            .with_start_row(self.observation.start_row)
            .with_duration(self.observation.duration.to_obsgen())
            .with_deviations(self.deviations.at(rate))
            .with_features(self.family(run))
            .with_dropout(dropout.parse().expect("checked when the config was read"))
    }

    /// The features' family in run `run`: as written, or with
    /// `gaussian:MIN..MAX` Gaussian features whose spreads the run draws,
    /// one per feature (`obsgen::Features::gaussian_spreads`, from the run's
    /// seed path `[8]`).
    pub(crate) fn family(&self, run: usize) -> obsgen::Features {
        match spread_range(&self.observation.features) {
            Some(Ok((a, b))) => {
                let rs = obsgen::seed::derive(self.seed, &[run as u64]);
                obsgen::Features::gaussian_spreads(
                    self.features,
                    a,
                    b,
                    &mut obsgen::seed::rng(obsgen::seed::derive(rs, &[8])),
                )
                .expect("checked when the config was read")
            }
            _ => self.observation.features.parse().expect("checked when the config was read"),
        }
    }

    /// Whether frames are 0/1 with nothing lost (the paper's observations).
    pub(crate) fn binary_frames(&self) -> bool {
        self.obs(0, 0.0).is_binary()
    }

    /// What a score counts, for tables and figures.
    pub(crate) fn error_unit(&self) -> &'static str {
        if self.horizon.is_some() {
            "errors per leaf step, summed per test trajectory"
        } else {
            "errors per test trajectory"
        }
    }

    /// A fingerprint of everything that changes results (not the results
    /// folder): cached cells from another configuration are not reused.
    pub(crate) fn fingerprint(&self) -> u64 {
        let mut c = self.clone();
        c.results = PathBuf::new();
        c.config_file = PathBuf::new();
        c.name = String::new();
        // What the outputs are compared with changes no result.
        c.paper = PaperSettings::default();
        crate::files::fnv1a(serde_json::to_string(&c).expect("serialises").as_bytes())
    }
}
