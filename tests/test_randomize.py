"""Randomised dynamics (issue 26): drawn models are reproducible and traced, each randomised
quantity changes the simulation as MuJoCo C does with the same parameters, zero-width ranges are
the nominal model, a randomised run resumes to the uninterrupted one, bad keys are one line, and
``tsjax eval --randomize`` writes the distribution.

MJX compiles slowly on the 2-core CPU: the MuJoCo C comparisons share one jitted roll-out (the
drawn model is an argument), runs are SCARA at 25 DMP steps of 0.1 s and 2-3 roll-outs.
"""

import copy
import functools
import json

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import oracle
import pytest
from conftest import CONFIGS, cut_to_first_checkpoint

from twospace_jax import cli, layout, learner, plots, robot, robustness, runner
from twospace_jax import config as config_lib
from twospace_jax import problem as problem_lib
from twospace_jax import summary as summary_lib
from twospace_jax.errors import ConfigError
from twospace_jax.sim import dynamics as dynamics_lib
from twospace_jax.sim import mjx as sim_mjx
from twospace_jax.types import FACTORS, RANDOMIZED, Dynamics, Ranges, nominal_value

N_STEPS, DT, N_SUBSTEPS = 20, 0.05, 5
DELAY_MAX = 4  # physics steps: the rig's delay line
OPTIONS = {**sim_mjx.compiler_options(), **({"xla_backend_optimization_level": 0}
                                            if jax.default_backend() == "cpu" else {})}
SMALL = ["dmp.n_steps=25", "dmp.dt=0.1", "sim.n_substeps=2", "pi2.n_rollouts=2", "twospace.n_phases=1",
         "pi2.n_updates=2"]


def ranges(**given) -> Ranges:
    """Traced ranges: ``name=(lo, hi)`` uniform or ``name=(lo, hi, "log")``; the rest the file's value."""
    rows = [given.get(n, (nominal_value(n),) * 2) for n in RANDOMIZED]
    return Ranges(low=jnp.asarray([r[0] for r in rows], jnp.float32), high=jnp.asarray([r[1] for r in rows], jnp.float32),
                  log=jnp.asarray([len(r) > 2 for r in rows]), quantile=jnp.asarray(0.5, jnp.float32),
                  use_quantile=jnp.asarray(False))


class Rig:
    """SCARA at a 10 ms physics step, with damping, friction loss (constraints on) and force limits
    the file does not have (so that every factor has something to scale)."""

    def __init__(self, constraints: bool, euler: bool):
        self.spec = robot.spec("scara")
        mj = robot.mj_model(self.spec, timestep=DT / N_SUBSTEPS)
        mj.dof_damping[:] = 0.5
        mj.dof_frictionloss[:] = 0.2
        mj.actuator_forcelimited[:] = 1
        mj.actuator_forcerange[:] = [[-60.0, 60.0]]
        if euler:  # actuator damping explicit in MuJoCo C too (implicitfast drops a saturated one's)
            mj.opt.integrator = mujoco.mjtIntegrator.mjINT_EULER
        if constraints:  # the shipped robots disable them (no limits, no contacts): friction loss is one
            mj.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
        self.mj = mj
        self.model = sim_mjx.make_model(mj)
        self.kp = robot.gains(self.spec, self.spec.kp, "kp")
        self.kd = robot.gains(self.spec, self.spec.kd, "kd")
        lo, hi = self.spec.lower(), self.spec.upper()
        self.q0 = lo + 0.2 * (hi - lo)
        s = np.arange(1, N_STEPS + 1) / N_STEPS
        self.q_ref = self.q0 + np.outer(10 * s**3 - 15 * s**4 + 6 * s**5, 0.6 * (hi - lo))
        self.qd_ref = np.gradient(self.q_ref, DT, axis=0)

        def run(model, dynamics):
            return sim_mjx.rollout(model, self.q0, self.q_ref, self.qd_ref, self.kp, self.kd, N_SUBSTEPS,
                                   dynamics=dynamics, delay_max=DELAY_MAX)

        self.run = jax.jit(run, compiler_options=OPTIONS)
        self.draw = jax.jit(dynamics_lib.draw, static_argnums=3)

    def controls(self, kp=None, kd=None):
        """The PD law's commands [N, S, J] (oracle), with the drawn gains where given."""
        kp, kd = (self.kp if kp is None else kp), (self.kd if kd is None else kd)
        return oracle.pd_controls(self.q0, self.q_ref, self.qd_ref, kp, kd, N_SUBSTEPS, damping=self.mj.dof_damping)


