"""Wavelet and analytic 2D solutions used by the seismic stage and its tests.

Conventions: time signals are sampled at ``t = n * dt``; Fourier transforms follow numpy
(``X(w) = sum x(t) exp(-i w t)``), so an outgoing 2D wave is ``H0^(2)(k r)``.

Acoustic: the pressure ``p`` of the solver satisfies, in a homogeneous medium,
``(1/c^2) p_tt - lap p = w(t) delta(x - x_s)``, so ``p = G_c * w`` with the 2D Green's
function ``G_c(r, t) = H(t - r/c) / (2 pi sqrt(t^2 - r^2/c^2))``.

Elastic: a point force ``F(t) e_j`` (N/m, plane strain) gives the displacement
``u_i = G_ij * F`` with ``G_ij(w) = [k_b^2 g_b delta_ij + d_i d_j (g_b - g_a)] / (rho w^2)``,
``g_c = (-i/4) H0^(2)(w r / c)`` solving ``(lap + k^2) g = -delta``. An explosive source of
the solver's convention (:mod:`pipeline.seismic.operators`) gives the pressure
``-(sxx + szz)/2 = (lam + mu)/(lam + 2 mu) * G_vp * w``.
"""

from __future__ import annotations

import numpy as np
from scipy.special import hankel2

__all__ = [
    "ricker",
    "ricker_upper_frequency",
    "zero_dc",
    "acoustic_green_2d",
    "elastic_force_velocity_2d",
    "elastic_explosive_pressure_2d",
]

#: Upper frequency of a Ricker wavelet as a multiple of its peak frequency: the amplitude
#: spectrum f^2/f0^2 exp(1 - f^2/f0^2) has fallen to 3.3% of its peak at 2.5 f0.
RICKER_UPPER_FACTOR = 2.5


def ricker(t: np.ndarray, f0: float, t0: float | None = None) -> np.ndarray:
    """Ricker wavelet (second derivative of a Gaussian, unit peak).

    Parameters
    ----------
    t : ndarray
        Times [s].
    f0 : float
        Peak frequency [Hz].
    t0 : float, optional
        Time of the peak [s]; default ``1 / f0`` (the wavelet starts at ~1e-4 of its peak).

    Returns
    -------
    ndarray
        ``(1 - 2 (pi f0 (t - t0))^2) exp(-(pi f0 (t - t0))^2)``.
    """
    t0 = 1.0 / f0 if t0 is None else t0
    a = (np.pi * f0 * (np.asarray(t, dtype=float) - t0)) ** 2
    w = (1.0 - 2.0 * a) * np.exp(-a)
    # the far tail underflows to subnormal numbers, which a process that has loaded code
    # compiled with -ffast-math (Devito's operators) flushes to zero: set them to zero here,
    # so that the wavelet is the same number in every process
    return np.where(np.abs(w) < np.finfo(np.float64).tiny, 0.0, w)


def zero_dc(wavelet: np.ndarray, dt: float, f0: float) -> np.ndarray:
    """Remove the net area of a sampled wavelet (truncated at ``t = 0``) over its first ``2/f0``.

    A Ricker starting at ``t = 0`` keeps a small net area (3.7e-4 of its positive lobe's
    for ``t0 = 1/f0``); injected into a rate equation it would drive a static field that
    grows linearly for the whole record. A Hann-weighted correction over the wavelet's
    support makes ``sum(w) = 0`` exactly.

    Parameters
    ----------
    wavelet : ndarray
        Samples at ``n * dt``.
    dt : float
        Sample interval [s].
    f0 : float
        Peak frequency [Hz].

    Returns
    -------
    ndarray
        Corrected copy.
    """
    w = np.asarray(wavelet, dtype=float).copy()
    n = max(int(round(2.0 / (f0 * dt))), 2)
    n = min(n, w.size)
    h = np.hanning(n + 2)[1:-1]
    w[:n] -= w.sum() / h.sum() * h
    return w


def ricker_upper_frequency(f0: float) -> float:
    """Highest frequency the dispersion guard accounts for: ``2.5 * f0`` [Hz]."""
    return RICKER_UPPER_FACTOR * f0


def _spectrum(signal: np.ndarray, dt: float, pad: int) -> tuple[np.ndarray, np.ndarray, int]:
    n = int(2 ** np.ceil(np.log2(pad * len(signal))))
    spec = np.fft.rfft(signal, n)
    omega = 2.0 * np.pi * np.fft.rfftfreq(n, dt)
    return spec, omega, n


