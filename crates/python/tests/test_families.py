"""GaussianHMM, CategoricalHMM and PoissonHMM against hmmlearn 0.3.3 from the
same start, against a forward recursion written here in numpy for missing
values, and scikit-learn's estimator conventions."""

import numpy as np
import pytest
from hmmlearn import hmm as hl
from scipy.special import logsumexp
from scipy.stats import multivariate_normal, norm, poisson
from sklearn.base import clone

import supportive as sp

COVARIANCE_TYPES = ["diag", "spherical", "full", "tied"]


def random_chain(rng, k):
    start = rng.dirichlet(np.ones(k))
    trans = rng.dirichlet(np.ones(k), size=k)
    return start, trans


def random_covars(rng, ct, k, f):
    if ct == "spherical":
        return rng.uniform(0.5, 2.0, k)
    if ct == "diag":
        return rng.uniform(0.5, 2.0, (k, f))
    def spd():
        a = rng.normal(size=(f, f))
        return a @ a.T + f * np.eye(f) * 0.5
    if ct == "tied":
        return spd()
    return np.stack([spd() for _ in range(k)])


def data(rng, n_seq, f, lo=8, hi=20):
    lengths = rng.integers(lo, hi, n_seq)
    return rng.normal(size=(lengths.sum(), f)) * 1.5, lengths


def same_gaussian(ct, start, trans, means, covars, **kw):
    ours = sp.GaussianHMM(len(start), covariance_type=ct, init_params="", **kw)
    theirs = hl.GaussianHMM(len(start), covariance_type=ct, init_params="", **kw)
    for m in (ours, theirs):
        m.startprob_ = start.copy()
        m.transmat_ = trans.copy()
        m.means_ = means.copy()
        m.covars_ = covars.copy()
    return ours, theirs


def stored_covars(m, ct):
    """hmmlearn's stored covariances; spherical ones as one value per state."""
    c = np.asarray(m._covars_)
    return c[:, 0] if ct == "spherical" and c.ndim == 2 else c


@pytest.mark.parametrize("ct", COVARIANCE_TYPES)
@pytest.mark.parametrize("seed", [0, 1])
def test_gaussian_inference_agrees_with_hmmlearn(ct, seed):
    rng = np.random.default_rng(seed)
    k, f = 4, 3
    start, trans = random_chain(rng, k)
    means = rng.normal(size=(k, f)) * 2
    ours, theirs = same_gaussian(ct, start, trans, means, random_covars(rng, ct, k, f))
    X, lengths = data(rng, 5, f)
    assert ours.score(X, lengths) == pytest.approx(theirs.score(X, lengths), rel=1e-9)
    ll_o, post_o = ours.score_samples(X, lengths)
    ll_t, post_t = theirs.score_samples(X, lengths)
    assert ll_o == pytest.approx(ll_t, rel=1e-9)
    np.testing.assert_allclose(post_o, post_t, atol=1e-9)
    lp_o, path_o = ours.decode(X, lengths)
    lp_t, path_t = theirs.decode(X, lengths)
    np.testing.assert_array_equal(path_o, path_t)
    assert lp_o == pytest.approx(lp_t, rel=1e-9)
    np.testing.assert_array_equal(ours.predict(X, lengths), theirs.predict(X, lengths))
    # Every type's covariances as full matrices (hmmlearn's getter, except
    # its spherical one, which 0.3.3 gets wrong after a fit).
    if ct != "spherical":
        np.testing.assert_allclose(ours.covars_, theirs.covars_, rtol=1e-12)


@pytest.mark.parametrize("ct", COVARIANCE_TYPES)
@pytest.mark.parametrize("priors", [{}, {"means_prior": 0.5, "means_weight": 2.0, "covars_prior": 0.3,
                                          "covars_weight": 4.0, "startprob_prior": 2.0, "transmat_prior": 1.5},
                                     # Array priors as hmmlearn broadcasts them: one per state, a sticky
                                     # matrix, a row that every transition row shares.
                                     {"startprob_prior": np.array([3.0, 1.0, 0.5]),
                                      "transmat_prior": np.eye(3) * 6.0 + 1.0},
                                     {"transmat_prior": np.array([2.0, 0.5, 1.0])}])