@functools.cache
def rig(constraints: bool = False, euler: bool = False) -> Rig:
    return Rig(constraints, euler)


def c_rollout(mj, q0, controls, data=None):
    data = mujoco.MjData(mj) if data is None else data
    data.qpos[:] = q0
    q = []
    for u_n in controls:
        for u in u_n:
            data.ctrl[:] = u
            mujoco.mj_step(mj, data)
        q.append(data.qpos.copy())
    return np.array(q)


def scaled_c_model(r: Rig, d) -> tuple[mujoco.MjModel, np.ndarray, np.ndarray]:
    """The MjModel with the drawn factors set on its own fields, and the drawn PD gains."""
    mj = copy.copy(r.mj)
    f = {n: (1.0 if getattr(d, n) is None else np.asarray(getattr(d, n))) for n in FACTORS}
    mj.body_mass[:] = r.mj.body_mass * f["mass"]
    mj.body_inertia[:] = r.mj.body_inertia * np.reshape(f["mass"], (-1, 1))
    mj.dof_damping[:] = r.mj.dof_damping * f["damping"]
    mj.dof_frictionloss[:] = r.mj.dof_frictionloss * f["frictionloss"]
    mj.dof_armature[:] = r.mj.dof_armature * f["armature"]
    mj.geom_friction[:] = r.mj.geom_friction * np.reshape(f["friction"], (-1, 1))
    mj.actuator_forcerange[:] = r.mj.actuator_forcerange * np.reshape(f["force"], (-1, 1))
    kp, kd = r.kp * f["kp"], r.kd * f["kd"]
    mj.actuator_biasprm[:, 1], mj.actuator_biasprm[:, 2] = -kp, -kd
    return mj, kp, kd


def test_the_same_key_draws_the_same_models_within_their_ranges_without_recompiling():
    r = rig()
    names = ("mass", "damping", "kp", "delay")
    wide = ranges(mass=(0.5, 2.0), damping=(0.1, 10.0, "log"), kp=(0.8, 1.2), delay=(1.0, 3.0))
    a, b = r.draw(jax.random.key(3), wide, r.model, names), r.draw(jax.random.key(3), wide, r.model, names)
    other = r.draw(jax.random.key(4), wide, r.model, names)
    for x, y in zip(dynamics_lib.flat(a), dynamics_lib.flat(b)):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a.mass, other.mass)
    assert np.all((a.mass >= 0.5) & (a.mass <= 2.0)) and np.all((a.damping >= 0.1) & (a.damping <= 10.0))
    assert a.armature is None  # not randomised: the file's value, not even traced
    delays = jax.vmap(lambda k: r.draw(k, wide, r.model, names).delay)(jax.random.split(jax.random.key(0), 300))
    assert set(np.unique(np.asarray(delays))) == {1.0, 2.0, 3.0}  # whole steps, every one of low..high
    narrower = r.draw(jax.random.key(3), ranges(mass=(0.9, 1.1), damping=(0.1, 10.0, "log")), r.model, names)
    assert r.draw._cache_size() == 1  # new ranges are new data of the same program
    np.testing.assert_array_equal(narrower.damping, a.damping)  # one quantity's range leaves the others' draws


