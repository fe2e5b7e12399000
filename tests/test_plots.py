"""Figures of a run directory: every PNG is written and readable; bad folders fail before writing."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from PIL import Image

from twospace_jax import cli, plots, sweeps
from twospace_jax.errors import ConfigError

NAO = Path(__file__).parents[1] / "configs" / "nao.yaml"
TINY = ["--set", "pi2.n_updates=6", "--set", "sim.backend=kinematic", "--quiet"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    """A one-phase single-seed run and a two-phase two-seed run of the NAO task, 6 updates each."""
    base = tmp_path_factory.mktemp("plots")
    one, two = base / "one", base / "two"
    assert cli.main(["run", str(NAO), *TINY, "--out", str(one)]) == 0
    assert cli.main(["run", str(NAO), *TINY, "--set", "twospace.n_phases=2", "--set", "twospace.em_iters=3",
                     "--seeds", "2", "--out", str(two)]) == 0
    return {"one": one, "two": two}


def copy_run(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("checkpoints", "plots"))
    return dst


def check_png(path: Path, min_size=(500, 300)) -> tuple[int, int]:
    assert path.is_file(), path
    with Image.open(path) as img:
        img.verify()  # a complete, valid PNG stream
    with Image.open(path) as img:
        assert img.format == "PNG"
        assert img.size[0] >= min_size[0] and img.size[1] >= min_size[1], img.size
        assert len(set(np.asarray(img.convert("L")).ravel().tolist())) > 10  # not blank
        return img.size


def test_single_seed_run_writes_its_figures(runs):
    paths = plots.write_all(runs["one"])
    assert [p.name for p in paths] == ["learning_curve.png", "joints.png", "basis.png"]
    assert all(p.parent == runs["one"] / plots.PLOTS for p in paths)
    for path in paths:
        check_png(path)
    # A kinematic joint-space task records no end-effector path, so it gets no figure of it.
    assert not (runs["one"] / plots.PLOTS / "end_effector.png").exists()


def test_two_phase_two_seed_run(runs):
    paths = plots.main(str(runs["two"]))
    assert [p.name for p in paths] == ["learning_curve.png", "joints.png", "basis.png"]
    sizes = {p.name: check_png(p) for p in paths}
    assert sizes["basis.png"][1] >= 550  # one row of activations per phase (one phase: ~330 px)


def test_metrics_are_read_per_seed_and_phase(runs):
    run = plots.load(runs["two"])
    m = run.metrics
    assert m.seeds == (0, 1) and m.cost.shape == (2, 6)
    assert m.phase.tolist() == [0, 0, 0, 1, 1, 1]
    assert set(m.components) == {"acc", "force", "via", "terminal", "control"}
    refits = np.isfinite(m.refit_accepted)
    assert refits[:, 2].all() and refits.sum() == 2  # the refit at the end of phase 1, both seeds
    assert run.n_phases == 2 and run.n_seeds == 2


def test_site_path_and_task_space_via(runs, tmp_path):
    """A run with an end-effector path (MJX or task space) also gets end_effector.png."""
    run = copy_run(runs["one"], tmp_path / "task")
    tr = dict(np.load(run / "trajectories.npz"))
    n = tr["initial_site"].shape[0]
    arc = np.stack([np.linspace(0.15, 0.12, n), np.linspace(-0.03, -0.045, n), np.linspace(0.03, 0.17, n)], -1)
    tr.update(initial_site=arc, final_site=arc[None] + 0.01, via_points=np.array([[0.16, -0.01, 0.11]]))
    np.savez(run / "trajectories.npz", **tr)
    cfg = yaml.safe_load((run / "config.yaml").read_text())
    cfg["task"]["via"].update(space="task", point=[0.16, -0.01, 0.11])
    (run / "config.yaml").write_text(yaml.safe_dump(cfg))
    paths = plots.write_all(run)
    assert [p.name for p in paths] == ["learning_curve.png", "joints.png", "end_effector.png", "basis.png"]
    for path in paths:
        check_png(path)


def _task_space(runs, tmp_path, name="task") -> Path:
    """The one-phase run as a task-space run with a flat end-effector path (a SCARA-like 3 cm of z)."""
    run = copy_run(runs["one"], tmp_path / name)
    tr = dict(np.load(run / "trajectories.npz"))
    n = tr["initial_site"].shape[0]
    arc = np.stack([np.linspace(-0.3, 0.5, n), np.linspace(0.1, 0.4, n), np.linspace(0.05, 0.08, n)], -1)
    tr.update(initial_site=arc, final_site=arc[None] + 0.01, via_points=np.array([[0.2, 0.3, 0.07]]))
    np.savez(run / "trajectories.npz", **tr)
    cfg = yaml.safe_load((run / "config.yaml").read_text())
    cfg["task"]["via"].update(space="task", point=[0.2, 0.3, 0.07])
    (run / "config.yaml").write_text(yaml.safe_dump(cfg))
    return run


def test_end_effector_views_share_one_scale_and_fit_their_spans(runs, tmp_path):
    """Issue 25: the top view's equal aspect wasted most of the figure, the side view had its own."""
    fig = plots.end_effector(plots.load(_task_space(runs, tmp_path)))
    top, side = fig.axes[:2]
    fig.draw_without_rendering()  # applies the aspect, as savefig does
    scale = [np.diff(ax.get_xlim())[0] / ax.get_window_extent().width for ax in (top, side)]
    assert scale[0] == pytest.approx(scale[1], rel=1e-3)  # one x scale
    for ax in (top, side):  # equal aspect in each: metres per pixel alike on both axes
        box = ax.get_window_extent()
        assert np.diff(ax.get_ylim())[0] / box.height == pytest.approx(np.diff(ax.get_xlim())[0] / box.width,
                                                                      rel=1e-2)
    # the data fill each panel: the path spans at least 70 % of its x range (padding only)
    assert 0.8 / np.diff(top.get_xlim())[0] > 0.7
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert "via-point (training task)" in labels


