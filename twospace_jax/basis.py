"""Normalised Gaussian basis over the phase, and the equivalent LWR / iLWR features.

A basis is per joint: ``centres``, ``widths`` and ``log_priors`` are ``[D, K]``. The activations
(the paper's Eq. 3, with log-priors added for bases that come from a mixture refit) are

    gamma_i(s) = exp(l_i - (s - c_i)^2 / (2 sigma_i^2)) / sum_j exp(l_j - (s - c_j)^2 / (2 sigma_j^2)),

computed in log space so that narrow widths never underflow to 0/0. The equivalent basis B̄(s)
(the paper's Eq. 2 and 4) is ``[gamma * s]`` for LWR (K features) and ``[gamma * s, gamma]`` for
iLWR (2K features: slopes then offsets).

A batch that mixes forcings or basis sizes runs them all in the widest layout (iLWR, the largest
K) as a :class:`MaskedBasis`: its ``mask`` [D, M] says which weights a run has (slopes of its own
functions; offsets only for iLWR). A masked function gets activation 0 and the softmax normalises
over the active ones only; a masked feature is 0. So a masked function changes nothing.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from twospace_jax.types import FORCINGS


class Basis(NamedTuple):
    """Per-joint Gaussian basis over the phase s in [0, 1]."""

    centres: Float[Array, "dofs basis"]
    widths: Float[Array, "dofs basis"]
    log_priors: Float[Array, "dofs basis"]


class MaskedBasis(NamedTuple):
    """A :class:`Basis` in a wider layout with the weights [D, M] it really has (1) marked."""

    centres: Float[Array, "dofs basis"]
    widths: Float[Array, "dofs basis"]
    log_priors: Float[Array, "dofs basis"]
    mask: Float[Array, "dofs weights"]  # 1: a weight of the run, 0: masked (slopes K, then offsets K)


def weight_mask(basis) -> Float[Array, "dofs weights"] | None:
    """The weight mask of a :class:`MaskedBasis` (None for a plain :class:`Basis`)."""
    return getattr(basis, "mask", None)


def function_mask(basis) -> Float[Array, "dofs basis"] | None:
    """Which basis functions are active [D, K] (their slope is a weight); None: all of a plain basis."""
    mask = weight_mask(basis)
    return None if mask is None else mask[..., : basis.centres.shape[-1]] > 0


def masked(basis, weights: Float[Array, "dofs weights"]) -> Float[Array, "dofs weights"]:
    """``weights`` with the masked entries set to 0 (unchanged for a plain basis)."""
    mask = weight_mask(basis)
    return weights if mask is None else weights * mask


def init(n_dofs: int, n_basis: int, width_scale: float = 1.0) -> Basis:
    """Maximum-entropy start: K centres evenly spaced over [0, 1], one shared width.

    The width is ``width_scale`` times the spacing 1/(K-1) (1 for K = 1); log-priors are 0.
    """
    spacing = 1.0 / max(n_basis - 1, 1)
    centres = jnp.broadcast_to(jnp.linspace(0.0, 1.0, n_basis), (n_dofs, n_basis))
    widths = jnp.full((n_dofs, n_basis), width_scale * spacing, dtype=centres.dtype)  # not weak-typed
    return Basis(centres, widths, jnp.zeros_like(centres))


def activations(basis: Basis, s: Float[Array, "steps"]) -> Float[Array, "steps dofs basis"]:
    """Normalised activations gamma_i(s) (Eq. 3), computed with a log-sum-exp."""
    s = s[:, None, None]
    logits = basis.log_priors - 0.5 * ((s - basis.centres) / basis.widths) ** 2
    active = function_mask(basis)
    if active is not None:  # a masked function's logit is -inf, whatever its centre or width
        logits = jnp.where(active, logits, -jnp.inf)
    return jax.nn.softmax(logits, axis=-1)


def features(
    basis: Basis, s: Float[Array, "steps"], forcing: str
) -> Float[Array, "steps dofs weights"]:
    """Equivalent basis B̄(s): ``[gamma*s]`` (LWR) or ``[gamma*s, gamma]`` (iLWR, Eq. 4)."""
    gamma = activations(basis, s)
    slopes = gamma * s[:, None, None]
    if forcing == "lwr":
        out = slopes
    elif forcing == "ilwr":
        out = jnp.concatenate([slopes, gamma], axis=-1)
    else:
        raise ValueError(f"forcing must be one of {FORCINGS}, got {forcing!r}")
    mask = weight_mask(basis)
    return out if mask is None else out * mask