def test_gaussian_em_iterations_agree_with_hmmlearn(ct, priors):
    rng = np.random.default_rng(3)
    k, f = 3, 2
    start, trans = random_chain(rng, k)
    means = rng.normal(size=(k, f)) * 2
    X, lengths = data(rng, 6, f)
    ours, theirs = same_gaussian(ct, start, trans, means, random_covars(rng, ct, k, f),
                                 n_iter=8, tol=-np.inf, **priors)
    ours.fit(X, lengths)
    theirs.fit(X, lengths)
    np.testing.assert_allclose(ours.monitor_.history, list(theirs.monitor_.history), rtol=1e-9)
    assert ours.monitor_.iter == theirs.monitor_.iter == 8
    np.testing.assert_allclose(ours.startprob_, theirs.startprob_, atol=1e-9)
    np.testing.assert_allclose(ours.transmat_, theirs.transmat_, atol=1e-9)
    np.testing.assert_allclose(ours.means_, theirs.means_, atol=1e-9)
    np.testing.assert_allclose(stored_covars(ours, ct), stored_covars(theirs, ct), atol=1e-9)


@pytest.mark.parametrize("params", ["stm", "sm", "t"])
def test_gaussian_partial_updates_agree_with_hmmlearn(params):
    """(hmmlearn 0.3.3 cannot learn covariances without means: it gathers
    the occupancies only for the means and divides by zero; ours learns them
    about the kept means, checked against path enumeration in hmm-core's
    tests/families.rs.)"""
    rng = np.random.default_rng(4)
    k, f = 3, 2
    start, trans = random_chain(rng, k)
    X, lengths = data(rng, 4, f)
    ours, theirs = same_gaussian("full", start, trans, rng.normal(size=(k, f)), random_covars(rng, "full", k, f),
                                 n_iter=4, tol=-np.inf, params=params)
    ours.fit(X, lengths)
    theirs.fit(X, lengths)
    np.testing.assert_allclose(ours.monitor_.history, list(theirs.monitor_.history), rtol=1e-9)
    np.testing.assert_allclose(ours.means_, theirs.means_, atol=1e-9)
    np.testing.assert_allclose(ours.covars_, theirs.covars_, atol=1e-9)
    np.testing.assert_allclose(ours.transmat_, theirs.transmat_, atol=1e-9)


def test_em_stops_where_hmmlearn_does():
    rng = np.random.default_rng(5)
    k, f = 2, 2
    start, trans = random_chain(rng, k)
    X, lengths = data(rng, 10, f)
    ours, theirs = same_gaussian("diag", start, trans, rng.normal(size=(k, f)), random_covars(rng, "diag", k, f),
                                 n_iter=100, tol=1e-3)
    ours.fit(X, lengths)
    theirs.fit(X, lengths)
    assert ours.monitor_.iter == theirs.monitor_.iter < 100
    assert ours.monitor_.converged and theirs.monitor_.converged


def agree_with_hmmlearn(ours, theirs, X, lengths, **params):
    """Sets `params` on both models, then checks scores, posteriors, Viterbi
    paths, the EM history and the fitted parameters agree to 1e-9."""
    for m in (ours, theirs):
        for name, value in params.items():
            setattr(m, name, np.array(value, copy=True))
    assert ours.score(X, lengths) == pytest.approx(theirs.score(X, lengths), rel=1e-9)
    np.testing.assert_allclose(ours.predict_proba(X, lengths), theirs.predict_proba(X, lengths), atol=1e-9)
    np.testing.assert_array_equal(ours.predict(X, lengths), theirs.predict(X, lengths))
    ours.fit(X, lengths)
    theirs.fit(X, lengths)
    np.testing.assert_allclose(ours.monitor_.history, list(theirs.monitor_.history), rtol=1e-9)
    for name in params:
        np.testing.assert_allclose(getattr(ours, name), getattr(theirs, name), atol=1e-9)
    return ours


def test_categorical_agrees_with_hmmlearn():
    rng = np.random.default_rng(6)
    k, s = 3, 4
    start, trans = random_chain(rng, k)
    emission = rng.dirichlet(np.ones(s), size=k)
    lengths = rng.integers(5, 15, 6)
    X = rng.integers(0, s, (lengths.sum(), 1))
    kw = dict(init_params="", n_iter=6, tol=-np.inf, emissionprob_prior=1.3)
    ours = agree_with_hmmlearn(sp.CategoricalHMM(k, **kw), hl.CategoricalHMM(k, **kw), X, lengths,
                               startprob_=start, transmat_=trans, emissionprob_=emission)
    assert ours.n_features == s


