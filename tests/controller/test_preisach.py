"""Tests of controller/preisach.py: Everett map, Preisach memory, S3 (Sections III-B-1, III-C, IV-A).

Independent references: discrete relay Preisach systems (individual hysterons switched one
by one, tests/controller/preisach_testsystems.py), and for the staircase formula an analytic
Everett function of a uniform density checked against relays with that density.
"""
from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from preisach_testsystems import P_EXT_KPA, P_FLEX_KPA, RelayPreisach, calibration

from controller.errors import IdentificationError, ModelError
from controller.preisach import (
    EverettMap,
    PreisachMap,
    fit_everett,
    inverse_after_forward_error_percent,
)
from controller.static_models import static_map_from_dict

LO, HI = -40.0, 60.0


def _uniform_everett(n_grid: int = 101) -> EverettMap:
    """Relays +-1 with a uniform density of total weight 1 on the triangle: E = 2 (a - b)^2 / (HI - LO)^2."""
    x = np.linspace(LO, HI, n_grid)
    a, b = np.meshgrid(x, x, indexing="ij")
    e = np.tril(2.0 * (a - b) ** 2 / (HI - LO) ** 2)
    return EverettMap(LO, HI, e, -1.0)


def _uniform_relays(u: np.ndarray, n: int = 400) -> np.ndarray:
    x = np.linspace(LO, HI, n)
    a, b = np.meshgrid(x, x, indexing="ij")
    keep = a > b
    alpha, beta = a[keep], b[keep]
    s = -np.ones(alpha.size)
    out = np.empty(u.size)
    for k, v in enumerate(u):
        s[v >= alpha] = 1.0
        s[v <= beta] = -1.0
        out[k] = s.mean()
    return out


@pytest.fixture(scope="module")
def fitted():
    """S3 fitted on four concentric loops of the relay system with 30 dB noise; the system continues."""
    system = RelayPreisach()
    loops, u_all, clean = calibration(system, noise_db=30.0, seed=0)
    return fit_everett(loops), system, u_all, clean


# ---------------------------------------------------------------- Everett map and memory


def test_staircase_prediction_matches_uniform_density_relays():
    """Mayergoyz's formula on an analytic Everett function against 80k individual relays."""
    rng = np.random.default_rng(4)
    u = np.r_[rng.uniform(LO, HI, 40), np.cumsum(rng.normal(0, 4, 200)).clip(LO, HI), LO, HI, 10, -5, 8]
    em = _uniform_everett()
    pred = em.predict_array(u)
    ref = _uniform_relays(u)
    # relay grid step 0.25 kPa and bilinear interpolation: measured max 0.0076 of the range 2
    np.testing.assert_allclose(pred, ref, atol=0.015)


def test_wiping_out_property_erases_dominated_pairs():
    em = _uniform_everett()
    for v in (40, -30, 20, -10, 10, -5):
        em.predict(v)
    assert em.memory == (40, -30, 20, -10, 10, -5)
    y = em.predict(30.0)  # above 10 and 20: both (max, min) pairs after -30 are wiped out
    assert em.memory == (40, -30, 30.0)
    direct = _uniform_everett()
    for v in (40, -30):
        direct.predict(v)
    assert direct.predict(30.0) == y
    em.predict(-35.0)  # below -30: the pair (-30, 30) is wiped, 40 stays
    assert em.memory == (40, -35.0)
    em.predict(HI)
    assert em.memory == (HI,)
    assert em.predict(LO) == em.y_min


def test_minor_loops_are_congruent():
    """Preisach congruency: loops between the same input extremes have the same output height."""
    heights = []
    for history in ([HI, LO, 35.0, -25.0], [HI, -15.0, 45.0, LO, 5.0]):
        em = _uniform_everett()
        for v in history:
            em.predict(v)
        top = [em.predict(v) for v in (20.0, -10.0, 20.0)]
        heights.append(top[0] - top[1])
        assert top[2] == top[0]  # the loop closes
    assert heights[0] == pytest.approx(heights[1], rel=1e-12)
    assert heights[0] == pytest.approx(2.0 * 30.0**2 / 100.0**2, rel=1e-9)


