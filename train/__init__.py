"""Training and comparison command lines for quadsim-jax (`python -m train --help`)."""
