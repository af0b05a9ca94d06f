"""Fixed-step explicit Runge-Kutta integration over Butcher tableaux held as data."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from fractions import Fraction
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

PyTree = Any
VectorField = Callable[[PyTree], PyTree]


@dataclasses.dataclass(frozen=True)
class ButcherTableau:
    """Explicit tableau: `a` strictly lower triangular rows, weights `b`, nodes `c`; validated once."""

    name: str
    a: tuple[tuple[float, ...], ...]  # row i holds a[i][0..i-1]
    b: tuple[float, ...]
    c: tuple[float, ...]
    order: int

    def __post_init__(self):
        stages = len(self.b)
        if len(self.c) != stages or len(self.a) != stages:
            raise ValueError(f"{self.name}: a, b and c must all have {stages} stages")
        for i, row in enumerate(self.a):
            if len(row) != i:
                raise ValueError(f"{self.name}: row {i} of a must have {i} entries, got {len(row)}")
            if not np.isclose(sum(row), self.c[i], rtol=0, atol=1e-14):
                raise ValueError(f"{self.name}: row {i} of a sums to {sum(row)}, not c[{i}] = {self.c[i]}")
        if not np.isclose(sum(self.b), 1.0, rtol=0, atol=1e-14):
            raise ValueError(f"{self.name}: weights b sum to {sum(self.b)}, not 1")

    @property
    def stages(self) -> int:
        """Number of vector-field evaluations per step."""
        return len(self.b)

    @property
    def matrix(self) -> np.ndarray:
        """(stages, stages) strictly lower triangular coefficient matrix A."""
        a = np.zeros((self.stages, self.stages))
        for i, row in enumerate(self.a):
            a[i, :i] = row
        return a

    @property
    def a_squared(self) -> tuple[tuple[float, ...], ...]:
        """Rows of A @ A (row i holds entries 0..i-1): the h^2 weights of the stage positions of a
        second-order system."""
        a2 = self.matrix @ self.matrix
        return tuple(tuple(_snap(v) for v in a2[i, :i]) for i in range(self.stages))

    @property
    def b_a(self) -> tuple[float, ...]:
        """b @ A: the h^2 weights of the new position of a second-order system."""
        return tuple(_snap(v) for v in np.asarray(self.b) @ self.matrix)


def _snap(value: float) -> float:
    """Rounding residue of an exact zero (the tableau's entries are at most ~12 in size) back to 0."""
    return 0.0 if abs(value) < 1e-13 else float(value)


def _tableau(name: str, a, b, c, order: int) -> ButcherTableau:
    as_float = lambda row: tuple(float(Fraction(v)) for v in row)  # noqa: E731
    return ButcherTableau(name, tuple(as_float(r) for r in a), as_float(b), as_float(c), order)


# Dormand-Prince 5(4) with its fifth-order weights. Its seventh (FSAL) stage only feeds the embedded
# fourth-order error estimate, which a fixed step does not use, so it is left out.
DOPRI5 = _tableau(
    "dopri5",
    a=[
        [],
        ["1/5"],
        ["3/40", "9/40"],
        ["44/45", "-56/15", "32/9"],
        ["19372/6561", "-25360/2187", "64448/6561", "-212/729"],
        ["9017/3168", "-355/33", "46732/5247", "49/176", "-5103/18656"],
    ],
    b=["35/384", "0", "500/1113", "125/192", "-2187/6784", "11/84"],
    c=["0", "1/5", "3/10", "4/5", "8/9", "1"],
    order=5,
)

RK4 = _tableau(
    "rk4",
    a=[[], ["1/2"], ["0", "1/2"], ["0", "0", "1"]],
    b=["1/6", "1/3", "1/3", "1/6"],
    c=["0", "1/2", "1/2", "1"],
    order=4,
)

EULER = _tableau("euler", a=[[]], b=["1"], c=["0"], order=1)

TABLEAUX = {t.name: t for t in (DOPRI5, RK4, EULER)}


def rk_step(tableau: ButcherTableau, f: VectorField, x: PyTree, h: jax.Array) -> PyTree:
    """One explicit Runge-Kutta step of size `h` for the autonomous field `f` over any pytree state.

    Stages combine leaf by leaf; the step size is folded into the tableau coefficients, so each stage
    costs one multiply-add per term.
    """
    ks = []
    for row in tableau.a:
        ks.append(f(_combine(x, h, row, ks)))
    return _combine(x, h, tableau.b, ks)


def second_order_rk_step(
    tableau: ButcherTableau,
    g: Callable[[PyTree, PyTree], PyTree],
    z: tuple[PyTree, PyTree],
    h: jax.Array,
    drift: PyTree | None = None,
) -> tuple[PyTree, PyTree]:
    """`rk_step` of `q' = v + drift, v' = g(q, v)` on `z = (q, v)`, with no stage of `q'` formed.

    The tableau applied to the first-order system, rewritten exactly: the stage positions are
    `q + c h (v + drift) + h^2 (A @ A) K` and the new position `q + h (v + drift) + h^2 (b @ A) K`, where
    `K` are the stage values of `g`. Stage positions `g` ignores cost nothing (XLA drops them).
    """
    q, v = z
    qdot = v if drift is None else jax.tree.map(jnp.add, v, drift)
    ks = []
    for row, row2, c in zip(tableau.a, tableau.a_squared, tableau.c):
        stage_v = _combine(v, h, row, ks)
        stage_q = _combine(jax.tree.map(lambda qi, di: qi + (h * c) * di, q, qdot), h * h, row2, ks)  # noqa: B023
        ks.append(g(stage_q, stage_v))
    new_q = _combine(jax.tree.map(lambda qi, di: qi + h * di, q, qdot), h * h, tableau.b_a, ks)
    return new_q, _combine(v, h, tableau.b, ks)


def _combine(x: PyTree, scale, weights, ks) -> PyTree:
    """`x + scale * sum_j weights[j] ks[j]`, leaf by leaf, skipping zero weights."""
    terms = [(scale * w, k) for w, k in zip(weights, ks) if w != 0.0]
    if not terms:
        return x

    def leaf(x0, *kk):
        increment = terms[0][0] * kk[0]
        for (c, _), ki in zip(terms[1:], kk[1:]):
            increment = increment + c * ki
        return x0 + increment

    return jax.tree.map(leaf, x, *[k for _, k in terms])


def integrate(
    tableau: ButcherTableau, f: VectorField, x: PyTree, h: jax.Array, steps: int, unroll: int | bool = 1
) -> PyTree:
    """`steps` fixed steps of size `h` in a `fori_loop` (`unroll=True` inlines them all)."""
    return jax.lax.fori_loop(0, steps, lambda _, xi: rk_step(tableau, f, xi, h), x, unroll=unroll)
