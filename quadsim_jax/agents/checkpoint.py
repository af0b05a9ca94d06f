"""Agent checkpoints in brax's params format (orbax pytree + network config JSON) and a jittable loader.

A checkpoint folder `<dir>/<step:012d>/` holds the orbax-saved tuple `(normalizer_params, policy_params[,
value_params])` (`AgentParams` in order; PPO keeps its value params, for resuming), `network_config.json` (brax's:
the algorithm, the network factory's keyword arguments, whether observations are normalised, the observation and
action sizes), `run_config.json`, the `RunConfig` it was trained with, and `checksums.json`, the SHA-256 of every
other file. A folder is written under a temporary name and renamed when whole; `load` checks every checksum and
the stored arrays' shapes against the networks the config builds. A checkpoint written before run configs (or
checksums) were stored loads with `config` None (unchecked).
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import pathlib
import shutil
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import numpy as np

from quadsim_jax import _brax_compat
from quadsim_jax.agents import networks as network_lib
from quadsim_jax.agents.configs import ALGORITHMS, RunConfig
from quadsim_jax.agents.types import AgentParams
from quadsim_jax.env import make
from quadsim_jax.rollout import Policy, from_inference

# isort: split
from brax.training import checkpoint as _brax_checkpoint
from brax.training.acme import running_statistics, specs
from brax.training.agents.sac import networks as _sac_networks

CONFIG_FILE = "network_config.json"
RUN_CONFIG_FILE = "run_config.json"
CHECKSUM_FILE = "checksums.json"

_FACTORIES = {"ppo": "make_ppo_networks", "sac": "make_sac_networks", "apg": "make_apg_networks"}
_INFERENCE_FNS = {
    "ppo": network_lib.make_inference_fn,
    "sac": _sac_networks.make_inference_fn,
    "apg": network_lib.make_inference_fn,
}


class Checkpoint(NamedTuple):
    """A loaded checkpoint: its algorithm, brax networks, params and the run config it was trained with."""

    algo: str
    networks: Any
    params: AgentParams
    config: RunConfig | None  # None for a checkpoint saved before run configs were stored

    def policy(self, deterministic: bool = True) -> Policy:
        """The jittable `quadsim_jax.Policy` of these params (see `load_policy`)."""
        return make_policy(self.algo, self.networks, self.params, deterministic=deterministic)


def network_factory(algo: str, **kwargs: Any) -> Callable[..., Any]:
    """The network factory for `algo` with `kwargs` bound (hidden sizes, activation, policy structure):
    `quadsim_jax.agents.networks.make_<algo>_networks`, brax's with the policy's structural options."""
    _check_algo(algo)
    return functools.partial(getattr(network_lib, _FACTORIES[algo]), **kwargs)


def config_network_factory(config: RunConfig) -> Callable[..., Any]:
    """The network factory of a run config: its algorithm's, with its network section's settings bound."""
    return network_factory(config.algo, **network_lib.factory_kwargs(config.network))


def _network_config(config: RunConfig) -> Any:
    """brax's network config of `config`'s networks, as `save` stores it beside their params."""
    env = make(**config.env_settings())
    network = _brax_checkpoint.network_config(
        observation_size=env.observation_size,
        action_size=env.action_size,
        normalize_observations=config.trainer.normalize_observations,
        network_factory=config_network_factory(config),
    )
    network.algo = config.algo
    return _brax_compat.drop_unset_kwargs(network)


def save(directory: str | pathlib.Path, step: int, params: AgentParams, config: RunConfig) -> pathlib.Path:
    """Writes `params` and the networks and run config they were trained with to `directory/<step:012d>` (whole
    or not at all: built under a temporary name, then renamed over any folder of that step); returns that folder."""
    network = _network_config(config)
    stored = jax.tree.map(jax.device_get, AgentParams(*params).stored())
    directory = pathlib.Path(directory).absolute()
    folder = directory / f"{step:012d}"
    staging = directory / f".{folder.name}.{os.getpid()}.tmp"
    shutil.rmtree(staging, ignore_errors=True)
    try:
        _brax_checkpoint.save(staging, step, stored, network, CONFIG_FILE)
        (staging / folder.name / RUN_CONFIG_FILE).write_text(json.dumps(config.to_dict(), indent=2))
        (staging / folder.name / CHECKSUM_FILE).write_text(json.dumps(checksums(staging / folder.name), indent=1))
    except BaseException:  # a full disk, an interrupt: no staging folder left behind
        shutil.rmtree(staging, ignore_errors=True)
        raise
    if folder.exists():
        shutil.rmtree(folder)
    os.replace(staging / folder.name, folder)
    staging.rmdir()
    return folder


def checksums(folder: pathlib.Path) -> dict[str, str]:
    """`{path relative to folder: SHA-256}` of every file under `folder` but `CHECKSUM_FILE`."""
    files = sorted(p for p in folder.rglob("*") if p.is_file() and p.name != CHECKSUM_FILE)
    return {str(p.relative_to(folder)): _digest(p) for p in files}


def _digest(path: pathlib.Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def verify(folder: pathlib.Path) -> None:
    """Raises ValueError naming the first file of `folder` that is missing or differs from its stored checksum
    (nothing to check in a checkpoint saved before checksums were)."""
    path = folder / CHECKSUM_FILE
    if not path.is_file():
        return
    try:
        expected = json.loads(path.read_text())
    except (ValueError, UnicodeDecodeError) as error:
        raise ValueError(f"{path} is not readable JSON: {error}") from None
    if not isinstance(expected, dict):
        raise ValueError(f"{path} must map file names to checksums; got {type(expected).__name__}")
    for name, digest in expected.items():
        file = folder / name
        if not file.is_file():
            raise ValueError(f"{file} is missing from the checkpoint (listed in {CHECKSUM_FILE})")
        if _digest(file) != digest:
            raise ValueError(f"{file} does not match its checksum in {CHECKSUM_FILE}: the checkpoint is damaged")


SEARCH_DEPTH = 4  # a run folder holds checkpoint/seed<S>/{final,best}/<step:012d>/network_config.json


def is_staging(path: str | pathlib.Path) -> bool:
    """Whether `path` is a folder `save` builds a checkpoint in before renaming it: `.<step>.<pid>.tmp`."""
    name = pathlib.Path(path).name
    return name.startswith(".") and name.endswith(".tmp")


def _search(path: pathlib.Path, depth: int = SEARCH_DEPTH) -> list[pathlib.Path]:
    """The checkpoint folders (holding `CONFIG_FILE`) at most `depth` levels below `path`: a bounded walk that
    follows no symbolic link and skips hidden folders (a staging folder of `save` among them)."""
    found, level = [], [path]
    for _ in range(depth):
        below = []
        for folder in level:
            try:
                entries = list(os.scandir(folder))
            except OSError:  # unreadable (permissions) or gone meanwhile
                continue
            for entry in entries:
                try:
                    if entry.name.startswith(".") or not entry.is_dir(follow_symlinks=False):
                        continue
                except OSError:
                    continue
                child = pathlib.Path(entry.path)
                (found if os.path.isfile(child / CONFIG_FILE) else below).append(child)  # False if unreadable
        level = below
    return sorted(found)


def resolve(path: str | pathlib.Path) -> pathlib.Path:
    """The checkpoint folder at `path`: itself, the latest step under it, or the one run inside a run folder.

    A training run keeps `checkpoint/seed<S>/final` and `.../best`; a run or seed folder resolves to `final`.
    A run folder of several seeds holds several runs: name one (`<run>/checkpoint/seed0`). The search goes at
    most `SEARCH_DEPTH` levels down (a run folder's checkpoints), follows no symbolic link and skips hidden
    folders; a staging folder of an unfinished `save` (`.<step>.<pid>.tmp`) is never picked, and naming one
    (or the step folder inside it) is a ValueError.
    """
    path = pathlib.Path(path).absolute()
    if is_staging(path) or is_staging(path.parent):
        staging = path if is_staging(path) else path.parent
        raise ValueError(
            f"path is inside {staging.name}, the staging folder of an unfinished save (a checkpoint is written "
            f"there, then renamed to its step's folder); name a finished checkpoint; got {path}"
        )
    if not path.exists():
        raise ValueError(f"path must be a checkpoint folder or a folder holding one; got {path}, which does not exist")
    if (path / CONFIG_FILE).is_file():
        return path
    found = _search(path) if path.is_dir() else []
    if not found:
        raise ValueError(
            f"path must be a checkpoint folder (holding {CONFIG_FILE}) or contain one at most {SEARCH_DEPTH} "
            f"levels down (a run folder: checkpoint/seed<S>/final/<step>); got {path}"
        )
    runs = sorted({folder.parent for folder in found})
    finals = [run for run in runs if run.name == "final"]
    if len(runs) > 1 and len(finals) == 1 and all(run.parent == finals[0].parent for run in runs):
        runs = finals
    if len(runs) > 1:
        names = ", ".join(str(run.relative_to(path)) for run in runs)
        raise ValueError(f"path holds {len(runs)} checkpoints ({names}); name one of them; got {path}")
    return max(folder for folder in found if folder.parent == runs[0])


def load(path: str | pathlib.Path) -> Checkpoint:
    """The checkpoint at `path` (see `resolve`).

    Raises ValueError naming the file for one that differs from its checksum, an unreadable network config, run
    config or parameter file, and for stored arrays of other shapes than the config's networks.
    """
    path = resolve(path)
    verify(path)
    try:
        config = _brax_checkpoint.load_config(path / CONFIG_FILE)
        algo = config.algo
    except (ValueError, UnicodeDecodeError, KeyError, AttributeError, TypeError) as error:
        raise ValueError(f"{path / CONFIG_FILE} is not a readable network config: {error}") from None
    _check_algo(algo)
    networks = _brax_checkpoint.get_network(config, network_factory(algo))
    try:
        params = AgentParams.of(_brax_checkpoint.load(path))
    except Exception as error:  # noqa: BLE001 - orbax raises many types for a damaged folder
        raise ValueError(f"{path} holds no readable parameters (orbax: {type(error).__name__}: {error})") from None
    _check_sizes(path, config, params)
    _check_shapes(path, params, networks)
    return Checkpoint(algo, networks, params, _load_run_config(path, algo))


def _load_run_config(path: pathlib.Path, algo: str) -> RunConfig | None:
    """The run config saved beside the params; None where the checkpoint predates it."""
    if not (path / RUN_CONFIG_FILE).is_file():
        return None
    try:
        run_config = RunConfig.from_dict(json.loads((path / RUN_CONFIG_FILE).read_text()))
    except (ValueError, TypeError, UnicodeDecodeError) as error:
        raise ValueError(f"{path / RUN_CONFIG_FILE} is not a readable run config: {error}") from None
    if run_config.algo != algo:
        raise ValueError(f"{path / RUN_CONFIG_FILE} is a {run_config.algo} config, but {CONFIG_FILE} says {algo}")
    return run_config


def _check_sizes(path: pathlib.Path, config: Any, params: AgentParams) -> None:
    """Refuses a config whose observation size disagrees with the stored normaliser."""
    size = int(
        config.observation_size
        if not isinstance(config.observation_size, (tuple, list))
        else config.observation_size[-1]
    )
    stored = jax.tree.leaves(params.normalizer)
    mean = getattr(params.normalizer, "mean", None)
    if mean is not None and stored and np.shape(mean)[-1:] != (size,):
        raise ValueError(
            f"{path / CONFIG_FILE} says observation_size {size}, but the stored normaliser has {np.shape(mean)[-1]}"
        )


def _check_shapes(path: pathlib.Path, params: AgentParams, networks: Any) -> None:
    """Refuses stored networks whose arrays are not those the network config builds (other layers or sizes)."""
    built = {"policy": networks.policy_network}
    if params.value is not None and hasattr(networks, "value_network"):
        built["value"] = networks.value_network
    for name, network in built.items():
        expected = _shapes(jax.eval_shape(network.init, jax.random.PRNGKey(0)))
        stored = _shapes(getattr(params, name))
        if stored != expected:
            differ = sorted(set(stored.items()) ^ set(expected.items()))[0][0]
            raise ValueError(
                f"{path / CONFIG_FILE} builds a {name} network of other arrays than those stored (first differing: "
                f"{differ}): the config or the parameters were changed after saving"
            )


def _shapes(tree: Any) -> dict[str, tuple[int, ...]]:
    return {jax.tree_util.keystr(k): tuple(np.shape(v)) for k, v in jax.tree_util.tree_flatten_with_path(tree)[0]}


def load_config(path: str | pathlib.Path) -> dict[str, Any]:
    """The saved network config as a plain dict (activation by name)."""
    return json.loads((resolve(path) / CONFIG_FILE).read_text())


def make_inference(algo: str, networks: Any, params: AgentParams, deterministic: bool = True) -> Callable:
    """brax's `policy(obs, key) -> (action, extras)` for `algo` from its networks and params."""
    return _INFERENCE_FNS[algo](networks)((params.normalizer, params.policy), deterministic=deterministic)


def load_policy(path: str | pathlib.Path, deterministic: bool = True) -> Policy:
    """A jittable `quadsim_jax.Policy` (normaliser included) from a checkpoint; the mean action by default.

    A stochastic policy (`deterministic=False`) draws its noise from the key given to `Policy.init`.
    """
    return load(path).policy(deterministic)


def make_policy(algo: str, networks: Any, params: AgentParams, deterministic: bool = True) -> Policy:
    """The `quadsim_jax.Policy` of `algo`'s networks at `params` (see `load_policy`)."""
    return from_inference(make_inference(algo, networks, params, deterministic), deterministic)


def load_population(paths, deterministic: bool = True) -> tuple[Callable[[AgentParams], Policy], AgentParams]:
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
    algo, networks = loaded[0].algo, loaded[0].networks
    policies = [AgentParams(c.params.normalizer, c.params.policy) for c in loaded]
    params = jax.tree.map(lambda *leaves: np.stack(leaves), *policies)
    return functools.partial(make_policy, algo, networks, deterministic=deterministic), params


def population_like(config: RunConfig, members: int, deterministic: bool = True):
    """`load_population`'s `(policy_of, params)` for `members` checkpoints of `config`'s networks, before any
    exists: their initial params, as the checkpoints' arrays (floats float32, brax's step count uint32 halves).
    Evaluating these compiles the programs that the trained checkpoints then run, if given the same `policy_of`
    (`quadsim_jax.evaluation.evaluate_population` keeps the programs of each)."""
    network = _network_config(config)
    networks = _brax_checkpoint.get_network(network, network_factory(config.algo))
    normalizer = running_statistics.init_state(specs.Array((network.observation_size,), np.float32))
    one = AgentParams(normalizer, networks.policy_network.init(jax.random.PRNGKey(0)))
    stored = jax.tree.map(
        lambda x: np.asarray(x, np.float32 if np.issubdtype(np.asarray(x).dtype, np.floating) else np.uint32), one
    )
    params = jax.tree.map(lambda leaf: np.stack([leaf] * members), stored)
    return functools.partial(make_policy, config.algo, networks, deterministic=deterministic), params


def _check_algo(algo: str) -> None:
    """Raises ValueError unless `algo` is one of `ALGORITHMS`."""
    if algo not in ALGORITHMS:
        raise ValueError(f"algo must be one of {ALGORITHMS}; got {algo!r}")
