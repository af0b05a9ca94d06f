"""The ring replay buffer against a plain Python queue: what it keeps, how it samples, vmapped over seeds."""

import collections

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from quadsim_jax.agents.replay import RingBuffer

EXAMPLE = {"obs": jnp.zeros(2), "reward": jnp.zeros(())}


def _batch(start, size=2):
    ids = jnp.arange(start, start + size, dtype=jnp.float32)
    return {"obs": jnp.stack([ids, -ids], axis=1), "reward": ids * 10}


def _stored(buffer, state):
    rows = jax.vmap(buffer._unravel)(state.data[: int(buffer.size(state))])
    return sorted(np.asarray(rows["reward"] / 10).astype(int).tolist())


def test_it_keeps_the_last_capacity_transitions_as_a_queue_would():
    buffer = RingBuffer(EXAMPLE, capacity=6, batch=2, sample_size=4)
    state, queue = buffer.init(), collections.deque(maxlen=6)
    for step in range(7):
        state = buffer.insert(state, _batch(2 * step))
        queue.extend([2 * step, 2 * step + 1])
        assert _stored(buffer, state) == sorted(queue)
    rows = jax.vmap(buffer._unravel)(state.data)
    np.testing.assert_array_equal(rows["obs"][:, 0], rows["reward"] / 10)  # rows stay whole
    np.testing.assert_array_equal(rows["obs"][:, 1], -rows["reward"] / 10)


def test_samples_are_uniform_over_the_stored_transitions_only():
    buffer = RingBuffer(EXAMPLE, capacity=8, batch=2, sample_size=40_000)
    state = buffer.init()
    for step in range(3):  # 6 of 8 rows filled: ids 0..5
        state = buffer.insert(state, _batch(2 * step))
    ids = np.asarray(buffer.sample(state, jax.random.PRNGKey(0))["reward"] / 10).astype(int)
    counts = np.bincount(ids, minlength=8)
    assert counts[6:].sum() == 0
    assert stats.chisquare(counts[:6]).pvalue > 1e-3


def test_vmapped_over_seeds_each_buffer_is_its_own():
    buffer = RingBuffer(EXAMPLE, capacity=4, batch=2, sample_size=4)
    states = jax.vmap(lambda _: buffer.init())(jnp.arange(2))
    for step in range(3):
        batches = jax.tree.map(lambda a, b: jnp.stack([a, b]), _batch(2 * step), _batch(100 + 2 * step))
        states = jax.vmap(buffer.insert)(states, batches)
    first, second = (jax.tree.map(lambda x, i=i: x[i], states) for i in range(2))
    assert _stored(buffer, first) == [2, 3, 4, 5]
    assert _stored(buffer, second) == [102, 103, 104, 105]


def test_capacity_must_hold_whole_insert_batches():
    with pytest.raises(ValueError, match="capacity must be a positive multiple of the insert batch 4"):
        RingBuffer(EXAMPLE, capacity=6, batch=4, sample_size=1)
