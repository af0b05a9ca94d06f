"""The ONNX model of a `PolicyGraph`, built with the onnx package (the `export` extra), node for node the C function.

Not jax2onnx: jax2onnx 0.17.1 fails on jax 0.12 (`jax._src.core.ClosedJaxpr`), pins orbax-checkpoint below 0.11.37
and brings huggingface-hub, netron and equinox along.
"""

from __future__ import annotations

import pathlib
from typing import Any

import numpy as np

from quadsim_jax import files
from quadsim_jax.agents.export.policy_graph import AXES, FUNCTION, PolicyGraph, graph, provenance
from quadsim_jax.env import ACTION_SIZE

ONNX_FILE = "quadsim_policy.onnx"
ONNX_OPSET = 17  # LayerNormalization's first


def onnx_model(policy: PolicyGraph, origin: dict[str, Any]):
    """The ONNX model (an `onnx.ModelProto`) of `policy`: input `obs` (B, observation) float32, output `action` (B, 3),
    the same computation as the C function, node for node; `origin` (`provenance`) is its doc string."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    nodes, constants = [], {}

    def constant(name: str, value: Any, dtype=np.float32) -> str:
        constants[name] = numpy_helper.from_array(np.asarray(value, dtype), name)
        return name

    def ints(name: str, values: list[int]) -> str:
        return constant(name, values, np.int64)

    def node(op: str, inputs: list[str], name: str, **attributes: Any) -> str:
        nodes.append(helper.make_node(op, inputs, [name], name=name, **attributes))
        return name

    def activation(x: str, prefix: str) -> str:
        kind = policy.activation
        if kind in ("swish", "silu"):
            return node("Mul", [x, node("Sigmoid", [x], f"{prefix}_sigmoid")], prefix)
        if kind in ("relu", "tanh"):
            return node(kind.capitalize(), [x], prefix)
        if kind == "elu":
            return node("Elu", [x], prefix, alpha=1.0)
        cube = node("Mul", [x, node("Mul", [x, x], f"{prefix}_square")], f"{prefix}_cube")
        inner = node("Add", [x, node("Mul", [cube, constant("gelu_c", 0.044715)], f"{prefix}_c")], f"{prefix}_inner")
        scaled = node("Mul", [inner, constant("gelu_k", 0.7978845608028654)], f"{prefix}_scaled")
        half = node("Mul", [x, constant("half", 0.5)], f"{prefix}_half")
        one_plus = node("Add", [node("Tanh", [scaled], f"{prefix}_tanh"), constant("one", 1.0)], f"{prefix}_1p")
        return node("Mul", [half, one_plus], prefix)

    for i, layer in enumerate(policy.layers):
        constant(f"W{i}", layer.kernel)
        constant(f"B{i}", layer.bias)
        if layer.norm_scale is not None:
            constant(f"S{i}", layer.norm_scale)
            constant(f"N{i}", layer.norm_bias)
    constant("MEAN", policy.mean)
    constant("STD", policy.std)

    def mean_of(x: str, tag: str) -> str:
        """The network's action mean of the (B, observation) or (1, observation) observations `x`, normalised."""
        h = node("Div", [node("Sub", [x, "MEAN"], f"{tag}_centred"), "STD"], f"{tag}_normalised")
        if policy.per_axis:  # (B, 3, 5) rows: each axis' angle and rate errors, then the one-hot axis
            pairs = node("Reshape", [h, ints("pairs_shape", [-1, AXES, 2])], f"{tag}_pairs")
            rows = node("Shape", [pairs], f"{tag}_shape")
            batch = node("Slice", [rows, ints("zero_i", [0]), ints("one_i", [1])], f"{tag}_batch")
            size = node("Concat", [batch, ints("axes_i", [AXES, AXES])], f"{tag}_eye_shape", axis=0)
            eye = node("Expand", [constant("EYE", np.eye(AXES)[None]), size], f"{tag}_eye")
            h = node("Concat", [pairs, eye], f"{tag}_rows", axis=-1)
        for i, layer in enumerate(policy.layers):
            h = node("Add", [node("MatMul", [h, f"W{i}"], f"{tag}_matmul{i}"), f"B{i}"], f"{tag}_dense{i}")
            if i < len(policy.layers) - 1:
                h = activation(h, f"{tag}_act{i}")
                if layer.norm_scale is not None:
                    h = node("LayerNormalization", [h, f"S{i}", f"N{i}"], f"{tag}_norm{i}", axis=-1, epsilon=1e-6)
        first = ints("one_i", [1]) if policy.per_axis else ints("actions_i", [ACTION_SIZE])
        loc = node("Slice", [h, ints("zero_i", [0]), first, ints("last_i", [-1])], f"{tag}_first")
        return node("Squeeze", [loc, ints("last_i", [-1])], f"{tag}_loc") if policy.per_axis else loc

    def odd_of(x: str, tag: str) -> str:
        loc = mean_of(x, f"{tag}_plus")
        if not policy.odd:
            return loc
        minus = mean_of(node("Neg", [x], f"{tag}_negated"), f"{tag}_minus")
        return node("Mul", [node("Sub", [loc, minus], f"{tag}_difference"), constant("half", 0.5)], f"{tag}_odd")

    loc = odd_of("obs", "obs")
    if policy.anchored:
        loc = node("Sub", [loc, odd_of(constant("ZERO", np.zeros((1, policy.obs_size))), "zero")], "anchored")
    if policy.squash == "tanh":
        node("Tanh", [loc], "action")
    else:
        node("Clip", [loc, constant("low", -1.0), constant("high", 1.0)], "action")
    graph_proto = helper.make_graph(
        nodes,
        FUNCTION,
        [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["B", policy.obs_size])],
        [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["B", ACTION_SIZE])],
        initializer=list(constants.values()),
    )
    model = helper.make_model(graph_proto, opset_imports=[helper.make_opsetid("", ONNX_OPSET)])
    model.ir_version = 8  # what onnxruntime 1.16 and newer read
    model.doc_string = f"quadsim-jax {origin['algo']} checkpoint {origin['checkpoint']} (sha256 {origin['sha256']})"
    onnx.checker.check_model(model)
    return model


def to_onnx(path: str | pathlib.Path, out: str | pathlib.Path) -> dict[str, Any]:
    """Writes `quadsim_policy.onnx` of the checkpoint at `path` into `out` (input `obs` (B, observation) float32,
    output `action` (B, 3)); raises ModuleNotFoundError naming the `export` extra without the onnx package."""
    try:
        import onnx  # noqa: F401
    except ModuleNotFoundError as missing:
        raise ModuleNotFoundError(
            f"ONNX export needs the onnx package ({missing.name} is not installed): pip install -e '.[export]'",
            name=missing.name,
        ) from None
    policy, origin = graph(path), provenance(path)
    target = pathlib.Path(out) / ONNX_FILE
    files.write_bytes(target, onnx_model(policy, origin).SerializeToString())
    return {"onnx": str(target), "bytes": target.stat().st_size, **{k: origin[k] for k in ("checkpoint", "sha256")}}
