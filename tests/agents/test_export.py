"""An exported policy is the same controller: the C function (compiled warning-free) and the ONNX model give the JAX
policy's actions on the robust battery's observations, and the C function driving the env reproduces the paper's
test reward."""

import json
import re
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.training.acme import running_statistics, specs

from quadsim_jax import evaluation
from quadsim_jax.agents import checkpoint, export
from quadsim_jax.agents.configs import RunConfig
from quadsim_jax.controllers import CONTROLLERS
from tests.agents.fixtures import random_params
from train import export as export_cli

needs_cc = pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")
STRUCTURES = {  # every structural option and activation of the networks, over the three trainers
    "ppo-default": ("ppo", {}, {}),
    "ppo-full-gelu": ("ppo", {"per_axis_policy": False, "activation": "gelu"}, {}),
    "ppo-normal": ("ppo", {"distribution": "normal", "per_axis_policy": False, "activation": "relu"}, {}),
    "ppo-per-axis-normal-anchored": (
        "ppo",
        {"distribution": "normal", "anchored_policy": True, "activation": "tanh"},
        {},
    ),
    "sac-default": ("sac", {}, {}),
    "sac-anchored-elu": ("sac", {"odd_policy": False, "anchored_policy": True, "activation": "elu"}, {}),
    "apg-unnormalised": ("apg", {"per_axis_policy": False, "activation": "silu"}, {"normalize_observations": False}),
}


@pytest.fixture(scope="module")
def observations():
    """10 000 observations LQR meets on the robust battery: one compilation for every structure's test."""
    return export.battery_observations(CONTROLLERS["LQR"], 10_000)


def _checkpoint(tmp_path, name: str, observations: np.ndarray):
    """A checkpoint of random networks of `STRUCTURES[name]`, its normaliser fitted to `observations` and the
    policy's output layer scaled so that its action means reach about 2 on them: actions that span [-1, 1] and
    saturate, as a trained policy's do."""
    algo, network, trainer = STRUCTURES[name]
    config = RunConfig.default(algo).replace(network=network, trainer=trainer)
    _, params = random_params(algo, jax.random.PRNGKey(7), config)
    normaliser = running_statistics.init_state(specs.Array((6,), jnp.dtype("float32")))
    params = params._replace(normalizer=running_statistics.update(normaliser, jnp.asarray(observations)))
    unscaled = checkpoint.save(tmp_path / f"{name}-unscaled", 4096, params, config)
    actions = np.abs(np.asarray(jax.jit(export.action_fn(unscaled))(observations)))
    means = np.arctanh(np.minimum(actions, 1 - 1e-6)) if network.get("distribution") != "normal" else actions
    return checkpoint.save(tmp_path / name, 4096, _scaled(params, 2.0 / np.percentile(means, 99)), config)


def _scaled(params, factor: float):
    """`params` with the policy's output layer's kernel multiplied by `factor`."""
    tree = params.policy["params"]
    if "Dense_0" in tree:  # brax's policy of a normal distribution: its mean's own output layer
        tree = {**tree, "Dense_0": {**tree["Dense_0"], "kernel": tree["Dense_0"]["kernel"] * factor}}
    else:
        layers = tree.get("MLP_0", tree)
        last = max((k for k in layers if k.startswith("hidden_")), key=lambda k: int(k.split("_")[1]))
        layers = {**layers, last: {**layers[last], "kernel": layers[last]["kernel"] * factor}}
        tree = {**tree, "MLP_0": layers} if "MLP_0" in tree else layers
    return params._replace(policy={**params.policy, "params": tree})


