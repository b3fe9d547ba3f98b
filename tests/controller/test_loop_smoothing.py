"""Reusing the loop processing's smoothing parameters (calibration_loops.py, static_models.py).

References: ``scipy.interpolate.make_smoothing_spline`` with a given ``lam``, and the
default (GCV) processing of the same loops.
"""
from __future__ import annotations

from functools import cache

import numpy as np
import pytest
from foreign_plants import random_plant
from scipy.interpolate import make_smoothing_spline

from controller.calibration_loops import preprocess_loops, smoothing_parameter
from controller.errors import IdentificationError
from controller.static_models import fit_static_map, fit_static_maps, loop_smoothing


@cache
def _loops(seed: int = 2):
    rec = random_plant(seed).recording()
    spans = [rec.excitation.segment_slice(f"loop{i}") for i in range(1, 5)]
    return [(rec.u_kpa[s], rec.theta_deg[s]) for s in spans]


@pytest.mark.parametrize("lam", [1e-3, 0.3, 30.0, 3e3])
def test_smoothing_parameter_is_recovered_from_the_spline(lam):
    rng = np.random.default_rng(4)
    x = np.sort(rng.uniform(-40.0, 60.0, 45))
    y = 20.0 * np.tanh(x / 25.0) + rng.normal(0.0, 0.4, x.size)
    w = rng.integers(1, 15, x.size).astype(float)
    spline = make_smoothing_spline(x, y, w=w, lam=lam)
    assert smoothing_parameter(spline, x, y, w) == pytest.approx(lam, rel=1e-6)


def test_given_smoothing_reproduces_the_gcv_processing():
    loops = _loops()
    gcv = preprocess_loops(loops)
    lams = [b.smoothing for b in gcv]
    assert all(np.isfinite(lam) and lam > 0.0 for pair in lams for lam in pair)
    again = preprocess_loops(loops, smoothing=lams)
    for a, b in zip(gcv, again, strict=True):
        assert b.smoothing == a.smoothing
        for side in ("theta_loading_deg", "theta_unloading_deg"):
            np.testing.assert_allclose(getattr(b, side), getattr(a, side), rtol=0.0, atol=1e-9)
    # a different smoothing gives a different curve (the parameter is used, not ignored)
    stiff = preprocess_loops(loops, smoothing=[(1e3 * lu, 1e3 * ld) for lu, ld in lams])
    assert np.max(np.abs(stiff[0].theta_loading_deg - gcv[0].theta_loading_deg)) > 1e-3
    with pytest.raises(IdentificationError, match="smoothing has 1 entries for 4 loops"):
        preprocess_loops(loops, smoothing=lams[:1])


def test_loop_smoothing_remembers_the_first_pass_and_the_refit_uses_it():
    loops = _loops()
    maps = fit_static_maps(loops)
    fresh = loop_smoothing(loops)  # remembered from fit_static_maps
    assert fresh == [b.smoothing for b in preprocess_loops(loops)]
    refit = fit_static_map("S3", loops, smoothing=fresh)
    np.testing.assert_allclose(refit.forward_map.everett, maps["S3"].forward_map.everett, rtol=0.0, atol=1e-8)


def test_repeated_static_fit_returns_independent_exact_copies():
    loops = _loops(3)
    first = fit_static_maps(loops)
    again = fit_static_maps([(np.array(u), np.array(y)) for u, y in loops])  # same content, new arrays
    u = np.concatenate([lu for lu, _ in loops])
    for name in ("S1", "S2", "S3"):
        assert again[name] is not first[name]
        assert again[name].to_dict() == first[name].to_dict()
        np.testing.assert_array_equal(again[name].forward_array(u), first[name].copy().forward_array(u))
    # other data: fitted anew, not remembered
    shifted = fit_static_maps([(lu, ly + 1.0) for lu, ly in loops])
    assert shifted["S2"].to_dict() != first["S2"].to_dict()
