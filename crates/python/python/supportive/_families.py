"""hmmlearn's GaussianHMM, CategoricalHMM and PoissonHMM on hmm-core's engine,
with missing values (NaN in ``X``) marginalised exactly.

The hyperparameters are plain attributes set by ``__init__``, as in
scikit-learn estimators (``get_params``, ``set_params`` and
``sklearn.base.clone`` work); the fitted parameters are numpy arrays
(``startprob_``, ``transmat_``, and the family's); every computation builds
a validated Rust model from them and runs without the GIL.
"""

import inspect
import os

import numpy as np

from ._supportive import ConvergenceMonitor, _FamilyModel

_COVARIANCE_TYPES = ("spherical", "diag", "full", "tied")


def _seed(random_state):
    """An integer seed from an int, a numpy RandomState or Generator, or None."""
    if random_state is None:
        return int.from_bytes(os.urandom(8), "little")
    if isinstance(random_state, (int, np.integer)):
        if random_state < 0:
            raise ValueError(f"random_state = {random_state} must be >= 0")
        return int(random_state)
    if isinstance(random_state, np.random.RandomState):
        return int(random_state.randint(0, 2**63 - 1, dtype=np.int64))
    if isinstance(random_state, np.random.Generator):
        return int(random_state.integers(0, 2**63 - 1))
    raise ValueError(f"random_state = {random_state!r}; expected None, an int, a RandomState or a Generator")


def _dirichlet(name, value, shape):
    """hmmlearn's Dirichlet prior: one number, or an array that broadcasts to
    ``shape`` (as numpy broadcasts it in hmmlearn's M-step), flattened."""
    a = np.asarray(value, dtype=float)
    try:
        b = np.broadcast_to(a, shape)
    except ValueError:
        raise ValueError(f"{name} has shape {a.shape}; it must be one number or broadcast to {shape}") from None
    if not np.all(np.isfinite(b)):
        raise ValueError(f"{name} must be finite")
    return [float(x) for x in b.ravel()]


def _scalar(name, value):
    """A prior given as one number (array priors per state are not supported)."""
    a = np.asarray(value, dtype=float)
    if a.size != 1:
        raise ValueError(f"{name} must be one number (priors per state or feature are not supported), got shape {a.shape}")
    return float(a.reshape(()))


