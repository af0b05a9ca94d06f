"""A checkpoint's deterministic policy for the test bench: a dependency-free C function or an ONNX model.

Both map the env's (6,) observation to its normalised (3,) action, with the observation normaliser folded in and
the action squashed as the env takes it (tanh of the mean for a tanh-normal policy, the mean clipped to [-1, 1] for
a normal one), for every network structure of `quadsim_jax.agents.networks` (odd, per-axis, anchored).

- `to_c(checkpoint, out)`: `quadsim_policy.h` and `quadsim_policy.c` (C99, `<math.h>` only, float32, no
  allocation, the weights as `static const` arrays) defining `void quadsim_policy(const float obs[6], float
  action[3])`; a comment names the checkpoint, its config and its SHA-256.
- `to_onnx(checkpoint, out)`: `quadsim_policy.onnx` (the `export` extra: onnx), input `obs` (B, 6), output
  `action` (B, 3), opset 17.

`PolicyGraph` is the policy as data (normaliser, layers, structure): the C source and the ONNX graph are both
written from it, and both are held to the JAX policy itself (`action_fn`). The ONNX graph is built with the onnx
package, not jax2onnx: jax2onnx 0.17.1, its newest release, fails on jax 0.12 (`jax._src.core.ClosedJaxpr`), pins
orbax-checkpoint below 0.11.37 and brings huggingface-hub, netron and equinox along.
"""

from __future__ import annotations

import hashlib
import json
import pathlib
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from quadsim_jax import files
from quadsim_jax.agents import checkpoint as checkpoint_lib
from quadsim_jax.env import ACTION_SIZE, OBS_SIZE

C_HEADER = "quadsim_policy.h"
C_SOURCE = "quadsim_policy.c"
ONNX_FILE = "quadsim_policy.onnx"
FUNCTION = "quadsim_policy"
AXES = 3
# Each activation of `quadsim_jax.agents.configs.ACTIVATIONS` in float32 C, as flax computes it.
C_ACTIVATIONS = {
    "swish": "x / (1.0f + expf(-x))",
    "silu": "x / (1.0f + expf(-x))",
    "relu": "x > 0.0f ? x : 0.0f",
    "elu": "x > 0.0f ? x : expm1f(x)",
    "tanh": "tanhf(x)",
    "gelu": "0.5f * x * (1.0f + tanhf(0.7978845608028654f * (x + 0.044715f * x * x * x)))",
}


class Layer(NamedTuple):
    """One dense layer, `x @ kernel + bias`, then (but the last layer) the activation and, where the network has
    it, flax's layer normalisation (`norm_scale`, `norm_bias`)."""

    kernel: np.ndarray  # (inputs, outputs) float32
    bias: np.ndarray  # (outputs,) float32
    norm_scale: np.ndarray | None = None  # (outputs,) float32
    norm_bias: np.ndarray | None = None  # (outputs,) float32


class PolicyGraph(NamedTuple):
    """A deterministic policy as data: what `to_c` writes."""

    mean: np.ndarray  # (6,) the normaliser's mean (zeros where observations are not normalised)
    std: np.ndarray  # (6,) its std (ones where not normalised)
    layers: tuple[Layer, ...]
    activation: str
    per_axis: bool  # each axis' mean from a row [its angle error, its rate error, one-hot axis]
    odd: bool  # mean(x) = (m(x) - m(-x)) / 2
    anchored: bool  # mean(x) = m(x) - m(0), after `odd`
    squash: str  # "tanh" (a tanh-normal policy's mode) or "clip" (a normal one's, as the env clips it)

    @property
    def weights(self) -> int:
        """Float32 numbers stored: the normaliser and every layer."""
        norms = sum(2 * layer.bias.size for layer in self.layers if layer.norm_scale is not None)
        return 2 * OBS_SIZE + norms + sum(layer.kernel.size + layer.bias.size for layer in self.layers)

    @property
    def multiply_adds(self) -> int:
        """Multiply-adds of one call: the dense layers, per axis where per-axis, per network evaluation."""
        rows = AXES if self.per_axis else 1
        evaluations = (2 if self.odd else 1) * (2 if self.anchored else 1)
        return evaluations * rows * sum(layer.kernel.size for layer in self.layers)

    @property
    def width(self) -> int:
        """The widest layer's outputs (the C function's two scratch rows)."""
        return max([layer.kernel.shape[1] for layer in self.layers] + [layer.kernel.shape[0] for layer in self.layers])


