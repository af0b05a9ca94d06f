"""What the tests of `train` share: the repository's root, tiny training budgets and the one-line error check."""

import pathlib

REPO = pathlib.Path(__file__).resolve().parents[2]
# A tiny APG run: 40 updates of 16 envs x 16 steps, a small network, no robust test.
APG = ["--num-envs", "16", "--horizon-length", "16", "--num-timesteps", str(16 * 16 * 40), "--t-end", "1.0"]
APG += ["--hidden-layer-sizes", "8", "8", "--eval-episodes", "0", "--num-eval-envs", "16"]
PPO = "--num-timesteps 20000 --num-envs 32 --batch-size 32 --num-minibatches 4 --num-evals 2 --num-eval-envs 4"


def one_line(err: str) -> str:
    """The only line of `err`; fails if it holds more than one."""
    lines = err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


def scalars(folder: pathlib.Path) -> dict[str, list[tuple[int, float]]]:
    """Per tag, the `(step, value)` scalars of the TensorBoard event files in `folder`, read by TensorBoard itself."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(folder), size_guidance={"scalars": 0})  # 0: every event, none sampled away
    events.Reload()
    return {tag: [(event.step, event.value) for event in events.Scalars(tag)] for tag in events.Tags()["scalars"]}
