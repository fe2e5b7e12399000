"""A sweep folder is no dead end: one run directory per setting, a config.yaml that ``tsjax sweep``
runs again, the best setting's config named, and ``tsjax sweep --resume`` after an interruption.

Kept fast on 2 CPU cores: the kinematic NAO task, 4 updates in 2 phases (so a checkpoint falls
between them), 2 settings x 2 seeds. The three sweeps (uninterrupted, interrupted, resumed) are one
program, so the second and third come from the compilation cache the CLI turns on.
"""

import contextlib
import io
import json
import shutil

import numpy as np
import pytest
import yaml
from badinput import refused
from conftest import CONFIGS

from twospace_jax import checkpoint, cli
from twospace_jax import config as config_lib
from twospace_jax import sweeps

NAO = str(CONFIGS / "nao.yaml")
FAST = ["sim.backend=kinematic", "pi2.n_updates=4", "twospace.n_phases=2", "twospace.n_elites=5",
        "twospace.em_iters=5"]
SETS = [x for s in FAST for x in ("--set", s)]
NOISES = (10, 30)
SEEDS = 2
RUN_FILES = {"config.yaml", "summary.json", "policy.npz", "best_policy.npz", "metrics.jsonl", "trajectories.npz", "basis.npz", ".tsjax"}


def _tsjax(*argv) -> tuple[int, str]:
    """``tsjax *argv`` in this process (module fixtures cannot use capsys): (exit code, stdout)."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        code = cli.main([str(a) for a in argv])
    return code, out.getvalue()


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    """An uninterrupted sweep: (folder, stdout)."""
    folder = tmp_path_factory.mktemp("full") / "sweep"
    code, out = _tsjax("sweep", NAO, "--grid", f"pi2.noise={','.join(map(str, NOISES))}", *SETS,
                       "--seeds", SEEDS, "--out", folder, "--quiet")
    assert code == 0, out
    return folder, out


@pytest.fixture(scope="module")
def interrupted(tmp_path_factory, swept):
    """The same sweep run again from the first one's config.yaml, stopped (as by Ctrl-C) right after
    its first checkpoint: (folder, a pristine copy of it)."""
    folder = tmp_path_factory.mktemp("cut") / "sweep"
    save = checkpoint.save

    def save_then_interrupt(*args, **kwargs):
        save(*args, **kwargs)
        raise KeyboardInterrupt

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(checkpoint, "save", save_then_interrupt)
        code, _ = _tsjax("sweep", swept[0] / "config.yaml", "--out", folder, "--quiet")
    assert code == cli.EXIT_INTERRUPTED
    pristine = folder.parent / "pristine"
    shutil.copytree(folder, pristine)
    return folder, pristine


@pytest.fixture(scope="module")
def resumed(interrupted):
    folder, _ = interrupted
    code, out = _tsjax("sweep", "--resume", folder, "--quiet")
    assert code == 0, out
    return folder, out


def _rows(folder):
    return json.loads((folder / "sweep.json").read_text())["rows"]


@pytest.mark.smoke
def test_every_setting_is_a_run_directory(swept):
    folder, _ = swept
    rows = _rows(folder)
    assert [r["pi2.noise"] for r in rows] == list(NOISES)
    for i, (noise, row) in enumerate(zip(NOISES, rows)):
        setting = folder / "settings" / f"{i:03d}"
        assert row["config"] == f"settings/{i:03d}/config.yaml"
        assert {p.name for p in setting.iterdir()} == RUN_FILES  # no plots/: a big sweep stays fast
        # Its config is the base config with this setting's value: tsjax run re-runs exactly it.
        expected = config_lib.load_config(NAO, [*FAST, f"pi2.noise={noise}"])
        assert config_lib.to_dict(config_lib.load_config(setting / "config.yaml")) == config_lib.to_dict(expected)
        summary = json.loads((setting / "summary.json").read_text())
        assert summary["n_seeds"] == SEEDS
        assert [s["final_cost"] for s in summary["seeds"]] == pytest.approx(row["final_costs"], rel=1e-6)
        with np.load(setting / "policy.npz") as policy:
            assert policy["weights"].shape[0] == SEEDS and np.all(np.isfinite(policy["weights"]))
            assert policy["centres"].shape[0] == SEEDS
        lines = (setting / "metrics.jsonl").read_text().splitlines()
        assert len(lines) == SEEDS * 4 and {json.loads(x)["seed"] for x in lines} == {0, 1}


def test_the_best_settings_config_is_named(swept):
    folder, out = swept
    data = json.loads((folder / "sweep.json").read_text())
    best = int(np.argmin([r["final_cost_mean"] for r in data["rows"]]))
    assert data["best"]["setting"] == best and data["best"]["config"] == f"settings/{best:03d}/config.yaml"
    assert (folder / data["best"]["config"]).is_file()
    last = out.strip().splitlines()[-1]
    assert str(folder / data["best"]["config"]) in last and f"--seeds {SEEDS}" in last


def test_a_setting_can_be_plotted(tmp_path, swept):
    setting = tmp_path / "001"
    shutil.copytree(swept[0] / "settings" / "001", setting)
    code, _ = _tsjax("plot", setting)
    assert code == 0
    assert {p.name for p in (setting / "plots").iterdir()} >= {"learning_curve.png", "joints.png", "basis.png"}


def test_an_interrupted_sweep_is_unfinished(interrupted):
    _, pristine = interrupted
    assert not (pristine / "sweep.json").exists()
    assert (pristine / "settings" / "000" / "config.yaml").is_file()
    assert not (pristine / "settings" / "000" / "summary.json").exists()
    assert checkpoint.read_meta(pristine / "checkpoints")["step"] == 1


@pytest.mark.smoke
def test_resumed_sweep_equals_the_uninterrupted_one(swept, resumed):
    """Re-run from the sweep's own config.yaml (no --grid) and resumed: the same sweep, bit for bit."""
    full, (folder, out) = swept[0], resumed
    assert yaml.safe_load((folder / "config.yaml").read_text()) == yaml.safe_load((full / "config.yaml").read_text())
    for a, b in zip(_rows(folder), _rows(full), strict=True):
        assert a == b  # final costs of every seed, the mean learning curve, via errors ...
    for i in range(len(NOISES)):
        one, two = (f / "settings" / f"{i:03d}" for f in (folder, full))
        with np.load(one / "policy.npz") as p, np.load(two / "policy.npz") as q:
            assert set(p) == set(q)
            for key in p:
                np.testing.assert_array_equal(p[key], q[key])
        costs = [[json.loads(x)["cost"] for x in (f / "metrics.jsonl").read_text().splitlines()] for f in (one, two)]
        assert costs[0] == costs[1]
    assert "settings/" in out.strip().splitlines()[-1]


