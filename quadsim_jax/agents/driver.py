"""Runs a trainer's pure functions for many seeds at once: seeds vmapped, each seed's envs split over devices.

A trainer (`Trainer`) is four pure functions of one seed on one device (`quadsim_jax.agents.ppo`, `.sac` and
`.apg` each make one; `setup` is their common start). `train` vmaps them over seeds and pmaps them over the
local devices, so N seeds cost one compilation and every device works on every seed; between epochs of updates
it evaluates every seed on the validation battery, reports progress and keeps each seed's best-evaluated params.
"""

from __future__ import annotations

import math
import operator
import time
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax

from quadsim_jax import _brax_compat, memory  # noqa: F401  (_brax_compat: imported before brax)
from quadsim_jax.adapters.brax import BraxQuadSimEnv, wrap_for_training
from quadsim_jax.agents import checkpoint
from quadsim_jax.agents.configs import RunConfig, check_seeds
from quadsim_jax.agents.types import DEVICE_AXIS, AgentParams, Schedule, Snapshot, Trainer, TrainResult
from quadsim_jax.env import make
from quadsim_jax.rollout import rollout, stateless

# isort: split
from brax.training.acme import running_statistics

# `init` runs once: LLVM's -O1 rather than -O3 builds PPO's and APG's faster on a CPU, the same state to the bit.
# Not where `init` steps the env (SAC's replay prefill): there -O1 rounds the dynamics differently in the last bit,
# and training carries that into another policy.
FAST_INIT_COMPILER_OPTIONS = {"xla_backend_optimization_level": 1}


def local_devices(max_devices_per_host: int = 0) -> list[jax.Device]:
    """The local devices `train` uses: all, or the first `max_devices_per_host`."""
    devices = jax.local_devices()
    return devices[:max_devices_per_host] if max_devices_per_host else devices


def training_envs(config: RunConfig) -> tuple[BraxQuadSimEnv, BraxQuadSimEnv]:
    """The training env of `config` and its validation battery's env: the training settings with random
    references and attitudes, and termination on."""
    settings = config.env_settings()
    validation = {**settings, "reference_mode": "random", "random_initial_attitude": True}
    return BraxQuadSimEnv(make(**settings)), BraxQuadSimEnv(make(**{**validation, "terminate_on_soft_limit": True}))


def memory_needed(config: RunConfig, seeds: int) -> int:
    """A lower bound of the bytes training `seeds` seeds of `config` holds at once: every seed's training and
    validation env states, one update's transitions (PPO's rollouts, APG's differentiated horizon) and SAC's
    replay buffer."""
    env = make(**config.env_settings())
    state = memory.tree_bytes(jax.eval_shape(env.reset, jax.random.PRNGKey(0)))
    transition = 4 * (2 * env.observation_size + env.action_size + 2)  # obs, next obs, action, reward, discount
    trainer = config.trainer
    per_seed = (trainer.num_envs + trainer.num_eval_envs) * state + trainer.steps_per_update * transition
    per_seed += getattr(trainer, "replay_capacity", 0) * transition
    return seeds * per_seed


def check_memory(config: RunConfig, seeds: int) -> None:
    """Raises ValueError, before anything is allocated, if training `seeds` seeds of `config` cannot fit here."""
    replay = ", or max_replay_size (--max-replay-size)" if hasattr(config.trainer, "replay_capacity") else ""
    memory.check_fits(
        memory_needed(config, seeds),
        f"training {seeds:,d} seed(s) of {config.trainer.num_envs:,d} envs",
        f"lower seeds (--seeds, or spread them over processes: --num-processes), num_envs (--num-envs){replay}",
    )


def setup(config: RunConfig, devices: int):
    """`config` validated for `devices`: the training and validation envs, the training env vmapped with its
    auto-reset, and the networks with the observation normaliser where the config asks for it."""
    config.validate(devices)
    env, eval_env = training_envs(config)
    normalize = running_statistics.normalize if config.trainer.normalize_observations else (lambda x, y: x)
    network = checkpoint.config_network_factory(config)(
        env.observation_size, env.action_size, preprocess_observations_fn=normalize
    )
    return env, eval_env, wrap_for_training(env, env.episode_length), network


