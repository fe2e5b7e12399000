"""The run directory's one owner (rundir.py) and the batch's one signature (batch.py), issue 11:
a run written and read back through rundir, the refit columns of metrics.jsonl, and the
signature that both a run's batch and a sweep's grid are checked against."""

import json

import numpy as np
import pytest
from conftest import CONFIGS, nao_config

from twospace_jax import cli, layout, plots
from twospace_jax import problem as problem_lib
from twospace_jax import rundir, runner, summary, sweeps
from twospace_jax.errors import ConfigError

NAO = CONFIGS / "nao.yaml"
TWO_PHASES = ["sim.backend=kinematic", "pi2.n_updates=4", "pi2.n_rollouts=6", "twospace.n_phases=2",
              "twospace.em_iters=2", "twospace.n_elites=5"]
REFIT_COLUMNS = ("refit_accepted", "refit_cost", "refit_cost_before", "refit_degenerate", "refit_n_empty")


@pytest.fixture(scope="module")
def two_phase_run(tmp_path_factory):
    """A two-phase, two-seed run written by ``tsjax run``: (run dir, its metrics.jsonl rows)."""
    out = tmp_path_factory.mktemp("rundir") / "run"
    argv = ["run", str(NAO), *(a for s in TWO_PHASES for a in ("--set", s)), "--seeds", "2", "--out", str(out),
            "--quiet"]
    assert cli.main(argv) == 0
    rows = [json.loads(line) for line in (out / rundir.METRICS).read_text().splitlines()]
    return out, rows


def test_refit_rows_log_the_whole_refit_info(two_phase_run):
    _, rows = two_phase_run
    n_updates = 1 + max(r["update"] for r in rows)
    refit_rows = [r for r in rows if "refit_accepted" in r]
    # One refit (after phase 0 of 2) per seed, on the phase's last update; no refit column elsewhere.
    assert sorted((r["seed"], r["update"]) for r in refit_rows) == [(0, n_updates // 2 - 1), (1, n_updates // 2 - 1)]
    assert all(not any(c in r for c in REFIT_COLUMNS) for r in rows if r not in refit_rows)
    for r in refit_rows:
        assert set(REFIT_COLUMNS) <= set(r)
        assert isinstance(r["refit_degenerate"], bool) and isinstance(r["refit_accepted"], bool)
        assert isinstance(r["refit_n_empty"], int) and r["refit_n_empty"] >= 0
        # cost_before is the best cost in the old basis: the best cost the phase ended with.
        assert r["refit_cost_before"] == r["best_cost"]
        tolerance = nao_config(*TWO_PHASES).twospace.tolerance
        assert r["refit_accepted"] == (r["refit_cost"] <= (1 + tolerance) * r["refit_cost_before"])


def test_a_run_directory_reads_back_through_rundir(two_phase_run):
    out, rows = two_phase_run
    run = rundir.load(out)
    assert plots.load is rundir.load  # the figures read a run through rundir, not a reader of their own
    assert run.metrics.seeds == (0, 1) and run.n_seeds == 2 and run.n_phases == 2
    for r in rows:
        i = run.metrics.seeds.index(r["seed"])
        assert run.metrics.cost[i, r["update"]] == r["cost"]
        assert run.metrics.best_cost[i, r["update"]] == r["best_cost"]
        if "refit_accepted" in r:
            assert run.metrics.refit_cost[i, r["update"]] == r["refit_cost"]
    assert run.summary == json.loads((out / rundir.SUMMARY).read_text())
    for name in rundir.RESULTS + (rundir.POLICY, rundir.CONFIG):
        assert (out / name).is_file()


def test_the_record_follows_the_schema(two_phase_run):
    """rundir.empty_metrics is the record a run fills: every column has its rows of updates."""
    _, rows = two_phase_run
    n_updates = 1 + max(r["update"] for r in rows)
    empty = rundir.empty_metrics(2, n_updates, 2, (2, 3), np.float64)
    assert set(REFIT_COLUMNS) <= set(empty)
    assert all(v.shape[:2] == (2, n_updates) for k, v in empty.items() if not k.startswith("phase_"))
    assert all(np.isnan(empty[k]).all() for k in ("refit_cost", "refit_cost_before"))
    assert not empty["refit_degenerate"].any() and not empty["refit_n_empty"].any()


# --- one batch signature ---------------------------------------------------------------------------


@pytest.mark.parametrize("overrides,part", [
    (["pi2.noise=30"], None),  # traced: the same program
    (["pi2.n_rollouts=12"], None),  # padded and masked: the same program
    (["dmp.n_basis=7", "dmp.forcing=lwr"], None),  # masked: the same (widened) program
    (["pi2.method=pibb", "pi2.covariance=adapt"], None),  # switched: the same (widened) program
    (["twospace.refit=false"], None),  # traced
    (["dmp.n_steps=90"], "program"),
    (["twospace.n_phases=2"], "program"),
    (["sim.backend=mjx", "sim.solver_iterations=3"], "model"),
], ids=["noise", "rollouts", "n-basis-forcing", "method-covariance", "refit", "n-steps", "phases", "mjx-model"])
def test_one_signature_says_what_a_program_serves(overrides, part):
    base = nao_config("pi2.n_updates=4", *(["sim.backend=mjx"] if part == "model" else []))
    other = nao_config("pi2.n_updates=4", *overrides)
    a, b = layout.signature(base), layout.signature(other)
    assert (a == b) == (part is None)
    if part is not None:
        differs = [name for name in layout.Signature._fields if getattr(a, name) != getattr(b, name)]
        assert differs == [part]


def test_a_run_batch_is_refused_by_the_signature_a_sweep_uses():
    cfgs = [nao_config("pi2.n_updates=4"), nao_config("pi2.n_updates=4", "dmp.gating=none")]
    assert layout.signature(cfgs[0]) != layout.signature(cfgs[1])
    problems = [problem_lib.prepare(c) for c in cfgs]
    with pytest.raises(ConfigError, match="a batch of runs must share every value that fixes shapes"):
        runner.run_many(problems)


def test_a_sweep_returns_what_to_print_and_prints_nothing(tmp_path, capsys):
    out = tmp_path / "sweep"
    target, done = sweeps.sweep_main(str(NAO), ["pi2.noise=10,30"], ["sim.backend=kinematic", "pi2.n_updates=4"],
                                    None, str(out), False, None, None)
    assert capsys.readouterr().out == ""
    lines = sweeps.report(target, done)
    best = done.best
    assert len(lines) == 2 and lines[0].startswith(f"best {done.settings[best].label()}: mean final cost")
    assert str(target / "settings" / f"{best:03d}" / rundir.CONFIG) in lines[1]
    assert done.rows[best]["final_cost_mean"] == summary.per_seed(done.results[best])[0]["final_cost"]