@pytest.mark.parametrize("value", [10, 1e-5, 1.0e10, True, "1e9", "pibb", [0.07, -0.8, 1.1], {"point": [1, "x"]}],
                         ids=["int", "small-float", "big-float", "bool", "numeric-text", "text", "list", "mapping"])
def test_a_grid_value_from_a_file_is_set_as_it_is(value):
    """A sweep's config.yaml holds values, which become --set texts: each must parse back unchanged."""
    _, parsed = config_lib.parse_override(f"a.b={sweeps.value_text(value)}")
    assert parsed == value and type(parsed) is type(value)


# --------------------------------------------------------------------------------------------
# Bad input: exit 2, one line, nothing written.

SECTION = {"grid": {"pi2.noise": [10, 30]}, "overrides": [], "seeds": 1}


def _section(**keys) -> dict:
    """SECTION with ``keys`` replaced (a value None drops the key)."""
    return {k: v for k, v in {**SECTION, **keys}.items() if v is not None}


def _sweep_config(path, section=SECTION):
    """A sweep's config.yaml at ``path``: the fast NAO config plus ``section`` as its sweep section."""
    raw = config_lib.to_dict(config_lib.load_config(NAO, FAST))
    raw["sweep"] = section
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    return path


BAD_SECTIONS = [  # (id, sweep section, message)
    ("not-a-mapping", 5, "sweep: expected a mapping with keys ['grid', 'overrides', 'seeds'], got 5"),
    ("unknown-key", _section(gird={"pi2.noise": [1]}), "sweep.gird: unknown key; expected one of ['grid'"),
    ("no-grid", _section(grid=None), "sweep.grid: expected a mapping of dotted keys"),
    ("empty-grid", _section(grid={}), "sweep.grid: expected a mapping of dotted keys"),
    ("grid-value-not-a-list", _section(grid={"pi2.noise": 5}), "sweep.grid.pi2.noise: expected a non-empty list"),
    ("grid-value-empty-list", _section(grid={"pi2.noise": []}), "sweep.grid.pi2.noise: expected a non-empty list"),
    ("grid-value-wrong-type", _section(grid={"pi2.noise": ["loud", 2]}), "sweep.grid.pi2.noise: expected a number"),
    ("grid-value-twice", _section(grid={"pi2.noise": [1, 1]}), "sweep.grid.pi2.noise: a value appears twice"),
    ("grid-unknown-key", _section(grid={"pi2.nosie": [1, 2]}), "sweep.grid.pi2.nosie: unknown key"),
    ("grid-static-key", _section(grid={"dmp.n_steps": [90, 100]}), "sweep.grid.dmp.n_steps: fixes shapes or code"),
    ("seeds-zero", _section(seeds=0), "sweep.seeds: expected a positive integer, got 0"),
    ("seeds-text", _section(seeds="two"), "sweep.seeds: expected a positive integer"),
    ("overrides-not-text", _section(overrides=[3]), "sweep.overrides: expected a list of KEY=VALUE strings"),
]


