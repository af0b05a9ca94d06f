"""The paper's four variants, in one table (name, display title, Gymnasium ids and env settings), and its step test.

Each variant has two Gymnasium ids: the paper's (`gym_id`) and a training-ready one (`training_id`) for an external
trainer at its own defaults, with `TRAINING_READY`'s settings: observations over their limits (within about
[-1, 1]), random initial attitudes, and no soft-limit termination (every reward is negative and termination
carries no penalty, so a terminating env teaches an agent to end its episodes early). Score a policy trained
there on the paper's test with `env_kwargs={"observation_scale": "limits"}`.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from quadsim_jax.env import QuadSimEnv, make


@dataclasses.dataclass(frozen=True)
class Variant:
    """One of the paper's four environment variants."""

    name: str  # key in results, files and CLI flags
    title: str  # label in tables and figures
    gym_id: str
    nonlinear: bool
    stochastic: bool

    @property
    def settings(self) -> dict[str, Any]:
        """The `quadsim_jax.make` keywords that select this variant."""
        return {"nonlinear": self.nonlinear, "stochastic": self.stochastic}

    @property
    def training_id(self) -> str:
        """The Gymnasium id of this variant with `TRAINING_READY`'s settings."""
        return self.gym_id.replace("-v0", "Training-v0")


VARIANTS: tuple[Variant, ...] = (
    Variant("linear-deterministic", "linear deterministic", "quadsim_jax/LinearDeterministic-v0", False, False),
    Variant("linear-stochastic", "linear stochastic", "quadsim_jax/LinearStochastic-v0", False, True),
    Variant("nonlinear-deterministic", "nonlinear deterministic", "quadsim_jax/NonlinearDeterministic-v0", True, False),
    Variant("nonlinear-stochastic", "nonlinear stochastic", "quadsim_jax/NonlinearStochastic-v0", True, True),
)
NAMES: tuple[str, ...] = tuple(v.name for v in VARIANTS)
TRAINING_READY: dict[str, Any] = {
    "observation_scale": "limits",
    "random_initial_attitude": True,
    "terminate_on_soft_limit": False,
}


def get(name: str) -> Variant:
    """The variant called `name` (its name, title or a Gymnasium id); raises ValueError naming the choices."""
    for variant in VARIANTS:
        if name in (variant.name, variant.title, variant.gym_id, variant.training_id):
            return variant
    raise ValueError(f"variant must be one of {', '.join(NAMES)}; got {name!r}")


def select(names: tuple[str, ...] | list[str] | None = None) -> tuple[Variant, ...]:
    """The named variants in the order given (all four for None); raises ValueError on an unknown name."""
    return VARIANTS if names is None else tuple(get(name) for name in names)


def register_gymnasium() -> None:
    """Registers the four variants' paper and training-ready ids with Gymnasium (`gymnasium.make`,
    `gymnasium.make_vec`); idempotent."""
    import gymnasium

    for variant in VARIANTS:
        for gym_id, settings in ((variant.gym_id, variant.settings), (variant.training_id, training_ready(variant))):
            if gym_id not in gymnasium.registry:
                gymnasium.register(
                    id=gym_id,
                    entry_point="quadsim_jax.adapters.gymnasium:make_env",
                    vector_entry_point="quadsim_jax.adapters.gymnasium:QuadSimVectorEnv",
                    kwargs=settings,
                )


def training_ready(variant: Variant | str) -> dict[str, Any]:
    """The `quadsim_jax.make` keywords of a variant (or its name) with `TRAINING_READY`'s settings."""
    variant = get(variant) if isinstance(variant, str) else variant
    return {**variant.settings, **TRAINING_READY}


PAPER_INITIAL_STATE = (np.pi / 4, 0.0, 0.0, 0.0, 0.0, 0.0)
PAPER_REFERENCE = (1.0, 0.0, 1.0, 0.0, 1.0, 0.0)


def make_paper_eval(nonlinear: bool = False, stochastic: bool = False, **kwargs: Any) -> QuadSimEnv:
    """The paper's step test (Table 3, Figure 2): x0 = [pi/4, 0...], reference [1, 0, 1, 0, 1, 0], 5 s."""
    kwargs = {"initial_state": PAPER_INITIAL_STATE, "reference": PAPER_REFERENCE, **kwargs}
    return make(nonlinear=nonlinear, stochastic=stochastic, **kwargs)