def test_several_categorical_features_are_their_joint_symbol():
    """Two independent categorical features scored as hmmlearn's one feature
    whose symbol is the pair, with the product of the probabilities."""
    rng = np.random.default_rng(7)
    k, s0, s1 = 3, 2, 3
    start, trans = random_chain(rng, k)
    p0, p1 = rng.dirichlet(np.ones(s0), size=k), rng.dirichlet(np.ones(s1), size=k)
    lengths = [7, 9, 4]
    X = np.stack([rng.integers(0, s0, sum(lengths)), rng.integers(0, s1, sum(lengths))], axis=1)
    ours = sp.CategoricalHMM(k, init_params="")
    ours.startprob_, ours.transmat_, ours.emissionprob_ = start, trans, [p0, p1]
    joint = hl.CategoricalHMM(k, init_params="")
    joint.startprob_, joint.transmat_ = start, trans
    joint.emissionprob_ = (p0[:, :, None] * p1[:, None, :]).reshape(k, s0 * s1)
    Xj = (X[:, 0] * s1 + X[:, 1])[:, None]
    assert ours.score(X, lengths) == pytest.approx(joint.score(Xj, lengths), rel=1e-12)
    np.testing.assert_allclose(ours.predict_proba(X, lengths), joint.predict_proba(Xj, lengths), atol=1e-12)
    assert ours.n_features is None  # not fitted: what was set
    fitted = sp.CategoricalHMM(k, random_state=0, n_iter=3).fit(X, lengths)
    assert fitted.n_features == [s0, s1]
    assert [p.shape for p in fitted.emissionprob_] == [(k, s0), (k, s1)]


def test_poisson_agrees_with_hmmlearn():
    rng = np.random.default_rng(8)
    k, f = 3, 2
    start, trans = random_chain(rng, k)
    lambdas = rng.uniform(0.5, 8.0, (k, f))
    lengths = rng.integers(5, 15, 6)
    X = rng.poisson(3.0, (lengths.sum(), f))
    kw = dict(init_params="", n_iter=6, tol=-np.inf, lambdas_prior=0.7, lambdas_weight=2.0)
    agree_with_hmmlearn(sp.PoissonHMM(k, **kw), hl.PoissonHMM(k, **kw), X, lengths,
                        startprob_=start, transmat_=trans, lambdas_=lambdas)


def forward_score(start, trans, log_b, lengths):
    """ln P(X) by the log-space forward recursion, sequence by sequence."""
    total, at = 0.0, 0
    for n in lengths:
        a = np.log(start) + log_b[at]
        for t in range(1, n):
            a = logsumexp(a[:, None] + np.log(trans), axis=0) + log_b[at + t]
        total += logsumexp(a)
        at += n
    return total


def with_missing(rng, X, rate):
    X = X.astype(float).copy()
    X[rng.random(X.shape) < rate] = np.nan
    X[3] = np.nan  # a frame with nothing observed
    return X


@pytest.mark.parametrize("ct", COVARIANCE_TYPES)
def test_missing_gaussian_values_are_marginalised(ct):
    rng = np.random.default_rng(9)
    k, f = 3, 3
    start, trans = random_chain(rng, k)
    means = rng.normal(size=(k, f))
    covars = random_covars(rng, ct, k, f)
    ours, _ = same_gaussian(ct, start, trans, means, covars)
    X, lengths = data(rng, 4, f)
    X = with_missing(rng, X, 0.3)
    full = ours.covars_
    log_b = np.zeros((len(X), k))
    for t, x in enumerate(X):
        seen = ~np.isnan(x)
        for j in range(k):
            if seen.any():
                log_b[t, j] = multivariate_normal(means[j, seen], full[j][np.ix_(seen, seen)]).logpdf(x[seen])
    assert ours.score(X, lengths) == pytest.approx(forward_score(start, trans, log_b, lengths), rel=1e-10)


def test_missing_discrete_values_are_marginalised():
    rng = np.random.default_rng(10)
    k = 3
    start, trans = random_chain(rng, k)
    lengths = [10, 12]
    n = sum(lengths)
    lambdas = rng.uniform(0.5, 6, (k, 2))
    Xp = with_missing(rng, rng.poisson(2.0, (n, 2)), 0.3)
    ours = sp.PoissonHMM(k, init_params="")
    ours.startprob_, ours.transmat_, ours.lambdas_ = start, trans, lambdas
    log_b = np.zeros((n, k))
    for t, x in enumerate(Xp):
        for ff in np.flatnonzero(~np.isnan(x)):
            log_b[t] += poisson(lambdas[:, ff]).logpmf(x[ff])
    assert ours.score(Xp, lengths) == pytest.approx(forward_score(start, trans, log_b, lengths), rel=1e-10)
    probs = [rng.dirichlet(np.ones(3), size=k), rng.dirichlet(np.ones(2), size=k)]
    Xc = with_missing(rng, np.stack([rng.integers(0, 3, n), rng.integers(0, 2, n)], axis=1), 0.3)
    cat = sp.CategoricalHMM(k, init_params="")
    cat.startprob_, cat.transmat_, cat.emissionprob_ = start, trans, probs
    log_b = np.zeros((n, k))
    for t, x in enumerate(Xc):
        for ff in np.flatnonzero(~np.isnan(x)):
            log_b[t] += np.log(probs[ff][:, int(x[ff])])
    assert cat.score(Xc, lengths) == pytest.approx(forward_score(start, trans, log_b, lengths), rel=1e-10)


