"""The CLI's shared pieces: the stderr filter keeps real messages and drops only XLA's false cache alarms."""

import subprocess
import sys

SPURIOUS = (
    "E1215 22:45:54.386257   21827 cpu_aot_loader.cc:220] Loading XLA:CPU AOT result. Target machine feature "
    "+prefer-no-gather is not  supported on the host machine. Machine type used for XLA:CPU compilation doesn't match"
)
PJRT = (
    "W1217 09:12:03.123456   4242 pjrt_executable.cc:642] Assume version compatibility. PjRt-IFRT does not track "
    "XLA executable versions."
)
REAL = (
    "E1215 22:45:54.386257   21827 cpu_aot_loader.cc:220] Loading XLA:CPU AOT result. Target machine feature "
    "+avx512f is not  supported on the host machine."
)


def test_the_filter_drops_only_the_false_cache_alarms_at_the_file_descriptor():
    script = (
        "import os, sys\n"
        "from train.cli import dropping_stderr_lines\n"
        "with dropping_stderr_lines():\n"
        f"    os.write(2, {SPURIOUS!r}.encode() + b'\\n')\n"
        f"    os.write(2, {REAL!r}.encode() + b'\\n')\n"
        f"    os.write(2, {PJRT!r}.encode() + b'\\n')\n"
        "    print('python warning', file=sys.stderr)\n"
        "print('after', file=sys.stderr)\n"
    )
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    lines = result.stderr.splitlines()
    assert lines == [REAL, "python warning", "after"]


def test_a_trainers_help_prints_its_flags_without_importing_brax():
    script = (
        "import sys\n"
        "from train.__main__ import main\n"
        "assert main(['ppo', '--help']) == 0\n"
        "print('brax imported:', any(name.split('.')[0] == 'brax' for name in sys.modules))\n"
    )
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert "--num-timesteps" in result.stdout and "networks (RunConfig.network)" in result.stdout
    assert "brax imported: False" in result.stdout


def test_json_is_written_whole_and_a_damaged_file_is_named(tmp_path):
    import json
    import math

    import pytest

    from train.cli import UsageError, read_json, write_json

    path = tmp_path / "metrics.json"
    write_json(path, {"reward": math.nan, "steps": [1, 2]})
    assert json.loads(path.read_text()) == {"reward": None, "steps": [1, 2]}  # strict JSON
    assert [p.name for p in tmp_path.iterdir()] == ["metrics.json"]  # the temporary name is gone
    path.write_text('{"reward": -0.9')  # half a file, as a killed writer without the rename would leave
    with pytest.raises(UsageError, match=f"{path} is not readable JSON"):
        read_json(path)


def _resolves(dotted: str) -> bool:
    """Whether `dotted` (a module, or an attribute path inside one) exists."""
    import importlib

    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            target = importlib.import_module(".".join(parts[:cut]))
        except ImportError:
            continue
        try:
            for name in parts[cut:]:
                target = getattr(target, name)
        except AttributeError:
            return False
        return True
    return False


def _help(main, argv: list[str]) -> int:
    """The exit status of `main(argv)`, which prints a help text (argparse exits, the dispatcher returns)."""
    try:
        return int(main(argv) or 0)
    except SystemExit as exit_:
        return int(exit_.code or 0)


def test_every_help_text_runs_and_every_name_it_gives_exists(capsys):
    import re

    import benchmarks.__main__ as benchmarks_main
    from train import __main__ as train_main

    texts = {}
    for command in ("", *train_main.COMMANDS):
        assert _help(train_main.main, [command, "--help"] if command else ["--help"]) == 0, command
        texts[f"python -m train {command}"] = capsys.readouterr().out
    assert _help(benchmarks_main.main, ["--help"]) == 0
    texts["python -m benchmarks"] = capsys.readouterr().out
    named = set()
    for name, text in texts.items():
        assert text.startswith("usage: "), name
        for dotted in set(re.findall(r"\b(quadsim_jax(?:\.[A-Za-z_]\w*)+)", text)):
            assert _resolves(dotted), f"{name} --help names {dotted}, which does not exist"
            named.add(dotted)
    assert "quadsim_jax.agents.checkpoint.load_policy" in named  # compare's: the check reads what it should
    assert not _resolves("quadsim_jax.checkpoint.load_policy")  # the name compare --help once gave
