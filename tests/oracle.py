"""Independent oracles: the search methods' maths and the PD law in plain NumPy loops (issue 27).

Written from DESIGN §2-3 and the papers, not from the package: this module imports nothing of
``twospace_jax``, and every function is the textbook loop over roll-outs, steps and weights, so a
bug in the vectorised JAX code cannot hide behind a twin of itself. The tests compare the package
against these in float64.

Notation: eps [R, D, M] (roll-outs, joints, weights), per-step costs [R, N], features B̄(s_t)
[N, D, M], h the PI² temperature.
"""

import numpy as np


def probabilities(values, h):
    """P_r = exp(-h (S_r - min S)/(max S - min S)) / Σ exp(...) over the roll-outs of one column
    ``values`` [R]; equal values give uniform P (DESIGN §2, PI² step 5)."""
    low, high = min(values), max(values)
    if high == low:
        return np.full(len(values), 1.0 / len(values))
    e = np.array([np.exp(-h * (v - low) / (high - low)) for v in values])
    return e / e.sum()


def cost_to_go(costs):
    """S_t^r = Σ_{j >= t} q_j^r for every roll-out and step, [R, N]."""
    n_rollouts, n_steps = costs.shape
    to_go = np.zeros((n_rollouts, n_steps))
    for r in range(n_rollouts):
        for t in range(n_steps):
            to_go[r, t] = sum(costs[r, j] for j in range(t, n_steps))
    return to_go


def pi2_step(eps, costs, feats, h, projection=True):
    """Per-time-step PI² (Eqs. 5-8): the mean's change δw [D, M] and P [R, N].

    δw_t = Σ_r P_t^r M_t ε_r with M_t = g gᵀ / (gᵀ g + 1e-10), g = B̄(s_t) (R_c = I), or ε_r
    without ``projection``; then δw^(m) = Σ_t (N - t)|B̄_m(s_t)| δw_t^(m) / Σ_t (N - t)|B̄_m(s_t)|.
    The 1e-10 in M_t is DESIGN's guard for g = 0; the one in the average guards a feature that is 0
    at every step.
    """
    n_rollouts, n_dofs, n_weights = eps.shape
    n_steps = costs.shape[1]
    to_go = cost_to_go(costs)
    p = np.stack([probabilities(to_go[:, t], h) for t in range(n_steps)], axis=1)
    dw = np.zeros((n_dofs, n_weights))
    for d in range(n_dofs):
        num, den = np.zeros(n_weights), np.zeros(n_weights)
        for t in range(n_steps):
            g = feats[t, d]
            m_t = np.outer(g, g) / (g @ g + 1e-10) if projection else np.eye(n_weights)
            dw_t = sum(p[r, t] * (m_t @ eps[r, d]) for r in range(n_rollouts))
            for m in range(n_weights):
                weight = (n_steps - t) * abs(g[m])
                num[m] += weight * dw_t[m]
                den[m] += weight
        dw[d] = num / (den + 1e-10)
    return dw, p


def pibb_step(eps, costs, h):
    """PI^BB: one probability per roll-out from its total cost (every step, the last included),
    δw = Σ_r P_r ε_r. Returns δw [D, M] and P [R]."""
    totals = [sum(row) for row in costs]
    p = probabilities(totals, h)
    return sum(p[r] * eps[r] for r in range(len(eps))), p


def pi2_with_reuse(mean, eps_per_update, costs_per_update, feats, h, n_reuse):
    """Per-step PI² over several updates, re-using the ``n_reuse`` lowest-total-cost roll-outs.

    A kept roll-out is its absolute parameters θ = w + ε with the costs it had; in the next update
    it joins the fresh ones as ε = θ - w_new with those old costs, and it may be kept again.
    Returns the final mean and the kept list of (θ [D, M], costs [N]), best first.
    """
    kept = []
    for eps, costs in zip(eps_per_update, costs_per_update):
        pool_eps = list(eps) + [theta - mean for theta, _ in kept]
        pool_costs = list(costs) + [c for _, c in kept]
        dw, _ = pi2_step(np.array(pool_eps), np.array(pool_costs), feats, h)
        ranked = sorted(range(len(pool_costs)), key=lambda i: sum(pool_costs[i]))
        kept = [(mean + pool_eps[i], pool_costs[i]) for i in ranked[:n_reuse]]
        mean = mean + dw
    return mean, kept


