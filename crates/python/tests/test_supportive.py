"""The Python package against hmmlearn 0.3.3, the `supportive` command, and
its own contract (bad input raises ValueError naming the problem)."""

import csv
import json
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

import supportive as sp

ROOT = pathlib.Path(__file__).resolve().parents[3]
TASKS = ROOT / "configs" / "tasks"
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from hmmlearn_bernoulli import HmmlearnBernoulli  # noqa: E402


def supportive_bin():
    """The `supportive` binary: $SUPPORTIVE_BIN, or the workspace's debug build."""
    path = pathlib.Path(os.environ.get("SUPPORTIVE_BIN", ROOT / "target" / "debug" / "supportive"))
    assert path.exists(), f"{path} not found: build it with `cargo build -p supportive-cli` or set SUPPORTIVE_BIN"
    return str(path)


def random_case(seed, k, f):
    """A random model with emissions inside (0.1, 0.9) and data sampled from another."""
    rng = np.random.default_rng(seed)
    start = rng.dirichlet(np.ones(k))
    trans = rng.dirichlet(np.ones(k), size=k)
    emission = rng.uniform(0.1, 0.9, (k, f))
    truth = sp.BernoulliHMM(k + 1, random_state=seed, init_params="")
    truth.startprob_ = rng.dirichlet(np.ones(k + 1))
    truth.transmat_ = rng.dirichlet(np.ones(k + 1), size=k + 1)
    truth.emissionprob_ = rng.uniform(0.1, 0.9, (k + 1, f))
    parts, lengths = [], []
    for i in range(25):
        x, _ = truth.sample(3 + (i * 7) % 11, random_state=seed * 100 + i)
        parts.append(x)
        lengths.append(len(x))
    return start, trans, emission, np.concatenate(parts), np.array(lengths)


def both(start, trans, emission, n_iter=1, tol=-np.inf):
    ours = sp.BernoulliHMM(len(start), n_iter=n_iter, tol=tol, emission_floor=0.0, init_params="")
    ours.startprob_, ours.transmat_, ours.emissionprob_ = start, trans, emission
    theirs = HmmlearnBernoulli(len(start), n_iter=n_iter, tol=tol, params="ste", init_params="", implementation="log")
    theirs.startprob_, theirs.transmat_, theirs.emissionprob_ = start, trans, emission
    return ours, theirs


@pytest.mark.parametrize("seed,k,f", [(1, 2, 3), (2, 4, 5), (3, 7, 4), (4, 5, 8)])
def test_inference_agrees_with_hmmlearn(seed, k, f):
    start, trans, emission, X, lengths = random_case(seed, k, f)
    ours, theirs = both(start, trans, emission)
    Xf = X.astype(float)
    assert ours.score(X, lengths) == pytest.approx(theirs.score(Xf, lengths), rel=1e-12, abs=1e-9)
    ll_o, post_o = ours.score_samples(X, lengths)
    ll_t, post_t = theirs.score_samples(Xf, lengths)
    assert ll_o == pytest.approx(ll_t, rel=1e-12, abs=1e-9)
    np.testing.assert_allclose(post_o, post_t, atol=1e-9)
    np.testing.assert_allclose(ours.predict_proba(X, lengths), theirs.predict_proba(Xf, lengths), atol=1e-9)
    lp_o, path_o = ours.decode(X, lengths)
    lp_t, path_t = theirs.decode(Xf, lengths)
    assert lp_o == pytest.approx(lp_t, rel=1e-12, abs=1e-9)
    np.testing.assert_array_equal(path_o, path_t)
    np.testing.assert_array_equal(ours.predict(X, lengths), theirs.predict(Xf, lengths))
    lp_o, path_o = ours.decode(X, lengths, algorithm="map")
    lp_t, path_t = theirs.decode(Xf, lengths, algorithm="map")
    np.testing.assert_array_equal(path_o, path_t)
    # hmmlearn 0.3.3 returns the sum of the largest posteriors as its "log
    # probability" here; ours is the sum of their logarithms.
    assert lp_t == pytest.approx(post_t.max(axis=1).sum(), rel=1e-12)
    assert lp_o == pytest.approx(np.log(post_t.max(axis=1)).sum(), rel=1e-9)