def _g(omega: np.ndarray, r: float, c: float) -> np.ndarray:
    """Frequency-domain 2D Helmholtz Green's function (numpy sign convention); 0 at w = 0."""
    out = np.zeros_like(omega, dtype=complex)
    nz = omega > 0
    out[nz] = -0.25j * hankel2(0, omega[nz] * r / c)
    return out


def acoustic_green_2d(r: float, c: float, wavelet: np.ndarray, dt: float, pad: int = 8) -> np.ndarray:
    """Pressure at distance ``r`` from a point source in a homogeneous 2D acoustic medium.

    Parameters
    ----------
    r : float
        Source-receiver distance [m] (> 0).
    c : float
        Velocity [m/s].
    wavelet : ndarray
        Source time function ``w`` sampled at ``n * dt`` (zero before the first sample).
    dt : float
        Sample interval [s].
    pad : int
        Zero padding factor of the FFT (the 2D tail decays slowly).

    Returns
    -------
    ndarray
        ``(G_c * w)(n dt)``, same length as ``wavelet``.
    """
    spec, omega, n = _spectrum(wavelet, dt, pad)
    return np.fft.irfft(spec * _g(omega, r, c), n)[: len(wavelet)]


def elastic_force_velocity_2d(
    offset: tuple[float, float],
    vp: float,
    vs: float,
    rho: float,
    wavelet: np.ndarray,
    dt: float,
    force: int = 1,
    pad: int = 8,
) -> np.ndarray:
    """Particle velocity from a point force in a homogeneous 2D (plane-strain) elastic medium.

    Parameters
    ----------
    offset : (float, float)
        Receiver minus source position ``(dx, dz)`` [m].
    vp, vs, rho : float
        P and S velocity [m/s], density [kg/m3].
    wavelet : ndarray
        Force time function [N/m] sampled at ``n * dt``.
    dt : float
        Sample interval [s].
    force : int
        Direction of the force: 0 = x, 1 = z.
    pad : int
        FFT zero padding factor.

    Returns
    -------
    ndarray, shape (2, nt)
        ``(v_x, v_z)`` [m/s].
    """
    dxz = np.asarray(offset, dtype=float)
    r = float(np.hypot(*dxz))
    gam = dxz / r
    spec, omega, n = _spectrum(wavelet, dt, pad)
    nz = omega > 0
    w = omega[nz]
    out = np.zeros((2, len(wavelet)))
    terms = {}
    for name, c in (("a", vp), ("b", vs)):
        k = w / c
        h0, h1 = hankel2(0, k * r), hankel2(1, k * r)
        g = -0.25j * h0
        gp = 0.25j * k * h1  # dg/dr
        gpp = 0.25j * k**2 * (h0 - h1 / (k * r))  # d2g/dr2
        terms[name] = (g, gp, gpp)
    gb = terms["b"][0]
    dg_p = terms["b"][1] - terms["a"][1]
    dg_pp = terms["b"][2] - terms["a"][2]
    for i in range(2):
        delta = 1.0 if i == force else 0.0
        didj = gam[i] * gam[force] * dg_pp + (delta - gam[i] * gam[force]) * dg_p / r
        gij = ((w / vs) ** 2 * gb * delta + didj) / (rho * w**2)
        full = np.zeros_like(spec)
        full[nz] = 1j * w * gij * spec[nz]
        out[i] = np.fft.irfft(full, n)[: len(wavelet)]
    return out


def elastic_explosive_pressure_2d(
    r: float, vp: float, vs: float, rho: float, wavelet: np.ndarray, dt: float, pad: int = 8
) -> np.ndarray:
    """Pressure ``-(sxx + szz)/2`` from the solver's explosive source in a homogeneous solid.

    Parameters
    ----------
    r : float
        Distance [m].
    vp, vs, rho : float
        Medium [m/s, m/s, kg/m3].
    wavelet : ndarray
        Source wavelet sampled at ``n * dt``.
    dt : float
        Sample interval [s].
    pad : int
        FFT zero padding factor.

    Returns
    -------
    ndarray
        ``(lam + mu) / (lam + 2 mu) * (G_vp * w)``.
    """
    mu = rho * vs**2
    lam = rho * vp**2 - 2.0 * mu
    return (lam + mu) / (lam + 2.0 * mu) * acoustic_green_2d(r, vp, wavelet, dt, pad)
