"""Start points of a search: where the weights (and the basis) of a run come from (``init``).

* ``imitate`` (default): locally weighted regression to the demonstration (``imitation.py``).
* ``zeros``: all weights 0, the initial basis; no demonstration at all (the DMP alone then
  moves from ``task.start`` to ``task.goal`` on its spring-damper).
* a FILE: the weights of an earlier result, with its basis where the file has one:
  a run folder (its ``policy.npz``, seed index 0), a ``tsjax export`` JSON file, or an ``.npz``
  of named arrays ``weights`` [D, M] (or [S, D, M]: seed index 0 is taken) and optionally the
  basis ``centres``, ``widths``, ``log_priors`` [D, K].

The file's numbers are read in the config's DMP (forcing, basis size, phase ...): shapes are
checked, the formulas are the reader's responsibility (an export names its ``formulas``).
Host code: NumPy in, NumPy out.
"""

import json
from pathlib import Path

import numpy as np

from twospace_jax import basis as basis_lib
from twospace_jax import rundir
from twospace_jax.errors import ConfigError


def read(path: Path, n_dofs: int, n_weights: int, n_basis: int) -> tuple[np.ndarray, basis_lib.Basis | None]:
    """The weights [D, M] and basis (None: the file has none) of a start-point file; ConfigError
    naming the file if it is not one of the three kinds or its shapes do not fit."""
    if path.is_dir():
        rundir.require_run_dir(path, (rundir.POLICY,))
        arrays = rundir.read_npz(path / rundir.POLICY)
    elif path.suffix == ".json":
        arrays = _export_arrays(path)
    elif path.suffix == ".npz":
        arrays = rundir.read_npz(path)
    else:
        raise ConfigError(f"init: expected imitate, zeros, a run folder, a .json export or an .npz of weights, "
                          f"got {str(path)!r}")
    arrays = {name: (a[0] if a.ndim == 3 else a) for name, a in arrays.items() if isinstance(a, np.ndarray)}
    sizes = {"D": n_dofs, "M": n_weights, "K": n_basis}
    rundir.check_shapes(path, arrays, {"weights": ("D", "M")}, sizes)
    fields = basis_lib.Basis._fields
    if not any(name in arrays for name in fields):
        return np.asarray(arrays["weights"], float), None
    rundir.check_shapes(path, arrays, {name: ("D", "K") for name in fields}, sizes)
    return np.asarray(arrays["weights"], float), basis_lib.Basis(*(np.asarray(arrays[n], float) for n in fields))


def _export_arrays(path: Path) -> dict[str, np.ndarray]:
    """The weights and basis of a ``tsjax export`` JSON file (``export.document``'s keys)."""
    try:
        doc = json.loads(path.read_text())
        return {"weights": np.asarray(doc["weights"], float),
                **{name: np.asarray(doc["basis"][name], float) for name in basis_lib.Basis._fields}}
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ConfigError(f"init: {path}: not an exported policy ({err})") from None
