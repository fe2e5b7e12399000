"""The 2010 PI² reference's start point as an ``init`` file: its basis and its minimum-jerk weights.

    python tools/reference_start.py configs/peers/reference_start.npz

The reference (Schaal's ``runPI2Learning`` with the ``dcp`` primitive, Theodorou et al. 2010) does
not start from zero weights: every DMP is first fitted to a minimum-jerk movement 0 -> 1 of 0.5 s
sampled at 1 ms (``dcp('MinJerk')``). Written here from its formulas (our code, NumPy):

* phase x' = -α_x τ x, x(0) = 1, α_x = 25/3, τ = 0.5/T (T the movement's duration);
* K = 10 centres c_i = exp(-α_x t_i) at t_i = 0.5 i/(K - 1), widths σ_i = 0.55 |c_{i+1} - c_i|
  (the last repeats the one before), ψ_i = exp(-(x - c_i)²/(2σ_i²)), log-priors 0;
* forcing f = (g - y0) Σ ψ_i x w_i / Σ ψ_i: LWR with phase gating x and no sigmoid gate;
* fit target f* = ÿ/τ² - α_z(β_z(g - y) - ẏ/τ) at the samples min_jerk_step records, the movement
  at t = dt, 2 dt, ... (one step after the phase's sample),, α_z = 25, β_z = α_z/4, and per basis
  w_i = Σ ψ_i x f* / Σ ψ_i x² (locally weighted regression; its 1e-10 guard).

In tsjax's units these are the same numbers: with dmp.n_steps·dmp.dt = 2T (the reference runs twice
the duration), dmp.alpha_x = 25, dmp.phase exponential with alpha_s = 25/3, dmp.gating none and
dmp.forcing lwr, tsjax's DMP is the reference's and a_f = f (docs/reference-runs.md derives it).
Writes ``weights`` [2, K] and the basis ``centres``, ``widths``, ``log_priors`` [2, K].
"""

import argparse

import numpy as np

ALPHA_Z, BETA_Z, ALPHA_X = 25.0, 25.0 / 4, 25.0 / 3
N_BASIS, N_DOFS = 10, 2


def basis(n_basis: int = N_BASIS) -> tuple[np.ndarray, np.ndarray]:
    """Centres and widths [K] of the reference's basis over its phase x."""
    centres = np.exp(-ALPHA_X * 0.5 * np.arange(n_basis) / (n_basis - 1))
    gaps = 0.55 * np.abs(np.diff(centres))
    return centres, np.append(gaps, gaps[-1])


def minimum_jerk_weights(n_basis: int = N_BASIS, duration: float = 0.5, dt: float = 0.001) -> np.ndarray:
    """The LWR weights [K] of the reference's fit to a minimum-jerk movement 0 -> 1 (τ = 1)."""
    n = int(round(2 * duration / dt))  # it fits the first 2·duration/dt samples
    # Its target comes from min_jerk_step, which records the state *after* each step of dt: sample
    # i (0-based) is the minimum-jerk movement at (i + 1) dt, while the phase of sample i is x_i.
    t = (np.arange(n) + 1) * dt
    u = np.clip(t / duration, 0.0, 1.0)
    y = 10 * u**3 - 15 * u**4 + 6 * u**5
    yd = (30 * u**2 - 60 * u**3 + 30 * u**4) / duration
    ydd = (60 * u - 180 * u**2 + 120 * u**3) / duration**2
    x = (1 - ALPHA_X * dt) ** np.arange(n)  # the phase by the reference's Euler steps
    target = ydd - ALPHA_Z * (BETA_Z * (1.0 - y) - yd)
    centres, widths = basis(n_basis)
    psi = np.exp(-0.5 * ((x[:, None] - centres) / widths) ** 2)
    return (psi * (x * target)[:, None]).sum(0) / ((psi * (x**2)[:, None]).sum(0) + 1e-10)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", help="the .npz to write")
    out = parser.parse_args().out
    centres, widths = basis()
    tile = lambda v: np.tile(v, (N_DOFS, 1))  # noqa: E731
    np.savez(out, weights=tile(minimum_jerk_weights()), centres=tile(centres), widths=tile(widths),
             log_priors=np.zeros((N_DOFS, N_BASIS)))
    print(out)


if __name__ == "__main__":
    main()
