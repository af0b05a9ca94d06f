"""Every field of a run config is type-checked by name: `from_dict` refuses any JSON of the wrong shape or type with
a ValueError naming the section and the field, `validate` what Python callers set; seeds are distinct 32-bit ints."""

import contextlib
import dataclasses
import json

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from quadsim_jax.agents.configs import (
    ALGORITHMS,
    SECTIONS,
    SEED_LIMIT,
    RunConfig,
    check_seeds,
)
from quadsim_jax.config import FIELD_RANGES, PARAM_DEFAULTS, PARAM_SHAPES, EnvConfig

JSON = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=6),
    lambda children: st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=6), children, max_size=4),
    max_leaves=6,
)
FIELD_SECTIONS = ("trainer", "network", "env", "run")


def _tree(of: str = "ppo", **changes) -> dict:
    """`RunConfig.default(of).to_dict()` with `changes`: a dict merges into its section, anything else replaces."""
    tree = RunConfig.default(of).to_dict()
    for name, value in changes.items():
        merge = isinstance(value, dict) and isinstance(tree.get(name), dict)
        tree[name] = {**tree[name], **value} if merge else value
    return tree


def _fields(algo: str, section: str) -> dict[str, dataclasses.Field]:
    return {field.name: field for field in dataclasses.fields(getattr(RunConfig.default(algo), section))}


def _is_int(value) -> bool:
    return type(value) is int and _is_number(value)


def _is_number(value) -> bool:
    if type(value) not in (int, float):
        return False
    try:
        float(value)
    except OverflowError:
        return False
    return True


def _fits(field: dataclasses.Field, section: str, value) -> bool:
    """Whether `value` is of `field`'s kind as JSON gives it: the test's own statement of what each kind takes."""
    default = field.default
    if isinstance(default, bool):
        return type(value) is bool
    if isinstance(default, int):
        return _is_int(value)
    if isinstance(default, float):
        return _is_number(value)
    if isinstance(default, tuple):
        return type(value) in (list, tuple) and all(map(_is_int, value))
    choices = field.metadata.get("choices") or (FIELD_RANGES[field.name].choices if section == "env" else ())
    return type(value) is str and (not choices or value in choices)


def _fits_param(name: str, value) -> bool:
    shape = PARAM_SHAPES.get(name, ())
    lists = bool(shape) and type(value) is list and len(value) == shape[0] and all(map(_is_number, value))
    return _is_number(value) or lists


def _assert_typed_as_defaults(config: RunConfig) -> None:
    for name in FIELD_SECTIONS:
        section = getattr(config, name)
        for field in dataclasses.fields(section):
            value = getattr(section, field.name)
            assert type(value) is type(field.default), (name, field.name, value)
            if isinstance(value, tuple):
                assert all(type(n) is int for n in value), (name, field.name, value)
    for name, value in config.env_params.items():
        shape = PARAM_SHAPES.get(name, ())
        entries = value if isinstance(value, tuple) else (value,)
        assert isinstance(value, float) or (shape and len(value) == shape[0]), (name, value)
        assert all(type(x) is float for x in entries), (name, value)


