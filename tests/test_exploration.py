"""Exploration in the movement's units (issue 28): the scale of (E2) against an independent
derivation, a sampled check that joints of very different spans explore alike in the movement,
continuity at g = x0, the config's units and defaults, no recompile when σ or the units change, and
the warnings for a σ wider than a joint's range or units switched alone (issue 33)."""

import argparse

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import reference
from conftest import CONFIGS, make_search, nao_config, search_params
from hypothesis import example, given
from hypothesis import strategies as st

from twospace_jax import basis as basis_lib
from twospace_jax import batch, commands, exploration, programs, strategies
from twospace_jax import config as config_lib
from twospace_jax import dmp as dmp_lib
from twospace_jax import problem as problem_lib
from twospace_jax import robot as robot_lib
from twospace_jax.errors import ConfigError
from twospace_jax.types import DMPSpec

SPEC = DMPSpec(n_steps=30, dt=0.1, n_basis=5)  # the reference's gate is sigmoid, phase linear
START = np.array([0.3, -0.2, 1.0])
GOAL = np.array([0.8, -0.21, 1.0])  # spans 0.5, -0.01 and 0 (replaced by 1)


def _features(spec=SPEC, n_dofs=3):
    basis = basis_lib.init(n_dofs, spec.n_basis, spec.width_scale)
    s = np.arange(spec.n_steps) / spec.n_steps
    return basis, reference.features(*(np.asarray(a) for a in basis), s, spec.forcing)


@given(seed=st.integers(0, 2**31 - 1))
@example(seed=0)  # the module's START, GOAL: spans 0.5, -0.01 and 0
def test_scale_equals_an_independent_derivation(seed):
    """c_j = 1 / (|A_j| max_k ‖δx_j[k] / δw‖): the NumPy reference DMP rolled out with each weight
    nudged by one, the positions' change per unit weight (the system is linear) stacked over weights;
    drawn starts and spans (one large, one small, one 0: A = 1)."""
    start, goal = START, GOAL
    if seed:
        rng = np.random.default_rng(seed)
        start = rng.uniform(-1.0, 1.0, 3)
        goal = start + rng.choice([-1.0, 1.0], 3) * np.array([rng.uniform(0.2, 2.0), rng.uniform(1e-3, 0.05), 0.0])
    with jax.enable_x64(True):
        basis, feats = _features()
        mean = np.zeros((3, SPEC.n_weights))
        base = reference.rollout(feats, mean, start, goal, dt=SPEC.dt)["x"]
        columns = []
        for m in range(SPEC.n_weights):
            nudged = mean.copy()
            nudged[:, m] = 1.0
            columns.append(reference.rollout(feats, nudged, start, goal, dt=SPEC.dt)["x"] - base)  # [N, D]
        effect = np.stack(columns, axis=-1)  # [N, D, M] = A_j L_j
        expected = 1.0 / np.max(np.linalg.norm(effect, axis=-1), axis=0)
        got = exploration.scale(SPEC, basis, jnp.asarray(start), jnp.asarray(goal), "trajectory")
        np.testing.assert_allclose(np.asarray(got), expected, rtol=1e-9)
        ones = exploration.scale(SPEC, basis, jnp.asarray(start), jnp.asarray(goal), "weights")
        np.testing.assert_array_equal(np.asarray(ones), np.ones(3))


def _movement_std(start, goal, sigma, n_samples=4000):
    """Peak over time of the sampled std of the positions' change, per joint, when PI² samples
    the weights with σ in trajectory units (the search's own sampling, through its Σ)."""
    basis = basis_lib.init(len(start), SPEC.n_basis)
    start, goal = jnp.asarray(start), jnp.asarray(goal)
    params = search_params(noise=sigma)._replace(scale=exploration.scale(SPEC, basis, start, goal, "trajectory"))
    search = make_search(n_rollouts=n_samples, n_steps=SPEC.n_steps)
    mean = jnp.zeros((len(start), SPEC.n_weights))
    eps = search.sample(jax.random.key(0), search.init(mean, params), params)
    x = jax.vmap(lambda e: dmp_lib.rollout(SPEC, basis, mean + e, start, goal).x)(eps)
    base = dmp_lib.rollout(SPEC, basis, mean, start, goal).x
    return np.max(np.std(np.asarray(x - base), axis=0), axis=0)


