"""Env steps per second against batch size for a jitted `lax.scan` of vmapped steps, compile time apart."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

import quadsim_jax
from benchmarks.timing import best_seconds, compile_seconds
from quadsim_jax import variants
from quadsim_jax.config import ANGLE_INDEX, RATE_INDEX
from quadsim_jax.rollout import chunked

# Nonlinear first: the headline rows.
VARIANTS: dict[str, dict[str, bool]] = {
    v.name: v.settings for v in sorted(variants.VARIANTS, key=lambda v: not v.nonlinear)
}
BATCH_SIZES = (1, 16, 256, 1024, 4096, 16384, 65536, 131072)
QUICK_BATCH_SIZES = (1, 64)
KP, KD = 2.0, 0.1  # PD gains on the normalised action, enough to keep every env near its reference


def pd_policy(obs: jax.Array) -> jax.Array:
    """(3,) elementwise PD action on the (6,) tracking error: a = clip(KP e_angle + KD e_rate)."""
    angles = jnp.stack([obs[i] for i in ANGLE_INDEX])
    rates = jnp.stack([obs[i] for i in RATE_INDEX])
    return jnp.clip(KP * angles + KD * rates, -1.0, 1.0)


def batched_states(env: quadsim_jax.QuadSimEnv, key: jax.Array, batch: int, shared_params: bool):
    """A batch of reset states and the matching vmap axes: `vmap(env.reset)` as a user writes it (the env's
    params held once, outside the state) when `shared_params`, else params carried per env (as brax training
    and the adapters hold them)."""
    keys = jax.random.split(key, batch)
    if shared_params:
        states = jax.vmap(env.reset)(keys)
    else:
        states = jax.vmap(env.reset, in_axes=(0, None))(keys, env.params)
    return states, jax.tree.map(lambda _: 0, states)


def rollout_fn(
    env: quadsim_jax.QuadSimEnv, axes, num_steps: int, autoreset: bool = False, chunk_size: int | None = None
):
    """state -> state after `num_steps` vmapped env steps under `pd_policy`, as one `lax.scan`.

    With `chunk_size`, the scan runs over `chunk_size` envs at a time (`quadsim_jax.rollout.chunked`).
    """
    step = (lambda s, a: env.step_autoreset(s, a)[0]) if autoreset else env.step
    vstep = jax.vmap(lambda s: step(s, pd_policy(s.obs)), in_axes=(axes,), out_axes=axes)

    def run(states):
        return jax.lax.scan(lambda s, _: (vstep(s), None), states, None, length=num_steps)[0]

    if chunk_size is None:
        return run
    return lambda states: chunked(run, states, chunk_size)


def single_rollout_fn(env: quadsim_jax.QuadSimEnv, num_steps: int, autoreset: bool = False):
    """state -> state after `num_steps` steps of one env (no vmap) under `pd_policy`, as one `lax.scan`."""
    step = (lambda s, a: env.step_autoreset(s, a)[0]) if autoreset else env.step

    def run(state):
        return jax.lax.scan(lambda s, _: (step(s, pd_policy(s.obs)), None), state, None, length=num_steps)[0]

    return run


def state_bytes(states, batch: int) -> float:
    """Bytes of env state per env."""
    return sum(leaf.nbytes for leaf in jax.tree.leaves(states)) / batch


def steps_for(batch: int, target_env_steps: int, max_steps: int) -> int:
    """Scan length giving about `target_env_steps` env steps per call (at least 10)."""
    return int(np.clip(target_env_steps // batch, 10, max_steps))


def measure(
    variant: str,
    batch: int,
    target_env_steps: int = 2_000_000,
    max_steps: int = 20_000,
    shared_params: bool = True,
    autoreset: bool = False,
    min_total: float = 0.3,
) -> dict[str, Any]:
    """One row: env steps/s of `variant` at `batch` envs (a batch of 1 is one env, no vmap), compile
    seconds, state bytes per env."""
    env = quadsim_jax.make(**VARIANTS[variant])
    num_steps = steps_for(batch, target_env_steps, max_steps)
    if batch == 1:
        states = env.reset(jax.random.PRNGKey(0))
        fn = single_rollout_fn(env, num_steps, autoreset)
    else:
        states, axes = batched_states(env, jax.random.PRNGKey(0), batch, shared_params)
        fn = rollout_fn(env, axes, num_steps, autoreset)
    compiled, compile_s = compile_seconds(fn, states)
    seconds, reps = best_seconds(compiled, states, min_total=min_total)
    final = compiled(states)
    return {
        "jax": jax.__version__,
        "variant": variant,
        "batch": batch,
        "autoreset": autoreset,
        "shared_params": shared_params,
        "num_steps": num_steps,
        "reps": reps,
        "seconds": seconds,
        "steps_per_s": batch * num_steps / seconds,
        "compile_s": compile_s,
        "state_bytes_per_env": state_bytes(states, batch),
        "finite_fraction": float(jnp.mean(jnp.all(jnp.isfinite(final.x.reshape(-1, 6)), axis=-1))),
    }


def step_compile_seconds(variant: str = "nonlinear-deterministic") -> dict[str, float]:
    """Compile seconds of one jitted `step` and of `reset` for a single env."""
    env = quadsim_jax.make(**VARIANTS[variant])
    state = env.reset(jax.random.PRNGKey(0))
    _, step_s = compile_seconds(env.step, state, jnp.zeros(3, state.x.dtype))
    _, reset_s = compile_seconds(env.reset, jax.random.PRNGKey(0))
    return {"step_compile_s": step_s, "reset_compile_s": reset_s}


def sweep(quick: bool = False, variants=None, batch_sizes=None, log=print) -> dict[str, Any]:
    """Every variant over every batch size (params shared by the batch), plus `step_autoreset` and per-env
    params (as brax training carries them) on the default variant."""
    variants = list(VARIANTS) if variants is None else variants
    default = variants[0]
    if batch_sizes is None:
        batch_sizes = QUICK_BATCH_SIZES if quick else BATCH_SIZES
    options = {"target_env_steps": 20_000, "max_steps": 200, "min_total": 0.0} if quick else {}
    rows = []
    for variant in variants:
        for batch in batch_sizes if (variant == default or not quick) else batch_sizes[-1:]:
            rows.append(measure(variant, batch, **options))
            log(_describe(rows[-1]))
    extra_batches = batch_sizes[-1:] if quick else tuple(b for b in batch_sizes if b in (1, 1024, 16384, 131072))
    for batch in extra_batches:
        for kwargs in ({"autoreset": True}, {"autoreset": True, "shared_params": False}, {"shared_params": False}):
            rows.append(measure(default, batch, **kwargs, **options))
            log(_describe(rows[-1]))
    return {"rows": rows, **step_compile_seconds(default)}


def _describe(row: dict[str, Any]) -> str:
    flags = ("autoreset " if row["autoreset"] else "") + ("" if row["shared_params"] else "per-env-params ")
    return (
        f"{row['variant']:24s} {flags:24s} batch {row['batch']:>7d}: {row['steps_per_s'] / 1e6:8.3f} M steps/s"
        f"  (compile {row['compile_s']:.2f} s, {row['state_bytes_per_env']:.0f} B/env)"
    )
