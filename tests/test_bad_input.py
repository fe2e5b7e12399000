"""Values that cannot work are refused before anything is written (exit 2, one line naming the key or
file): numbers out of their ranges, YAML duplicates, seeds beyond int32, bad demonstrations, shapes
that cannot fit in memory. Also what is accepted: YAML 1.2 numbers, time-scaled short demos."""

import dataclasses
import json
import shutil
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from badinput import call, refused
from conftest import CONFIGS, ROOT, nao_config

from twospace_jax import batch
from twospace_jax import config as config_lib
from twospace_jax import demonstration as demo_lib
from twospace_jax import dmp as dmp_lib
from twospace_jax import footprint, layout
from twospace_jax import problem as problem_lib
from twospace_jax import programs
from twospace_jax import summary as summary_lib
from twospace_jax import sweeps

NAO = CONFIGS / "nao.yaml"
KIN = ["--set", "sim.backend=kinematic", "--set", "pi2.n_updates=4"]


def _run(tmp_path, *args):
    return ["run", NAO, *KIN, *args, "--out", tmp_path / "run"]


def _sets(*assignments):
    return [a for text in assignments for a in ("--set", text)]


# --------------------------------------------------------------------------------------------
# Every numeric key: inf, nan and beyond its range are refused, naming the key and the range.

FLOAT_KEYS = ["dmp.dt", "dmp.alpha_x", "dmp.alpha_s", "dmp.alpha_h", "dmp.width_scale", "dmp.ridge",
              "cost.acc", "cost.force", "cost.via", "cost.terminal", "cost.control", "pi2.noise",
              "pi2.noise_min", "pi2.decay", "pi2.temperature", "pi2.step_size", "twospace.width_min",
              "twospace.tolerance", "sim.kp", "sim.kd"]
BEYOND = {key: f"{config_lib.RANGES[key].high * 10:g}" for key in FLOAT_KEYS}
BEYOND.update({"pi2.step_size": "1e30", "dmp.dt": "1e-5"})  # the step size; dt below its range
INT_CASES = [("seed", "-1"), ("seed", str(2**31)), ("seed", str(2**40)), ("seed", str(2**70)),
             ("sim.n_substeps", "0"), ("sim.n_substeps", "100000"), ("sim.solver_iterations", "0"),
             ("dmp.n_basis", "0"), ("dmp.n_basis", "100000"), ("dmp.n_steps", "1"),
             ("dmp.n_steps", "10000000"), ("dmp.n_substeps", "0"), ("pi2.n_rollouts", "1"),
             ("pi2.n_rollouts", "10000000"), ("pi2.n_updates", "0"), ("pi2.n_reuse", "-1"),
             ("twospace.n_phases", "0"), ("twospace.n_updates", "0"), ("twospace.n_elites", "0"),
             ("twospace.em_iters", "0")]


@pytest.mark.parametrize("key", FLOAT_KEYS)
def test_infinite_value_is_refused(tmp_path, capsys, key):
    line = refused(capsys, _run(tmp_path, "--set", f"{key}=.inf"), f"{key}: expected a finite number in",
                   root=tmp_path)
    assert config_lib.RANGES[key].text() in line


@pytest.mark.parametrize("key", ["dmp.dt", "cost.via", "pi2.noise", "pi2.temperature", "pi2.step_size",
                                 "twospace.tolerance", "sim.kp"])
def test_nan_is_refused(tmp_path, capsys, key):
    refused(capsys, _run(tmp_path, "--set", f"{key}=.nan"), f"{key}: expected a finite number", root=tmp_path)


@pytest.mark.parametrize("key", FLOAT_KEYS)
def test_value_beyond_its_range_is_refused(tmp_path, capsys, key):
    line = refused(capsys, _run(tmp_path, "--set", f"{key}={BEYOND[key]}"), f"{key}: expected", root=tmp_path)
    assert config_lib.RANGES[key].text() in line


@pytest.mark.parametrize(("key", "value"), INT_CASES, ids=[f"{k}={v}" for k, v in INT_CASES])
def test_integer_beyond_its_range_is_refused(tmp_path, capsys, key, value):
    refused(capsys, _run(tmp_path, "--set", f"{key}={value}"),
            f"{key}: expected an integer in {config_lib.RANGES[key].text()}, got {value}", root=tmp_path)


