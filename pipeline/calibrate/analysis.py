"""Macro-properties from laboratory curves: elastic constants, strengths, the Mohr-Coulomb envelope.

Sign convention: stresses and strains are positive in compression (geomechanics). In 2D the
isotropic elastic law of an assembly per metre of thickness reads, for increments from a
reference state,

    d eps_a = (d sigma_a - nu d sigma_l) / E,    d eps_l = (d sigma_l - nu d sigma_a) / E,

with a = axial, l = lateral; :func:`elastic_constants` solves both equations for (1/E, nu/E)
by least squares, so an imperfect servo (sigma_l not exactly constant) does not bias E, nu.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Elastic part of a compression curve: the samples before BREAKAGE_FRACTION of the bonds
#: have broken (on the bonded packings the deviator keeps hardening for several per cent of
#: strain while bonds break and contacts slide; a window up to half of that peak, PFC's E50,
#: measured the dilatancy of the hardening), and within them the deviator rise between these
#: fractions of its largest value.
ELASTIC_WINDOW = (0.1, 0.5)
BREAKAGE_FRACTION = 0.02
#: Residual strength: mean deviator over this last fraction of the axial strain range.
RESIDUAL_TAIL = 0.1


@dataclass(frozen=True)
class Envelope:
    """Mohr-Coulomb envelope sigma_1 = q + b sigma_3 fitted to peak stresses."""

    cohesion: float
    friction_angle: float
    intercept: float
    slope: float


def elastic_constants(
    sigma_a: np.ndarray,
    sigma_l: np.ndarray,
    eps_a: np.ndarray,
    eps_l: np.ndarray,
    window: tuple[float, float] = ELASTIC_WINDOW,
) -> tuple[float, float]:
    """Young's modulus [Pa] and Poisson's ratio from the elastic part of a biaxial test.

    Parameters
    ----------
    sigma_a, sigma_l : numpy.ndarray
        Axial and lateral stress [Pa], compression positive, in loading order.
    eps_a, eps_l : numpy.ndarray
        Axial and lateral strain, compression positive, from the same samples.
    window : (float, float)
        Samples before the peak whose deviator ``sigma_a - sigma_l`` (above its first value)
        lies between these fractions of the peak deviator rise are used.

    Returns
    -------
    (float, float)
        E [Pa] and nu.
    """
    dev = sigma_a - sigma_l
    peak = int(np.argmax(dev))
    rise = dev[: peak + 1] - dev[0]
    top = rise[-1]
    use = np.nonzero((rise >= window[0] * top) & (rise <= window[1] * top))[0]
    if use.size < 3:
        raise ValueError(f"only {use.size} samples in the elastic window; load more slowly or sample more often")
    i0 = use[0]
    ds_a = sigma_a[use] - sigma_a[i0]
    ds_l = sigma_l[use] - sigma_l[i0]
    de_a = eps_a[use] - eps_a[i0]
    de_l = eps_l[use] - eps_l[i0]
    # unknowns (s, t) = (1/E, nu/E): de_a = s ds_a - t ds_l ; de_l = s ds_l - t ds_a
    a = np.concatenate([np.stack([ds_a, -ds_l], axis=1), np.stack([ds_l, -ds_a], axis=1)])
    rhs = np.concatenate([de_a, de_l])
    (s, t), *_ = np.linalg.lstsq(a, rhs, rcond=None)
    return float(1.0 / s), float(t / s)


def peak_and_residual(eps_a: np.ndarray, sigma_a: np.ndarray, sigma_l: np.ndarray) -> tuple[float, float, float, bool]:
    """Peak axial stress sigma_1 [Pa], residual sigma_1 [Pa], the axial strain at peak, and
    whether the peak was reached (it lies before the last :data:`RESIDUAL_TAIL` of the strain
    range; otherwise the "peak" is the largest stress of a still hardening curve).

    The residual is the mean over the last :data:`RESIDUAL_TAIL` of the strain range.
    """
    peak = int(np.argmax(sigma_a - sigma_l))
    tail = eps_a >= eps_a[-1] - RESIDUAL_TAIL * (eps_a[-1] - eps_a[0])
    reached = not bool(tail[peak])
    return float(sigma_a[peak]), float(np.mean(sigma_a[tail])), float(eps_a[peak]), reached


def mohr_coulomb(sigma_3: np.ndarray, sigma_1: np.ndarray) -> Envelope:
    """Least-squares Mohr-Coulomb envelope through peak (sigma_3, sigma_1) pairs.

    ``sigma_1 = 2 c cos(phi) / (1 - sin(phi)) + sigma_3 (1 + sin(phi)) / (1 - sin(phi))``.

    Raises
    ------
    ValueError
        Fewer than two confining pressures, or a slope below 1 (no friction angle).
    """
    sigma_3 = np.asarray(sigma_3, np.float64)
    sigma_1 = np.asarray(sigma_1, np.float64)
    if np.unique(sigma_3).size < 2:
        raise ValueError("the envelope needs at least two confining pressures")
    slope, intercept = np.polyfit(sigma_3, sigma_1, 1)
    if slope <= 1.0:
        raise ValueError(f"envelope slope {slope:.4g} <= 1: strength does not grow with confinement")
    sin_phi = (slope - 1.0) / (slope + 1.0)
    phi = math.asin(sin_phi)
    cohesion = intercept * (1.0 - sin_phi) / (2.0 * math.cos(phi))
    return Envelope(float(cohesion), float(math.degrees(phi)), float(intercept), float(slope))


def elastic_end(broken: np.ndarray, bonds: int, fraction: float = BREAKAGE_FRACTION) -> int:
    """Number of leading samples before ``fraction`` of the ``bonds`` have broken (all if none)."""
    broken = np.asarray(broken)
    past = np.nonzero(broken - broken[0] > fraction * max(bonds, 1))[0]
    return int(past[0]) if past.size else int(broken.size)


def affine_strain(ref: np.ndarray, cur: np.ndarray) -> np.ndarray:
    """Best-fit (least-squares) displacement gradient of ``cur - ref`` over the points, (2, 2).

    The small-strain tensor is its symmetric part; extension positive.
    """
    r = ref - ref.mean(axis=0)
    u = (cur - cur.mean(axis=0)) - r
    grad, *_ = np.linalg.lstsq(r, u, rcond=None)  # u = r @ grad  ->  du_j / dx_i = grad[i, j]
    return grad.T
