"""A step's Gaussian noise and next key from one pass of the key's threefry hash, laid out per scalar.

`jax.random.split` and `jax.random.normal` on one env's key build small (n, 2) arrays; under `vmap` their
minor axis is that tiny n, which XLA:CPU vectorises poorly. Here every hash block is a scalar computation
(a batch axis of its own under `vmap`). The words are those of `jax.random.split(key, blocks)` with
threefry's partitionable counters (JAX's default): block 0 is the next key, the others' words become
uniforms and normals exactly as `jax.random.uniform` and `jax.random.normal` map bits.

The hash is written out round by round (`threefry2x32`): on a CPU, JAX lowers its threefry primitive to a
rolled loop, a pass over memory per round. The words and the normals each pass an optimisation barrier, so
XLA computes them once rather than again inside every consumer of the noise.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

THREEFRY = "threefry2x32"  # the key implementation whose hash the draw reproduces
_MANTISSA_BITS = 23
_ONE_BITS = np.uint32(0x3F800000)  # float32 1.0
_LOW = np.nextafter(np.float32(-1.0), np.float32(0.0))  # jax.random.normal's open lower bound
_ROTATIONS = ((13, 15, 26, 6), (17, 29, 16, 24))  # Threefry-2x32's rotation constants, alternating by 4 rounds
_PARITY = np.uint32(0x1BD11BDA)  # Threefish's key-schedule parity constant


def next_key_and_normals(key: jax.Array, n: int) -> tuple[jax.Array, jax.Array]:
    """(next key, (n,) float32 standard normals) from one threefry key, raw (uint32 (2,)) or typed."""
    typed = jnp.issubdtype(key.dtype, jax.dtypes.prng_key)
    if typed and str(jax.random.key_impl(key)) != THREEFRY:
        key, sub = jax.random.split(key)
        return key, jax.random.normal(sub, (n,))
    data = jax.random.key_data(key) if typed else key
    blocks = [threefry2x32(data[0], data[1], np.uint32(0), np.uint32(i)) for i in range(1 + (n + 1) // 2)]
    next_data = jnp.stack(blocks[0])
    words = jax.lax.optimization_barrier(tuple(w for block in blocks[1:] for w in block)[:n])
    normals = jnp.stack(jax.lax.optimization_barrier(tuple(standard_normal(w) for w in words)))
    return (jax.random.wrap_key_data(next_data, impl=jax.random.key_impl(key)) if typed else next_data), normals


def threefry2x32(k0: jax.Array, k1: jax.Array, c0: jax.Array, c1: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Threefry-2x32 with 20 rounds of uint32 key (k0, k1) on counter (c0, c1), as straight-line arithmetic."""
    schedule = (k0, k1, k0 ^ k1 ^ _PARITY)
    x0, x1 = c0 + schedule[0], c1 + schedule[1]
    for i in range(5):
        for r in _ROTATIONS[i % 2]:
            x0 = x0 + x1
            x1 = ((x1 << np.uint32(r)) | (x1 >> np.uint32(32 - r))) ^ x0
        x0 = x0 + schedule[(i + 1) % 3]
        x1 = x1 + schedule[(i + 2) % 3] + np.uint32(i + 1)
    return x0, x1


def standard_normal(word: jax.Array) -> jax.Array:
    """A uint32 word mapped to a standard normal as `jax.random.normal` maps its bits."""
    unit = jax.lax.bitcast_convert_type((word >> (32 - _MANTISSA_BITS)) | _ONE_BITS, jnp.float32) - 1.0
    uniform = jnp.maximum(_LOW, unit * (1.0 - _LOW) + _LOW)
    return np.float32(np.sqrt(2.0)) * jax.lax.erf_inv(uniform)