def learning_rate_schedule(config) -> float | Callable[[jax.Array], jax.Array]:
    """A PPO or SAC config's learning rate: constant, or over its `gradient_steps` linear from 0 to `learning_rate`
    in the first `learning_rate_warmup` share, then linear to `final_learning_rate * learning_rate`."""
    rate, steps = config.learning_rate, config.gradient_steps
    warmup = round(config.learning_rate_warmup * steps)
    if config.final_learning_rate == 1.0 and warmup == 0:
        return rate
    decay = optax.linear_schedule(rate, rate * config.final_learning_rate, steps - warmup)
    return optax.join_schedules([optax.linear_schedule(0.0, rate, warmup), decay], [warmup]) if warmup else decay


def validation_returns(eval_env, act: Callable, key: jax.Array, episodes: int) -> jax.Array:
    """(episodes,) total rewards of `act(obs, key) -> (action, extras)` on the brax env `eval_env`'s core."""

    def episode(k):
        k_env, k_act = jax.random.split(k)
        return rollout(eval_env.core, stateless(lambda obs: act(obs, k_act)[0]), k_env)[0].total_reward

    return jax.vmap(episode)(jax.random.split(key, episodes))


def policy_evaluator(make_policy: Callable, params: Callable[[Any], AgentParams], eval_env, config) -> Callable:
    """`evaluate(state, key)` of a trainer: the validation returns of brax's policy `make_policy((normalizer,
    policy))` of `params(state)`, its mean action where `config.deterministic_eval`."""

    def evaluate(state, key: jax.Array) -> jax.Array:
        agent = params(state)
        act = make_policy((agent.normalizer, agent.policy), deterministic=config.deterministic_eval)
        return validation_returns(eval_env, act, key, config.num_eval_envs)

    return evaluate


def _restored(like: Any, leaves: list[Any], what: str) -> Any:
    """`leaves` in the structure of `like`; raises ValueError unless their shapes and dtypes are `like`'s."""
    expected = jax.tree.leaves(like)
    shapes = [(np.shape(x), np.dtype(x.dtype)) for x in expected]
    given = [(np.shape(x), np.dtype(x.dtype)) for x in leaves]
    if shapes != given:
        raise ValueError(f"the snapshot's {what} are not this run's ({len(given)} arrays, {len(shapes)} expected)")
    return jax.tree.unflatten(jax.tree.structure(like), list(leaves))


def make_train(make_trainer: Callable[[RunConfig, int], Trainer], config: RunConfig) -> Callable:
    """`train(key) -> (state, metrics per update)` of `make_trainer(config, 1)` on one device: jittable and
    vmappable over keys."""
    trainer = make_trainer(config, 1)
    num_updates = config.trainer.num_epochs * config.trainer.updates_per_eval

    def train(key: jax.Array):
        def on_device(key):
            state = trainer.init(key, jnp.zeros((), jnp.int32), None)
            return jax.lax.scan(lambda s, _: trainer.update(s), state, None, length=num_updates)

        # a device axis of one, so the collectives of `update` have an axis to reduce over
        out = jax.vmap(on_device, axis_name=DEVICE_AXIS)(key[None])
        return jax.tree.map(lambda x: x[0], out)

    return train


def fit(
    make_trainer: Callable[[RunConfig, int], Trainer],
    config: RunConfig,
    seeds: Sequence[int] | None = None,
    progress: Callable[[dict[str, Any]], None] | None = None,
    initial_params: AgentParams | None = None,
    snapshot: Callable[[Snapshot], None] | None = None,
    start: Snapshot | None = None,
) -> TrainResult:
    """`train` of `make_trainer(config, devices)` over the local devices, for `seeds` (default: the config's)."""
    seeds = check_seeds(config.run.seed_list if seeds is None else seeds)
    devices = local_devices(config.trainer.max_devices_per_host)
    check_memory(config, len(seeds))
    trainer = make_trainer(config, len(devices))
    return train(trainer, Schedule.of(config.trainer), seeds, devices, progress, initial_params, snapshot, start)