@pytest.mark.parametrize("name", FACTORS)
def test_each_quantity_changes_the_simulation_as_mujoco_c_does(name):
    """One drawn model (only ``name`` randomised, factors in [0.5, 0.7]: every element moves) in MJX
    against MuJoCo C with the same scaled fields: no further from C than MJX is on the file's model
    (float32), and
    far below what the factor changes (friction: the shipped robots disable contacts, so neither
    side changes). kd and force limits under the Euler integrator: a drawn kd's change acts through
    the control, explicitly (sim.mjx.rollout), and C's implicitfast treats a saturated actuator's
    damping apart; implicitfast, MJX differs from C by 7e-3 rad (kd) and 0.7 rad (force) here."""
    r = rig(constraints=name == "frictionloss", euler=name in ("kd", "force"))
    d = r.draw(jax.random.key(0), ranges(**{name: (0.5, 0.7)}), r.model, (name,))
    motion = r.run(r.model, d)
    nominal = c_rollout(r.mj, r.q0, r.controls())
    mj, kp, kd = scaled_c_model(r, d)
    # The controller feeds the damping it believes in forward: the file's.
    c = c_rollout(mj, r.q0, r.controls(kp, kd))
    gap = np.abs(np.asarray(motion.q) - c).max()
    # MJX's own gap from C on the file's model (implicit damping and the constraint solver are
    # implemented apart): a drawn model must be no further from C than that.
    ones = r.draw(jax.random.key(0), ranges(), r.model, (name,))  # zero width: factors of exactly 1
    nominal_gap = np.abs(np.asarray(r.run(r.model, ones).q) - nominal).max()
    effect = np.abs(c - nominal).max()
    assert gap <= max(2e-4, 1.5 * nominal_gap), (gap, nominal_gap)
    if name == "friction":
        assert effect == 0.0
    else:
        assert effect > 4 * gap, (effect, gap)


def delayed_c_model(r: Rig, steps: int) -> mujoco.MjModel:
    """The rig's MjModel compiled with MuJoCo's own actuator ``delay`` of ``steps`` time steps."""
    spec = mujoco.MjSpec.from_file(str(r.spec.path))
    for actuator in spec.actuators:
        actuator.delay, actuator.nsample = steps * r.mj.opt.timestep, steps + 2
    mj = spec.compile()
    mj.opt.timestep, mj.opt.disableflags, mj.opt.integrator = r.mj.opt.timestep, r.mj.opt.disableflags, r.mj.opt.integrator
    for field in ("dof_damping", "dof_frictionloss", "actuator_forcelimited", "actuator_forcerange",
                  "actuator_gainprm", "actuator_biasprm"):
        getattr(mj, field)[:] = getattr(r.mj, field)
    return mj


@pytest.mark.parametrize("steps", [1, 3])
def test_a_drawn_delay_is_mujocos_actuator_delay(steps):
    """A drawn delay of d physics steps against MuJoCo C stepping the model compiled with its own
    actuator ``delay`` = d time steps (its history filled with the command that held the robot at
    rest): as close as MJX is to C on the file's model, and far below what the delay changes."""
    r = rig()
    d = r.draw(jax.random.key(0), ranges(delay=(float(steps), float(steps))), r.model, ("delay",))
    assert float(d.delay[0]) == steps
    mj = delayed_c_model(r, steps)
    data = mujoco.MjData(mj)
    for i in range(mj.nu):  # [?, cursor, times..., values...] per actuator; before t = 0: at rest
        n, adr = mj.actuator_history[i, 0], mj.actuator_historyadr[i]
        data.history[adr + 2 + n: adr + 2 + 2 * n] = r.kp[i] * r.q0[i]
    c = c_rollout(mj, r.q0, r.controls(), data)
    nominal = c_rollout(r.mj, r.q0, r.controls())
    gap = np.abs(np.asarray(r.run(r.model, d).q) - c).max()
    nominal_gap = np.abs(np.asarray(r.run(r.model, None).q) - nominal).max()
    effect = np.abs(c - nominal).max()
    assert gap <= max(2e-4, 1.5 * nominal_gap), (gap, nominal_gap)
    assert effect > 4 * gap, (effect, gap)


