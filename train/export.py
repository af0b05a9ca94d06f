"""`python -m train export RUN_OR_CHECKPOINT --to c|onnx`: a trained policy for the test bench."""

from __future__ import annotations

import argparse
import pathlib
import shutil

import numpy as np

from train.cli import HelpFormatter, Parser, UsageError, claim_run_folder, run_folder, run_main, write_json

TARGETS = ("c", "onnx")
CHECK_OBSERVATIONS = 2_000  # the robust battery's observations the CLI checks an export on (the tests: 10 000)


def build_parser(command: str = "export") -> argparse.ArgumentParser:
    """The command's options."""
    parser = Parser(
        prog=f"python -m train {command}", description=__doc__.splitlines()[0], formatter_class=HelpFormatter
    )
    parser.add_argument("checkpoint", metavar="RUN_OR_CHECKPOINT", help="a run folder of one seed or a checkpoint")
    parser.add_argument("--to", choices=TARGETS, required=True, help="c: a header and a source; onnx: a model")
    parser.add_argument("--out", default=None, help="output folder (default: a new runs/export-<timestamp>)")
    parser.add_argument("--overwrite", action="store_true", help="replace the export that --out holds")
    parser.add_argument("--compiler", default="cc", help="the C compiler of the check ('' skips it)")
    return parser


def main(command: str = "export", argv: list[str] | None = None) -> int:
    """Writes the export and checks it; returns the exit status."""
    return run_main(lambda a: _main(command, a), argv)


def _main(command: str, argv: list[str] | None) -> int:
    from quadsim_jax.agents import checkpoint, export

    args = build_parser(command).parse_args(argv)
    try:
        source = checkpoint.resolve(args.checkpoint)
        export.graph(source) if args.to == "c" else checkpoint.load(source)
    except ValueError as error:
        raise UsageError(f"{args.checkpoint}: {error}") from None
    if args.to == "onnx":
        try:
            import onnx  # noqa: F401
        except ModuleNotFoundError as missing:
            raise UsageError(
                f"--to onnx needs the onnx package ({missing.name} is not installed): pip install -e '.[export]'"
            ) from None
    out = run_folder(args.out, command)
    claim_run_folder(out, command, overwrite=args.overwrite)
    print(f"exporting the deterministic policy of {source} to {args.to.upper()} in {out}", flush=True)
    written = export.to_c(source, out) if args.to == "c" else export.to_onnx(source, out)
    if args.to == "c":
        print(f"  {written['header']}\n  {written['source']}", flush=True)
        print(
            f"  flash (weights): {written['flash_bytes']:,d} bytes; stack: about {written['stack_bytes']:,d} bytes; "
            f"{written['multiply_adds']:,d} multiply-adds per call"
        )
        written["check"] = _check_c(export, source, out, args.compiler)
    else:
        print(f"  {written['onnx']} ({written['bytes']:,d} bytes)", flush=True)
        written["check"] = _check_onnx(export, source, written["onnx"])
    write_json(out / "export.json", written)
    return 0


def _check_c(export, source: pathlib.Path, out: pathlib.Path, compiler: str) -> dict | None:
    """Compiles the C pair and compares it with the JAX policy; None (said) where no compiler is found."""
    if not compiler or shutil.which(compiler) is None:
        print(f"  not checked: no C compiler {compiler!r} here (--compiler names one)")
        return None
    try:
        library = export.compile_c(out, compiler)
    except RuntimeError as error:
        raise UsageError(f"the exported C does not compile cleanly with {compiler}: {error}") from None
    act = export.load_c(library)
    return {**_compare("C", act, export, source), **_paper_test(export, source, export.host_policy(act))}


def _paper_test(export, source: pathlib.Path, exported) -> dict:
    """The paper's test (nonlinear deterministic) with the exported policy driving the env, beside the JAX policy."""
    from quadsim_jax import evaluation
    from quadsim_jax.agents import checkpoint

    variant = ("nonlinear-deterministic",)
    rewards = [
        float(evaluation.evaluate(policy, variants=variant, timing_repeats=1)[variant[0]].metrics["total_reward"])
        for policy in (exported, checkpoint.load_policy(source))
    ]
    print(f"  paper's test (nonlinear deterministic): total reward {rewards[0]:.6f} (the JAX policy: {rewards[1]:.6f})")
    return {"paper_test_reward": rewards[0], "paper_test_reward_jax": rewards[1]}


def _check_onnx(export, source: pathlib.Path, model: str) -> dict | None:
    """Runs the model with onnxruntime and compares it with the JAX policy; None (said) without onnxruntime."""
    try:
        import onnxruntime
    except ModuleNotFoundError:
        print("  not checked: onnxruntime is not installed (the export extra has it)")
        return None
    session = onnxruntime.InferenceSession(model, providers=["CPUExecutionProvider"])
    name = session.get_inputs()[0].name
    return _compare("ONNX", lambda obs: session.run(None, {name: np.asarray(obs, np.float32)})[0], export, source)


def _compare(label: str, act, export, source: pathlib.Path) -> dict:
    import jax

    obs = export.battery_observations(source, CHECK_OBSERVATIONS)  # the policy's own states
    expected = np.asarray(jax.jit(export.action_fn(source))(obs))
    difference = float(np.max(np.abs(np.asarray(act(obs)) - expected)))
    print(f"  checked: max |{label} - JAX| = {difference:.2g} over {len(obs):,d} robust-battery observations")
    return {"observations": len(obs), "max_abs_difference": difference}