@pytest.mark.parametrize("algo", ALGORITHMS)
def test_the_default_tree_round_trips_through_json(algo):
    default = RunConfig.default(algo)
    assert RunConfig.from_dict(json.loads(json.dumps(default.to_dict()))).validate(2) == default


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"trainer": {"num_envs": 256.0}}, r"trainer\.num_envs must be an int .*; got 256\.0 \(float\)"),
        ({"trainer": {"num_envs": "256"}}, r"trainer\.num_envs must be an int .*; got '256' \(str\)"),
        ({"trainer": {"num_timesteps": 1e5}}, r"trainer\.num_timesteps must be an int .*; got 100000\.0 \(float\)"),
        ({"trainer": {"num_timesteps": 10**400}}, r"trainer\.num_timesteps must be an int .*below 1\.8e308"),
        ({"trainer": {"num_timesteps": 10**300}}, r"num_timesteps must train at most 2,147,483,647 env steps"),
        ({"run": {"seed": 1.5}}, r"run\.seed must be an int .*; got 1\.5 \(float\)"),
        ({"run": {"seeds": True}}, r"run\.seeds must be an int .*not a bool"),
        ({"trainer": {"deterministic_eval": "no"}}, r"trainer\.deterministic_eval must be true or false \(a bool\)"),
        ({"trainer": {"deterministic_eval": 1}}, r"trainer\.deterministic_eval must be true or false"),
        ({"trainer": {"learning_rate": True}}, r"trainer\.learning_rate must be a number .*; got True \(bool\)"),
        ({"trainer": {"learning_rate": "3e-3"}}, r"trainer\.learning_rate must be a number"),
        ({"trainer": {"learning_rate": 10**400}}, r"trainer\.learning_rate must be a number"),
        ({"trainer": {"learning_rate_schedule": "COSINE"}}, r"trainer\.learning_rate_schedule must be one of NONE"),
        ({"trainer": {"learning_rate_schedule": 0}}, r"trainer\.learning_rate_schedule must be one of NONE"),
        ({"network": {"activation": None}}, r"network\.activation must be one of swish"),
        ({"network": {"odd_policy": None}}, r"network\.odd_policy must be true or false"),
        ({"network": {"policy_hidden_layer_sizes": 32}}, r"network\.policy_hidden_layer_sizes must be a list of ints"),
        ({"network": {"value_hidden_layer_sizes": [64, 64.0]}}, r"network\.value_hidden_layer_sizes must be a list"),
        ({"network": {"value_hidden_layer_sizes": [64, True]}}, r"network\.value_hidden_layer_sizes must be a list"),
        ({"network": {"value_hidden_layer_sizes": "64"}}, r"network\.value_hidden_layer_sizes must be a list"),
        ({"env": {"sim_freq": "250"}}, r"env\.sim_freq must be a number"),
        ({"env": {"nonlinear": "yes"}}, r"env\.nonlinear must be true or false"),
        ({"env": {"action_delay": 1.0}}, r"env\.action_delay must be an int"),
        ({"env": {"integrator": "leapfrog"}}, r"env\.integrator must be one of dopri5, rk4, euler"),
        ({"env_params": {"mass": "1.5"}}, r"env_params\.mass must be a number"),
        ({"env_params": {"mass": None}}, r"env_params\.mass must be a number"),
        ({"env_params": {"mass": [1.5]}}, r"env_params\.mass must be a number .*; got \[1\.5\] \(list\)"),
        ({"env_params": {"inertia": [0.02, 0.02]}}, r"env_params\.inertia must be .*a list of 3 numbers"),
        ({"env_params": {"r_coeffs": [1, 1, True]}}, r"env_params\.r_coeffs must be .*a list of 3 numbers"),
        ({"env_params": {"q_coeffs": {"a": 1}}}, r"env_params\.q_coeffs must be .*a list of 6 numbers"),
        ({"trainer": None}, r"trainer must be a JSON object .*; got None \(NoneType\)"),
        ({"trainer": [1]}, r"trainer must be a JSON object .*; got \[1\] \(list\)"),
        ({"network": "x"}, r"network must be a JSON object .*; got 'x' \(str\)"),
        ({"env": 1.5}, r"env must be a JSON object"),
        ({"run": 3}, r"run must be a JSON object .*; got 3 \(int\)"),
        ({"env_params": [1, 2]}, r"env_params must be a JSON object .*; got \[1, 2\] \(list\)"),
        ({"env_params": {"mas": 1.5}}, r"env_params must name EnvParams fields .*; got \['mas'\]"),
        ({"trainer": {"tau": 0.1}}, r"trainer has no field\(s\) \['tau'\]"),
        ({"algo": 5}, r"algo must be a string, one of ppo, sac, apg; got 5 \(int\)"),
        ({"algo": None}, r"algo must be a string"),
        ({"algo": "PPO"}, r"algo must be one of ppo, sac, apg; got 'PPO'"),
        ({"extra": {}}, r"got unknown keys \['extra'\]"),
    ],
)
def test_from_dict_refuses_a_wrong_value_naming_its_section_and_field(changes, message):
    with pytest.raises(ValueError, match=message):
        RunConfig.from_dict(_tree(**changes)).validate(2)