class _FamilyHMM:
    """What the three classes share: parameters, inference, EM."""

    _family = ""
    _letters = ""

    # scikit-learn's estimator conventions -------------------------------
    @classmethod
    def _param_names(cls):
        sig = inspect.signature(cls.__init__)
        return sorted(p.name for p in sig.parameters.values() if p.name != "self" and p.kind != p.VAR_KEYWORD)

    def get_params(self, deep=True):
        """The constructor's arguments, as scikit-learn defines them."""
        return {name: getattr(self, name) for name in self._param_names()}

    def set_params(self, **params):
        """Sets constructor arguments; returns ``self``."""
        valid = set(self._param_names())
        for name, value in params.items():
            if name not in valid:
                raise ValueError(f"invalid parameter {name!r} for {type(self).__name__}; valid: {sorted(valid)}")
            setattr(self, name, value)
        return self

    def __repr__(self):
        args = ", ".join(f"{k}={v!r}" for k, v in self.get_params().items())
        return f"{type(self).__name__}({args})"

    # parameters -------------------------------------------------------------
    def _check_options(self):
        if not isinstance(self.n_components, (int, np.integer)) or self.n_components < 1:
            raise ValueError(f"n_components = {self.n_components!r} must be an int >= 1")
        for name in ("params", "init_params"):
            v = getattr(self, name)
            bad = [c for c in v if c not in self._letters]
            if bad:
                raise ValueError(f"{name} = {v!r} has {bad[0]!r}; letters are {', '.join(self._letters)}")
        if self.algorithm not in ("viterbi", "map"):
            raise ValueError(f"algorithm = {self.algorithm!r}; expected 'viterbi' or 'map'")
        if self.implementation not in ("log", "scaling"):
            raise ValueError(f"implementation = {self.implementation!r}; expected 'log' or 'scaling'")

    def _dirichlet_priors(self):
        k = self.n_components
        return (_dirichlet("startprob_prior", self.startprob_prior, (k,)),
                _dirichlet("transmat_prior", self.transmat_prior, (k, k)))

    def _model(self):
        for name in ("startprob_", "transmat_") + self._emission_attributes:
            if not hasattr(self, name):
                raise AttributeError(f"{name} is not set: fit the model first, or set it")
        return self._build(self.startprob_, self.transmat_)

    def _set_model(self, m):
        self.startprob_ = m.startprob()
        self.transmat_ = m.transmat()
        self._read_emission(m)

    def _initial(self, X, lengths, seed):
        """The starting model: what ``init_params`` names (or is not set) from
        hmm-core's data-driven start, the rest as set."""
        k = self.n_components
        names = (("s", "startprob_"), ("t", "transmat_")) + tuple(zip(self._letters[2:], self._emission_attributes))
        if any(self._needs_init(c, name) for c, name in names):
            drawn = _FamilyModel.initial(self._family, k, X, lengths, seed, **self._initial_options(X))
            if self._needs_init("s", "startprob_"):
                self.startprob_ = drawn.startprob()
            if self._needs_init("t", "transmat_"):
                self.transmat_ = drawn.transmat()
            self._init_emission(drawn)
        if np.shape(self.startprob_) != (k,):
            raise ValueError(f"startprob_ has shape {np.shape(self.startprob_)}; n_components = {k}")

    def _needs_init(self, letter, name):
        return letter in self.init_params or not hasattr(self, name)

    # hmmlearn's methods ---------------------------------------------------------
    def fit(self, X, lengths=None):
        """Fits the model to ``X`` (every frame of every sequence,
        concatenated; NaN where a value is missing) cut into sequences by
        ``lengths``, by Baum-Welch with hmmlearn's stopping rule; returns
        ``self``."""
        self._check_options()
        self._initial(X, lengths, _seed(self.random_state))
        start_prior, transmat_prior = self._dirichlet_priors()
        model, history, converged = self._model().fit(
            X, lengths, int(self.n_iter), float(self.tol), self.params, self._emission_priors(),
            start_prior, transmat_prior, int(self.n_jobs))
        self._set_model(model)
        self.monitor_ = ConvergenceMonitor(history, converged, float(self.tol), int(self.n_iter))
        return self

    def score(self, X, lengths=None):
        """The total log-likelihood of the sequences."""
        return self._model().score(X, lengths, int(self.n_jobs))

    def score_samples(self, X, lengths=None):
        """``(log-likelihood, posteriors)``: the total log-likelihood and the
        smoothed state probabilities of every frame."""
        return self._model().score_samples(X, lengths, int(self.n_jobs))

    def predict_proba(self, X, lengths=None):
        """The smoothed state probabilities of every frame."""
        return self.score_samples(X, lengths)[1]

    def decode(self, X, lengths=None, algorithm=None):
        """``(log-probability, states)``: Viterbi paths and their joint
        log-probability, or (``"map"``) the state of largest posterior at each
        frame and the sum of their log-posteriors."""
        algorithm = algorithm or self.algorithm
        if algorithm == "viterbi":
            return self._model().viterbi(X, lengths, int(self.n_jobs))
        if algorithm == "map":
            post = self.predict_proba(X, lengths)
            return float(np.log(post.max(axis=1)).sum()), post.argmax(axis=1)
        raise ValueError(f"algorithm = {algorithm!r}; expected 'viterbi' or 'map'")

    def predict(self, X, lengths=None):
        """The state of every frame by ``decode``."""
        return self.decode(X, lengths)[1]

    def sample(self, n_samples=1, random_state=None):
        """``(X, states)``: ``n_samples`` frames of one sequence."""
        seed = _seed(self.random_state if random_state is None else random_state)
        return self._model().sample(int(n_samples), seed)

    @property
    def n_features(self):
        return self._n_features()

    def save(self, path):
        """Writes the fitted parameters as hmm-core's versioned model file
        (JSON; written atomically)."""
        self._model().save(os.fspath(path))

    @staticmethod
    def load(path):
        """Reads a model file written by ``save`` (or by hmm-core's
        ``Hmm::to_json``): a GaussianHMM, CategoricalHMM or PoissonHMM with
        its parameters set and ``init_params=""``."""
        family, covariance_type, m = _FamilyModel.load(os.fspath(path))
        if family == "gaussian":
            out = GaussianHMM(len(m.startprob()), covariance_type=covariance_type, init_params="")
        elif family == "categorical":
            out = CategoricalHMM(len(m.startprob()), init_params="")
        else:
            out = PoissonHMM(len(m.startprob()), init_params="")
        out._set_model(m)
        if family == "categorical":
            counts = [p.shape[1] for p in out._probs()]
            out.n_features = counts[0] if len(counts) == 1 else counts
        return out