def cma_bounds(sigma0, sigma_min, lower=0.1, upper=1.0):
    """PI²-CMA's eigenvalue bounds [max(σ_min, lower σ0)², (upper σ0)²]: by default this project's
    first rule [max(σ_min, σ0/10)², σ0²]; Stulp and Sigaud's (2012) published rule is lower = 0,
    upper = inf (only the floor σ_min²)."""
    high = float("inf") if upper == float("inf") else (upper * sigma0) ** 2
    return max(sigma_min, lower * sigma0) ** 2, high


def cma_weights(p):
    """Per-step PI²-CMA's weight of each roll-out (Stulp and Sigaud 2012, Table 1): the covariance
    is the (N - i)-weighted temporal average of Σ_i = Σ_r P_i,r ε_r ε_rᵀ, so roll-out r weighs
    Σ_i (N - i) P_i,r / Σ_l (N - l). ``p`` [R, N] -> [R]."""
    n_rollouts, n_steps = p.shape
    total = sum(n_steps - i for i in range(n_steps))
    return np.array([sum((n_steps - i) * p[r, i] for i in range(n_steps)) / total for r in range(n_rollouts)])


def cma_covariance(p, eps, bounds):
    """PI²-CMA's Σ_d = Σ_r P_r ε_r,d ε_r,dᵀ per joint [D, M, M], its eigenvalues clipped to
    ``bounds`` = (low, high) (None: unclipped)."""
    n_rollouts, n_dofs, n_weights = eps.shape
    cov = np.zeros((n_dofs, n_weights, n_weights))
    for d in range(n_dofs):
        for r in range(n_rollouts):
            cov[d] += p[r] * np.outer(eps[r, d], eps[r, d])
        if bounds is not None:
            values, vectors = np.linalg.eigh(cov[d])
            cov[d] = vectors @ np.diag(np.clip(values, *bounds)) @ vectors.T
    return cov


def pd_controls(q0, q_ref, qd_ref, kp, kd, n_substeps, damping=None):
    """The controls [N, S, J] that make a gain-1 actuator with bias (0, -kp, -kd) apply the PD law
    force = kp (q_ref(t) - q) + kd (qd_ref(t) - qd) + b qd_ref(t) at every physics step:
    u = kp q_ref(t) + (kd + b) qd_ref(t), with b [J] the joints' own viscous damping fed forward
    (``damping``; None: 0).

    The reference is a first-order hold: piecewise linear in time through (0, q0 at rest) and
    (n dt, reference row n - 1) for n = 1..N (row n is the state wanted after DMP step n), read at
    each physics step's start time n dt + k dt / S, k = 0..S-1. Time is in units of dt.
    """
    n_steps, n_joints = q_ref.shape
    b = np.zeros(n_joints) if damping is None else np.asarray(damping, float)
    knots = np.arange(n_steps + 1)
    q_knots = np.vstack([q0, q_ref])
    qd_knots = np.vstack([np.zeros(n_joints), qd_ref])
    u = np.zeros((n_steps, n_substeps, n_joints))
    for n in range(n_steps):
        for k in range(n_substeps):
            t = n + k / n_substeps
            for j in range(n_joints):
                q_t = np.interp(t, knots, q_knots[:, j])
                qd_t = np.interp(t, knots, qd_knots[:, j])
                u[n, k, j] = kp[j] * q_t + (kd[j] + b[j]) * qd_t
    return u


# --------------------------------------------------------------------------------------------
# The 2010 PI² reference (Schaal's runPI2Learning with dcp.m and the via / acc2 costs), re-written
# from its formulas as plain loops: the yardstick of docs/reference-runs.md.


