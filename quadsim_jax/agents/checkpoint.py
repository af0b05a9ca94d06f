"""Agent checkpoints in brax's params format (orbax pytree + network config JSON) and a jittable loader.

A checkpoint folder `<dir>/<step:012d>/` holds the orbax-saved tuple `(normalizer_params, policy_params,
...)` (PPO adds its value params, for resuming) and `network_config.json`: the algorithm, the network
factory's keyword arguments, whether observations are normalised, and the observation and action sizes.
"""

from __future__ import annotations

import functools
import pathlib
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from quadsim_jax import _brax_compat
from quadsim_jax.agents import networks as network_lib
from quadsim_jax.rollout import Policy, stateless

# isort: split
from brax.training import checkpoint as _brax_checkpoint
from brax.training.agents.sac import networks as _sac_networks

CONFIG_FILE = "network_config.json"
ALGORITHMS = ("ppo", "sac", "apg")

_FACTORIES = {"ppo": "make_ppo_networks", "sac": "make_sac_networks", "apg": "make_apg_networks"}
_INFERENCE_FNS = {
    "ppo": network_lib.make_inference_fn,
    "sac": _sac_networks.make_inference_fn,
    "apg": network_lib.make_inference_fn,
}


def network_factory(algo: str, **kwargs: Any) -> Callable[..., Any]:
    """The network factory for `algo` with `kwargs` bound (hidden sizes, activation, policy structure):
    `quadsim_jax.agents.networks.make_<algo>_networks`, brax's with the policy's structural options."""
    _check_algo(algo)
    return functools.partial(getattr(network_lib, _FACTORIES[algo]), **kwargs)


def save(
    directory: str | pathlib.Path,
    step: int,
    params: tuple,
    algo: str,
    network_kwargs: dict[str, Any],
    normalize_observations: bool,
    observation_size: int,
    action_size: int,
) -> pathlib.Path:
    """Writes `params` and the network config to `directory/<step:012d>`; returns that folder."""
    _check_algo(algo)
    config = _brax_checkpoint.network_config(
        observation_size=observation_size,
        action_size=action_size,
        normalize_observations=normalize_observations,
        network_factory=network_factory(algo, **network_kwargs),
    )
    config.algo = algo
    _brax_compat.drop_unset_kwargs(config)
    params = jax.tree.map(jax.device_get, params)
    _brax_checkpoint.save(pathlib.Path(directory).absolute(), step, params, config, CONFIG_FILE)
    return pathlib.Path(directory).absolute() / f"{step:012d}"


def resolve(path: str | pathlib.Path) -> pathlib.Path:
    """The checkpoint folder at `path`: itself, the latest step under it, or the one run inside a run folder.

    A training run keeps `checkpoint/seed<S>/final` and `.../best`; a run or seed folder resolves to `final`.
    A run folder of several seeds holds several runs: name one (`<run>/checkpoint/seed0`).
    """
    path = pathlib.Path(path).absolute()
    if (path / CONFIG_FILE).is_file():
        return path
    found = sorted(p.parent for p in path.rglob(CONFIG_FILE)) if path.is_dir() else []
    if not found:
        raise ValueError(f"path must be a checkpoint folder (holding {CONFIG_FILE}) or contain one; got {path}")
    runs = sorted({folder.parent for folder in found})
    finals = [run for run in runs if run.name == "final"]
    if len(runs) > 1 and len(finals) == 1 and all(run.parent == finals[0].parent for run in runs):
        runs = finals
    if len(runs) > 1:
        names = ", ".join(str(run.relative_to(path)) for run in runs)
        raise ValueError(f"path holds {len(runs)} checkpoints ({names}); name one of them; got {path}")
    return max(folder for folder in found if folder.parent == runs[0])


