"""Demonstrations: loading and validating files, generated ones, and resampling onto the DMP grid.

A demonstration file is CSV (comma or whitespace separated, an optional header line) or NPY, with a
time column (seconds) followed by one column per learned joint, in the order of ``task.joints``.
A CSV header that names the joints maps columns by name instead (any order, extra columns ignored;
the time column is the one named ``time`` or ``t``, else the first). Any sample rate and duration
work: :func:`fit_duration` time-scales the demonstration to the movement, :func:`on_grid`
resamples it. This is host code (NumPy): it runs once, before anything is compiled.
"""

import functools
from pathlib import Path

import numpy as np

from twospace_jax.errors import ConfigError

PACKAGE_DATA = Path(__file__).parent / "data"
KINDS = ("file", "minimum_jerk")  # a file (load) or generated (minimum_jerk)


def resolve(file: str, base_dir: str) -> Path:
    """A demo path: absolute, else relative to the config's folder, else a file shipped in the package."""
    path = Path(file)
    if path.is_absolute():
        return path
    for candidate in (Path(base_dir) / path, PACKAGE_DATA / path):
        if candidate.exists():
            return candidate
    return Path(base_dir) / path


def load(path: Path, n_dofs: int, min_samples: int, joints=()) -> tuple[np.ndarray, np.ndarray]:
    """Read and validate a demonstration of ``n_dofs`` joints named ``joints`` (the names are needed
    only for a CSV header naming columns): returns times [P] (starting at 0) and positions [P, D]."""
    if not path.is_file():
        raise ConfigError(f"demo.file: {path} not found")
    stat = path.stat()
    data = _table(path, stat.st_mtime_ns, stat.st_size, tuple(joints)).copy()
    if data.ndim != 2 or data.shape[0] == 0:
        raise ConfigError(f"{path}: expected a table of rows (time, one value per joint), got shape {data.shape}")
    if data.shape[1] != n_dofs + 1:
        raise ConfigError(
            f"{path}: expected {n_dofs + 1} columns (time + {n_dofs} joints of task.joints), got {data.shape[1]}"
        )
    bad = np.argwhere(~np.isfinite(data))
    if bad.size:
        raise ConfigError(f"{path}: non-finite value in row {bad[0, 0] + 1}, column {bad[0, 1] + 1}")
    if data.shape[0] < min_samples:
        raise ConfigError(f"{path}: {data.shape[0]} samples, need at least {min_samples} (2 per basis function)")
    t = data[:, 0] - data[0, 0]
    steps = np.diff(t)
    if np.any(steps <= 0):
        row = int(np.argmax(steps <= 0)) + 2
        raise ConfigError(f"{path}: time column must increase strictly, row {row} does not")
    return t, data[:, 1:]


def _by_name(path: Path, header: list[str] | None, data: np.ndarray, joints) -> np.ndarray:
    """The time column and the columns of ``joints``, in that order, when the header names every
    one of them; the table as it is when there is no header (columns in task.joints order).
    A header that names none of them is refused: its columns may be in any order."""
    named = [j for j in joints if header and j in header]
    if not named and header and joints:
        raise ConfigError(f"{path}: the header {header} names none of task.joints {list(joints)}; name the "
                          "joint columns in it, or remove the header line to take the columns in task.joints order")
    if not named:
        return data
    missing = [j for j in joints if j not in named]
    if missing:
        raise ConfigError(f"{path}: the header names joints {named} but not {missing} of task.joints")
    lower = [h.lower() for h in header]
    time = next((lower.index(k) for k in ("time", "t") if k in lower), 0)
    if len(header) != data.shape[1]:
        raise ConfigError(f"{path}: the header names {len(header)} columns, the rows have {data.shape[1]}")
    return data[:, [time] + [header.index(j) for j in joints]]


def check_ranges(path: Path, x: np.ndarray, joints, ranges) -> None:
    """ConfigError naming the file, row and joint of the first sample outside its joint's range
    (the robot cannot be there; its references would be clipped to the range)."""
    for j, (name, (lo, hi)) in enumerate(zip(joints, ranges)):
        outside = np.flatnonzero((x[:, j] < lo) | (x[:, j] > hi))
        if outside.size:
            row = int(outside[0])
            raise ConfigError(f"{path}: row {row + 1}: {name} = {x[row, j]:g} is outside its range [{lo:g}, {hi:g}]")


_MS_RATIO = 100  # a time column ending this many times past T, and near T once divided by 1000, is in ms


def check_seconds(path: Path, t: np.ndarray, duration: float) -> None:
    """ConfigError for a time column that looks like milliseconds (a 4950 s demonstration of a
    5 s movement), which :func:`fit_duration` would otherwise compress x0.001 without a word."""
    if t[-1] > _MS_RATIO * duration and duration / 10 <= t[-1] / 1000 <= 10 * duration:
        raise ConfigError(f"{path}: the time column ends at {t[-1]:g}, {t[-1] / duration:.0f}x the movement's "
                          f"T = {duration:g} s: is it in milliseconds? give it in seconds "
                          f"(a {t[-1] / 1000:g} s demonstration)")


