"""A run that ends worse than it started says so (issue 33): its last line and summary.json
(``improved``, ``best_policy``: the update and cost of the lowest-cost noise-free mean), and it
keeps that policy (best_policy.npz) for ``tsjax eval/export --policy best`` and
``load_policy(..., policy="best")``; the default stays the final mean. Also the warnings a
nonsense σ gets before compiling (its maths: tests/test_exploration.py)."""

import contextlib
import io
import json

import numpy as np
import pytest
from conftest import CONFIGS

import twospace_jax as tsj
from twospace_jax import cli, rundir
from twospace_jax import summary as summary_lib

TINY = ["--set", "sim.backend=kinematic", "--set", "pi2.n_updates=3", "--set", "pi2.n_rollouts=6"]
CASES = {"worse": ["--set", "pi2.noise_units=trajectory"],  # noise: 20 now means 20 rad on 1.5-4 rad joints
         "improves": []}


def _tsjax(*argv) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main([str(a) for a in argv])
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """NAO at 3 updates, once with σ0 20 read as rad of movement (it gets worse) and once as shipped:
    name -> (run folder, stdout, stderr, summary, metrics rows)."""
    base = tmp_path_factory.mktemp("best")
    made = {}
    for name, sets in CASES.items():
        out = base / name
        code, stdout, stderr = _tsjax("run", CONFIGS / "nao.yaml", *TINY, *sets, "--out", out)
        assert code == 0, stderr  # worse is a result, not a failure
        rows = [json.loads(line) for line in (out / rundir.METRICS).read_text().splitlines()]
        made[name] = out, stdout, stderr, json.loads((out / rundir.SUMMARY).read_text()), rows
    return made


def test_a_worse_run_says_so_and_names_its_best_policy(runs):
    out, stdout, _, summary, rows = runs["worse"]
    assert summary["improved"] is False and summary["final_cost"] > summary["initial_cost"]
    best = summary["best_policy"]
    costs = [r["cost"] for r in rows]  # the mean's cost before each update, as the learning curve shows it
    assert best["cost"] == min(costs) and best["update"] == costs.index(min(costs)) and best["cost"] < summary["final_cost"]
    last = stdout.strip().splitlines()[-1]
    assert "worse than where it started" in last and f"cost {best['cost']:.4g}" in last
    assert f"tsjax eval {out} --policy best" in last


def test_an_improving_run_keeps_its_final_policy_as_the_best(runs):
    out, stdout, stderr, summary, rows = runs["improves"]
    assert summary["improved"] is True and summary["final_cost"] < summary["initial_cost"]
    assert summary["best_policy"] == {"update": len(rows), "cost": summary["final_cost"]}
    assert "worse" not in stdout and "warning" not in stderr
    best, final = np.load(out / rundir.BEST_POLICY), np.load(out / rundir.POLICY)
    assert sorted(best) == sorted(final)
    for key in final:
        np.testing.assert_array_equal(best[key], final[key])


def test_eval_export_and_the_api_take_the_best_policy_and_default_to_the_final(runs, tmp_path):
    out, _, _, summary, _ = runs["worse"]
    scored = {}
    for which in ("best", "final"):
        flags = ["--policy", which] if which == "best" else []
        code, _, err = _tsjax("eval", out, *flags, "--out", tmp_path / which, "--quiet")
        assert code == 0, err
        scored[which] = json.loads((tmp_path / which / rundir.SUMMARY).read_text())
    assert scored["best"]["policy"] == "best" and scored["final"]["policy"] == "final"
    assert scored["best"]["final_cost"] == pytest.approx(summary["best_policy"]["cost"], rel=1e-5)  # replayed as scored
    assert scored["final"]["final_cost"] == pytest.approx(summary["final_cost"], rel=1e-5)
    best = np.load(out / rundir.BEST_POLICY)
    assert not np.allclose(best["weights"], np.load(out / rundir.POLICY)["weights"])
    np.testing.assert_array_equal(np.load(tmp_path / "best" / rundir.POLICY)["weights"], best["weights"])
    assert _tsjax("export", out, "--policy", "best", "--out", tmp_path / "best.json")[0] == 0
    exported = json.loads((tmp_path / "best.json").read_text())
    assert exported["source"]["policy"] == "best"
    np.testing.assert_allclose(exported["weights"], best["weights"][0])
    np.testing.assert_array_equal(tsj.load_policy(out, policy="best").weights, best["weights"])
    np.testing.assert_array_equal(tsj.load_policy(out).weights, np.load(out / rundir.POLICY)["weights"])


def test_the_nonsense_sigma_is_warned_about_before_compiling(runs):
    _, _, stderr, _, _ = runs["worse"]
    warnings = [line for line in stderr.splitlines() if line.startswith("tsjax: warning: ")]
    assert len(warnings) == 2, stderr
    assert "pi2.noise_units: trajectory (--set)" in warnings[0] and "written for weight units" in warnings[0]
    assert "pi2.noise: σ0 20 rad of movement" in warnings[1] and "'RElbowRoll'" in warnings[1]
    assert all(stderr.index(w) < stderr.index("compiling the learning program") for w in warnings)  # before it


def test_the_best_is_the_lowest_finite_cost_and_the_final_one_on_a_tie():
    costs = np.array([5.0, 3.0, np.nan, 4.0])  # the mean's cost before each of 4 updates; one diverged
    assert summary_lib.best_of(costs, np.nan) == {"update": 1, "cost": 3.0}  # a diverged end keeps update 1's
    assert summary_lib.best_of(costs, 2.5) == {"update": 4, "cost": 2.5}
    assert summary_lib.best_of(costs, 3.0) == {"update": 4, "cost": 3.0}
    assert summary_lib.best_of(np.full(3, np.inf), np.inf)["update"] == 3


def test_several_seeds_say_how_many_ended_worse():
    seeds = [{"seed": 7, "improved": True, "best_policy": {"update": 3, "cost": 1.0}},
             {"seed": 8, "improved": False, "best_policy": {"update": 1, "cost": 2.5}}]
    note = summary_lib.worse_note({"seeds": seeds}, "runs/x")
    assert note == ("; worse than where it started in 1/2 seeds (seed 8: the best policy is the one after 1 update, "
                    "cost 2.5: tsjax eval runs/x --policy best)")
    assert summary_lib.worse_note({"seeds": seeds[:1]}, "runs/x") == ""