@pytest.mark.parametrize("ct", ["diag", "full"])
def test_em_with_missing_values_never_lowers_the_likelihood(ct):
    rng = np.random.default_rng(11)
    truth = sp.GaussianHMM(3, covariance_type=ct, init_params="")
    truth.startprob_, truth.transmat_ = np.full(3, 1 / 3), np.full((3, 3), 0.1) + 0.7 * np.eye(3)
    truth.means_ = np.array([[0.0, 3.0], [3.0, 0.0], [-3.0, -3.0]])
    truth.covars_ = random_covars(rng, ct, 3, 2)
    X = np.concatenate([truth.sample(30, random_state=s)[0] for s in range(20)])
    X = with_missing(rng, X, 0.2)
    m = sp.GaussianHMM(3, covariance_type=ct, random_state=0, n_iter=30, tol=-np.inf).fit(X, [30] * 20)
    h = np.asarray(m.monitor_.history)
    assert np.all(np.diff(h) >= -1e-9 * np.abs(h[1:]))
    assert h[-1] > h[0] + 10


def test_sklearn_conventions():
    m = sp.GaussianHMM(4, covariance_type="full", tol=0.5, random_state=3)
    c = clone(m)
    assert type(c) is sp.GaussianHMM and c.get_params() == m.get_params()
    assert m.set_params(n_iter=7, covariance_type="tied") is m
    assert m.n_iter == 7 and m.covariance_type == "tied"
    with pytest.raises(ValueError, match="invalid parameter"):
        m.set_params(n_itre=3)
    for cls in (sp.CategoricalHMM, sp.PoissonHMM):
        assert clone(cls(2, random_state=1)).get_params() == cls(2, random_state=1).get_params()
    # A fitted clone carries no fitted parameters.
    X = np.random.default_rng(0).normal(size=(40, 2))
    fitted = sp.GaussianHMM(2, random_state=0).fit(X)
    assert not hasattr(clone(fitted), "means_")


def test_same_seed_same_fit_and_bad_input_named():
    X = np.random.default_rng(1).normal(size=(60, 2))
    a = sp.GaussianHMM(3, covariance_type="full", random_state=5, n_iter=5).fit(X, [30, 30])
    b = sp.GaussianHMM(3, covariance_type="full", random_state=5, n_iter=5, n_jobs=2).fit(X, [30, 30])
    np.testing.assert_array_equal(a.means_, b.means_)
    with pytest.raises(ValueError, match="covariance_type"):
        sp.GaussianHMM(2, covariance_type="round").fit(X)
    with pytest.raises(ValueError, match="lengths"):
        a.score(X, [10, 10])
    with pytest.raises(ValueError, match="inf"):
        a.score(np.full((3, 2), np.inf))
    with pytest.raises(ValueError, match="params"):
        sp.PoissonHMM(2, params="stx").fit(np.ones((5, 1)))
    with pytest.raises(ValueError):
        sp.CategoricalHMM(2, n_features=2, random_state=0).fit(np.array([[0], [1], [2]]))
    with pytest.raises(AttributeError, match="not set: fit the model first"):
        sp.GaussianHMM(2).score(X)
    with pytest.raises(ValueError, match="one number"):
        sp.GaussianHMM(2, means_prior=np.zeros(2), random_state=0).fit(X)
    with pytest.raises(ValueError, match=r"transmat_prior has shape \(3,\)"):
        sp.GaussianHMM(2, transmat_prior=np.ones(3), random_state=0).fit(X)
    with pytest.raises(ValueError, match="startprob_prior must be finite"):
        sp.PoissonHMM(2, startprob_prior=[1.0, np.nan], random_state=0).fit(np.ones((5, 1)))


