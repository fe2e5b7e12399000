"""One program for a comparison: the choices it varies are masks and switches (batch.widen).

float64 (x64 for this module only), the kinematic NAO task, one two-space iteration (an update and
a refit that is accepted): each run of a batch that mixes forcing, basis size, method, covariance
and refit on/off must give what its own dedicated program gives on the same noise. One mixed
batch serves every comparison; each dedicated program is compiled once.
"""

import functools
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import CONFIGS, nao_config

from twospace_jax import basis as basis_lib
from twospace_jax import batch, cli
from twospace_jax import config as config_lib
from twospace_jax import imitation, layout
from twospace_jax import problem as problem_lib
from twospace_jax import programs, twospace, types

BASE = ("pi2.n_updates=6", "pi2.n_rollouts=6", "twospace.n_phases=2", "twospace.n_elites=6",
        "twospace.tolerance=100", "dmp.n_basis=5")  # tolerance: the refit is accepted, its result counts
# Per phase: one iteration is 3 updates and the refit (PI²-CMA's later samples come from an
# adapted Σ with repeated, clipped eigenvalues: its symmetric root is what keeps them equal). The
# covariance run uses the bounded rule: the published, unbounded one's eigenvalues are unclipped, and
# the two programs' rounding grows to 5e-8 of the weights over these updates (measured, issue 24).
N_UPDATES = 3
RTOL = 1e-10
# One run per switch, each differing from the base in one choice (the base: iLWR, 5 functions,
# PI², fixed covariance, refits on).
VARIANTS = {
    "base": (),
    "forcing": ("dmp.forcing=lwr",),
    "n_basis": ("dmp.n_basis=3",),
    "method": ("pi2.method=pibb",),
    "covariance": ("pi2.covariance=adapt", "pi2.covariance_min=0.1", "pi2.covariance_max=1"),
    "refit": ("twospace.refit=off",),
}


@pytest.fixture(scope="module")
def x64():
    with jax.enable_x64(True):
        yield


def quick_jit(spec, refit, n_updates, report_every=0, runs=1):
    """batch.iteration jitted as programs.batched_iteration does (its in-call progress too), but at
    LLVM -O0 on CPU: half the compile time, and the masked and the dedicated programs are compiled alike."""
    options = programs.compiler_options(spec, runs)
    if jax.default_backend() == "cpu":
        options = {**options, "xla_backend_optimization_level": 0}
    report = programs.reporting(report_every) if report_every else None
    return jax.jit(batch.iteration(spec, refit, n_updates, report), compiler_options=options)


@functools.cache
def program(spec, refit):
    """One two-space iteration over a batch, jitted once per spec."""
    return quick_jit(spec, refit, N_UPDATES)


def iterate(problems, spec, hyper=None, state=None):
    """(state, (update logs, refit info, ends)) after one iteration (not a run's last: its refit
    fitted) of the batch of ``problems`` in ``spec``."""
    if hyper is None:
        hyper, state = batch.stacked(problems, 1, spec)
    return program(spec, problems[0].refit)(hyper, problems[0].model, state, jnp.asarray(False))


@pytest.fixture(scope="module")
def problems(x64):
    return {name: problem_lib.prepare(nao_config(*BASE, *extra)) for name, extra in VARIANTS.items()}


@pytest.fixture(scope="module")
def mixed(problems):
    """The batch of every variant as ONE program: its spec, inputs and output."""
    batch_problems = list(problems.values())
    spec = layout.spec_of(batch_problems)
    hyper, state = batch.stacked(batch_problems, 1, spec)
    return spec, hyper, state, iterate(batch_problems, spec, hyper, state)


def own(problem, spec, out, i):
    """Run ``i`` of a batch's output, in ``problem``'s own shapes."""
    state, (logs, info, ends) = jax.tree.map(lambda x: x[i : i + 1], out)
    return batch.narrow_state(state, problem.spec, spec), logs, info, ends


def assert_same(a, b, rtol=RTOL):
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        if jnp.issubdtype(x.dtype, jnp.floating):
            np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=rtol, atol=rtol * max(1.0, float(
                np.max(np.abs(np.asarray(y)[np.isfinite(np.asarray(y))]), initial=0.0))))
        elif not jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_mixed_batch_is_one_widened_program(problems, mixed):
    spec = mixed[0]
    assert spec.search.switchable and spec.task.dmp.forcing == "ilwr" and spec.task.dmp.n_basis == 5
    assert [layout.signature(p.config) for p in problems.values()].count(layout.signature(problems["base"].config)) == 6
    # A batch of one choice keeps its dedicated program (no masks, no switches).
    alone = layout.spec_of([problems["base"]])
    assert alone == problems["base"].spec and not alone.search.switchable


