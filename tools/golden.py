"""Golden results: prove that a restructure leaves every number of a run bit-identical (issue 11).

    PYTHONPATH=. python tools/golden.py record benchmarks/golden      # on the code before the change
    PYTHONPATH=. python tools/golden.py check benchmarks/golden       # on the code after it
    PYTHONPATH=. python tools/golden.py check benchmarks/golden --only nao_twospace

Every case (see CASES: kinematic NAO with LWR, iLWR, PI^BB, PI²-CMA, two-space and sample reuse
over 2 seeds; short MJX NAO runs, plain and with a refit; a short SCARA task-space run; a small
sweep) runs in float64 through the library's entry points. ``record`` saves, per case, one
``NAME.npz`` of everything numeric the run produces (metrics but wall times, trajectories, bases,
policy, the numeric leaves of the summary but timing, device and versions; a sweep: that of every
setting, and its summary rows), plus ``cases.json`` naming each case's config, overrides and seeds.
``check`` re-runs the cases listed in ``cases.json`` and compares every array with
``np.array_equal`` (same dtype and shape, NaN equal to NaN): one line per case, ``identical`` or
the arrays that differ with their max abs difference; exit code 1 unless all are identical.

The calls into the library are in :func:`run_case` and :func:`sweep_case` (one per kind of case):
a restructure that changes the entry points adapts those two, never the recorded data.
Not part of CI: ``check`` takes a few minutes on 2 CPU cores.
"""

import argparse
import json
import sys
import time
from pathlib import Path
from typing import NamedTuple

import jax

jax.config.update("jax_enable_x64", True)  # before the library makes any array: all cases in float64

import numpy as np  # noqa: E402

from twospace_jax import load_config, runner, summary, sweeps  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CASES_FILE = "cases.json"


class Case(NamedTuple):
    """One golden case: a run (``seeds`` batched) or a sweep over ``grids`` of a config."""

    kind: str  # "run" | "sweep"
    config: str  # relative to the repository root
    overrides: tuple[str, ...]
    seeds: int = 1
    grids: tuple[str, ...] = ()


KINEMATIC = ("sim.backend=kinematic", "pi2.n_updates=30")
MJX = ("pi2.n_updates=6", "sim.n_substeps=5")  # the configs as shipped simulate in MJX; 5: as recorded
CASES = {
    "nao_lwr": Case("run", "configs/nao.yaml", (*KINEMATIC, "dmp.forcing=lwr")),
    "nao_ilwr": Case("run", "configs/nao.yaml", KINEMATIC),
    "nao_pibb": Case("run", "configs/nao.yaml", (*KINEMATIC, "pi2.method=pibb")),
    # The bounded PI²-CMA rule these were recorded with (the published one is the default since issue 24).
    "nao_pi2_cma": Case("run", "configs/nao.yaml", (*KINEMATIC, "pi2.covariance=adapt", "pi2.covariance_min=0.1",
                                                    "pi2.covariance_max=1", "pi2.covariance_weights=start")),
    "nao_twospace": Case("run", "configs/nao.yaml", (*KINEMATIC, "twospace.n_phases=3")),
    "nao_reuse_2seeds": Case("run", "configs/nao.yaml", (*KINEMATIC, "pi2.n_reuse=4"), seeds=2),
    "nao_mjx": Case("run", "configs/nao.yaml", MJX),
    "nao_mjx_twospace": Case("run", "configs/nao.yaml", (*MJX, "twospace.n_phases=2")),
    "scara_mjx": Case("run", "configs/scara.yaml", MJX),
    "nao_sweep": Case("sweep", "configs/nao.yaml", KINEMATIC, seeds=2,
                      grids=("pi2.noise=5,20", "pi2.n_rollouts=5,10")),
}

SKIPPED_METRICS = ("wall_time",)
SKIPPED_SUMMARY = ("device", "versions")  # and every *_time_s