def test_an_eval_folder_plots_only_the_replay_labelled(runs, tmp_path):
    run = _task_space(runs, tmp_path, "eval")
    summary = json.loads((run / "summary.json").read_text())
    (run / "summary.json").write_text(json.dumps({**summary, "eval_of": str(runs["one"])}))
    assert [p.name for p in plots.write_all(run)] == ["joints.png", "end_effector.png"]
    fig = plots.end_effector(plots.load(run))
    assert "via-point (evaluated task)" in [t.get_text() for t in fig.legends[0].get_texts()]
    assert "replay of one's learned policy at a new task" in fig._suptitle.get_text()


def test_basis_of_a_refit_phase_shows_the_initial_basis_beneath(runs):
    fig = plots.basis(plots.load(runs["two"]))
    first, second = fig.subfigs
    assert not first.axes[0].get_legend() and second.axes[0].get_legend().get_texts()[0].get_text() == "initial basis"
    assert sum(line.get_linestyle() == "--" for line in second.axes[0].get_lines()) == 10  # K = 10, dashed


@pytest.mark.parametrize("present", [(), ("config.yaml",), ("config.yaml", "summary.json")])
def test_not_a_run_directory_writes_nothing(runs, tmp_path, present):
    for name in present:
        shutil.copy(runs["one"] / name, tmp_path / name)
    before = sorted(p.name for p in tmp_path.iterdir())
    with pytest.raises(ConfigError, match=r"not a run directory \(no .*metrics\.jsonl"):
        plots.write_all(tmp_path)
    with pytest.raises(ConfigError, match="not a run directory"):
        plots.main(str(tmp_path))
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_missing_folder_and_unfinished_run(runs, tmp_path):
    with pytest.raises(ConfigError, match="not a run directory"):
        plots.main(str(tmp_path / "nowhere"))
    run = copy_run(runs["one"], tmp_path / "unfinished")
    (run / "trajectories.npz").unlink()
    with pytest.raises(ConfigError, match=r"unfinished run directory \(no trajectories\.npz"):
        plots.main(str(run))
    assert not (run / plots.PLOTS).exists()