def graph(path: str | pathlib.Path) -> PolicyGraph:
    """The `PolicyGraph` of the checkpoint at `path` (`checkpoint.resolve`'s rules); raises ValueError for one
    without its run config or of a network it cannot export."""
    loaded = checkpoint_lib.load(path)
    if loaded.config is None:
        raise ValueError(f"{checkpoint_lib.resolve(path)} has no {checkpoint_lib.RUN_CONFIG_FILE}: it predates export")
    network = loaded.config.network
    normalizer = loaded.params.normalizer
    if loaded.config.trainer.normalize_observations:
        mean, std = (np.asarray(getattr(normalizer, name), np.float32) for name in ("mean", "std"))
    else:
        mean, std = np.zeros(OBS_SIZE, np.float32), np.ones(OBS_SIZE, np.float32)
    tree = loaded.params.policy["params"]
    per_axis = network.per_axis_policy
    mlp = tree.get("MLP_0", tree)
    count = sum(name.startswith("hidden_") for name in mlp)
    layers = [(mlp[f"hidden_{i}"], mlp.get(f"LayerNorm_{i}")) for i in range(count)]
    if "Dense_0" in tree:  # brax's PolicyModuleWithStd: the MLP's layers, all activated, then the mean's layer
        layers.append((tree["Dense_0"], None))
    known = {"MLP_0", "Dense_0", "std_logparam"}
    known |= {f"{kind}_{i}" for kind in ("hidden", "LayerNorm") for i in range(count)}
    unknown = sorted({*tree, *mlp} - known)
    if unknown:
        raise ValueError(f"{path}: a policy of layers {unknown} cannot be exported (dense and layer-norm layers only)")
    distribution = getattr(network, "distribution", "tanh_normal")
    return PolicyGraph(
        mean=mean,
        std=std,
        layers=tuple(_layer(dense, norm) for dense, norm in layers),
        activation=network.activation,
        per_axis=per_axis,
        odd=network.odd_policy,
        anchored=network.anchored_policy,
        squash="tanh" if distribution == "tanh_normal" else "clip",
    )


def _layer(dense: dict, norm: dict | None) -> Layer:
    floats = lambda x: np.asarray(x, np.float32)  # noqa: E731
    if norm is None:
        return Layer(floats(dense["kernel"]), floats(dense["bias"]))
    return Layer(floats(dense["kernel"]), floats(dense["bias"]), floats(norm["scale"]), floats(norm["bias"]))


def action_fn(path: str | pathlib.Path):
    """`act(obs) -> action` of the checkpoint at `path`: its deterministic JAX policy on (..., 6) observations, the
    action clipped to [-1, 1] as the env takes it. The reference the exported functions are held to."""
    loaded = checkpoint_lib.load(path)
    infer = checkpoint_lib.make_inference(loaded.algo, loaded.networks, loaded.params, deterministic=True)
    key = jax.random.PRNGKey(0)  # unused: the deterministic policy draws nothing
    return lambda obs: jnp.clip(infer(jnp.asarray(obs, jnp.float32), key)[0], -1.0, 1.0)


def provenance(path: str | pathlib.Path) -> dict[str, Any]:
    """What the exported files name: the checkpoint folder, its algorithm, its run config and the SHA-256 of its
    `checksums.json` (which holds the SHA-256 of every file of the checkpoint)."""
    folder = checkpoint_lib.resolve(path)
    sums = folder / checkpoint_lib.CHECKSUM_FILE
    config = json.loads((folder / checkpoint_lib.RUN_CONFIG_FILE).read_text())
    digest = hashlib.sha256(sums.read_bytes()).hexdigest() if sums.is_file() else "none (no checksums.json)"
    return {"checkpoint": str(folder), "algo": config["algo"], "config": config, "sha256": digest}


def _floats(values: np.ndarray) -> str:
    """A C initialiser of float32 values, exact (9 significant digits), eight per line."""
    items = [f"{float(v):.8e}f" if np.isfinite(v) else "0.0f" for v in np.asarray(values, np.float32).ravel()]
    lines = [", ".join(items[i : i + 8]) for i in range(0, len(items), 8)]
    return "{\n    " + ",\n    ".join(lines) + "\n}"


