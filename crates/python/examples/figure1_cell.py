"""One cell of the paper's Figure 1 from Python: K = 32 hidden states, 10
labeled demos, 500 unlabeled training trajectories of the chair, errors on
50 fresh test trajectories per run, beside the Bayes floor and the
task-structured model.

    python crates/python/examples/figure1_cell.py [--runs 10]

The paper reads about 2.7 errors at this cell (its Figure 1); the Rust
experiment (`cargo xtask experiment configs/figure1.toml`) gives 1.75 with its
own seeds. This script draws its own, so its numbers differ a little.
"""

import argparse
import pathlib

import numpy as np

import supportive as sp

TASKS = pathlib.Path(__file__).resolve().parents[3] / "configs" / "tasks"


def errors(P, Y):
    """Mean FP + FN per trajectory over the predicted rows (NaN rows left out)."""
    keep = ~np.isnan(P[:, 0])
    return sp.count_errors(sp.decide(P)[keep], Y[keep])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--states", type=int, default=32)
    ap.add_argument("--demos", type=int, default=10)
    args = ap.parse_args()
    chair = sp.Task.load(str(TASKS / "chair.toml"))
    names = chair.behaviours
    hmm_e, floor_e, task_e = [], [], []
    for run in range(args.runs):
        sigs = sp.signatures(chair, 5, seed=run)
        X, lengths, Y = sp.simulate(chair, 500, seed=run, signatures=sigs)
        Xt, lt, Yt = sp.simulate(chair, 50, seed=10_000 + run, signatures=sigs)
        # Demos: drawn with replacement from the training trajectories.
        starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
        pick = np.random.default_rng(run).integers(0, len(lengths), args.demos)
        rows = np.concatenate([np.arange(starts[i], starts[i] + lengths[i]) for i in pick])
        hmm = sp.BernoulliHMM(args.states, n_iter=100, init="segmental", random_state=run).fit(X, lengths)
        bm = sp.BehaviourModel.fit(hmm, X[rows], lengths[pick], Y[rows], names)
        hmm_e.append(errors(bm.predict_proba(Xt, lt), Yt) / len(lt))
        floor_e.append(errors(sp.BayesFloor(chair, sigs).predict_proba(Xt, lt), Yt) / len(lt))
        th = sp.TaskHMM.fit(chair, X, lengths).label(X[rows], lengths[pick], Y[rows], names)
        task_e.append(errors(th.predict_proba(Xt, lt), Yt) / len(lt))
    print(f"K = {args.states}, {args.demos} demos, {args.runs} runs, mean errors per test trajectory:")
    print(f"  HMM          {np.mean(hmm_e):.2f} (sd {np.std(hmm_e, ddof=1) if args.runs > 1 else 0:.2f})")
    print(f"  task_hmm     {np.mean(task_e):.2f}")
    print(f"  Bayes floor  {np.mean(floor_e):.2f}")
    print("  paper        about 2.7 (Figure 1); cargo xtask experiment configs/figure1.toml: 1.75")


if __name__ == "__main__":
    main()
