"""identify() on a known Hammerstein system (controller/identify.py, hammerstein.py).

The system is generated here: a genuine discrete Preisach model (relay
hysterons on a grid, alpha >= beta, demagnetised start, Gaussian weights
near the diagonal, plus a reversible linear part) followed by a second-order
P(z) with complex poles of a 2 Hz, zeta = 0.7 system and one real zero, unit
DC gain; driven by the shared calibration excitation (140 s at 100 Hz) with
30 dB white measurement noise on the angle. References: the true P(z) (its
frequency response by direct evaluation), scipy.signal.lfilter.
"""
from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from hammerstein_testsystem import DT, MAX_EXT_KPA, MAX_FLEX_KPA, simulate, true_plant
from scipy import signal

from controller.errors import IdentificationError, ModelError
from controller.excitation import calibration_excitation
from controller.hammerstein import HammersteinModel, load_models
from controller.identify import FIT_TABLE_COLUMNS, identify
from controller.laws import LAW_NAMES, make_law
from controller.preisach import PreisachMap
from controller.stability import law_stability
from data_schema.channels import MODEL_NAMES
from data_schema.model_file import ModelFile

SHA = "0123456789abcdef" * 4


@pytest.fixture(scope="module")
def recording():
    exc = calibration_excitation(MAX_FLEX_KPA, MAX_EXT_KPA, DT)
    return exc, exc.t_s, exc.u_kpa, simulate(exc.u_kpa)


@pytest.fixture(scope="module")
def result(recording):
    exc, t, u, y = recording
    return identify(t, u, y, exc.segments)


def test_all_six_models_come_back_with_their_parts(result):
    assert list(result.models) == list(MODEL_NAMES)
    kinds = {"1": "linear", "2": "polynomial", "3": "preisach"}
    for name, model in result.models.items():
        assert isinstance(model, HammersteinModel) and model.name == name
        assert model.static.name == kinds[name[1]]
        assert (model.plant is None) == (model.inverse is None) == name.startswith("S")
    # D_k carries its own copy of S_k's static map: same parameters, separate memory
    for k in "123":
        s, d = result.models[f"S{k}"], result.models[f"D{k}"]
        assert d.static is not s.static and d.static.to_dict() == s.static.to_dict()
    assert result.dt_s == pytest.approx(DT)
    assert result.u_range_kpa == pytest.approx((-MAX_EXT_KPA, MAX_FLEX_KPA), rel=1e-3)


def test_dynamic_models_predict_the_chirp_better_than_static_ones(result):
    fit = {name: m.fit for name, m in result.models.items()}
    for k in "123":
        assert fit[f"D{k}"]["nrmse"] < fit[f"S{k}"]["nrmse"]
    assert fit["D3"]["nrmse"] < 0.5 * fit["S3"]["nrmse"]
    assert fit["D3"]["nrmse"] < 0.2  # 30 dB noise alone gives about 0.03
    assert fit["D3"]["vaf_percent"] > 95.0
    # the figures are those of the stored model: recompute from its own prediction
    # (static-map memory from the first loop on, P(z) at rest at the chirp start)
    trace, d3 = result.trace, result.models["D3"]
    static = type(d3.static).from_dict(d3.static.to_dict())
    v = static.forward_array(np.r_[np.concatenate(trace.loop_u_kpa), trace.chirp_u_kpa])
    vc = v[-trace.chirp_u_kpa.size :]
    pred_chirp = vc[0] + signal.lfilter(d3.plant.num, d3.plant.den, vc - vc[0])
    e = trace.chirp_theta_deg - pred_chirp
    assert fit["D3"]["nrmse"] == pytest.approx(np.sqrt(np.mean(e**2)) / np.std(trace.chirp_theta_deg), rel=1e-9)


