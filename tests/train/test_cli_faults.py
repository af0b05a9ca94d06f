"""User mistakes on the command line of `python -m train sb3`: each is one line naming the
flag and what it allows, exit status 2, before anything is trained or written. Stable-Baselines3 itself is not
needed: these are refused before it is imported."""

import sys
import types

import pytest

from train import sb3_agents
from train.cli import UsageError


@pytest.mark.parametrize(
    "argv, says",
    [
        (["--seed", str(2**32)], "--seed must be in [0, 2**32 - 1]"),  # was the key of --seed 0
        (["--seed", str(2**70)], "--seed must be in [0, 2**32 - 1]"),
        (["--seed", "-1"], "--seed must be in [0, 2**32 - 1]"),
        (["--num-envs", "4", "--seed", str(2**32 - 3)], "--seed must be in [0, 2**32 - 4]"),  # env i: seed + i
        (["--num-envs", str(2**70)], "lower --num-envs"),  # a VecEnv that cannot fit, refused before it is built
        (["--torch-threads", "0"], "--torch-threads must be in [1, 2,147,483,647]"),
        (["--torch-threads", str(2**70)], "--torch-threads must be in [1, 2,147,483,647]"),
        (["--timing-repeats", "0"], "--timing-repeats must be at least 1"),
        (["--robust", str(2**70)], "lower --robust"),
    ],
)
def test_sb3_flags_out_of_range_exit_2_with_one_line(tmp_path, capsys, argv, says):
    out = tmp_path / "sb3"
    assert sb3_agents.main("sb3", ["--algos", "ppo", "--out", str(out), *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and says in err, err
    assert not out.exists()


def _fake_torch(cuda: bool) -> types.ModuleType:
    """What `check_device` uses of torch: `device` parses as torch's does (one of its types, an optional index)."""
    torch = types.ModuleType("torch")

    def device(text):
        kind, _, index = text.partition(":")
        if kind not in ("cpu", "cuda", "mps") or (index and not index.isdigit()):
            raise RuntimeError(f"Expected one of cpu, cuda, mps device type at start of device string: {text}")
        return types.SimpleNamespace(type=kind)

    def zeros(size, device):
        if device.type == "mps":
            raise RuntimeError("The MPS backend is not available on this machine.\nSecond line.")

    torch.device, torch.zeros = device, zeros
    torch.cuda = types.SimpleNamespace(is_available=lambda: cuda)
    return torch


def test_a_bad_device_is_one_line_naming_the_flag(monkeypatch):
    monkeypatch.setitem(sys.modules, "torch", _fake_torch(cuda=False))
    for device in ("cpu", "auto", "cpu:0"):
        sb3_agents.check_device(device)
    for device, says in (
        ("bogus", "--device must be auto or a torch device such as cpu, cuda or cuda:1; got 'bogus'"),
        ("cuda:x", "--device must be auto or a torch device"),
        ("cuda", "--device cuda: torch sees no CUDA device here"),
        ("mps", "--device mps: torch cannot use it here (The MPS backend is not available on this machine.)"),
    ):
        with pytest.raises(UsageError) as error:
            sb3_agents.check_device(device)
        assert says in str(error.value) and "\n" not in str(error.value)
    monkeypatch.setitem(sys.modules, "torch", _fake_torch(cuda=True))
    sb3_agents.check_device("cuda")


def test_a_bad_device_is_refused_by_the_real_torch():
    torch = pytest.importorskip("torch")
    sb3_agents.check_device("cpu")
    for device in ("bogus", "cpu:x") + (() if torch.cuda.is_available() else ("cuda", "cuda:0")):
        with pytest.raises(UsageError, match="--device") as error:
            sb3_agents.check_device(device)
        assert "\n" not in str(error.value)