def c_source(policy: PolicyGraph, origin: dict[str, Any]) -> tuple[str, str]:
    """`(header, source)` of the C function of `policy`; `origin` (`provenance`) goes into their comments."""
    network = origin["config"]["network"]
    summary = ", ".join(f"{k}={v}" for k, v in network.items())
    comment = (
        f"/* Generated by quadsim-jax (python -m train export) from the {origin['algo'].upper()} checkpoint\n"
        f" * {origin['checkpoint']}\n * sha256 of its checksums.json: {origin['sha256']}\n"
        f" * network: {summary}\n"
        f" * The deterministic policy: the env's observation (6 floats: phi error, rate error, theta ..., psi ...)\n"
        f" * to its normalised action (3 floats in [-1, 1]), the observation normaliser folded in.\n"
        f" * Weights: {policy.weights} floats ({4 * policy.weights} bytes); stack: about {_stack_bytes(policy)} "
        f"bytes; {policy.multiply_adds} multiply-adds per call. */\n"
    )
    header = (
        comment
        + "#ifndef QUADSIM_POLICY_H\n#define QUADSIM_POLICY_H\n\n"
        + f"#define QUADSIM_POLICY_OBS_SIZE {OBS_SIZE}\n#define QUADSIM_POLICY_ACTION_SIZE {ACTION_SIZE}\n\n"
        + f"void {FUNCTION}(const float obs[{OBS_SIZE}], float action[{ACTION_SIZE}]);\n\n#endif\n"
    )
    arrays = [f"static const float MEAN[{OBS_SIZE}] = {_floats(policy.mean)};"]
    arrays.append(f"static const float STD[{OBS_SIZE}] = {_floats(policy.std)};")
    for i, layer in enumerate(policy.layers):
        rows, cols = layer.kernel.shape
        arrays.append(f"static const float W{i}[{rows} * {cols}] = {_floats(layer.kernel)};")
        arrays.append(f"static const float B{i}[{cols}] = {_floats(layer.bias)};")
        if layer.norm_scale is not None:
            arrays.append(f"static const float S{i}[{cols}] = {_floats(layer.norm_scale)};")
            arrays.append(f"static const float N{i}[{cols}] = {_floats(layer.norm_bias)};")
    calls = []
    for i, layer in enumerate(policy.layers):
        rows, cols = layer.kernel.shape
        source, target = ("a", "b") if i % 2 == 0 else ("b", "a")
        last = int(i == len(policy.layers) - 1)
        calls.append(f"    dense({source}, {rows}, W{i}, B{i}, {cols}, {target}, {1 - last});")
        if layer.norm_scale is not None and not last:
            calls.append(f"    layer_norm({target}, {cols}, S{i}, N{i});")
    result = "a" if len(policy.layers) % 2 == 0 else "b"
    if policy.per_axis:
        body = (
            f"    int axis;\n    for (axis = 0; axis < {AXES}; ++axis) {{\n"
            f"        float a[WIDTH] = {{0}}, b[WIDTH] = {{0}};\n"
            "        a[0] = x[2 * axis];\n        a[1] = x[2 * axis + 1];\n        a[2 + axis] = 1.0f;\n"
            + "\n".join("    " + call for call in calls)
            + f"\n        loc[axis] = {result}[0];\n    }}\n"
        )
    else:
        body = (
            "    float a[WIDTH] = {0}, b[WIDTH] = {0};\n    int i;\n"
            f"    for (i = 0; i < {OBS_SIZE}; ++i) a[i] = x[i];\n"
            + "\n".join(calls)
            + f"\n    for (i = 0; i < {ACTION_SIZE}; ++i) loc[i] = {result}[i];\n"
        )
    combine = ["    mean_of(obs, 1.0f, loc);"]
    if policy.odd:
        combine += [
            "    mean_of(obs, -1.0f, other);",
            "    for (i = 0; i < 3; ++i) loc[i] = (loc[i] - other[i]) / 2.0f;",
        ]
    if policy.anchored:
        combine += ["    mean_of(zero, 1.0f, other);"]
        if policy.odd:
            combine += [
                "    mean_of(zero, -1.0f, opposite);",
                "    for (i = 0; i < 3; ++i) other[i] = (other[i] - opposite[i]) / 2.0f;",
            ]
        combine += ["    for (i = 0; i < 3; ++i) loc[i] -= other[i];"]
    squash = "tanhf(loc[i])" if policy.squash == "tanh" else "loc[i] > 1.0f ? 1.0f : (loc[i] < -1.0f ? -1.0f : loc[i])"
    layer_norm = _LAYER_NORM if any(layer.norm_scale is not None for layer in policy.layers) else ""
    source = f"""{comment}#include <math.h>

#include "{C_HEADER}"

#define WIDTH {policy.width}

{chr(10).join(arrays)}

static float activation(float x) {{ return {C_ACTIVATIONS[policy.activation]}; }}

/* out = in @ w + b over `n_out` outputs, activated if `activate`. */
static void dense(const float *in, int n_in, const float *w, const float *b, int n_out, float *out, int activate) {{
    int i, j;
    for (j = 0; j < n_out; ++j) {{
        float sum = 0.0f;
        for (i = 0; i < n_in; ++i) sum += in[i] * w[i * n_out + j];
        sum += b[j];
        out[j] = activate ? activation(sum) : sum;
    }}
}}

{layer_norm}/* The network's action mean at the observation sign * obs, normalised. */
static void mean_of(const float obs[{OBS_SIZE}], float sign, float loc[{ACTION_SIZE}]) {{
    float x[{OBS_SIZE}];
    int k;
    for (k = 0; k < {OBS_SIZE}; ++k) x[k] = (sign * obs[k] - MEAN[k]) / STD[k];
{body}}}

void {FUNCTION}(const float obs[{OBS_SIZE}], float action[{ACTION_SIZE}]) {{
    static const float zero[{OBS_SIZE}] = {{0}};
    float loc[{ACTION_SIZE}], other[{ACTION_SIZE}], opposite[{ACTION_SIZE}];
    int i;
    (void)zero;
    (void)other;
    (void)opposite;
{chr(10).join(combine)}
    for (i = 0; i < {ACTION_SIZE}; ++i) action[i] = {squash};
}}
"""
    return header, source