def test_identified_plant_matches_the_true_dynamics(result):
    b, a = true_plant()
    f = np.linspace(0.05, 3.0, 60)
    _, h_true = signal.freqz(b, a, worN=f, fs=1 / DT)
    h_true = h_true / (sum(b) / sum(a))
    h = result.models["D3"].plant.freqresp(f)
    assert result.models["D3"].plant.dc_gain() == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(np.abs(h), np.abs(h_true), rtol=0.05)
    np.testing.assert_allclose(np.angle(h, deg=True), np.angle(h_true, deg=True), atol=6.0)
    assert result.models["D3"].fit["p_dc_gain"] == pytest.approx(1.0, abs=0.1)


def test_inverse_filters_have_unit_dc_gain_and_stable_poles(result):
    for name in ("D1", "D2", "D3"):
        inv = result.models[name].inverse
        assert inv.dc_gain() == pytest.approx(1.0, abs=1e-12)
        assert np.max(np.abs(inv.poles())) < 1.0
        assert result.models[name].plant.is_stable()


def test_fit_table_has_one_row_per_model_and_the_documented_columns(result):
    table = result.fit_table()
    assert tuple(table.columns) == FIT_TABLE_COLUMNS
    assert list(table["model"]) == list(MODEL_NAMES)
    assert list(table["static_map"]) == ["linear", "polynomial", "preisach"] * 2
    rows = table.set_index("model")
    assert math.isnan(rows.loc["S1", "f_dc_gain"]) and rows.loc["D2", "f_dc_gain"] == pytest.approx(1.0)
    assert rows.loc["S2", "p_poles"] == () and len(rows.loc["D1", "p_poles"]) == 2
    assert all(abs(p) < 1 for p in rows.loc["D3", "p_poles"])
    everett = result.models["S3"].fit["everett_error_percent"]
    assert set(everett) == {"loop1", "loop2", "loop3", "loop4"}
    assert rows.loc["S3", "everett_error_percent"] == max(everett.values())
    assert math.isnan(rows.loc["D2", "everett_error_percent"])
    # Everett reconstruction of the minor loops within 3 % of the output range (noise ~1 %)
    assert max(everett[f"loop{k}"] for k in (2, 3, 4)) < 3.0