@pytest.mark.parametrize("seed,k,f", [(5, 3, 5), (6, 6, 4)])
def test_em_iterations_agree_with_hmmlearn(seed, k, f):
    start, trans, emission, X, lengths = random_case(seed, k, f)
    ours, theirs = both(start, trans, emission, n_iter=6)
    ours.fit(X, lengths)
    theirs.fit(X.astype(float), lengths)
    np.testing.assert_allclose(ours.startprob_, theirs.startprob_, atol=1e-9)
    np.testing.assert_allclose(ours.transmat_, theirs.transmat_, atol=1e-9)
    np.testing.assert_allclose(ours.emissionprob_, theirs.emissionprob_, atol=1e-9)
    np.testing.assert_allclose(ours.monitor_.history, theirs.monitor_.history, rtol=1e-12)
    assert ours.monitor_.iter == theirs.monitor_.iter == 6


def test_em_stops_where_hmmlearn_does():
    """hmmlearn's stopping rule: stop after the M-step whose gain is below
    tol. (A case where hmmlearn's emissions stay inside (0, 1): with an
    emission of exactly 0 or 1 its log-likelihood becomes NaN.)"""
    start, trans, emission, X, lengths = random_case(5, 3, 5)
    ours, theirs = both(start, trans, emission, n_iter=200, tol=1e-3)
    ours.fit(X, lengths)
    theirs.fit(X.astype(float), lengths)
    assert ours.monitor_.iter == theirs.monitor_.iter
    assert ours.monitor_.converged and theirs.monitor_.converged
    np.testing.assert_allclose(ours.emissionprob_, theirs.emissionprob_, atol=1e-9)


def test_params_and_init_params():
    start, trans, emission, X, lengths = random_case(8, 3, 4)
    m = sp.BernoulliHMM(3, n_iter=5, params="e", init_params="", emission_floor=0.0)
    m.startprob_, m.transmat_, m.emissionprob_ = start, trans, emission
    m.fit(X, lengths)
    np.testing.assert_array_equal(m.startprob_, start)
    np.testing.assert_array_equal(m.transmat_, trans)
    assert not np.allclose(m.emissionprob_, emission)
    # Only emissions initialised: start and transitions as set.
    m = sp.BernoulliHMM(3, n_iter=1, params="", init_params="e", random_state=1)
    m.startprob_, m.transmat_ = start, trans
    m.fit(X, lengths)
    np.testing.assert_array_equal(m.startprob_, start)
    with pytest.raises(ValueError, match="transmat_"):
        sp.BernoulliHMM(3, init_params="se").fit(X, lengths)
    # Restarts and seeds: the same seed, the same model.
    a = sp.BernoulliHMM(4, n_iter=20, n_restarts=3, random_state=9).fit(X, lengths)
    b = sp.BernoulliHMM(4, n_iter=20, n_restarts=3, random_state=9).fit(X, lengths)
    np.testing.assert_array_equal(a.emissionprob_, b.emissionprob_)
    assert a.n_features == 4 and a.emissionprob_.shape == (4, 4)
    two = sp.BernoulliHMM(4, n_iter=20, n_restarts=3, random_state=9, n_jobs=2).fit(X, lengths)
    np.testing.assert_array_equal(a.emissionprob_, two.emissionprob_)
    seg = sp.BernoulliHMM(4, n_iter=5, init="segmental", random_state=2).fit(X, lengths)
    assert np.isfinite(seg.score(X, lengths))
    x, states = seg.sample(50, random_state=3)
    assert x.shape == (50, 4) and set(np.unique(x)) <= {0, 1} and states.shape == (50,)


def write_csv(path, X, lengths, Y=None, names=()):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["sequence", "step"] + [f"f{j}" for j in range(X.shape[1])] + list(names))
        row = 0
        for i, n in enumerate(lengths):
            for t in range(n):
                w.writerow([i, t] + list(X[row]) + ([] if Y is None else list(Y[row])))
                row += 1