@pytest.mark.parametrize("algo", ALGORITHMS)
def test_an_int_field_far_beyond_its_range_is_refused_or_taken_never_overflowing(algo):
    for section in FIELD_SECTIONS:
        for name, field in _fields(algo, section).items():
            if type(field.default) is not int:
                continue
            for value in (10**300, -(10**300)):
                with contextlib.suppress(ValueError):
                    RunConfig.from_dict(_tree(algo, **{section: {name: value}})).validate(2)


@pytest.mark.parametrize("data", [None, [], 3, "ppo", [["algo", "ppo"]]])
def test_from_dict_refuses_a_tree_that_is_no_object(data):
    with pytest.raises(ValueError, match="a run config must be a JSON object"):
        RunConfig.from_dict(data)


def test_from_dict_refuses_a_tree_without_algo():
    tree = _tree()
    del tree["algo"]
    with pytest.raises(ValueError, match="algo is missing"):
        RunConfig.from_dict(tree)


def test_from_dict_reads_ints_as_floats_and_lists_as_tuples():
    tree = _tree(
        "sac",
        trainer={"reward_scaling": 10, "tau": 0.01},
        network={"hidden_layer_sizes": [16, 8]},
        env={"sim_freq": 500, "t_end": 2},
        env_params={"mass": 2, "inertia": 0.02, "r_coeffs": [4, 4, 10]},
    )
    config = RunConfig.from_dict(tree).validate(2)
    _assert_typed_as_defaults(config)
    assert config.trainer.reward_scaling == 10.0 and config.network.hidden_layer_sizes == (16, 8)
    assert config.env_params == {"mass": 2.0, "inertia": 0.02, "r_coeffs": (4.0, 4.0, 10.0)}


@pytest.mark.parametrize(
    "config, message",
    [
        (RunConfig.default("ppo").replace(trainer={"num_envs": 256.0}), r"trainer\.num_envs must be an int"),
        (RunConfig.default("ppo").replace(run={"seed": 1.5}), r"run\.seed must be an int"),
        (RunConfig.default("apg").replace(trainer={"use_schedule": "no"}), r"trainer\.use_schedule must be true"),
        (RunConfig.default("sac").replace(network={"hidden_layer_sizes": 32}), r"network\.hidden_layer_sizes must be"),
        (RunConfig.default("sac").replace(env_params={"mass": "1"}), r"env_params\.mass must be a number"),
    ],
)
def test_validate_refuses_a_wrong_value_set_from_python_naming_it(config, message):
    with pytest.raises(ValueError, match=message):
        config.validate(2)


def test_python_callers_get_value_errors_for_sections_of_the_wrong_kind():
    default = RunConfig.default("ppo")
    with pytest.raises(ValueError, match="trainer must be a PPOConfig, SACConfig or APGConfig; got int"):
        default.replace(trainer=5)
    with pytest.raises(ValueError, match="env must be an EnvConfig; got dict"):
        dataclasses.replace(default, env={})
    with pytest.raises(ValueError, match="run must be a RunSettings; got NoneType"):
        default.replace(run=None)
    with pytest.raises(ValueError, match="env_params must be a JSON object"):
        default.replace(env_params=[("mass", 1.0)])
    assert default.replace(env=EnvConfig(t_end=2.0)).env.t_end == 2.0


