"""Sweeps (tsjax sweep): one program for a whole grid x seeds, and it changes no result.

Kept fast on 2 CPU cores: the kinematic NAO task, 4 updates, and few compiled programs — one
module-scoped sweep serves most tests; the two sharding subprocesses start first and run beside
the rest of the module.
"""

import json
import os
import subprocess
import sys
import textwrap

import jax
import numpy as np
import pytest
import yaml
from conftest import CONFIGS, ROOT

from twospace_jax import cli
from twospace_jax import config as config_lib
from twospace_jax import learner
from twospace_jax import problem as problem_lib
from twospace_jax import programs, runner, summary, sweeps
from twospace_jax.errors import ConfigError

NAO = str(CONFIGS / "nao.yaml")
FAST = ["sim.backend=kinematic", "pi2.n_updates=4"]
GRIDS = ["pi2.noise=10,30,90", "pi2.n_rollouts=4,8"]  # 6 settings; the 4-roll-out ones are padded to 8
SEEDS = 2
RTOL = 1e-5

# The sharded sweep of DESIGN §5: 3 settings x 2 seeds = 6 runs, not a multiple of 4 devices. Its
# settings are the module sweep's 8-roll-out ones (the same padded program), so that sweep, run in
# this 1-device pytest process, is its 1-device reference: one subprocess fewer to compile.
SHARDED = textwrap.dedent("""
    import sys
    import numpy as np
    import jax
    from twospace_jax import sharding, summary, sweeps

    device_sets = []
    place = sharding.place
    def spy(mesh, *trees):
        placed = place(mesh, *trees)
        device_sets.extend(len(leaf.sharding.device_set) for tree in placed for leaf in jax.tree.leaves(tree))
        return placed
    sharding.place = spy
    grids = sweeps.parse_grids(["pi2.noise=10,30,90"])
    result = sweeps.run(sys.argv[1], grids, ["sim.backend=kinematic", "pi2.n_updates=4", "pi2.n_rollouts=8"],
                       seeds=2)
    np.savez(sys.argv[2], n_devices=jax.device_count(), device_sets=np.array(device_sets),
             weights=np.stack([r.policy["weights"] for r in result.results]),
             final=np.array([[s["final_cost"] for s in summary.per_seed(r)] for r in result.results]))
""")