_LAYER_NORM = """/* flax's LayerNorm of x[0..n): (x - mean) / sqrt(var + 1e-6) * scale + bias, var = E[x^2] - E[x]^2. */
static void layer_norm(float *x, int n, const float *scale, const float *bias) {
    float mean = 0.0f, square = 0.0f, var, inverse;
    int i;
    for (i = 0; i < n; ++i) {
        mean += x[i];
        square += x[i] * x[i];
    }
    mean /= (float)n;
    var = square / (float)n - mean * mean;
    inverse = 1.0f / sqrtf((var > 0.0f ? var : 0.0f) + 1e-6f);
    for (i = 0; i < n; ++i) x[i] = (x[i] - mean) * inverse * scale[i] + bias[i];
}

"""


def _stack_bytes(policy: PolicyGraph) -> int:
    """The C function's stack use: its locals and `mean_of`'s (scratch rows, the normalised observation)."""
    return 4 * (3 * ACTION_SIZE + 1 + OBS_SIZE + 2 * policy.width + 3) + 64  # + the calls' frames, roughly


def to_c(path: str | pathlib.Path, out: str | pathlib.Path) -> dict[str, Any]:
    """Writes `quadsim_policy.h` and `.c` of the checkpoint at `path` into `out`; returns their paths, the
    weights' bytes (flash) and the stack bytes."""
    policy, origin = graph(path), provenance(path)
    header, source = c_source(policy, origin)
    out = pathlib.Path(out)
    files.write_text(out / C_HEADER, header)
    files.write_text(out / C_SOURCE, source)
    return {
        "header": str(out / C_HEADER),
        "source": str(out / C_SOURCE),
        "flash_bytes": 4 * policy.weights,
        "stack_bytes": _stack_bytes(policy),
        "multiply_adds": policy.multiply_adds,
        **{k: origin[k] for k in ("checkpoint", "sha256")},
    }


ONNX_OPSET = 17  # LayerNormalization's first


