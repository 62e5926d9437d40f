"""Type stubs of the ``supportive`` package (the bindings are in Rust)."""

import os
from collections.abc import Sequence
from typing import Optional, Union

import numpy as np
import numpy.typing as npt

__version__: str

ArrayLike = npt.ArrayLike
Frames = Union[int, tuple[int, int], None]
Path = Union[str, os.PathLike[str]]
Deviations = Union[float, dict[str, float], None]

class ConvergenceMonitor:
    """hmmlearn's monitor: the log-likelihood of each EM iteration (of the
    model before its M-step), how many ran, whether EM converged."""

    history: list[float]
    iter: int
    converged: bool
    tol: float
    n_iter: int

class BernoulliHMM:
    """A hidden Markov model with conditionally independent Bernoulli
    emissions, with hmmlearn's conventions.

    ``X`` holds every frame of every sequence, concatenated (``n_frames x
    n_features``, values 0 or 1, any numeric or bool dtype); ``lengths`` the
    sequence lengths (``None``: one sequence). Bad input raises ``ValueError``
    naming the problem; parameters read before a fit raise
    ``AttributeError``.

    :param n_components: hidden states.
    :param n_iter: most EM iterations.
    :param tol: EM stops when the log-likelihood gains less than this.
    :param init: ``"random"`` (Dirichlet rows, uniform emissions) or
        ``"segmental"`` (a flat start over equal time segments, for sequences
        aligned in time).
    :param n_restarts: EM runs from different starts; the best wins.
    :param emission_floor: emissions are kept in ``[floor, 1 - floor]``.
    :param random_state: seed of the initialisation (``None``: random).
    :param n_jobs: threads of the E-step (``-1``: all).
    :param params: parameters EM updates: ``s`` start, ``t`` transitions,
        ``e`` emissions.
    :param init_params: parameters initialised by ``fit``; the others must
        be set beforehand (``init_params=""`` starts from exactly the values
        set).
    """

    n_components: int
    n_iter: int
    tol: float
    init: str
    n_restarts: int
    emission_floor: float
    random_state: Optional[int]
    n_jobs: int
    params: str
    init_params: str
    startprob_: np.ndarray
    """Start probabilities, ``(n_components,)``."""
    transmat_: np.ndarray
    """Transition probabilities, ``(n_components, n_components)``."""
    emissionprob_: np.ndarray
    """P(feature = 1 | state), ``(n_components, n_features)``."""
    @property
    def n_features(self) -> int: ...
    @property
    def monitor_(self) -> ConvergenceMonitor: ...
    def __init__(
        self,
        n_components: int = 1,
        n_iter: int = 100,
        tol: float = 1e-4,
        init: str = "random",
        n_restarts: int = 1,
        emission_floor: float = 1e-3,
        random_state: Optional[int] = None,
        n_jobs: int = 1,
        params: str = "ste",
        init_params: str = "ste",
    ) -> None: ...
    def fit(self, X: ArrayLike, lengths: Optional[ArrayLike] = None) -> "BernoulliHMM":
        """Baum-Welch on the sequences; returns ``self``. Releases the GIL."""
    def score(self, X: ArrayLike, lengths: Optional[ArrayLike] = None) -> float:
        """The total log-likelihood of the sequences."""
    def score_samples(self, X: ArrayLike, lengths: Optional[ArrayLike] = None) -> tuple[float, np.ndarray]:
        """``(log-likelihood, posteriors)``; posteriors ``(n_frames, n_components)``."""
    def predict(self, X: ArrayLike, lengths: Optional[ArrayLike] = None) -> np.ndarray:
        """The Viterbi state of every frame, ``(n_frames,)``."""
    def predict_proba(self, X: ArrayLike, lengths: Optional[ArrayLike] = None) -> np.ndarray:
        """The smoothed state probabilities, ``(n_frames, n_components)``."""
    def decode(
        self, X: ArrayLike, lengths: Optional[ArrayLike] = None, algorithm: str = "viterbi"
    ) -> tuple[float, np.ndarray]:
        """``(log-probability, states)`` by ``"viterbi"`` (the joint
        log-probability of the paths) or ``"map"`` (the state of largest
        posterior at each frame, and the sum of the logarithms of those
        posteriors; hmmlearn 0.3.3 sums the posteriors themselves)."""
    def sample(self, n_samples: int = 1, random_state: Optional[int] = None) -> tuple[np.ndarray, np.ndarray]:
        """``(X, states)``: one sequence of ``n_samples`` frames."""
    def save(self, path: Path) -> None:
        """Writes the JSON model file of the ``supportive`` command."""
    @staticmethod
    def load(path: Path) -> "BernoulliHMM":
        """Reads a model file (from ``save`` or ``supportive fit``)."""

