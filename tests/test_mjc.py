"""MuJoCo C inside the compiled program (``sim.backend: mujoco``, issue 39).

* The engine: batched roll-outs through ``jax.pure_callback`` into ``mujoco.rollout`` equal a plain
  ``mj_step`` loop of MuJoCo C (float64, to round-off) on drawn models with every randomised
  quantity, at several thread counts; the site is the state's own.
* The same robot as MJX: the imitated policy's trajectory and cost, and a 20-update learning run,
  on SCARA, NAO, arm7 and gymnasium's pusher (unedited) agree with the MJX backend.
* What it refuses, what ``auto`` picks and says, and that everything downstream of a run works.

Slow: the MJX side of the comparison compiles one MJX program per model (10-40 s each on a 2-core
CPU); the C side compiles no physics.
"""

import contextlib
import copy
import importlib.util
import io
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import oracle
import pytest
import test_cluster as cluster_test
import yaml
from conftest import CONFIGS, cut_to_first_checkpoint

from twospace_jax import cli, programs, render, runner
from twospace_jax import config as config_lib
from twospace_jax import problem as problem_lib
from twospace_jax import robot as robot_lib
from twospace_jax import sim as sim_lib
from twospace_jax.errors import ConfigError
from twospace_jax.sim import dynamics as dynamics_lib
from twospace_jax.sim import mjc
from twospace_jax.types import RANDOMIZED, Dynamics, Ranges, SimSpec, nominal_value

N_STEPS, DT, N_SUBSTEPS = 12, 0.07, 3  # 3 physics steps of 23.3 ms per DMP step: times off any round grid
DELAY_MAX = 4


def _ranges(**given) -> Ranges:
    rows = [given.get(n, (nominal_value(n),) * 2) for n in RANDOMIZED]
    return Ranges(low=jnp.asarray([r[0] for r in rows]), high=jnp.asarray([r[1] for r in rows]),
                  log=jnp.asarray([len(r) > 2 for r in rows]), quantile=jnp.asarray(0.5),
                  use_quantile=jnp.asarray(False))


WIDE = dict(mass=(0.6, 1.7, "log"), damping=(0.3, 3.0, "log"), frictionloss=(0.5, 1.5), armature=(0.7, 1.4),
            friction=(0.8, 1.2), kp=(0.7, 1.3), kd=(0.8, 1.5), force=(0.85, 1.2), delay=(0.0, 3.0),
            position_noise=(0.002, 0.01), velocity_noise=(0.01, 0.05))


class Rig:
    """SCARA with damping, friction loss (constraints on) and force limits that the file does not
    have, so that every drawn factor changes something; its site sensor added as the backend adds it."""

    def __init__(self):
        self.spec = robot_lib.spec("scara")
        mj = robot_lib.mj_model(self.spec, timestep=DT / N_SUBSTEPS, site_sensor=True)
        mj.dof_damping[:] = [0.4, 0.7, 2.0, 0.1]
        mj.dof_frictionloss[:] = 0.15
        mj.dof_armature[:] = 0.02
        mj.actuator_forcelimited[:] = 1
        mj.actuator_forcerange[:] = [[-90.0, 90.0]]
        mj.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
        self.mj = mj
        self.kp = robot_lib.gains(self.spec, self.spec.kp, "kp")
        self.kd = robot_lib.gains(self.spec, self.spec.kd, "kd")
        lo, hi = self.spec.lower(), self.spec.upper()
        self.q0 = lo + 0.23 * (hi - lo)
        s = np.arange(1, N_STEPS + 1) / N_STEPS
        self.q_ref = self.q0 + np.outer(10 * s**3 - 15 * s**4 + 6 * s**5, 0.55 * (hi - lo))
        self.qd_ref = np.gradient(self.q_ref, DT, axis=0)
        self.sim = SimSpec(backend="mujoco", joint_index=(0, 1, 2, 3), n_joints=4, n_substeps=N_SUBSTEPS,
                           delay_max=DELAY_MAX)


