"""EM iterations of dynamax's DiagonalGaussianHMM on the paper's shape (500
sequences x 13 frames x 5 continuous features), from the same data and the
same starting model as docs/bench/gaussian_em.py (which times hmmlearn and
``supportive.GaussianHMM``): prints milliseconds per EM iteration.

dynamax compiles its EM loop (``jax.jit`` of a ``lax.scan``) at every call of
``fit_em``, so a call costs a compilation plus its iterations: the time per
iteration is the difference between calls of ``SHORT`` and ``LONG``
iterations over ``LONG - SHORT`` (medians of 3 calls each), the compilation
reported apart. One thread: run under ``taskset -c 0`` with the XLA flags
below. dynamax's M-step uses its normal-inverse-gamma prior (its defaults);
the cost of an iteration does not depend on the prior.

    pip install dynamax hmmlearn==0.3.3
    XLA_FLAGS="--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1" \\
        taskset -c 0 python3 docs/bench/gaussian_em_dynamax.py 16 128

Not run by CI.
"""

import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
from dynamax.hidden_markov_model import DiagonalGaussianHMM

from hmmlearn.hmm import GaussianHMM


SHORT, LONG = 3, 23


def model(k, rs):
    """gaussian_em.py's `model` for diagonal covariances (the same draws)."""
    m = GaussianHMM(n_components=k, covariance_type="diag", init_params="")
    m.n_features = 5
    m.startprob_ = np.full(k, 1.0 / k)
    m.transmat_ = np.where(np.eye(k) > 0, 0.5, 0.5 / (k - 1))
    m.means_ = rs.uniform(-2, 2, (k, 5))
    m.covars_ = rs.uniform(0.5, 1.5, (k, 5))
    return m


def main():
    jax.config.update("jax_enable_x64", True)
    ks = [int(a) for a in sys.argv[1:]] or [16, 128]
    rs = np.random.default_rng(2)
    truth = model(8, rs)
    X = np.stack([truth.sample(13, random_state=i)[0] for i in range(500)])
    for k in ks:
        start = model(k, np.random.default_rng(3))
        hmm = DiagonalGaussianHMM(k, 5)
        params, props = hmm.initialize(
            initial_probs=jnp.asarray(start.startprob_),
            transition_matrix=jnp.asarray(start.transmat_),
            emission_means=jnp.asarray(start.means_),
            emission_scale_diags=jnp.sqrt(jnp.asarray(start._covars_)),
        )
        emissions = jnp.asarray(X)

        def timed(n):
            t0 = time.perf_counter()
            out, lps = hmm.fit_em(params, props, emissions, num_iters=n, verbose=False)
            jax.block_until_ready(lps)
            return time.perf_counter() - t0

        timed(SHORT)  # warm the caches of everything but the loop itself
        short = sorted(timed(SHORT) for _ in range(3))[1]
        long = sorted(timed(LONG) for _ in range(3))[1]
        per = (long - short) / (LONG - SHORT)
        print(f"dynamax diag K = {k}: {1e3 * per:.2f} ms per iteration "
              f"(a call of {SHORT} iterations: {1e3 * short:.0f} ms, compilation included)")


if __name__ == "__main__":
    main()