def test_behaviour_model_over_a_gaussian_hmm_with_missing_values():
    """The paper's estimate over a GaussianHMM: the table is
    sum_t gamma_t(k) y_t / sum_t gamma_t(k) with the model's own posteriors,
    prediction with delay 1 is the filtered belief pushed through A, and the
    online predictor gives the same numbers frame by frame."""
    rng = np.random.default_rng(12)
    k, f = 3, 2
    start, trans = random_chain(rng, k)
    means = np.array([[0.0, 2.0], [2.0, 0.0], [-2.0, -2.0]])
    hmm, _ = same_gaussian("diag", start, trans, means, random_covars(rng, "diag", k, f))
    X, lengths = data(rng, 4, f)
    X = with_missing(rng, X, 0.2)
    Y = (rng.random((len(X), 2)) < 0.4).astype(int)
    bm = sp.BehaviourModel.fit(hmm, X, lengths, Y, ["hold", "fetch"])
    post = hmm.predict_proba(X, lengths)
    np.testing.assert_allclose(bm.table, (post.T @ Y) / post.sum(axis=0)[:, None], atol=1e-12)
    p = bm.predict_proba(X, lengths, delay=1)
    assert np.isnan(p[0]).all()
    first = X[: lengths[0]]
    online = bm.online(delay=1)
    for t in range(lengths[0] - 1):
        got = online.update(first[t])
        np.testing.assert_allclose([got["hold"], got["fetch"]], p[t + 1], atol=1e-12)
    # Filtered belief of the first two frames, by hand, pushed one step.
    seen = ~np.isnan(first[0])
    a = start * np.exp([norm(means[j, seen], np.sqrt(hmm._covars_[j, seen])).logpdf(first[0, seen]).sum()
                        for j in range(k)])
    np.testing.assert_allclose(p[1], (a / a.sum()) @ trans @ bm.table, atol=1e-12)
    with pytest.raises(ValueError, match="expected a BernoulliHMM"):
        sp.BehaviourModel.fit(object(), X, lengths, Y, ["hold", "fetch"])


def test_model_files_round_trip(tmp_path):
    rng = np.random.default_rng(13)
    X, lengths = data(rng, 4, 2)
    for ct in COVARIANCE_TYPES:
        m = sp.GaussianHMM(2, covariance_type=ct, random_state=0, n_iter=3).fit(X, lengths)
        m.save(tmp_path / f"{ct}.json")
        back = sp.GaussianHMM.load(tmp_path / f"{ct}.json")
        assert type(back) is sp.GaussianHMM and back.covariance_type == ct
        assert back.score(X, lengths) == m.score(X, lengths)
    c = sp.CategoricalHMM(2, random_state=0, n_iter=2).fit(rng.integers(0, 3, (30, 2)))
    c.save(tmp_path / "c.json")
    back = sp.CategoricalHMM.load(tmp_path / "c.json")
    assert type(back) is sp.CategoricalHMM and back.n_features == c.n_features
    p = sp.PoissonHMM(2, random_state=0, n_iter=2).fit(rng.poisson(2, (30, 2)))
    p.save(tmp_path / "p.json")
    np.testing.assert_array_equal(sp.PoissonHMM.load(tmp_path / "p.json").lambdas_, p.lambdas_)
    (tmp_path / "bad.json").write_text("{}")
    with pytest.raises(ValueError, match="bad.json"):
        sp.GaussianHMM.load(tmp_path / "bad.json")
    with pytest.raises(FileNotFoundError):
        sp.GaussianHMM.load(tmp_path / "missing.json")


def test_simulated_sensor_data_run_the_paper_s_method(tmp_path):
    """`simulate(observation="gaussian:SD", dropout=(rate, persistence))` is
    `supportive simulate --observation --dropout` to the digit (NaN for an
    empty cell), loses about the rate, and the paper's method runs on it
    (GaussianHMM, then BehaviourModel) well ahead of offering nothing."""
    import csv
    import os
    import pathlib
    import subprocess

    root = pathlib.Path(__file__).resolve().parents[3]
    chair = root / "configs" / "tasks" / "chair.toml"
    task = sp.Task.load(chair)
    exe = os.environ.get("SUPPORTIVE_BIN", str(root / "target" / "debug" / "supportive"))
    subprocess.run([exe, "simulate", "--task", str(chair), "--sequences", "5", "--seed", "2", "--observation",
                    "gaussian:0.25", "--dropout", "0.2:0.5", "-o", str(tmp_path / "g.csv")], capture_output=True, check=True)
    X, lengths, Y = sp.simulate(task, 5, seed=2, observation="gaussian:0.25", dropout=(0.2, 0.5))
    rows = list(csv.reader(open(tmp_path / "g.csv")))[1:]
    body = np.array([[float(v) if v else np.nan for v in r[2:7]] for r in rows])
    np.testing.assert_array_equal(body, X)
    assert X.dtype == np.float64
    X, lengths, Y = sp.simulate(task, 300, seed=3, observation="gaussian:0.25", dropout=0.2)
    assert abs(np.isnan(X).mean() - 0.2) < 0.02
    hmm = sp.GaussianHMM(16, random_state=0, n_iter=30).fit(X, lengths)
    ends = np.cumsum(lengths)
    demo = slice(0, ends[9])
    bm = sp.BehaviourModel.fit(hmm, X[demo], lengths[:10], Y[demo], task.behaviours)
    same = sp.signatures(task, 5, 3)  # fresh trajectories of the same leaves
    Xt, lt, Yt = sp.simulate(task, 50, seed=4, signatures=same, observation="gaussian:0.25", dropout=0.2)
    P = bm.predict_proba(Xt, lt)
    keep = ~np.isnan(P[:, 0])
    errors = sp.count_errors(sp.decide(P[keep]), Yt[keep]) / len(lt)
    nothing = Yt[keep].sum() / len(lt)
    assert errors < 0.6 * nothing, (errors, nothing)
    # The floor knows the signatures and the spread; lost values are
    # marginalised. It is no worse than the learned model here.
    floor = sp.BayesFloor(task, same, observation="gaussian:0.25")
    F = floor.predict_proba(Xt, lt)
    np.testing.assert_array_equal(np.isnan(F[:, 0]), ~keep)
    floor_errors = sp.count_errors(sp.decide(F[keep]), Yt[keep]) / len(lt)
    assert floor_errors <= errors + 1e-9, (floor_errors, errors)
    # Binary features with dropouts: floats, NaN lost, 0/1 otherwise.
    Xb, lb, _ = sp.simulate(task, 20, seed=5, dropout=0.3)
    seen = Xb[~np.isnan(Xb)]
    assert Xb.dtype == np.float64 and set(np.unique(seen)) <= {0.0, 1.0}
    # The binary floor reads them too, the lost values marginalised.
    Pb = sp.BayesFloor(task, sp.signatures(task, 5, 5)).predict_proba(Xb, lb)
    first = np.isnan(Pb).any(axis=1)
    assert first.sum() == len(lb) and np.isfinite(Pb[~first]).all()
    with pytest.raises(ValueError, match="dropout"):
        sp.simulate(task, 2, dropout=1.5)
    with pytest.raises(ValueError, match="features"):
        sp.simulate(task, 2, observation="gaussian:-1")


