"""EM iterations of hmmlearn's GaussianHMM on the paper's shape (500
sequences x 13 frames x 5 continuous features), for docs/PERFORMANCE.md
beside `cargo run --release -p hmm-core --example gaussian_em`: prints
milliseconds per EM iteration (the median of 5 fits of 3 iterations each,
from a fixed model, hmmlearn's default "log" implementation). With
``--supportive``, the same for ``supportive.GaussianHMM`` (the Python
package, one thread), from the same model.

    pip install hmmlearn==0.3.3
    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 python3 docs/bench/gaussian_em.py diag 16 128
    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 python3 docs/bench/gaussian_em.py --supportive diag 16 128

Not run by CI.
"""

import sys
import time

import numpy as np
from hmmlearn.hmm import GaussianHMM


def model(k, cov, rs, cls=GaussianHMM):
    m = cls(n_components=k, covariance_type=cov, n_iter=3, tol=-np.inf, init_params="", params="stmc")
    m.startprob_ = np.full(k, 1.0 / k)
    m.transmat_ = np.where(np.eye(k) > 0, 0.5, 0.5 / (k - 1))
    m.means_ = rs.uniform(-2, 2, (k, 5))
    if cov == "diag":
        m.covars_ = rs.uniform(0.5, 1.5, (k, 5))
    else:
        c = [np.full((5, 5), 0.3 * rs.uniform()) + np.diag(rs.uniform(0.5, 1.5, 5)) for _ in range(k)]
        m.covars_ = np.array(c)
    return m


def main():
    args = [a for a in sys.argv[1:] if a != "--supportive"]
    cls, name = GaussianHMM, "hmmlearn"
    if "--supportive" in sys.argv:
        import supportive

        cls, name = supportive.GaussianHMM, "supportive"
    cov = args[0] if args else "diag"
    ks = [int(a) for a in args[1:]] or [16, 128]
    rs = np.random.default_rng(2)
    truth = model(8, cov, rs)
    X = np.concatenate([truth.sample(13, random_state=i)[0] for i in range(500)])
    lengths = [13] * 500
    for k in ks:
        times = []
        for _ in range(5):
            m = model(k, cov, np.random.default_rng(3), cls)
            t0 = time.perf_counter()
            m.fit(X, lengths)
            times.append((time.perf_counter() - t0) / 3)
        print(f"{name} {cov} K = {k}: {1e3 * sorted(times)[2]:.2f} ms per iteration")


if __name__ == "__main__":
    main()