def test_trajectory_units_explore_every_joint_alike():
    """Spans 0.5, -0.01 and 0: the same peak movement std σ (4000 samples: within 5 %)."""
    peak = _movement_std(START, GOAL, sigma=0.05)
    np.testing.assert_allclose(peak, 0.05, rtol=0.05)


def test_no_jump_at_g_equal_x0():
    """A span of 1e-9 and a span of 0 explore the movement alike in trajectory units (c |A| is the
    same), and the scaled forcing of the exploration is continuous in g - x0."""
    start = np.array([0.2, 0.2])
    goal = np.array([0.2 + 1e-9, 0.2])
    basis = basis_lib.init(2, SPEC.n_basis)
    c = exploration.scale(SPEC, basis, jnp.asarray(start), jnp.asarray(goal), "trajectory")
    amplitude = np.abs(np.asarray(dmp_lib.amplitude(jnp.asarray(start), jnp.asarray(goal))))
    np.testing.assert_allclose(np.asarray(c) * amplitude, np.asarray(c)[1] * amplitude[1], rtol=1e-6)
    np.testing.assert_allclose(_movement_std(start, goal, sigma=0.02, n_samples=2000), 0.02, rtol=0.06)


def test_units_and_defaults_of_a_config():
    nao = nao_config()
    assert (nao.pi2.noise_units, nao.pi2.noise) == ("weights", 20.0)  # nao.yaml gives 20 anyway
    raw = config_lib.read_yaml(CONFIGS / "arm7.yaml")
    for key in ("noise", "noise_units"):
        raw["pi2"].pop(key, None)
    arm = config_lib.load_config(CONFIGS / "arm7.yaml", raw=raw)
    assert arm.pi2.noise_units == "trajectory"  # a user's MJCF robot
    # 5 % of the narrowest learned joint's range (arm7.xml: j4 in [-3.0, 0.1])
    assert arm.pi2.noise == pytest.approx(config_lib.TRAJECTORY_NOISE * 3.1)
    assert "σ0 0.155 rad (m) of movement" in problem_lib.noise_note(arm)
    shipped = config_lib.load_config(CONFIGS / "arm7.yaml")
    assert shipped.pi2.noise_units == "weights"  # the file says so: its results stay as they were
    resolved = config_lib.to_dict(arm)["pi2"]
    assert (resolved["noise_units"], resolved["noise"]) == ("trajectory", arm.pi2.noise)


@pytest.mark.parametrize("value", ["metres", 3, True])
def test_a_bad_unit_is_one_line_naming_the_key(value):
    with pytest.raises(ConfigError) as err:
        nao_config(f"pi2.noise_units={value}")
    message = str(err.value)
    assert message.startswith("pi2.noise_units: ") and "\n" not in message


def test_changing_sigma_or_units_does_not_recompile():
    """The scale and σ are traced: weights and trajectory units and two σ run through one program."""
    runs = [("weights", 20.0), ("trajectory", 0.05), ("trajectory", 0.1)]
    problems = [problem_lib.prepare(nao_config("pi2.n_updates=3", f"pi2.noise_units={u}", f"pi2.noise={s}"))
                for u, s in runs]
    iteration = programs.batched_iteration(problems[0].spec, None, 3)
    sigma = []
    for problem in problems:
        state = programs.initial_state(problem, batch.seed_keys(0, 1))
        _, (metrics, _, _) = iteration(batch.stack(problem.hyper, 1), problem.model, state, True)
        sigma.append(float(metrics.sigma[0, 0]))
    np.testing.assert_allclose(sigma, [s for _, s in runs], rtol=1e-5)  # the log's σ is in σ's units
    assert iteration._cache_size() == 1


