"""Gaussian mixtures with full covariances: K-means++ seeding, EM, GMR, and a mixture as a DMP basis.

Everything here is a pure function of arrays with static sizes (``n_components``, ``n_iter``), so
it jits and vmaps: one ``jax.vmap`` fits one mixture per joint, another one per seed.

EM for a weighted sample {(x_i, w_i)} (Dempster, Laird & Rubin 1977; Bishop, PRML §9.2.2), with
w_i >= 0 normalised to sum to 1:

* E-step, in log space, with ``l_ik = log pi_k + log N(x_i; mu_k, Sigma_k)``:
  ``log r_ik = l_ik - logsumexp_j l_ij``.
* M-step, with ``N_k = sum_i w_i r_ik``:
  ``pi_k = N_k``,  ``mu_k = sum_i w_i r_ik x_i / N_k``,
  ``Sigma_k = sum_i w_i r_ik (x_i - mu_k)(x_i - mu_k)^T / N_k + cov_floor * I``.

Names: a ``weights`` argument holds the per-point weights w_i; ``GMM.weights`` holds the mixing
proportions pi_k (both names are fixed by DESIGN §4; inside, ``proportions`` and ``w``).

Per-point weights multiply the responsibilities, so a point of weight 0 has no influence at all
(it is never a K-means++ seed either), and a weight of 2 counts like a duplicated point.

Failures are values, never NaN:

* Non-finite points or weights, and negative weights, are given weight 0. If no weight is left,
  every point gets the same weight and ``FitInfo.degenerate`` is set.
* An *empty* component (``N_k`` below 10 machine epsilons of the total weight, e.g. one seeded far
  from the data, or a duplicate seed at initialisation) is **re-seeded**: its mean moves to the
  worst-explained positive-weight point (lowest log-density under the current mixture; the j-th
  empty component takes the j-th worst point), its covariance becomes the weight-averaged
  covariance of the non-empty components, its proportion 1/C (then all are renormalised).
  Re-seeding lets a component that would otherwise stay dead explain something; an iteration that
  re-seeds may lower the log-likelihood (ordinary EM iterations never do). ``FitInfo.n_empty``
  counts the components that were re-seeded at least once.
* Covariances are symmetrised and floored (``+ cov_floor * I``); should rounding still leave one
  that is not positive definite (Cholesky fails), its off-diagonal part is dropped, which is always
  positive definite because the diagonal is at least the floor.
* ``FitInfo.degenerate`` flags data with fewer distinct positive-weight points than components,
  all points equal (also for one component), or no positive weight. The fit is still finite:
  coincident components sit on the distinct points with floor-sized covariances.

GMR (Calinon et al. 2007; the paper's Sec. 4, step 5 of its Fig. 2), input dimension 0 (phase s),
output dimension 1 (forcing f): ``E[f | s] = sum_k h_k(s) (mu_k^f + Sigma_k^fs / Sigma_k^ss
(s - mu_k^s))`` with ``h_k(s) ∝ pi_k N(s; mu_k^s, Sigma_k^ss)``. ``to_basis`` turns a mixture into
the normalised-Gaussian iLWR basis whose forcing equals that regression.

Masked components (``active``, traced [C] of :func:`fit_with_info` and :func:`to_basis`): a batch of
refits with different component counts runs with the largest C; the inactive components are never
seeded, get no responsibility, are never re-seeded and sort last, so the active ones are fitted as
a mixture of their own count would be (the same random draws: see :func:`_kmeans_plus_plus`).
"""

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax
from jaxtyping import Array, Bool, Float, Int, Key

# Full-precision products: on GPUs the default for float32 may be TF32 (~3 digits), which would
# bias the M-step sums and break the monotone EM guarantee.
_EXACT = lax.Precision.HIGHEST


class GMM(NamedTuple):
    """A Gaussian mixture with full covariances (a pytree; vmap adds leading axes)."""

    weights: Float[Array, "components"]  # mixing proportions, sum 1 (the name DESIGN §4 fixes)
    means: Float[Array, "components dim"]
    covariances: Float[Array, "components dim dim"]  # symmetric positive definite