class GaussianHMM(_FamilyHMM):
    """A hidden Markov model with Gaussian emissions: hmmlearn's
    ``GaussianHMM`` (same parameters, priors, defaults and stopping rule), on
    hmm-core's engine, with NaN in ``X`` marginalised (a frame's likelihood
    is the density of its observed features; EM fills in the missing ones by
    their conditional mean and covariance).

    ``covars_`` returns every state's full ``F x F`` covariance whatever the
    type (as hmmlearn's getter means to; hmmlearn 0.3.3's is wrong for
    ``spherical`` after a fit with several features) and accepts the type's
    own shape: ``(K,)`` spherical, ``(K, F)`` diag, ``(K, F, F)`` full,
    ``(F, F)`` tied. Priors are single numbers. The start differs from
    hmmlearn's (hmm-core's k-means and random draws); from the same start,
    the two agree to rounding. ``params`` with ``c`` but not ``m`` learns
    the covariances about the kept means (hmmlearn 0.3.3 divides by zero
    there). ``implementation`` is accepted and ignored (the engine is
    scaled, with an exact log-space fallback).
    """

    _family = "gaussian"
    _letters = "stmc"
    _emission_attributes = ("means_", "_covars_")

    def __init__(self, n_components=1, covariance_type="diag", min_covar=1e-3, startprob_prior=1.0,
                 transmat_prior=1.0, means_prior=0, means_weight=0, covars_prior=1e-2, covars_weight=1,
                 algorithm="viterbi", random_state=None, n_iter=10, tol=1e-2, verbose=False, params="stmc",
                 init_params="stmc", implementation="log", n_jobs=1):
        self.n_components = n_components
        self.covariance_type = covariance_type
        self.min_covar = min_covar
        self.startprob_prior = startprob_prior
        self.transmat_prior = transmat_prior
        self.means_prior = means_prior
        self.means_weight = means_weight
        self.covars_prior = covars_prior
        self.covars_weight = covars_weight
        self.algorithm = algorithm
        self.random_state = random_state
        self.n_iter = n_iter
        self.tol = tol
        self.verbose = verbose
        self.params = params
        self.init_params = init_params
        self.implementation = implementation
        self.n_jobs = n_jobs

    def _check_options(self):
        super()._check_options()
        if self.covariance_type not in _COVARIANCE_TYPES:
            raise ValueError(f"covariance_type = {self.covariance_type!r}; expected one of {_COVARIANCE_TYPES}")
        if not (float(self.min_covar) >= 0):
            raise ValueError(f"min_covar = {self.min_covar!r} must be >= 0")

    @property
    def covars_(self):
        """Every state's covariance, ``(n_components, n_features, n_features)``."""
        if not hasattr(self, "_covars_"):
            raise AttributeError("covars_ is not set: fit the model first, or set it")
        return self._model().covars(True)

    @covars_.setter
    def covars_(self, value):
        self._covars_ = np.array(value, dtype=float, copy=True)

    def _build(self, startprob, transmat):
        return _FamilyModel.gaussian(startprob, transmat, self.means_, self._covars_, self.covariance_type)

    def _read_emission(self, m):
        self.means_ = m.means()
        self._covars_ = m.covars()

    def _initial_options(self, X):
        return {"covariance_type": self.covariance_type, "min_covar": float(self.min_covar)}

    def _init_emission(self, drawn):
        if self._needs_init("m", "means_"):
            self.means_ = drawn.means()
        if self._needs_init("c", "_covars_"):
            self._covars_ = drawn.covars()

    def _emission_priors(self):
        return {name: _scalar(name, getattr(self, name))
                for name in ("means_prior", "means_weight", "covars_prior", "covars_weight")}

    def _n_features(self):
        if not hasattr(self, "means_"):
            raise AttributeError("n_features is not known: fit the model first")
        return np.shape(self.means_)[1]


