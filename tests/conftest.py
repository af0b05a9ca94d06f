"""Set once for every test: the package imported first (its XLA:CPU flag reaches XLA before JAX starts)."""

import quadsim_jax  # noqa: F401