def test_model_files_round_trip_with_the_command(tmp_path):
    task = sp.Task.load(str(TASKS / "chair.toml"))
    X, lengths, Y = sp.simulate(task, 60, seed=4)
    # Python -> file -> the command.
    m = sp.BernoulliHMM(8, n_iter=15, random_state=1).fit(X, lengths)
    m.save(str(tmp_path / "py.json"))
    write_csv(tmp_path / "data.csv", X, lengths, Y, task.behaviours)
    out = subprocess.run([supportive_bin(), "score", str(tmp_path / "py.json"), str(tmp_path / "data.csv")],
                         capture_output=True, text=True, check=True).stdout.splitlines()
    cli = np.array([float(line.split(",")[1]) for line in out[1:]])
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    py = np.array([m.score(X[s:s + n]) for s, n in zip(starts, lengths)])
    np.testing.assert_allclose(cli, py, rtol=1e-12)
    # The command -> file -> Python, the same model.
    subprocess.run([supportive_bin(), "fit", str(tmp_path / "data.csv"), "--states", "6", "--max-iterations", "10",
                    "-o", str(tmp_path / "cli.json")], capture_output=True, check=True)
    loaded = sp.BernoulliHMM.load(str(tmp_path / "cli.json"))
    assert json.loads((tmp_path / "cli.json").read_text())["n_states"] == loaded.n_components == 6
    loaded.save(str(tmp_path / "again.json"))
    assert json.loads((tmp_path / "again.json").read_text()) == json.loads((tmp_path / "cli.json").read_text())
    # A leaves file from the command reads in Python, and the reverse.
    subprocess.run([supportive_bin(), "fit", str(tmp_path / "data.csv"), "--task", str(TASKS / "chair.toml"),
                    "--restarts", "1", "-o", str(tmp_path / "leaves.json")], capture_output=True, check=True)
    th = sp.TaskHMM.load(str(tmp_path / "leaves.json"), task)
    # The robust model by default (deviation states: 533 states, 73 strict).
    assert th.n_states == 533 and th.deviations is not None and th.behaviours is None
    th.label(X[:39], [13, 13, 13], Y[:39], task.behaviours).save(str(tmp_path / "labeled.json"))
    out = subprocess.run([supportive_bin(), "score", str(tmp_path / "labeled.json"), str(tmp_path / "data.csv"),
                          "--task", str(TASKS / "chair_transfer.toml")], capture_output=True, text=True, check=True)
    assert out.stdout.startswith("sequence,loglik\n0,")


def test_simulate_is_the_commands(tmp_path):
    task = sp.Task.load(str(TASKS / "bookshelf.toml"))
    subprocess.run([supportive_bin(), "simulate", "--task", str(TASKS / "bookshelf.toml"), "--sequences", "7",
                    "--seed", "3", "--frames", "1-3", "-o", str(tmp_path / "sim.csv")], capture_output=True, check=True)
    X, lengths, Y = sp.simulate(task, 7, seed=3, frames=(1, 3))
    rows = list(csv.reader(open(tmp_path / "sim.csv")))
    assert rows[0][7:] == task.behaviours
    body = np.array([[int(v) for v in r[2:]] for r in rows[1:]])
    np.testing.assert_array_equal(body[:, :5], X)
    np.testing.assert_array_equal(body[:, 5:], Y)
    assert lengths.sum() == len(X) and X.dtype == np.uint8
    assert task.trajectory_count == 32 and len(task.symmetries) == 3


def test_deviations_simulate_as_the_command_and_the_floor_knows_them(tmp_path):
    task = sp.Task.load(TASKS / "chair.toml")
    spec = {"pause": 0.05, "repeat": 0.05, "skip": 0.03, "foreign": 0.04, "swap": 0.05}
    text = ",".join(f"{k}={v}" for k, v in spec.items())
    subprocess.run([supportive_bin(), "simulate", "--task", str(TASKS / "chair.toml"), "--sequences", "40", "--seed", "4",
                    "--deviations", text, "--truth", str(tmp_path / "truth.csv"), "-o", str(tmp_path / "sim.csv")],
                   capture_output=True, check=True)
    X, lengths, Y, kinds = sp.simulate(task, 40, seed=4, deviations=spec, truth=True)
    body = np.array([[int(v) for v in r[2:]] for r in list(csv.reader(open(tmp_path / "sim.csv")))[1:]])
    np.testing.assert_array_equal(body[:, :5], X)
    np.testing.assert_array_equal(body[:, 5:], Y)
    truth = list(csv.DictReader(open(tmp_path / "truth.csv")))
    assert [r["kind"] for r in truth] == list(kinds)
    assert {"pause", "repeat", "foreign", "swap"} <= set(kinds) and (lengths != 13).any()
    # Pauses and foreign actions carry no behaviour.
    assert not Y[np.isin(kinds, ["pause", "foreign", "start"])].any()
    # The floor that knows the rates beats the strict one on such data.
    sigs = sp.signatures(task, 5, seed=4)
    X, lengths, Y = sp.simulate(task, 200, seed=5, signatures=sigs, deviations=0.2)

    def errors(floor):
        P = floor.predict_proba(X, lengths)
        keep = ~np.isnan(P[:, 0])
        return sp.count_errors(sp.decide(P)[keep], Y[keep]) / len(lengths)

    aware, strict = errors(sp.BayesFloor(task, sigs, deviations=0.2)), errors(sp.BayesFloor(task, sigs))
    assert aware < strict - 0.5, (aware, strict)
    for bad, says in [({"wander": 0.1}, "not a kind"), ({"pause": 0.7, "skip": 0.6}, "add up to"), ("x", "deviations")]:
        with pytest.raises(ValueError, match=says):
            sp.simulate(task, 1, deviations=bad)


