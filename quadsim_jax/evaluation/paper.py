"""The paper's step test (Table 3) and its robust extension for any `Policy`.

- `evaluate(policy)`: the paper's test on the four variants, one episode each.
- `evaluate_robust(policy, num_episodes=...)`: random references, initial attitudes and noise seeds per variant.
- `evaluate_population` / `evaluate_robust_population`: the same for many policies of one network (`policy_of(p)`
  for each row `p` of stacked parameters, e.g. a study's seeds) in one compiled program per variant;
  `members(results)` splits their results per member.

Results are keyed by variant name (`quadsim_jax.variants`). A policy argument is a `Policy` or a factory
`env -> Policy` (for controllers built from an env's model). Metrics are those of
`quadsim_jax.evaluation.metrics.episode_metrics`: per axis (phi, theta, psi), their 3-axis means, and NaN for an episode
that terminated (diverged); computation time is the wall time of one compiled episode rollout (compilation
excluded), the median over `timing_repeats` calls.
"""

from __future__ import annotations

import collections
import functools
import statistics
import time
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from quadsim_jax import memory
from quadsim_jax import variants as variants_lib
from quadsim_jax.env import ACTION_SIZE, QuadSimEnv
from quadsim_jax.evaluation import metrics as metrics_lib
from quadsim_jax.evaluation.tables import summarize
from quadsim_jax.rollout import Policy, Trajectory, rollout, stateless
from quadsim_jax.variants import make_paper_eval

ALL_VARIANTS = variants_lib.NAMES

PolicyLike = Policy | Callable[[QuadSimEnv], Policy]


class EvalResult(NamedTuple):
    """Trajectories (batched in robust mode), per-episode metrics and their summary for one variant."""

    trajectory: Trajectory
    metrics: dict[str, np.ndarray]  # metric or flag -> () or (num_episodes,)
    summary: dict[str, tuple[float, float, int]]  # metric or flag fraction -> (mean, 95 % CI half-width, n)


def paper_envs(variants=ALL_VARIANTS, **env_kwargs: Any) -> dict[str, QuadSimEnv]:
    """The paper's evaluation env for each named variant; `env_kwargs` go to `make_paper_eval`."""
    return {v.name: make_paper_eval(v.nonlinear, v.stochastic, **env_kwargs) for v in variants_lib.select(variants)}


def robust_envs(variants=ALL_VARIANTS, **env_kwargs: Any) -> dict[str, QuadSimEnv]:
    """The paper's envs with a random reference and a random initial attitude at every reset."""
    kwargs = {"reference_mode": "random", "random_initial_attitude": True, **env_kwargs}
    return paper_envs(variants, **kwargs)


def resolve_policy(policy: PolicyLike, env: QuadSimEnv) -> Policy:
    """The `Policy` itself, or the one a factory builds for `env`."""
    if isinstance(policy, Policy):
        return policy
    if callable(policy):
        built = policy(env)
        if not isinstance(built, Policy):
            raise ValueError(f"policy factory must return a quadsim_jax.Policy; got {type(built).__name__}")
        return built
    raise ValueError(f"policy must be a quadsim_jax.Policy or a callable env -> Policy; got {type(policy).__name__}")


def evaluate(
    policy: PolicyLike,
    key: jax.Array | None = None,
    variants=ALL_VARIANTS,
    num_steps: int | None = None,
    timing_repeats: int = 3,
    env_kwargs: dict[str, Any] | None = None,
    progress: Callable[[str], None] | None = None,
) -> dict[str, EvalResult]:
    """The paper's step test: one episode per variant; `progress(variant)` before each."""
    envs = paper_envs(variants, **(env_kwargs or {}))
    return _run(envs, key, _single(policy, num_steps), timing_repeats, progress=progress)


def evaluate_robust(
    policy: PolicyLike,
    key: jax.Array | None = None,
    num_episodes: int = 100,
    variants=ALL_VARIANTS,
    num_steps: int | None = None,
    env_kwargs: dict[str, Any] | None = None,
    progress: Callable[[str], None] | None = None,
) -> dict[str, EvalResult]:
    """`num_episodes` episodes per variant with random references, initial attitudes and noise seeds;
    `progress(variant)` before each.

    Computation time is the compiled batch's wall time divided by `num_episodes`.
    """
    envs = robust_envs(variants, **(env_kwargs or {}))
    return _run(envs, key, _single(policy, num_steps), 1, _checked(num_episodes), progress=progress)