class _FamilyHMM:
    """What GaussianHMM, CategoricalHMM and PoissonHMM share (hmmlearn's
    methods; scikit-learn's ``get_params`` / ``set_params``). ``X`` may hold
    NaN where a value is missing: it is marginalised exactly."""

    startprob_: np.ndarray
    transmat_: np.ndarray
    monitor_: ConvergenceMonitor
    def get_params(self, deep: bool = True) -> dict[str, object]: ...
    def set_params(self, **params: object) -> "_FamilyHMM": ...
    def fit(self, X: ArrayLike, lengths: Optional[ArrayLike] = None) -> "_FamilyHMM":
        """Baum-Welch with hmmlearn's stopping rule; returns ``self``."""
    def score(self, X: ArrayLike, lengths: Optional[ArrayLike] = None) -> float: ...
    def score_samples(self, X: ArrayLike, lengths: Optional[ArrayLike] = None) -> tuple[float, np.ndarray]: ...
    def predict(self, X: ArrayLike, lengths: Optional[ArrayLike] = None) -> np.ndarray: ...
    def predict_proba(self, X: ArrayLike, lengths: Optional[ArrayLike] = None) -> np.ndarray: ...
    def decode(
        self, X: ArrayLike, lengths: Optional[ArrayLike] = None, algorithm: Optional[str] = None
    ) -> tuple[float, np.ndarray]: ...
    def sample(self, n_samples: int = 1, random_state: Optional[int] = None) -> tuple[np.ndarray, np.ndarray]: ...
    def save(self, path: Path) -> None:
        """Writes hmm-core's versioned model file (JSON, atomically)."""
    @staticmethod
    def load(path: Path) -> "_FamilyHMM":
        """Reads a model file: a GaussianHMM, CategoricalHMM or PoissonHMM."""

class GaussianHMM(_FamilyHMM):
    """hmmlearn's GaussianHMM on hmm-core's engine, with missing values.
    ``covars_`` returns ``(n_components, n_features, n_features)`` for every
    type and accepts the type's shape."""

    means_: np.ndarray
    covars_: np.ndarray
    @property
    def n_features(self) -> int: ...
    def __init__(
        self,
        n_components: int = 1,
        covariance_type: str = "diag",
        min_covar: float = 1e-3,
        startprob_prior: Union[float, ArrayLike] = 1.0,
        transmat_prior: Union[float, ArrayLike] = 1.0,
        means_prior: float = 0,
        means_weight: float = 0,
        covars_prior: float = 1e-2,
        covars_weight: float = 1,
        algorithm: str = "viterbi",
        random_state: Optional[int] = None,
        n_iter: int = 10,
        tol: float = 1e-2,
        verbose: bool = False,
        params: str = "stmc",
        init_params: str = "stmc",
        implementation: str = "log",
        n_jobs: int = 1,
    ) -> None: ...

class CategoricalHMM(_FamilyHMM):
    """hmmlearn's CategoricalHMM for any number of features; with several,
    ``emissionprob_`` is a list of ``(n_components, n_symbols)`` arrays and
    ``n_features`` the list of symbol counts."""

    emissionprob_: Union[np.ndarray, list[np.ndarray]]
    n_features: Union[int, list[int], None]
    def __init__(
        self,
        n_components: int = 1,
        startprob_prior: Union[float, ArrayLike] = 1.0,
        transmat_prior: Union[float, ArrayLike] = 1.0,
        *,
        emissionprob_prior: float = 1.0,
        n_features: Union[int, Sequence[int], None] = None,
        algorithm: str = "viterbi",
        random_state: Optional[int] = None,
        n_iter: int = 10,
        tol: float = 1e-2,
        verbose: bool = False,
        params: str = "ste",
        init_params: str = "ste",
        implementation: str = "log",
        n_jobs: int = 1,
    ) -> None: ...