@settings(max_examples=150, deadline=None)
@given(st.lists(st.floats(0.0, 1.0), min_size=1, max_size=40))
def test_solve_is_the_exact_inverse_of_predict(fractions):
    em = _uniform_everett()
    y_lo, y_hi = em.y_min, em.y_max
    shadow = em.copy()
    for f in fractions:
        y = y_lo + f * (y_hi - y_lo)
        x = em.solve(y)
        assert LO <= x <= HI
        assert shadow.predict(x) == pytest.approx(y, abs=1e-9)
        assert em.memory == pytest.approx(shadow.memory, abs=1e-9)


def test_nan_leaves_memory_alone_and_inputs_are_clamped():
    em = _uniform_everett()
    em.predict(25.0)
    em.predict(-5.0)
    before = em.memory
    assert np.isnan(em.predict(float("nan")))
    assert np.isnan(em.solve(float("nan")))
    assert em.memory == before
    assert em.predict(HI + 50.0) == em.predict(HI)
    assert em.solve(em.y_max + 3.0) == HI
    assert em.value(HI + 1, LO - 1) == em.value(HI, LO) == pytest.approx(2.0)


def test_everett_map_validation():
    good = _uniform_everett(5).everett
    with pytest.raises(ModelError, match="square"):
        EverettMap(LO, HI, good[:, :4], -1.0)
    bad = good.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ModelError, match="NaN"):
        EverettMap(LO, HI, bad, -1.0)
    bad = good.copy()
    bad[2, 2] = 0.1
    with pytest.raises(ModelError, match="diagonal"):
        EverettMap(LO, HI, bad, -1.0)
    with pytest.raises(ModelError, match="x_lo < x_hi"):
        EverettMap(HI, LO, good, -1.0)
    with pytest.raises(ModelError, match="keys"):
        EverettMap.from_dict({"x_lo": LO})
    d = _uniform_everett(5).to_dict()
    d["everett"][3] = d["everett"][3][:2]
    with pytest.raises(ModelError, match="row 3"):
        EverettMap.from_dict(d)
    em = _uniform_everett(5)
    with pytest.raises(ModelError, match="inverse_method"):
        PreisachMap(em, em, "newton")


# ---------------------------------------------------------------- S3 identified from loops


def test_s3_reproduces_its_calibration_loops(fitted):
    """Both start from their own start state (system: 50-step AC demagnetisation)."""
    s3, _, u_all, clean = fitted
    s3.reset()
    pred = s3.forward_array(u_all)
    y_range = float(np.ptp(clean))
    err = np.abs(pred - clean)
    rms = float(np.sqrt(np.mean(err**2)))
    assert rms < 0.02 * y_range  # RMS over all four loops: measured 0.41 %
    after_wipe = int(np.argmax(u_all[:2000]))  # the major maximum erases any start state
    assert err[after_wipe:].max() < 0.02 * y_range  # max from there on: measured 1.2 %
    assert err.max() < 0.05 * y_range  # including the virgin start: measured 2.6 %


def test_s3_predicts_an_unseen_minor_loop_not_centred_on_zero(fitted):
    s3, system, u_all, _ = fitted
    s3.reset()
    s3.forward_array(u_all)  # model memory where the system's is: after the calibration
    lo, hi = -0.3 * P_EXT_KPA, 0.6 * P_FLEX_KPA
    t = np.arange(4000) / 2000
    u = np.r_[np.linspace(0.0, hi, 200), 0.5 * (hi + lo) + 0.5 * (hi - lo) * np.cos(2 * np.pi * t)]
    truth = system.run(u)
    pred = s3.forward_array(u)
    y_range = float(system.everett(HI, LO))
    err = np.abs(pred - truth)[200:]
    assert err.max() < 0.05 * y_range  # max over two cycles: measured 2.6 % (RMS 1.2 %)


def test_s3_everett_surface_matches_the_true_everett_function(fitted):
    s3, system, _, _ = fitted
    rng = np.random.default_rng(7)
    pairs = np.sort(rng.uniform(LO, HI, (200, 2)), axis=1)[:, ::-1]
    err = [abs(s3.forward_map.value(a, b) - system.everett(a, b)) for a, b in pairs]
    y_range = system.everett(HI, LO)
    assert max(err) < 0.03 * y_range  # measured 1.8 %
    assert s3.u_range_kpa == (LO, HI)
    assert s3.theta_range_deg[1] - s3.theta_range_deg[0] == pytest.approx(y_range, rel=0.02)


