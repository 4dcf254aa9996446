"""The fault-band metric on synthetic bands: wide bands fitted along their axis (not across),
bands touched by a weaker antithetic band or cut by an open crack, and no dip where there is
no band (NaN and a flag)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline import metrics

H = 2.0  # cell size [m]
X = np.arange(0.0, 240.0, H) + H / 2
Z = np.arange(0.0, 60.0, H) + H / 2


def band(dip: float, sigma: float, peak: float = 0.5, x0: float = 110.0, side: float = 1.0) -> np.ndarray:
    """Gaussian shear profile across a plane through (x0, 0) dipping ``dip`` towards ``side``."""
    xx, zz = np.meshgrid(X, Z)
    t = math.radians(dip)
    # plane rises away from the hanging wall: x = x0 - side z / tan(dip); normal distance
    d = ((xx - x0) * math.sin(t) + side * zz * math.cos(t)) / 1.0
    return peak * np.exp(-0.5 * (d / sigma) ** 2)


def noisy(field: np.ndarray, seed: int = 0, level: float = 0.01) -> np.ndarray:
    return field + level * np.random.default_rng(seed).random(field.shape)


@pytest.mark.parametrize("dip", [55.0, 70.0, 80.0])
@pytest.mark.parametrize("sigma", [2.0, 6.0, 9.0])
def test_wide_band_is_fitted_along_its_axis(dip, sigma):
    """A band up to ~20 m wide (FWHM 2.35 sigma) in a 60 m cover: dip within 1.5 degrees."""
    fit = metrics.fit_fault_band(X, Z, noisy(band(dip, sigma)), 0.05, "right")
    assert fit.ok, fit
    assert fit.dip == pytest.approx(dip, abs=1.5)


def test_left_dipping_band():
    fit = metrics.fit_fault_band(X, Z, noisy(band(65.0, 4.0, side=-1.0)), 0.05, "left")
    assert fit.dip == pytest.approx(65.0, abs=1.5)


def test_weaker_antithetic_band_touching_the_main_one_does_not_tilt_it():
    main = band(70.0, 4.0)
    # an antithetic band (dipping the other way) of a third of the peak, meeting it at the top
    anti = band(70.0, 3.0, peak=0.17, x0=50.0, side=-1.0)
    fit = metrics.fit_fault_band(X, Z, noisy(np.maximum(main, anti)), 0.05, "right")
    assert fit.dip == pytest.approx(70.0, abs=2.0)


def test_band_cut_by_an_open_crack_is_found():
    """An opening (no rock, NaN) two cells wide along the band's axis is bridged."""
    field = noisy(band(75.0, 5.0))
    crack = np.abs(band(75.0, 1.0, peak=1.0)) > 0.6
    field[crack & (np.meshgrid(X, Z)[1] > 20)] = np.nan
    fit = metrics.fit_fault_band(X, Z, field, 0.05, "right")
    assert fit.dip == pytest.approx(75.0, abs=2.0)


def test_no_dip_without_a_band():
    """Cells below the threshold, scattered damage and a basal shear layer give NaN and a flag."""
    quiet = noisy(np.zeros((Z.size, X.size)), level=0.04)
    fit = metrics.fit_fault_band(X, Z, quiet, 0.05, "right")
    assert not fit.ok and fit.flag == metrics.FLAG_TOO_FEW

    rng = np.random.default_rng(3)
    scattered = quiet.copy()
    scattered[rng.random(quiet.shape) < 0.03] = 0.3
    fit = metrics.fit_fault_band(X, Z, scattered, 0.05, "right")
    assert not fit.ok and fit.flag in (metrics.FLAG_SHORT, metrics.FLAG_GAPPY)

    basal = quiet.copy()
    basal[:2] = 0.4
    fit = metrics.fit_fault_band(X, Z, basal, 0.05, "right")
    assert not fit.ok and fit.flag in (metrics.FLAG_TOO_FEW, metrics.FLAG_SHORT)
    assert math.isnan(metrics.band_width(X, Z, basal, 0.05, fit)[0])


def test_broad_bending_zone_is_no_fault():
    """A cantilever's flexure: shear above the threshold over a blob as wide as it is high."""
    xx, zz = np.meshgrid(X, Z)
    blob = 0.2 * np.exp(-(((xx - 100.0) / 25.0) ** 2) - ((zz - 30.0) / 25.0) ** 2)
    fit = metrics.fit_fault_band(X, Z, noisy(blob), 0.05, "right")
    assert not fit.ok
