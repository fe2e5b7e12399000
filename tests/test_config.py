"""Configs: from_dict and its defaults, --set overrides, the to_dict round trip, the ranges table,
choices read from the modules that implement them, the via-point record, and a light CLI import."""

import dataclasses
import subprocess
import sys
import typing

import pytest
import yaml
from conftest import CONFIGS

from twospace_jax import config as config_lib
from twospace_jax import demonstration, dmp, methods, pi2, sim, task, types
from twospace_jax.errors import ConfigError

# The smallest mapping that is a whole task: everything else comes from the dataclass defaults.
MINIMAL = {"robot": "nao", "demo": {"kind": "minimum_jerk"},
           "task": {"joints": ["RElbowRoll"], "start": [0.5], "goal": [1.0], "via": {"point": [0.8]}}}
SECTIONS = {"sim": config_lib.SimConfig, "dmp": config_lib.DMPConfig, "cost": config_lib.CostConfig,
            "pi2": config_lib.PI2Config, "twospace": config_lib.TwoSpaceConfig}


def _raw(*overrides):
    return config_lib.apply_overrides(MINIMAL, overrides)


def test_from_dict_fills_every_unnamed_key_with_its_default():
    cfg = config_lib.from_dict(MINIMAL)
    assert cfg.seed == 0 and cfg.robot.model == "nao"
    resolved = {"pi2": {"noise_units": "weights", "noise": config_lib.WEIGHT_NOISE}}  # a shipped robot's
    for name, cls in SECTIONS.items():
        assert getattr(cfg, name) == cls(**resolved.get(name, {})), name
    assert cfg.task.via == config_lib.ViaConfig(point=(0.8,), time=2.5, space="joint")
    assert cfg.task.extra_vias == () and cfg.demo == config_lib.DemoConfig(kind="minimum_jerk")
    assert cfg.n_updates == config_lib.PI2Config().n_updates  # one phase of all the updates


def test_from_dict_coerces_numbers_and_single_values():
    cfg = config_lib.from_dict(_raw("sim.kp=300", "cost.acc=5", "dmp.dt=0.1"))
    assert cfg.sim.kp == (300.0,) and isinstance(cfg.sim.kp[0], float)  # one gain for every joint
    assert cfg.cost.acc == 5.0 and isinstance(cfg.cost.acc, float)
    assert cfg.dmp.duration == pytest.approx(10.0)


@pytest.mark.parametrize("override, message", [
    ("pi2.n_rollouts=2.5", "pi2.n_rollouts: expected an integer, got 2.5"),
    ("pi2.projection=1", "pi2.projection: expected true or false, got 1"),
    ("dmp.forcing=3", "dmp.forcing: expected a string, got 3"),
    ("pi2.nosie=1", "pi2.nosie: unknown key; expected one of ["),
    ("dmp=5", "dmp: expected a mapping of keys, got 5"),
], ids=["int", "bool", "str", "unknown", "section"])
def test_from_dict_refuses_wrong_types_naming_the_key(override, message):
    with pytest.raises(ConfigError) as err:
        config_lib.from_dict(_raw(override))
    assert str(err.value).startswith(message)


def test_overrides_parse_yaml_values_and_leave_the_mapping_alone():
    raw = _raw("pi2.noise=1e3", "seed=7", "pi2.projection=false", "sim.kd=[1, 2.5]", "demo.file=a b.csv",
               "twospace.n_updates=")
    assert raw["pi2"] == {"noise": 1000.0, "projection": False} and raw["seed"] == 7
    assert raw["sim"]["kd"] == [1, 2.5] and raw["demo"]["file"] == "a b.csv"
    assert raw["twospace"] == {"n_updates": None}  # an empty value is YAML's null, as in a file
    assert "pi2" not in MINIMAL and MINIMAL["task"]["via"] == {"point": [0.8]}  # a copy was changed
    later = config_lib.apply_overrides(raw, ["pi2.noise=2"])
    assert later["pi2"]["noise"] == 2 and raw["pi2"]["noise"] == 1000.0  # the last one wins