def _loop(mj: mujoco.MjModel, q0, controls, site_id: int):
    """MuJoCo C by hand: mj_step per physics step; q, qd and the site after each DMP step."""
    data = mujoco.MjData(mj)
    data.qpos[:] = q0
    q, qd, site = [], [], []
    for u_n in controls:
        for u in u_n:
            data.ctrl[:] = u
            mujoco.mj_step(mj, data)
        mujoco.mj_kinematics(mj, data)
        q.append(data.qpos.copy()), qd.append(data.qvel.copy()), site.append(data.site_xpos[site_id].copy())
    return np.array(q), np.array(qd), np.array(site)


def _by_hand(r: Rig, d: Dynamics) -> mujoco.MjModel:
    """The rig's model with a drawn model's factors written on its fields (and its drawn gains)."""
    mj = copy.copy(r.mj)
    mj.body_mass[:] = r.mj.body_mass * np.asarray(d.mass)
    mj.body_inertia[:] = r.mj.body_inertia * np.asarray(d.mass)[:, None]
    mj.dof_damping[:] = r.mj.dof_damping * np.asarray(d.damping)
    mj.dof_frictionloss[:] = r.mj.dof_frictionloss * np.asarray(d.frictionloss)
    mj.dof_armature[:] = r.mj.dof_armature * np.asarray(d.armature)
    mj.geom_friction[:] = r.mj.geom_friction * np.asarray(d.friction)[:, None]
    mj.actuator_forcerange[:] = r.mj.actuator_forcerange * np.asarray(d.force)[:, None]
    mj.actuator_biasprm[:, 1] = -r.kp * np.asarray(d.kp)
    mj.actuator_biasprm[:, 2] = -r.kd * np.asarray(d.kd)
    return mj


@pytest.mark.smoke
@pytest.mark.parametrize("threads", [1, 2])
def test_batched_drawn_roll_outs_are_mujoco_c_stepped_by_hand(threads):
    """Three roll-outs, each on its own drawn model (every quantity: factors, gains, a delay, the
    PD law's sensor noise), vmapped into one callback: each equals MuJoCo C stepping that model by
    hand with the PD law's commands (the file's damping fed forward), to float64 round-off."""
    r = Rig()
    site_id = r.mj.site(r.spec.site).id
    with x64():
        model = mjc.make_model(r.mj, r.spec.site, threads)
        names = tuple(RANDOMIZED)
        draws = dynamics_lib.draws(jax.random.key(11), _ranges(**WIDE), _Sizes(r.mj),
                                   names, (3,))

        def one(d):
            return mjc.rollout(model, r.sim, jnp.asarray(r.q0), jnp.asarray(r.q_ref), jnp.asarray(r.qd_ref),
                               jnp.asarray(r.kp), jnp.asarray(r.kd), d)

        motion = jax.jit(jax.vmap(one))(draws)
        assert motion.q.dtype == jnp.float64 and motion.q.shape == (3, N_STEPS, 4)
        for b in range(3):
            d = jax.tree.map(lambda x: x[b], draws)
            kp, kd = r.kp * np.asarray(d.kp), r.kd * np.asarray(d.kd)
            u = oracle.pd_controls(r.q0, r.q_ref, r.qd_ref, kp, kd, N_SUBSTEPS, damping=r.mj.dof_damping)
            u = np.asarray(dynamics_lib.commands(jnp.asarray(u), jnp.asarray(kp * r.q0), jnp.asarray(kp),
                                                 jnp.asarray(kd), d, DELAY_MAX))
            q, qd, site = _loop(_by_hand(r, d), r.q0, u, site_id)
            np.testing.assert_allclose(motion.q[b], q, atol=1e-9, rtol=0)
            np.testing.assert_allclose(motion.qd[b], qd, atol=1e-8, rtol=0)
            np.testing.assert_allclose(motion.site[b], site, atol=1e-9, rtol=0)
        # The draws differ, and so do the roll-outs: the batch's rows are not one model's.
        assert np.abs(np.asarray(motion.q[0] - motion.q[1])).max() > 1e-3
        # The same engine after drawn models: the file's model again, nothing of the draws left.
        nominal = jax.jit(lambda: mjc.rollout(model, r.sim, jnp.asarray(r.q0), jnp.asarray(r.q_ref),
                                              jnp.asarray(r.qd_ref), jnp.asarray(r.kp), jnp.asarray(r.kd), None))()
        u = oracle.pd_controls(r.q0, r.q_ref, r.qd_ref, r.kp, r.kd, N_SUBSTEPS, damping=r.mj.dof_damping)
        np.testing.assert_allclose(nominal.q, _loop(r.mj, r.q0, u, site_id)[0], atol=1e-9, rtol=0)


