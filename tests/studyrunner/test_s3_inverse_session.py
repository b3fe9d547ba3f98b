"""The S3 inverse and the stability check in a recorded session (issue 12 items 1 and 2).

A short dry run on the simulated participant: the protocol's ``controller.s3_inverse`` reaches
the identified models (models.json) and every assisted trial's ``trial.json``, and the stability
report the runner records before each assisted trial is the one ``IdentificationResult.stability``
gives for the same law, recomputed here from the session's calibration recording.
"""
from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from controller.hammerstein import load_models
from controller.identify import identify
from controller.stability import law_stability
from data_schema.model_file import read_model_file
from data_schema.session import SessionManifest, TrialSidecar
from studyrunner.session import RunOptions, start_session
from studyrunner.storage.calibration_io import read_calibration_trial


def _protocol(tmp_path: Path, s3_inverse: str) -> Path:
    doc = {"study_id": "s3_inverse_test", "version": "1", "rig": {"springs": True},
           "controller": {"alpha": 0.3, "s3_inverse": s3_inverse},
           "blocks": [
               {"id": "range", "kind": "pressure_range", "ceiling_kpa": 150, "ramp_rate_kpa_s": 25},
               {"id": "cal", "kind": "calibration", "loop_period_s": 8, "chirp_duration_s": 30},
               {"id": "track", "kind": "assisted_tracking", "amplitude_deg": 20,
                "speeds": [{"speed_dps": 40, "duration_s": 4, "extra_conditions": ["dynamic_nolpv"]}],
                "conditions": ["none", "static", "dynamic"], "trials_per_condition": 1,
                "condition_order": {"mode": "fixed"}},
           ]}
    path = tmp_path / f"{s3_inverse}.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


@pytest.mark.slow  # a 70 s calibration and four short trials simulated, then identified again: about 20 s
def test_the_protocols_s3_inverse_runs_and_runner_and_identification_agree_on_stability(tmp_path):
    s3_inverse = "swap"
    outcome = start_session(_protocol(tmp_path, s3_inverse), "Q01",
                            RunOptions(data_dir=tmp_path / "data", dry_run=True, display=False))
    assert outcome.status == "complete", outcome.reason
    manifest = SessionManifest.model_validate_json((outcome.path / "session.json").read_text())
    model_file = read_model_file(outcome.path / manifest.models_file, expected_sha256=manifest.models_sha256)
    assert model_file.s3_inverse == s3_inverse
    for name in ("S3", "D3"):
        fit = model_file.models[name].fit
        assert fit.s3_inverse_error_exact_percent < 1e-6 < fit.s3_inverse_error_swap_percent

    loaded = load_models(model_file)
    calibration = next(rec for rec in manifest.trials if rec.kind == "calibration")
    recording = read_calibration_trial(outcome.path / calibration.folder)
    result = identify(recording.t_s, recording.u_kpa, recording.theta_deg, recording.segments,
                      n_loops=recording.n_loops, dt_s=recording.dt_s, s3_inverse=s3_inverse)
    seen = set()
    for rec in manifest.trials:
        if rec.kind != "assisted_tracking":
            continue
        sidecar = TrialSidecar.model_validate_json((outcome.path / rec.folder / "trial.json").read_text())
        controller = sidecar.controller
        assert controller["s3_inverse"] == s3_inverse and controller["law"] == rec.condition
        seen.add(rec.condition)
        if rec.condition == "none":
            assert "stability" not in controller
            continue
        recorded = controller["stability"]
        # the runner's check is law_stability on the identified models (bit for bit through models.json) ...
        assert recorded == json.loads(json.dumps(law_stability(rec.condition, 0.3, loaded).to_dict()))
        assert recorded["model"] == ("S3" if rec.condition == "static" else "D3")
        # ... and IdentificationResult.stability of the same recording says the same (kin.tsv holds the
        # streams to a few significant digits less than the loop had, so the figures agree to 1e-4)
        again = result.stability(0.3, rec.condition).to_dict()
        assert {k: again[k] for k in ("law", "model", "stable", "lam_source")} == \
            {k: recorded[k] for k in ("law", "model", "stable", "lam_source")}
        for key in ("lam", "margin", "zero_s", "fit_nrmse"):
            assert recorded[key] == pytest.approx(again[key], rel=1e-4), key
    assert seen == {"none", "static", "dynamic", "dynamic_nolpv"}