def test_a_task_induced_from_leaf_sequences_is_the_chair(tmp_path):
    """Every trajectory of the chair as often as its probability says: the
    induced task gives each the same probability, and its file loads back."""
    import pathlib

    chair = sp.Task.load(pathlib.Path(__file__).resolve().parents[3] / "configs" / "tasks" / "chair.toml")
    trajs = [chair.sample(random_state=s) for s in range(20000)]
    distinct = sorted(set(map(tuple, trajs)))
    assert len(distinct) == chair.trajectory_count
    log = [list(t) for t in distinct for _ in range(round(chair.probability(list(t)) * 576))]
    got = sp.Task.induce_sequences(log, name="chair_induced", path=tmp_path / "chair.toml")
    assert got.trajectory_count == chair.trajectory_count
    for t in distinct:
        assert got.probability(list(t)) == pytest.approx(chair.probability(list(t)), rel=1e-12)
    again = sp.Task.load(tmp_path / "chair.toml")
    assert again.name == "chair_induced" and again.trajectory_count == chair.trajectory_count
    with pytest.raises(ValueError, match="empty"):
        sp.Task.induce_sequences([["a"], []])


def _near_the_floor(model, task, sigs, obs):
    """On 60 fresh trajectories of `task` observed as `obs` says, the
    labeled `model` makes at most 0.5 errors per trajectory more than the
    floor that knows the signatures and the sensors; both leave out the
    same rows (the last frame of each trajectory)."""
    Xt, lt, Yt = sp.simulate(task, 60, seed=2, signatures=sigs, **obs)
    P = model.predict_proba(Xt, lt, pooling="per_leaf")
    F = sp.BayesFloor(task, sigs, observation=obs.get("observation", "binary")).predict_proba(Xt, lt)
    keep = ~np.isnan(P[:, 0])
    np.testing.assert_array_equal(np.isnan(F[:, 0]), ~keep)
    errors = sp.count_errors(sp.decide(P[keep]), Yt[keep]) / len(lt)
    floor = sp.count_errors(sp.decide(F[keep]), Yt[keep]) / len(lt)
    assert errors <= floor + 0.5, (task.name, errors, floor)