@pytest.mark.parametrize("section,message", [c[1:] for c in BAD_SECTIONS], ids=[c[0] for c in BAD_SECTIONS])
def test_a_malformed_sweep_section_is_refused(tmp_path, capsys, monkeypatch, section, message):
    monkeypatch.chdir(tmp_path)
    path = _sweep_config(tmp_path / "s" / "config.yaml", section)
    refused(capsys, ["sweep", path], message, root=tmp_path)


BAD_CALLS = [  # (id, argv, message); {S}: a sweep's config.yaml in {S_DIR}, {R}: a run directory, {T}: tmp_path
    ("sweep-config-and-grid", ["sweep", "{S}", "--grid", "pi2.noise=1,2"], "--grid: {S} is a sweep's config"),
    ("sweep-config-and-seeds", ["sweep", "{S}", "--seeds", "3"], "--seeds: {S} is a sweep's config"),
    ("run-of-a-sweep-config", ["run", "{S}"],
     "{S}: the config of a sweep (it has a 'sweep:' section); run it with tsjax sweep {S}"),
    ("run-resume-of-a-sweep", ["run", "--resume", "{S_DIR}"], "the config of a sweep"),
    ("resume-missing-folder", ["sweep", "--resume", "{T}/none"], "--resume {T}/none: not a sweep folder (no config"),
    ("resume-of-a-run-dir", ["sweep", "--resume", "{R}"], "--resume {R}: not a sweep folder (its config.yaml has no"),
    ("resume-before-a-checkpoint", ["sweep", "--resume", "{S_DIR}"], "--resume {S_DIR}: no checkpoints/"),
    ("resume-and-grid", ["sweep", "--resume", "{S_DIR}", "--grid", "a=1,2"], "--resume {S_DIR}: takes no --grid"),
    ("resume-and-set", ["sweep", "--resume", "{S_DIR}", "--set", "pi2.noise=1"], "--resume {S_DIR}: takes no --set"),
    ("resume-and-out", ["sweep", "--resume", "{S_DIR}", "--out", "{T}/o"], "--resume {S_DIR}: takes no --out"),
    ("resume-and-config", ["sweep", "{S}", "--resume", "{S_DIR}"], "--resume {S_DIR}: takes no CONFIG"),
    ("resume-and-seeds", ["sweep", "--resume", "{S_DIR}", "--seeds", "1"], "--resume {S_DIR}: takes no --seeds"),
    ("no-config", ["sweep"], "tsjax sweep: a CONFIG file (or --resume SWEEP_DIR) is required"),
    ("plain-config-without-grid", ["sweep", NAO], "at least one --grid KEY=v1,v2,... is required"),
]


@pytest.mark.parametrize("argv,message", [c[1:] for c in BAD_CALLS], ids=[c[0] for c in BAD_CALLS])
def test_a_bad_sweep_call_is_refused(tmp_path, capsys, monkeypatch, argv, message):
    monkeypatch.chdir(tmp_path)
    sweep_config = _sweep_config(tmp_path / "sweep" / "config.yaml")
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "config.yaml").write_text(yaml.safe_dump(config_lib.to_dict(config_lib.load_config(NAO, FAST))))
    names = {"S_DIR": sweep_config.parent, "S": sweep_config, "R": run_dir, "T": tmp_path}
    refused(capsys, [a.format(**names) for a in argv], message.format(**names), root=tmp_path)


def test_an_unfinished_sweep_points_at_resume(tmp_path, capsys, interrupted):
    folder = tmp_path / "sweep"
    shutil.copytree(interrupted[1], folder)
    for argv in (["run", folder / "config.yaml"], ["run", "--resume", folder]):
        refused(capsys, argv, f"continue it with tsjax sweep --resume {folder}", root=tmp_path)


def test_a_finished_sweep_points_at_its_best_setting(tmp_path, capsys, swept):
    folder = swept[0]
    best = json.loads((folder / "sweep.json").read_text())["best"]["config"]
    refused(capsys, ["run", folder / "config.yaml"], f"its best setting alone with tsjax run {folder / best}",
            root=folder)


def test_resume_refuses_a_checkpoint_of_another_sweep(tmp_path, capsys, interrupted):
    folder = tmp_path / "sweep"
    shutil.copytree(interrupted[1], folder)
    path = folder / "config.yaml"
    raw = yaml.safe_load(path.read_text())
    raw["sweep"]["grid"]["pi2.noise"] = [10, 31]
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    refused(capsys, ["sweep", "--resume", folder], "belongs to another config", root=tmp_path)