def test_noise_on_the_state_the_pd_law_sees_is_mujoco_c_with_that_state():
    """Drawn noise stds: MuJoCo C with the PD law fed q + n_q, qd + n_qd (the same normal draws),
    as close as MJX is to C on the file's model; and a zero std is no noise. Under the Euler
    integrator: the noise drives the rig's actuators into their force limits, where C's
    implicitfast treats their damping apart (see the kd and force cases above)."""
    r = rig(euler=True)
    names = ("position_noise", "velocity_noise")
    d = r.draw(jax.random.key(1), ranges(position_noise=(0.01, 0.02), velocity_noise=(0.05, 0.1)), r.model, names)
    u = r.controls()
    keys = jax.random.split(d.noise_key)
    n_q, n_qd = (float(getattr(d, n)[0]) * np.asarray(jax.random.normal(k, u.shape, jnp.float32))
                 for n, k in zip(names, keys))
    c = c_rollout(r.mj, r.q0, u - r.kp * n_q - r.kd * n_qd)
    nominal = c_rollout(r.mj, r.q0, u)
    gap = np.abs(np.asarray(r.run(r.model, d).q) - c).max()
    nominal_gap = np.abs(np.asarray(r.run(r.model, None).q) - nominal).max()
    assert gap <= max(2e-4, 1.5 * nominal_gap), (gap, nominal_gap)
    assert np.abs(c - nominal).max() > 4 * gap
    quiet = r.draw(jax.random.key(1), ranges(), r.model, names)  # stds of 0
    no_noise = Dynamics(position_noise=jnp.zeros(1), velocity_noise=jnp.zeros(1), noise_key=d.noise_key)
    np.testing.assert_array_equal(r.run(r.model, quiet).q, r.run(r.model, no_noise).q)


def test_drawn_factors_of_one_are_the_nominal_roll_out_to_rounding():
    """Factors of exactly 1 drawn through the randomised roll-out (what a run whose ranges have zero
    width gets inside a batch whose other runs randomise) equal the nominal roll-out to float32
    rounding, not bit for bit: a per-roll-out model is another XLA program (measured: 2.4e-7 rad).
    A run alone with zero-width ranges randomises nothing: the nominal program (next tests)."""
    r = rig()
    nominal = jax.jit(lambda m: sim_mjx.rollout(m, r.q0, r.q_ref, r.qd_ref, r.kp, r.kd, N_SUBSTEPS),
                      compiler_options=OPTIONS)(r.model)
    zero = r.draw(jax.random.key(0), ranges(), r.model, RANDOMIZED)
    drawn = r.run(r.model, zero)
    for x, y in zip(drawn, nominal):
        np.testing.assert_allclose(x, y, rtol=0, atol=2e-5 * max(1.0, float(np.abs(y).max())))


def _cfg(*extra):
    return config_lib.load_config(CONFIGS / "scara.yaml", SMALL + list(extra))


@pytest.fixture(scope="module")
def nominal_run():
    return runner.run(_cfg())


def test_a_zero_width_run_is_the_nominal_run(nominal_run):
    """Slow: one MJX program more. Ranges that all have zero width (factor 1, delay 0, noise 0)
    randomise nothing: whatever K, the run is the nominal program, its costs and weights the
    nominal bits."""
    zero = runner.run(_cfg("randomize.mass.uniform=[1,1]", "randomize.kp.log_uniform=[1,1]",
                           "randomize.delay.uniform=[0,0]", "randomize.position_noise.uniform=[0,0]",
                           "randomize.per_update=3", "randomize.quantile=0.9"))
    np.testing.assert_array_equal(zero.metrics["cost"], nominal_run.metrics["cost"])
    np.testing.assert_array_equal(zero.policy["weights"], nominal_run.policy["weights"])