class FitInfo(NamedTuple):
    """Diagnostics of one EM run."""

    log_likelihood: Float[Array, "iterations"]  # weighted mean log-density after each iteration
    n_empty: Int[Array, ""]  # components re-seeded (empty) at least once, initialisation included
    degenerate: Bool[Array, ""]  # fewer distinct points than components, all equal, or no weight


class GMRBasis(NamedTuple):
    """A mixture as an iLWR basis (``to_basis``), sorted by centre. Unpacks like a plain tuple."""

    centres: Float[Array, "components"]
    widths: Float[Array, "components"]
    log_priors: Float[Array, "components"]
    slopes: Float[Array, "components"]
    offsets: Float[Array, "components"]


def _float_dtype(x) -> jnp.dtype:
    # float32 stays float32 and float64 stays float64; integers become the default float.
    return jnp.result_type(float, jnp.asarray(x).dtype)


def _prepare(
    x: Float[Array, "points dim"], point_weights: Float[Array, "points"] | None
) -> tuple[Float[Array, "points dim"], Float[Array, "points"], Bool[Array, ""]]:
    """Sanitised data, point weights normalised to sum 1, and whether no positive weight was left."""
    dtype = _float_dtype(x)
    x = jnp.asarray(x, dtype)
    n_points = x.shape[0]
    w = jnp.ones(n_points, dtype) if point_weights is None else jnp.asarray(point_weights, dtype)
    finite_x = jnp.all(jnp.isfinite(x), axis=-1)
    w = jnp.where(finite_x & jnp.isfinite(w) & (w > 0), w, 0.0)
    # Zeros instead of inf/NaN so that 0 * x stays 0 in every weighted sum.
    x = jnp.where(finite_x[:, None], x, 0.0)
    # Scale by the largest weight first so that huge weights cannot overflow the sum.
    w = w / jnp.maximum(jnp.max(w), jnp.finfo(dtype).tiny)
    total = jnp.sum(w)
    no_weight = total <= 0
    w = jnp.where(no_weight, 1.0 / n_points, w / jnp.where(no_weight, 1.0, total))
    return x, w, no_weight


def _sq_dist(x: Float[Array, "points dim"], c: Float[Array, "dim"]) -> Float[Array, "points"]:
    return jnp.sum((x - c) ** 2, axis=-1)


def _n_distinct(
    x: Float[Array, "points dim"], w: Float[Array, "points"], cap: int
) -> Int[Array, ""]:
    """Number of distinct positive-weight points, counted up to ``cap`` (farthest-point traversal).

    O(P cap d) instead of the O(P²) pairwise comparison: each step visits the point farthest from
    those visited; it is new exactly when some positive-weight point is not yet covered.
    """
    positive = w > 0
    d2 = jnp.where(positive, _sq_dist(x, x[jnp.argmax(w)]), 0.0)

    def body(_, carry):
        count, d2 = carry
        far = jnp.argmax(d2)
        count = count + (d2[far] > 0).astype(count.dtype)
        return count, jnp.minimum(d2, jnp.where(positive, _sq_dist(x, x[far]), 0.0))

    count, _ = lax.fori_loop(1, cap, body, (jnp.asarray(1, jnp.int32), d2))
    return count


def kmeans_plus_plus(
    key: Key[Array, ""],
    x: Float[Array, "points dim"],
    n_components: int,
    weights: Float[Array, "points"] | None = None,
    *,
    n_local_trials: int | None = None,
) -> Float[Array, "components dim"]:
    """Greedy K-means++ seeds (Arthur & Vassilvitskii 2007): weighted D² sampling.

    For each centre, ``n_local_trials`` (static; default 2 + floor(log C), as scikit-learn)
    candidates are drawn ∝ w_i D_i² (D_i: distance to the nearest centre so far; for the first
    centre ∝ w_i) and the one that most lowers the weighted potential sum_i w_i D_i² is kept.
    Greedy trials make a second seed inside an already covered cluster much less likely, which a
    fixed EM budget cannot always repair (measured: 16 of 20 seeds found a 3-cluster test mixture
    with one trial, 20 of 20 with the default).

    A weight-0 point is never chosen (draws invert the CDF of the weights, to which it adds
    nothing). When every positive-weight point is already a centre (fewer distinct points than
    components) the remaining centres are drawn ∝ w_i, i.e. they duplicate existing ones.
    x: ``[P, d]``; weights: ``[P]`` or None. Returns ``[C, d]`` centres, all of them data points.
    """
    x, w, _ = _prepare(x, weights)
    return _kmeans_plus_plus(key, x, w, n_components, n_local_trials)


