"""The study-1 large-pouch session (Section IV-B, Fig. 5b): what it plans, and that a simulated
participant is the same person in both study-1 sessions."""
from __future__ import annotations

from pathlib import Path

import yaml

from data_schema.protocol_io import load_protocol
from hardware.sim.rig import SimulatedRig
from studyrunner.planner import plan_session
from studyrunner.shipped import shipped_protocol

ROOT = Path(__file__).resolve().parents[2]
SMALL = ROOT / "protocols" / "study1_model_comparison.yaml"
LARGE = ROOT / "protocols" / "study1_large_pouch.yaml"


def test_it_is_shipped_and_part_of_study1_with_the_large_pouch():
    assert shipped_protocol("study1_large_pouch.yaml").resolve() == LARGE
    small, large = load_protocol(SMALL).protocol, load_protocol(LARGE).protocol
    assert large.study_id == small.study_id  # one study, split by actuator in the analysis
    assert (small.rig.actuator, large.rig.actuator) == ("small_pouch", "large_pouch")
    assert large.rig.springs is False and large.emg is None
    assert large.controller.s3_inverse == small.controller.s3_inverse == "swap"


def test_it_runs_s3_and_d3_at_1hz_after_the_same_calibration():
    plan = plan_session(load_protocol(LARGE).protocol, "P01")
    feedforward = [t for t in plan.trials if t.kind == "feedforward_tracking"]
    assert sorted(t.condition for t in feedforward) == ["D3", "S3"]
    assert {(t.parameter_value, t.planned_duration_s) for t in feedforward} == {(1.0, 10.0)}
    assert [t.kind for t in plan.trials if t.kind in ("pressure_range", "calibration")] == [
        "pressure_range", "calibration"]
    blocks = {name: {b["id"]: b for b in yaml.safe_load(path.read_text())["blocks"]} for name, path in
              (("small", SMALL), ("large", LARGE))}
    for block in ("range", "calib"):
        assert blocks["large"][block] == blocks["small"][block]  # 140 s, four loops and the chirp


def test_the_model_order_is_shuffled_per_participant():
    orders = {tuple(t.condition for t in plan_session(load_protocol(LARGE).protocol, f"P{i:02d}").trials
                    if t.kind == "feedforward_tracking") for i in range(1, 13)}
    assert orders == {("S3", "D3"), ("D3", "S3")}


def test_a_participant_id_is_the_same_simulated_person_with_either_pouch():
    """The runner draws the dry run's person from the id and the population seed alone
    (studyrunner.session: ``participant_id``, ``seed=population_seed``); the pouch is the rig's."""
    small = SimulatedRig(participant_id="P01", seed=0, actuator="small_pouch")
    large = SimulatedRig(participant_id="P01", seed=0, actuator="large_pouch")
    assert small.participant == large.participant
    assert small.actuator != large.actuator
    assert SimulatedRig(participant_id="P02", seed=0).participant != small.participant