@contextlib.contextmanager
def x64():
    """float64 for the whole process while it lasts: the callback runs on a thread of JAX's, which
    does not see a thread-local ``jax.enable_x64``."""
    jax.config.update("jax_enable_x64", True)
    try:
        yield
    finally:
        jax.config.update("jax_enable_x64", False)


def test_a_diverging_roll_out_stays_diverged_silently(tmp_path, monkeypatch, capfd):
    """Gains far past the physics step's stability: MuJoCo C resets the state to qpos0 and goes on
    (a finite, wrong motion), and prints and logs a warning; the backend's roll-out is non-finite
    from the divergence on, as MJX's, and nothing is printed or written."""
    monkeypatch.chdir(tmp_path)
    r = Rig()
    unlimited = copy.copy(r.mj)
    unlimited.actuator_forcelimited[:] = 0
    model = mjc.make_model(unlimited, r.spec.site, 1)
    stiff = jnp.asarray(r.kp * 1e6, jnp.float32)
    motion = jax.jit(lambda: mjc.rollout(model, r.sim, jnp.asarray(r.q0, jnp.float32), jnp.asarray(r.q_ref, jnp.float32),
                                         jnp.asarray(r.qd_ref, jnp.float32), stiff, jnp.asarray(r.kd, jnp.float32),
                                         None))()
    finite = np.isfinite(np.asarray(motion.q)).all(axis=1)
    assert not finite[-1] and not finite[finite.argmin():].any()  # once diverged, never finite again
    assert list(tmp_path.iterdir()) == []  # no MUJOCO_LOG.TXT
    out, err = capfd.readouterr()
    assert "WARNING" not in out + err


class _Sizes:
    """What ``dynamics.draw`` reads of a model: its element counts and float type."""

    def __init__(self, mj):
        self.nbody, self.nv, self.ngeom, self.nu = mj.nbody, mj.nv, mj.ngeom, mj.nu
        self.body_mass = jnp.asarray(mj.body_mass)


# --- the same robot as MJX -------------------------------------------------------------------------

PUSHER_TASK = {"joints": ["r_shoulder_pan_joint", "r_shoulder_lift_joint", "r_upper_arm_roll_joint",
                          "r_elbow_flex_joint", "r_forearm_roll_joint", "r_wrist_flex_joint", "r_wrist_roll_joint"],
               "start": [0.0, 0.0, 0.0, -0.5, 0.0, -0.5, 0.0], "goal": [0.8, 0.6, 0.5, -1.2, 0.5, -0.3, 0.5],
               "via": {"point": [0.2, 0.9, -0.3, -1.6, -0.4, -0.8, 0.2]}}
LEARN = ["pi2.n_updates=20", "twospace.n_phases=1", "pi2.n_rollouts=6"]  # the same noise on both engines