@pytest.mark.parametrize("name", [n for n in VARIANTS if n != "base"] + ["base"])
def test_masked_form_gives_the_dedicated_update(problems, mixed, name):
    """On the same noise (the same seed), the run's state after the updates and the refit, its
    logs and its refit info equal those of its dedicated program, to 1e-10 in float64."""
    spec, _, _, out = mixed
    problem = problems[name]
    i = list(problems).index(name)
    masked = own(problem, spec, out, i)
    dedicated_state, (logs, info, ends) = iterate([problem], layout.spec_of([problem]))
    assert_same(masked, (dedicated_state, logs, info, ends))
    assert bool(info.accepted[0]) == (name != "refit")  # the refit really ran (and counts) when on


def test_refit_off_is_the_call_switch(problems, mixed):
    """``twospace.refit=off`` (a run's traced RefitParams.enabled) keeps what a run's last call
    (no refit fitted) keeps: the same state and update logs, no refit accepted."""
    spec, _, _, out = mixed
    base = problems["base"]
    hyper, state = batch.stacked([base], 1, base.spec)
    last_state, (last_logs, last_info, _) = program(base.spec, base.refit)(hyper, base.model, state, jnp.asarray(True))
    off_state, off_logs, off_info, _ = own(problems["refit"], spec, out, list(problems).index("refit"))
    assert_same((off_state, off_logs), (last_state, last_logs))
    assert not bool(off_info.accepted[0]) and not bool(last_info.accepted[0])


def test_a_masked_basis_function_changes_nothing(problems, mixed):
    """Perturb the 3-function run's two masked functions (centres, widths, log-priors) and its
    masked weights: its costs, update, refit and every other run stay bit for bit the same."""
    spec, hyper, state, out = mixed
    i = list(problems).index("n_basis")
    index = np.setdiff1d(np.arange(spec.task.dmp.n_weights), batch.weight_index(problems["n_basis"].spec.task.dmp,
                                                                               spec.task.dmp))
    basis = state.basis
    basis = basis._replace(centres=basis.centres.at[i, :, 3:].set(0.3), widths=basis.widths.at[i, :, 3:].set(1e-3),
                           log_priors=basis.log_priors.at[i, :, 3:].set(7.0))
    mean = state.pi2.mean.at[i, :, index].set(123.0)
    perturbed = state._replace(basis=basis, pi2=state.pi2._replace(mean=mean))
    changed = iterate(list(problems.values()), spec, hyper, perturbed)
    narrow = lambda o: own(problems["n_basis"], spec, o, i)  # noqa: E731
    assert_same(narrow(changed), narrow(out), rtol=0.0)
    others = [j for j in range(len(problems)) if j != i]
    assert_same(jax.tree.map(lambda x: x[np.array(others)], changed[1]), jax.tree.map(lambda x: x[np.array(others)],
                                                                                       out[1]), rtol=0.0)


def quick(fn):
    """jax.jit at LLVM -O0 on CPU (see quick_jit)."""
    return jax.jit(fn, compiler_options={"xla_backend_optimization_level": 0} if jax.default_backend() == "cpu"
                   else None)


def test_masked_refit_proposes_the_dedicated_basis(problems, mixed):
    """The refit's other weight sources on a masked basis give the dedicated proposal: GMR's
    slopes/offsets for an iLWR run, the trajectory-mode imitation fit for an LWR run (which has
    no offsets to take from GMR)."""
    refit = types.RefitSpec(weight_source="gmr", mode="trajectory")
    spec, hyper, state, _ = mixed
    mask = state.pi2.weight_mask[:, None]
    noise = 20.0 * jax.random.normal(jax.random.key(5), state.elites.params.shape, state.pi2.mean.dtype)
    n_elites = state.elites.costs.shape[-1]
    elites = state.elites._replace(params=state.pi2.mean[:, None] + noise * mask,
                                   costs=jnp.broadcast_to(jnp.arange(n_elites, dtype=noise.dtype), state.elites.costs.shape))
    state = state._replace(elites=elites)
    propose = lambda sp: quick(jax.vmap(lambda h, s: twospace.propose(jax.random.key(1), sp, refit, h, None, s)))  # noqa: E731
    basis, weights, info = propose(spec)(hyper, state)
    for name in ("forcing", "n_basis"):
        problem = problems[name]
        i = list(problems).index(name)
        own_state = batch.narrow_state(jax.tree.map(lambda x: x[i : i + 1], state), problem.spec, spec)
        dedicated = propose(problem.spec)(batch.stack(problem.hyper, 1), own_state)
        k = problem.spec.task.dmp.n_basis
        index = batch.weight_index(problem.spec.task.dmp, spec.task.dmp)
        assert_same((*(x[i : i + 1, :, :k] for x in basis[:3]), weights[i : i + 1][..., index],
                     jax.tree.map(lambda x: x[i : i + 1], info)), (*dedicated[0], *dedicated[1:]))