def test_behaviours_online_equal_offline_and_errors():
    task = sp.Task.load(str(TASKS / "chair.toml"))
    X, lengths, Y = sp.simulate(task, 100, seed=2)
    m = sp.BernoulliHMM(16, n_iter=30, init="segmental", random_state=1).fit(X, lengths)
    bm = sp.BehaviourModel.fit(m, X[:65], [13] * 5, Y[:65], task.behaviours)
    assert bm.table.shape == (16, 5) and bm.behaviours == task.behaviours
    P = bm.predict_proba(X[:26], [13, 13], delay=1)
    assert np.isnan(P[0]).all() and np.isnan(P[13]).all() and not np.isnan(P[1:13]).any()
    online = bm.online(delay=1)
    for t in range(12):
        p = online.update(X[t])
        np.testing.assert_array_equal([p[b] for b in task.behaviours], P[t + 1])
    assert online.steps == 12
    online.reset()
    assert online.steps == 0
    offers = sp.decide(P)
    assert offers.dtype == bool and not offers[0].any()
    np.testing.assert_array_equal(bm.decide(X[:26], [13, 13]), offers)
    assert sp.count_errors(offers[1:13], Y[1:13]) >= 0
    floor = sp.BayesFloor(task, sp.signatures(task, 5, seed=2))
    F = floor.predict_proba(X[:13], [13])
    assert F.shape == (13, 5) and np.isnan(F[0]).all()
    # The floor makes fewer errors than no information.
    assert sp.count_errors(sp.decide(F)[1:], Y[1:13]) <= Y[1:13].sum()


def test_task_hmm_transfers():
    chair = sp.Task.load(str(TASKS / "chair.toml"))
    other = sp.Task.load(str(TASKS / "chair_transfer.toml"))
    X, lengths, Y = sp.simulate(chair, 300, seed=5)
    th = sp.TaskHMM.fit(chair, X, lengths).label(X[:39], [13, 13, 13], Y[:39], chair.behaviours)
    assert th.n_states == 533 and set(th.signatures) == set(chair.leaves)
    moved = th.on(other)
    Xt, lt, Yt = sp.simulate(other, 40, seed=5)
    P = moved.predict_proba(Xt, lt)
    floor = sp.BayesFloor(other, sp.signatures(other, 5, seed=5))
    F = floor.predict_proba(Xt, lt)
    keep = ~np.isnan(P[:, 0])
    errors = sp.count_errors(sp.decide(P)[keep], Yt[keep]) / 40
    floor_errors = sp.count_errors(sp.decide(F)[keep], Yt[keep]) / 40
    assert errors <= floor_errors + 0.5, (errors, floor_errors)
    online = moved.online()
    for t in range(13):
        p = online.update(Xt[t])
        if t < 12:
            np.testing.assert_allclose([p[b] for b in chair.behaviours], P[t + 1], rtol=1e-12)
    assert moved.decode(Xt[:13])[0] is None
    # Without the other order's file: its tree found from 30 of its
    # unlabeled trajectories, the same predictions.
    Xu, lu, _ = sp.simulate(other, 30, seed=5)
    found, moves = th.rearrange(chair, Xu, lu, name="found")
    assert found.name == "found" and moves == ["chair: sequential [assemble_top, mount_legs]"], moves
    assert int(found.trajectory_count) == int(other.trajectory_count)
    np.testing.assert_allclose(th.on(found).predict_proba(Xt, lt), P, rtol=1e-12)
    # With no tree at all: built up over the leaves from every order of
    # them, from 50 unlabeled trajectories; the same predictions.
    Xi, li, _ = sp.simulate(other, 50, seed=5)
    built, steps = th.induce_tree(Xi, li, name="built")
    assert built.name == "built" and len(steps) >= 8, steps
    assert int(built.trajectory_count) == int(other.trajectory_count)
    np.testing.assert_allclose(th.on(built).predict_proba(Xt, lt), P, rtol=1e-12)
    # A tree that tells leg 1 apart from the other legs: a warning names them.
    parts = (TASKS / "chair_parts.toml").read_text()
    broken = sp.Task.from_toml("root = \"c\"\n" + parts + "[nodes.c]\nsequential = [\"mount_leg_1\", \"rest\"]\n"
                               "[nodes.rest]\nparallel = [\"mount_leg_2\", \"mount_leg_3\", \"mount_leg_4\", \"assemble_top\"]\n")
    with pytest.warns(UserWarning, match="interchangeable"):
        th.on(broken)
    unknown = sp.Task.from_toml("root = \"r\"\n[leaves.paint]\n[nodes.r]\nsequential = [\"paint\"]\n")
    with pytest.raises(ValueError, match="paint"):
        th.on(unknown)