def test_floored_amplitude_is_continuous_at_g_equal_x0():
    """dmp.scaling floored: |A| = max(|g - x0|, 0.1 x range), the same at spans 1e-9 and 0 (span:
    1e-9 and 1), and a config's floor is 0.1 x each learned joint's range."""
    start = jnp.zeros(3)
    floor = (0.2, 0.2, 0.2)
    spans = jnp.array([1e-9, 0.0, -0.5])
    floored = np.asarray(dmp_lib.amplitude(start, start + spans, floor))
    np.testing.assert_allclose(floored, [0.2, 0.2, -0.5])
    np.testing.assert_allclose(np.asarray(dmp_lib.amplitude(start, start + spans)), [1e-9, 1.0, -0.5])
    cfg = nao_config("dmp.scaling=floored")
    spec = problem_lib.spec_from_config(cfg)
    widths = [hi - lo for lo, hi in spec.task.sim.ranges]
    np.testing.assert_allclose(spec.task.dmp.amplitude_floor, [0.1 * w for w in widths])
    assert problem_lib.spec_from_config(nao_config()).task.dmp.amplitude_floor == ()
    with pytest.raises(ConfigError, match=r"^dmp\.scaling: "):
        nao_config("dmp.scaling=range")


def test_evosax_strategies_sample_in_sigma_units():
    """An evosax strategy searches w / c: its exploration of joint j's weights has std c_j σ."""
    scale = jnp.array([1.0, 30.0])
    params = search_params(noise=0.5)._replace(scale=scale)
    search = strategies.make(method="sep_cma_es", n_rollouts=2000)
    mean = jnp.ones((2, 4))
    eps = search.sample(jax.random.key(1), search.init(mean, params), params)
    np.testing.assert_allclose(np.std(np.asarray(eps), axis=(0, 2)), 0.5 * np.asarray(scale), rtol=0.05)


# --------------------------------------------------------------------------------------------
# Nonsense exploration is not silent (issue 33): a σ whose movement std is wider than a learned
# joint's range is warned about before compiling, and so is a --set of the units alone.


def test_movement_std_in_weight_units_is_the_sampled_one():
    """σ in weight units: the peak sampled std of the positions' change, |A_j| σ max_k ‖L_j[k]‖ (E2),
    for spans 0.5, -0.01 and 0 (2000 samples: within 7 %)."""
    basis = basis_lib.init(3, SPEC.n_basis)
    start, goal = jnp.asarray(START), jnp.asarray(GOAL)
    search = make_search(n_rollouts=2000, n_steps=SPEC.n_steps)
    params = search_params(noise=3.0)
    mean = jnp.zeros((3, SPEC.n_weights))
    eps = search.sample(jax.random.key(2), search.init(mean, params), params)
    x = jax.vmap(lambda e: dmp_lib.rollout(SPEC, basis, mean + e, start, goal).x)(eps)
    sampled = np.max(np.std(np.asarray(x - dmp_lib.rollout(SPEC, basis, mean, start, goal).x), axis=0), axis=0)
    np.testing.assert_allclose(exploration.movement_std(SPEC, basis, start, goal, 3.0, "weights"), sampled, rtol=0.07)
    np.testing.assert_allclose(exploration.movement_std(SPEC, basis, start, goal, 0.2, "trajectory"), 0.2, rtol=1e-6)


def _nao_threshold(units: str):
    """(too_wide's arguments but σ, the largest σ within every learned joint's range, the joint that sets it)
    on NAO's task and joint ranges."""
    cfg = nao_config()
    dmp = problem_lib.spec_from_config(cfg).task.dmp
    basis = basis_lib.init(len(cfg.task.joints), dmp.n_basis, dmp.width_scale)
    per_unit = np.asarray(exploration.movement_std(dmp, basis, jnp.asarray(cfg.task.start), jnp.asarray(cfg.task.goal),
                                                   1.0, units))
    robot = robot_lib.spec(cfg.robot)
    ranges = [robot.ranges[robot.joints.index(j)] for j in cfg.task.joints]
    allowed = [(hi - lo) / s for s, (lo, hi) in zip(per_unit, ranges)]
    j = int(np.argmin(allowed))
    return per_unit, ranges, allowed[j], cfg.task.joints[j]