def _kmeans_plus_plus(
    key: Key[Array, ""],
    x: Float[Array, "points dim"],
    w: Float[Array, "points"],
    n_components: int,
    n_local_trials: int | None,
    active: Bool[Array, "components"] | None = None,
) -> Float[Array, "components dim"]:
    """``kmeans_plus_plus`` on prepared data (``_prepare``); ``active``: seed those only (see
    :func:`_masked_uniforms`), the others' centres are placeholders."""
    if n_local_trials is None:
        n_local_trials = 2 + int(math.log(n_components))
    # All uniforms up front, then inverse-CDF draws: one random call instead of one per seed.
    if active is None:
        u, trial_ok = jax.random.uniform(key, (n_components, n_local_trials), x.dtype), None
    else:
        u, trial_ok = _masked_uniforms(key, active, n_local_trials, x.dtype)
    big = jnp.finfo(x.dtype).max

    def body(i, carry):
        centres, d2 = carry
        # Scaled to [0, 1] before multiplying so that w D² cannot underflow for small weights.
        # The scale comes from positive-weight points only, so that far-away weight-0 points do
        # not even change the rounding of the draw. Before the first centre D² = big everywhere,
        # so the first draw is ∝ w.
        d2_max = jnp.max(jnp.where(w > 0, d2, 0.0))
        p = w * (d2 / jnp.maximum(d2_max, jnp.finfo(x.dtype).tiny))
        trials = _draw(jnp.where(jnp.any(p > 0), p, w), u[i])
        d2_trials = jnp.minimum(d2, jnp.sum((x[None] - x[trials][:, None]) ** 2, axis=-1))  # [T, P]
        potential = jnp.matmul(d2_trials, w, precision=_EXACT)
        if active is None:
            best = jnp.argmin(potential)
            return centres.at[i].set(x[trials[best]]), d2_trials[best]
        best = jnp.argmin(jnp.where(trial_ok[i], potential, jnp.inf))  # trials past the run's count: none
        return centres.at[i].set(x[trials[best]]), jnp.where(active[i], d2_trials[best], d2)

    init = (jnp.zeros((n_components, x.shape[1]), x.dtype), jnp.full(x.shape[0], big))
    centres, _ = lax.fori_loop(0, n_components, body, init)
    return centres


def _masked_uniforms(
    key: Key[Array, ""], active: Bool[Array, "components"], n_trials: int, dtype
) -> tuple[Float[Array, "components trials"], Bool[Array, "components trials"]]:
    """The uniforms [C, T] a fit of the ``active`` count K of components draws (K x T(K), T(K) =
    2 + floor(log K) trials), laid out in the [C, T(C)] grid, and which trials are real.

    With ``jax_threefry_partitionable`` (JAX's default) the first K T(K) values of a longer draw
    are the shorter draw's, row-major: the active components see the dedicated fit's trials.
    """
    n_active = jnp.sum(active)
    trials = 2 + jnp.floor(jnp.log(n_active.astype(dtype))).astype(jnp.int32)
    flat = jax.random.uniform(key, (active.size * n_trials,), dtype)
    row, col = jnp.arange(active.size)[:, None], jnp.arange(n_trials)[None, :]
    return flat[jnp.minimum(row * trials + col, flat.size - 1)], active[:, None] & (col < trials)