def test_a_batch_randomises_what_any_of_its_runs_does():
    """A sweep's runs share one program: it draws the union of their randomised quantities (a run
    whose range has zero width draws factors of 1) and the longest delay line."""
    specs = [problem_lib.spec_from_config(_cfg(*sets)) for sets in (
        ["randomize.mass.uniform=[1,1]"], ["randomize.mass.uniform=[0.8,1.2]", "randomize.delay.uniform=[0,2]"],
        ["randomize.kp.uniform=[0.9,1.1]"])]
    assert [s.task.sim.randomized for s in specs] == [(), ("mass", "delay"), ("kp",)]
    joint = layout.randomizing(specs)
    assert {s.task.sim.randomized for s in joint} == {("mass", "kp", "delay")}
    assert {s.task.sim.delay_max for s in joint} == {2}
    assert len({layout.signature(_cfg(*sets)) for sets in (["randomize.mass.uniform=[1,1]"],
                                                           ["randomize.kp.uniform=[0.9,1.1]"])}) == 1


def test_changing_the_ranges_compiles_nothing_new():
    """Slow: one MJX update compiled. The ranges and the statistic are the Hyper's data."""
    problem = problem_lib.prepare(_cfg("randomize.mass.uniform=[0.5,2]", "randomize.per_update=2"))
    state = learner.init(jax.random.key(0), problem.spec, problem.hyper, problem.basis, problem.weights)
    step = jax.jit(learner.step, static_argnums=0, compiler_options=OPTIONS)
    _, log_a = step(problem.spec, problem.hyper, problem.model, state)
    other = problem.hyper._replace(sim=problem.hyper.sim._replace(ranges=problem_lib.ranges(
        config_lib.RandomizeConfig(kp=config_lib.DistributionConfig(log_uniform=(0.2, 5.0)), per_update=2,
                                   quantile=0.9), jnp.float32)))
    _, log_b = step(problem.spec, other, problem.model, state)
    assert step._cache_size() == 1
    assert float(log_a.cost) != float(log_b.cost)  # the ranges reached the program


def test_score_is_the_mean_or_the_quantile_model():
    components = jnp.arange(4 * 3 * 5, dtype=jnp.float32).reshape(4, 3, 5)[jnp.asarray([2, 0, 3, 1])]
    r = ranges()
    np.testing.assert_allclose(dynamics_lib.score(components, r), components.mean(axis=0))
    worst = dynamics_lib.score(components, r._replace(use_quantile=jnp.asarray(True), quantile=jnp.asarray(1.0)))
    np.testing.assert_array_equal(worst, components[2])  # the largest total
    median = dynamics_lib.score(components, r._replace(use_quantile=jnp.asarray(True), quantile=jnp.asarray(0.4)))
    np.testing.assert_array_equal(median, components[3])  # rank round(0.4 * 3) = 1 of the sorted totals
    one = components[:1]
    np.testing.assert_array_equal(dynamics_lib.score(one, r), one[0])


def test_a_shared_model_every_roll_out_diverges_on_is_left_out():
    """Common random numbers: an unstable draw that no roll-out survives says nothing about the
    policies; one that only some roll-outs diverge on still fails those."""
    components = jnp.arange(3 * 4 * 2 * 5, dtype=jnp.float32).reshape(3, 4, 2, 5)  # [R, K, N, 5]
    components = components.at[:, 1].set(jnp.nan).at[0, 2].set(jnp.inf)
    counted = dynamics_lib.informative(components)
    np.testing.assert_array_equal(counted, [True, False, True, True])
    r = ranges()
    scores = jax.vmap(lambda c: dynamics_lib.score(c, r, counted))(components)
    np.testing.assert_allclose(scores[1], components[1, jnp.asarray([0, 2, 3])].mean(axis=0))
    assert not np.isfinite(scores[0]).all()  # roll-out 0 diverged on model 2, which the others survive
    worst = r._replace(use_quantile=jnp.asarray(True), quantile=jnp.asarray(1.0))
    np.testing.assert_array_equal(dynamics_lib.score(components[1], worst, counted), components[1, 3])


