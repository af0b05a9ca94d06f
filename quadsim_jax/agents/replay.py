"""A ring replay buffer as a pytree: the last `capacity` transitions, sampled uniformly with replacement.

brax's `UniformSamplingQueue` keeps the same transitions, but makes room with a `lax.cond` around a roll of
the whole buffer; vmapped over seeds, the cond becomes a select and the roll runs on every insert. Here an
insert writes `batch` rows at `position % capacity` (capacity a multiple of `batch`, so a write never wraps)
and nothing else moves.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct
from jax.flatten_util import ravel_pytree


@struct.dataclass
class ReplayState:
    """The stored rows and how many were ever inserted."""

    data: jax.Array  # (capacity, row size) flattened transitions
    inserted: jax.Array  # () int32 rows inserted so far


class RingBuffer:
    """`insert` batches of `batch` transitions shaped like `example`; `sample` `sample_size` of the stored ones."""

    def __init__(self, example: Any, capacity: int, batch: int, sample_size: int):
        if capacity < batch or capacity % batch:
            raise ValueError(f"capacity must be a positive multiple of the insert batch {batch}; got {capacity}")
        flat, self._unravel = ravel_pytree(example)
        self.capacity, self.batch, self.sample_size = capacity, batch, sample_size
        self._row = flat.shape[0]
        self._dtype = flat.dtype

    def init(self) -> ReplayState:
        """An empty buffer."""
        return ReplayState(data=jnp.zeros((self.capacity, self._row), self._dtype), inserted=jnp.zeros((), jnp.int32))

    def insert(self, state: ReplayState, transitions: Any) -> ReplayState:
        """`state` with the (batch, ...) `transitions` written over the oldest rows."""
        rows = jax.vmap(lambda t: ravel_pytree(t)[0])(transitions)
        position = state.inserted % self.capacity
        data = jax.lax.dynamic_update_slice_in_dim(state.data, rows.astype(self._dtype), position, axis=0)
        return ReplayState(data=data, inserted=state.inserted + self.batch)

    def sample(self, state: ReplayState, key: jax.Array) -> Any:
        """`sample_size` stored transitions drawn uniformly with replacement (a leading batch axis)."""
        size = jnp.minimum(state.inserted, self.capacity)
        index = jax.random.randint(key, (self.sample_size,), 0, size)
        return jax.vmap(self._unravel)(state.data[index])

    def size(self, state: ReplayState) -> jax.Array:
        """Transitions stored."""
        return jnp.minimum(state.inserted, self.capacity)