def _draw(p: Float[Array, "points"], u: Float[Array, "draws"]) -> Int[Array, "draws"]:
    """Indices drawn ∝ p (p >= 0, some p > 0) by inverting the CDF at uniforms u in [0, 1).

    A point with p = 0 adds nothing to the CDF, so it can never be drawn, not even by rounding:
    should u * total round up to the total, the last point with p > 0 is taken.
    """
    cdf = jnp.cumsum(p)
    # compare_all: one [draws, P] comparison, no sequential binary search (cheaper to compile).
    idx = jnp.searchsorted(cdf, u * cdf[-1], side="right", method="compare_all")
    last_positive = p.shape[0] - 1 - jnp.argmax((p > 0)[::-1])
    return jnp.minimum(idx, last_positive)


def _component_log_prob(
    gmm: GMM, x: Float[Array, "points dim"]
) -> Float[Array, "points components"]:
    """log N(x_i; mu_k, Sigma_k) ``[P, C]`` via Cholesky factors L_k: ``|L_k^-1 (x - mu_k)|²``."""
    dim = x.shape[-1]
    if dim == 2:
        return _component_log_prob_2d(gmm, x)
    chol = jnp.linalg.cholesky(gmm.covariances)  # [C, d, d]
    # Invert the small [d, d] factor and multiply, rather than a triangular solve with P
    # right-hand sides: inside a lax loop on CPU that solve is ~100x slower than the matmul.
    eye = jnp.broadcast_to(jnp.eye(dim, dtype=chol.dtype), chol.shape)
    chol_inv = jax.scipy.linalg.solve_triangular(chol, eye, lower=True)  # [C, d, d]
    diff = x[None, :, :] - gmm.means[:, None, :]  # [C, P, d]
    z = jnp.einsum("cij,cpj->cpi", chol_inv, diff, precision=_EXACT)  # L^-1 (x - mu)
    maha = jnp.sum(z**2, axis=-1)  # [C, P]
    log_det = 2.0 * jnp.sum(jnp.log(jnp.diagonal(chol, axis1=-2, axis2=-1)), axis=-1)  # [C]
    log_n = -0.5 * (dim * jnp.log(2.0 * jnp.pi) + log_det[:, None] + maha)
    return log_n.T


def _component_log_prob_2d(gmm: GMM, x: Float[Array, "points 2"]) -> Float[Array, "points components"]:
    """The 2-D case (the basis refit's (s, f) points) in closed form: no factorisation, no solve.

    With Sigma = [[a, b], [b, c]]: det = ac - b^2 and the Mahalanobis distance is
    (c dx^2 - 2 b dx dy + a dy^2) / det. Several times faster than the Cholesky path on CPU.
    """
    a = gmm.covariances[:, 0, 0]
    b = gmm.covariances[:, 0, 1]
    c = gmm.covariances[:, 1, 1]
    det = jnp.maximum(a * c - b * b, jnp.finfo(a.dtype).tiny)
    dx = x[:, 0, None] - gmm.means[None, :, 0]  # [P, C]
    dy = x[:, 1, None] - gmm.means[None, :, 1]
    maha = (c * dx * dx - 2.0 * b * dx * dy + a * dy * dy) / det
    return -0.5 * (2.0 * jnp.log(2.0 * jnp.pi) + jnp.log(det) + maha)


def _log_proportions(proportions: Float[Array, "components"]) -> Float[Array, "components"]:
    # A component of proportion 0 gets a very negative but finite log: -inf would give NaN
    # responsibilities for a point that every component rejects.
    return jnp.log(jnp.maximum(proportions, jnp.finfo(proportions.dtype).tiny))


def _e_step(
    gmm: GMM, x: Float[Array, "points dim"], active: Bool[Array, "components"] | None = None
) -> tuple[Float[Array, "points components"], Float[Array, "points"]]:
    """Responsibilities r_ik and per-point log-densities log p(x_i), in log space (an inactive
    component: responsibility exactly 0)."""
    big = jnp.sqrt(jnp.finfo(x.dtype).max)
    log_joint = _component_log_prob(gmm, x) + _log_proportions(gmm.weights)
    # A point so far away that its Mahalanobis distance overflows is "very unlikely", not NaN.
    log_joint = jnp.nan_to_num(log_joint, nan=-big, neginf=-big, posinf=big)
    if active is not None:
        log_joint = jnp.where(active, log_joint, -jnp.inf)
    log_p = jax.nn.logsumexp(log_joint, axis=-1)
    return jnp.exp(log_joint - log_p[:, None]), log_p