@pytest.mark.parametrize("name", ["forcing", "n_basis"])
def test_masked_imitation_fits_the_run_own_weights(problems, mixed, name):
    """imitation.fit (the trajectory-mode refit's) on a masked basis gives the run's own LWR or
    iLWR fit of its own functions, and 0 at its masked weights."""
    spec, _, state, _ = mixed
    problem = problems[name]
    i = list(problems).index(name)
    basis = jax.tree.map(lambda x: x[i], state.basis)
    demo = jnp.asarray(problem.demo)
    target = imitation.target_forcing(spec.task.dmp, demo)
    masked = imitation.fit(spec.task.dmp, basis, target, demo[0], demo[-1])
    dedicated = imitation.fit(problem.spec.task.dmp, problem.basis, target, demo[0], demo[-1])
    index = batch.weight_index(problem.spec.task.dmp, spec.task.dmp)
    np.testing.assert_allclose(masked[:, index], dedicated, rtol=RTOL)
    np.testing.assert_array_equal(np.delete(np.asarray(masked), index, axis=1), 0.0)


def test_a_masked_basis_has_no_features_there(x64):
    """The masked basis function gets activation 0 (the softmax is over the active ones only) and
    a run without offsets (LWR) gets offset features 0."""
    basis = basis_lib.init(1, 4)
    mask = jnp.asarray([[1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0]])  # 3 functions, no offsets
    masked = basis_lib.MaskedBasis(*basis, mask)
    s = jnp.linspace(0.0, 1.0, 7)
    plain = basis_lib.Basis(*(x[:, :3] for x in basis))
    np.testing.assert_allclose(basis_lib.features(masked, s, "ilwr")[..., :3], basis_lib.features(plain, s, "lwr"),
                               rtol=1e-14)
    np.testing.assert_array_equal(basis_lib.features(masked, s, "ilwr")[..., 3:], 0.0)


def test_sweep_over_every_switch_compiles_once(tmp_path, capsys, monkeypatch):
    """``tsjax sweep`` over forcing x n_basis x method x covariance x refit (32 settings) is ONE
    program, lowered and compiled once; each setting's run directory holds its own shapes."""
    lowered = []

    class Counting:
        def __init__(self, *args):
            self.jitted = quick_jit(*args)
            self.spec = args[0]

        def lower(self, *args):
            lowered.append(self.spec)
            return self.jitted.lower(*args)

    monkeypatch.setattr(programs, "batched_iteration", Counting)
    monkeypatch.setattr(programs, "folder", lambda: None)  # no saved traced programs: every program is lowered
    out = tmp_path / "sweep"
    argv = ["sweep", str(CONFIGS / "nao.yaml"), "--set", "sim.backend=kinematic", *sum((["--set", o] for o in BASE), []),
            "--grid", "dmp.forcing=lwr,ilwr", "--grid", "dmp.n_basis=3,5", "--grid", "pi2.method=pi2,pibb",
            "--grid", "pi2.covariance=fixed,adapt", "--grid", "twospace.refit=off,on", "--out", str(out)]
    assert cli.main(argv) == 0
    capsys.readouterr()
    assert len(lowered) == 1 and lowered[0].search.switchable
    rows = (out / "sweep.csv").read_text().splitlines()[1:]
    assert len(rows) == 32
    for i in (0, 13, 31):
        setting = out / "settings" / f"{i:03d}"
        cfg = config_lib.load_config(setting / "config.yaml")
        policy = np.load(setting / "policy.npz")
        k = cfg.dmp.n_basis
        assert policy["weights"].shape == (1, 3, k if cfg.dmp.forcing == "lwr" else 2 * k)
        assert policy["centres"].shape == (1, 3, k)
        if not cfg.twospace.refit:
            assert json.loads((setting / "summary.json").read_text())["refits_accepted"] == 0
