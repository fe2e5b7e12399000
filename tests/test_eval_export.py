"""tsjax eval (replay at a new start and goal) and tsjax export (the policy and its trajectory for a
controller), on one tiny kinematic run shared by the module; the exported file is checked against a
plain NumPy re-implementation of the DMP formulas that reads nothing else."""

import csv
import json
import shutil

import numpy as np
import pytest

from badinput import call, refused, snapshot
from conftest import CONFIGS
import twospace_jax as tsj
from twospace_jax import cli, commands
from twospace_jax import policy as policy_lib

TINY = ["--set", "sim.backend=kinematic", "--set", "pi2.n_updates=4", "--set", "pi2.n_rollouts=4",
        "--set", "dmp.n_steps=20", "--set", "dmp.dt=0.25"]  # T = 5 s, as the demonstration's
NEW_GOAL = [-0.1, 0.6, 1.4]
NEW_START = [0.0, -0.6, 1.2]


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    """A folder with ``run`` (a finished tiny run) and ``failed`` (the same, marked diverged)."""
    root = tmp_path_factory.mktemp("replay")
    assert cli.main(["run", str(CONFIGS / "nao.yaml"), *TINY, "--out", str(root / "run"), "--quiet"]) == 0
    shutil.copytree(root / "run", root / "failed")
    summary = json.loads((root / "failed" / "summary.json").read_text())
    (root / "failed" / "summary.json").write_text(json.dumps({**summary, "status": "diverged"}))
    return root


def dmp_numpy(doc: dict) -> tuple[np.ndarray, ...]:
    """(time, q, qd, qdd) of an exported policy, from its fields alone: the formulas of docs/api.md."""
    d = doc["dmp"]
    n, dt, T = d["n_steps"], d["dt"], d["duration"]
    x0, g = np.array(doc["start"]), np.array(doc["goal"])
    c, w, lp = (np.array(doc["basis"][k]) for k in ("centres", "widths", "log_priors"))
    weights = np.array(doc["weights"])
    t = np.arange(n) * dt
    s = np.minimum(t / T, 1.0) if d["phase"] == "linear" else np.exp(-d["alpha_s"] * t / T)
    h = {"sigmoid": 1 / (1 + np.exp(d["alpha_h"] * (t - T) / T)), "phase": s, "none": np.ones_like(t)}[d["gating"]]
    logits = lp[None] - 0.5 * ((s[:, None, None] - c[None]) / w[None]) ** 2  # [N, D, K]
    gamma = np.exp(logits - logits.max(-1, keepdims=True))
    gamma /= gamma.sum(-1, keepdims=True)
    features = gamma * s[:, None, None]
    if d["forcing"] == "ilwr":
        features = np.concatenate([features, gamma], axis=-1)
    span = np.where(g == x0, 1.0, g - x0)
    forcing = h[:, None] * span * np.einsum("ndm,dm->nd", features, weights)
    beta, sub = d["alpha_x"] / 4, d["n_substeps"]
    x, v = x0.copy(), np.zeros_like(x0)
    q, qd, qdd = [x0], [np.zeros_like(x0)], [np.zeros_like(x0)]
    for f in forcing:
        v_before = v
        for _ in range(sub):
            v = v + dt / sub / T * (d["alpha_x"] * (beta * (g - x) - v) + f)
            x = x + dt / sub / T * v
        q.append(x)
        qd.append(v / T)
        qdd.append((v - v_before) / (T * dt))
    return np.arange(n + 1) * dt, np.array(q), np.array(qd), np.array(qdd)


@pytest.mark.smoke
def test_export_json_reproduced_by_numpy(base, capsys):
    out = base / "at100.json"
    code, stdout, _ = call(capsys, ["export", base / "run", "--rate", "100", "--out", out])
    assert code == 0 and stdout.strip() == str(out)
    doc = json.loads(out.read_text())
    assert doc["format"] == "tsjax-policy" and doc["formulas"] == policy_lib.FORMULAS
    traj = doc["trajectory"]
    assert traj["rate"] == pytest.approx(100) and len(traj["time"]) == 501
    time, q, qd, qdd = dmp_numpy(doc)
    np.testing.assert_allclose(traj["time"], time, atol=1e-12)
    for name, mine in (("q", q), ("qd", qd), ("qdd", qdd)):
        scale = np.abs(mine).max()
        np.testing.assert_allclose(np.array(traj[name]), mine, atol=1e-4 * scale, err_msg=name)
    exported = tsj.load_policy(out)  # the file alone is a policy again
    np.testing.assert_allclose(exported.rollout().q, traj["q"], atol=1e-6)
    with pytest.raises(tsj.ConfigError, match="simulate: this policy has no robot"):
        exported.rollout(simulate=True)
    with pytest.raises(tsj.ConfigError, match="config.yaml: not an exported policy"):
        tsj.load_policy(base / "run" / "config.yaml")