def _m_step(
    resp: Float[Array, "points components"],
    x: Float[Array, "points dim"],
    w: Float[Array, "points"],
    badness: Float[Array, "points"],
    cov_floor: Float[Array, ""],
    active: Bool[Array, "components"] | None = None,
) -> tuple[GMM, Bool[Array, "components"]]:
    """Weighted M-step with floored covariances and re-seeding of empty components.

    ``badness`` ranks the points for re-seeding (higher = worse explained); ``w`` sums to 1.
    ``active``: the inactive components are never empty (never re-seeded) and get proportion 0.
    """
    n_points, dim = x.shape
    n_components = resp.shape[1]
    dtype = x.dtype
    eye = jnp.eye(dim, dtype=dtype)

    r = resp * w[:, None]  # [P, C]
    nk = jnp.sum(r, axis=0)  # [C], sums to 1
    empty = nk < 10.0 * jnp.finfo(dtype).eps
    if active is not None:
        empty = empty & active
    # r / N_k is a convex combination, so it stays bounded even for a nearly empty component.
    r_norm = r / jnp.maximum(nk, jnp.finfo(dtype).tiny)
    means = jnp.matmul(r_norm.T, x, precision=_EXACT)  # [C, d]
    diff = x[None, :, :] - means[:, None, :]  # [C, P, d]; two-pass form avoids cancellation
    if dim == 2:  # the refit's (s, f) points: three weighted sums, no batched matmul
        dx, dy = diff[..., 0], diff[..., 1]
        rt = r_norm.T
        sxx, sxy, syy = (jnp.sum(rt * a * b, axis=-1) for a, b in ((dx, dx), (dx, dy), (dy, dy)))
        cov = jnp.stack([jnp.stack([sxx, sxy], -1), jnp.stack([sxy, syy], -1)], -2)
    else:
        cov = jnp.einsum("pc,cpi,cpj->cij", r_norm, diff, diff, precision=_EXACT)
    cov = 0.5 * (cov + jnp.swapaxes(cov, -1, -2)) + cov_floor * eye

    # Re-seed empty components, the j-th empty one at the j-th worst-explained positive point.
    n_worst = min(n_components, n_points)
    worst = _largest(jnp.where(w > 0, badness, jnp.finfo(dtype).min), n_worst)
    # rank_k = number of empty components before k (a tiny matmul compiles faster than cumsum).
    before = jnp.tril(jnp.ones((n_components, n_components), jnp.int32), -1)
    rank = jnp.minimum(before @ empty.astype(jnp.int32), n_worst - 1)
    seed = worst[rank]
    seed = jnp.where(w[seed] > 0, seed, worst[0])  # fewer positive points than components
    keep = jnp.where(empty, 0.0, nk)
    pooled = jnp.einsum("c,cij->ij", keep, cov, precision=_EXACT)
    pooled = pooled / jnp.maximum(jnp.sum(keep), jnp.finfo(dtype).tiny)
    means = jnp.where(empty[:, None], x[seed], means)
    cov = jnp.where(empty[:, None, None], pooled, cov)
    if active is None:
        proportions = jnp.where(empty, 1.0 / n_components, nk)
    else:
        proportions = jnp.where(active, jnp.where(empty, 1.0 / jnp.sum(active), nk), 0.0)
    proportions = proportions / jnp.sum(proportions)

    # Rounding can still make a near-singular covariance indefinite: fall back to its diagonal,
    # which is positive definite because every diagonal entry is at least the floor.
    if dim == 2:  # closed form: a 2x2 symmetric matrix is positive definite iff a > 0 and det > 0
        chol_ok = (cov[:, 0, 0] > 0) & (cov[:, 0, 0] * cov[:, 1, 1] - cov[:, 0, 1] ** 2 > 0)
    else:
        chol_ok = jnp.all(jnp.isfinite(jnp.linalg.cholesky(cov)), axis=(-2, -1))
    diagonal = jnp.diagonal(cov, axis1=-2, axis2=-1)[:, :, None] * eye
    cov = jnp.where(chol_ok[:, None, None], cov, diagonal)
    return GMM(proportions, means, cov), empty