def test_step_size_message_is_the_documented_one(tmp_path, capsys):
    refused(capsys, _run(tmp_path, "--set", "pi2.step_size=1e30"),
            "pi2.step_size: expected a finite number in (0, 10], got 1e+30", root=tmp_path)


CROSS = {
    "n_basis_above_n_steps": (["dmp.n_steps=20", "task.via.time=0.5", "demo.kind=minimum_jerk", "dmp.n_basis=21"],
                              "dmp.n_basis: expected at most dmp.n_steps = 20"),
    "unstable_euler": (["dmp.alpha_x=199"], "dmp.alpha_x: expected less than 1.657 x dmp.n_steps x dmp.n_substeps"),
    "unstable_euler_short": (["dmp.n_steps=10", "dmp.dt=0.5", "dmp.n_basis=5", "demo.kind=minimum_jerk"],
                             "dmp.alpha_x: expected less than 1.657 x dmp.n_steps x dmp.n_substeps = 16.57"),
    "elites_beyond_buffer": (["twospace.n_phases=2", "twospace.n_elites=100000"],
                             "twospace.n_elites: expected at most 22"),
    "reuse_not_below_rollouts": (["pi2.n_reuse=10"], "pi2.n_reuse: expected an integer in [0, pi2.n_rollouts"),
    "one_gain_infinite_in_a_list": (["sim.kp=[100, .inf, 100, 100, 100]"], "sim.kp: expected a finite number"),
    "via_time_infinite": (["task.via.time=.inf"], "task.via.time: expected a time in (0, T = 5] s"),
    "via_point_nan": (["task.via.point=[.nan, 0.15, 1.04]"], "task.via.point: expected RShoulderRoll within"),
}


@pytest.mark.parametrize("case", CROSS)
def test_value_that_cannot_work_with_another_is_refused(tmp_path, capsys, case):
    sets, message = CROSS[case]
    refused(capsys, _run(tmp_path, *_sets(*sets)), message, root=tmp_path)


@pytest.fixture(scope="module")
def shipped():
    """The shipped NAO problem (kinematic, 4 updates)."""
    return problem_lib.prepare(nao_config("pi2.n_updates=4"))


def test_alpha_x_that_is_refused_really_diverges(shipped):
    """The Euler bound is real: the imitated policy stays bounded just below it and explodes beyond."""
    def peak(alpha_x):
        spec = dataclasses.replace(shipped.spec.task.dmp, alpha_x=alpha_x)  # the unchecked library
        x = dmp_lib.rollout(spec, shipped.basis, shipped.weights, shipped.demo[0], shipped.demo[-1]).x
        return float(np.nanmax(np.abs(np.where(np.isfinite(x), x, np.inf))))

    config_lib.DMPConfig(alpha_x=165.0).validate()  # allowed
    assert peak(165.0) < 100 and peak(199.0) > 1e6


# --------------------------------------------------------------------------------------------
# YAML: 1.2 numbers are numbers everywhere; a key twice is an error naming it and its line.

NUMBERS = {"cost.via=1e10": ("cost", "via", 1e10), "dmp.ridge=1e-8": ("dmp", "ridge", 1e-8),
           "cost.acc=.5e3": ("cost", "acc", 500.0), "pi2.noise=2E1": ("pi2", "noise", 20.0),
           "twospace.tolerance=5e-2": ("twospace", "tolerance", 0.05)}


@pytest.mark.parametrize("text", NUMBERS)
def test_yaml_1_2_number_in_set_reaches_the_config(text):
    section, key, value = NUMBERS[text]
    assert getattr(getattr(nao_config(text), section), key) == value