@needs_cc
@pytest.mark.parametrize("name", STRUCTURES)
def test_the_c_function_computes_the_jax_policy_on_the_robust_batterys_observations(tmp_path, name, observations):
    folder = _checkpoint(tmp_path, name, observations)
    written = export.to_c(folder, tmp_path / "c")
    act = export.load_c(export.compile_c(tmp_path / "c"))  # -std=c99 -Wall -Wextra -Werror
    obs = observations
    assert obs.shape == (10_000, 6) and np.unique(obs, axis=0).shape[0] > 9_000
    expected = np.asarray(jax.jit(export.action_fn(folder))(obs))
    assert np.abs(expected).max() > 0.9 and np.abs(expected).min() < 0.1  # the actions span the range
    np.testing.assert_allclose(act(obs), expected, atol=1e-5, rtol=0)
    header = (tmp_path / "c" / export.C_HEADER).read_text()
    assert "void quadsim_policy(const float obs[6], float action[3]);" in header
    assert json.loads((folder / checkpoint.CHECKSUM_FILE).read_text())  # the digest named is of the checksums
    assert written["sha256"] in header and str(folder) in header
    source = (tmp_path / "c" / export.C_SOURCE).read_text()
    assert re.findall(r"#include <([^>]+)>", source) == ["math.h"] and "malloc" not in source
    weights = sum(int(np.prod(np.shape(x))) for x in jax.tree.leaves(checkpoint.load(folder).params.policy))
    normaliser = 12
    assert written["flash_bytes"] >= 4 * (weights + normaliser - 3 * ("normal" in name))  # a normal's std unused


@needs_cc
def test_the_c_function_driving_the_env_reproduces_the_paper_test_reward(tmp_path, observations):
    folder = _checkpoint(tmp_path, "ppo-default", observations)
    export.to_c(folder, tmp_path / "c")
    c_policy = export.host_policy(export.load_c(export.compile_c(tmp_path / "c")))
    variants = ("nonlinear-deterministic", "linear-stochastic")
    with_c = evaluation.evaluate(c_policy, variants=variants, timing_repeats=1)
    with_jax = evaluation.evaluate(checkpoint.load_policy(folder), variants=variants, timing_repeats=1)
    for variant in variants:
        reward = float(with_jax[variant].metrics["total_reward"])
        assert np.isfinite(reward) and reward < -0.5  # a real episode, not a zero one
        assert float(with_c[variant].metrics["total_reward"]) == pytest.approx(reward, abs=1e-4)


@pytest.mark.parametrize("name", STRUCTURES)
def test_the_onnx_model_computes_the_jax_policy(tmp_path, name, observations):
    pytest.importorskip("onnx")
    onnxruntime = pytest.importorskip("onnxruntime")
    folder = _checkpoint(tmp_path, name, observations)
    written = export.to_onnx(folder, tmp_path / "onnx")
    session = onnxruntime.InferenceSession(written["onnx"], providers=["CPUExecutionProvider"])
    assert [(i.name, i.shape) for i in session.get_inputs()] == [("obs", ["B", 6])]
    (actions,) = session.run(None, {"obs": observations})
    expected = np.asarray(jax.jit(export.action_fn(folder))(observations))
    np.testing.assert_allclose(actions, expected, atol=1e-5, rtol=0)
    np.testing.assert_allclose(session.run(None, {"obs": observations[:1]})[0], expected[:1], atol=1e-5, rtol=0)
    assert written["sha256"] in session.get_modelmeta().description


@needs_cc
def test_the_command_exports_a_run_folder_checks_it_and_refuses_what_it_cannot(tmp_path, capsys, observations):
    folder = _checkpoint(tmp_path, "apg-unnormalised", observations)
    out = tmp_path / "bench"
    assert export_cli.main("export", [str(folder), "--to", "c", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "flash (weights):" in printed and "checked: max |C - JAX| =" in printed
    report = json.loads((out / "export.json").read_text())
    assert report["check"]["max_abs_difference"] <= 1e-5 and report["check"]["observations"] == 2_000
    check = report["check"]
    assert check["paper_test_reward"] == pytest.approx(check["paper_test_reward_jax"], abs=1e-4)
    assert export_cli.main("export", [str(folder), "--to", "c", "--out", str(out)]) == 2
    assert "--overwrite replaces it" in capsys.readouterr().err
    for argv, says in (
        ([str(tmp_path / "missing"), "--to", "c"], "does not exist"),
        ([str(folder), "--to", "rust"], "invalid choice"),
        ([str(tmp_path), "--to", "c"], "name one of them"),
    ):
        assert export_cli.main("export", [*argv, "--out", str(tmp_path / "x")]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and says in err, err
        assert not (tmp_path / "x").exists()
