"""brax's trainers under this JAX: one compilation of their pmapped epoch, however many epochs run."""

import jax
import jax.numpy as jnp
import numpy as np

from quadsim_jax import _brax_compat


def _epochs(count):
    """Three epochs of a pmapped update over a replicated state, as brax's APG and SAC loops run them;
    how many times the update was traced."""
    traces = []

    def epoch(state, env_state):
        traces.append(1)
        return jax.tree.map(lambda x: x + 1.0, state), env_state * 2.0

    update = jax.pmap(epoch, axis_name="i")
    state = jax.device_put_replicated({"w": jnp.zeros(3), "b": jnp.ones(())}, jax.local_devices())
    env_state = jax.jit(lambda: jnp.ones((jax.local_device_count(), 4)))()
    for _ in range(count):
        state, env_state = update(state, env_state)
    return len(traces), state


def test_the_pmapped_epoch_is_traced_once():
    with _brax_compat.trainer_compiles_once():
        traces, state = _epochs(3)
    assert traces == 1
    np.testing.assert_array_equal(np.asarray(state["w"]), 3.0)  # the same numbers
    assert jax.pmap is not None and jax.pmap.__module__.startswith("jax")  # restored on exit


def test_without_it_the_epoch_is_traced_again():
    traces, _ = _epochs(3)
    assert traces > 1  # what the shim works around; if JAX fixes this, the shim can go


def _evaluations(count):
    """brax's Evaluator run `count` times with params first replicated, then from a pmapped update (as the
    trainers hand them over); how many times its episode was traced."""
    from brax.training import acting

    from quadsim_jax.adapters.brax import BraxQuadSimEnv, wrap_for_training
    from quadsim_jax.env import make

    traces = []

    def policy_of(params):
        def policy(obs, key):
            traces.append(1)
            return jnp.tanh(obs[..., ::2] * params["gain"]), {}

        return policy

    env = wrap_for_training(BraxQuadSimEnv(make(t_end=0.1)), episode_length=5, action_repeat=1)
    evaluator = acting.Evaluator(
        env, policy_of, num_eval_envs=2, episode_length=5, action_repeat=1, key=jax.random.PRNGKey(0)
    )
    params = jax.device_put_replicated({"gain": jnp.ones(())}, jax.local_devices())
    update = jax.pmap(lambda p: jax.tree.map(lambda x: x * 0.5, p), axis_name="i")
    rewards = []
    for _ in range(count):
        rewards.append(evaluator.run_evaluation(jax.tree.map(lambda x: x[0], params), {})["eval/episode_reward"])
        params = update(params)
    return len(traces), rewards


def test_the_evaluation_episode_is_traced_once():
    with _brax_compat.trainer_compiles_once():
        traces, rewards = _evaluations(3)
    assert traces == 1
    assert len(set(rewards)) == 3  # each evaluation used its own params
    assert _evaluations(3)[1] == rewards  # the same numbers as without the shim
