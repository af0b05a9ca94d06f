"""Scenarios beyond the paper: named env settings that break LQR's assumptions, and what a designer knows of them.

Each scenario is a distribution of the nonlinear env (`settings`: `quadsim_jax.make` keywords) that agents train
and are tested on. A classical controller is designed once on the nominal model (`nominal_design`): it knows the
noise the sensors have (LQG's Kalman filter uses it) but not the per-episode model error, the lag, the delay or
the motor saturation; a model-based controller may be given the structure (`structure=True`: lag, delay and
saturation in its model, nominal parameters still).

A user's own scenario runs in the study without editing the package: a `Scenario` in their module, named on the
command line as `module:NAME` (`python -m train study --scenarios my_scenarios:GUSTY`) or `register`ed.
"""

from __future__ import annotations

import dataclasses
import importlib
import re
from collections.abc import Mapping
from typing import Any

import jax.numpy as jnp

from quadsim_jax.config import PARAM_DEFAULTS
from quadsim_jax.env import QuadSimEnv, make

NOISE_SCALE = 10.0  # the noisy scenario's variances, in multiples of the paper's
LAG_TAU = 0.03  # s, first-order actuator time constant of the lag scenario
INERTIA_ERROR = 0.3  # relative half-width of the per-episode inertia
MOTOR_ERROR = 0.2  # relative half-width of the per-episode rotor constants b and k


@dataclasses.dataclass(frozen=True)
class Scenario:
    """A named distribution of the nonlinear env."""

    name: str  # key in results, folders and the `--scenarios` flag
    title: str  # label in tables and figures
    description: str
    settings: Mapping[str, Any]  # `quadsim_jax.make` keywords beyond the nonlinear deterministic env's

    @property
    def stochastic(self) -> bool:
        """Whether the scenario has process and measurement noise."""
        return bool(self.settings.get("stochastic", False))

    @property
    def variant(self) -> str:
        """The paper variant (`quadsim_jax.variants`) the scenario modifies."""
        return "nonlinear-stochastic" if self.stochastic else "nonlinear-deterministic"

    @property
    def env_kwargs(self) -> dict[str, Any]:
        """The settings beyond the variant's own (`nonlinear`, `stochastic`)."""
        return {k: v for k, v in self.settings.items() if k not in ("nonlinear", "stochastic")}


_PAPER_NOISE = {"stochastic": True}
_NOISY = {
    "stochastic": True,
    "process_noise_var": NOISE_SCALE * PARAM_DEFAULTS["process_noise_var"],
    "measurement_noise_var": NOISE_SCALE * PARAM_DEFAULTS["measurement_noise_var"],
}
_MODEL_ERROR = {"inertia_randomization": INERTIA_ERROR, "motor_randomization": MOTOR_ERROR}

SCENARIOS: tuple[Scenario, ...] = (
    Scenario("nominal", "nominal", "the paper's model, deterministic (today's study: all four variants)", {}),
    Scenario(
        "model-error",
        "model error",
        f"inertia +-{INERTIA_ERROR:.0%} and rotor constants +-{MOTOR_ERROR:.0%}, drawn per episode",
        _MODEL_ERROR,
    ),
    Scenario("lag", "actuator lag", f"first-order actuator lag, {LAG_TAU * 1e3:.0f} ms", {"actuator_tau": LAG_TAU}),
    Scenario("delay", "action delay", "two control steps (40 ms) of action delay", {"action_delay": 2}),
    Scenario(
        "saturation",
        "motor saturation",
        "rotor speeds clipped to [0, w_max]: full commands on several axes at once, as the paper's 1 rad steps on all "
        "three axes and the battery's random attitudes ask, exceed what the rotors give together",
        {"motor_saturation": True},
    ),
    Scenario("noisy", "heavy noise", f"{NOISE_SCALE:g} x the paper's process and measurement noise variance", _NOISY),
    Scenario(
        "all-at-once",
        "all at once",
        "model error, lag, one step of delay and the paper's noise together",
        {**_MODEL_ERROR, "actuator_tau": LAG_TAU, "action_delay": 1, **_PAPER_NOISE},
    ),
)
NAMES: tuple[str, ...] = tuple(s.name for s in SCENARIOS)
NOMINAL = "nominal"


_REGISTERED: dict[str, Scenario] = {scenario.name: scenario for scenario in SCENARIOS}
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")  # a folder name on any file system


def register(scenario: Scenario) -> Scenario:
    """Adds a user's `scenario` to those `get`, `select` and `python -m train study --scenarios` know; returns
    it. Raises ValueError for a name that is taken or not a plain folder name, or settings the env refuses."""
    if not isinstance(scenario, Scenario):
        raise ValueError(f"scenario must be a quadsim_jax.scenarios.Scenario; got {type(scenario).__name__}")
    if not isinstance(scenario.name, str) or not _NAME.fullmatch(scenario.name):
        raise ValueError(
            f"scenario names must be letters, digits, '_', '.' or '-' (a folder's name); got {scenario.name!r}"
        )
    taken = _REGISTERED.get(scenario.name)
    if taken is not None and taken != scenario:
        raise ValueError(f"the scenario name {scenario.name!r} is taken; give yours another")
    try:
        make(**{"nonlinear": True, **scenario.settings})
    except (TypeError, ValueError) as error:
        raise ValueError(f"scenario {scenario.name!r}: its settings are not the env's: {error}") from None
    _REGISTERED[scenario.name] = scenario
    return scenario


def get(name: str) -> Scenario:
    """The scenario called `name`, built in or registered, or the `Scenario` that `module:ATTRIBUTE` names (imported
    and registered: a user's scenario, with no change to the package); raises ValueError naming the choices."""
    if name in _REGISTERED:
        return _REGISTERED[name]
    module, colon, attribute = name.partition(":")
    if not colon:
        choices = ", ".join(_REGISTERED)
        raise ValueError(f"scenario must be one of {choices}, or module:NAME of a Scenario of your own; got {name!r}")
    try:
        found = getattr(importlib.import_module(module), attribute)
    except ModuleNotFoundError as missing:
        raise ValueError(f"scenario {name!r}: no module {missing.name!r} (is it on PYTHONPATH?)") from None
    except AttributeError:
        raise ValueError(f"scenario {name!r}: module {module!r} has no {attribute!r}") from None
    return register(found)


def select(names: list[str] | tuple[str, ...] | str) -> tuple[Scenario, ...]:
    """The named scenarios in the order given (names or `module:NAME`s, `get`), or every one built in or
    registered for "all"; raises ValueError on an unknown or repeated name."""
    if names == "all" or list(names) == ["all"]:
        return tuple(_REGISTERED.values())
    names = list(names)
    if not names or len(set(names)) != len(names):
        raise ValueError(f"scenarios must name each of {', '.join(NAMES)} at most once, or be 'all'; got {names}")
    chosen = tuple(get(name) for name in names)
    if len({scenario.name for scenario in chosen}) != len(chosen):
        raise ValueError(f"scenarios must name each scenario at most once; got {names}")
    return chosen


def nominal_design(env: QuadSimEnv, structure: bool = False) -> QuadSimEnv:
    """The env a classical controller is designed on: `env`'s nominal parameters and noise, with no per-episode
    model error and, unless `structure`, no actuator lag, action delay or motor saturation."""
    config = dataclasses.replace(env.config, inertia_randomization=0.0, motor_randomization=0.0)
    params = env.params
    if not structure:
        config = dataclasses.replace(config, action_delay=0, motor_saturation=False)
        params = params.replace(actuator_tau=jnp.zeros_like(params.actuator_tau))
    return QuadSimEnv(config=config, params=params)
