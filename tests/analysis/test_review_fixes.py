"""Regression tests for review findings in the analysis: trial numbering, lag window,
p-value underflow, stale outputs, no pooling of simulated with real sessions."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from fixtures import build_study2

from analysis.lmm_fit import P_FLOOR, wald_test
from analysis.metrics import _number_trials
from analysis.pipeline import analyze
from analysis.signals import xcorr_lag_s


def test_trial_is_the_planned_repetition_even_when_one_is_lost():
    frame = pd.DataFrame({
        "study": "s", "participant": "P01", "simulated": False, "actuator": "small_pouch",
        "trajectory": "triangle_8dps", "condition": "static", "session": ["ses-1", "ses-1", "ses-2"],
        "trial_index": [15, 17, 3], "trial": [1, 3, 1],          # repetition 2 of ses-1 was excluded
    })
    numbered = _number_trials(frame).sort_values(["session", "trial_index"])
    # ses-1 keeps 1 and 3; the later session continues after ses-1's highest repetition
    assert numbered["trial"].tolist() == [1, 3, 4]


def test_real_and_simulated_sessions_are_numbered_apart():
    frame = pd.DataFrame({
        "study": "s", "participant": "P01", "simulated": [True, False], "actuator": "small_pouch",
        "trajectory": "triangle_8dps", "condition": "none", "session": ["ses-1sim", "ses-2"],
        "trial_index": [12, 12], "trial": [1, 1],
    })
    assert _number_trials(frame)["trial"].tolist() == [1, 1]


@pytest.mark.parametrize("fraction", [0.1, 0.45, 0.55, 0.7])
def test_lag_beyond_half_a_period_keeps_its_sign(fraction):
    rate, f = 100.0, 2.0
    t = np.arange(0, 10, 1 / rate)
    period = 1 / f
    ref = np.sin(2 * np.pi * f * t)
    measured = np.sin(2 * np.pi * f * (t - fraction * period))
    lag = xcorr_lag_s(ref, measured, rate, 0.75 * period, max_lead_s=0.25 * period)
    assert lag / period == pytest.approx(fraction, abs=0.01)


def test_p_value_never_underflows_to_zero():
    se, z, p = wald_test(100.0, 1.0)          # z = 100: 2 (1 - Phi(100)) is far below 1e-308
    assert se == 1.0 and z == pytest.approx(100.0)
    assert p == P_FLOOR and p > 0
    assert wald_test(2.0, 1.0)[2] == pytest.approx(0.0455, abs=1e-4)   # ordinary values untouched


def test_rerun_into_the_same_folder_leaves_nothing_stale(tmp_path):
    data = tmp_path / "data"
    build_study2(data, participants=("01", "02", "03"), speeds_dps=(8.0,), trials_per_condition=1,
                 calibration_s=8.0, mvc_s=2.0, tracking_s={8.0: 12.0})
    out = tmp_path / "out"
    (out / "figures").mkdir(parents=True)
    stale = out / "figures" / "fig5b_old_study.png"
    stale.write_bytes(b"old")
    (out / "tables").mkdir()
    (out / "tables" / "replication.csv").write_text("old\n")
    analyze(data, out)
    assert not stale.exists()
    assert not (out / "tables" / "replication.csv").exists() or \
        (out / "tables" / "replication.csv").read_text() != "old\n"
    assert (out / "report.md").is_file()
