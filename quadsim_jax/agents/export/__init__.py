"""A checkpoint's deterministic policy for the test bench: a dependency-free C function or an ONNX model.

Both map the env's observation to its normalised (3,) action, with the observation normaliser folded in and the
action squashed as the env takes it (tanh of the mean for a tanh-normal policy, the mean clipped to [-1, 1] for a
normal one), for every network structure of `quadsim_jax.agents.networks` (odd, per-axis, anchored).

- `to_c(checkpoint, out)`: `quadsim_policy.h` and `quadsim_policy.c` (C99, `<math.h>` only, float32, no
  allocation, the weights as `static const` arrays) defining `void quadsim_policy(const float obs[6], float
  action[3])`; a comment names the checkpoint, its config and its SHA-256 (`c_code`).
- `to_onnx(checkpoint, out)`: `quadsim_policy.onnx` (the `export` extra: onnx), input `obs` (B, 6), output
  `action` (B, 3), opset 17 (`onnx_graph`).

`PolicyGraph` is the policy as data (normaliser, layers, structure): the C source and the ONNX graph are both
written from it, and both are held to the JAX policy itself (`action_fn`; `policy_graph`), on the observations of
`battery_observations` and driving the env through `host_policy` (`checks`).
"""

from quadsim_jax.agents.export.c_code import (
    C_ACTIVATIONS,
    C_FLAGS,
    C_HEADER,
    C_SOURCE,
    c_source,
    compile_c,
    header_sizes,
    load_c,
    to_c,
)
from quadsim_jax.agents.export.checks import battery_observations, host_policy
from quadsim_jax.agents.export.onnx_graph import ONNX_FILE, ONNX_OPSET, onnx_model, to_onnx
from quadsim_jax.agents.export.policy_graph import AXES, FUNCTION, Layer, PolicyGraph, action_fn, graph, provenance

__all__ = [
    "AXES",
    "C_ACTIVATIONS",
    "C_FLAGS",
    "C_HEADER",
    "C_SOURCE",
    "FUNCTION",
    "ONNX_FILE",
    "ONNX_OPSET",
    "Layer",
    "PolicyGraph",
    "action_fn",
    "battery_observations",
    "c_source",
    "compile_c",
    "graph",
    "header_sizes",
    "host_policy",
    "load_c",
    "onnx_model",
    "provenance",
    "to_c",
    "to_onnx",
]