class PoissonHMM(_FamilyHMM):
    """hmmlearn's PoissonHMM (``lambdas_``), with missing values."""

    lambdas_: np.ndarray
    @property
    def n_features(self) -> int: ...
    def __init__(
        self,
        n_components: int = 1,
        startprob_prior: Union[float, ArrayLike] = 1.0,
        transmat_prior: Union[float, ArrayLike] = 1.0,
        lambdas_prior: float = 0.0,
        lambdas_weight: float = 0.0,
        algorithm: str = "viterbi",
        random_state: Optional[int] = None,
        n_iter: int = 10,
        tol: float = 1e-2,
        verbose: bool = False,
        params: str = "stl",
        init_params: str = "stl",
        implementation: str = "log",
        n_jobs: int = 1,
    ) -> None: ...

class OnlinePredictor:
    """Frame-by-frame prediction for a robot's callback."""

    @property
    def steps(self) -> int: ...
    def update(self, frame: ArrayLike) -> dict[str, float]:
        """Consumes one frame (``n_features`` values, 0 or 1); returns
        ``{behaviour: probability}`` for ``delay`` frames ahead."""
    def reset(self) -> None:
        """Starts a new sequence."""

class BehaviourModel:
    """``P(behaviour | state)`` estimated from a few labeled demos (the
    paper's estimator), over the HMM it was fitted with."""

    @property
    def behaviours(self) -> list[str]: ...
    @property
    def table(self) -> np.ndarray:
        """``P(behaviour | state)``, ``(n_components, n_behaviours)``."""
    @property
    def unvisited_states(self) -> list[int]: ...
    @staticmethod
    def fit(
        hmm: Union[BernoulliHMM, _FamilyHMM],
        X: ArrayLike,
        lengths: Optional[ArrayLike],
        Y: ArrayLike,
        behaviours: Sequence[str],
        fallback: Optional[float] = None,
    ) -> "BehaviourModel":
        """``Y``: one label row per frame, ``(n_frames, len(behaviours))``. A
        state no demo visits takes each behaviour's frequency in the demos
        (or ``fallback``)."""
    def predict_proba(self, X: ArrayLike, lengths: Optional[ArrayLike] = None, delay: int = 1) -> np.ndarray:
        """``P(behaviour at frame t | frames up to t - delay)``, aligned with
        ``X`` (NaN in the first ``delay`` rows of each sequence)."""
    def predict_within(self, X: ArrayLike, lengths: Optional[ArrayLike] = None, horizon: int = 1) -> np.ndarray:
        """``P(behaviour due at one of frames t + 1 ..= t + horizon | frames
        up to t)``, aligned with ``X`` (NaN in the last row of each sequence)."""
    def decide(
        self, X: ArrayLike, lengths: Optional[ArrayLike] = None, delay: int = 1, threshold: float = 0.5
    ) -> np.ndarray:
        """Which behaviours to offer at every frame (``predict_proba`` above ``threshold``)."""
    def online(self, delay: int = 1) -> OnlinePredictor: ...
    def save(self, path: Path) -> None: ...
    @staticmethod
    def load(path: Path, hmm: Union[BernoulliHMM, _FamilyHMM]) -> "BehaviourModel": ...

def decide(probabilities: ArrayLike, threshold: float = 0.5) -> np.ndarray:
    """Which behaviours to offer: probability above ``threshold`` (NaN: no)."""

def count_errors(offers: ArrayLike, labels: ArrayLike, weights: Optional[ArrayLike] = None) -> Union[int, float]:
    """False positives plus false negatives; with ``weights`` (one per row,
    as ``per_step_weights`` gives), each row's errors weighted (a float)."""

def per_step_weights(steps: ArrayLike, lengths: Optional[ArrayLike] = None) -> np.ndarray:
    """Each frame's weight in an error count per leaf step: one over the
    frames of its step (``steps`` as ``simulate(..., steps=True)`` gives; a
    run of equal values within a sequence is one step)."""

def due_within(Y: ArrayLike, lengths: Optional[ArrayLike] = None, horizon: int = 1) -> np.ndarray:
    """The truth of ``predict_within``: row ``t`` of each sequence, the
    behaviours due at one of its frames ``t + 1 ..= t + horizon`` (``False``
    in its last row)."""

