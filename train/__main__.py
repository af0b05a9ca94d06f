"""`python -m train COMMAND [options]`: one entry point for training, comparison and the paper's agents."""

from __future__ import annotations

import importlib
import os
import sys

# Training on a CPU runs on two host devices, one per core, for every trainer and the study alike (so a trainer's
# command runs the study's program). A fixed count, not the core count, so a seed gives the same run on any CPU;
# a count already in XLA_FLAGS wins. XLA reads the flag when its CPU backend starts, so it is set here, before
# any JAX import.
CPU_DEVICES = {"ppo": 2, "sac": 2, "apg": 2, "study": 2}
HOST_DEVICE_FLAG = "--xla_force_host_platform_device_count"

COMMANDS = {
    "ppo": ("train.trainers", "PPO on the vectorised env (1..N seeds in one program), then the paper's test"),
    "sac": ("train.trainers", "SAC on the vectorised env (1..N seeds in one program), then the paper's test"),
    "apg": ("train.trainers", "analytic policy gradient through the differentiable dynamics, then the paper's test"),
    "compare": ("train.compare", "classical controllers and checkpoints on the paper's test (Table 3, Figure 2)"),
    "sb3": ("train.sb3_agents", "the paper's Stable-Baselines3 agents through the Gymnasium adapter"),
    "study": ("train.study", "N seeds of each learned agent against the classical controllers, with intervals"),
    "export": ("train.export", "a checkpoint's policy as a dependency-free C function or an ONNX model"),
}


TRAINERS = tuple(name for name, (module, _) in COMMANDS.items() if module == "train.trainers")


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
        print(f"error: unknown command {command!r}; choose one of {', '.join(COMMANDS)}", file=sys.stderr)
        return 2
    if command in CPU_DEVICES and HOST_DEVICE_FLAG not in os.environ.get("XLA_FLAGS", ""):
        flags = f"{os.environ.get('XLA_FLAGS', '')} {HOST_DEVICE_FLAG}={CPU_DEVICES[command]}"
        os.environ["XLA_FLAGS"] = flags.strip()
    if command in TRAINERS and {"-h", "--help"} & set(rest):  # the flags alone: no trainer (nor brax) imported
        from train import flags

        flags.build_parser(command).print_help()
        return 0
    from train.cli import dropping_stderr_lines

    with dropping_stderr_lines():
        module = importlib.import_module(COMMANDS[command][0])
        return int(module.main(command, rest) or 0)


if __name__ == "__main__":
    sys.exit(main())
