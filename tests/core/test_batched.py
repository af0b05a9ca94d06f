"""The batched API: sharded over host devices and chunked, equal to single-env rollouts; the core without the
adapters' libraries."""

import json
import os
import re
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import quadsim_jax

ZERO = quadsim_jax.stateless(lambda obs: jnp.zeros(3))
POLICY = quadsim_jax.stateless(lambda obs: jnp.clip(2.0 * obs[::2] + 0.3 * obs[1::2], -1.0, 1.0))


def _subprocess(code: str, env_extra: dict[str, str]) -> dict:
    env = {**os.environ, **env_extra}
    out = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)], env=env, capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_batched_returns_are_the_recorded_rollouts_total_rewards():
    env = quadsim_jax.make(nonlinear=True, stochastic=True, t_end=1.0)
    key = jax.random.key(5)
    returns, final = quadsim_jax.batched_returns(env, POLICY, key, num_envs=9, chunk_size=4)
    trajectory, whole = quadsim_jax.batched_rollout(env, POLICY, key, num_envs=9, chunk_size=None)
    assert returns.shape == (9,) and final.x.shape == (9, 6)
    np.testing.assert_allclose(np.asarray(returns), np.asarray(trajectory.total_reward), rtol=1e-5)
    np.testing.assert_allclose(np.asarray(final.x), np.asarray(whole.x), rtol=1e-5, atol=1e-6)


def test_a_bad_chunk_size_is_a_value_error():
    env = quadsim_jax.make()
    with pytest.raises(ValueError, match="chunk_size"):
        quadsim_jax.batched_returns(env, POLICY, jax.random.key(0), num_envs=4, chunk_size=0)


def test_sharded_over_two_host_devices_equals_the_single_env_rollouts():
    """7 envs over 2 forced host devices (padded to 8), 2 per chunk: each env's rollout is its own."""
    code = """
        import json, jax, jax.numpy as jnp, numpy as np
        import quadsim_jax
        assert jax.local_device_count() == 2
        env = quadsim_jax.make(nonlinear=True, stochastic=True, t_end=0.4)
        policy = quadsim_jax.stateless(lambda o: jnp.clip(2.0 * o[::2] + 0.3 * o[1::2], -1.0, 1.0))
        key = jax.random.key(3)
        trajectory, final = quadsim_jax.batched_rollout(env, policy, key, num_envs=7, chunk_size=2)
        returns, _ = quadsim_jax.batched_returns(env, policy, key, num_envs=8)
        single = [jax.jit(lambda k: quadsim_jax.rollout(env, policy, k))(k)[0] for k in jax.random.split(key, 7)]
        print(json.dumps({
            "devices": len(returns.sharding.device_set),
            "shape": list(trajectory.x.shape),
            "x_error": float(max(np.abs(np.asarray(trajectory.x[i]) - np.asarray(s.x)).max() for i, s in
                                 enumerate(single))),
            "return_error": float(max(abs(float(returns[i]) - float(s.total_reward)) for i, s in enumerate(single))),
        }))
    """
    out = _subprocess(code, {"XLA_FLAGS": "--xla_force_host_platform_device_count=2", "JAX_PLATFORMS": "cpu"})
    assert out["devices"] == 2 and out["shape"] == [7, 21, 6]
    assert out["x_error"] < 1e-5 and out["return_error"] < 1e-5, out


def test_the_core_runs_without_gymnasium_brax_or_matplotlib():
    code = """
        import importlib.abc, json, sys

        class Hide(importlib.abc.MetaPathFinder):
            def find_spec(self, name, path=None, target=None):
                if name.split(".")[0] in ("gymnasium", "brax", "matplotlib", "stable_baselines3", "torch"):
                    raise ModuleNotFoundError(f"No module named {name!r} (hidden)", name=name)
                return None

        sys.meta_path.insert(0, Hide())
        import jax, jax.numpy as jnp
        import quadsim_jax
        from quadsim_jax.controllers import CONTROLLERS
        env = quadsim_jax.make(nonlinear=True)
        states = jax.vmap(env.reset)(jax.random.split(jax.random.key(0), 16))
        states = jax.vmap(env.step)(states, jnp.zeros((16, 3)))
        idle = quadsim_jax.stateless(lambda o: jnp.zeros(3))
        returns, _ = quadsim_jax.batched_returns(env, idle, jax.random.key(1), 8)
        hidden = [m for m in sys.modules if m.split(".")[0] in ("gymnasium", "brax", "matplotlib")]
        print(json.dumps({"finite": bool(jnp.all(jnp.isfinite(returns))), "loaded": hidden,
                          "controllers": sorted(CONTROLLERS)}))
    """
    out = _subprocess(code, {})
    assert out["finite"] and out["loaded"] == [] and "LQR" in out["controllers"]


@pytest.mark.parametrize(
    "kwargs, says",
    [
        ({"num_envs": 0}, "num_envs must be a positive int; got 0"),
        ({"num_envs": 2.5}, "num_envs must be a positive int; got 2.5"),
        ({"num_envs": 4, "num_steps": -3}, "num_steps must be a positive int or None; got -3"),
        ({"num_envs": 10**9}, "a batch of 1,000,000,000 envs needs at least"),  # refused, not std::bad_alloc
    ],
)
@pytest.mark.parametrize("batched", [quadsim_jax.batched_returns, quadsim_jax.batched_rollout])
def test_batch_sizes_out_of_range_raise_before_allocating(batched, kwargs, says):
    with pytest.raises(ValueError, match=re.escape(says)):
        batched(quadsim_jax.make(), ZERO, jax.random.PRNGKey(0), **kwargs)


def test_a_recorded_batch_counts_its_history_in_the_memory_estimate():
    env = quadsim_jax.make()
    with pytest.raises(ValueError, match="a batch of 10,000,000 envs needs at least"):
        quadsim_jax.batched_rollout(env, ZERO, jax.random.PRNGKey(0), num_envs=10**7)
    returns, _ = quadsim_jax.batched_returns(env, ZERO, jax.random.PRNGKey(0), num_envs=4, num_steps=3)
    assert returns.shape == (4,)


@pytest.mark.parametrize(
    "field, value, says",
    [
        ("inertia", np.ones(2), "params.inertia must have shape (3,) for one env; got (2,)"),
        ("mass", np.ones(3), "params.mass must have shape () for one env; got (3,)"),
    ],
)
def test_a_wrong_shaped_params_given_to_reset_names_the_field_when_traced(field, value, says):
    env = quadsim_jax.make()
    bad = env.params.replace(**{field: jnp.asarray(value, jnp.float32)})
    for reset in (env.reset, jax.jit(env.reset)):
        with pytest.raises(ValueError, match=re.escape(says)):
            reset(jax.random.PRNGKey(0), bad)
    batched = jax.tree.map(lambda x: jnp.stack([x, x]), env.params)  # one row per env, through vmap
    assert jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(0), 2), batched).x.shape == (2, 6)
    with pytest.raises(ValueError, match=re.escape("params.inertia must have shape (3,) for one env; got (2, 3)")):
        env.reset(jax.random.PRNGKey(0), batched)
    with pytest.raises(TypeError, match="params must be an EnvParams"):
        env.reset(jax.random.PRNGKey(0), {"mass": 1.0})