@pytest.mark.parametrize("override, key", [
    ("randomize.mas.uniform=[1,2]", "randomize.mas"),
    ("randomize.mass.uniform=[2,1]", "randomize.mass.uniform"),
    ("randomize.mass.uniform=[0,1]", "randomize.mass.uniform"),
    ("randomize.damping.log_uniform=[0,1]", "randomize.damping.log_uniform"),
    ("randomize.kp.uniform=[1]", "randomize.kp.uniform"),
    ("randomize.kp=1.2", "randomize.kp"),
    ("randomize.kd={}", "randomize.kd"),
    ("randomize.per_update=0", "randomize.per_update"),
    ("randomize.quantile=1.5", "randomize.quantile"),
    ("randomize.delay.uniform=[0,1.5]", "randomize.delay.uniform"),
    ("randomize.delay.log_uniform=[1,2]", "randomize.delay"),
    ("randomize.delay.uniform=[0,5000]", "randomize.delay.uniform"),
    ("randomize.position_noise.uniform=[-0.1,0]", "randomize.position_noise.uniform"),
    ("randomize.velocity_noise.log_uniform=[0,0.1]", "randomize.velocity_noise.log_uniform"),
    ("randomize.draw=sometimes", "randomize.draw"),
])
def test_bad_randomize_values_are_one_line_naming_the_key(override, key):
    with pytest.raises(ConfigError) as err:
        _cfg(override)
    message = str(err.value)
    assert message.startswith(f"{key}:") and "\n" not in message, message


def test_randomize_needs_mjx_and_sampled_roll_outs():
    with pytest.raises(ConfigError, match="^randomize: .*sim.backend = kinematic"):
        _cfg("sim.backend=kinematic", "randomize.mass.uniform=[0.9,1.1]")
    with pytest.raises(ConfigError, match="^randomize: .*adam"):
        _cfg("pi2.method=adam", "randomize.mass.uniform=[0.9,1.1]")


def test_a_run_says_what_it_randomises():
    line = robustness.describe(_cfg("randomize.delay.uniform=[1,2]", "randomize.kp.log_uniform=[0.5,2]",
                                    "randomize.mass.uniform=[1,1]", "randomize.per_update=3"))
    # SCARA in SMALL: 0.1 s DMP steps of 2 physics steps, 2 roll-outs
    assert line == ("randomize: each update draws 3 model(s) shared by its roll-outs (9 simulations per update): "
                    "kp ×log-uniform [0.5, 2], delay 1–2 physics steps (50–100 ms); a roll-out's score is their mean")
    assert "nothing varies" in robustness.describe(_cfg("randomize.mass.uniform=[1,1]"))


def test_a_failed_randomised_run_names_the_ranges():
    line = summary_lib.status_line(_cfg("randomize.delay.uniform=[0,3]"), {"status": "all_failed"})
    assert line.startswith("run failed: every roll-out") and "narrow the randomize ranges" in line
    assert "randomize" not in summary_lib.status_line(_cfg(), {"status": "all_failed"})


def test_the_nominal_config_reads_as_before():
    assert "randomize" not in config_lib.to_dict(_cfg())
    cfg = _cfg("randomize.mass.uniform=[0.8,1.2]")
    assert config_lib.to_dict(cfg)["randomize"] == {"mass": {"uniform": [0.8, 1.2]}, "per_update": 1,
                                                    "draw": "update"}


@pytest.fixture(scope="module")
def robust_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("robust") / "run"
    sets = SMALL[:-2] + ["twospace.n_phases=2", "pi2.n_updates=2", "twospace.n_elites=3",
                         "twospace.em_iters=3", "randomize.mass.uniform=[0.7,1.3]",
                         "randomize.kp.log_uniform=[0.5,2]", "randomize.delay.uniform=[0,1]",
                         "randomize.velocity_noise.uniform=[0,0.01]", "randomize.per_update=2", "randomize.quantile=0.9"]
    assert cli.main(["run", str(CONFIGS / "scara.yaml"), *[a for s in sets for a in ("--set", s)],
                     "--out", str(out), "--quiet"]) == 0
    return out


