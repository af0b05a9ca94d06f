"""The CLI's shared pieces: the stderr filter keeps real messages and drops only XLA's false AOT mismatch."""

import subprocess
import sys

SPURIOUS = (
    "E1215 22:45:54.386257   21827 cpu_aot_loader.cc:220] Loading XLA:CPU AOT result. Target machine feature "
    "+prefer-no-gather is not  supported on the host machine. Machine type used for XLA:CPU compilation doesn't match"
)
REAL = (
    "E1215 22:45:54.386257   21827 cpu_aot_loader.cc:220] Loading XLA:CPU AOT result. Target machine feature "
    "+avx512f is not  supported on the host machine."
)


def test_the_filter_drops_only_the_tuning_feature_mismatch_at_the_file_descriptor():
    script = (
        "import os, sys\n"
        "from train.cli import dropping_stderr_lines\n"
        "with dropping_stderr_lines():\n"
        f"    os.write(2, {SPURIOUS!r}.encode() + b'\\n')\n"
        f"    os.write(2, {REAL!r}.encode() + b'\\n')\n"
        "    print('python warning', file=sys.stderr)\n"
        "print('after', file=sys.stderr)\n"
    )
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    lines = result.stderr.splitlines()
    assert lines == [REAL, "python warning", "after"]
