"""`python -m train COMMAND [options]`: one entry point for training, comparison and the paper's agents."""

from __future__ import annotations

import importlib
import os
import sys

# PPO on a CPU trains on two host devices, one per core, through brax's pmap path: 2 M steps took 47-50 s
# against 56-62 s on one device (benchmarks/RESULTS.md). A fixed count, not the core count, so a seed gives the
# same run on any CPU; `--max-devices-per-host 1` or a count in XLA_FLAGS overrides it. XLA reads the flag
# when its CPU backend starts, so it is set here, before any JAX import.
CPU_DEVICES = {"ppo": 2}
HOST_DEVICE_FLAG = "--xla_force_host_platform_device_count"

COMMANDS = {
    "ppo": ("train.brax_cli", "Brax PPO on the vectorised env, then the paper's evaluation"),
    "sac": ("train.brax_cli", "Brax SAC on the vectorised env, then the paper's evaluation"),
    "apg": ("train.brax_cli", "Brax analytic policy gradient through the differentiable dynamics"),
    "compare": ("train.compare", "classical controllers and checkpoints on the paper's test (Table 3, Figure 2)"),
    "sb3": ("train.sb3_agents", "the paper's Stable-Baselines3 agents through the Gymnasium adapter"),
}


def _usage() -> str:
    lines = ["usage: python -m train COMMAND [options]   (python -m train COMMAND --help for options)", ""]
    lines += [f"  {name:<8} {help_text}" for name, (_, help_text) in COMMANDS.items()]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Dispatches to the command's module, which exposes `main(command, argv)`."""
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ("-h", "--help"):
        print(_usage())
        return 0
    command, rest = argv[0], argv[1:]
    if command not in COMMANDS:
        print(f"unknown command {command!r}\n\n{_usage()}", file=sys.stderr)
        return 2
    if command in CPU_DEVICES and HOST_DEVICE_FLAG not in os.environ.get("XLA_FLAGS", ""):
        flags = f"{os.environ.get('XLA_FLAGS', '')} {HOST_DEVICE_FLAG}={CPU_DEVICES[command]}"
        os.environ["XLA_FLAGS"] = flags.strip()
    module = importlib.import_module(COMMANDS[command][0])
    return int(module.main(command, rest) or 0)


if __name__ == "__main__":
    sys.exit(main())
