"""Start points of a search: where the weights (and the basis) of a run come from (``init``).

* ``imitate`` (default): locally weighted regression to the demonstration (``imitation.py``).
* ``zeros``: all weights 0, the initial basis; no demonstration at all (the DMP alone then
  moves from ``task.start`` to ``task.goal`` on its spring-damper).
* a FILE: the weights of an earlier result, with its basis where the file has one:
  a run folder (its ``policy.npz``, seed index 0), a ``tsjax export`` JSON file, or an ``.npz``
  of named arrays ``weights`` [D, M] (or [S, D, M]: seed index 0 is taken) and optionally the
  basis ``centres``, ``widths``, ``log_priors`` [D, K].

The file's numbers are read in the config's DMP (forcing, basis size, phase ...): shapes are
checked, and the joints where the file names them (a run folder, an export), and that every number
is finite; the formulas are the reader's responsibility (an export names its ``formulas``).
Host code: NumPy in, NumPy out.
"""

import json
from pathlib import Path

import numpy as np

from twospace_jax import basis as basis_lib
from twospace_jax import rundir
from twospace_jax.errors import ConfigError


def read(path: Path, joints: tuple[str, ...], n_weights: int, n_basis: int
         ) -> tuple[np.ndarray, basis_lib.Basis | None]:
    """The weights [D, M] and basis (None: the file has none) of a start-point file for the task's
    ``joints`` (D of them); ConfigError naming the file if it is not one of the three kinds, its
    shapes do not fit, it was learned for other joints (a run folder's ``task.joints``, an
    export's ``joints``), or a number is not finite (a basis width not positive)."""
    named = None  # the joints the file says it was learned for (an .npz says none)
    if path.is_dir():
        rundir.require_run_dir(path, (rundir.POLICY,))
        arrays = rundir.read_npz(path / rundir.POLICY)
        named = rundir.read_config(path / rundir.CONFIG)["task"]["joints"]
    elif path.suffix == ".json":
        arrays, named = _export_arrays(path)
    elif path.suffix == ".npz":
        arrays = rundir.read_npz(path)
    else:
        raise ConfigError(f"init: expected imitate, zeros, a run folder, a .json export or an .npz of weights, "
                          f"got {str(path)!r}")
    if named is not None and list(named) != list(joints):
        raise ConfigError(f"init: {path}: learned for the joints {list(named)}, expected task.joints {list(joints)}")
    arrays = {name: (a[0] if a.ndim == 3 else a) for name, a in arrays.items() if isinstance(a, np.ndarray)}
    sizes = {"D": len(joints), "M": n_weights, "K": n_basis}
    rundir.check_shapes(path, arrays, {"weights": ("D", "M")}, sizes)
    fields = basis_lib.Basis._fields
    has_basis = any(name in arrays for name in fields)
    if has_basis:
        rundir.check_shapes(path, arrays, {name: ("D", "K") for name in fields}, sizes)
    for name in ("weights", *(fields if has_basis else ())):
        _check_finite(path, name, np.asarray(arrays[name], float), positive=name == "widths")
    weights = np.asarray(arrays["weights"], float)
    return weights, basis_lib.Basis(*(np.asarray(arrays[n], float) for n in fields)) if has_basis else None


def _check_finite(path: Path, name: str, array: np.ndarray, positive: bool = False) -> None:
    """ConfigError naming the file, the array and the first bad entry unless every number of
    ``array`` is finite (and, where ``positive``, above 0)."""
    bad = ~np.isfinite(array) | ((array <= 0) if positive else False)
    if bad.any():
        at = tuple(int(i) for i in np.argwhere(bad)[0])
        expected = "finite numbers above 0" if positive else "finite numbers"
        raise ConfigError(f"init: {path}: array {name!r} holds {float(array[at])!r} at {list(at)} "
                          f"({int(bad.sum())} such); expected {expected}")


def _export_arrays(path: Path) -> tuple[dict[str, np.ndarray], list]:
    """The weights and basis of a ``tsjax export`` JSON file (``export.document``'s keys), and its joints."""
    try:
        doc = json.loads(path.read_text())
        arrays = {"weights": np.asarray(doc["weights"], float),
                  **{name: np.asarray(doc["basis"][name], float) for name in basis_lib.Basis._fields}}
        return arrays, list(doc["joints"])
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ConfigError(f"init: {path}: not an exported policy ({err})") from None