def reference_rollout(weights, centres, widths, start, goal, duration, dt, eps=None, kp=1.0, kd=2.0):
    """One roll-out of the reference's DMPs driving its point mass for 2 x ``duration`` at ``dt``.

    Per joint j and step n (dcp.m 'run', tau = 0.5/duration, alpha_z = 25, beta_z = alpha_z/4,
    alpha_x = alpha_z/3): ψ_i = exp(-(x - c_i)²/(2σ_i²)) at the phase x before the step,
    f = x Σ ψ_i (w_i + ε_i) / Σ (ψ_i + 1e-10) (scale (g - y0)/dG = 1 for a 0 -> 1 fit),
    z' = tau (α_z (β_z (g - y) - z) + f), y' = tau z, y'' = tau z'; then x += dt tau α_x (0 - x),
    z += dt z', y += dt y' (y from the old z). The point mass (unit mass, inverse dynamics + PD):
    q'' = y'' + kp (y_new - q) + kd (y' - q'), q' += dt q'', q += dt q'.
    ``eps`` [n, D, K] the noise of each step (None: 0). Returns q, qd, qdd, y [n, D] and the
    normalised bases x ψ / Σ(ψ + 1e-10) [n, D, K].
    """
    alpha_z, beta_z, alpha_x = 25.0, 25.0 / 4, 25.0 / 3
    tau = 0.5 / duration
    n_steps = int(round(2 * duration / dt))
    n_dofs, n_basis = np.shape(weights)
    out = {k: np.zeros((n_steps, n_dofs)) for k in ("q", "qd", "qdd", "y")}
    bases = np.zeros((n_steps, n_dofs, n_basis))
    for j in range(n_dofs):
        x, y, z = 1.0, float(start[j]), 0.0
        q, qd = float(start[j]), 0.0
        for n in range(n_steps):
            psi = [np.exp(-0.5 * (x - centres[j][i]) ** 2 / widths[j][i] ** 2) for i in range(n_basis)]
            norm = sum(p + 1e-10 for p in psi)
            e = [0.0] * n_basis if eps is None else eps[n][j]
            f = sum(x * (weights[j][i] + e[i]) * psi[i] for i in range(n_basis)) / norm
            x_before = x
            xd = alpha_x * (0.0 - x) * tau
            zd = (alpha_z * (beta_z * (goal[j] - y) - z) + f) * tau
            yd, ydd = z * tau, zd * tau
            x, z, y = x + xd * dt, z + zd * dt, y + yd * dt
            qdd = ydd + kp * (y - q) + kd * (yd - qd)
            qd = qd + qdd * dt
            q = q + qd * dt
            bases[n, j] = [p * x_before / norm for p in psi]
            out["q"][n, j], out["qd"][n, j], out["qdd"][n, j], out["y"][n, j] = q, qd, qdd, y
    return out["q"], out["qd"], out["qdd"], out["y"], bases


def reference_cost(q, qd, qdd, bases, theta, weights, goal, duration, dt, via=None):
    """The reference's per-step cost [n] (acc2, plus the via term of via.m): for the first
    duration/dt steps ½·1000 q''² + ½ Σ_i (w + M_t(θ_t - w))_i² per joint (M_t = b bᵀ/(bᵀb + 1e-10),
    b the step's normalised bases), after them 1000 (q'² + (q - g)²) per joint; ``via`` = (time,
    point): 1e10 ‖q(time) - point‖² at step round(time/dt) (1-based). ``theta`` [n, D, K] the
    parameters each step ran with, ``weights`` [D, K] the current mean."""
    n_steps, n_dofs = q.shape
    n_real = int(round(duration / dt))
    cost = np.zeros(n_steps)
    for n in range(n_steps):
        for j in range(n_dofs):
            if n < n_real:
                b = bases[n, j]
                e = theta[n][j] - weights[j]
                projected = b * (b @ e) / (b @ b + 1e-10)
                cost[n] += 0.5 * 1000 * qdd[n, j] ** 2 + 0.5 * sum((weights[j] + projected) ** 2)
            else:
                cost[n] += 1000 * qd[n, j] ** 2 + 1000 * (q[n, j] - goal[j]) ** 2
    if via is not None:
        m = int(round(via[0] / dt)) - 1
        cost[m] += 1e10 * sum((q[m, j] - via[1][j]) ** 2 for j in range(n_dofs))
    return cost


# --------------------------------------------------------------------------------------------
# The basis refit (issue 34): the elite points, weighted EM with its covariance floor, greedy
# K-means++ seeding and the function-mode projection, as textbook loops (DESIGN §2 basis refit,
# Bishop PRML §9.2.2, Arthur & Vassilvitskii 2007).