def load(path: str | pathlib.Path) -> tuple[str, Any, tuple]:
    """`(algo, networks, params)` of the checkpoint at `path` (see `resolve`).

    Raises ValueError naming the file for an unreadable config or parameter file, and for a config whose
    observation size disagrees with the stored normaliser or network.
    """
    path = resolve(path)
    try:
        config = _brax_checkpoint.load_config(path / CONFIG_FILE)
        algo = config.algo
    except (ValueError, UnicodeDecodeError, KeyError, AttributeError, TypeError) as error:
        raise ValueError(f"{path / CONFIG_FILE} is not a readable network config: {error}") from None
    _check_algo(algo)
    networks = _brax_checkpoint.get_network(config, network_factory(algo))
    try:
        params = tuple(_brax_checkpoint.load(path))
    except Exception as error:  # noqa: BLE001 - orbax raises many types for a damaged folder
        raise ValueError(f"{path} holds no readable parameters (orbax: {type(error).__name__}: {error})") from None
    _check_sizes(path, config, params, networks)
    return algo, networks, params


def _check_sizes(path: pathlib.Path, config: Any, params: tuple, networks: Any) -> None:
    """Refuses a config whose observation size disagrees with the stored arrays."""
    size = int(
        config.observation_size
        if not isinstance(config.observation_size, (tuple, list))
        else config.observation_size[-1]
    )
    stored = jax.tree.leaves(params[0])
    mean = getattr(params[0], "mean", None)
    if mean is not None and stored and np.shape(mean)[-1:] != (size,):
        raise ValueError(
            f"{path / CONFIG_FILE} says observation_size {size}, but the stored normaliser has {np.shape(mean)[-1]}"
        )
    try:
        jax.eval_shape(lambda p: networks.policy_network.apply(params[0], p, jnp.zeros((1, size))), params[1])
    except (TypeError, ValueError) as error:
        raise ValueError(
            f"{path / CONFIG_FILE} says observation_size {size}, which the stored policy cannot take: {error}"
        ) from None


def load_config(path: str | pathlib.Path) -> dict[str, Any]:
    """The saved network config as a plain dict (activation by name)."""
    import json

    return json.loads((resolve(path) / CONFIG_FILE).read_text())


def make_inference(algo: str, networks: Any, params: tuple, deterministic: bool = True) -> Callable:
    """brax's `policy(obs, key) -> (action, extras)` for `algo` from its networks and params."""
    return _INFERENCE_FNS[algo](networks)(tuple(params[:2]), deterministic=deterministic)


def load_policy(path: str | pathlib.Path, deterministic: bool = True) -> Policy:
    """A jittable `quadsim_jax.Policy` (normaliser included) from a checkpoint; the mean action by default.

    A stochastic policy (`deterministic=False`) draws its noise from the key given to `Policy.init`.
    """
    return make_policy(*load(path), deterministic=deterministic)


def make_policy(algo: str, networks: Any, params: tuple, deterministic: bool = True) -> Policy:
    """The `quadsim_jax.Policy` of `algo`'s networks at `params` (see `load_policy`)."""
    inference = make_inference(algo, networks, params, deterministic)
    if deterministic:
        return stateless(lambda obs: inference(obs, jax.random.PRNGKey(0))[0])

    def apply(key, obs):
        key, sample = jax.random.split(key)
        return inference(obs, sample)[0], key

    return Policy(init=lambda key: key, apply=apply)


def load_population(paths, deterministic: bool = True) -> tuple[Callable[[tuple], Policy], tuple]:
    """`(policy_of, params)`: the checkpoints at `paths` (one network config, e.g. a run's seeds) as parameters
    stacked on a leading axis and the jittable `policy_of(p) -> Policy` of one row (the mean action by
    default), for `quadsim_jax.evaluation.evaluate_population`.

    Raises ValueError if the checkpoints' network configs differ.
    """
    paths = [resolve(path) for path in paths]
    if not paths:
        raise ValueError("paths must name at least one checkpoint; got none")
    configs = {(path / CONFIG_FILE).read_text() for path in paths}
    if len(configs) > 1:
        raise ValueError(f"checkpoints must share one network config to stack; {paths} hold {len(configs)}")
    loaded = [load(path) for path in paths]
    algo, networks = loaded[0][:2]
    params = jax.tree.map(lambda *leaves: np.stack(leaves), *[tuple(p[:2]) for _, _, p in loaded])
    return functools.partial(make_policy, algo, networks, deterministic=deterministic), params


def _check_algo(algo: str) -> None:
    if algo not in ALGORITHMS:
        raise ValueError(f"algo must be one of {ALGORITHMS}; got {algo!r}")
