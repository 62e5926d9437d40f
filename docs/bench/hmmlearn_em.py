"""One EM iteration of hmmlearn on the paper's workload, for docs/PERFORMANCE.md.

hmmlearn has no Bernoulli emission model, so this is the subclass a Python
user would write (modelled on hmmlearn's own PoissonHMM). Workload as in
crates/hmm-core/benches/em.rs: 500 sequences x 13 frames x 5 binary
features. Prints milliseconds per EM iteration for each K and each of
hmmlearn's two forward-backward implementations ("log", its default, and
"scaling"), and the time of the Viterbi paths of all sequences.

    pip install hmmlearn==0.3.3
    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 python3 docs/bench/hmmlearn_em.py

With `--fixture PATH` it instead writes the Rust fixture of
crates/hmm-core/tests/hmmlearn.rs: a small data set of sequences of mixed
lengths, an initial model, and the log-likelihood trace and final model of
eight hmmlearn EM iterations from it ("scaling" and "log" agree to 1e-12).

Not run by CI (CI has only the Rust toolchain).
"""

import sys
import time

import numpy as np
from hmmlearn.base import BaseHMM


class BernoulliHMM(BaseHMM):
    """Conditionally independent Bernoulli features per state."""

    def _get_n_fit_scalars_per_param(self):
        nc, nf = self.n_components, self.n_features
        return {"s": nc - 1, "t": nc * (nc - 1), "e": nc * nf}

    def _init(self, X, lengths=None):
        super()._init(X, lengths)
        rs = np.random.default_rng(7)
        if self._needs_init("e", "emissionprob_"):
            self.emissionprob_ = rs.uniform(0.2, 0.8, (self.n_components, self.n_features))

    def _check(self):
        super()._check()
        self.n_features = self.emissionprob_.shape[1]

    def _compute_log_likelihood(self, X):
        p = np.clip(self.emissionprob_, 1e-6, 1 - 1e-6)
        return X @ np.log(p).T + (1 - X) @ np.log1p(-p).T

    def _compute_likelihood(self, X):
        return np.exp(self._compute_log_likelihood(X))

    def _initialize_sufficient_statistics(self):
        stats = super()._initialize_sufficient_statistics()
        stats["post"] = np.zeros(self.n_components)
        stats["obs"] = np.zeros((self.n_components, self.n_features))
        return stats

    def _accumulate_sufficient_statistics(self, stats, obs, lattice, posteriors, fwdlattice, bwdlattice):
        super()._accumulate_sufficient_statistics(stats, obs, lattice, posteriors, fwdlattice, bwdlattice)
        if "e" in self.params:
            stats["post"] += posteriors.sum(axis=0)
            stats["obs"] += posteriors.T @ obs

    def _do_mstep(self, stats):
        super()._do_mstep(stats)
        if "e" in self.params:
            self.emissionprob_ = stats["obs"] / np.maximum(stats["post"][:, None], 1e-300)

    def _generate_sample_from_state(self, state, random_state):
        return (random_state.random(self.n_features) < self.emissionprob_[state]).astype(float)


def rust_floats(name, values):
    body = ", ".join(repr(float(v)) for v in np.ravel(values))
    return f"pub const {name}: &[f64] = &[{body}];\n"


def fixture(path):
    rng = np.random.default_rng(2026)
    k, n_features, n_iter = 4, 5, 8
    lengths = [int(v) for v in rng.integers(1, 16, 40)]
    rates = np.array([0.1, 0.3, 0.5, 0.7, 0.9])
    # Sticky two-regime data, so that EM has structure to find.
    frames = []
    for length in lengths:
        regime = rng.integers(2)
        for _ in range(length):
            if rng.random() < 0.2:
                regime = 1 - regime
            p = rates if regime == 0 else rates[::-1]
            frames.append((rng.random(n_features) < p).astype(float))
    X = np.array(frames)
    start = rng.dirichlet(np.ones(k))
    trans = rng.dirichlet(np.ones(k), size=k)
    emission = rng.uniform(0.2, 0.8, (k, n_features))
    traces = []
    for impl in ["log", "scaling"]:
        m = BernoulliHMM(n_components=k, n_iter=n_iter, tol=-np.inf, params="ste", init_params="",
                         implementation=impl)
        m.startprob_, m.transmat_, m.emissionprob_ = start.copy(), trans.copy(), emission.copy()
        m.fit(X, lengths)
        traces.append((np.array(m.monitor_.history), m))
    (h_log, m_log), (h_sc, _) = traces
    assert np.allclose(h_log, h_sc, rtol=1e-12, atol=0), (h_log, h_sc)
    import hmmlearn
    with open(path, "w") as f:
        f.write(f"// Written by `python3 docs/bench/hmmlearn_em.py --fixture {path}`\n")
        f.write(f"// (hmmlearn {hmmlearn.__version__}, numpy {np.__version__}); do not edit.\n")
        f.write(f"pub const K: usize = {k};\npub const F: usize = {n_features};\n")
        f.write("pub const LENGTHS: &[usize] = &[" + ", ".join(map(str, lengths)) + "];\n")
        f.write("pub const FRAMES: &[u8] = &[" + ", ".join(str(int(v)) for v in X.ravel()) + "];\n")
        f.write(rust_floats("START", start))
        f.write(rust_floats("TRANSITIONS", trans))
        f.write(rust_floats("EMISSION", emission))
        f.write(rust_floats("LOG_LIKELIHOODS", h_log))
        f.write(rust_floats("FINAL_START", m_log.startprob_))
        f.write(rust_floats("FINAL_TRANSITIONS", m_log.transmat_))
        f.write(rust_floats("FINAL_EMISSION", m_log.emissionprob_))


def main():
    if sys.argv[1:2] == ["--fixture"]:
        fixture(sys.argv[2])
        return
    rng = np.random.default_rng(1)
    n_seqs, t_len, n_features = 500, 13, 5
    X = (rng.random((n_seqs * t_len, n_features)) < 0.4).astype(float)
    lengths = [t_len] * n_seqs
    iters = {4: 20, 16: 10, 64: 4, 128: 2}
    ks = [int(a) for a in sys.argv[1:]] or [4, 16, 64, 128]
    for k in ks:
        for impl in ["log", "scaling"]:
            m = BernoulliHMM(n_components=k, n_iter=iters[k], tol=-np.inf, params="ste", init_params="ste",
                             implementation=impl)
            t0 = time.perf_counter()
            m.fit(X, lengths)
            dt = time.perf_counter() - t0
            n = len(m.monitor_.history)
            print(f"K = {k:3d} {impl:8s}: {1e3 * dt / n:9.1f} ms per EM iteration ({n} iterations)", flush=True)
        # Viterbi paths of all 500 sequences (hmmlearn's C++ recursion), best of three.
        best = min(timed(lambda: m.decode(X, lengths, algorithm="viterbi")) for _ in range(3))
        print(f"K = {k:3d} viterbi : {1e3 * best:9.1f} ms for all sequences", flush=True)


def timed(f):
    t0 = time.perf_counter()
    f()
    return time.perf_counter() - t0


if __name__ == "__main__":
    main()
