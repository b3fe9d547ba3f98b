"""Tests of studyrunner.planner and studyrunner.latin (Sections IV-A, V-A).

Expected trial counts are computed from the protocol dictionaries the tests
build, never from the planner; the Latin-square properties are checked from
their definitions (Williams 1949: every item in every position equally often,
every ordered pair adjacent equally often).
"""
from __future__ import annotations

import hashlib
import itertools
import json
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from data_schema.channels import MODEL_NAMES
from data_schema.protocol import OrderSpec, Protocol
from data_schema.protocol_io import load_protocol, parse_protocol_text
from studyrunner.errors import PlanError
from studyrunner.latin import order_items
from studyrunner.planner import (
    PRESSURE_RANGE_VENT_S,
    balanced_latin_square,
    derive_seed,
    enrolment_from_id,
    format_plan_table,
    plan_session,
    protocol_content_sha256,
)

ROOT = Path(__file__).resolve().parents[2]
STUDY1 = ROOT / "protocols" / "study1_model_comparison.yaml"
STUDY2 = ROOT / "protocols" / "study2_assistance.yaml"
DEMO = ROOT / "protocols" / "demo.yaml"
CONDITIONS = ["none", "static", "dynamic", "dynamic_nolpv"]
PARTICIPANTS = [f"P{k:02d}" for k in range(1, 13)]


def plan_file(path: Path, participant: str, **kwargs):
    loaded = load_protocol(path)
    return plan_session(loaded.protocol, participant, protocol_sha256=loaded.sha256, **kwargs)


def protocol_from(blocks: list[dict], **top) -> Protocol:
    data = {"study_id": "t", "version": "1", "emg": {}, **top,
            "blocks": [{"id": "pr", "kind": "pressure_range"}, {"id": "cal", "kind": "calibration"}, *blocks]}
    return parse_protocol_text(yaml.safe_dump(data, sort_keys=False))


# --- Latin squares ---------------------------------------------------------------