def evaluate_population(
    policy_of: Callable[[Any], Policy],
    params: Any,
    key: jax.Array | None = None,
    variants=ALL_VARIANTS,
    num_steps: int | None = None,
    timing_repeats: int = 3,
    env_kwargs: dict[str, Any] | None = None,
) -> dict[str, EvalResult]:
    """`evaluate` for each member `policy_of(p)` of `params` (leaves stacked on axis 0); metrics (members,).

    Every member runs the same episode; computation time is the batch's wall time divided by the members. The
    programs of the same `policy_of` object are kept (`KEPT_POPULATIONS`): a call with params of the same shapes,
    such as one made in a thread while those params train, compiles them for the calls after it.
    """
    envs = paper_envs(variants, **(env_kwargs or {}))
    programs = _kept_programs("paper", policy_of, tuple(envs), num_steps, env_kwargs)
    return _run(envs, key, _population(policy_of, num_steps), timing_repeats, params=params, programs=programs)


def evaluate_robust_population(
    policy_of: Callable[[Any], Policy],
    params: Any,
    key: jax.Array | None = None,
    num_episodes: int = 100,
    variants=ALL_VARIANTS,
    num_steps: int | None = None,
    env_kwargs: dict[str, Any] | None = None,
) -> dict[str, EvalResult]:
    """`evaluate_robust` for each member `policy_of(p)` of `params`; metrics (members, num_episodes).

    Every member runs the same `num_episodes` episodes (paired); computation time is the batch's wall time
    divided by members x episodes.
    """
    envs = robust_envs(variants, **(env_kwargs or {}))
    programs = _kept_programs(f"robust {_checked(num_episodes)}", policy_of, tuple(envs), num_steps, env_kwargs)
    return _run(envs, key, _population(policy_of, num_steps), 1, num_episodes, params, programs=programs)


def memory_needed(
    num_episodes: int = 1,
    members: int = 1,
    variants=ALL_VARIANTS,
    num_steps: int | None = None,
    env_kwargs: dict[str, Any] | None = None,
    robust: bool = True,
) -> int:
    """A lower bound of the bytes an evaluation of `members` policies holds: their recorded episodes,
    `num_episodes` per variant of the robust test (`robust`) or one of the paper's, every variant's kept."""
    envs = (robust_envs if robust else paper_envs)(variants, **(env_kwargs or {}))
    zero = stateless(lambda obs: jnp.zeros(obs.shape[:-1] + (ACTION_SIZE,), obs.dtype))
    per_episode = sum(
        memory.tree_bytes(jax.eval_shape(lambda k, env=env: rollout(env, zero, k, num_steps)[0], jax.random.PRNGKey(0)))
        for env in envs.values()
    )
    return int(members) * int(num_episodes) * per_episode


def check_memory(num_episodes: int, members: int = 1, advice: str = "run fewer episodes", **settings: Any) -> None:
    """Raises ValueError, before anything runs, if the robust test of `num_episodes` episodes (`memory_needed`,
    `settings` its other arguments) cannot fit here; `advice` names the setting to lower."""
    needed = memory_needed(num_episodes, members, **settings)
    what = f"evaluating {members:,d} polic{'y' if members == 1 else 'ies'} on {num_episodes:,d} episodes per variant"
    memory.check_fits(needed, what, advice)


def members(results: dict[str, EvalResult]) -> list[dict[str, EvalResult]]:
    """Each member's results (trajectory and metrics) out of a population's, in member order, summaries
    recomputed."""
    count = len(next(iter(results.values())).metrics["total_reward"])
    return [_member(results, i) for i in range(count)]


def _member(results: dict[str, EvalResult], i: int) -> dict[str, EvalResult]:
    out = {}
    for name, result in results.items():
        values = {k: v[i] for k, v in result.metrics.items()}
        out[name] = EvalResult(jax.tree.map(lambda a: a[i], result.trajectory), values, summarize(values))
    return out


