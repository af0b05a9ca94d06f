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
from train import flags

CACHE = "quadsim_jax_compilation_cache"  # the key of the folder in a pytest-xdist worker's input
_FOLDER = pytest.StashKey[str]()


def pytest_configure(config):
    worker = getattr(config, "workerinput", None)
    folder = worker[CACHE] if worker else tempfile.mkdtemp(prefix="quadsim-jax-test-cache-")
    config.stash[_FOLDER] = folder
    flags.use_compilation_cache(folder)
    os.environ["JAX_COMPILATION_CACHE_DIR"] = folder
    os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = str(flags.CACHED_COMPILE_SECONDS)


@pytest.hookimpl(optionalhook=True)
def pytest_configure_node(node):
    node.workerinput[CACHE] = node.config.stash[_FOLDER]


def pytest_unconfigure(config):
    if not hasattr(config, "workerinput"):
        shutil.rmtree(config.stash[_FOLDER], ignore_errors=True)