@pytest.mark.parametrize("override, message", [
    ("pi2.noise", "--set 'pi2.noise': expected KEY=VALUE"),
    ("pi2..noise=1", "--set 'pi2..noise=1': expected a dotted key before '='"),
    ("robot.name=x", "--set robot.name: robot is not a section"),
    ("pi2.noise=[1", "--set pi2.noise: value '[1' is not valid YAML"),
], ids=["no-equals", "empty-part", "not-a-section", "bad-yaml"])
def test_malformed_overrides_are_refused(override, message):
    with pytest.raises(ConfigError) as err:
        config_lib.apply_overrides(MINIMAL, [override])
    assert str(err.value).startswith(message)


@pytest.mark.parametrize("name, overrides", [
    ("nao.yaml", ()),
    ("scara.yaml", ("task.extra_vias=[{point: [0.3, 0.1, 0.2], time: 1.0}]", "sim.kp=[1, 2, 3, 4]")),
    ("nao.yaml", ("twospace.n_phases=4", "twospace.n_updates=10", "pi2.method=pibb", "dmp.phase=exponential")),
], ids=["nao", "scara-two-vias", "nao-twospace"])
def test_to_dict_round_trips_through_yaml(name, overrides):
    cfg = config_lib.load_config(CONFIGS / name, overrides)
    text = yaml.safe_dump(config_lib.to_dict(cfg), sort_keys=False)
    again = config_lib.from_dict(yaml.load(text, Loader=config_lib.Loader))
    assert again == cfg
    assert config_lib.to_dict(again) == config_lib.to_dict(cfg)


def _numeric_fields(cls=config_lib.Config, prefix=""):
    """Every int or float key of the config (tuples of numbers included), dotted, but the task's
    values (checked against the robot's joint ranges and T, not the table) and randomize's
    [lo, hi] scale factors (checked against each other by DistributionConfig, tests/test_randomize.py)."""
    keys = {}
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        args = [a for a in typing.get_args(hints[f.name]) if a is not type(None)] or [hints[f.name]]
        inner = (typing.get_args(args[0])[:1] or args[:1])[0]  # tuple[float, ...] -> float
        if inner is config_lib.DistributionConfig:
            continue
        if dataclasses.is_dataclass(inner) and f.name != "task":
            keys.update(_numeric_fields(inner, f"{prefix}{f.name}."))
        elif inner in (int, float):
            keys[f"{prefix}{f.name}"] = inner
    return keys


def test_every_numeric_key_has_a_range_of_its_type():
    fields = _numeric_fields()
    assert set(config_lib.RANGES) == set(fields)
    for key, r in config_lib.RANGES.items():
        assert r.integer == (fields[key] is int), key
        assert r.low < r.high, key


@pytest.mark.parametrize("key", sorted(config_lib.RANGES))
def test_range_ends_are_accepted_or_refused_as_the_table_says(key):
    r = config_lib.RANGES[key]
    for end, side in ((r.low, "low"), (r.high, "high")):
        assert r.contains(end) == (r.open not in (side, "both")), (key, end)
    assert not r.contains(float("nan")) and not r.contains(float("inf"))
    below = r.low - 1 if r.integer else r.low - max(1e-3, abs(r.low) * 1e-3)
    assert not r.contains(below)
    with pytest.raises(ConfigError, match=rf"^{key}: expected an? (integer|finite number) in "):
        r.check(key, below)


def test_range_text_spells_the_ends():
    assert config_lib.Range(0, 1, open="low").text() == "(0, 1]"
    assert config_lib.Range(2, 1_000_000, integer=True).text() == "[2, 1_000_000]"
    assert config_lib.Range(1e-4, 1, open="both").text() == "(0.0001, 1)"