def _checked(num_episodes: int) -> int:
    if num_episodes < 2:
        raise ValueError(f"num_episodes must be at least 2 for a confidence interval; got {num_episodes}")
    return num_episodes


def _population_size(params: Any) -> int:
    sizes = {np.shape(leaf)[0] if np.ndim(leaf) else None for leaf in jax.tree.leaves(params)}
    if len(sizes) != 1 or None in sizes:
        raise ValueError(f"params must be stacked: every leaf with the same leading (member) axis; got {sizes}")
    return sizes.pop()


Episode = Callable[[Any, jax.Array], Trajectory]  # (params, key) -> one episode's Trajectory


def _single(policy: PolicyLike, num_steps: int | None) -> Callable[[QuadSimEnv], Episode]:
    """The episode of `policy` (built for the env if a factory) on an env; params unused."""

    def episode_on(env: QuadSimEnv) -> Episode:
        resolved = resolve_policy(policy, env)
        return lambda _, key: rollout(env, resolved, key, num_steps)[0]

    return episode_on


def _population(policy_of: Callable[[Any], Policy], num_steps: int | None) -> Callable[[QuadSimEnv], Episode]:
    """The episode of `policy_of(params)` on an env."""
    return lambda env: lambda params, key: rollout(env, policy_of(params), key, num_steps)[0]


def _run(
    envs, key, episode_on, timing_repeats, num_episodes=None, params=None, progress=None, programs=None
) -> dict[str, EvalResult]:
    """Per variant, `episode_on(env)` jitted: over `num_episodes` keys and the members of `params` where given
    (vmapped); computation time per episode of each member; `progress(variant)` before each. `programs` (a dict)
    keeps each variant's jitted program, and one it holds already is run."""
    key = jax.random.PRNGKey(0) if key is None else key
    programs = {} if programs is None else programs
    results = {}
    for name, variant_key in zip(envs, jax.random.split(key, len(envs))):
        if progress is not None:
            progress(name)
        per = 1
        if num_episodes is not None:
            per, variant_key = num_episodes, jax.random.split(variant_key, num_episodes)
        if params is not None:
            per *= _population_size(params)
        if name not in programs:
            run = episode_on(envs[name])
            if num_episodes is not None:
                run = jax.vmap(run, in_axes=(None, 0))
            if params is not None:
                run = jax.vmap(run, in_axes=(0, None))
            programs[name] = jax.jit(run)
        trajectory, seconds = _timed(functools.partial(programs[name], params), variant_key, timing_repeats)
        results[name] = _result(trajectory, seconds / per)
    return results


KEPT_POPULATIONS = 4  # the populations whose compiled programs a process keeps (a run's checkpoints, a study's agents)
_kept: collections.OrderedDict[tuple, dict[str, Callable]] = collections.OrderedDict()


def _kept_programs(test: str, policy_of, variants: tuple, num_steps, env_kwargs) -> dict[str, Callable] | None:
    """The jitted programs of the last `KEPT_POPULATIONS` population evaluations, for this `test` of this very
    `policy_of` with these settings, to reuse and fill: evaluating params of the same shapes again compiles
    nothing. None where an env keyword cannot be hashed."""
    key = (test, policy_of, variants, num_steps, tuple(sorted((env_kwargs or {}).items())))
    try:
        hash(key)
    except TypeError:
        return None
    programs = _kept.pop(key, {})
    _kept[key] = programs
    while len(_kept) > KEPT_POPULATIONS:
        _kept.popitem(last=False)
    return programs


def _timed(fn, arg, repeats):
    out = jax.block_until_ready(fn(arg))
    times = []
    for _ in range(max(1, repeats)):
        start = time.perf_counter()
        jax.block_until_ready(fn(arg))
        times.append(time.perf_counter() - start)
    return out, statistics.median(times)


_episode_metrics = jax.jit(metrics_lib.episode_metrics)  # one program, not one per operation


def _result(trajectory: Trajectory, seconds: float) -> EvalResult:
    values = _episode_metrics(trajectory, seconds)
    values = {k: np.asarray(v) for k, v in values.items()}
    return EvalResult(trajectory, values, summarize(values))