class Task:
    """A hierarchical task model (sequential, parallel, alternative nodes over leaves)."""

    @property
    def name(self) -> str: ...
    @property
    def leaves(self) -> list[str]: ...
    @property
    def behaviours(self) -> list[str]:
        """Every behaviour named by a leaf or a rule, sorted: the label columns of ``simulate``."""
    @property
    def trajectory_count(self) -> int: ...
    @property
    def symmetries(self) -> list[list[tuple[str, str]]]:
        """Exchanges of interchangeable leaves."""
    @staticmethod
    def load(path: Path) -> "Task":
        """Loads a task file and its includes; errors name file, line and column."""
    @staticmethod
    def from_toml(text: str, origin: str = "<string>") -> "Task": ...
    @staticmethod
    def induce_sequences(
        trajectories: Sequence[Sequence[str]], name: str = "induced", path: Optional[Path] = None, noise: float = 0.0
    ) -> "Task":
        """A task induced from trajectories of leaf names (exact when they
        show every order the tree allows between siblings); with ``path``, its
        task file is written there."""
    @staticmethod
    def induce(
        X: ArrayLike,
        lengths: Optional[ArrayLike] = None,
        *,
        n_leaves: Union[int, tuple[int, int]],
        name: str = "induced",
        n_restarts: int = 4,
        random_state: int = 0,
        n_iter: int = 200,
        emission: str = "bernoulli",
        max_rounds: int = 6,
        n_jobs: int = 1,
    ) -> tuple["Task", "TaskHMM"]:
        """The task (leaves ``leaf_1`` ... and tree) learned from unlabeled
        frames alone, given how many leaves a trajectory has: a fit on every
        order of the leaves, then rounds of the tree built over the leaves
        learned and a fit on it while the likelihood rises. ``n_leaves`` a
        pair ``(lo, hi)``: the count of the highest Bayesian information
        criterion among them. Returns the task and the strict model fitted on
        it (no behaviours yet; ``TaskHMM.fit(task, X, lengths)`` fits the
        robust one on the task found)."""
    def probability(self, leaves: Sequence[str]) -> float: ...
    def sample(self, random_state: Optional[int] = None) -> list[str]: ...

def signatures(task: Task, features: int = 5, seed: int = 0) -> dict[str, np.ndarray]:
    """The leaf signatures that ``simulate`` draws from ``seed``."""

def simulate(
    task: Task,
    n: int,
    features: int = 5,
    seed: int = 0,
    frames: Frames = None,
    start_row: bool = True,
    signatures: Optional[dict[str, ArrayLike]] = None,
    deviations: Deviations = None,
    truth: bool = False,
    steps: bool = False,
    observation: str = "binary",
    dropout: Union[float, tuple[float, float], None] = None,
) -> tuple[np.ndarray, ...]:
    """``(X, lengths, Y)``: ``n`` trajectories as ``supportive simulate``
    writes them; ``Y`` has one column per ``task.behaviours``.
    ``observation="gaussian:SD"``: real features, each leaf's signature plus
    normal noise of standard deviation SD; ``observation="poisson:C"``: counts
    with mean C times each leaf's signature; ``observation="categorical:S:A"``:
    symbols 0 to S - 1, each leaf's (the symbol of its signature entry) seen
    with probability A; blocks of consecutive features of these families,
    ``"FAMILY*COUNT"`` joined by ``,`` (``"binary*2,gaussian:0.5*3"``, the
    counts adding up to ``features``); ``dropout``: features lost, a rate
    or ``(rate, persistence)``; with either, ``X`` is float64 with NaN for
    lost values. ``frames``: a
    number of frames per leaf, or ``(min, max)``. ``signatures``: use these
    instead of the ones ``seed`` draws (fresh data of the same leaves).
    ``deviations``: people who deviate, a rate per step shared by the five
    kinds or ``{"pause": r, "repeat": r, "skip": r, "foreign": r, "swap": r}``
    (docs/FORMATS.md). ``truth=True`` adds a fourth array, what each frame
    shows: ``"start"``, ``"step"``, ``"swap"``, ``"repeat"``, ``"pause"``,
    ``"foreign"``. ``steps=True`` adds one more: the leaf step whose labels
    each frame carries (-1 for the start row, pauses and foreign actions),
    for errors per leaf step (``per_step_weights``)."""

class BayesFloor:
    """The exact predictor that knows the task, the signatures and the durations
    (and the features' spread or accuracy, ``observation="gaussian:SD"`` or
    ``"categorical:S:A"``); NaN in
    ``X`` (lost features) is marginalised."""

    def __init__(
        self,
        task: Task,
        signatures: dict[str, ArrayLike],
        behaviours: Optional[Sequence[str]] = None,
        frames: Frames = None,
        start_row: bool = True,
        deviations: Deviations = None,
        observation: str = "binary",
    ) -> None: ...
    def predict_proba(self, X: ArrayLike, lengths: Optional[ArrayLike] = None, delay: int = 1) -> np.ndarray: ...
    def predict_within(self, X: ArrayLike, lengths: Optional[ArrayLike] = None, horizon: int = 1) -> np.ndarray:
        """``P(behaviour due at one of frames t + 1 ..= t + horizon | frames
        up to t)``, aligned with ``X`` (NaN in the last row of each sequence)."""

