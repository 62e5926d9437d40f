"""pm4py's Inductive Miner (IM, and IMf with a noise threshold) on the logs
of `cargo run --release -p htm --example induce_bench -- ... --dump FILE`:
the fraction of logs whose discovered process tree allows exactly the true
trajectories (the language of the tree, its parallel operator interleaving
as pm4py defines it; a loop makes the language infinite, never exact), and
the mean precision and recall of that language against the true set.

    python3 -m venv venv && venv/bin/pip install pm4py
    venv/bin/python docs/bench/induce_pm4py.py FILE [NOISE_THRESHOLD]

Not run by CI.
"""

import itertools
import json
import sys
import time

import pandas as pd
import pm4py
from pm4py.objects.process_tree.obj import Operator

CAP = 20000  # most traces enumerated per subtree


class Infinite(Exception):
    pass


def shuffles(a, b):
    if not a:
        yield b
        return
    if not b:
        yield a
        return
    for rest in shuffles(a[1:], b):
        yield (a[0],) + rest
    for rest in shuffles(a, b[1:]):
        yield (b[0],) + rest


def language(tree):
    """The set of traces of a pm4py process tree (Infinite with a loop)."""
    if tree.operator is None:
        return {()} if tree.label is None else {(tree.label,)}
    kids = [language(c) for c in tree.children]
    if tree.operator == Operator.SEQUENCE:
        out = {()}
        for k in kids:
            out = {a + b for a in out for b in k}
    elif tree.operator == Operator.XOR:
        out = set().union(*kids)
    elif tree.operator == Operator.PARALLEL:
        out = {()}
        for k in kids:
            out = {s for a in out for b in k for s in shuffles(a, b)}
            if len(out) > CAP:
                raise Infinite
    elif tree.operator == Operator.LOOP:
        raise Infinite
    else:  # OR and others: treat as not exact
        raise Infinite
    if len(out) > CAP:
        raise Infinite
    return out


def main():
    path = sys.argv[1]
    noise = float(sys.argv[2]) if len(sys.argv) > 2 else 0.0
    exact, prec, rec, n, secs = 0, 0.0, 0.0, 0, 0.0
    for line in open(path):
        case = json.loads(line)
        rows = [(str(i), leaf, pd.Timestamp(2020, 1, 1) + pd.Timedelta(seconds=j))
                for i, t in enumerate(case["log"]) for j, leaf in enumerate(t)]
        df = pd.DataFrame(rows, columns=["case:concept:name", "concept:name", "time:timestamp"])
        t0 = time.perf_counter()
        tree = pm4py.discover_process_tree_inductive(df, noise_threshold=noise)
        secs += time.perf_counter() - t0
        truth = {tuple(t) for t in case["truth"]}
        n += 1
        try:
            got = language(tree)
        except Infinite:
            continue
        exact += got == truth
        inter = len(got & truth)
        prec += inter / len(got) if got else 0.0
        rec += inter / len(truth)
    print(f"pm4py {pm4py.__version__} inductive miner, noise_threshold {noise}: {n} logs, exact {100 * exact / n:.1f} %, "
          f"precision {prec / n:.3f}, recall {rec / n:.3f} (infinite languages count 0), {1e3 * secs / n:.1f} ms per log")


if __name__ == "__main__":
    main()
