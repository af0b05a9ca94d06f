"""Set once for every test run: the package imported first (its XLA:CPU flag reaches XLA before JAX starts), then
one compilation cache of the run's own.

The cache is a fresh folder that the run's pytest-xdist workers and every process a test starts share (through
`$JAX_COMPILATION_CACHE_DIR`, which the trainers' `--compilation-cache` defaults to): a program that two tests
compile is compiled once, and no test reads or writes the user's cache. The process that made it removes it.
"""

import os
import shutil
import tempfile

import pytest

import quadsim_jax  # noqa: F401

CACHE = "quadsim_jax_compilation_cache"  # the key of the folder in a pytest-xdist worker's input
MIN_COMPILE_SECONDS = 0.1  # the programs cached: those that took this long to compile, as `python -m train` does
_FOLDER = pytest.StashKey[str]()


def pytest_configure(config):
    import jax
    from jax.experimental.compilation_cache import compilation_cache

    worker = getattr(config, "workerinput", None)
    folder = worker[CACHE] if worker else tempfile.mkdtemp(prefix="quadsim-jax-test-cache-")
    config.stash[_FOLDER] = folder
    compilation_cache.reset_cache()  # a cache JAX opened already gives way to this folder
    jax.config.update("jax_compilation_cache_dir", folder)
    jax.config.update("jax_enable_compilation_cache", True)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_SECONDS)
    os.environ["JAX_COMPILATION_CACHE_DIR"] = folder
    os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = str(MIN_COMPILE_SECONDS)


@pytest.hookimpl(optionalhook=True)
def pytest_configure_node(node):
    node.workerinput[CACHE] = node.config.stash[_FOLDER]


def pytest_unconfigure(config):
    if not hasattr(config, "workerinput"):
        shutil.rmtree(config.stash[_FOLDER], ignore_errors=True)