def test_task_induced_from_frames_alone():
    parts = ("[leaves.a]\n[leaves.b]\n[leaves.c]\n[leaves.d]\n[leaves.e]\n[leaves.f]\n"
             "[nodes.ab]\nsequential = [\"a\", \"b\"]\n[nodes.cd]\nsequential = [\"c\", \"d\"]\n"
             "[nodes.abcd]\nparallel = [\"ab\", \"cd\"]\n[nodes.ef]\nparallel = [\"e\", \"f\"]\n")
    truth = sp.Task.from_toml("name = \"t\"\nroot = \"r\"\n" + parts + "[nodes.r]\nsequential = [\"abcd\", \"ef\"]\n")
    X, lengths, _ = sp.simulate(truth, 300, features=6, seed=5)
    task, model = sp.Task.induce(X, lengths, n_leaves=6, name="found", random_state=2)
    assert task.name == "found" and sorted(task.leaves) == [f"leaf_{i}" for i in range(1, 7)]
    assert int(task.trajectory_count) == int(truth.trajectory_count)
    # As probable as the true tree's own fit (the strict model, as induced).
    fitted = sp.TaskHMM.fit(truth, X, lengths, random_state=2, deviations=False)
    assert abs(model.score(X, lengths) - fitted.score(X, lengths)) < 1e-6 * abs(fitted.score(X, lengths))
    with pytest.raises(ValueError, match="no leaves"):
        sp.Task.induce(X, lengths, n_leaves=0)
    # How many leaves, chosen by BIC among 5 to 7: the true six.
    chosen, _ = sp.Task.induce(X[: int(sum(lengths[:60]))], lengths[:60], n_leaves=(5, 7), random_state=2)
    assert len(chosen.leaves) == 6
    with pytest.raises(ValueError, match="a pair"):
        sp.Task.induce(X, lengths, n_leaves="six")
    with pytest.raises(ValueError, match="leaf counts 7..=5"):
        sp.Task.induce(X, lengths, n_leaves=(7, 5))
    # Every recording ends with the task done; none cut after three frames.
    assert all(model.finished(X, lengths))
    cut = np.concatenate([X[int(s): int(s) + 3] for s in np.cumsum(np.r_[0, lengths[:-1]])])
    assert not any(model.finished(cut, [3] * len(lengths)))


def test_task_hmm_phase_durations():
    chair = sp.Task.load(str(TASKS / "chair.toml"))
    X, lengths, _ = sp.simulate(chair, 30, seed=6, frames=(20, 40))
    th = sp.TaskHMM.fit(chair, X, lengths, n_restarts=1, n_iter=40)
    # Long leaves: the default picks phases (docs: `Durations::Auto`).
    assert th.duration_kind == "phases"
    assert all(len(v) == 8 for v in th.durations.values())
    means = sorted(th.mean_frames.values())
    assert all(abs(m - 30) < 5 for m in means[:10]), means
    three = sp.TaskHMM.fit(chair, X, lengths, duration_states="phases:3", n_restarts=1, n_iter=5)
    assert three.duration_kind == "phases" and all(len(v) == 3 for v in three.durations.values())
    counts = sp.TaskHMM.fit(chair, X, lengths, duration_states=4, n_restarts=1, n_iter=5)
    assert counts.duration_kind == "counts"
    with pytest.raises(ValueError, match="phases:0"):
        sp.TaskHMM.fit(chair, X, lengths, duration_states="phases:0")