class CategoricalHMM(_FamilyHMM):
    """A hidden Markov model with categorical emissions: hmmlearn's
    ``CategoricalHMM`` for any number of features, each with its own symbols
    ``0, 1, ...`` (NaN where missing).

    With one feature, ``emissionprob_`` is ``(n_components, n_symbols)`` and
    ``n_features`` the number of symbols, as in hmmlearn; with several,
    ``emissionprob_`` is a list of such arrays (one per feature) and
    ``n_features`` the list of their symbol counts. ``n_features=None``
    takes each feature's largest symbol in ``X`` plus one.
    """

    _family = "categorical"
    _letters = "ste"
    _emission_attributes = ("emissionprob_",)

    def __init__(self, n_components=1, startprob_prior=1.0, transmat_prior=1.0, *, emissionprob_prior=1.0,
                 n_features=None, algorithm="viterbi", random_state=None, n_iter=10, tol=1e-2, verbose=False,
                 params="ste", init_params="ste", implementation="log", n_jobs=1):
        self.n_components = n_components
        self.startprob_prior = startprob_prior
        self.transmat_prior = transmat_prior
        self.emissionprob_prior = emissionprob_prior
        self.n_features = n_features
        self.algorithm = algorithm
        self.random_state = random_state
        self.n_iter = n_iter
        self.tol = tol
        self.verbose = verbose
        self.params = params
        self.init_params = init_params
        self.implementation = implementation
        self.n_jobs = n_jobs

    # `n_features` is a constructor argument here, as in hmmlearn.
    n_features = None

    def _probs(self):
        e = self.emissionprob_
        if isinstance(e, (list, tuple)):
            return [np.asarray(p, dtype=float) for p in e]
        e = np.asarray(e, dtype=float)
        return [e] if e.ndim == 2 else list(e)

    def _build(self, startprob, transmat):
        return _FamilyModel.categorical(startprob, transmat, self._probs())

    def _read_emission(self, m):
        probs = m.emissionprob()
        self.emissionprob_ = probs[0] if len(probs) == 1 else probs

    def fit(self, X, lengths=None):
        super().fit(X, lengths)
        if self.n_features is None:
            # As hmmlearn: the symbols of the fitted model.
            counts = [p.shape[1] for p in self._probs()]
            self.n_features = counts[0] if len(counts) == 1 else counts
        return self

    def _symbols(self, X):
        n = self.n_features
        if n is not None:
            return [int(n)] if np.ndim(n) == 0 else [int(s) for s in n]
        x = np.asarray(X, dtype=float)
        if x.ndim != 2:
            raise ValueError(f"X must be a 2-D array, got shape {x.shape}")
        with np.errstate(invalid="ignore"):
            top = np.nanmax(np.where(np.isnan(x), -1, x), axis=0) if x.size else np.zeros(x.shape[1])
        return [int(t) + 1 if t >= 0 else 1 for t in top]

    def _initial_options(self, X):
        return {"n_symbols": self._symbols(X)}

    def _init_emission(self, drawn):
        if self._needs_init("e", "emissionprob_"):
            self._read_emission(drawn)

    def _emission_priors(self):
        return {"emissionprob_prior": _scalar("emissionprob_prior", self.emissionprob_prior)}

    def _n_features(self):
        return self.n_features


class PoissonHMM(_FamilyHMM):
    """A hidden Markov model with independent Poisson emissions: hmmlearn's
    ``PoissonHMM`` (``lambdas_``, its priors and defaults), NaN in ``X``
    marginalised."""

    _family = "poisson"
    _letters = "stl"
    _emission_attributes = ("lambdas_",)

    def __init__(self, n_components=1, startprob_prior=1.0, transmat_prior=1.0, lambdas_prior=0.0,
                 lambdas_weight=0.0, algorithm="viterbi", random_state=None, n_iter=10, tol=1e-2, verbose=False,
                 params="stl", init_params="stl", implementation="log", n_jobs=1):
        self.n_components = n_components
        self.startprob_prior = startprob_prior
        self.transmat_prior = transmat_prior
        self.lambdas_prior = lambdas_prior
        self.lambdas_weight = lambdas_weight
        self.algorithm = algorithm
        self.random_state = random_state
        self.n_iter = n_iter
        self.tol = tol
        self.verbose = verbose
        self.params = params
        self.init_params = init_params
        self.implementation = implementation
        self.n_jobs = n_jobs

    def _build(self, startprob, transmat):
        return _FamilyModel.poisson(startprob, transmat, self.lambdas_)

    def _read_emission(self, m):
        self.lambdas_ = m.lambdas()

    def _initial_options(self, X):
        return {}

    def _init_emission(self, drawn):
        if self._needs_init("l", "lambdas_"):
            self.lambdas_ = drawn.lambdas()

    def _emission_priors(self):
        return {"lambdas_prior": _scalar("lambdas_prior", self.lambdas_prior),
                "lambdas_weight": _scalar("lambdas_weight", self.lambdas_weight)}

    def _n_features(self):
        if not hasattr(self, "lambdas_"):
            raise AttributeError("n_features is not known: fit the model first")
        return np.shape(self.lambdas_)[1]