def entry_points(algo: str, make_trainer: Callable[[RunConfig, int], Trainer]) -> tuple[Callable, Callable]:
    """`(make_train, train)` of `algo`'s trainer, each taking a `RunConfig` of that algorithm (default: the
    `RunConfig.default` that `python -m train <algo>` runs)."""

    def config_of(config: RunConfig | None) -> RunConfig:
        config = RunConfig.default(algo) if config is None else config
        if config.algo != algo:
            raise ValueError(f"config must be a RunConfig of {algo}; got one of {config.algo}")
        return config

    def make_train_(config: RunConfig | None = None) -> Callable:
        return make_train(make_trainer, config_of(config))

    def train_(
        config: RunConfig | None = None,
        seeds: Sequence[int] | None = None,
        progress: Callable[[dict[str, Any]], None] | None = None,
        initial_params: AgentParams | None = None,
        snapshot: Callable[[Snapshot], None] | None = None,
        start: Snapshot | None = None,
    ) -> TrainResult:
        return fit(make_trainer, config_of(config), seeds, progress, initial_params, snapshot, start)

    make_train_.__doc__ = f"`train(key)` of {algo.upper()} on one device, jittable and vmappable over keys."
    train_.__doc__ = (
        f"{algo.upper()} for every seed of `seeds` (default: the config's) in one program over the local devices; "
        "`progress(entry)` after each evaluation, `initial_params` (a checkpoint's) start every seed, "
        "`snapshot(Snapshot)` after each epoch's evaluation, and a `start` snapshot resumes a run."
    )
    return make_train_, train_


