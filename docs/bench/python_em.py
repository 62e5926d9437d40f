"""The Python package's EM against the Rust engine and hmmlearn, in one run,
for docs/PERFORMANCE.md.

Workload as in crates/hmm-core/benches/em.rs: 500 sequences x 13 frames x 5
binary features, one thread. Prints milliseconds per EM iteration, each as
(time of a fit of N iterations - time of a fit of 1) / (N - 1) on the same
data and from the same start, of `supportive.BernoulliHMM.fit`, of the Rust
engine through `supportive fit --threads 1` (the release build of the
command), and of hmmlearn 0.3.3's default ("log") with the Bernoulli
emission of crates/python/tests/hmmlearn_bernoulli.py.

    cargo xtask test --python    # or: pip install ./crates/python hmmlearn==0.3.3
    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 target/python-venv/bin/python docs/bench/python_em.py
"""

import pathlib
import re
import subprocess
import sys
import time

import numpy as np

import supportive as sp

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "crates" / "python" / "tests"))
from hmmlearn_bernoulli import HmmlearnBernoulli  # noqa: E402


def workload():
    truth = sp.BernoulliHMM(12, init_params="")
    rng = np.random.default_rng(42)
    truth.startprob_ = rng.dirichlet(np.ones(12))
    truth.transmat_ = rng.dirichlet(np.ones(12), size=12)
    truth.emissionprob_ = rng.uniform(0.0, 1.0, (12, 5))
    parts = [truth.sample(13, random_state=i)[0] for i in range(500)]
    return np.concatenate(parts), np.full(500, 13)


def timed(f, repeat=3):
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        f()
        best = min(best, time.perf_counter() - t0)
    return best


def rust_ms(csv_path, k, n):
    exe = ROOT / "target" / "release" / "supportive"
    def run(iters):
        subprocess.run([str(exe), "fit", str(csv_path), "--states", str(k), "--max-iterations", str(iters),
                        "--tolerance", "0", "--threads", "1", "--seed", "7", "--emission-floor", "0.000001",
                        "-o", str(csv_path.with_suffix(".json"))], capture_output=True, check=True)
    return 1e3 * (timed(lambda: run(n)) - timed(lambda: run(1))) / (n - 1)


def python_ms(X, lengths, k, n):
    def run(iters):
        sp.BernoulliHMM(k, n_iter=iters, tol=-np.inf, random_state=7, emission_floor=1e-6, n_jobs=1).fit(X, lengths)
    return 1e3 * (timed(lambda: run(n)) - timed(lambda: run(1))) / (n - 1)


def hmmlearn_ms(X, lengths, k, n):
    m = HmmlearnBernoulli(k, n_iter=n, tol=-np.inf, params="ste", init_params="stmc", random_state=7)
    rs = np.random.default_rng(7)
    m.emissionprob_ = rs.uniform(0.2, 0.8, (k, X.shape[1]))
    m.init_params = "st"
    t0 = time.perf_counter()
    m.fit(X.astype(float), lengths)
    return 1e3 * (time.perf_counter() - t0) / n


def main():
    X, lengths = workload()
    subprocess.run(["cargo", "build", "--quiet", "--release", "-p", "supportive-cli"], cwd=ROOT, check=True)
    csv_path = ROOT / "target" / "python_em.csv"
    with open(csv_path, "w") as f:
        f.write("sequence,step,f0,f1,f2,f3,f4\n")
        for i in range(len(lengths)):
            for t in range(13):
                f.write(f"{i},{t}," + ",".join(str(v) for v in X[13 * i + t]) + "\n")
    print("K, supportive.BernoulliHMM.fit ms/iteration, Rust (supportive fit) ms/iteration, ratio, hmmlearn (log) ms/iteration, hmmlearn / supportive")
    for k, n, hn in [(16, 201, 5), (128, 31, 2)]:
        py = python_ms(X, lengths, k, n)
        rust = rust_ms(csv_path, k, n)
        hl = hmmlearn_ms(X, lengths, k, hn)
        print(f"{k}, {py:.3f}, {rust:.3f}, {py / rust:.3f}, {hl:.1f}, {hl / py:.0f}x")


if __name__ == "__main__":
    main()