def test_a_randomised_run_resumes_to_the_uninterrupted_one(robust_run, tmp_path):
    """Slow: a two-phase randomised run, resumed from its first phase's checkpoint (as after a kill
    there), gives the uninterrupted run's weights and costs bit for bit."""
    out = cut_to_first_checkpoint(robust_run, tmp_path / "run")
    assert cli.main(["run", "--resume", str(out), "--quiet"]) == 0
    np.testing.assert_array_equal(np.load(out / "policy.npz")["weights"], np.load(robust_run / "policy.npz")["weights"])
    summaries = [json.loads((run / "summary.json").read_text()) for run in (out, robust_run)]
    assert summaries[0]["final_cost"] == summaries[1]["final_cost"]


def test_eval_randomize_writes_the_distribution(robust_run, tmp_path, capsys):
    """Slow: the replay's program on 12 drawn models."""
    out = tmp_path / "eval"
    assert cli.main(["eval", str(robust_run), "--randomize", "12", "--tolerance", "0.05",
                     "--set", "randomize.force.uniform=[0.8,1]", "--out", str(out), "--quiet"]) == 0
    r = json.loads((out / "summary.json").read_text())["robustness"]
    assert r["n_models"] == 12 and r["tolerance"] == 0.05
    assert set(r["ranges"]) == {"mass", "kp", "force", "delay", "velocity_noise"}
    assert r["via_error"]["p5"] <= r["via_error"]["p50"] <= r["via_error"]["p95"] <= r["via_error"]["max"]
    assert 0.0 <= r["within_tolerance"]["via"] <= 1.0
    assert r["most_sensitive"].split(":")[0] in r["ranges"]
    assert {"delay", "velocity_noise"} <= set(r["sensitivity"])
    data = np.load(out / "robustness.npz")
    assert data["factors"].shape == (12, len(data["labels"])) and data["via_error"].shape == (1, 12)
    np.testing.assert_allclose(np.mean(data["via_error"][0] <= 0.05), r["within_tolerance"]["via"])
    assert (out / "plots" / "robustness.png").is_file()
    assert "learned policy on drawn models" in plots.robustness(plots.load(out))._suptitle.get_text()
    assert "drawn models" in capsys.readouterr().out
    # The same seed draws the same models: a second eval agrees.
    again = tmp_path / "again"
    assert cli.main(["eval", str(robust_run), "--randomize", "12", "--tolerance", "0.05",
                     "--set", "randomize.force.uniform=[0.8,1]", "--out", str(again), "--quiet"]) == 0
    np.testing.assert_array_equal(np.load(again / "robustness.npz")["via_error"], data["via_error"])


def test_eval_randomize_refuses_bad_input(robust_run, tmp_path, capsys):
    assert cli.main(["eval", str(robust_run), "--randomize", "0", "--out", str(tmp_path / "a")]) == 2
    assert "--randomize" in capsys.readouterr().err
    assert cli.main(["eval", str(robust_run), "--set", "randomize.per_update=3", "--out", str(tmp_path / "b")]) == 2
    assert "--set randomize.per_update" in capsys.readouterr().err
    flat = [a for v in ("mass.uniform=[1,1]", "kp.log_uniform=[1,1]", "delay.uniform=[0,0]",
                        "velocity_noise.uniform=[0,0]") for a in ("--set", f"randomize.{v}")]
    assert cli.main(["eval", str(robust_run), "--randomize", "5", *flat, "--out", str(tmp_path / "c")]) == 2
    assert "every randomize range is the file's value" in capsys.readouterr().err
    assert not (tmp_path / "c").exists()