# --------------------------------------------------------------------------------------------
# Running a case: the only calls into the library.


def run_case(case: Case) -> dict[str, np.ndarray]:
    """A run of ``case.seeds`` seeds -> its arrays (see :func:`result_arrays`)."""
    cfg = load_config(ROOT / case.config, list(case.overrides))
    return result_arrays(runner.run(cfg, seeds=case.seeds))


def sweep_case(case: Case) -> dict[str, np.ndarray]:
    """A sweep -> the arrays of every setting (``setting{i}/...``) and its rows (``rows/{i}/...``)."""
    done = sweeps.run(ROOT / case.config, sweeps.parse_grids(list(case.grids)), list(case.overrides),
                     seeds=case.seeds)
    arrays = {}
    for i, result in enumerate(done.results):
        arrays.update({f"setting{i}/{k}": v for k, v in result_arrays(result).items()})
    for i, row in enumerate(done.rows):
        arrays.update(numeric_leaves(f"rows/{i}", row))
    return arrays


RUNNERS = {"run": run_case, "sweep": sweep_case}


def result_arrays(result: summary.Result) -> dict[str, np.ndarray]:
    """Everything numeric of a Result, by ``group/name``: metrics (not wall times), trajectories,
    bases, policy and the summary's numeric leaves (not timing, device or versions)."""
    arrays = {f"metrics/{k}": np.asarray(v) for k, v in result.metrics.items() if k not in SKIPPED_METRICS}
    for group in ("trajectories", "bases", "policy"):
        arrays.update({f"{group}/{k}": np.asarray(v) for k, v in getattr(result, group).items()})
    arrays.update(numeric_leaves("summary", result.summary))
    return arrays


def numeric_leaves(prefix: str, value) -> dict[str, np.ndarray]:
    """Nested dicts/lists -> {``prefix/key/...``: array} of their numeric leaves (strings dropped,
    lists of numbers kept whole, timing, device and versions skipped)."""
    if isinstance(value, dict):
        out = {}
        for key, item in value.items():
            if key not in SKIPPED_SUMMARY and not key.endswith("_time_s"):
                out.update(numeric_leaves(f"{prefix}/{key}", item))
        return out
    if isinstance(value, (list, tuple)) and any(isinstance(item, dict) for item in value):
        out = {}
        for i, item in enumerate(value):
            out.update(numeric_leaves(f"{prefix}/{i}", item))
        return out
    array = np.asarray(value)
    return {prefix: array} if array.dtype.kind in "biuf" else {}


def compute(case: Case) -> dict[str, np.ndarray]:
    return RUNNERS[case.kind](case)


# --------------------------------------------------------------------------------------------
# Comparing.


def max_abs_diff(a: np.ndarray, b: np.ndarray) -> float:
    """Largest |a - b| over the entries that differ (NaN against a number counts as inf)."""
    a, b = a.astype(np.float64), b.astype(np.float64)
    with np.errstate(invalid="ignore"):
        diff = np.abs(a - b)[(a != b) & ~(np.isnan(a) & np.isnan(b))]
    return float(np.max(np.where(np.isnan(diff), np.inf, diff), initial=0.0))


def differences(expected: dict[str, np.ndarray], actual: dict[str, np.ndarray]) -> list[str]:
    """One phrase per recorded array that is missing, of another dtype or shape, or not equal.

    Arrays the code produces beyond the record (a summary key added later) are not differences:
    the record is what must not change. :func:`check` counts them."""
    found = []
    for key in sorted(expected):
        if key not in actual:
            found.append(f"{key} missing")
        elif (expected[key].dtype, expected[key].shape) != (actual[key].dtype, actual[key].shape):
            found.append(f"{key} {expected[key].dtype}{list(expected[key].shape)} -> "
                         f"{actual[key].dtype}{list(actual[key].shape)}")
        elif not np.array_equal(expected[key], actual[key], equal_nan=expected[key].dtype.kind == "f"):
            found.append(f"{key} max abs diff {max_abs_diff(expected[key], actual[key]):.3g}")
    return found