def elite_points(phases, feats, params, costs, h, weighted):
    """Per joint the points (s_t, y = B̄_d(s_t)ᵀ θ_e,d), elite by elite and step by step, and their
    EM weights: the elite's P at temperature ``h`` over the finite costs (0 for an empty slot, inf
    cost), or 1 per finite elite without ``weighted``. phases [N], feats [N, D, M], params
    [E, D, M], costs [E] -> points [D, E N, 2], weights [D, E N]."""
    n_steps, n_dofs, _ = feats.shape
    finite = [i for i, c in enumerate(costs) if np.isfinite(c)]
    p = np.zeros(len(costs))
    if weighted:
        p[finite] = probabilities([costs[i] for i in finite], h)
    else:
        p[finite] = 1.0
    points, weights = [], []
    for d in range(n_dofs):
        rows, ws = [], []
        for e in range(len(costs)):
            for t in range(n_steps):
                rows.append((phases[t], sum(feats[t, d, m] * params[e, d, m] for m in range(feats.shape[2]))))
                ws.append(p[e])
        points.append(rows)
        weights.append(ws)
    return np.array(points), np.array(weights)


def gaussian_density(x, mean, cov):
    """N(x; mean, cov) by the explicit inverse and determinant."""
    diff = np.asarray(x) - mean
    dim = len(mean)
    return np.exp(-0.5 * diff @ np.linalg.inv(cov) @ diff) / np.sqrt((2 * np.pi) ** dim * np.linalg.det(cov))


def e_step(proportions, means, covs, x):
    """Responsibilities r_ik = π_k N(x_i; μ_k, Σ_k) / Σ_j π_j N(x_i; μ_j, Σ_j) [P, C] and the
    log-densities log p(x_i) [P]."""
    joint = np.array([[proportions[k] * gaussian_density(xi, means[k], covs[k]) for k in range(len(means))]
                      for xi in x])
    total = joint.sum(axis=1)
    return joint / total[:, None], np.log(total)


def m_step(resp, x, w, cov_floor):
    """Weighted M-step with w normalised to sum 1: N_k = Σ_i w_i r_ik, π_k = N_k,
    μ_k = Σ_i w_i r_ik x_i / N_k, Σ_k = Σ_i w_i r_ik (x_i - μ_k)(x_i - μ_k)ᵀ / N_k + floor I."""
    w = np.asarray(w, float) / np.sum(w)
    n_points, dim = x.shape
    proportions, means, covs = [], [], []
    for k in range(resp.shape[1]):
        nk = sum(w[i] * resp[i, k] for i in range(n_points))
        mu = sum(w[i] * resp[i, k] * x[i] for i in range(n_points)) / nk
        cov = sum(w[i] * resp[i, k] * np.outer(x[i] - mu, x[i] - mu) for i in range(n_points)) / nk
        proportions.append(nk)
        means.append(mu)
        covs.append(cov + cov_floor * np.eye(dim))
    return np.array(proportions), np.array(means), np.array(covs)


def seeding_probabilities(x, w, centres):
    """K-means++'s draw of the next centre: P_i ∝ w_i D_i², D_i the distance from x_i to its
    nearest centre so far; ∝ w_i before the first centre."""
    if len(centres) == 0:
        p = np.asarray(w, float)
    else:
        p = np.array([w[i] * min(np.sum((x[i] - c) ** 2) for c in centres) for i in range(len(x))])
    return p / p.sum()


def inverse_cdf(p, u):
    """The index i drawn ∝ p by a uniform u in [0, 1): the first i with Σ_{j <= i} p_j > u."""
    total = 0.0
    for i, pi in enumerate(p):
        total += pi
        if total > u:
            return i
    return max(i for i, pi in enumerate(p) if pi > 0)


