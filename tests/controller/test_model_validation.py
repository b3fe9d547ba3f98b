"""Models that must never drive a person are refused on load; faults stay contained.

Review findings: an unstable or altered model file loaded silently; a NaN from an
overflowing filter passed the law's limit; calibration recordings with skipped ticks
were fitted as if evenly sampled; a non-number command did not vent.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hammerstein_testsystem import DT, MAX_EXT_KPA, MAX_FLEX_KPA, simulate

from controller.errors import IdentificationError, ModelError
from controller.excitation import calibration_excitation
from controller.hammerstein import load_models
from controller.identify import identify
from controller.laws import make_law
from data_schema.model_file import ModelFile
from hardware.errors import RigCommandError
from hardware.sim import SimulatedRig


@pytest.fixture(scope="module")
def model_json():
    exc = calibration_excitation(MAX_FLEX_KPA, MAX_EXT_KPA, DT)
    result = identify(exc.t_s, exc.u_kpa, simulate(exc.u_kpa), exc.segments)
    return result.to_model_file("ab" * 32).model_dump_json()


def _edited(model_json: str, edit) -> ModelFile:
    doc = json.loads(model_json)
    edit(doc)
    return ModelFile.model_validate(doc)


def test_identified_file_loads(model_json):
    models = load_models(ModelFile.model_validate_json(model_json), dt_s=DT)
    assert set(models) == {"S1", "S2", "S3", "D1", "D2", "D3"}


def test_unstable_inverse_refused(model_json):
    def edit(doc):  # poles at radius 1.05: still unity DC gain per Eq. 18, but unstable
        den = [1.0, -2.0 * 1.05 * math.cos(0.1), 1.05**2]
        num = doc["models"]["D3"]["inverse"]["num"]
        num[0] = 1.0 + den[1] + den[2] - num[1] - num[2]
        doc["models"]["D3"]["inverse"]["den"] = den
    with pytest.raises(ModelError, match=r"D3: inverse F\(z\) is unstable \(pole radius 1.05"):
        load_models(_edited(model_json, edit))


def test_unstable_plant_refused(model_json):
    def edit(doc):
        lti = doc["models"]["D1"]["lti"]
        lti["den"] = [1.0, -2.1, 1.1025]       # double pole at 1.05
        lti["num"] = [sum(lti["den"]), 0.0]     # unit DC gain kept
    with pytest.raises(ModelError, match=r"D1: plant P\(z\) is unstable"):
        load_models(_edited(model_json, edit))


def test_inverse_dc_gain_must_be_one(model_json):
    def edit(doc):
        doc["models"]["D2"]["inverse"]["num"] = [3 * c for c in doc["models"]["D2"]["inverse"]["num"]]
    with pytest.raises(ModelError, match=r"D2: inverse F\(z\) must have unit DC gain, has 3"):
        load_models(_edited(model_json, edit))


def test_sample_time_must_match_the_loop(model_json):
    with pytest.raises(ModelError, match="identified at dt = 0.01 s, the loop runs at dt = 0.002 s"):
        load_models(ModelFile.model_validate_json(model_json), dt_s=0.002)


def test_static_range_must_match_file_range(model_json):
    def edit(doc):
        doc["input_range"]["u_max_kpa"] = 90.0
    with pytest.raises(ModelError, match="static map range .* differs from the file's input range"):
        load_models(_edited(model_json, edit))


def test_calibration_with_skipped_ticks_is_refused():
    exc = calibration_excitation(MAX_FLEX_KPA, MAX_EXT_KPA, DT)
    keep = np.ones(exc.t_s.size, bool)
    keep[5000:5003] = False                     # three ticks lost after an overrun
    y = simulate(exc.u_kpa)
    with pytest.raises(IdentificationError, match=r"recording: 1 gap\(s\) in the sampling \(first: 0.0400 s"):
        identify(exc.t_s[keep], exc.u_kpa[keep], y[keep], exc.segments)


def test_overflowing_filter_gives_zero_and_a_fault(model_json):
    models = load_models(ModelFile.model_validate_json(model_json))
    law = make_law("dynamic_nolpv", models, alpha=0.3, lpv_gamma=0.83, lpv_lower_deg=5, lpv_upper_deg=10,
                   u_range_kpa=(-MAX_EXT_KPA, MAX_FLEX_KPA))
    law.step(0.0, 0.0, 0.0)
    out = law.step(1e308, 0.0, 0.01)             # F's state overflows to inf: the law clamps
    assert -MAX_EXT_KPA <= out <= MAX_FLEX_KPA
    out = law.step(1e308, 0.0, 0.02)             # inf - inf in F: NaN, which the law turns into zero
    assert out == 0.0
    assert law.fault


@pytest.mark.parametrize("bad", [None, "10", object()])
def test_non_number_command_vents(bad):
    rig = SimulatedRig(participant_id="V01", time_source=lambda: 0.0)
    with rig:
        rig.command(30.0)
        if bad == "10":   # a numeric string is a number to float(): sent, not a fault
            assert rig.command(bad) == (10.0, 0.0)
            return
        with pytest.raises(RigCommandError, match="not a number; actuators vented"):
            rig.command(bad)
        assert rig.last_command_kpa == (0.0, 0.0)


# --- issue 11 item 10: the model-file check covers the Preisach map (Section III-B-1)


def _scale_everett(side: str, factor: float):
    def edit(doc):
        surface = doc["models"]["D3"]["static"][side]
        surface["everett"] = [[factor * v for v in row] for row in surface["everett"]]
    return edit


def _lower_one_node(doc):  # E[60, 10] below E[59, 10]: a loading branch that turns back down
    rows = doc["models"]["S3"]["static"]["forward"]["everett"]
    rows[60][10] = rows[59][10] - 1.0


def _raise_one_column(doc):  # E(alpha, beta_20) above E(alpha, beta_19): an unloading branch that turns back up
    rows = doc["models"]["D3"]["static"]["forward"]["everett"]
    top = max(max(row) for row in rows)
    for i in range(21, len(rows)):
        rows[i][20] += top


def _shift_angles(doc):  # the whole forward map moved 500 deg away from what was recorded
    doc["models"]["D3"]["static"]["forward"]["y_min"] += 500.0


TAMPERINGS = {
    "D3 forward negated": (_scale_everett("forward", -1.0), r"model D3: forward: Everett surface at E\[1, 0\] = "
                                                            r"-[0-9.e+-]+ is negative"),
    "D3 forward x 1e6": (_scale_everett("forward", 1e6), r"model D3: the forward Preisach map predicts angles from "
                                                         r"-24.36\d* to 5.28\d*e\+07 deg, outside the calibration's"),
    "D3 inverse x 1e6": (_scale_everett("inverse", 1e6), r"model D3: the inverse Preisach map commands from -45 to "
                                                         r"1.05e\+08 kPa, outside the calibration's -45 to 60 kPa"),
    "S3 not monotone in alpha": (_lower_one_node, r"model S3: forward: Everett surface at E\[60, 10\] = .* "
                                                  r"decreases in alpha"),
    "D3 not monotone in beta": (_raise_one_column, r"model D3: forward: Everett surface at E\[21, 20\] = .* "
                                                   r"increases in beta"),
    "D3 angles far outside": (_shift_angles, r"model D3: the forward Preisach map predicts angles from 475.6\d* to 528.4\d* deg"),
}


@pytest.mark.parametrize("case", list(TAMPERINGS))
def test_tampered_preisach_map_is_refused_on_load_with_one_line(model_json, tmp_path, case):
    """The file is tampered on disk and its sha256 updated, as in the issue: the hash check passes,
    the model check must not."""
    import hashlib

    from data_schema.model_file import read_model_file

    edit, message = TAMPERINGS[case]
    doc = json.loads(model_json)
    edit(doc)
    path = tmp_path / "models.json"
    path.write_text(json.dumps(doc), encoding="utf-8")
    model_file = read_model_file(path, expected_sha256=hashlib.sha256(path.read_bytes()).hexdigest())
    with pytest.raises(ModelError, match=message) as refused:
        load_models(model_file, dt_s=DT)
    assert "\n" not in str(refused.value)


def test_untampered_file_written_and_read_back_loads(model_json, tmp_path):
    import hashlib

    from data_schema.model_file import read_model_file

    path = tmp_path / "models.json"
    path.write_text(model_json, encoding="utf-8")
    model_file = read_model_file(path, expected_sha256=hashlib.sha256(path.read_bytes()).hexdigest())
    models = load_models(model_file, dt_s=DT)
    recorded = models["S3"].static.inverse_map.grid[[0, -1]]  # the major loop's recorded angle extremes
    assert list(models["D3"].static.theta_range_deg) == pytest.approx(recorded.tolist(), rel=1e-12)