@pytest.mark.parametrize("units", exploration.UNITS)
def test_a_sigma_just_outside_a_joints_range_is_warned_and_just_inside_is_not(units):
    per_unit, ranges, limit, joint = _nao_threshold(units)
    joints = nao_config().task.joints

    def line(sigma):
        return exploration.too_wide(sigma, units, sigma * per_unit, joints, ranges, ["rad"] * len(joints))

    assert line(0.99 * limit) is None
    warned = line(1.01 * limit)
    lo, hi = ranges[joints.index(joint)]
    assert warned.startswith("pi2.noise: ") and f"joint {joint!r}" in warned and f"[{lo:g}, {hi:g}]" in warned
    assert f"at most {limit:.3g} keeps" in warned
    if units == "weights":
        assert 20.0 < 0.99 * limit  # the shipped NAO config's σ0 20 is well inside
    else:
        assert joint == "RElbowRoll" and limit == pytest.approx(hi - lo)  # the narrowest learned joint


def _args(config, *sets):
    return argparse.Namespace(config=str(config), overrides=list(sets))


def test_setting_the_units_alone_says_what_the_files_noise_now_means():
    cases = {("pi2.noise_units=trajectory",): "pi2.noise: 20, written for weight units, mean 20 rad (m)",
             ("pi2.noise_units=trajectory", "pi2.noise=0.07"): None,  # σ given for the new units
             ("pi2.noise_units=weights",): None}  # the file's own units
    for sets, expected in cases.items():
        cfg = config_lib.load_config(CONFIGS / "nao.yaml", sets)
        line = commands._unit_switch(_args(CONFIGS / "nao.yaml", *sets), cfg)
        default = f"--set pi2.noise={config_lib.default_noise(cfg, 'trajectory'):g})"  # 5 % of RElbowRoll's range
        assert line is None if expected is None else expected in line and line.endswith(default), line


def _amplitude_oracle(span, floor):
    """A_j = ±max(|g - x0|, floor_j), + at g = x0, and 1 where that is 0 (a zero floor at g = x0)."""
    magnitude = max(abs(span), floor)
    if magnitude == 0.0:
        return 1.0
    return -magnitude if span < 0 else magnitude


SPANS = st.one_of(st.just(0.0), st.floats(-2.0, 2.0), st.floats(-1e-6, 1e-6))


@given(spans=st.lists(SPANS, min_size=4, max_size=4),
       floors=st.lists(st.one_of(st.just(0.0), st.floats(1e-3, 0.7)), min_size=4, max_size=4))
@example(spans=[0.0, 0.0, 0.05, -0.05], floors=[0.0, 0.3, 0.3, 0.0])  # 0 with 0 and with a floor; below it
def test_floored_amplitude_equals_its_formula_for_every_floor(spans, floors):
    """Per joint, drawn spans (0, tiny, either side of the floor) and floors (0 among them): the
    amplitude is ±max(|span|, floor), + at 0, 1 where both are 0."""
    start = np.linspace(-0.4, 0.9, 4)
    goal = start + np.asarray(spans)
    with jax.enable_x64(True):
        got = np.asarray(dmp_lib.amplitude(jnp.asarray(start), jnp.asarray(goal), tuple(floors)))
    np.testing.assert_allclose(got, [_amplitude_oracle(g - x, f) for x, g, f in zip(start, goal, floors)], rtol=1e-12)


def test_an_unbounded_joint_gets_a_zero_floor_and_a_bounded_one_a_tenth_of_its_range():
    """``floored`` on a bounded joint (range 2.4) and an unbounded one: floors 0.24 and 0, so at
    g = x0 the first's amplitude is 0.24 and the second's 1 (as ``span``); ``span`` has no floor."""
    floor = problem_lib.amplitude_floor("floored", ((-1.1, 1.3), (-np.inf, np.inf)))
    np.testing.assert_allclose(floor, (0.24, 0.0))
    assert problem_lib.amplitude_floor("span", ((-1.1, 1.3), (-np.inf, np.inf))) == ()
    at_rest = np.asarray(dmp_lib.amplitude(jnp.array([0.3, 0.3]), jnp.array([0.3, 0.3]), floor))
    np.testing.assert_allclose(at_rest, [0.24, 1.0], rtol=1e-6)
