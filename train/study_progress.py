"""The study's progress lines: tasks done of all, the time so far and the time its remaining tasks will take."""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Mapping, Sequence

EVALUATION = "evaluation"  # the kind of every battery's task; a training's kind is its algorithm
# Env steps per second over all seeds at the default budgets, compilation included, on a two-core CPU: the default
# studies' rates relative to PPO's (benchmarks/RESULTS.md: SAC 0.065-0.076 of PPO's, APG 0.68-0.85). An algorithm
# the study has not timed yet is estimated at its prior, scaled by how fast the timed ones ran against theirs.
PRIOR_STEPS_PER_SECOND = {"ppo": 100_000.0, "sac": 7_000.0, "apg": 75_000.0}
PRIOR_EVALUATION_SECONDS = 30.0  # one agent's paper's test and robust battery, until the study has timed one


@dataclasses.dataclass(frozen=True)
class Task:
    """One unit of the study's work: its kind, its amount (env steps over all seeds, or 1) and whether it is cached."""

    kind: str
    amount: float = 1.0
    cached: bool = False  # a finished result the study reuses: it takes no time


def seconds_left(tasks: Sequence[Task], measured: Mapping[str, tuple[float, float]]) -> float:
    """The seconds `tasks` take at the rates `measured` (per kind, the amount done and its seconds), else the priors."""
    rates = {kind: amount / seconds for kind, (amount, seconds) in measured.items() if amount > 0 and seconds > 0}
    timed = [math.log(rates[kind] / PRIOR_STEPS_PER_SECOND[kind]) for kind in rates if kind in PRIOR_STEPS_PER_SECOND]
    speed = math.exp(sum(timed) / len(timed)) if timed else 1.0
    left = 0.0
    for task in tasks:
        if task.cached:
            continue
        if task.kind in rates:
            left += task.amount / rates[task.kind]
        elif task.kind == EVALUATION:
            left += task.amount * PRIOR_EVALUATION_SECONDS
        else:
            left += task.amount / (PRIOR_STEPS_PER_SECOND[task.kind] * speed)
    return left


class Clock:
    """Prints `[study done/total, elapsed s, ~left s left] what` over the study's `tasks`, timing each as it ends."""

    def __init__(self, tasks: Sequence[Task], now: Callable[[], float] = time.perf_counter):
        self.tasks, self.now = list(tasks), now
        self.done, self.measured = 0, {}
        self.start = self.last = now()

    @property
    def total(self) -> int:
        """The number of tasks."""
        return len(self.tasks)

    def seconds_left(self) -> float:
        """The estimate of the time the tasks not yet done take."""
        return seconds_left(self.tasks[self.done :], self.measured)

    def say(self, what: str) -> None:
        """Prints `what` with the progress so far."""
        elapsed = self.now() - self.start
        left = f", ~{self.seconds_left():.0f} s left" if self.done else ""
        print(f"[study {self.done}/{self.total}, {elapsed:.0f} s{left}] {what}", flush=True)

    def tick(self) -> None:
        """Counts the next task as done, its time since the last one ended as its kind's (unless it was cached)."""
        now, task = self.now(), self.tasks[self.done]
        if not task.cached:
            amount, seconds = self.measured.get(task.kind, (0.0, 0.0))
            self.measured[task.kind] = (amount + task.amount, seconds + now - self.last)
        self.last, self.done = now, self.done + 1