def _largest(score: Float[Array, "points"], k: int) -> Int[Array, "k"]:
    """Indices of the ``k`` (static) largest finite scores, largest first, ties by lower index.

    What ``lax.top_k`` returns, by ``k`` argmax passes (a taken point drops to -inf, below every
    finite score). Inside a larger CPU program XLA lowers ``top_k`` to a full sort of the points
    (measured: 1.4 ms of a 2.1 ms M-step on 3 x 2000 points); ``k`` reductions are 20x cheaper.
    """
    picks = []
    for _ in range(k):
        j = jnp.argmax(score)
        picks.append(j)
        score = score.at[j].set(-jnp.inf)
    return jnp.stack(picks).astype(jnp.int32)


def _effective_floor(cov_floor, dtype) -> Float[Array, ""]:
    # A zero floor would let all-equal data give a singular covariance (log det = -inf).
    return jnp.maximum(jnp.asarray(cov_floor, dtype), jnp.sqrt(jnp.finfo(dtype).tiny))


def _run_em(
    resp: Float[Array, "points components"],
    badness: Float[Array, "points"],
    x: Float[Array, "points dim"],
    w: Float[Array, "points"],
    n_steps: int,
    cov_floor: Float[Array, ""],
    active: Bool[Array, "components"] | None = None,
) -> tuple[GMM, Float[Array, "steps"], Bool[Array, "components"]]:
    """``n_steps`` rounds of M-step then E-step, starting from responsibilities ``resp``.

    Returns the mixture of the last M-step, the weighted mean log-likelihood after each round and
    which components were ever empty. Data are prepared (``_prepare``) and centred.
    """
    n_points, dim = x.shape
    n_components = resp.shape[1]

    def step(carry, _):
        _, resp, badness, ever_empty = carry
        gmm, empty = _m_step(resp, x, w, badness, cov_floor, active)
        resp, log_p = _e_step(gmm, x, active)
        return (gmm, resp, -log_p, ever_empty | empty), jnp.sum(w * log_p)

    placeholder = GMM(
        jnp.zeros(n_components, x.dtype),
        jnp.zeros((n_components, dim), x.dtype),
        jnp.zeros((n_components, dim, dim), x.dtype),
    )
    ever_empty = jnp.zeros(n_components, bool)
    (gmm, _, _, ever_empty), trace = lax.scan(
        step, (placeholder, resp, badness, ever_empty), None, length=n_steps
    )
    return gmm, trace, ever_empty


def _centre(x: Float[Array, "points dim"], w: Float[Array, "points"]) -> Float[Array, "dim"]:
    """A positive-weight data point to work relative to.

    EM runs on x - x_ref: sums of weighted points then lose no precision to a large offset from the
    origin, and data that are all equal stay exactly equal (the fitted means are exact).
    """
    return x[jnp.argmax(w)]


def _info(
    trace: Float[Array, "iterations"],
    ever_empty: Bool[Array, "components"],
    x: Float[Array, "points dim"],
    w: Float[Array, "points"],
    no_weight: Bool[Array, ""],
    active: Bool[Array, "components"] | None = None,
) -> FitInfo:
    cap = max(ever_empty.shape[0], 2)  # "all points equal" is degenerate even for one component
    # Counted up to the static cap, compared with the active count: fewer distinct points than it.
    needed = cap if active is None else jnp.maximum(jnp.sum(active), 2)
    degenerate = no_weight | (_n_distinct(x, w, cap) < needed)
    return FitInfo(trace, jnp.sum(ever_empty).astype(jnp.int32), degenerate)