# --------------------------------------------------------------------------------------------
# Commands (host code).


def record(folder: Path, names: list[str], overwrite: bool) -> int:
    """Run the named cases and save NAME.npz each, and their entries in cases.json."""
    targets = [folder / f"{name}.npz" for name in names]
    existing = [str(t) for t in targets if t.exists()]
    if existing and not overwrite:
        print(f"golden: already recorded: {', '.join(existing)} (pass --overwrite to record again)", file=sys.stderr)
        return 2
    folder.mkdir(parents=True, exist_ok=True)
    for name, target in zip(names, targets):
        t0 = time.perf_counter()
        arrays = compute(CASES[name])
        np.savez_compressed(target, **arrays)
        print(f"{name}: recorded {len(arrays)} arrays in {time.perf_counter() - t0:.1f} s", flush=True)
    listed = read_cases(folder) if (folder / CASES_FILE).exists() else {}
    listed.update({name: CASES[name] for name in names})
    payload = {"float64": True, "recorded_with": summary.versions(), "device": summary.device_name(),
               "cases": {name: case._asdict() for name, case in sorted(listed.items())}}
    (folder / CASES_FILE).write_text(json.dumps(payload, indent=2) + "\n")
    return 0


def read_cases(folder: Path) -> dict[str, Case]:
    """The cases recorded in ``folder/cases.json``."""
    raw = json.loads((folder / CASES_FILE).read_text())["cases"]
    return {name: Case(c["kind"], c["config"], tuple(c["overrides"]), c["seeds"], tuple(c["grids"]))
            for name, c in raw.items()}


def check(folder: Path, only: str | None) -> int:
    """Re-run the recorded cases (or one) and compare: 0 if all are bit-identical, else 1."""
    if not (folder / CASES_FILE).is_file():
        print(f"golden: {folder / CASES_FILE}: not found (record first)", file=sys.stderr)
        return 2
    cases = read_cases(folder)
    if only is not None and only not in cases:
        print(f"golden: --only {only}: not a case recorded in {folder} ({', '.join(cases)})", file=sys.stderr)
        return 2
    failed = 0
    for name, case in cases.items():
        if only is None or name == only:
            t0 = time.perf_counter()
            found, n_new = check_case(folder, name, case)
            took = f"{time.perf_counter() - t0:.1f} s" + (f"; {n_new} outputs beyond the record" if n_new else "")
            print(f"{name}: " + (f"identical ({took})" if not found else f"DIFFERS ({took}): " + "; ".join(found)),
                  flush=True)
            failed += bool(found)
    return 1 if failed else 0


def check_case(folder: Path, name: str, case: Case) -> tuple[list[str], int]:
    """Re-run one case and compare it with ``folder/NAME.npz``: (the differences (none: identical),
    the number of outputs that are not in the record)."""
    path = folder / f"{name}.npz"
    if not path.is_file():
        return [f"{path.name} missing"], 0
    with np.load(path) as stored:
        expected = dict(stored)
    actual = compute(case)
    return differences(expected, actual), len(actual.keys() - expected.keys())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("command", choices=("record", "check"))
    parser.add_argument("folder", type=Path, help="folder of the golden results, e.g. benchmarks/golden")
    parser.add_argument("--only", metavar="NAME", help=f"one case: {', '.join(CASES)}")
    parser.add_argument("--overwrite", action="store_true", help="record: replace existing results")
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    if args.command == "record":
        if args.only is not None and args.only not in CASES:
            parser.error(f"--only {args.only}: not a case ({', '.join(CASES)})")
        code = record(args.folder, [args.only] if args.only else list(CASES), args.overwrite)
    else:
        code = check(args.folder, args.only)
    print(f"{args.command}: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return code


if __name__ == "__main__":
    sys.exit(main())