def test_horizons():
    chair = sp.Task.load(str(TASKS / "chair.toml"))
    X, lengths, Y = sp.simulate(chair, 40, seed=7, frames=(3, 6))
    th = sp.TaskHMM.fit(chair, X, lengths, n_restarts=1, n_iter=20).label(X, lengths, Y, chair.behaviours)
    floor = sp.BayesFloor(chair, sp.signatures(chair, 5, seed=7), frames=(3, 6))
    for model in (th, floor):
        P1 = model.predict_within(X, lengths, horizon=1)
        D1 = model.predict_proba(X, lengths, delay=1)
        # A sequence's last frame has no horizon.
        ends = np.cumsum(lengths) - 1
        assert np.isnan(P1[ends]).all()
        keep = np.setdiff1d(np.arange(len(X)), ends)
        if model is th:
            # Read as going on after the task, a horizon of one frame is the
            # prediction of delay 1, one row earlier. Read as ending with it
            # (the default), the horizon conditions on the task going on now
            # and counts its ending at the next frame as nothing due, the
            # delay on its going on then: one factor per row, at most 1.
            open1 = model.predict_within(X, lengths, horizon=1, ending="open")
            np.testing.assert_allclose(open1[keep], model.predict_proba(X, lengths, delay=1, ending="open")[keep + 1],
                                       atol=1e-12)
            # The factor, from each row's largest probability.
            D = D1[keep + 1]
            top = np.argmax(D, axis=1)
            rows = np.arange(len(D))
            factor = P1[keep][rows, top] / D[rows, top]
            assert (factor <= 1 + 1e-12).all() and factor.min() < 0.99
            np.testing.assert_allclose(P1[keep], D * factor[:, None], rtol=0, atol=1e-12)
        P5 = model.predict_within(X, lengths, horizon=5)
        # Due within five frames is at least as likely as within one.
        assert (P5[keep] >= P1[keep] - 1e-12).all()
    truth = sp.due_within(Y, lengths, horizon=5)
    assert truth.shape == Y.shape and truth.dtype == bool and not truth[ends].any()
    np.testing.assert_array_equal(truth[0], Y[1:6].any(axis=0))
    P = floor.predict_within(X, lengths, horizon=5)
    errors = sp.count_errors(sp.decide(P[keep]), truth[keep])
    assert errors < sp.count_errors(np.zeros_like(truth[keep]), truth[keep])


def test_errors_per_leaf_step():
    chair = sp.Task.load(str(TASKS / "chair.toml"))
    X, lengths, Y, kinds, steps = sp.simulate(chair, 6, seed=3, frames=(2, 5), deviations={"pause": 0.3}, truth=True, steps=True)
    assert steps.dtype == np.int64 and len(steps) == len(X)
    # The start row and the pauses carry no step; every step frame does.
    np.testing.assert_array_equal(steps == -1, np.isin(kinds, ["start", "pause"]))
    w = sp.per_step_weights(steps, lengths)
    # By hand: each run of equal steps within a sequence weighs 1 in all.
    at, want = 0, []
    for n in lengths:
        seq = steps[at : at + n]
        runs = np.flatnonzero(np.diff(seq)) + 1
        for run in np.split(seq, runs):
            want += [1.0 / len(run)] * len(run)
        at += n
    np.testing.assert_allclose(w, want)
    assert sp.per_step_weights([4, 4, 4, 7, 7, 4], [4, 2]).tolist() == [1 / 3, 1 / 3, 1 / 3, 1.0, 1.0, 1.0]
    offers = np.zeros_like(Y, dtype=bool)
    assert sp.count_errors(offers, Y) == Y.sum()
    got = sp.count_errors(offers, Y, weights=w)
    assert isinstance(got, float) and abs(got - float((Y.sum(axis=1) * w).sum())) < 1e-9
    with pytest.raises(ValueError, match="weights"):
        sp.count_errors(offers, Y, weights=w[:-1])