@st.composite
def _field_and_value(draw, fits: bool | None = None):
    """(algo, section, field name, a JSON value) with the value of the field's kind, or not, or either (None)."""
    algo = draw(st.sampled_from(ALGORITHMS))
    section = draw(st.sampled_from((*FIELD_SECTIONS, "env_params")))
    if section == "env_params":
        name = draw(st.sampled_from(sorted(PARAM_DEFAULTS)))
        value = draw(JSON)
        kind = _fits_param(name, value)
    else:
        field = _fields(algo, section)[draw(st.sampled_from(sorted(_fields(algo, section))))]
        name = field.name
        default = getattr(getattr(RunConfig.default(algo), section), name)
        alike = st.just(list(default) if isinstance(default, tuple) else default)
        if isinstance(default, float) and default.is_integer():
            alike = alike | st.just(int(default))
        value = draw(JSON | alike)
        kind = _fits(field, section, value)
    assume(fits is None or kind == fits)
    return algo, section, name, value


@settings(max_examples=200, deadline=None)
@given(_field_and_value(fits=False))
def test_a_field_of_another_kind_is_refused_naming_it(case):
    algo, section, name, value = case
    with pytest.raises(ValueError, match=rf"\b{section}\.{name} must be"):
        RunConfig.from_dict(_tree(algo, **{section: {name: value}}))


@settings(max_examples=200, deadline=None)
@given(algo=st.sampled_from(ALGORITHMS), data=st.data())
def test_any_json_reads_and_validates_or_raises_value_error(algo, data):
    tree = _tree(algo)
    for _ in range(data.draw(st.integers(1, 3), label="changes")):
        change = data.draw(st.sampled_from(("field", "field", "field", "section", "algo", "tree")), label="change")
        if not isinstance(tree, dict):
            break
        if change == "tree":
            tree = data.draw(JSON | st.dictionaries(st.sampled_from(("algo", *SECTIONS)), JSON), label="tree")
        elif change == "algo":
            tree["algo"] = data.draw(JSON | st.sampled_from(ALGORITHMS), label="algo")
        elif change == "section":
            tree[data.draw(st.sampled_from(SECTIONS), label="section")] = data.draw(JSON, label="value")
        else:
            _, section, name, value = data.draw(_field_and_value(), label="field")
            if isinstance(tree.get(section), dict):
                tree[section][name] = value
    try:
        config = RunConfig.from_dict(tree).validate(2)
    except ValueError:
        return
    _assert_typed_as_defaults(config)


@pytest.mark.parametrize(
    "seeds, message",
    [
        ([0, SEED_LIMIT], r"of which 4294967296 \(int\) is not"),
        ([-1], r"of which -1 \(int\) is not"),
        ([0, True], r"of which True \(bool\) is not"),
        ([0, 1.0], r"of which 1\.0 \(float\) is not"),
        ([3, 1, 3], r"which repeats \[3\]"),
        ([], r"got \[\] \(list\)"),
        (3, r"got 3 \(int\)"),
        ("01", r"got '01' \(str\)"),
        (None, r"got None \(NoneType\)"),
    ],
)
def test_check_seeds_refuses_seeds_without_a_key_of_their_own(seeds, message):
    with pytest.raises(ValueError, match=r"seeds must be one or more distinct ints in \[0, 2\*\*32\).*" + message):
        check_seeds(seeds)


def test_check_seeds_takes_any_iterable_of_distinct_32_bit_ints():
    assert check_seeds(range(3)) == [0, 1, 2]
    assert check_seeds((SEED_LIMIT - 1, 0)) == [SEED_LIMIT - 1, 0]


def test_fit_checks_its_seeds_before_anything_trains():
    from quadsim_jax.agents import ppo

    with pytest.raises(ValueError, match="seeds must be"):
        ppo.train(RunConfig.default("ppo"), seeds=[0, SEED_LIMIT])
    with pytest.raises(ValueError, match="seeds must be"):
        ppo.train(RunConfig.default("ppo"), seeds=[-1])