@pytest.mark.parametrize("n", range(1, 10))
def test_latin_square_rows_are_permutations_and_positions_balance(n):
    rows = balanced_latin_square(n)
    assert len(rows) == (n if n % 2 == 0 or n == 1 else 2 * n)
    for row in rows:
        assert sorted(row) == list(range(n))
    for position in range(n):
        counts = Counter(row[position] for row in rows)
        assert set(counts) == set(range(n))
        assert set(counts.values()) == {len(rows) // n}


@pytest.mark.parametrize("n", [2, 4, 6, 8, 10])
def test_williams_property_each_item_follows_each_other_once_for_even_n(n):
    rows = balanced_latin_square(n)
    adjacent = Counter((a, b) for row in rows for a, b in itertools.pairwise(row))
    assert set(adjacent) == {(a, b) for a in range(n) for b in range(n) if a != b}
    assert set(adjacent.values()) == {1}


@pytest.mark.parametrize("n", [3, 5, 7])
def test_williams_property_twice_for_odd_n(n):
    rows = balanced_latin_square(n)
    adjacent = Counter((a, b) for row in rows for a, b in itertools.pairwise(row))
    assert len(adjacent) == n * (n - 1)
    assert set(adjacent.values()) == {2}


@pytest.mark.parametrize("bad", [0, -1, 2.0, True])
def test_latin_square_rejects_non_positive_or_non_integer_sizes(bad):
    with pytest.raises(PlanError):
        balanced_latin_square(bad)


@pytest.mark.parametrize("conditions, first", [
    (["none", "static", "dynamic"], []),                  # odd: 6 rows
    (["none", "static", "dynamic", "dynamic_nolpv"], []),  # even: 4 rows
    (["none", "static", "dynamic"], ["none"]),            # rest of 2: 2 rows
])
def test_latin_square_plans_balance_first_positions_across_a_full_square(conditions, first):
    rest = [c for c in conditions if c not in first]
    rows = len(balanced_latin_square(len(rest)))
    protocol = protocol_from([{
        "id": "tr", "kind": "assisted_tracking", "conditions": conditions, "trials_per_condition": 2,
        "speeds": [{"speed_dps": 8, "duration_s": 10}],
        "condition_order": {"mode": "latin_square", "first": first},
    }])
    first_rest = Counter()
    following = Counter()
    for enrolment in range(1, rows + 1):
        plan = plan_session(protocol, f"X{enrolment}", enrolment=enrolment)
        order = [t.condition for t in plan.trials if t.kind == "assisted_tracking"][:: 2]  # blocked: every 2nd
        assert order[: len(first)] == first
        first_rest[order[len(first)]] += 1
        following.update(itertools.pairwise(order[len(first):]))
    assert set(first_rest) == set(rest)
    assert set(first_rest.values()) == {rows // len(rest)}
    assert len(set(following.values())) == 1  # every ordered pair equally often


def test_latin_square_row_follows_the_enrolment_from_the_participant_id():
    protocol = protocol_from([{
        "id": "tr", "kind": "assisted_tracking", "conditions": ["none", "static", "dynamic", "dynamic_nolpv"],
        "trials_per_condition": 1, "speeds": [{"speed_dps": 8, "duration_s": 10}],
        "condition_order": {"mode": "latin_square"},
    }])
    rows = balanced_latin_square(4)
    for k in range(1, 9):
        plan = plan_session(protocol, f"S{k:02d}")
        assert plan.enrolment == k
        order = [t.condition for t in plan.trials if t.kind == "assisted_tracking"]
        assert order == [protocol.blocks[2].conditions[i] for i in rows[(k - 1) % 4]]


def test_latin_square_needs_an_enrolment_number():
    protocol = protocol_from([{
        "id": "tr", "kind": "assisted_tracking", "conditions": ["none", "static"],
        "speeds": [{"speed_dps": 8, "duration_s": 10}], "condition_order": {"mode": "latin_square"},
    }])
    with pytest.raises(PlanError, match="enrolment"):
        plan_session(protocol, "alice")
    assert plan_session(protocol, "alice", enrolment=2).enrolment == 2


def test_interleaved_shuffle_never_repeats_an_item_across_a_round_boundary():
    spec = OrderSpec(mode="shuffled", repetitions="interleaved")
    for seed in range(50):
        sequence = order_items([1, 2, 3], spec, np.random.default_rng(seed), rounds=6, avoid_immediate_repeat=True)
        values = [v for v, _ in sequence]
        assert all(a != b for a, b in itertools.pairwise(values))
        assert Counter(values) == {1: 6, 2: 6, 3: 6}


# --- participant ids, seeds ------------------------------------------------------

@pytest.mark.parametrize("pid, expected", [("P01", 1), ("S12", 12), ("sub-007", 7), ("alice", None), ("P00", None),
                                           ("P2b", None)])
def test_enrolment_from_id(pid, expected):
    assert enrolment_from_id(pid) == expected


def test_seed_is_derived_with_sha256_from_protocol_participant_and_protocol_seed():
    loaded = load_protocol(STUDY2)
    plan = plan_session(loaded.protocol, "P03", protocol_sha256=loaded.sha256)
    digest = hashlib.sha256(f"{loaded.sha256}:P03:{loaded.protocol.seed}".encode()).hexdigest()
    assert plan.seed == derive_seed(loaded.sha256, "P03", None) == int(digest[:16], 16) >> 1
    assert plan.protocol_sha256 == loaded.sha256
    other = loaded.protocol.model_copy(update={"seed": 5})
    assert plan_session(other, "P03", protocol_sha256=loaded.sha256).seed != plan.seed


def test_without_a_file_hash_the_canonical_model_json_is_hashed():
    protocol = load_protocol(STUDY2).protocol
    plan = plan_session(protocol, "P01")
    canonical = json.dumps(protocol.model_dump(mode="json"), sort_keys=True, separators=(",", ":"))
    assert plan.protocol_sha256 == protocol_content_sha256(protocol) == hashlib.sha256(canonical.encode()).hexdigest()


@pytest.mark.parametrize("pid", ["", "P 01", "../x", "-P1"])
def test_invalid_participant_id_is_refused(pid):
    with pytest.raises(PlanError, match="participant id"):
        plan_file(DEMO, pid)


@pytest.mark.parametrize("enrolment", [0, -3])
def test_invalid_enrolment_is_refused(enrolment):
    with pytest.raises(PlanError, match="enrolment"):
        plan_file(DEMO, "P01", enrolment=enrolment)


def test_plan_is_deterministic_and_differs_between_participants():
    first = plan_file(STUDY2, "P01")
    assert plan_file(STUDY2, "P01").to_json() == first.to_json()
    assert format_plan_table(plan_file(STUDY2, "P01")) == format_plan_table(first)
    assert plan_file(STUDY2, "P02").to_json() != first.to_json()


# --- study 2 (Section V-A) -------------------------------------------------------

def speed_blocks(plan) -> dict[float, list[str]]:
    blocks: dict[float, list[str]] = {}
    for trial in plan.trials:
        if trial.kind == "assisted_tracking":
            blocks.setdefault(trial.parameter_value, []).append(trial.condition)
    return blocks


def test_study2_no_control_first_and_nolpv_last_at_8_dps():
    for pid in PARTICIPANTS:
        blocks = speed_blocks(plan_file(STUDY2, pid))
        assert list(blocks) == [8, 40, 80, 120]
        for speed, conditions in blocks.items():
            assert conditions[:3] == ["none"] * 3
            middle = conditions[3:9]
            assert sorted(middle) == ["dynamic"] * 3 + ["static"] * 3
            assert middle[0:3] == [middle[0]] * 3 and middle[3:6] == [middle[3]] * 3  # blocked
            if speed == 8:
                assert conditions[9:] == ["dynamic_nolpv"] * 3
            else:
                assert len(conditions) == 9


def test_study2_static_dynamic_order_varies_across_participants():
    orders = {tuple(c[3] for c in speed_blocks(plan_file(STUDY2, pid)).values()) for pid in PARTICIPANTS}
    assert len(orders) > 1
    per_speed_first = Counter(c[3] for pid in PARTICIPANTS for c in speed_blocks(plan_file(STUDY2, pid)).values())
    assert set(per_speed_first) == {"static", "dynamic"}


def test_study2_tracking_trial_details():
    plan = plan_file(STUDY2, "P01")
    tracking = [t for t in plan.trials if t.kind == "assisted_tracking"]
    assert len(tracking) == 4 * 9 + 3
    for t in tracking:
        assert t.parameter_unit == "dps"
        assert t.details["amplitude_deg"] == 20
        assert t.details["period_s"] == pytest.approx(4 * 20 / t.parameter_value)
        assert t.planned_duration_s == (30 if t.parameter_value == 8 else 20)
    assert t.parameter == "120dps"


def test_study2_reaching_has_15_targets_per_trial():
    for pid in PARTICIPANTS[:4]:
        plan = plan_file(STUDY2, pid)
        reaching = [t for t in plan.trials if t.kind == "target_reaching"]
        assert [t.condition for t in reaching[:3]] == ["none"] * 3
        assert Counter(t.condition for t in reaching) == {"none": 3, "static": 3, "dynamic": 3}
        sequences = set()
        for t in reaching:
            targets = t.details["targets_deg"]
            assert len(targets) == 15
            assert Counter(targets) == {-20: 3, -10: 3, 0: 3, 10: 3, 20: 3}
            assert all(a != b for a, b in itertools.pairwise(targets))
            assert (t.details["tolerance_deg"], t.details["dwell_s"]) == (2.5, 0.5)
            assert t.planned_duration_s == 15 * t.details["timeout_s"]
            sequences.add(tuple(targets))
        assert len(sequences) == len(reaching)  # drawn per trial


def test_study2_mvc_alternates_directions():
    mvc = [t for t in plan_file(STUDY2, "P01").trials if t.kind == "mvc"]
    assert [(t.condition, t.repetition) for t in mvc] == [
        (d, r) for r in (1, 2, 3) for d in ("flexion", "extension")
    ]
    assert [t.details.get("rest_after_s") for t in mvc] == [10] * 5 + [None]


def test_every_block_gives_trials_in_protocol_order_with_consecutive_indices():
    loaded = load_protocol(STUDY2)
    plan = plan_session(loaded.protocol, "P01", protocol_sha256=loaded.sha256)
    assert [t.index for t in plan.trials] == list(range(1, len(plan.trials) + 1))
    block_sequence = [k for k, _ in itertools.groupby(t.block_id for t in plan.trials)]
    assert block_sequence == [b.id for b in loaded.protocol.blocks]
    instructions = [t for t in plan.trials if t.kind == "instruction"]
    assert len(instructions) == sum(b.kind == "instruction" for b in loaded.protocol.blocks)


def test_pressure_range_and_calibration_durations():
    protocol = load_protocol(STUDY2).protocol
    plan = plan_session(protocol, "P01")
    block = next(b for b in protocol.blocks if b.kind == "pressure_range")
    (pr,) = [t for t in plan.trials if t.kind == "pressure_range"]
    assert pr.planned_duration_s == pytest.approx(2 * (block.ceiling_kpa / block.ramp_rate_kpa_s + PRESSURE_RANGE_VENT_S))
    (cal,) = [t for t in plan.trials if t.kind == "calibration"]
    assert cal.planned_duration_s == 140
    assert cal.details["loops"] == 4 and cal.details["chirp_end_hz"] == 10


def test_total_duration_adds_trials_and_rests():
    plan = plan_file(STUDY2, "P05")
    by_hand = sum(t.planned_duration_s for t in plan.trials) + sum(t.details.get("rest_after_s", 0) for t in plan.trials)
    assert plan.total_duration_s == pytest.approx(by_hand)
    table = plan.to_table()
    assert len(table) == len(plan.trials)
    assert table["planned_duration_s"].sum() + table["rest_after_s"].sum() == pytest.approx(plan.total_duration_s)
    document = json.loads(plan.to_json())
    assert document["seed"] == plan.seed and len(document["trials"]) == len(plan.trials)
    assert document["total_duration_s"] == pytest.approx(plan.total_duration_s)


# --- study 1 (Section IV-A) and demo ----------------------------------------------

def test_study1_every_model_at_every_frequency_once_in_mixed_order():
    mixed_somewhere = False
    for pid in PARTICIPANTS[:6]:
        ff = [t for t in plan_file(STUDY1, pid).trials if t.kind == "feedforward_tracking"]
        assert Counter((t.condition, t.parameter_value) for t in ff) == {
            (m, f): 1 for m in MODEL_NAMES for f in (0.1, 1.0, 2.0)
        }
        for t in ff:
            assert t.planned_duration_s == (30 if t.parameter_value == 0.1 else 10)
            assert t.details == {"amplitude_deg": 20, "frequency_hz": t.parameter_value, **(
                {"rest_after_s": 5.0} if t is not ff[-1] else {})}
        runs = len([k for k, _ in itertools.groupby(t.parameter_value for t in ff)])
        mixed_somewhere |= runs > 3
    assert mixed_somewhere


def test_demo_fits_in_about_three_minutes():
    plan = plan_file(DEMO, "P01")
    assert {t.kind for t in plan.trials} == {b.kind for b in load_protocol(DEMO).protocol.blocks}
    assert plan.total_duration_s <= 180


# --- random protocols (hypothesis) -------------------------------------------------

@st.composite
def order_specs(draw, names: list[str], first_last: bool = True) -> dict:
    spec: dict = {"mode": draw(st.sampled_from(["fixed", "shuffled", "latin_square"])),
                  "repetitions": draw(st.sampled_from(["blocked", "interleaved"]))}
    if first_last and names:
        chosen = draw(st.permutations(names))
        k1 = draw(st.integers(0, len(names)))
        k2 = draw(st.integers(k1, len(names)))
        spec["first"], spec["last"] = list(chosen[:k1]), list(chosen[k1:k2])
    return spec


def sublists(items: list, min_size: int = 1):
    return st.lists(st.sampled_from(items), min_size=min_size, max_size=len(items), unique=True)


@st.composite
def feedforward_blocks(draw) -> dict:
    freqs = draw(sublists([0.1, 0.5, 1.0, 2.0]))
    models = draw(sublists(list(MODEL_NAMES)))
    block = {"kind": "feedforward_tracking", "models": models,
             "frequencies": [{"frequency_hz": f, "duration_s": draw(st.sampled_from([5, 10, 30]))} for f in freqs],
             "trials_per_model": draw(st.integers(1, 3)), "mix_frequencies": draw(st.booleans()),
             "model_order": draw(order_specs(models))}
    if not block["mix_frequencies"]:
        block["frequency_order"] = draw(order_specs([f"{f:g}" for f in freqs]))
    return block


@st.composite
def assisted_blocks(draw) -> dict:
    conditions = draw(sublists(CONDITIONS))
    others = [c for c in CONDITIONS if c not in conditions]
    speeds = [{"speed_dps": s, "duration_s": 10, "extra_conditions": draw(sublists(others, 0)) if others else []}
              for s in draw(sublists([8, 40, 80, 120]))]
    every = sorted(set(conditions).union(*(s["extra_conditions"] for s in speeds)))
    return {"kind": "assisted_tracking", "conditions": conditions, "speeds": speeds,
            "trials_per_condition": draw(st.integers(1, 3)), "condition_order": draw(order_specs(every)),
            "speed_order": draw(order_specs([f"{s['speed_dps']}" for s in speeds]))}


@st.composite
def reaching_blocks(draw) -> dict:
    conditions = draw(sublists(CONDITIONS))
    return {"kind": "target_reaching", "targets_deg": draw(sublists([-20, -10, 0, 10, 20])),
            "repeats": draw(st.integers(1, 3)), "conditions": conditions, "timeout_s": 5,
            "trials_per_condition": draw(st.integers(1, 3)), "condition_order": draw(order_specs(conditions)),
            "target_order": draw(order_specs([], first_last=False))}


simple_blocks = st.one_of(
    st.builds(lambda d: {"kind": "instruction", "text": "read me", "duration_s": d}, st.sampled_from([0, 2.5])),
    st.builds(lambda d: {"kind": "rest", "duration_s": d}, st.sampled_from([1, 4.5])),
    st.builds(lambda c, r: {"kind": "pressure_range", "ceiling_kpa": c, "ramp_rate_kpa_s": r},
              st.sampled_from([50, 200]), st.sampled_from([5, 25])),
    st.builds(lambda n, p: {"kind": "calibration", "loops": n, "loop_period_s": p},
              st.integers(2, 8), st.sampled_from([5, 20])),
    st.builds(lambda d, r: {"kind": "mvc", "directions": d, "repetitions": r},
              st.permutations(["flexion", "extension"]).map(list) | st.just(["extension"]), st.integers(1, 3)),
)


@st.composite
def random_protocols(draw) -> dict:
    blocks = draw(st.lists(st.one_of(simple_blocks, feedforward_blocks(), assisted_blocks(), reaching_blocks()),
                           min_size=1, max_size=5))
    blocks = [{"id": f"b{i}", **b} for i, b in enumerate(blocks)]
    return {"study_id": "random", "version": "1", "seed": draw(st.none() | st.integers(0, 2**31)), "emg": {},
            "blocks": [{"id": "pr", "kind": "pressure_range"}, {"id": "cal", "kind": "calibration"}, *blocks]}


def expected_counts(block: dict) -> Counter:
    kind = block["kind"]
    if kind == "mvc":
        return Counter({(d, None): block["repetitions"] for d in block["directions"]})
    if kind == "feedforward_tracking":
        return Counter({(m, f["frequency_hz"]): block["trials_per_model"]
                        for m in block["models"] for f in block["frequencies"]})
    if kind == "assisted_tracking":
        return Counter({(c, s["speed_dps"]): block["trials_per_condition"]
                        for s in block["speeds"] for c in block["conditions"] + s["extra_conditions"]})
    if kind == "target_reaching":
        return Counter({(c, None): block["trials_per_condition"] for c in block["conditions"]})
    return Counter({(None, None): 1})


def check_first_rest_last(group: list, spec: dict) -> None:
    """First items precede the rest, which precedes last items (per round when interleaved)."""
    def rank(condition: str) -> int:
        return 0 if condition in spec.get("first", []) else 2 if condition in spec.get("last", []) else 1

    if spec["repetitions"] == "interleaved":
        reps = [t.repetition for t in group]
        assert reps == sorted(reps)
        rounds = [list(g) for _, g in itertools.groupby(group, key=lambda t: t.repetition)]
    else:
        rounds = [group]
    for trials in rounds:
        ranks = [rank(t.condition) for t in trials]
        assert ranks == sorted(ranks)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=random_protocols(), participant=st.sampled_from(["P01", "S12", "X3"]),
       enrolment=st.none() | st.integers(1, 30))
def test_planner_produces_exactly_the_trials_the_protocol_asks_for(data, participant, enrolment):
    protocol = parse_protocol_text(yaml.safe_dump(data, sort_keys=False), "random.yaml")
    plan = plan_session(protocol, participant, enrolment=enrolment)
    assert [t.index for t in plan.trials] == list(range(1, len(plan.trials) + 1))
    assert plan_session(protocol, participant, enrolment=enrolment).trials == plan.trials
    for block in data["blocks"]:
        trials = [t for t in plan.trials if t.block_id == block["id"]]
        assert all(t.kind == block["kind"] for t in trials)
        got = Counter((t.condition, t.parameter_value) for t in trials)
        assert got == expected_counts(block)
        for key, n in expected_counts(block).items():
            reps = sorted(t.repetition for t in trials if (t.condition, t.parameter_value) == key)
            assert reps == list(range(1, n + 1))
        if block["kind"] == "assisted_tracking":
            for _, group in itertools.groupby(trials, key=lambda t: t.parameter_value):
                check_first_rest_last(list(group), block["condition_order"])
            assert len({k for k, _ in itertools.groupby(t.parameter_value for t in trials)}) == len(block["speeds"])
        if block["kind"] == "target_reaching":
            check_first_rest_last(trials, block["condition_order"])
            n = len(block["targets_deg"])
            for t in trials:
                targets = t.details["targets_deg"]
                assert Counter(targets) == {float(x): block["repeats"] for x in block["targets_deg"]}
                if block["target_order"]["repetitions"] == "interleaved":
                    for r in range(block["repeats"]):
                        assert sorted(targets[r * n:(r + 1) * n]) == sorted(map(float, block["targets_deg"]))
                else:
                    assert len([k for k, _ in itertools.groupby(targets)]) == n
    assert plan.total_duration_s == pytest.approx(
        sum(t.planned_duration_s + t.details.get("rest_after_s", 0.0) for t in plan.trials))


def test_the_plan_table_adds_the_guides_countdowns_to_the_planned_time():
    plan = plan_file(STUDY2, "P01")
    counted = [t for t in plan.trials if t.kind in ("assisted_tracking", "target_reaching")]
    assert counted and len(counted) < len(plan.trials)  # the calibration, MVC and pressure range have none
    last = format_plan_table(plan, countdown_s=2.5).splitlines()[-1]
    total = plan.total_duration_s + 2.5 * len(counted)
    minutes, seconds = divmod(round(total), 60)
    assert last == (f"with the participant's guide: {len(counted)} countdowns of 2.5 s add "
                    f"{2.5 * len(counted):.1f} s ({minutes} min {seconds:02d} s in all)")
    without = format_plan_table(plan)
    assert "countdowns" not in without and format_plan_table(plan, countdown_s=0.0) == without
