"""Predicting supportive behaviours in human-robot collaboration.

Fast, exact HMMs with hmmlearn's API (:class:`BernoulliHMM`,
:class:`GaussianHMM`, :class:`CategoricalHMM`, :class:`PoissonHMM`; NaN in
``X`` marginalised as missing), the
paper's behaviour estimate (:class:`BehaviourModel`), hierarchical task models
and their simulation (:class:`Task`, :func:`simulate`, :class:`BayesFloor`),
and the task-structured HMM that carries what it learned to another
arrangement of a task's leaves (:class:`TaskHMM`).

All arrays are numpy arrays: ``X`` holds every frame of every sequence,
concatenated (``n_frames x n_features``; values 0 or 1 for the Bernoulli and
task models, reals, symbols or counts with NaN for missing values for the
other HMMs), and ``lengths`` the sequence lengths, as in hmmlearn. The computations run in Rust, without the
GIL. :mod:`supportive.io` reads recordings from ROS bags (``read_bag``).
"""

from . import io
from ._families import CategoricalHMM, GaussianHMM, PoissonHMM
from ._supportive import (
    BayesFloor,
    BehaviourModel,
    BernoulliHMM,
    ConvergenceMonitor,
    OnlinePredictor,
    Task,
    TaskHMM,
    TaskOnlinePredictor,
    __version__,
    count_errors,
    decide,
    due_within,
    per_step_weights,
    signatures,
    simulate,
)

__all__ = [
    "BayesFloor",
    "BehaviourModel",
    "BernoulliHMM",
    "CategoricalHMM",
    "ConvergenceMonitor",
    "GaussianHMM",
    "OnlinePredictor",
    "PoissonHMM",
    "Task",
    "TaskHMM",
    "TaskOnlinePredictor",
    "__version__",
    "count_errors",
    "decide",
    "due_within",
    "io",
    "per_step_weights",
    "signatures",
    "simulate",
]