def test_bad_input_raises_value_error_naming_the_problem(tmp_path):
    task = sp.Task.load(str(TASKS / "chair.toml"))
    X, lengths, Y = sp.simulate(task, 10, seed=1)
    m = sp.BernoulliHMM(4, n_iter=3, random_state=0).fit(X, lengths)
    bad = X.astype(float)
    bad[3, 2] = 2.0
    with pytest.raises(ValueError, match=r"X\[3, 2\] = 2"):
        m.score(bad, lengths)
    bad[3, 2] = np.nan
    with pytest.raises(ValueError, match=r"X\[3, 2\] is NaN"):
        m.fit(bad, lengths)
    with pytest.raises(ValueError, match="dtype"):
        m.score(X.astype(complex), lengths)
    with pytest.raises(ValueError, match="dtype"):
        m.score(np.array([["a", "b"]]))
    with pytest.raises(ValueError, match="2-D"):
        m.score(X[0])
    with pytest.raises(ValueError, match="lengths sum to 129, but X has 130 rows"):
        m.score(X, list(lengths[:-1]) + [12])
    with pytest.raises(ValueError, match="lengths"):
        m.score(X, [0] + list(lengths))
    with pytest.raises(ValueError, match="5 features|features"):
        m.score(X[:, :3], lengths)
    with pytest.raises(ValueError, match="algorithm"):
        m.decode(X, lengths, algorithm="beam")
    with pytest.raises(ValueError, match="init"):
        sp.BernoulliHMM(3, init="magic").fit(X, lengths)
    with pytest.raises(ValueError, match="params"):
        sp.BernoulliHMM(3, params="sx").fit(X, lengths)
    with pytest.raises(AttributeError, match="fit"):
        sp.BernoulliHMM(3).score(X, lengths)
    hand = sp.BernoulliHMM(2, init_params="")
    hand.startprob_ = [0.5, 0.6]
    hand.transmat_ = [[0.5, 0.5], [0.5, 0.5]]
    hand.emissionprob_ = np.full((2, 5), 0.5)
    with pytest.raises(ValueError, match="start"):
        hand.score(X, lengths)
    with pytest.raises(ValueError, match="square"):
        hand.transmat_ = [[0.5, 0.5]]
    with pytest.raises(ValueError, match="Y has 129 rows"):
        sp.BehaviourModel.fit(m, X, lengths, Y[:-1], task.behaviours)
    with pytest.raises(ValueError, match="columns"):
        sp.BehaviourModel.fit(m, X, lengths, Y, task.behaviours[:3])
    online = sp.BehaviourModel.fit(m, X, lengths, Y, task.behaviours).online()
    with pytest.raises(ValueError, match="frame has 4 features"):
        online.update([0, 1, 0, 1])
    with pytest.raises(ValueError, match=r"frame\[1\] = 3"):
        online.update([0, 3, 0, 1, 0])
    with pytest.raises(FileNotFoundError, match="nowhere.toml"):
        sp.Task.load(str(tmp_path / "nowhere.toml"))
    (tmp_path / "bad.toml").write_text("root = \"r\"\n[nodes.r]\nsequential = [\"missing\"]\n")
    with pytest.raises(ValueError, match=r"bad.toml:3:\d+: `missing` is not a defined leaf or node"):
        sp.Task.load(str(tmp_path / "bad.toml"))
    (tmp_path / "model.json").write_text('{"format": "hmm-core/bernoulli-hmm", "version": 1')
    with pytest.raises(ValueError, match="model.json"):
        sp.BernoulliHMM.load(str(tmp_path / "model.json"))
    with pytest.raises(ValueError, match="frames"):
        sp.simulate(task, 3, frames=(3, 1))
    with pytest.raises(ValueError, match="behaviours"):
        sp.TaskHMM.fit(task, X, lengths).predict_proba(X, lengths)


def test_example_reproduces_a_cell_of_figure_1():
    example = ROOT / "crates" / "python" / "examples" / "figure1_cell.py"
    out = subprocess.run([sys.executable, str(example), "--runs", "2"], capture_output=True, text=True, check=True)
    assert "K = 32, 10 demos" in out.stdout and "Bayes floor" in out.stdout


def test_behaviour_rules_and_kinds_label_the_data():
    """`first_of` and `last_leaf` rules and kinds, through a task from text:
    exact signatures make each frame's leaf readable, and the labels are
    counted here from the leaf sequence."""
    task = sp.Task.from_toml(
        """
root = "t"
[leaves.a]
signature = [1.0, 0.0, 0.0]
[leaves.b]
[leaves.c]
behaviours = ["z"]
signature = [0.0, 0.0, 1.0]
[nodes.t]
parallel = ["a", "b", "c"]
[behaviours.x]
first_of = ["a", "b"]
[behaviours.y]
last_leaf = true
[kinds]
ab = ["a", "b"]
"""
    )
    assert task.behaviours == ["x", "y", "z"]
    sigs = sp.signatures(task, features=3, seed=5)
    np.testing.assert_array_equal(sigs["b"], sigs["a"])  # one kind, one signature: a's fixed one
    X, lengths, Y = sp.simulate(task, 40, features=3, seed=5, start_row=False)
    assert list(lengths) == [3] * 40
    for i in range(40):
        x, y = X[3 * i : 3 * i + 3], Y[3 * i : 3 * i + 3]
        is_c = x[:, 2] == 1
        first_ab = int(np.argmax(~is_c))  # the first of a and b executed
        want = np.zeros((3, 3), dtype=np.uint8)
        want[first_ab, 0] = 1
        want[2, 1] = 1
        want[is_c, 2] = 1
        np.testing.assert_array_equal(y, want, err_msg=f"trajectory {i}")
    with pytest.raises(ValueError, match="needs `first_of"):
        sp.Task.from_toml('root = "a"\n[leaves.a]\n[behaviours.x]\n')


