"""The paper's four variants, in one table (name, display title, Gymnasium id and env settings), and its step test."""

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


VARIANTS: tuple[Variant, ...] = (
    Variant("linear-deterministic", "linear deterministic", "quadsim_jax/LinearDeterministic-v0", False, False),
    Variant("linear-stochastic", "linear stochastic", "quadsim_jax/LinearStochastic-v0", False, True),
    Variant("nonlinear-deterministic", "nonlinear deterministic", "quadsim_jax/NonlinearDeterministic-v0", True, False),
    Variant("nonlinear-stochastic", "nonlinear stochastic", "quadsim_jax/NonlinearStochastic-v0", True, True),
)
NAMES: tuple[str, ...] = tuple(v.name for v in VARIANTS)


def get(name: str) -> Variant:
    """The variant called `name` (its name, title or Gymnasium id); raises ValueError naming the choices."""
    for variant in VARIANTS:
        if name in (variant.name, variant.title, variant.gym_id):
            return variant
    raise ValueError(f"variant must be one of {', '.join(NAMES)}; got {name!r}")


def select(names: tuple[str, ...] | list[str] | None = None) -> tuple[Variant, ...]:
    """The named variants in the order given (all four for None); raises ValueError on an unknown name."""
    return VARIANTS if names is None else tuple(get(name) for name in names)


def register_gymnasium() -> None:
    """Registers the four variants with Gymnasium (`gymnasium.make`, `gymnasium.make_vec`); idempotent."""
    import gymnasium

    for variant in VARIANTS:
        if variant.gym_id not in gymnasium.registry:
            gymnasium.register(
                id=variant.gym_id,
                entry_point="quadsim_jax.adapters.gymnasium:make_env",
                vector_entry_point="quadsim_jax.adapters.gymnasium:QuadSimVectorEnv",
                kwargs=variant.settings,
            )


PAPER_INITIAL_STATE = (np.pi / 4, 0.0, 0.0, 0.0, 0.0, 0.0)
PAPER_REFERENCE = (1.0, 0.0, 1.0, 0.0, 1.0, 0.0)


def make_paper_eval(nonlinear: bool = False, stochastic: bool = False, **kwargs: Any) -> QuadSimEnv:
    """The paper's step test (Table 3, Figure 2): x0 = [pi/4, 0...], reference [1, 0, 1, 0, 1, 0], 5 s."""
    kwargs = {"initial_state": PAPER_INITIAL_STATE, "reference": PAPER_REFERENCE, **kwargs}
    return make(nonlinear=nonlinear, stochastic=stochastic, **kwargs)