def test_yaml_1_2_numbers_in_a_file_and_a_grid(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text(NAO.read_text().replace("acc: 1.0e+3", "acc: 1e3").replace("via: 1.0e+10", "via: 1e10")
                    + "  step_size: -1e-1\n")
    with pytest.raises(config_lib.ConfigError, match=r"pi2.step_size: expected a finite number in \(0, 10\]"):
        config_lib.load_config(path)  # -1e-1 is read as the number -0.1, so the range refuses it
    path.write_text(path.read_text().replace("step_size: -1e-1", "step_size: 5e-1"))
    cfg = config_lib.load_config(path)
    assert (cfg.cost.acc, cfg.cost.via, cfg.pi2.step_size) == (1e3, 1e10, 0.5)
    assert sweeps.parse_grid("pi2.noise=1e1,-1e3,2.5").values == (10.0, -1000.0, 2.5)
    assert config_lib.parse_value("on") is True and config_lib.parse_value("12") == 12  # as before


DUPLICATES = {"top_level": ("pi2:\n  noise: 5\n", "key 'pi2' appears twice"),
              "nested": ("  noise: 5\n", "key 'noise' appears twice")}


@pytest.mark.parametrize("case", DUPLICATES)
def test_duplicate_key_in_a_file_is_refused_with_its_line(tmp_path, capsys, case):
    extra, message = DUPLICATES[case]
    path = tmp_path / "dup.yaml"
    text = NAO.read_text() + extra
    path.write_text(text)
    line = refused(capsys, ["run", path, *KIN, "--out", tmp_path / "run"], message, root=tmp_path)
    assert str(path) in line and f"and {len(NAO.read_text().splitlines()) + 1})" in line  # the second one's line


def test_duplicate_key_in_a_set_value_is_refused(tmp_path, capsys):
    refused(capsys, _run(tmp_path, "--set", "task.via={point: [0, 0, 1], point: [0, 0, 1]}"),
            "key 'point' appears twice", root=tmp_path)


def test_duplicate_key_in_a_grid_value_is_refused(tmp_path, capsys):
    refused(capsys, ["sweep", NAO, *KIN, "--grid", "task.via={time: 1, time: 2},{time: 2}",
                     "--out", tmp_path / "s"], "key 'time' appears twice", root=tmp_path)


# --------------------------------------------------------------------------------------------
# Seeds: each integer seed gives its own run or is refused; small seeds keep their keys.


def test_seed_keys_are_unchanged_for_small_seeds():
    for seed in (0, 1, 7, 2**31 - 3):
        got = jax.random.key_data(batch.seed_keys(seed, 3))
        want = jax.random.key_data(jax.vmap(jax.random.key)(jnp.arange(seed, seed + 3)))
        np.testing.assert_array_equal(got, want)
    assert len({tuple(np.asarray(k).tolist()) for k in jax.random.key_data(batch.seed_keys(2**31 - 3, 3))}) == 3


SEEDS = {"top_seed_plus_two": (["seed=2147483647"], ["--seeds", "2"], "--seeds: seed + N - 1 = 2147483648"),
         "many_seeds_near_top": (["seed=2147483000"], ["--seeds", "1000"], "must stay below 2^31")}


@pytest.mark.parametrize("case", SEEDS)
def test_seeds_beyond_int32_are_refused(tmp_path, capsys, case):
    sets, flags, message = SEEDS[case]
    refused(capsys, _run(tmp_path, *_sets(*sets), *flags), message, root=tmp_path)


def test_seed_keys_refuse_what_would_wrap():
    with pytest.raises(config_lib.ConfigError, match="seed"):
        batch.seed_keys(2**31 - 1, 2)


# --------------------------------------------------------------------------------------------
# Demonstrations: outside the joint ranges refused; short ones time-scaled and said so.


def _demo(tmp_path, t, x, name="demo.csv"):
    path = tmp_path / name
    np.savetxt(path, np.column_stack([t, x]), delimiter=",", header="t,a,b,c")
    return path


def _shipped():
    return demo_lib._read_csv(demo_lib.PACKAGE_DATA / "nao_demo.csv")


RANGE_CASES = {"far_below": (0, -5.0, "RShoulderRoll = -5"), "just_above": (2, 1.6, "RElbowRoll = 1.6"),
               "one_row_mid": (1, 9.0, "RElbowYaw = 9")}


@pytest.mark.parametrize("case", RANGE_CASES)
def test_demo_outside_the_joint_ranges_is_refused(tmp_path, capsys, case):
    joint, value, message = RANGE_CASES[case]
    data = _shipped()
    data[40, joint + 1] = value
    path = _demo(tmp_path, data[:, 0], data[:, 1:])
    line = refused(capsys, _run(tmp_path, "--set", f"demo.file={path}"), message, root=tmp_path)
    assert str(path) in line and "row 41" in line and "outside its range" in line


def test_shipped_demos_are_not_time_scaled(shipped):
    data = _shipped()
    assert shipped.demo_time_scale == 1.0 and problem_lib.demo_note(shipped) is None
    np.testing.assert_array_equal(shipped.demo, demo_lib.on_grid(data[:, 0], data[:, 1:], 5.0, 100))
    scara = demo_lib._read_csv(demo_lib.PACKAGE_DATA / "scara_demo.csv")
    assert demo_lib.fit_duration(scara[:, 0], 5.0, 0.05)[1] == 1.0


def test_short_demo_is_time_scaled_and_said_and_seeds_keep_their_values(tmp_path, capsys):
    data = _shipped()[:30]  # 1.45 s of a 5 s movement
    path = _demo(tmp_path, data[:, 0], data[:, 1:])
    problem = problem_lib.prepare(nao_config("pi2.n_updates=4", f"demo.file={path}"))
    assert problem.demo_time_scale == pytest.approx(5.0 / 1.45)
    np.testing.assert_allclose(problem.demo[-1], data[-1, 1:])  # its last sample now lands at T
    np.testing.assert_allclose(problem.demo[0], data[0, 1:])
    code, _, err = call(capsys, _run(tmp_path, "--set", f"demo.file={path}", "--set", "pi2.n_updates=2",
                                     "--seeds", "2"))
    assert code == 0
    assert "the 1.45 s demonstration is time-scaled x3.448" in err
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["demo_time_scale"] == pytest.approx(5.0 / 1.45)
    # With --seeds N the top level keeps every per-seed value, as lists over the seeds.
    seeds = summary["seeds"]
    for key in ("via_error", "terminal_error", "terminal_velocity", "phase_costs", "refits_accepted"):
        assert summary[key] == [s[key] for s in seeds], key
    assert summary["status"] == "ok" and [s["status"] for s in seeds] == ["ok", "ok"]
    assert summary["final_cost_stats"]["min"] == min(s["final_cost"] for s in seeds)


def _named_demo(tmp_path, header: str, t, x):
    path = tmp_path / "named.csv"
    np.savetxt(path, np.column_stack([t, x]), delimiter=",", header=header, comments="")
    return path


def test_demo_header_naming_none_of_the_joints_is_refused(tmp_path, capsys):
    """N26: a header of other names would have fallen back to column order in silence."""
    data = _shipped()
    path = _named_demo(tmp_path, "time,shoulder,elbow_yaw,elbow_roll", data[:, 0], data[:, 1:])
    line = refused(capsys, _run(tmp_path, "--set", f"demo.file={path}"), f"{path}: the header ", root=tmp_path)
    assert "names none of task.joints ['RShoulderRoll', 'RElbowYaw', 'RElbowRoll']" in line
    assert "remove the header line" in line


def test_demo_time_in_milliseconds_is_refused(tmp_path, capsys):
    """N26: 4950 'seconds' for a 5 s movement is a recording in milliseconds, not one to compress x0.001."""
    data = _shipped()
    path = _named_demo(tmp_path, "t,RShoulderRoll,RElbowYaw,RElbowRoll", data[:, 0] * 1000, data[:, 1:])
    line = refused(capsys, _run(tmp_path, "--set", f"demo.file={path}"), f"{path}: the time column ends at 4950",
                   root=tmp_path)
    assert "is it in milliseconds?" in line and "(a 4.95 s demonstration)" in line


def test_demo_ending_within_a_step_of_t_is_not_scaled():
    t = np.arange(100) * 0.05  # ends 0.05 s before T: one of its samples, as the shipped demos
    assert demo_lib.fit_duration(t, 5.0, 0.05)[1] == 1.0
    assert demo_lib.fit_duration(t[:97], 5.0, 0.05)[1] == pytest.approx(5.0 / 4.8)


# --------------------------------------------------------------------------------------------
# Memory: estimated before anything is created; refused with the estimate (and a --max-batch).

MEMORY = {
    "rollouts_x_steps": (["pi2.n_rollouts=1000000", "dmp.n_steps=1000000", "demo.kind=minimum_jerk"],
                         [], "pi2.n_rollouts x dmp.n_steps"),
    "mjx_rollouts_x_steps": (["sim.backend=mjx", "pi2.n_rollouts=1000000", "dmp.n_steps=1000000",
                              "demo.kind=minimum_jerk"], [], "one run needs about"),
    "elites_x_steps": (["twospace.n_phases=2", "pi2.n_updates=2000000", "pi2.n_rollouts=1000",
                        "twospace.n_elites=1000000", "dmp.n_steps=100000", "demo.kind=minimum_jerk"], [],
                       "twospace.n_elites x dmp.n_steps"),
    "host_metrics_of_seeds": (["pi2.n_updates=10000000"], ["--seeds", "1000000"], "of host memory"),
    "million_seeds": (["pi2.n_updates=100000"], ["--seeds", "1000000"], "--seeds: 1000000 runs"),
}


@pytest.mark.parametrize("case", MEMORY)
def test_program_that_cannot_fit_is_refused_with_its_estimate(tmp_path, capsys, case):
    sets, flags, message = MEMORY[case]
    line = refused(capsys, _run(tmp_path, *_sets(*sets), *flags), message, root=tmp_path)
    assert " GB " in line and "available" in line


def test_sweep_that_cannot_fit_is_refused_before_its_folder_exists(tmp_path, capsys):
    refused(capsys, ["sweep", NAO, *KIN, "--set", "pi2.n_updates=100000", "--grid", "pi2.noise=5,1e1",
                     "--seeds", "1000000", "--quiet", "--out", tmp_path / "s"], "--seeds: 2000000 runs", root=tmp_path)


@pytest.fixture(scope="module")
def too_many_seeds():
    """A seed count whose batch cannot fit on this machine's device but whose metrics fit the host."""
    cfg = nao_config("pi2.n_updates=4")
    per_run = footprint.estimate(cfg).device
    return cfg, int(2 * footprint.device_available() / per_run) + 1


@pytest.mark.parametrize("max_batch", [None, "all"])
def test_batch_that_cannot_fit_suggests_a_max_batch_that_does(tmp_path, capsys, monkeypatch, too_many_seeds,
                                                             max_batch):
    cfg, seeds = too_many_seeds
    # The free memory as it is now, for both checks: other processes (the suite's other worker)
    # change it between two readings, and the suggestion only has to fit the memory it was made for.
    device, host = footprint.device_available(), footprint.host_available()
    monkeypatch.setattr(footprint, "device_available", lambda: device)
    monkeypatch.setattr(footprint, "host_available", lambda: host)
    flags = ["--seeds", seeds] + (["--max-batch", seeds] if max_batch else [])
    line = refused(capsys, _run(tmp_path, *flags), "--max-batch: ", root=tmp_path)
    fits = int(line.split("use --max-batch ")[1].split()[0])
    assert 1 <= fits < seeds
    footprint.check_batch([cfg], seeds, fits)  # the suggestion passes the same check


@pytest.fixture(scope="module")
def measured(shipped):
    """XLA's own memory analysis of the compiled two-space iteration for small kinematic shapes."""
    out = []
    for overrides in ((), ("pi2.n_rollouts=40", "dmp.n_steps=200", "task.via.time=5", "twospace.n_phases=2",
                           "twospace.n_elites=8")):
        p = problem_lib.prepare(nao_config("pi2.n_updates=4", *overrides)) if overrides else shipped
        cfg = p.config
        state = programs.initial_state(p, batch.seed_keys(0, 1))
        compiled = programs.batched_iteration(p.spec, p.refit, layout.plan(cfg).length).lower(
            batch.stack(p.hyper, 1), p.model, state, jnp.asarray(True)).compile()
        m = compiled.memory_analysis()
        out.append((cfg, m.temp_size_in_bytes + m.argument_size_in_bytes + m.output_size_in_bytes))
    return out


@pytest.mark.parametrize("shape", [0, 1], ids=["default", "rollouts_steps_refit"])
def test_estimate_is_within_a_factor_two_of_xla(measured, shape):
    cfg, xla = measured[shape]
    assert 0.5 < footprint.estimate(cfg).device / xla < 2.0, (footprint.estimate(cfg).device, xla)


# --------------------------------------------------------------------------------------------
# The range table of docs/configuration.md is the code's.


def test_configuration_reference_lists_every_range():
    reference = (ROOT / "docs" / "configuration.md").read_text()
    for key, rng in config_lib.RANGES.items():
        assert f"| `{key}` | {rng.text()} |" in reference, key


# --------------------------------------------------------------------------------------------
# A run's status: what the exit code 3 and its one line are made of (the real divergence of an
# MJX run is tests/test_task_mjx.py::test_diverging_simulation_is_counted_and_the_run_fails).


STATUS = {"ok": ([0.1, 0.2], 5.0, 3, "ok"), "failed_last_update": ([0.1, 0.2], 5.0, 10, "all_failed"),
          "policy_not_finite": ([0.1, np.nan], 5.0, 0, "diverged"),
          "cost_not_finite": ([0.1, 0.2], np.inf, 0, "diverged")}


@pytest.mark.parametrize("case", STATUS)
def test_status_of_a_seed(case):
    weights, cost, failed, status = STATUS[case]
    assert summary_lib._status(np.array(weights), cost, failed, 10) == status


def test_status_line_names_what_failed_and_the_key_to_change(shipped):
    seeds = [{"status": "ok"}, {"status": "diverged"}, {"status": "all_failed"}]
    summary = {"status": summary_lib.overall_status(seeds), "seeds": seeds}
    assert summary["status"] == "diverged"
    assert "in 1/3 seed(s); lower pi2.step_size or pi2.noise" in summary_lib.status_line(shipped.config, summary)
    kinematic = summary_lib.status_line(shipped.config, {"status": "all_failed"})
    assert "every roll-out of the last update failed in 1/1" in kinematic and "pi2.noise" in kinematic
    assert summary_lib.status_line(shipped.config, {"status": "ok"}) is None


# --------------------------------------------------------------------------------------------
# Validation before writing, at every stage of run, sweep, eval and resume (issue 33): a refused
# config leaves no new folder and no new file. The two inputs: init's file and the robot's file.

PEERS = CONFIGS / "peers"
NOT_XML = "<mujoco><worldbody><body name='a'>\n"  # a file that exists, but not an MJCF model
NOT_NPZ = b"PK\x03\x04 not a zip archive"


@pytest.fixture(scope="module")
def peers_run(tmp_path_factory):
    """A finished tiny run of via.yaml (init: reference_start.npz, its own robot file)."""
    out = tmp_path_factory.mktemp("peers") / "run"
    code, _, err = call(_NoCapture(), ["run", PEERS / "via.yaml", "--set", "pi2.n_updates=3", "--quiet", "--out", out])
    assert code == 0, err
    return out


class _NoCapture:
    """capsys for a module-scoped fixture: ``call`` reads nothing back."""

    @staticmethod
    def readouterr():
        return type("Captured", (), {"out": "", "err": ""})()


def _peers(tmp_path, broken: str):
    """via.yaml and its files copied into ``tmp_path/src``, with ``broken`` (init or robot) made invalid."""
    src = tmp_path / "src"
    shutil.copytree(PEERS, src)
    if broken == "init":
        (src / "reference_start.npz").write_bytes(NOT_NPZ)
    else:
        (src / "point_mass.xml").write_text(NOT_XML)
    return src / "via.yaml"


BROKEN = {"init": "reference_start.npz", "robot": "point_mass.xml"}


@pytest.mark.parametrize("broken", BROKEN)
@pytest.mark.parametrize("command", ["run", "sweep"])
def test_a_new_run_or_sweep_with_a_bad_file_writes_nothing(tmp_path, capsys, monkeypatch, command, broken):
    config = _peers(tmp_path, broken)
    monkeypatch.chdir(tmp_path)  # a default folder too (runs/...) would be made here
    grid = ["--grid", "pi2.noise=5,10"] if command == "sweep" else []
    for out in (["--out", tmp_path / "out" / "run"], []):
        refused(capsys, [command, config, *grid, "--set", "pi2.n_updates=3", *out], BROKEN[broken], root=tmp_path)


def _in_run(run: Path, broken: str) -> None:
    if broken == "init":
        (run / "start" / "reference_start.npz").write_bytes(NOT_NPZ)
    else:
        (run / "robot" / "point_mass.xml").write_text(NOT_XML)


@pytest.mark.parametrize("broken", BROKEN)
def test_eval_of_a_run_whose_file_is_bad_writes_nothing(peers_run, tmp_path, capsys, broken):
    run = tmp_path / "run"
    shutil.copytree(peers_run, run)
    _in_run(run, broken)
    for out in (["--out", tmp_path / "eval"], []):  # the default folder is made beside the run
        refused(capsys, ["eval", run, "--set", "task.goal=[0.9,1.1]", *out], BROKEN[broken], root=tmp_path)


@pytest.mark.parametrize("broken", BROKEN)
def test_resume_of_a_run_whose_file_is_bad_writes_nothing(peers_run, tmp_path, capsys, broken):
    run = tmp_path / "run"
    shutil.copytree(peers_run, run)
    for name in ("policy.npz", "summary.json"):  # unfinished: a resume would run
        (run / name).unlink()
    _in_run(run, broken)
    for argv in (["resume", run], ["run", "--resume", run]):
        refused(capsys, argv, BROKEN[broken], root=tmp_path)