def _random_history(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = np.arange(n) * DT
    target = 18.0 * np.sin(2 * np.pi * 0.3 * t) * np.sin(2 * np.pi * 0.05 * t)
    theta = target + signal.lfilter([0.05], [1, -0.95], rng.normal(scale=4.0, size=n))
    return theta, target


def _law_trace(law, theta, target) -> np.ndarray:
    out = np.empty((theta.size, 4))
    for i, (th, tg) in enumerate(zip(theta.tolist(), target.tolist(), strict=True)):
        out[i, 0] = law.step(th, tg, i * DT)
        out[i, 1:] = law.signals
    return out


def test_model_file_round_trip_gives_identical_law_outputs(result):
    model_file = result.to_model_file(SHA, created_at="2026-01-01T00:00:00+00:00")
    loaded = load_models(ModelFile.from_json(model_file.to_json()))
    assert loaded["D3"].fit == result.models["D3"].fit
    theta, target = _random_history(20_000, seed=3)
    settings = dict(alpha=0.3, lpv_gamma=0.83, lpv_lower_deg=5.0, lpv_upper_deg=10.0, u_range_kpa=result.u_range_kpa)
    for name in LAW_NAMES:
        before = _law_trace(make_law(name, result.models, **settings), theta, target)
        after = _law_trace(make_law(name, loaded, **settings), theta, target)
        np.testing.assert_array_equal(after, before, err_msg=name)
    u = 40.0 * np.sin(2 * np.pi * 0.2 * np.arange(5000) * DT)
    for name in MODEL_NAMES:
        np.testing.assert_array_equal(loaded[name].predict(u), result.models[name].predict(u), err_msg=name)


def test_model_file_carries_range_sample_time_and_source(result):
    mf = result.to_model_file(SHA)
    assert mf.source_sha256 == SHA and mf.dt_s == result.dt_s
    assert (mf.input_range.u_min_kpa, mf.input_range.u_max_kpa) == result.u_range_kpa
    assert mf.models["S1"].lti is None and mf.models["D1"].lti.dt == result.dt_s
    assert mf.models["D3"].fit.everett_error_percent is not None


def test_stability_report_uses_the_laws_own_model_and_condition(result):
    nrmse = result.models["D3"].fit["nrmse"]
    for law in ("dynamic", "dynamic_nolpv"):
        report = result.stability(0.3, law)
        assert report.law == law and report.model == "D3"
        assert report.lam == pytest.approx(1.0 - nrmse)
        assert report.margin == pytest.approx(0.3 - nrmse)
        assert report.stable is (0.3 - nrmse >= 0)
    assert result.stability(0.3) == result.stability(0.3, "dynamic")
    assert result.stability(nrmse / 2).stable is False
    loops_nrmse = result.models["S3"].fit["loops_nrmse"]
    static = result.stability(nrmse / 2, "static")  # Eq. 11's law: stable wherever Kp > k
    assert static.model == "S3" and static.lam == pytest.approx(1.0 - loops_nrmse)
    assert static.stable and static.margin == pytest.approx(nrmse / 2 - loops_nrmse + 50.0 / 1.5)
    assert static == law_stability("static", nrmse / 2, result.models)


def test_figures_are_returned_by_stem_and_save_as_png(result, tmp_path):
    from matplotlib.figure import Figure

    figures = result.figures()
    assert list(figures) == ["fit_loops", "fit_chirp"]
    assert not any(tmp_path.iterdir())
    for stem, fig in figures.items():
        assert isinstance(fig, Figure)
        fig.savefig(tmp_path / f"{stem}.png")
        assert (tmp_path / f"{stem}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_loops_figure_draws_each_loop_and_each_static_map(result):
    (ax,) = result.figures()["fit_loops"].axes
    labels = [line.get_label() for line in ax.lines]
    assert labels == [*result.trace.loop_names, "S1 map", "S2 map", "S3 map"]
    s3 = ax.lines[-1]
    np.testing.assert_array_equal(s3.get_ydata(), np.concatenate(result.trace.loop_pred_deg["S3"]))


# --- bad input: every case raises IdentificationError naming the segment -------------------

def _case(recording, name):
    exc, t, u, y = recording
    t, u, y, segs = t.copy(), u.copy(), y.copy(), copy.deepcopy(exc.segments)
    seg = {s["name"]: s for s in segs}
    sl = {s["name"]: exc.segment_slice(s["name"]) for s in segs}
    if name == "too_short_chirp":
        seg["chirp"]["t_end_s"] = seg["chirp"]["t_start_s"] + 1.0
    elif name == "too_short_loop":
        seg["loop2"]["t_end_s"] = seg["loop2"]["t_start_s"] + 0.3
    elif name == "nan_loop":
        y[sl["loop3"].start + 500] = np.nan
    elif name == "inf_chirp":
        u[sl["chirp"].start + 100] = np.inf
    elif name == "never_reverses":
        n = sl["loop2"].stop - sl["loop2"].start
        u[sl["loop2"]] = np.linspace(-30.0, 40.0, n)
        y[sl["loop2"]] = np.linspace(-15.0, 20.0, n)
    elif name == "flat":
        y[sl["loop1"]] = 3.0
    elif name == "not_nested":
        seg["loop2"]["t_start_s"], seg["loop3"]["t_start_s"] = seg["loop3"]["t_start_s"], seg["loop2"]["t_start_s"]
        seg["loop2"]["t_end_s"], seg["loop3"]["t_end_s"] = seg["loop3"]["t_end_s"], seg["loop2"]["t_end_s"]
    elif name == "chirp_slow":
        tc = t[sl["chirp"]] - t[sl["chirp"]][0]
        u[sl["chirp"]] = 25.0 * np.sin(2 * np.pi * 0.2 * tc)
        y = simulate(u)
    elif name == "missing_loop":
        segs = [s for s in segs if s["name"] != "loop3"]
    elif name == "missing_chirp":
        segs = [s for s in segs if s["name"] != "chirp"]
    elif name == "overlap":
        seg["loop2"]["t_start_s"] -= 1.0
    elif name == "outside":
        seg["chirp"]["t_end_s"] += 10.0
    elif name == "chirp_inverted":
        yc = y[sl["chirp"]]
        y[sl["chirp"]] = 2 * yc.mean() - yc
    elif name == "duplicate":
        segs.append(dict(seg["loop4"]))
    return t, u, y, segs


BAD_CASES = [
    ("too_short_chirp", "chirp", "too short"),
    ("too_short_loop", "loop2", "too few samples"),
    ("nan_loop", "loop3", "non-finite"),
    ("inf_chirp", "chirp", "non-finite"),
    ("never_reverses", "loop2", "never reverses"),
    ("flat", "loop1", "flat"),
    ("not_nested", "loop3", "not nested"),
    ("chirp_slow", "chirp", "no excitation above 1 Hz"),
    ("missing_loop", "loop3", "segment missing"),
    ("missing_chirp", "chirp", "segment missing"),
    ("overlap", "loop2", "overlap"),
    ("outside", "chirp", "outside the recording"),
    ("duplicate", "loop4", "more than once"),
    # every restart of the P fit fails on an inverted chirp: about 10 s, so CI runs it (-m slow)
    pytest.param("chirp_inverted", "chirp", "disagree (sign or scale)", marks=pytest.mark.slow),
]


@pytest.mark.parametrize(("case", "segment", "needle"), BAD_CASES,
                         ids=[getattr(c, "values", c)[0] for c in BAD_CASES])
def test_bad_input_raises_identification_error_naming_the_segment(recording, case, segment, needle):
    t, u, y, segs = _case(recording, case)
    with pytest.raises(IdentificationError) as info:
        identify(t, u, y, segs)
    assert info.value.segment == segment
    message = str(info.value)
    assert message.startswith(f"{segment}: ")
    assert needle in message


def test_recording_level_errors():
    t = np.arange(100) * DT
    with pytest.raises(IdentificationError, match="recording: t_s, u_kpa and theta_deg differ in length"):
        identify(t, np.zeros(99), np.zeros(100), [])
    bad_t = t.copy()
    bad_t[50] = bad_t[49]
    with pytest.raises(IdentificationError, match="recording: t_s is not strictly increasing"):
        identify(bad_t, np.zeros(100), np.zeros(100), [])


def test_loop_count_follows_n_loops():
    exc = calibration_excitation(MAX_FLEX_KPA, MAX_EXT_KPA, DT, loops=3)
    y = simulate(exc.u_kpa, seed=1)
    with pytest.raises(IdentificationError, match="loop4: segment missing"):
        identify(exc.t_s, exc.u_kpa, y, exc.segments)
    result = identify(exc.t_s, exc.u_kpa, y, exc.segments, n_loops=3)
    assert set(result.models["S3"].fit["everett_error_percent"]) == {"loop1", "loop2", "loop3"}
    with pytest.raises(IdentificationError, match="loop3: segment not expected"):
        identify(exc.t_s, exc.u_kpa, y, exc.segments, n_loops=2)


# --- issue 12 item 1: the S3 inverse is chosen at identification; both methods' cost is reported


@pytest.fixture(scope="module")
def swap_result(recording):
    exc, t, u, y = recording
    return identify(t, u, y, exc.segments, s3_inverse="swap")


def test_s3_inverse_is_the_chosen_one_and_changes_no_fitted_parameter(result, swap_result):
    for name in ("S3", "D3"):
        assert result.models[name].static.inverse_method == "exact"
        assert swap_result.models[name].static.inverse_method == "swap"
        swap_map, exact_map = swap_result.models[name].static, result.models[name].static
        for side in ("forward_map", "inverse_map"):
            a, b = getattr(swap_map, side), getattr(exact_map, side)
            np.testing.assert_allclose(a.everett, b.everett, rtol=1e-9, atol=1e-12)
            assert (a.x_lo, a.x_hi, a.y_min) == pytest.approx((b.x_lo, b.x_hi, b.y_min), rel=1e-12)
        swap_fit, exact_fit = swap_result.models[name].fit, result.models[name].fit
        assert set(swap_fit) == set(exact_fit)
        for key, value in exact_fit.items():  # the same fit, up to floating-point reordering
            expected = pytest.approx(value, rel=1e-9) if isinstance(value, float) else value
            assert swap_fit[key] == expected, key
    # F(z)'s fit starts from a least-squares solve whose last bits vary with the BLAS threads, and
    # its optimiser carries that to ~1e-8: the same fit, within 1e-6
    for part, rtol in (("plant", 1e-9), ("inverse", 1e-6)):
        np.testing.assert_allclose(getattr(swap_result.models["D3"], part).num,
                                   getattr(result.models["D3"], part).num, rtol=rtol)
        np.testing.assert_allclose(getattr(swap_result.models["D3"], part).den,
                                   getattr(result.models["D3"], part).den, rtol=rtol)
    for name in ("S1", "S2", "D1", "D2"):
        assert not isinstance(swap_result.models[name].static, PreisachMap)
        assert "s3_inverse_error_swap_percent" not in swap_result.models[name].fit


def test_both_inverse_after_forward_errors_are_reported(result, swap_result):
    """Reference: the loops' input through the stored forward map, then each inverse, against the input."""
    loop_u = np.concatenate(result.trace.loop_u_kpa)
    s3 = result.models["S3"].static
    lo, hi = s3.u_range_kpa
    for method in ("swap", "exact"):
        m = PreisachMap(s3.forward_map.copy(), s3.inverse_map.copy(), method)
        m.reset()
        theta = np.array([m.forward(v) for v in loop_u])
        m.reset()  # forward and inverse keep their own memories: this resets both to the start state
        u_hat = np.array([m.inverse(v) for v in theta])
        expected = 100.0 * np.sqrt(np.mean((u_hat - loop_u) ** 2)) / (hi - lo)
        for res in (result, swap_result):
            assert res.models["S3"].fit[f"s3_inverse_error_{method}_percent"] == pytest.approx(expected, rel=1e-9)
            assert res.models["D3"].fit[f"s3_inverse_error_{method}_percent"] == pytest.approx(expected, rel=1e-9)
    fit = result.models["S3"].fit
    assert fit["s3_inverse_error_exact_percent"] < 1e-6  # the exact inverse of the forward map
    assert 0.05 < fit["s3_inverse_error_swap_percent"] < 5.0  # the swapped surface: measured 3.2 % here
    rows = swap_result.fit_table().set_index("model")
    assert list(rows["s3_inverse"]) == ["", "", "swap", "", "", "swap"]
    assert rows.loc["D3", "s3_inverse_error_swap_percent"] == fit["s3_inverse_error_swap_percent"]
    assert math.isnan(rows.loc["D1", "s3_inverse_error_exact_percent"])


@pytest.mark.parametrize("method", ["swap", "exact"])
def test_model_file_round_trips_the_s3_inverse(result, swap_result, method):
    res = swap_result if method == "swap" else result
    model_file = ModelFile.from_json(res.to_model_file(SHA).to_json())
    assert model_file.s3_inverse == method
    assert model_file.models["D3"].fit.s3_inverse_error_swap_percent == \
        res.models["D3"].fit["s3_inverse_error_swap_percent"]
    loaded = load_models(model_file)
    assert loaded["S3"].static.inverse_method == loaded["D3"].static.inverse_method == method
    theta = np.linspace(-10.0, 15.0, 400)
    for name in ("S3", "D3"):
        loaded[name].static.reset()
        res.models[name].static.reset()
        np.testing.assert_array_equal(loaded[name].static.inverse_array(theta),
                                      res.models[name].static.inverse_array(theta))


def test_unknown_s3_inverse_is_refused(recording):
    exc, t, u, y = recording
    with pytest.raises(ModelError, match=r"s3_inverse: must be one of \['swap', 'exact'\], got 'newton'"):
        identify(t, u, y, exc.segments, s3_inverse="newton")
