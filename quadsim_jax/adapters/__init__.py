"""Adapters of the core env to other libraries' interfaces: Gymnasium, Stable-Baselines3, Brax and gymnax.

Each is imported on its own (`quadsim_jax.adapters.gymnasium`, `.sb3`, `.brax`, `.gymnax`) so that using one does
not import the others' libraries.
"""