def test_the_robust_task_model_learns_rates_and_decodes_deviations():
    task = sp.Task.load(TASKS / "chair.toml")
    sigs = sp.signatures(task, 5, seed=6)
    X, lengths, Y = sp.simulate(task, 200, seed=6, signatures=sigs, deviations=0.15)
    robust = sp.TaskHMM.fit(task, X, lengths, n_restarts=2, n_iter=40, ending="open")
    assert sp.TaskHMM.fit(task, X[:130], [13] * 10, deviations=False).deviations is None
    assert sp.TaskHMM.fit(task, X[:130], [13] * 10, n_restarts=1, n_iter=5).deviations is not None
    rates = robust.deviations
    assert set(rates) == {"pause", "repeat", "skip", "foreign", "swap"}
    assert 0.05 < sum(rates.values()) < 0.3, rates
    n = lengths[:20].sum()
    labeled = robust.label(X[:n], lengths[:20], Y[:n], task.behaviours)
    Xt, Lt, Yt, kinds = sp.simulate(task, 30, seed=7, signatures=sigs, deviations=0.15, truth=True)
    frames = labeled.decode(Xt, Lt, kinds=True)
    assert len(frames) == len(Xt)
    said = {k for k, _, _ in frames}
    assert "start" in said and "step" in said and said <= {"start", "step", "repeat", "pause", "foreign", "swap", "end"}
    assert [leaf for _, leaf, _ in frames] == labeled.decode(Xt, Lt)
    P = labeled.predict_proba(Xt, Lt)
    keep = ~np.isnan(P[:, 0])
    assert sp.count_errors(sp.decide(P)[keep], Yt[keep]) / len(Lt) < 7.0
    # Recordings read as going on after the task: the same where the task
    # cannot be over yet (the first frames), other rows where it may be.
    P_open = labeled.predict_proba(Xt, Lt, ending="open")
    np.testing.assert_allclose(P_open[1:4], P[1:4], rtol=0, atol=1e-6)
    assert np.nanmax(np.abs(P_open - P)) > 1e-3
    stream = labeled.online(ending="open")
    for t, frame in enumerate(Xt[: Lt[0] - 1]):
        got = stream.update(frame)
        np.testing.assert_allclose([got[b] for b in task.behaviours], P_open[t + 1], rtol=0, atol=1e-9)
    with pytest.raises(ValueError, match="ending"):
        labeled.predict_proba(Xt, Lt, ending="later")
    # Fitted as recordings that each hold one whole task (the default):
    # other rates, still a rate per kind.
    whole = sp.TaskHMM.fit(task, X, lengths, n_restarts=2, n_iter=40)
    assert set(whole.deviations) == set(rates) and whole.deviations != rates
    assert 0.05 < sum(whole.deviations.values()) < 0.3, whole.deviations
    with pytest.raises(ValueError, match="ending"):
        sp.TaskHMM.fit(task, X, lengths, deviations=True, ending="later")
    online = labeled.online()
    assert online.deviation() is None
    for frame in Xt[: Lt[0]]:
        online.update(frame)
        p, kind = online.deviation()
        assert 0.0 <= p <= 1.0 and kind in {"step", "repeat", "pause", "foreign", "swap"}
    strict = sp.TaskHMM.fit(task, X[:130], [13] * 10, deviations=False).label(X[:130], [13] * 10, Y[:130], task.behaviours).online()
    strict.update(X[0])
    assert strict.deviation() is None


def test_a_robust_model_adapts_to_another_person():
    task = sp.Task.load(TASKS / "chair.toml")
    sigs = sp.signatures(task, 5, seed=8)
    X, lengths, Y = sp.simulate(task, 200, seed=8, signatures=sigs)
    clean = sp.TaskHMM.fit(task, X, lengths, deviations=True, n_restarts=1, n_iter=30)
    n = lengths[:10].sum()
    labeled = clean.label(X[:n], lengths[:10], Y[:n], task.behaviours)
    Xd, Ld, _ = sp.simulate(task, 50, seed=9, signatures=sigs, deviations=0.2)
    adapted = labeled.adapt(task, Xd, Ld, n_iter=40)
    assert sum(clean.deviations.values()) < 0.06
    assert abs(sum(adapted.deviations.values()) - 0.2) < 0.08, adapted.deviations
    for leaf, sig in clean.signatures.items():
        np.testing.assert_array_equal(sig, adapted.signatures[leaf])
    assert adapted.behaviours == labeled.behaviours
    with pytest.raises(ValueError, match="no deviation states"):
        sp.TaskHMM.fit(task, X[:130], [13] * 10, deviations=False).adapt(task, Xd, Ld)