def fit_duration(t: np.ndarray, duration: float, dt: float) -> tuple[np.ndarray, float]:
    """Times scaled to end at T when the demonstration is longer than the movement (a recording
    of any duration: compressed), or ends clearly short of it: more than one DMP step and one of
    its own sample intervals before T (holding its last sample that long would teach the DMP to
    stand still: stretched). Returns (times, scale); scale 1: unchanged."""
    interval = t[-1] / (t.size - 1)
    if t[-1] <= duration + 1e-9 and duration - t[-1] <= dt + interval + 1e-9:
        return t, 1.0
    scale = duration / t[-1]
    return t * scale, float(scale)


@functools.lru_cache(maxsize=16)
def _table(path: Path, mtime_ns: int, size: int, joints: tuple[str, ...]) -> np.ndarray:
    """The file's table, columns in ``joints``' order where a CSV header names them: read once per
    version of the file (``mtime_ns``, ``size``), although a config (its task.start / task.goal
    defaults) and the problem built from it both load it."""
    del mtime_ns, size  # the cache key: a changed file is read again
    if path.suffix == ".npy":
        return _read_npy(path)
    data = _read_csv(path)  # first: it names the file if it is not text
    return _by_name(path, _csv_header(path), data, joints)


def _read_npy(path: Path) -> np.ndarray:
    try:
        data = np.load(path, allow_pickle=False)
    except (ValueError, OSError) as err:
        raise ConfigError(f"{path}: not a readable .npy array ({err})") from None
    if not np.issubdtype(data.dtype, np.number):
        raise ConfigError(f"{path}: expected a numeric array, got dtype {data.dtype}")
    return np.asarray(data, dtype=np.float64)


def _read_csv(path: Path) -> np.ndarray:
    try:
        lines = path.read_text().splitlines()
    except UnicodeDecodeError:
        raise ConfigError(f"{path}: not a text file (expected CSV or .npy)") from None
    rows = []
    for number, line in enumerate(lines, start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        cells = [c for c in line.replace(",", " ").split()]
        try:
            rows.append([float(c) for c in cells])
        except ValueError:
            if not rows and number == _first_content_line(lines):
                continue  # a header line
            raise ConfigError(f"{path}: line {number} is not numeric: {line[:60]!r}") from None
    if not rows:
        raise ConfigError(f"{path}: no data rows")
    widths = {len(r) for r in rows}
    if len(widths) != 1:
        raise ConfigError(f"{path}: rows have different numbers of columns {sorted(widths)}")
    return np.array(rows, dtype=np.float64)


def _csv_header(path: Path) -> list[str] | None:
    """The cells of a CSV's header line (its first content line, when not numeric), else None.
    Called after :func:`_read_csv` has checked that the file is readable text."""
    lines = path.read_text().splitlines()
    number = _first_content_line(lines)
    cells = lines[number - 1].replace(",", " ").split() if number else []
    try:
        [float(c) for c in cells]
        return None
    except ValueError:
        return cells


def _first_content_line(lines) -> int:
    for number, line in enumerate(lines, start=1):
        if line.strip() and not line.strip().startswith("#"):
            return number
    return 0


def minimum_jerk(start, goal, duration: float, n_samples: int) -> tuple[np.ndarray, np.ndarray]:
    """Minimum-jerk movement x0 + (g - x0)(10u^3 - 15u^4 + 6u^5), sampled at n_samples times in [0, T]."""
    t = np.linspace(0.0, duration, n_samples)
    u = t / duration
    shape = 10 * u**3 - 15 * u**4 + 6 * u**5
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    return t, start + (goal - start) * shape[:, None]


def human_like(start, goal, *, n_samples: int = 100, dt: float = 0.05, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A deterministic, human-looking point-to-point movement (how the shipped demos were made).

    Each joint follows a minimum-jerk profile through a time warp (an earlier velocity peak, as
    in human reaching), starts a little later than the previous joint, takes a slightly different
    time, and carries a smooth bump and a faint tremor that vanish at both ends. The movement
    ends at rest on the goal before the last sample. Not minimum-jerk exact, and not planned
    through any via-point.
    """
    rng = np.random.default_rng(seed)
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    t = np.arange(n_samples) * dt
    end = t[-1]
    x = np.empty((n_samples, start.size))
    for j in range(start.size):
        onset = 0.08 * end * j / max(start.size - 1, 1) + rng.uniform(0.0, 0.03) * end
        length = (0.82 + rng.uniform(-0.04, 0.04)) * end
        u = np.clip((t - onset) / length, 0.0, 1.0)
        k = 0.9 + rng.uniform(-0.2, 0.2)
        warped = (1 - np.exp(-k * u)) / (1 - np.exp(-k))
        shape = 10 * warped**3 - 15 * warped**4 + 6 * warped**5
        window = np.sin(np.pi * u) ** 2
        bump = rng.uniform(0.04, 0.09) * rng.choice([-1.0, 1.0]) * window
        tremor = 0.004 * window * np.sin(2 * np.pi * rng.uniform(1.5, 2.5) * t + rng.uniform(0, 2 * np.pi))
        x[:, j] = start[j] + (goal[j] - start[j]) * shape + bump + tremor
    return t, x


def on_grid(t: np.ndarray, x: np.ndarray, duration: float, n_steps: int) -> np.ndarray:
    """Resample a demonstration onto the DMP grid t_n = n T / N, n = 0..N ([N + 1, D]).

    Linear interpolation; past its last sample the demonstration is held at its final value.
    """
    grid = np.linspace(0.0, duration, n_steps + 1)
    return np.stack([np.interp(grid, t, x[:, j]) for j in range(x.shape[1])], axis=1)