class TaskOnlinePredictor:
    """Frame-by-frame prediction of a task-structured model."""

    @property
    def steps(self) -> int: ...
    def update(self, frame: ArrayLike) -> dict[str, float]: ...
    def reset(self) -> None: ...
    def deviation(self) -> Optional[tuple[float, str]]:
        """After a frame: the probability that it is off the task tree and
        the most probable kind (robust models only)."""

class TaskHMM:
    """The task-structured HMM: states from a task, one signature and
    duration learned per leaf, behaviours per leaf (and per state of the
    demos' task); ``on(other_task)`` lays the same leaves out on any other
    arrangement of them."""

    @property
    def task(self) -> str: ...
    @property
    def n_states(self) -> int: ...
    @property
    def signatures(self) -> dict[str, np.ndarray]:
        """``{leaf: signature}``: P(feature = 1) (``emission == "bernoulli"``)
        or each feature's mean (``"gaussian"``)."""
    @property
    def emission(self) -> str:
        """``"bernoulli"``, ``"gaussian"``, ``"categorical"``, ``"poisson"`` or
        ``"mixed"`` (``blocks``)."""
    @property
    def symbols(self) -> Optional[list[int]]:
        """Each categorical feature's number of symbols (``None`` without any)."""
    @property
    def blocks(self) -> Optional[list[tuple[str, int]]]:
        """``[(family, features)]`` of mixed signatures (``None`` for one family)."""
    @property
    def variances(self) -> Optional[dict[str, np.ndarray]]:
        """``{leaf: variances}`` of the Gaussian features (``None`` without any)."""
    @property
    def durations(self) -> dict[str, np.ndarray]:
        """``{leaf: stay}``: P(another frame after the c-th), per frame count
        (``duration_kind == "counts"``), or P(the phase goes on), per phase
        (``"phases"``)."""
    @property
    def duration_kind(self) -> str:
        """``"counts"`` or ``"phases"``."""
    @property
    def mean_frames(self) -> dict[str, float]:
        """``{leaf: mean number of frames}`` of the learned durations."""
    @property
    def behaviours(self) -> Optional[list[str]]: ...
    @staticmethod
    def fit(
        task: Task,
        X: ArrayLike,
        lengths: Optional[ArrayLike] = None,
        start_row: bool = True,
        duration_states: Union[int, str, None] = None,
        n_restarts: int = 4,
        random_state: int = 0,
        n_iter: int = 200,
        tol: float = 1e-7,
        emission_floor: float = 1e-3,
        n_jobs: int = 1,
        deviations: bool = True,
        emission: str = "bernoulli",
        ending: str = "task",
    ) -> "TaskHMM":
        """EM on unlabeled frames (``duration_states=None`` or ``"auto"``: chosen
        from the data; a number of duration states per leaf, 0 for one frame
        per leaf; ``"phases:P"``: P phases per leaf, for long leaves).
        ``deviations=True`` (the default): the robust model, with states for
        pauses, repeats, foreign actions, skipped and swapped steps, their
        rates learned by EM (near 0 on clean recordings, where it predicts as
        the strict model); ``deviations=False``: the strict model, whose paths
        are exactly the trajectories the task allows (a fortieth of the cost
        per EM iteration). With ``ending="task"`` (the default, as predictions
        read recordings) every recording is read as one whole task (as
        simulated ones are: each kind's rate is then learned near the truth),
        with ``"open"`` it may stop before the task is over or go on after it.
        ``emission="gaussian"``: continuous features, a mean and a variance per
        leaf and feature (the robust model too: a Gaussian pause row, the
        data's marginal as the foreign row). ``emission="categorical"``:
        symbols ``0, 1, ...`` (each feature's count from the data), each
        leaf's distribution over each feature's symbols (the robust model
        too: a categorical pause row, a uniform foreign row).
        ``emission="poisson"``: counts, a rate per leaf and feature (the
        robust model too: a Poisson pause row, the data's mean count as the
        foreign row). Blocks of consecutive features of these families,
        ``"FAMILY*N"`` joined by commas (``emission="binary*2,gaussian*3"``;
        one block may leave out its count and take the features left):
        mixed signatures, each block as its family alone (the robust model
        too). NaN in ``X`` is a lost value, marginalised by every method."""
    @property
    def deviations(self) -> Optional[dict[str, float]]:
        """The learned rates per step (``None`` for the strict model)."""
    def label(
        self,
        X: ArrayLike,
        lengths: Optional[ArrayLike],
        Y: ArrayLike,
        behaviours: Sequence[str],
        state_prior: Optional[float] = None,
    ) -> "TaskHMM":
        """A copy with behaviours estimated from labeled demos of this task."""
    def on(self, task: Task) -> "TaskHMM":
        """The same leaves on another task (transfer); warns on broken symmetries."""
    def rearrange(
        self,
        start: Task,
        X: ArrayLike,
        lengths: Optional[ArrayLike] = None,
        name: str = "rearranged",
        max_moves: int = 20,
    ) -> tuple[Task, list[str]]:
        """The task a new arrangement of these leaves follows, from unlabeled
        frames of it (transfer without its task file): ``start``'s tree
        rearranged one move at a time while the frames grow more probable.
        Returns the task and the moves taken; ``on(task)`` lays the leaves
        out on it."""
    def induce_tree(
        self,
        X: ArrayLike,
        lengths: Optional[ArrayLike] = None,
        name: str = "induced",
        max_moves: int = 40,
    ) -> tuple[Task, list[str]]:
        """The task a new arrangement of these leaves follows, from unlabeled
        frames of it, with no tree to start from: built up from every order of
        the leaves (blocks first, then their order) while the frames grow more
        probable; Sequential and Parallel nodes. Returns the task and the
        moves taken; ``on(task)`` lays the leaves out on it."""
    def adapt(
        self,
        task: Task,
        X: ArrayLike,
        lengths: Optional[ArrayLike] = None,
        n_iter: int = 100,
        tol: float = 1e-7,
        emission_floor: float = 1e-3,
        n_jobs: int = 1,
    ) -> "TaskHMM":
        """A robust model adapted to another person doing the same task (its own
        ``task``): deviation rates, pause signature and durations re-fitted on
        their unlabeled frames; signatures and behaviours kept."""
    def score(self, X: ArrayLike, lengths: Optional[ArrayLike] = None) -> float: ...
    def decode(self, X: ArrayLike, lengths: Optional[ArrayLike] = None, kinds: bool = False) -> list:
        """The leaf of every frame (``None``: the start row, a pause, a foreign
        action, after the task); with ``kinds=True``, ``(kind, leaf, skipped)``
        per frame: ``"start"``, ``"step"``, ``"repeat"``, ``"pause"``,
        ``"foreign"``, ``"swap"`` or ``"end"``, the leaf, the leaves skipped just before."""
    def finished(self, X: ArrayLike, lengths: Optional[ArrayLike] = None) -> list:
        """Whether each sequence's most probable path ends with the task done
        (``False``: explained only as unfinished; a task induced from frames
        shows so where people choose between steps)."""
    def predict_proba(
        self,
        X: ArrayLike,
        lengths: Optional[ArrayLike] = None,
        delay: int = 1,
        pooling: str = "auto",
        ending: str = "task",
    ) -> np.ndarray:
        """``P(behaviour at frame t | frames up to t - delay)``. ``ending``
        (models with deviation states): ``"task"``, a recording ends when the
        task does (each frame predicted is one of the task, as simulated
        recordings and the Bayes floor read them); ``"open"``, it may go on
        after the task (frames due nothing)."""
    def predict_within(
        self,
        X: ArrayLike,
        lengths: Optional[ArrayLike] = None,
        horizon: int = 1,
        pooling: str = "auto",
        ending: str = "task",
    ) -> np.ndarray:
        """``P(behaviour due at one of frames t + 1 ..= t + horizon | frames
        up to t)``, aligned with ``X`` (NaN in the last row of each sequence)."""
    def decide(
        self,
        X: ArrayLike,
        lengths: Optional[ArrayLike] = None,
        delay: int = 1,
        threshold: float = 0.5,
        pooling: str = "auto",
        ending: str = "task",
    ) -> np.ndarray: ...
    def online(self, delay: int = 1, pooling: str = "auto", ending: str = "task") -> TaskOnlinePredictor: ...
    def save(self, path: Path) -> None:
        """Writes the learned-leaves file of the ``supportive`` command."""
    @staticmethod
    def load(path: Path, task: Task) -> "TaskHMM": ...