def _pusher(folder: Path) -> Path:
    spec = importlib.util.find_spec("gymnasium")
    assert spec is not None, "gymnasium is in the test extra (pyproject.toml)"
    model = Path(spec.submodule_search_locations[0]) / "envs" / "mujoco" / "assets" / "pusher.xml"
    path = folder / "pusher.yaml"
    path.write_text(yaml.safe_dump({"robot": {"model": str(model)}, "demo": {"kind": "minimum_jerk"},
                                    "task": PUSHER_TASK}))
    return path


# arm7 keeps its joint limits and table contacts, and the shipped configs solve constraints with one
# iteration (sim.solver_iterations: 1). One iteration of MJX's solver and of MuJoCo C's are different
# approximations: the imitated movement agrees all the same (to 2e-7 rad), but 20 updates of learning,
# whose explorations reach the limits, end 1 % apart. At 30 iterations both solvers converge and the
# learning agrees to 2e-5 (measured): what differs is the truncation, not the robot.
SOLVED = {"arm7": ["sim.solver_iterations=30"]}


@pytest.fixture(scope="module", params=["scara", "nao", "arm7", "pusher"])
def both(request, tmp_path_factory):
    """One 20-update run of the model on each engine, from the same seed: {backend: Result}."""
    path = _pusher(tmp_path_factory.mktemp("pusher")) if request.param == "pusher" else CONFIGS / f"{request.param}.yaml"
    sets = [*LEARN, *SOLVED.get(request.param, [])]
    return {b: runner.run(config_lib.load_config(path, [f"sim.backend={b}", *sets])) for b in ("mujoco", "mjx")}


def test_the_imitated_movement_and_its_cost_are_mjxs(both):
    """The imitated policy on the same robot: C (float64) and MJX (float32) agree to float32
    tolerance, joint by joint and at the site."""
    c, x = (both[b] for b in ("mujoco", "mjx"))
    for key, atol in (("initial", 2e-4), ("initial_site", 2e-4)):
        np.testing.assert_allclose(c.trajectories[key], x.trajectories[key], atol=atol, rtol=0, err_msg=key)
    assert c.summary["initial_cost"] == pytest.approx(x.summary["initial_cost"], rel=1e-4)
    assert c.summary["backend"] == "mujoco" and x.summary["backend"] == "mjx"


def test_twenty_updates_learn_what_mjx_learns(both):
    c, x = (both[b] for b in ("mujoco", "mjx"))
    assert c.summary["status"] == x.summary["status"] == "ok"
    assert c.summary["final_cost"] == pytest.approx(x.summary["final_cost"], rel=1e-3)
    assert c.summary["final_cost"] < 0.9 * c.summary["initial_cost"]  # it learned: the agreement is not of two starts


# --- a run on MuJoCo C, and everything downstream of it ----------------------------------------------

SMALL = ["dmp.n_steps=30", "dmp.dt=0.1", "pi2.n_rollouts=4", "twospace.n_elites=3", "twospace.em_iters=3",
         "twospace.n_phases=2", "pi2.n_updates=4"]


def _sets(*overrides: str) -> list[str]:
    return [a for s in overrides for a in ("--set", s)]