def test_export_at_the_learned_rate_is_the_runs_final_reference(base, capsys):
    out = base / "learned.json"
    assert call(capsys, ["export", base / "run", "--out", out])[0] == 0
    doc = json.loads(out.read_text())
    final = np.load(base / "run" / "trajectories.npz")["final_reference"][0]
    np.testing.assert_allclose(np.array(doc["trajectory"]["q"]), final, atol=1e-6)
    assert doc["dmp"]["n_steps"] == 20 and doc["trajectory"]["rate"] == pytest.approx(4)


def test_export_csv_table_and_policy_file(base, capsys):
    out = base / "table.csv"
    code, stdout, _ = call(capsys, ["export", base / "run", "--format", "csv", "--rate", "20", "--out", out])
    assert code == 0 and stdout.split() == [str(out), str(base / "table.policy.json")]
    doc = json.loads((base / "table.policy.json").read_text())
    assert doc["trajectory"] == {"rate": pytest.approx(20), "file": "table.csv"}
    with open(out) as f:
        rows = list(csv.reader(f))
    joints = doc["joints"]
    assert rows[0] == ["time", *(f"{k}:{j}" for k in ("q", "qd", "qdd") for j in joints)]
    table = np.array(rows[1:], float)
    time, q, qd, qdd = dmp_numpy(doc)
    assert table.shape == (101, 1 + 3 * len(joints))
    np.testing.assert_allclose(table[:, 0], time, atol=1e-12)
    np.testing.assert_allclose(table[:, 1:], np.concatenate([q, qd, qdd], axis=1),
                               atol=1e-4 * np.abs(qdd).max())


@pytest.mark.smoke
def test_eval_replays_at_a_new_start_and_goal(base, capsys):
    before = snapshot(base / "run")
    out = base / "replayed"
    argv = ["eval", base / "run", "--set", f"task.goal={NEW_GOAL}", "--set", f"task.start={NEW_START}",
            "--out", out, "--quiet"]
    code, stdout, err = call(capsys, argv)
    assert code == 0, err
    assert snapshot(base / "run") == before  # the run's own files are untouched
    assert {p.name for p in out.iterdir()} >= {"config.yaml", "summary.json", "trajectories.npz", "metrics.jsonl",
                                               "basis.npz", "policy.npz", "plots", ".tsjax"}
    assert {p.name for p in (out / "plots").iterdir()} == {"joints.png"}  # what was evaluated, nothing learned
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "ok" and summary["task"]["goal"] == NEW_GOAL
    assert np.isfinite(summary["final_cost"]) and summary["eval_of"] == str(base / "run")
    final = np.load(out / "trajectories.npz")["final_reference"][0]
    motion = policy_lib.load(base / "run").rollout(NEW_START, NEW_GOAL)  # the same DMP, through the API
    np.testing.assert_allclose(final, motion.q, atol=1e-6)
    np.testing.assert_allclose(final[0], NEW_START, atol=1e-6)
    np.testing.assert_allclose(summary["terminal_error"], np.abs(final[-1] - NEW_GOAL), atol=1e-6)
    # the generalisation: the learned movement ends nearer the new goal than the old goal
    old_goal = policy_lib.load(base / "run").goal
    assert np.linalg.norm(final[-1] - NEW_GOAL) < np.linalg.norm(final[-1] - old_goal)
    # and the new folder reads as a run: it can be exported in turn
    assert call(capsys, ["export", out, "--out", base / "replayed.json"])[0] == 0
    # by default the replay goes beside the run
    assert call(capsys, argv[:-3] + ["--quiet"])[0] == 0
    (default,) = base.glob("run-eval-*")
    assert json.loads((default / "summary.json").read_text())["final_cost"] == summary["final_cost"]
    shutil.rmtree(default)