def onnx_model(policy: PolicyGraph, origin: dict[str, Any]):
    """The ONNX model (an `onnx.ModelProto`) of `policy`: input `obs` (B, 6) float32, output `action` (B, 3), the
    same computation as the C function, node for node; `origin` (`provenance`) is its doc string."""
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
        """The network's action mean of the (B, 6) or (1, 6) observations `x`, normalised."""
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
        loc = node("Sub", [loc, odd_of(constant("ZERO", np.zeros((1, OBS_SIZE))), "zero")], "anchored")
    if policy.squash == "tanh":
        node("Tanh", [loc], "action")
    else:
        node("Clip", [loc, constant("low", -1.0), constant("high", 1.0)], "action")
    graph_proto = helper.make_graph(
        nodes,
        FUNCTION,
        [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["B", OBS_SIZE])],
        [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["B", ACTION_SIZE])],
        initializer=list(constants.values()),
    )
    model = helper.make_model(graph_proto, opset_imports=[helper.make_opsetid("", ONNX_OPSET)])
    model.ir_version = 8  # what onnxruntime 1.16 and newer read
    model.doc_string = f"quadsim-jax {origin['algo']} checkpoint {origin['checkpoint']} (sha256 {origin['sha256']})"
    onnx.checker.check_model(model)
    return model


def to_onnx(path: str | pathlib.Path, out: str | pathlib.Path) -> dict[str, Any]:
    """Writes `quadsim_policy.onnx` of the checkpoint at `path` into `out` (input `obs` (B, 6) float32, output
    `action` (B, 3)); raises ModuleNotFoundError naming the `export` extra without the onnx package."""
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


C_FLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-O2")


def compile_c(folder: str | pathlib.Path, compiler: str = "cc") -> pathlib.Path:
    """`folder`'s `quadsim_policy.c` compiled with `compiler` and `C_FLAGS` into a shared library beside it
    (`libquadsim_policy.so`); raises RuntimeError with the compiler's output if it does not compile cleanly."""
    import subprocess

    folder = pathlib.Path(folder)
    library = folder / "libquadsim_policy.so"
    command = [compiler, *C_FLAGS, "-shared", "-fPIC", "-o", str(library), str(folder / C_SOURCE), "-lm"]
    done = subprocess.run(command, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(command)} failed:\n{done.stdout}{done.stderr}")
    return library


def load_c(library: str | pathlib.Path):
    """`act(obs) -> action` of a compiled C policy (`compile_c`), on NumPy (..., 6) observations, through ctypes."""
    import ctypes

    function = getattr(ctypes.CDLL(str(library)), FUNCTION)
    array = np.ctypeslib.ndpointer(np.float32, flags="C_CONTIGUOUS")
    function.argtypes, function.restype = [array, array], None

    def act(obs: np.ndarray) -> np.ndarray:
        rows = np.ascontiguousarray(np.reshape(obs, (-1, OBS_SIZE)), np.float32)
        actions = np.empty((rows.shape[0], ACTION_SIZE), np.float32)
        for row, action in zip(rows, actions):
            function(row, action)
        return actions.reshape(np.shape(obs)[:-1] + (ACTION_SIZE,))

    return act


def host_policy(act):
    """A `quadsim_jax.Policy` that calls `act(obs) -> action` on the host (`jax.pure_callback`): a C or ONNX policy
    driving the jitted env."""
    from quadsim_jax.rollout import stateless

    def apply(obs: jax.Array) -> jax.Array:
        result = jax.ShapeDtypeStruct(obs.shape[:-1] + (ACTION_SIZE,), jnp.float32)
        action = jax.pure_callback(lambda o: np.asarray(act(np.asarray(o)), np.float32), result, obs)
        return action.astype(obs.dtype)

    return stateless(apply)


def battery_observations(policy, count: int = 10_000, seed: int = 0) -> np.ndarray:
    """(count, 6) float32 observations that `policy` (a `quadsim_jax.Policy`, a factory `env -> Policy` such as
    a classical controller, or a checkpoint path) meets on the robust battery (random references, initial
    attitudes and noise, every variant): what an exported policy is checked on."""
    from quadsim_jax import evaluation
    from quadsim_jax.variants import NAMES

    if isinstance(policy, (str, pathlib.Path)):
        policy = checkpoint_lib.load_policy(policy)
    steps = int(evaluation.robust_envs(NAMES[:1])[NAMES[0]].config.episode_steps) + 1
    episodes = max(2, -(-count // (steps * len(NAMES))))
    results = evaluation.evaluate_robust(policy, jax.random.PRNGKey(seed), episodes)
    obs = np.concatenate([np.asarray(r.trajectory.obs).reshape(-1, OBS_SIZE) for r in results.values()])
    return obs[np.random.default_rng(seed).permutation(len(obs))[:count]].astype(np.float32)