def test_task_hmm_on_sensor_data_is_near_the_floor(tmp_path):
    """`TaskHMM.fit(..., emission="gaussian")` on continuous features with
    lost values, transferred to the other chair order: near the floor that
    knows the signatures and the spread; online answers equal the offline
    rows; the learned leaves survive save/load. Binary features with lost
    values fit Bernoulli signatures over the same NaN."""
    import pathlib

    root = pathlib.Path(__file__).resolve().parents[3] / "configs" / "tasks"
    chair, other = sp.Task.load(root / "chair.toml"), sp.Task.load(root / "chair_transfer.toml")
    sigs = sp.signatures(chair, 5, 7)
    obs = dict(observation="gaussian:0.5", dropout=0.2)
    X, lengths, Y = sp.simulate(chair, 300, seed=1, signatures=sigs, **obs)
    model = sp.TaskHMM.fit(chair, X, lengths, emission="gaussian", n_iter=60)
    assert model.emission == "gaussian"
    assert all(np.all(v > 0) for v in model.variances.values())
    ends = np.cumsum(lengths)
    model = model.label(X[: ends[9]], lengths[:10], Y[: ends[9]], chair.behaviours)
    for task in (chair, other):
        _near_the_floor(model if task is chair else model.on(task), task, sigs, obs)
    # Online, frame by frame (NaN included), the offline rows.
    Xt, lt, _ = sp.simulate(other, 60, seed=2, signatures=sigs, **obs)
    online = model.online(delay=1, pooling="per_leaf")
    P = model.predict_proba(Xt[: lt[0]], lt[:1], pooling="per_leaf")
    for t in range(lt[0] - 1):
        row = online.update(Xt[t])
        np.testing.assert_allclose([row[b] for b in model.behaviours], P[t + 1], atol=1e-12)
    model.save(tmp_path / "g.json")
    back = sp.TaskHMM.load(tmp_path / "g.json", chair)
    np.testing.assert_array_equal(back.predict_proba(X[:50], [50], pooling="per_leaf"),
                                  model.predict_proba(X[:50], [50], pooling="per_leaf"))
    # People who deviate, seen by the same sensors: the robust model with
    # Gaussian signatures learns rates near the truth, and saves and loads.
    dev = dict(pause=0.03, repeat=0.03, skip=0.03, foreign=0.03, swap=0.03)
    Xd, ld, Yd = sp.simulate(chair, 300, seed=4, signatures=sigs, deviations=dev, **obs)
    robust = sp.TaskHMM.fit(chair, Xd, ld, emission="gaussian", deviations=True, n_iter=60, n_restarts=1)
    assert robust.emission == "gaussian"
    assert sum(robust.deviations.values()) == pytest.approx(0.15, abs=0.06), robust.deviations
    kinds = {k for k, _, _ in robust.decode(Xd[: ld[0]], ld[:1], kinds=True)}
    assert kinds <= {"start", "step", "repeat", "pause", "foreign", "swap", "end"}
    robust.save(tmp_path / "r.json")
    back = sp.TaskHMM.load(tmp_path / "r.json", chair)
    assert back.deviations == robust.deviations
    np.testing.assert_array_equal(back.score(Xd, ld), robust.score(Xd, ld))
    with pytest.raises(ValueError, match="emission"):
        sp.TaskHMM.fit(chair, X, lengths, emission="gamma")
    # Binary features, some lost: Bernoulli signatures over the NaN.
    Xb, lb, Yb = sp.simulate(chair, 200, seed=3, signatures=sigs, dropout=0.3)
    mb = sp.TaskHMM.fit(chair, Xb, lb, n_iter=40, n_restarts=1)
    assert mb.emission == "bernoulli" and mb.variances is None
    assert np.isfinite(mb.score(Xb, lb))
    assert len(mb.decode(Xb[: lb[0]], lb[:1])) == lb[0]


def test_task_hmm_on_categorical_detectors_is_near_the_floor(tmp_path):
    """`TaskHMM.fit(..., emission="categorical")` on symbols with lost
    values: each feature's symbols counted from the data; near the floor
    that knows the accuracy on both chair orders; the leaves survive
    save/load; the robust form learns deviation rates on such data."""
    import pathlib

    root = pathlib.Path(__file__).resolve().parents[3] / "configs" / "tasks"
    chair, other = sp.Task.load(root / "chair.toml"), sp.Task.load(root / "chair_transfer.toml")
    sigs = sp.signatures(chair, 5, 7)
    obs = dict(observation="categorical:4:0.6", dropout=0.1)
    X, lengths, Y = sp.simulate(chair, 300, seed=1, signatures=sigs, **obs)
    assert np.all(np.isnan(X) | np.isin(X, [0.0, 1.0, 2.0, 3.0]))
    model = sp.TaskHMM.fit(chair, X, lengths, emission="categorical", n_iter=60)
    assert model.emission == "categorical" and model.symbols == [4] * 5
    for name, s in model.signatures.items():
        assert s.shape == (20,)
        np.testing.assert_allclose(s.reshape(5, 4).sum(axis=1), 1.0, atol=1e-9, err_msg=name)
    ends = np.cumsum(lengths)
    model = model.label(X[: ends[9]], lengths[:10], Y[: ends[9]], chair.behaviours)
    for task in (chair, other):
        _near_the_floor(model if task is chair else model.on(task), task, sigs, obs)
    model.save(tmp_path / "c.json")
    back = sp.TaskHMM.load(tmp_path / "c.json", chair)
    assert back.symbols == [4] * 5
    np.testing.assert_array_equal(back.predict_proba(X[:50], [50], pooling="per_leaf"),
                                  model.predict_proba(X[:50], [50], pooling="per_leaf"))
    # People who deviate, seen by the same detectors: the robust model.
    dev = dict(pause=0.03, repeat=0.03, skip=0.03, foreign=0.03, swap=0.03)
    Xd, ld, _ = sp.simulate(chair, 300, seed=4, signatures=sigs, deviations=dev, **obs)
    robust = sp.TaskHMM.fit(chair, Xd, ld, emission="categorical", deviations=True, n_iter=60, n_restarts=1)
    assert robust.emission == "categorical" and robust.symbols == [4] * 5
    assert sum(robust.deviations.values()) == pytest.approx(0.15, abs=0.06), robust.deviations