def test_malformed_metrics_line_is_named(runs, tmp_path):
    run = copy_run(runs["one"], tmp_path / "bad")
    lines = (run / "metrics.jsonl").read_text().splitlines()
    lines[2] = json.dumps({"cost": 1.0})  # no phase/update
    (run / "metrics.jsonl").write_text("\n".join(lines) + "\n")
    with pytest.raises(ConfigError, match=r"metrics\.jsonl:3: not a metrics line"):
        plots.write_all(run)
    assert not (run / plots.PLOTS).exists()


def test_non_finite_costs_are_gaps_not_errors(runs, tmp_path):
    run = copy_run(runs["one"], tmp_path / "nan")
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    rows[1].update(cost=None, cost_via=None, best_cost=None)  # what a diverged update logs
    (run / "metrics.jsonl").write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    loaded = plots.load(run)
    assert np.isnan(loaded.metrics.cost[0, 1]) and np.isfinite(loaded.metrics.cost[0, 0])
    plots.learning_curve(loaded).savefig(tmp_path / "curve.png", dpi=plots.DPI)
    check_png(tmp_path / "curve.png")


# The sweep figure (sweep.png) ---------------------------------------------------------------------


def _study(values: dict[str, list], means: list[float], seeds: int = 2):
    """A finished study of the grids ``values`` (key -> values) whose settings had ``means``."""

    grids = [sweeps.Grid(key, tuple(map(str, vs)), tuple(vs)) for key, vs in values.items()]
    rows = [{"final_cost_mean": m, "final_cost_min": 0.5 * m, "final_cost_max": 2 * m} for m in means]
    return sweeps.SweepResult(Path("configs/nao.yaml"), None, grids, [], seeds, [], [], rows)


def test_sweep_costs_show_the_best_over_the_axes_beyond_two():
    rng = np.random.default_rng(0)
    means = rng.uniform(1, 100, 2 * 3 * 2)
    means[[1, 4, 5]] = [np.nan, np.inf, np.nan]  # settings (0, 2, *) all failed, (0, 0, 1) alone
    table = plots.sweep_costs(_study({"a": [1, 2], "b": [1, 2, 3], "c": [1, 2]}, list(means)))
    assert table.shape == (2, 3)
    for i in range(2):
        for j in range(3):
            finite = [m for k, m in enumerate(means) if k // 6 == i and k // 2 % 3 == j and np.isfinite(m)]
            assert table[i, j] == min(finite) if finite else np.isnan(table[i, j])
    assert np.isnan(table[0, 2]) and table[0, 0] == means[0]


@pytest.mark.parametrize("values, means", [
    ({"pi2.noise": [10, 30, 90]}, [3.0, np.nan, 1.0]),
    ({"pi2.noise": [10, 30, 90], "pi2.temperature": [5, 10]}, [3.0, 2.0, np.nan, 4.0, 1.0, 6.0]),
], ids=["one-axis", "two-axes"])
def test_sweep_figure_names_the_axes_marks_failures_and_saves(values, means, tmp_path):
    fig = plots.sweep(_study(values, means))
    ax = fig.axes[0]
    keys = list(values)
    labels = [t.get_text() for t in (ax.get_yticklabels() if len(keys) == 2 else ax.get_xticklabels())]
    assert labels == [str(v) for v in values[keys[0]]]
    assert (ax.get_ylabel() if len(keys) == 2 else ax.get_xlabel()) == keys[0]
    texts = [t.get_text() for t in ax.texts]
    assert "failed" in texts and f"{min(m for m in means if np.isfinite(m)):.3g}" in texts
    assert "mean final cost over 2 seed(s)" in ax.get_title()
    fig.savefig(tmp_path / "sweep.png", dpi=plots.SWEEP_DPI)
    check_png(tmp_path / "sweep.png", min_size=(400, 300))


def test_figures_never_load_pyplot(tmp_path):
    import subprocess
    import sys

    code = ("import sys; from test_plots import _study; from twospace_jax import plots; "
            f"plots.sweep(_study({{'a': [1, 2]}}, [1.0, 2.0])).savefig({str(tmp_path / 's.png')!r}); "
            "print('matplotlib.pyplot' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=Path(__file__).parent)
    assert out.stdout.strip() == "False"