def test_eval_uses_the_compilation_cache(base, tmp_path, capsys, monkeypatch):
    """Issue 25: eval set up no compilation cache, so every eval traced and compiled its scorer anew
    (2.7x a warm run); now it starts as a run does."""
    calls = []
    monkeypatch.setattr(commands, "setup_jax", lambda: calls.append("setup"))
    code, _, err = call(capsys, ["eval", base / "run", "--set", f"task.goal={NEW_GOAL}", "--out", tmp_path / "e",
                                 "--quiet"])
    assert code == 0 and calls == ["setup"], err


@pytest.mark.parametrize("argv, message", [
    (["eval", "{base}/missing"], "missing: not a run directory (no such directory)"),
    (["export", "{base}/missing"], "missing: not a run directory (no such directory)"),
    (["eval", "{base}/empty"], "empty: not a run directory (no config.yaml, summary.json, metrics.jsonl)"),
    (["export", "{base}/empty"], "empty: not a run directory (no config.yaml"),
    (["eval", "{base}/failed"], "failed: the run failed (status 'diverged' in summary.json)"),
    (["export", "{base}/failed"], "failed: the run failed (status 'diverged' in summary.json)"),
    (["eval", "{base}/run", "--set", "pi2.noise=5"], "--set pi2.noise: tsjax eval changes only the task"),
    (["eval", "{base}/run", "--set", "task.joints=[RShoulderRoll]"], "--set task.joints: tsjax eval changes only"),
    (["eval", "{base}/run", "--set", "task.gaol=[0,0,0]"], "task.gaol: unknown key"),
    (["eval", "{base}/run", "--set", "task.goal=[9,9,9]"], "task.goal: expected RShoulderRoll within its range"),
    (["eval", "{base}/run", "--set", "cost.via=-1"], "cost.via: expected a finite number in [0, 1e+12]"),
    (["eval", "{base}/run", "--out", "{base}/run"], "is the run directory or holds it"),
    (["eval", "{base}/run", "--out", "{base}"], "is the run directory or holds it"),
    (["eval", "{base}/run", "--out", "{base}/failed"], "directory exists and is not empty"),
    (["export", "{base}/run", "--rate", "-5"], "--rate: expected a positive finite number"),
    (["export", "{base}/run", "--rate", "0"], "--rate: expected a positive finite number"),
    (["export", "{base}/run", "--rate", "nan"], "--rate: expected a positive finite number"),
    (["export", "{base}/run", "--rate", "inf"], "--rate: expected a positive finite number"),
    (["export", "{base}/run", "--rate", "fast"], "argument --rate: invalid float value: 'fast'"),
    (["export", "{base}/run", "--rate", "3.3"], "--rate: expected a rate giving a whole number"),
    (["export", "{base}/run", "--rate", "1e9"], "--rate: expected a rate giving a whole number of steps in [2, "),
    (["export", "{base}/run", "--format", "xml"], "--format: expected one of ['json', 'csv'], got 'xml'"),
    (["export", "{base}/run", "--out", "{base}/run/config.yaml"], "config.yaml: exists (tsjax export never"),
    (["export", "{base}/run", "--out", "{base}/nowhere/x.json"], "x.json: no folder"),
    (["export", "{base}/run", "--format", "csv", "--out", "{base}/run/summary.csv"],
     "summary.policy.json: exists"),
], ids=["eval-missing", "export-missing", "eval-not-run", "export-not-run", "eval-failed", "export-failed",
        "eval-search-key", "eval-joints", "eval-unknown-task-key", "eval-goal-range", "eval-cost-range",
        "eval-out-is-run", "eval-out-holds-run", "eval-out-not-empty", "rate-negative", "rate-zero", "rate-nan",
        "rate-inf", "rate-text", "rate-not-whole-steps", "rate-too-fine", "format", "export-out-exists", "export-out-no-folder",
        "export-csv-policy-exists"])
def test_bad_input(base, capsys, argv, message):
    (base / "empty").mkdir(exist_ok=True)
    (base / "run" / "summary.csv").with_suffix(".policy.json").write_text("{}")  # a file not to overwrite
    try:
        refused(capsys, [a.format(base=base) for a in argv], message, root=base)
    finally:
        (base / "run" / "summary.policy.json").unlink()


def test_corrupt_policy_file_is_named(base, tmp_path, capsys):
    broken = tmp_path / "broken"
    shutil.copytree(base / "run", broken)
    (broken / "policy.npz").write_bytes(b"not a zip")
    refused(capsys, ["export", broken], "policy.npz: not a readable .npz archive", root=tmp_path)
