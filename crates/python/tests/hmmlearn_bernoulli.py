"""A Bernoulli emission for hmmlearn 0.3.3, written as hmmlearn documents
custom emissions (as in docs/bench/hmmlearn_em.py): the reference the
package is tested against."""

import numpy as np
from hmmlearn.base import BaseHMM


class HmmlearnBernoulli(BaseHMM):
    """Conditionally independent Bernoulli features per state."""

    def _get_n_fit_scalars_per_param(self):
        nc, nf = self.n_components, self.n_features
        return {"s": nc - 1, "t": nc * (nc - 1), "e": nc * nf}

    def _init(self, X, lengths=None):
        super()._init(X, lengths)
        if self._needs_init("e", "emissionprob_"):
            rs = np.random.default_rng(7)
            self.emissionprob_ = rs.uniform(0.2, 0.8, (self.n_components, self.n_features))

    def _check(self):
        super()._check()
        self.n_features = self.emissionprob_.shape[1]

    def _compute_log_likelihood(self, X):
        p = self.emissionprob_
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