def test_swapped_inverse_follows_the_calibration_in_reverse(fitted):
    """The paper's inverse (Section III-C): theta -> u through the swapped surface, along the loops."""
    s3, _, u_all, clean = fitted
    swap = PreisachMap(s3.forward_map.copy(), s3.inverse_map.copy(), "swap")
    exact = PreisachMap(s3.forward_map.copy(), s3.inverse_map.copy(), "exact")
    for m in (swap, exact):
        m.reset()
        u_hat = m.inverse_array(clean)
        assert np.sqrt(np.mean((u_hat - u_all) ** 2)) < 0.02 * (HI - LO)  # measured 0.54 % (swap) and 0.49 % (exact)


def test_exact_inverse_starts_consistent_with_the_forward_map(fitted):
    s3, _, _, _ = fitted
    s3.reset()
    theta0 = s3.forward(0.0)
    assert s3.inverse(theta0) == pytest.approx(0.0, abs=1e-9)
    assert s3.forward_map.memory[-1] == 0.0


@pytest.mark.parametrize("method", ["exact", "swap"])
def test_round_trip_is_exact(fitted, method):
    s3, _, u_all, clean = fitted
    m = PreisachMap(s3.forward_map.copy(), s3.inverse_map.copy(), method)
    payload = json.loads(json.dumps(m.to_dict()))
    copy = static_map_from_dict(payload)
    assert isinstance(copy, PreisachMap) and copy.inverse_method == method
    assert copy.to_dict() == m.to_dict()
    for a in (m, copy):
        a.reset()
    u = u_all[::7]
    np.testing.assert_array_equal(copy.forward_array(u), m.forward_array(u))
    np.testing.assert_array_equal(copy.inverse_array(clean[::7]), m.inverse_array(clean[::7]))


def test_fit_everett_rejects_a_single_loop():
    loops, _, _ = calibration(RelayPreisach(), noise_db=None)
    with pytest.raises(IdentificationError, match="at least 2") as info:
        fit_everett(loops[:1])
    assert info.value.segment == "loops"


# ---------------------------------------------------------------- choosing the inverse (issue 12 item 1)


@pytest.mark.parametrize("method", ["swap", "exact"])
def test_the_inverse_method_is_chosen_when_fitting_or_afterwards(method):
    loops, _, _ = calibration(RelayPreisach(), noise_db=None)
    s3 = fit_everett(loops, inverse_method=method)
    assert s3.inverse_method == method and s3.to_dict()["inverse_method"] == method
    other = "exact" if method == "swap" else "swap"
    switched = s3.with_inverse_method(other)
    assert switched.inverse_method == other
    assert switched.forward_map is not s3.forward_map and switched.inverse_map is not s3.inverse_map
    assert {k: v for k, v in switched.to_dict().items() if k != "inverse_method"} == \
        {k: v for k, v in s3.to_dict().items() if k != "inverse_method"}
    with pytest.raises(ModelError, match="inverse_method"):
        s3.with_inverse_method("newton")


def test_inverse_after_forward_error_of_each_method(fitted):
    """Reference: the same chain written out with scalar calls on separate copies; the map's memory is untouched."""
    s3, _, u_all, _ = fitted
    s3.reset()
    s3.forward_array(u_all[:500])
    memory = (s3.forward_map.memory, s3.inverse_map.memory)
    u = np.r_[u_all, HI + 5.0, LO - 5.0]  # beyond the range: compared with the clamped input
    errors = inverse_after_forward_error_percent(s3, u)
    assert (s3.forward_map.memory, s3.inverse_map.memory) == memory
    assert set(errors) == {"swap", "exact"}
    for method, value in errors.items():
        forward = PreisachMap(s3.forward_map.copy(), s3.inverse_map.copy(), method)
        inverse = PreisachMap(s3.forward_map.copy(), s3.inverse_map.copy(), method)
        forward.reset()
        inverse.reset()
        u_hat = np.array([inverse.inverse(forward.forward(float(v))) for v in u])
        expected = 100 * np.sqrt(np.mean((u_hat - np.clip(u, LO, HI)) ** 2)) / (HI - LO)
        assert value == pytest.approx(expected, rel=1e-12)
    assert errors["exact"] < 1e-9
    assert 0.05 < errors["swap"] < 2.0  # measured 0.32 %: the swapped surface misses where the loops did not measure
    with pytest.raises(ModelError, match="no finite input"):
        inverse_after_forward_error_percent(s3, [float("nan")])