def _launch(n_devices: int, out) -> subprocess.Popen:
    env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={n_devices}",
               JAX_PLATFORMS="cpu")
    return subprocess.Popen([sys.executable, "-c", SHARDED, NAO, str(out)], env=env, cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


@pytest.fixture(scope="module")
def sharded_run(tmp_path_factory):
    """Start the 4-device sweep now, beside the module's other tests; the sharding test collects it."""
    path = tmp_path_factory.mktemp("sharded") / "four.npz"
    proc = _launch(4, path)
    yield proc, path
    if proc.poll() is None:
        proc.kill()
        proc.wait()


class CompileCounter:
    """Counts XLA compilations by function name (jax.monitoring's backend-compile event)."""

    def __init__(self):
        self.names: list[str] = []

    def __call__(self, event, duration, **kwargs):
        if event == "/jax/core/compile/backend_compile_duration":
            self.names.append(str(kwargs.get("fun_name", "")))

    def count(self, name: str) -> int:
        return sum(1 for n in self.names if n == name or n == f"jit({name})")


@pytest.fixture(scope="module")
def swept(tmp_path_factory, sharded_run):
    out = tmp_path_factory.mktemp("sweep") / "out"
    counter = CompileCounter()
    jax.monitoring.register_event_duration_secs_listener(counter)
    messages = []
    try:
        folder, result = sweeps.sweep(NAO, GRIDS, FAST, seeds=SEEDS, out=str(out), progress=messages.append)
    finally:
        jax.monitoring.unregister_event_duration_listener(counter)
    return folder, result, counter, messages


def test_sweep_runs_every_setting_in_one_program(swept):
    _, result, counter, messages = swept
    assert [s.values for s in result.settings] == [
        {"pi2.noise": noise, "pi2.n_rollouts": r} for noise in (10, 30, 90) for r in (4, 8)]
    # One compiled two-space iteration for every noise value, roll-out count and seed.
    assert counter.count("one") == 1, counter.names
    assert sum("compiling" in m for m in messages) == 1
    assert any("8 roll-outs x 12 run(s)" in m for m in messages)
    # The swept noise really is traced: the settings' first-update σ differ.
    sigma0 = [float(r.metrics["sigma"][0, 0]) for r in result.results]
    np.testing.assert_allclose(sigma0, [10, 10, 30, 30, 90, 90], rtol=1e-5)


def test_masked_rollouts_change_nothing(swept):
    """The 4-roll-out setting, padded to 8 and masked, equals a plain 4-roll-out run."""
    _, result, _, _ = swept
    padded = result.results[0]
    cfg = config_lib.load_config(NAO, FAST + ["pi2.noise=10", "pi2.n_rollouts=4"])
    alone = runner.run(cfg, seeds=SEEDS)
    np.testing.assert_allclose(padded.policy["weights"], alone.policy["weights"], rtol=RTOL,
                               atol=RTOL * np.abs(alone.policy["weights"]).max())
    np.testing.assert_allclose([s["final_cost"] for s in summary.per_seed(padded)],
                               [s["final_cost"] for s in summary.per_seed(alone)], rtol=RTOL)
    np.testing.assert_allclose(padded.metrics["cost"], alone.metrics["cost"], rtol=RTOL)
    assert padded.summary["n_rollouts_total"] == alone.summary["n_rollouts_total"] == 4 * 4


def test_sweep_files(swept):
    folder, result, _, _ = swept
    assert sorted(p.name for p in folder.iterdir()) == sorted([*sweeps.FILES, ".tsjax"])  # .tsjax: made by tsjax
    rows = (folder / "sweep.csv").read_text().strip().splitlines()
    assert rows[0].startswith("setting,pi2.noise,pi2.n_rollouts,final_cost_mean,final_cost_min,final_cost_max,")
    assert len(rows) == 1 + 6
    data = json.loads((folder / "sweep.json").read_text())
    assert data["n_settings"] == 6 and data["n_runs"] == 12 and data["seeds"] == SEEDS
    assert len(data["rows"]) == 6
    for row, res in zip(data["rows"], result.results):
        finals = [s["final_cost"] for s in summary.per_seed(res)]
        assert row["final_costs"] == pytest.approx(finals)
        assert row["final_cost_mean"] == pytest.approx(np.mean(finals))
        assert row["final_cost_min"] <= row["final_cost_mean"] <= row["final_cost_max"]
        assert len(row["curve"]) == 4  # the mean learning curve over seeds
        assert row["curve"] == pytest.approx(np.mean(res.metrics["cost"], axis=0).tolist())
        assert row["n_failed"] == 0 and row["via_error_max"] > 0
    means = [r["final_cost_mean"] for r in data["rows"]]
    best = int(np.argmin(means))
    assert data["best"]["setting"] == best == result.best
    assert data["best"]["pi2.noise"] == data["rows"][best]["pi2.noise"]
    saved = yaml.safe_load((folder / "config.yaml").read_text())
    assert saved["sweep"]["grid"] == {"pi2.noise": [10, 30, 90], "pi2.n_rollouts": [4, 8]}
    assert saved["pi2"]["n_updates"] == 4 and saved["sim"]["backend"] == "kinematic"
    assert (folder / "sweep.png").stat().st_size > 1000


def test_chunked_equals_unchunked(swept):
    """max_batch=2 on a 5-run study: three chunks (the last padded) through one program."""
    _, result, _, _ = swept
    _, _, cfgs = sweeps.configs(NAO, sweeps.parse_grids(GRIDS), FAST)
    second_seed = config_lib.load_config(NAO, FAST + ["pi2.noise=10", "pi2.n_rollouts=4", "seed=1"])
    problems = sweeps.prepare([*cfgs[:4], second_seed])
    messages = []
    chunked = runner.run_many(problems, seeds=1, max_batch=2, progress=messages.append)
    assert any("in chunks of 2" in m for m in messages)
    expected = [(r, 0) for r in result.results[:4]] + [(result.results[0], 1)]  # (setting, seed index)
    for got, (want, seed) in zip(chunked, expected):
        w = want.policy["weights"][seed]
        np.testing.assert_allclose(got.policy["weights"][0], w, rtol=RTOL, atol=RTOL * np.abs(w).max())
        np.testing.assert_allclose(got.summary["final_cost"], summary.per_seed(want)[seed]["final_cost"], rtol=RTOL)


def test_sharded_sweep_equals_one_device(swept, sharded_run):
    proc, path = sharded_run
    output, _ = proc.communicate(timeout=300)
    assert proc.returncode == 0, output[-3000:]
    four = np.load(path)
    assert int(four["n_devices"]) == 4 and jax.device_count() == 1
    # Every placed array of the 4-device run was spread over all 4 devices (6 runs padded to 8).
    assert four["device_sets"].size > 0 and set(four["device_sets"].tolist()) == {4}
    one = [r for r, s in zip(swept[1].results, swept[1].settings) if s.values["pi2.n_rollouts"] == 8]
    final = np.array([[s["final_cost"] for s in summary.per_seed(r)] for r in one])
    weights = np.stack([r.policy["weights"] for r in one])
    assert four["final"].shape == final.shape == (3, 2)
    np.testing.assert_allclose(four["final"], final, rtol=RTOL)
    np.testing.assert_allclose(four["weights"], weights, rtol=RTOL, atol=RTOL * np.abs(weights).max())


# --------------------------------------------------------------------------------------------
# Bad input: exit code 2 (or ConfigError) naming the grid, before anything is written.

BAD_GRIDS = [
    (["pi2.nosie=1,2"], "--grid pi2.nosie: unknown key"),
    (["pi2.noise=loud,2"], "--grid pi2.noise: expected a number"),
    (["pi2.n_rollouts=1,4"], "--grid pi2.n_rollouts: expected an integer in [2, 1_000_000]"),
    (["dmp.n_steps=90,100"], "--grid dmp.n_steps: fixes shapes or code paths; only pi2.n_rollouts, dmp.forcing, "
                             "dmp.n_basis, pi2.method (pi2, pibb) and pi2.covariance may vary"),
    (["pi2.n_updates=4,8"], "--grid pi2.n_updates: fixes shapes or code paths"),
    (["pi2.method=pi2,cma_es"], "--grid pi2.method: fixes shapes or code paths"),  # evosax stays static
    (["pi2.noise"], "--grid 'pi2.noise': expected KEY=v1,v2"),
    (["pi2.noise="], "--grid pi2.noise: expected at least one value"),
    (["pi2.noise=1,,2"], "--grid pi2.noise: empty value"),
    (["pi2.noise=1,2,1"], "--grid pi2.noise: a value appears twice"),
    (["=1,2"], "expected a dotted key"),
    (["pi2.noise=1,2", "pi2.noise=3"], "--grid pi2.noise: given more than once"),
    (["pi2.noise=[1,2"], "--grid pi2.noise: value '[1,2' is not valid YAML"),
    ([], "tsjax sweep: at least one --grid KEY=v1,v2,... is required"),
]


def _sweep_error(capsys, grids, out, extra=()):
    """The one stderr line of a bad ``tsjax sweep`` (asserted: exit 2, one line)."""
    argv = ["sweep", NAO, *(a for g in grids for a in ("--grid", g)),
            *(a for s in (*FAST, *extra) for a in ("--set", s)), "--out", str(out)]
    try:
        code = cli.main(argv)
    except SystemExit as exit_:  # argparse's own usage errors
        code = exit_.code
    err = capsys.readouterr().err
    assert code == cli.EXIT_BAD_INPUT, err
    assert err.strip().splitlines() == [err.strip()]  # one line
    return err


@pytest.mark.parametrize("grids,message", BAD_GRIDS)
def test_bad_grid_is_refused_before_anything_is_written(tmp_path, capsys, grids, message):
    out = tmp_path / "sweep"
    assert message in _sweep_error(capsys, grids, out)
    assert not out.exists()


def test_bad_override_and_occupied_out(tmp_path, capsys):
    assert "pi2.temperature" in _sweep_error(capsys, ["pi2.noise=1,2"], tmp_path / "a", ["pi2.temperature=-1"])
    occupied = tmp_path / "b"
    occupied.mkdir()
    (occupied / "keep.txt").write_text("mine")
    assert "not empty" in _sweep_error(capsys, ["pi2.noise=1,2"], occupied)
    assert [p.name for p in occupied.iterdir()] == ["keep.txt"]


def test_a_key_that_changes_the_mjx_model_is_refused():
    with pytest.raises(ConfigError, match="--grid sim.solver_iterations: changes the MJX model"):
        sweeps.configs(NAO, sweeps.parse_grids(["sim.solver_iterations=1,2"]), ["sim.backend=mjx"])


def test_a_grid_value_is_checked_with_the_other_values():
    # pi2.n_reuse=5 is fine with 10 roll-outs, not with 4: the message names the grid value.
    with pytest.raises(ConfigError, match=r"--grid pi2.n_rollouts=4: pi2.n_reuse: expected an integer in \[0, "):
        sweeps.configs(NAO, sweeps.parse_grids(["pi2.n_rollouts=4,10"]), FAST + ["pi2.n_reuse=5"])


def test_traced_keys_are_sweepable_and_values_are_yaml():
    grids = sweeps.parse_grids(["task.start=[0.07, -0.8, 1.1],[0.0, -0.8, 1.1]", "seed=0,3",
                               "cost.via=1e9,1.0e+10", "pi2.schedule=constant"])
    assert grids[0].values == ([0.07, -0.8, 1.1], [0.0, -0.8, 1.1])
    assert grids[2].values == (1e9, 1.0e10)  # YAML 1.2 numbers, as in files and --set
    base, settings, cfgs = sweeps.configs(NAO, grids, FAST)
    assert len(settings) == len(cfgs) == 8
    assert {c.seed for c in cfgs} == {0, 3} and {c.cost.via for c in cfgs} == {1e9, 1e10}
    assert all(c.pi2.schedule == "constant" for c in cfgs) and base.pi2.schedule == "exponential"


def test_search_settings_share_one_scorer():
    """PI² (with projection) and PI^BB score their final policies with one compiled scorer, and
    the score equals a noise-free evaluation under the run's own, full spec."""
    scorer = programs.scorer()
    before = scorer._cache_size()
    for extra in ([], ["pi2.method=pibb"]):
        cfg = config_lib.load_config(NAO, FAST + ["pi2.n_rollouts=8", "pi2.noise=30"] + extra)
        problem = problem_lib.prepare(cfg)
        result = runner.run(cfg, problem=problem)
        components, _, _ = jax.jit(learner.evaluate_mean, static_argnums=0)(
            problem.spec, problem.hyper, None, problem.basis, result.state.pi2.mean[0])
        assert result.summary["final_cost"] == pytest.approx(float(np.sum(components)), rel=1e-6)
    assert scorer._cache_size() - before <= 1


LAPACK_SWEEP = textwrap.dedent("""
    import sys
    import numpy as np
    from twospace_jax import summary, sweeps
    result = sweeps.run(sys.argv[1], sweeps.parse_grids(["pi2.covariance=fixed,adapt"]),
                       ["sim.backend=kinematic", "pi2.n_updates=4", "twospace.n_phases=2", "twospace.n_elites=4",
                        "pi2.covariance_min=0.1", "pi2.covariance_max=1"],
                       seeds=2)
    np.save(sys.argv[2], np.array([[s["final_cost"] for s in summary.per_seed(r)] for r in result.results]))
""")


def test_lapack_calls_on_several_cpu_devices_with_two_runs_each(tmp_path):
    """PI²-CMA's eigh and the refit's least squares on 2 CPU devices holding 2 runs each: batched,
    jaxlib's LAPACK kernels hung there (sharding.one_by_one runs them one problem at a time); the
    result is the one-device run's. PI²-CMA on its bounded rule: the published, unbounded one grows the
    two programs' float32 rounding to 3e-4 of a cost in these updates (measured, issue 24)."""
    out = tmp_path / "final.npy"
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2", JAX_PLATFORMS="cpu")
    done = subprocess.run([sys.executable, "-c", LAPACK_SWEEP, NAO, str(out)], env=env, cwd=ROOT,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    one = sweeps.run(NAO, sweeps.parse_grids(["pi2.covariance=fixed,adapt"]),
                    ["sim.backend=kinematic", "pi2.n_updates=4", "twospace.n_phases=2", "twospace.n_elites=4",
                        "pi2.covariance_min=0.1", "pi2.covariance_max=1"], seeds=2)
    expected = np.array([[s["final_cost"] for s in summary.per_seed(r)] for r in one.results])
    np.testing.assert_allclose(np.load(out), expected, rtol=RTOL)
