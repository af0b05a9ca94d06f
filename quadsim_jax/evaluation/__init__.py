"""Evaluation: the paper's step test and its robust battery, tables and figures."""

from quadsim_jax.evaluation.figures import (
    attitude_frames,
    attitude_gif,
    plot_responses,
    response_figure,
    step_response_figure,
    training_curve_figure,
)
from quadsim_jax.evaluation.paper import (
    ALL_VARIANTS,
    EvalResult,
    PolicyLike,
    check_memory,
    evaluate,
    evaluate_population,
    evaluate_robust,
    evaluate_robust_population,
    members,
    memory_needed,
    paper_envs,
    resolve_policy,
    robust_envs,
)
from quadsim_jax.evaluation.tables import FLAGS, markdown, summarize, write_tables

__all__ = [
    "ALL_VARIANTS",
    "FLAGS",
    "EvalResult",
    "PolicyLike",
    "attitude_frames",
    "attitude_gif",
    "check_memory",
    "evaluate",
    "evaluate_population",
    "evaluate_robust",
    "evaluate_robust_population",
    "markdown",
    "members",
    "memory_needed",
    "paper_envs",
    "plot_responses",
    "resolve_policy",
    "response_figure",
    "robust_envs",
    "step_response_figure",
    "summarize",
    "training_curve_figure",
    "write_tables",
]
