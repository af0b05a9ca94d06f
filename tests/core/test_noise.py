"""The step's noise draw against Threefry's published test vectors, JAX's own split, a NumPy/SciPy restatement of
the bit mapping, and statistics."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import special, stats

from quadsim_jax.noise import next_key_and_normals, threefry2x32

N = 12


# Known-answer vectors of Threefry-2x32-20 from Random123 (Salmon et al. 2011, kat_vectors): key, counter, output.
THREEFRY_KAT = [
    ((0x00000000, 0x00000000), (0x00000000, 0x00000000), (0x6B200159, 0x99BA4EFE)),
    ((0xFFFFFFFF, 0xFFFFFFFF), (0xFFFFFFFF, 0xFFFFFFFF), (0x1CB996FC, 0xBB002BE7)),
    ((0x13198A2E, 0x03707344), (0x243F6A88, 0x85A308D3), (0xC4923A9C, 0x483DF7A0)),
]


@pytest.mark.parametrize(("key", "counter", "expected"), THREEFRY_KAT)
def test_threefry_matches_the_published_test_vectors(key, counter, expected):
    out = jax.jit(threefry2x32)(*map(np.uint32, key + counter))
    assert tuple(int(w) for w in out) == expected


def _data(key):
    return np.asarray(jax.random.key_data(key) if jnp.issubdtype(key.dtype, jax.dtypes.prng_key) else key)


@pytest.mark.parametrize("make_key", [jax.random.PRNGKey, jax.random.key], ids=["raw", "typed"])
def test_words_are_jax_split_and_normals_follow_jax_normal_bit_mapping(make_key):
    assert jax.config.jax_threefry_partitionable  # JAX's default since 0.5: the counters the draw reproduces
    key = make_key(11)
    next_key, normals = jax.jit(next_key_and_normals, static_argnums=1)(key, N)
    split = _data(jax.random.split(key, 1 + N // 2))
    np.testing.assert_array_equal(_data(next_key), split[0])
    words = split[1:].reshape(-1)
    unit = ((words >> 9) | np.uint32(0x3F800000)).view(np.float32) - np.float32(1)
    low = np.nextafter(np.float32(-1), np.float32(0))
    uniform = np.maximum(low, unit * (np.float32(1) - low) + low)  # float32, as jax.random.uniform computes it
    expected = np.sqrt(2.0) * special.erfinv(uniform.astype(np.float64))
    np.testing.assert_allclose(np.asarray(normals, np.float64), expected, rtol=1e-5, atol=1e-6)


def test_a_chain_of_draws_is_standard_normal_and_independent():
    n_keys, n_steps = 4096, 8

    def chain(key):
        def body(k, _):
            k, z = next_key_and_normals(k, N)
            return k, z

        return jax.lax.scan(body, key, None, length=n_steps)[1]

    z = np.asarray(jax.jit(jax.vmap(chain))(jax.random.split(jax.random.PRNGKey(0), n_keys)), np.float64)
    flat = z.reshape(-1)
    n = flat.size
    assert abs(flat.mean()) < 5 / np.sqrt(n) and abs(flat.var() - 1) < 5 * np.sqrt(2 / n)
    assert stats.kstest(flat, "norm").pvalue > 1e-3
    assert abs(stats.kurtosis(flat)) < 5 * np.sqrt(24 / n)
    per_component = z.reshape(-1, N)
    corr = np.corrcoef(per_component, rowvar=False)
    assert np.abs(corr - np.eye(N)).max() < 5 / np.sqrt(len(per_component))
    lag = np.corrcoef(z[:, :-1].reshape(-1), z[:, 1:].reshape(-1))[0, 1]  # one step to the next of a chain
    assert abs(lag) < 5 / np.sqrt(z[:, 1:].size)


def test_other_key_implementations_fall_back_to_jax_random():
    key = jax.random.key(3, impl="rbg")
    next_key, normals = next_key_and_normals(key, N)
    assert jax.random.key_impl(next_key) == jax.random.key_impl(key) and normals.shape == (N,)
    assert np.all(np.isfinite(np.asarray(normals)))