def test_task_hmm_on_mixed_sensors_is_near_the_floor(tmp_path):
    """`TaskHMM.fit(..., emission="binary*2,gaussian*2,categorical")` on two
    binary detectors, two continuous positions and a tool detector, values
    lost: near the floor that knows the sensors on both chair orders; the
    blocks survive save/load; blocks that do not cover X are named."""
    import pathlib

    root = pathlib.Path(__file__).resolve().parents[3] / "configs" / "tasks"
    chair, other = sp.Task.load(root / "chair.toml"), sp.Task.load(root / "chair_transfer.toml")
    sigs = sp.signatures(chair, 5, 7)
    obs = dict(observation="binary*2,gaussian:0.5*2,categorical:3:0.7*1", dropout=0.1)
    X, lengths, Y = sp.simulate(chair, 300, seed=1, signatures=sigs, **obs)
    seen = X[~np.isnan(X[:, 0])]
    assert np.all(np.isin(seen[:, 0], [0.0, 1.0]))
    model = sp.TaskHMM.fit(chair, X, lengths, emission="binary*2,gaussian*2,categorical", n_iter=60)
    assert model.emission == "mixed"
    assert model.blocks == [("bernoulli", 2), ("gaussian", 2), ("categorical", 1)]
    assert model.symbols == [3]
    assert all(s.shape == (7,) for s in model.signatures.values())
    assert all(v.shape == (2,) and np.all(v > 0) for v in model.variances.values())
    ends = np.cumsum(lengths)
    model = model.label(X[: ends[9]], lengths[:10], Y[: ends[9]], chair.behaviours)
    for task in (chair, other):
        _near_the_floor(model if task is chair else model.on(task), task, sigs, obs)
    model.save(tmp_path / "m.json")
    back = sp.TaskHMM.load(tmp_path / "m.json", chair)
    assert back.blocks == model.blocks
    np.testing.assert_array_equal(back.predict_proba(X[:50], [50], pooling="per_leaf"),
                                  model.predict_proba(X[:50], [50], pooling="per_leaf"))
    with pytest.raises(ValueError, match="take 4 features, X has 5"):
        sp.TaskHMM.fit(chair, X, lengths, emission="binary*2,gaussian*2")


def test_task_hmm_on_counts_is_near_the_floor():
    """`TaskHMM.fit(..., emission="poisson")` on event counts: a rate per
    leaf and feature, near the floor that knows the rates; the robust form
    learns deviation rates on such counts."""
    import pathlib

    root = pathlib.Path(__file__).resolve().parents[3] / "configs" / "tasks"
    chair = sp.Task.load(root / "chair.toml")
    sigs = sp.signatures(chair, 5, 7)
    X, lengths, Y = sp.simulate(chair, 300, seed=1, signatures=sigs, observation="poisson:2")
    assert np.all(X == np.round(X)) and X.min() >= 0
    model = sp.TaskHMM.fit(chair, X, lengths, emission="poisson", n_iter=60)
    assert model.emission == "poisson"
    ends = np.cumsum(lengths)
    model = model.label(X[: ends[9]], lengths[:10], Y[: ends[9]], chair.behaviours)
    _near_the_floor(model, chair, sigs, dict(observation="poisson:2"))
    # People who deviate, counted by the same sensors: the robust model.
    dev = dict(pause=0.03, repeat=0.03, skip=0.03, foreign=0.03, swap=0.03)
    Xd, ld, _ = sp.simulate(chair, 300, seed=4, signatures=sigs, deviations=dev, observation="poisson:2")
    robust = sp.TaskHMM.fit(chair, Xd, ld, emission="poisson", deviations=True, n_iter=60, n_restarts=1)
    assert robust.emission == "poisson"
    assert sum(robust.deviations.values()) == pytest.approx(0.15, abs=0.06), robust.deviations