def _main(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main(argv)
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def c_run(tmp_path_factory):
    """The shipped SCARA config as it comes (sim.backend: auto) at a small size, two seeds, two phases."""
    out = tmp_path_factory.mktemp("c_run") / "run"
    code, stdout, stderr = _main(["run", str(CONFIGS / "scara.yaml"), *_sets(*SMALL), "--seeds", "2",
                                  "--out", str(out)])
    assert code == 0, stderr
    return out, stdout + stderr


@pytest.mark.smoke
def test_auto_is_mujoco_c_on_a_cpu_host_and_says_so(c_run):
    out, printed = c_run
    assert config_lib.load_config(CONFIGS / "scara.yaml").sim.backend == "auto"
    assert "on scara (mujoco (auto: JAX's default device is the CPU))" in printed
    summary = json.loads((out / "summary.json").read_text())
    assert summary["backend"] == "mujoco"
    assert summary["backend_choice"] == "mujoco (auto: JAX's default device is the CPU)"
    assert sim_lib.resolve("mjx") == "mjx" and sim_lib.resolve("auto", gradients=True) == "mjx"


def test_a_c_run_resumes_bit_for_bit(c_run, tmp_path):
    """Resumed from its first phase's checkpoint (as after a kill there): the uninterrupted run's
    weights and costs, bit for bit."""
    full, _ = c_run
    out = cut_to_first_checkpoint(full, tmp_path / "run")
    assert _main(["run", "--resume", str(out), "--quiet"])[0] == 0
    np.testing.assert_array_equal(np.load(out / "policy.npz")["weights"], np.load(full / "policy.npz")["weights"])
    a, b = (json.loads((run / "summary.json").read_text()) for run in (out, full))
    assert a["final_cost"] == b["final_cost"] and a["seeds"] == b["seeds"]


def test_eval_eval_randomize_and_export_of_a_c_run(c_run, tmp_path):
    full, _ = c_run
    code, _, err = _main(["eval", str(full), "--set", "task.goal=[0.8,-0.5,0.12,0.9]", "--out", str(tmp_path / "e")])
    assert code == 0, err
    replay = json.loads((tmp_path / "e" / "summary.json").read_text())
    assert np.isfinite(replay["final_cost"])
    code, _, err = _main(["eval", str(full), "--randomize", "5", "--set", "randomize.mass.uniform=[0.7,1.4]",
                          "--set", "randomize.delay.uniform=[0,2]", "--out", str(tmp_path / "r")])
    assert code == 0, err
    assert (tmp_path / "r" / "robustness.npz").is_file()
    code, _, err = _main(["export", str(full), "--format", "csv", "--out", str(tmp_path / "x.csv")])
    assert code == 0, err
    assert len((tmp_path / "x.csv").read_text().splitlines()) > 10


def test_a_sweep_over_traced_keys_on_c_is_each_settings_own_run(tmp_path):
    """A 2 x 2 grid (noise, and the PD gains: each run's roll-outs carry their own kp in one call)
    equals each setting run alone (to float32 round-off: one program batched, the other not)."""
    base = [*SMALL[:-2], "twospace.n_phases=1", "pi2.n_updates=3", "sim.backend=mujoco"]
    gains = ["[900,150,1400,7]", "[1500,260,2200,11]"]  # about 0.75 and 1.25 x SCARA's own
    grid = ["--grid", "pi2.noise=7,19", "--grid", f"sim.kp={','.join(gains)}"]
    code, _, err = _main(["sweep", str(CONFIGS / "scara.yaml"), *grid, *_sets(*base), "--out", str(tmp_path / "s"),
                          "--quiet"])
    assert code == 0, err
    settings = sorted((tmp_path / "s" / "settings").iterdir())
    assert len(settings) == 4
    costs = set()
    for folder in settings:
        cfg = yaml.safe_load((folder / "config.yaml").read_text())
        alone = tmp_path / f"alone_{folder.name}"
        kp = "[" + ",".join(f"{k:g}" for k in cfg["sim"]["kp"]) + "]"
        sets = _sets(*base, f"pi2.noise={cfg['pi2']['noise']}", f"sim.kp={kp}")
        assert _main(["run", str(CONFIGS / "scara.yaml"), *sets, "--out", str(alone), "--quiet"])[0] == 0
        swept, single = (json.loads((f / "summary.json").read_text())["final_cost"] for f in (folder, alone))
        assert swept == pytest.approx(single, rel=1e-5), folder.name  # float32: a batch rounds as it vectorises
        costs.add(round(swept, 3))
    assert len(costs) == 4  # the gains and the noise changed every setting's result


def test_gradients_through_c_are_refused_and_auto_takes_mjx_for_them():
    with pytest.raises(ConfigError, match=r"^sim.backend: expected a simulator JAX can differentiate with "
                                          r"pi2.method = adam .*got 'mujoco'$"):
        config_lib.load_config(CONFIGS / "scara.yaml", ["sim.backend=mujoco", "pi2.method=adam"])
    cfg = config_lib.load_config(CONFIGS / "scara.yaml", ["pi2.method=adam"])
    assert problem_lib.spec_from_config(cfg).task.sim.backend == "mjx"


def test_render_of_a_c_run(c_run, tmp_path):
    out, _ = c_run
    try:
        frames = render.frames(out, seed=1, fps=4, width=64, height=48)
    except ConfigError as err:
        if "OpenGL" not in str(err):
            raise
        pytest.skip(f"no offscreen OpenGL backend here (test_render.py tests the message): {err}")
    assert len(frames) > 3 and frames[0].shape == (48, 64, 3)
    assert np.abs(frames[0].astype(float) - frames[-1]).max() > 0  # the arm moved


def test_a_job_of_two_processes_on_c_equals_one_process(tmp_path):
    """The multi-process job (2 processes x 2 CPU devices, float64) with sim.backend: mujoco: each
    process's shard of the batch reaches MuJoCo C in its own callbacks; the results are one
    process's of 4 devices."""
    sweep = ["sweep", str(CONFIGS / "scara.yaml"), "--grid", "pi2.noise=5,10,20",
             *_sets(*SMALL[:-2], "twospace.n_phases=1", "pi2.n_updates=3", "sim.backend=mujoco"), "--quiet"]
    reference = cluster_test.start(tmp_path / "ref", cluster_test.env(tmp_path / "ref", 4),
                                   sweep + ["--out", str(tmp_path / "ref" / "out")])
    outcome = cluster_test.job(tmp_path, [sweep + ["--out", str(tmp_path / "shared" / "out")],
                                          sweep + ["--out", str(tmp_path / "p1" / "out")]])
    outcome.append(cluster_test.finish(reference))
    assert [code for code, _ in outcome] == [0, 0, 0], [err for _, err in outcome]
    finals = []
    for name in ("000", "001", "002"):
        ours, theirs = (tmp_path / where / "out" / "settings" / name for where in ("shared", "ref"))
        np.testing.assert_allclose(np.load(ours / "policy.npz")["weights"], np.load(theirs / "policy.npz")["weights"],
                                   rtol=0, atol=1e-12)
        assert cluster_test.metrics(ours) == cluster_test.metrics(theirs)
        summary = json.loads((ours / "summary.json").read_text())
        assert summary["backend"] == "mujoco" and summary["device"] == "cpu:cpu x4"
        finals.append(summary["final_cost"])
    assert len(set(finals)) == 3


@pytest.mark.parametrize(("updates", "runs", "quick"), [(1000, 1, True), (500, 2, True), (501, 2, False),
                                                         (1001, 1, False)])
def test_a_c_program_of_few_run_updates_compiles_at_o0_and_a_longer_one_at_the_default(updates, runs, quick):
    """At most programs.HOST_O0_UPDATES run-updates (runs x updates): -O0 (a quarter of the compile);
    more: XLA's default level (the faster run). MJX programs never take it."""
    cfg = config_lib.load_config(CONFIGS / "scara.yaml", [f"pi2.n_updates={updates}", "twospace.n_phases=1"])
    spec = problem_lib.spec_from_config(cfg)
    assert spec.task.sim.backend == "mujoco"
    options = programs.compiler_options(spec, runs)
    assert (options.get("xla_backend_optimization_level") == 0) is quick
    assert options.items() >= programs.compiler_options().items()  # the others' options stay
    mjx_spec = problem_lib.spec_from_config(config_lib.load_config(CONFIGS / "scara.yaml", ["sim.backend=mjx"]))
    assert "xla_backend_optimization_level" not in programs.compiler_options(mjx_spec, 1)
