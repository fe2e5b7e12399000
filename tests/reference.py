"""A straightforward NumPy implementation of DESIGN §2 for the kinematic task: the yardstick.

Written independently of the JAX modules (plain loops where the maths has them), so the tests can
check the JAX code against it to 1e-10 in float64, and the benchmarks can time a loop that a
researcher would write by hand. Supports LWR/iLWR, the linear phase, sigmoid gating, per-step PI²
with projection and the (N - i)-weighted temporal average, and an exponential noise decay.
"""

import numpy as np


def features(centres, widths, log_priors, s, forcing):
    """B̄(s) [N, D, M] of a normalised Gaussian basis (Eq. 3, 4)."""
    logits = log_priors[None] - 0.5 * ((s[:, None, None] - centres[None]) / widths[None]) ** 2
    logits -= logits.max(axis=-1, keepdims=True)
    gamma = np.exp(logits)
    gamma /= gamma.sum(axis=-1, keepdims=True)
    slopes = gamma * s[:, None, None]
    return slopes if forcing == "lwr" else np.concatenate([slopes, gamma], axis=-1)


def rollout(feats, weights, start, goal, *, dt, alpha_x=25.0, alpha_h=20.0):
    """DMP with linear phase and sigmoid gate, semi-implicit Euler; returns x, xd, xdd, a_f [N, D]."""
    n_steps = feats.shape[0]
    tau = n_steps * dt
    beta_x = alpha_x / 4.0
    span = np.where(goal - start == 0.0, 1.0, goal - start)
    x, v = start.astype(float).copy(), np.zeros_like(start, dtype=float)
    out = {k: np.zeros((n_steps, start.size)) for k in ("x", "xd", "xdd", "forcing")}
    for n in range(n_steps):
        t = n * dt
        h = 1.0 / (1.0 + np.exp(alpha_h * (t - tau) / tau))
        f = h * span * np.einsum("dm,dm->d", feats[n], weights)
        v_new = v + dt / tau * (alpha_x * (beta_x * (goal - x) - v) + f)
        x = x + dt / tau * v_new
        out["xdd"][n] = (v_new - v) / (tau * dt)
        v = v_new
        out["x"][n], out["xd"][n], out["forcing"][n] = x, v / tau, f
    return out


def step_costs(traj, goal, via_point, via_step, w):
    """Per-step cost q_t [N] of Eq. 9 (joint-space via-point, no control cost)."""
    q = 0.5 * (w["acc"] * (traj["xdd"] ** 2).sum(-1) + w["force"] * (traj["forcing"] ** 2).sum(-1))
    q[via_step] += w["via"] * ((traj["x"][via_step] - via_point) ** 2).sum()
    q[-1] += w["terminal"] * ((traj["xd"][-1] ** 2).sum() + ((traj["x"][-1] - goal) ** 2).sum())
    return q


def pi2_update(mean, eps, costs, feats, h=10.0):
    """One per-time-step PI² update (Eqs. 5-8) with projection; eps [R, D, M], costs [R, N]."""
    n_rollouts, n_steps = costs.shape
    to_go = np.cumsum(costs[:, ::-1], axis=1)[:, ::-1]
    p = np.zeros_like(to_go)
    for t in range(n_steps):
        s = to_go[:, t]
        span = s.max() - s.min()
        e = np.exp(-h * (s - s.min()) / span) if span > 0 else np.ones(n_rollouts)
        p[:, t] = e / e.sum()
    dw = np.zeros_like(mean)
    for d in range(mean.shape[0]):
        num = np.zeros(mean.shape[1])
        den = np.zeros(mean.shape[1])
        for t in range(n_steps):
            g = feats[t, d]
            m_t = np.outer(g, g) / (g @ g + 1e-10)
            dw_t = sum(p[r, t] * (m_t @ eps[r, d]) for r in range(n_rollouts))
            weight = (n_steps - t) * np.abs(g)
            num += weight * dw_t
            den += weight
        dw[d] = num / (den + 1e-10)
    return mean + dw


def learn(rng, mean, feats, task, *, n_updates, n_rollouts, noise, decay, dt, h=10.0):
    """The whole PI² loop (the benchmark's baseline). Returns the final mean and its cost per update."""
    history = []
    sigma = noise
    for _ in range(n_updates):
        eps = sigma * rng.standard_normal((n_rollouts,) + mean.shape)
        costs = np.stack([step_costs(rollout(feats, mean + e, task["start"], task["goal"], dt=dt), task["goal"],
                                     task["via_point"], task["via_step"], task["weights"]) for e in eps])
        history.append(step_costs(rollout(feats, mean, task["start"], task["goal"], dt=dt), task["goal"],
                                  task["via_point"], task["via_step"], task["weights"]).sum())
        mean = pi2_update(mean, eps, costs, feats, h)
        sigma *= decay
    return mean, np.array(history)