def kmeans_plus_plus(x, w, uniforms):
    """Greedy K-means++ (scikit-learn's): for centre i, trial t is drawn by ``uniforms[i, t]`` from
    :func:`seeding_probabilities`; the trial that leaves the least weighted potential
    Σ_j w_j min(D_j², |x_j - x_trial|²) is kept (ties: the first). Returns the centres [C, dim]."""
    centres = []
    for row in uniforms:
        p = seeding_probabilities(x, w, centres)
        best, best_potential = None, np.inf
        for u in row:
            trial = x[inverse_cdf(p, u)]
            potential = sum(w[j] * min(np.sum((x[j] - c) ** 2) for c in centres + [trial]) for j in range(len(x)))
            if potential < best_potential:
                best, best_potential = trial, potential
        centres.append(best)
    return np.array(centres)


def fit_mixture(x, w, uniforms, n_iter, cov_floor):
    """K-means++ seeds (:func:`kmeans_plus_plus`), each point given to its nearest seed, one M-step,
    then ``n_iter`` rounds of E-step and M-step (no component may empty: well separated data).
    Returns (π [C], μ [C, dim], Σ [C, dim, dim])."""
    centres = kmeans_plus_plus(x, w, uniforms)
    nearest = [int(np.argmin([np.sum((xi - c) ** 2) for c in centres])) for xi in x]
    resp = np.eye(len(centres))[nearest]
    mixture = m_step(resp, x, w, cov_floor)
    for _ in range(n_iter):
        resp, _ = e_step(*mixture, x)
        mixture = m_step(resp, x, w, cov_floor)
    return mixture


def ridge_projection(old_feats, weights, new_feats, ridge):
    """``function`` refit: per joint the w' minimising Σ_t (B̄'_d(s_t)ᵀ w' - B̄_d(s_t)ᵀ w_d)² +
    λ |w'|², λ = ridge × the mean diagonal of B̄'ᵀB̄'; by the normal equations. [D, M']."""
    n_steps, n_dofs, n_new = new_feats.shape
    out = np.zeros((n_dofs, n_new))
    for d in range(n_dofs):
        phi = new_feats[:, d, :]
        target = old_feats[:, d, :] @ weights[d]
        gram = phi.T @ phi
        lam = ridge * np.mean(np.diag(gram))
        out[d] = np.linalg.solve(gram + lam * np.eye(n_new), phi.T @ target)
    return out


def target_forcing(grid, goal, dt, tau, alpha_x):
    """a_f*(t_n) = τ² ẍ - α_x (β_x (g - x) - τ ẋ), β_x = α_x/4, n = 0..N-1, from a trajectory on the
    grid [N + 1, D] with central differences (one-sided at the ends, ẍ from ẋ likewise)."""
    def derivative(v):
        n = len(v)
        out = np.zeros_like(v)
        for i in range(n):
            if i == 0:
                out[i] = (v[1] - v[0]) / dt
            elif i == n - 1:
                out[i] = (v[-1] - v[-2]) / dt
            else:
                out[i] = (v[i + 1] - v[i - 1]) / (2 * dt)
        return out

    xd = derivative(np.asarray(grid, float))
    xdd = derivative(xd)
    beta_x = alpha_x / 4.0
    a_f = tau**2 * xdd - alpha_x * (beta_x * (goal - grid) - tau * xd)
    return a_f[:-1]


def ilwr_fit(gamma, s, gate, forcing, amplitude, ridge, min_gate=1e-3):
    """iLWR per joint d and basis function i: y_t = a_f(t) / (h_t A_d) over the steps whose gate
    h_t > min_gate max h; (A_i, B_i) = argmin Σ_t γ_ti (y_t - A s_t - B)² + ridge (A² + B²).
    gamma [N, D, K], s and gate [N], forcing [N, D], amplitude [D] -> [D, 2K] (slopes, offsets)."""
    n_steps, n_dofs, n_basis = gamma.shape
    usable = [t for t in range(n_steps) if gate[t] > min_gate * max(gate)]
    out = np.zeros((n_dofs, 2 * n_basis))
    for d in range(n_dofs):
        for i in range(n_basis):
            lhs, rhs = ridge * np.eye(2), np.zeros(2)
            for t in usable:
                y = forcing[t, d] / (gate[t] * amplitude[d])
                row = np.array([s[t], 1.0])
                lhs += gamma[t, d, i] * np.outer(row, row)
                rhs += gamma[t, d, i] * row * y
            out[d, i], out[d, n_basis + i] = np.linalg.solve(lhs, rhs)
    return out