def em(
    gmm: GMM,
    x: Float[Array, "points dim"],
    n_iter: int,
    weights: Float[Array, "points"] | None = None,
    *,
    cov_floor: float = 1e-6,
) -> tuple[GMM, FitInfo]:
    """``n_iter`` (static) weighted EM iterations starting from ``gmm`` (e.g. a warm start).

    x: ``[P, d]``; weights: ``[P]`` or None. Returns the mixture after the last iteration and its
    ``FitInfo``; ``info.log_likelihood[-1] == log_likelihood(result, x, weights)``.
    """
    x, w, no_weight = _prepare(x, weights)
    ref = _centre(x, w)
    x_c = x - ref
    gmm = GMM(*(jnp.asarray(a, x.dtype) for a in gmm))
    resp, log_p = _e_step(gmm._replace(means=gmm.means - ref), x_c)
    floor = _effective_floor(cov_floor, x.dtype)
    out, trace, ever_empty = _run_em(resp, -log_p, x_c, w, n_iter, floor)
    return out._replace(means=out.means + ref), _info(trace, ever_empty, x_c, w, no_weight)


def fit_with_info(
    key: Key[Array, ""],
    x: Float[Array, "points dim"],
    n_components: int,
    n_iter: int,
    weights: Float[Array, "points"] | None = None,
    *,
    cov_floor: float = 1e-6,
    active: Bool[Array, "components"] | None = None,
) -> tuple[GMM, FitInfo]:
    """Fit a C-component mixture: K-means++ seeds, then ``n_iter`` EM iterations (both static).

    x: ``[P, d]``; weights: ``[P]`` (>= 0, need not sum to 1) or None (all equal).
    Initialisation (as scikit-learn's ``init_params="k-means++"``): each point is assigned to its
    nearest seed and one M-step gives the starting mixture; a seed left without points (a duplicate,
    only possible for degenerate data) is re-seeded like any empty component and counted in
    ``n_empty``. Returns the mixture after the last iteration and its ``FitInfo``.
    ``active`` (traced [C], a prefix): fit only those components, as a fit of their count would
    (the others are masked, see the module docstring).
    """
    x, w, no_weight = _prepare(x, weights)
    ref = _centre(x, w)
    x_c = x - ref
    centres = _kmeans_plus_plus(key, x_c, w, n_components, None, active)
    d2 = jnp.sum((x_c[:, None, :] - centres[None, :, :]) ** 2, axis=-1)  # [P, C]
    if active is not None:
        d2 = jnp.where(active, d2, jnp.inf)
    resp = jax.nn.one_hot(jnp.argmin(d2, axis=-1), n_components, dtype=x.dtype)
    floor = _effective_floor(cov_floor, x.dtype)
    # The initial M-step is the first round of the same scan (one copy of the M-step to compile);
    # its log-likelihood, that of the initial mixture, is not an EM iteration and is dropped.
    out, trace, ever_empty = _run_em(resp, jnp.min(d2, axis=-1), x_c, w, n_iter + 1, floor, active)
    return out._replace(means=out.means + ref), _info(trace[1:], ever_empty, x_c, w, no_weight, active)


def fit(
    key: Key[Array, ""],
    x: Float[Array, "points dim"],
    n_components: int,
    n_iter: int,
    weights: Float[Array, "points"] | None = None,
    *,
    cov_floor: float = 1e-6,
) -> GMM:
    """``fit_with_info`` without the diagnostics: the ``GMM(weights, means, covariances)`` pytree.

    x: ``[P, d]``; weights: ``[P]`` (>= 0, need not sum to 1) or None. ``n_components`` and
    ``n_iter`` are static (``jit(fit, static_argnums=(2, 3))``).
    """
    return fit_with_info(key, x, n_components, n_iter, weights, cov_floor=cov_floor)[0]


def log_prob(gmm: GMM, x: Float[Array, "points dim"]) -> Float[Array, "points"]:
    """Mixture log-density log p(x_i) = logsumexp_k(log pi_k + log N(x_i; mu_k, Sigma_k))."""
    x = jnp.asarray(x, _float_dtype(x))
    return jax.nn.logsumexp(_component_log_prob(gmm, x) + _log_proportions(gmm.weights), axis=-1)