def test_a_value_out_of_range_is_refused_from_a_file_value():
    with pytest.raises(ConfigError, match=r"^pi2.decay: expected a finite number in \(0, 1\], got 1.5$"):
        config_lib.from_dict(_raw("pi2.decay=1.5"))


# Each choice key and the module tuples (or registries) that list its values: the modules that
# implement them (the search methods and the simulators: their registries).
CHOICES = {
    "sim.backend": [(sim, "BACKENDS"), (sim, "ALIASES")], "dmp.forcing": [(types, "FORCINGS")], "dmp.phase": [(dmp, "PHASES")],
    "dmp.gating": [(dmp, "GATINGS")], "demo.kind": [(demonstration, "KINDS")],
    "pi2.method": [(methods, "REGISTRY")],
    "pi2.schedule": [(pi2, "SCHEDULES")], "pi2.covariance": [(pi2, "COVARIANCE_UPDATES")],
    "pi2.covariance_weights": [(pi2, "COVARIANCE_WEIGHTS")],
    "twospace.mode": [(types, "MODES")], "twospace.weights": [(types, "WEIGHT_SOURCES")],
    "task.via.space": [(task, "VIA_SPACES")],
}


@pytest.mark.parametrize("key", sorted(CHOICES))
def test_choices_are_the_implementing_modules_own(key, monkeypatch):
    choices = sum((tuple(getattr(module, name)) for module, name in CHOICES[key]), ())
    with pytest.raises(ConfigError) as err:
        config_lib.from_dict(_raw(f"{key}=nonsense"))
    assert str(err.value) == f"{key}: expected one of {list(choices)}, got 'nonsense'"
    for value in choices:  # every value the module implements is a valid config value
        try:
            config_lib.from_dict(_raw(f"{key}={value}"))
        except ConfigError as other:  # e.g. a task-space via needs 3 coordinates
            assert not str(other).startswith(f"{key}:"), other
    # The config reads the modules' tuples and registries, not a copy: a value a module adds (a
    # registry: one more entry) is a choice at once.
    module, name = CHOICES[key][-1]
    registry = getattr(module, name)
    if isinstance(registry, dict):
        monkeypatch.setitem(registry, "nonsense", next(iter(registry.values())))
    else:
        monkeypatch.setattr(module, name, registry + ("nonsense",))
    try:
        config_lib.from_dict(_raw(f"{key}=nonsense"))
    except ConfigError as later:
        assert not str(later).startswith(f"{key}:"), later


def test_extra_vias_share_the_space_of_task_via():
    raw = config_lib.read_yaml(CONFIGS / "scara.yaml")
    raw = config_lib.apply_overrides(raw, ["task.extra_vias=[{point: [0.3, 0.1, 0.2], time: 1.0}]"])
    cfg = config_lib.from_dict(raw)
    assert [v.space for v in cfg.task.vias] == ["task", "task"]
    assert type(cfg.task.extra_vias[0]) is type(cfg.task.via)  # one record
    assert config_lib.to_dict(cfg)["task"]["extra_vias"] == [{"point": [0.3, 0.1, 0.2], "time": 1.0}]
    own_space = config_lib.apply_overrides(raw, ["task.extra_vias=[{point: [0, 0, 0], space: task}]"])
    refused = r"^task.extra_vias\[0\].space: unknown key; expected one of \['point', 'time'\]$"
    with pytest.raises(ConfigError, match=refused):
        config_lib.from_dict(own_space)
    with pytest.raises(ConfigError, match=r"^task.extra_vias\[0\].point: expected 3 finite coordinates"):
        config_lib.from_dict(config_lib.apply_overrides(raw, ["task.extra_vias=[{point: [0.3]}]"]))


def test_importing_the_command_line_loads_neither_jax_nor_mujoco():
    code = ("import sys, twospace_jax.cli; "
            "print(sorted(m for m in ('jax', 'mujoco', 'mujoco.mjx', 'matplotlib') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
