"""The command line: a real run writes its directory; every bad input exits 2 with one clear line."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import CONFIGS

from twospace_jax import cli

NAO = str(CONFIGS / "nao.yaml")
FAST = ["--set", "sim.backend=kinematic", "--set", "pi2.n_updates=4", "--quiet"]


def run_cli(capsys, *argv):
    code = cli.main(list(argv))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@pytest.mark.smoke
def test_run_writes_the_run_directory(tmp_path, capsys):
    out = tmp_path / "run"
    code, stdout, _ = run_cli(capsys, "run", NAO, *FAST, "--out", str(out), "--json")
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    assert json.loads(stdout)["final_cost"] == summary["final_cost"]
    for key in ("final_cost", "best_cost", "cost_components", "via_error", "terminal_error",
                "terminal_velocity", "lfd_rmse", "method", "n_updates", "n_phases", "n_rollouts_total",
                "compile_time_s", "wall_time_s", "device", "versions", "seed"):
        assert key in summary, key
    assert summary["n_updates"] == 4 and summary["method"] == "iLWR-PI²"
    assert set(summary["cost_components"]) == {"acc", "force", "via", "terminal", "control"}
    lines = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert [line["update"] for line in lines] == [0, 1, 2, 3]
    assert {"phase", "cost", "cost_via", "best_cost", "sigma", "n_failed", "wall_time"} <= set(lines[0])
    resolved = yaml.safe_load((out / "config.yaml").read_text())
    assert resolved["pi2"]["n_updates"] == 4 and resolved["sim"]["backend"] == "kinematic"
    traj = np.load(out / "trajectories.npz")
    assert traj["final"].shape == (1, 101, 3) and traj["demo"].shape == (101, 3)  # final: per seed
    assert np.load(out / "policy.npz")["weights"].shape == (1, 3, 20)
    assert np.load(out / "basis.npz")["phase0_centres"].shape == (1, 3, 10)


def test_resolved_config_reruns_identically(tmp_path, capsys):
    first, second = tmp_path / "a", tmp_path / "b"
    assert run_cli(capsys, "run", NAO, *FAST, "--out", str(first))[0] == 0
    assert run_cli(capsys, "run", str(first / "config.yaml"), "--quiet", "--out", str(second))[0] == 0
    a = json.loads((first / "summary.json").read_text())
    b = json.loads((second / "summary.json").read_text())
    assert a["final_cost"] == b["final_cost"]


def test_console_script_exit_code_and_single_line(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "twospace_jax.cli", "run", NAO, "--set", "pi2.n_rollouts=1",
                           "--out", str(tmp_path / "x")], capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [proc.stderr.strip()]
    assert "pi2.n_rollouts" in proc.stderr
    assert not (tmp_path / "x").exists()


BAD_OVERRIDES = [
    (["dmp.n_basis=0"], "dmp.n_basis"),
    (["pi2.n_rollouts=1"], "pi2.n_rollouts"),
    (["pi2.noise=-1"], "pi2.noise"),
    (["pi2.noise=loud"], "pi2.noise: expected a number"),
    (["pi2.n_updates=2.5"], "pi2.n_updates: expected an integer"),
    (["pi2.method=cma"], "pi2.method"),
    (["pi2.projection=3"], "pi2.projection: expected true or false"),
    (["task.via.time=0"], "task.via.time"),
    (["task.via.time=5.01"], "task.via.time"),
    (["task.start=[0.0, 0.1]"], "task.start: expected 3 values"),
    (["task.goal=[0, 0, 0, 0]"], "task.goal: expected 3 values"),
    (["task.via.point=[0.03, 0.15]"], "task.via.point: expected 3 values"),
    (["task.start=[0.5, -0.8, 1.1]"], "task.start: expected RShoulderRoll within its range"),
    (["task.goal=[-0.15, 0.70, 1.6]"], "task.goal: expected RElbowRoll within its range"),
    (["task.via.point=[0.03, 2.5, 1.0]"], "task.via.point: expected RElbowYaw within its range"),
    (["task.joints=[RShoulderRoll, RElbowYaw, Nose]"], "task.joints"),
    (["robot=r2d2"], "robot"),
    (["pi2.nosie=0.2"], "pi2.nosie: unknown key"),
    (["pii.noise=0.2"], "pii: unknown key"),
    (["sim.backend=bullet"], "sim.backend"),
    (["pi2.n_reuse=10"], "pi2.n_reuse"),
    (["pi2.decay=1.5"], "pi2.decay"),
    (["demo.file=missing.csv"], "missing.csv not found"),
    (["pi2.noise"], "expected KEY=VALUE"),
    (["=3"], "expected a dotted key"),
    (["pi2=3"], "pi2: expected a mapping"),
]


@pytest.mark.parametrize("overrides,message", BAD_OVERRIDES, ids=[o[0][0] for o in BAD_OVERRIDES])
def test_bad_config_values_exit_2_naming_the_key(tmp_path, capsys, overrides, message):
    out = tmp_path / "out"
    sets = [x for o in overrides for x in ("--set", o)]
    code, stdout, stderr = run_cli(capsys, "run", NAO, *sets, "--out", str(out))
    assert code == 2
    assert message in stderr
    assert len(stderr.strip().splitlines()) == 1
    assert not out.exists() and list(tmp_path.iterdir()) == []


def _write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_config_file_errors(tmp_path, capsys):
    cases = {
        "missing.yaml": (None, "config file not found"),
        "broken.yaml": ("pi2: [noise: 1\n", "not valid YAML"),
        "list.yaml": ("- 1\n- 2\n", "expected a mapping"),
        "typo.yaml": (Path(NAO).read_text().replace("n_rollouts:", "n_rolouts:"), "pi2.n_rolouts: unknown key"),
    }
    for name, (text, message) in cases.items():
        path = tmp_path / name if text is None else _write(tmp_path, name, text)
        code, _, stderr = run_cli(capsys, "run", str(path), "--out", str(tmp_path / "out"))
        assert code == 2, name
        assert message in stderr, (name, stderr)
        assert not (tmp_path / "out").exists()


def _demo_config(tmp_path, demo_text=None, demo_bytes=None, suffix=".csv"):
    demo = tmp_path / f"demo{suffix}"
    if demo_text is not None:
        demo.write_text(demo_text)
    if demo_bytes is not None:
        demo.write_bytes(demo_bytes)
    raw = yaml.safe_load(Path(NAO).read_text())
    raw["demo"] = {"kind": "file", "file": demo.name}
    return _write(tmp_path, "cfg.yaml", yaml.safe_dump(raw))


def _demo_rows(n=100, joints=3, t_step=0.05):
    t = np.arange(n) * t_step
    x = np.linspace([0.0705, -0.8054, 1.1137][:joints], [-0.15, 0.70, 1.46][:joints], n)
    return np.column_stack([t, x])


def _csv(rows):
    return "\n".join(",".join(f"{v:.6f}" for v in row) for row in rows) + "\n"


def test_demo_file_errors(tmp_path, capsys):
    rows = _demo_rows()
    nonmono = rows.copy()
    nonmono[10, 0] = nonmono[9, 0]
    with_nan = _csv(rows).replace(_csv(rows[20:21]).strip(), "1.0,nan,0.1,1.2")
    cases = [
        ("", "no data rows"),
        ("t,a,b,c\n", "no data rows"),
        ("t,a,b,c\n0,1,2,x\n", "line 2 is not numeric"),
        (_csv(nonmono), "must increase strictly"),
        (with_nan, "non-finite value in row 21"),
        (_csv(_demo_rows(joints=2)), "expected 4 columns"),
        (_csv(rows[:10]), "need at least 20"),
    ]
    for text, message in cases:
        cfg = _demo_config(tmp_path, text)
        code, _, stderr = run_cli(capsys, "run", str(cfg), "--out", str(tmp_path / "out"))
        assert code == 2, text[:40]
        assert message in stderr, (message, stderr)
        assert "demo.csv" in stderr
        assert not (tmp_path / "out").exists()


def test_user_demo_npy_is_accepted(tmp_path, capsys):
    path = tmp_path / "demo.npy"
    np.save(path, _demo_rows())
    cfg = _demo_config(tmp_path, suffix=".npy")
    code, _, stderr = run_cli(capsys, "run", str(cfg), *FAST, "--out", str(tmp_path / "out"))
    assert code == 0, stderr
    np.save(path, np.array(["a", "b"]))
    code, _, stderr = run_cli(capsys, "run", str(cfg), *FAST, "--out", str(tmp_path / "out2"))
    assert code == 2 and "expected a numeric array" in stderr


def test_existing_output_directory_is_refused_unless_overwrite(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / ".tsjax").write_text("made by tsjax\n")  # --overwrite replaces only a folder tsjax made
    (out / "keep.txt").write_text("precious")
    code, _, stderr = run_cli(capsys, "run", NAO, *FAST, "--out", str(out))
    assert code == 2 and "--overwrite" in stderr
    assert (out / "keep.txt").read_text() == "precious"
    code, _, _ = run_cli(capsys, "run", NAO, *FAST, "--out", str(out), "--overwrite")
    assert code == 0 and (out / "summary.json").exists() and not (out / "keep.txt").exists()


def test_unwritable_output_directory_is_refused(capsys):
    code, _, stderr = run_cli(capsys, "run", NAO, *FAST, "--out", "/proc/tsjax-forbidden/run")
    assert code == 2 and "is not writable" in stderr
    assert len(stderr.strip().splitlines()) == 1


def test_unknown_command_and_missing_argument_exit_2(capsys):
    with pytest.raises(SystemExit) as err:
        cli.main(["fly"])
    assert err.value.code == 2
    code, _, stderr = run_cli(capsys, "run")
    assert code == 2 and "CONFIG" in stderr


def test_info_lists_devices_and_versions(capsys):
    code, stdout, _ = run_cli(capsys, "info")
    assert code == 0
    assert "devices:" in stdout and "jax:" in stdout and "compilation cache:" in stdout
    assert "sim.backend auto: mujoco (auto: JAX's default device is the CPU); MuJoCo C threads: " in stdout