def train(
    trainer: Trainer,
    schedule: Schedule,
    seeds: list[int],
    devices: list[jax.Device],
    progress: Callable[[dict[str, Any]], None] | None = None,
    initial_params: AgentParams | None = None,
    snapshot: Callable[[Snapshot], None] | None = None,
    start: Snapshot | None = None,
) -> TrainResult:
    """Trains every seed at once over `devices`; `progress(entry)` after each evaluation.

    `snapshot(Snapshot)` gets the run's whole state after each epoch's evaluation while every seed is finite;
    `start` (such a snapshot, of the same trainer, seeds and devices) continues from it, to the bit as if never
    stopped: its history is replayed to `progress` first. Raises ValueError for a snapshot of other arrays.

    `initial_params` (a checkpoint's params) starts every seed from those networks (resume, `trainer.init`). A seed
    whose params turn non-finite (a NaN or infinite loss) ends the run after that epoch, with `diverged` saying by
    when, and is never kept as a best checkpoint. Only
    this process's devices take part: in a `jax.distributed` run each process trains seeds of its own with no
    collective across processes (`python -m train` gathers them, `train.distributed`).
    """
    seed_keys = jnp.stack([jax.random.PRNGKey(s) for s in seeds])
    device_index = jnp.arange(len(devices), dtype=jnp.int32)

    def init(device):
        return jax.vmap(trainer.init, in_axes=(0, None, None))(seed_keys, device, initial_params)

    init = jax.pmap(init, axis_name=DEVICE_AXIS, devices=devices)
    if start is None:
        options = FAST_INIT_COMPILER_OPTIONS if schedule.initial_steps == 0 else None
        states = init.lower(device_index).compile(options)(device_index)
    else:  # the snapshot's arrays, checked against the shapes `init` gives without running it (SAC's prefill)
        states = _restored(jax.eval_shape(init, device_index), start.states, "training states")

    def epoch(states):
        def one_seed(state):
            state, metrics = jax.lax.scan(lambda s, _: trainer.update(s), state, None, length=schedule.updates_per_eval)
            return state, jax.tree.map(jnp.mean, metrics)

        return jax.vmap(one_seed)(states)

    epoch = jax.pmap(epoch, axis_name=DEVICE_AXIS, devices=devices, donate_argnums=0)
    eval_key = jax.random.PRNGKey(0)

    @jax.jit
    def evaluate(states):
        first_device = jax.tree.map(lambda x: x[0], states)
        return jax.vmap(trainer.evaluate, in_axes=(0, None))(first_device, eval_key)

    @jax.jit
    def checkpoint_params(states):
        return jax.vmap(trainer.params)(jax.tree.map(lambda x: x[0], states))

    @jax.jit
    def finite(states) -> jax.Array:
        """(seeds,) whether every float in a seed's params is finite."""
        leaves = [x for x in jax.tree.leaves(checkpoint_params(states)) if jnp.issubdtype(x.dtype, jnp.floating)]
        return jnp.all(jnp.stack([jnp.isfinite(x.reshape(x.shape[0], -1)).all(axis=1) for x in leaves]), axis=0)

    began = time.perf_counter()
    history: list[dict[str, Any]] = []

    def report(steps: int, rewards: jax.Array, metrics: dict[str, Any], sps: float) -> None:
        entry = {
            "env_steps": steps,
            "wall_s": time.perf_counter() - began,
            "eval_rewards": jax.device_get(rewards).tolist(),
            "sps": sps,
            **{f"training/{k}": jax.device_get(v).mean(axis=0).tolist() for k, v in metrics.items()},
        }
        history.append(entry)
        if progress is not None:
            progress(entry)

    def learned(states) -> list[AgentParams]:
        every = jax.device_get(checkpoint_params(states))
        return [jax.tree.map(operator.itemgetter(i), every) for i in range(len(seeds))]

    best_reward = [-math.inf] * len(seeds)
    best_params: list[AgentParams | None] = [None] * len(seeds)
    best_steps = [0] * len(seeds)

    diverged: list[int | None] = [None] * len(seeds)

    def keep_best(steps: int, rewards: jax.Array) -> None:
        means = jax.device_get(rewards).mean(axis=-1)
        improved = [i for i, m in enumerate(means) if m > best_reward[i] and diverged[i] is None]
        if improved:
            current = learned(states)
            for i in improved:
                best_reward[i], best_params[i], best_steps[i] = float(means[i]), current[i], steps

    steps_per_epoch = schedule.updates_per_eval * schedule.steps_per_update
    first_epoch = 0
    if start is None:
        rewards = evaluate(states)
        report(schedule.initial_steps, rewards, {}, math.nan)
        keep_best(schedule.initial_steps, rewards)
    else:
        first_epoch = start.epochs
        best_reward[:], best_steps[:] = list(start.best_reward), list(start.best_steps)
        stacked = _restored(jax.eval_shape(checkpoint_params, states), start.best, "best params")
        best_params[:] = [jax.tree.map(operator.itemgetter(i), stacked) for i in range(len(seeds))]
        for entry in start.history:
            history.append(entry)
            if progress is not None:
                progress(entry)
    for epoch_index in range(first_epoch, schedule.num_epochs):
        tic = time.perf_counter()
        states, metrics = epoch(states)
        rewards = jax.block_until_ready(evaluate(states))
        sps = steps_per_epoch * len(seeds) / (time.perf_counter() - tic)
        steps = schedule.initial_steps + (epoch_index + 1) * steps_per_epoch
        report(steps, rewards, metrics, sps)
        for i in (i for i, ok in enumerate(jax.device_get(finite(states))) if not ok and diverged[i] is None):
            diverged[i] = steps
        keep_best(steps, rewards)
        if any(step is not None for step in diverged):  # a non-finite seed ends the run: nothing more to learn
            break
        if snapshot is not None and all(b is not None for b in best_params):
            best = jax.tree.map(lambda *rows: np.stack(rows), *best_params)
            leaves = jax.tree.leaves(jax.device_get(states))
            snapshot(
                Snapshot(epoch_index + 1, leaves, jax.tree.leaves(best), best_reward[:], best_steps[:], history[:])
            )
    params = learned(states)
    return TrainResult(params, best_params, best_steps, history, diverged)