def log_likelihood(
    gmm: GMM, x: Float[Array, "points dim"], weights: Float[Array, "points"] | None = None
) -> Float[Array, ""]:
    """Mean per-point log-likelihood ``sum_i w_i log p(x_i) / sum_i w_i`` (plain mean if None).

    Weight-0 points do not count; with no positive weight the result is -inf (a value, not NaN).
    """
    lp = log_prob(gmm, x)
    if weights is None:
        return jnp.mean(lp)
    w = jnp.asarray(weights, lp.dtype)
    total = jnp.sum(w)
    mean = jnp.sum(jnp.where(w > 0, w * lp, 0.0)) / jnp.where(total > 0, total, 1.0)
    return jnp.where(total > 0, mean, -jnp.inf)


def _conditional(gmm: GMM):
    """Per-component GMR pieces, input dim 0 to output dim 1: mu^s, Sigma^ss, slope, offset."""
    mu_s, mu_f = gmm.means[:, 0], gmm.means[:, 1]
    var_s = gmm.covariances[:, 0, 0]
    slopes = gmm.covariances[:, 1, 0] / var_s
    return mu_s, var_s, slopes, mu_f - slopes * mu_s


def gmr(gmm: GMM, s: Float[Array, "steps"]) -> Float[Array, "steps"]:
    """Gaussian mixture regression E[f | s], input dimension 0, output dimension 1.

    ``sum_k h_k(s) (A_k s + B_k)`` with ``A_k = Sigma_k^fs / Sigma_k^ss``,
    ``B_k = mu_k^f - A_k mu_k^s`` and
    ``h_k(s) = softmax_k(log pi_k + log N(s; mu_k^s, Sigma_k^ss))``
    (log space, so distant inputs never give 0/0). s: ``[T]`` -> ``[T]``.
    """
    mu_s, var_s, slopes, offsets = _conditional(gmm)
    s = jnp.asarray(s, mu_s.dtype)[:, None]
    logits = _log_proportions(gmm.weights) - 0.5 * jnp.log(var_s) - 0.5 * (s - mu_s) ** 2 / var_s
    h = jax.nn.softmax(logits, axis=-1)
    return jnp.sum(h * (slopes * s + offsets), axis=-1)


def to_basis(gmm: GMM, width_min: float, active: Bool[Array, "components"] | None = None) -> GMRBasis:
    """The mixture as a normalised-Gaussian iLWR basis, sorted by centre (DESIGN §2, refit step 4).

    ``c_k = mu_k^s``, ``sigma_k = max(width_min, sqrt(Sigma_k^ss))``,
    ``A_k = Sigma_k^fs / Sigma_k^ss``, ``B_k = mu_k^f - A_k mu_k^s`` and
    ``l_k = log pi_k - log sigma_k``.

    The log-prior carries the Gaussian's normaliser 1/sigma_k on top of DESIGN's ``log pi_k``: only
    then is the basis forcing ``sum_k softmax_k(l_k - (s - c_k)^2 / (2 sigma_k^2)) (A_k s + B_k)``
    exactly ``gmr(gmm, s)`` (when no width is floored; with floored widths it is the GMR of the
    mixture whose input variances are the floored ones). ``active``: the inactive components sort
    last, so the active ones stay a prefix. Each output is ``[C]``; vmapped over joints
    they are the ``[D, K]`` fields of ``basis.Basis`` plus the iLWR weights ``[slopes, offsets]``.
    """
    mu_s, var_s, slopes, offsets = _conditional(gmm)
    widths = jnp.maximum(jnp.asarray(width_min, mu_s.dtype), jnp.sqrt(var_s))
    log_priors = _log_proportions(gmm.weights) - jnp.log(widths)
    order = jnp.argsort(mu_s if active is None else jnp.where(active, mu_s, jnp.inf))
    return GMRBasis(*(a[order] for a in (mu_s, widths, log_priors, slopes, offsets)))
