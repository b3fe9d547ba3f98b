"""Trial planning: a protocol and a participant become the ordered list of trials.

One :class:`~data_schema.session.PlannedTrial` per executed trial, for every
block (instructions and rests included), in the order they run. The order is
a pure function of the protocol content (its sha256), the participant id and
the protocol seed (Sections IV-A and V-A: models, frequencies and the static
and dynamic conditions are pseudo-randomised per participant; no control runs
first, dynamic without the LPV filter last at 8 deg/s; reaching targets are
drawn per trial).
"""
from __future__ import annotations

__all__ = [
    "PRESSURE_RANGE_VENT_S",
    "Plan",
    "plan_session",
    "enrolment_from_id",
    "derive_seed",
    "protocol_content_sha256",
    "balanced_latin_square",
    "format_plan_table",
]

import hashlib
import json
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from data_schema.display_settings import COUNTDOWN_KINDS
from data_schema.layout import PARTICIPANT_ID_RULE, is_participant_id
from data_schema.protocol import (
    DEFAULT_S3_INVERSE,
    PRESSURE_RANGE_VENT_S,
    AssistedTrackingBlock,
    CalibrationBlock,
    FeedforwardTrackingBlock,
    FrequencySpec,
    InstructionBlock,
    MVCBlock,
    PressureRangeBlock,
    Protocol,
    RestBlock,
    SpeedSpec,
    TargetReachingBlock,
    order_value_matches,
)
from data_schema.session import PlannedTrial

from .errors import PlanError
from .latin import balanced_latin_square, order_items
from .texttable import text_table

S3_INVERSE_TEXT = {"swap": "the paper's swapped Everett surface",
                   "exact": "numerical inverse of the forward Everett map"}
"""How the plan names each S3 inverse (``controller.s3_inverse``)."""

_ROW_COLUMNS = ("index", "block_id", "kind", "condition", "parameter", "parameter_value", "parameter_unit",
                "repetition", "planned_duration_s", "rest_after_s")


@dataclass(frozen=True)
class Plan:
    """A participant's ordered trial plan.

    ``total_duration_s`` adds every trial's ``planned_duration_s`` and the
    pauses between trials (``details["rest_after_s"]``). Waiting for the
    operator is not counted; reaching and pressure-range durations are upper
    bounds (see :func:`plan_session`).
    """

    study_id: str
    protocol_version: str
    participant_id: str
    enrolment: int | None
    seed: int
    protocol_sha256: str
    trials: list[PlannedTrial] = field(default_factory=list)
    s3_inverse: str = DEFAULT_S3_INVERSE
    """How S3 and D3 will invert their Preisach map (the protocol's ``controller.s3_inverse``)."""

    @property
    def total_duration_s(self) -> float:
        return float(sum(t.planned_duration_s + t.details.get("rest_after_s", 0.0) for t in self.trials))

    def to_rows(self) -> list[dict[str, Any]]:
        """One dict per trial: index, block_id, kind, condition, parameter (label),
        parameter_value, parameter_unit, repetition, planned_duration_s, rest_after_s."""
        return [
            {
                "index": t.index,
                "block_id": t.block_id,
                "kind": t.kind,
                "condition": t.condition,
                "parameter": t.parameter,
                "parameter_value": t.parameter_value,
                "parameter_unit": t.parameter_unit,
                "repetition": t.repetition,
                "planned_duration_s": t.planned_duration_s,
                "rest_after_s": float(t.details.get("rest_after_s", 0.0)),
            }
            for t in self.trials
        ]

    def to_table(self) -> pd.DataFrame:
        """The rows of :meth:`to_rows` as a DataFrame (one row per trial)."""
        return pd.DataFrame(self.to_rows(), columns=list(_ROW_COLUMNS))

    def to_json(self, indent: int | None = 2) -> str:
        """JSON document: study, participant, enrolment, seed, sha256, S3 inverse, total and every trial."""
        document = {
            "study_id": self.study_id,
            "protocol_version": self.protocol_version,
            "protocol_sha256": self.protocol_sha256,
            "participant_id": self.participant_id,
            "enrolment": self.enrolment,
            "seed": self.seed,
            "s3_inverse": self.s3_inverse,
            "n_trials": len(self.trials),
            "total_duration_s": self.total_duration_s,
            "trials": [t.model_dump(mode="json") for t in self.trials],
        }
        return json.dumps(document, indent=indent, sort_keys=False)


def enrolment_from_id(participant_id: str) -> int | None:
    """Enrolment number from the id's trailing digits: ``"P01" -> 1``, ``"S12" -> 12``.

    None when the id does not end in digits or the digits are all zero.
    """
    match = re.search(r"(\d+)$", participant_id)
    if match is None or int(match.group(1)) == 0:
        return None
    return int(match.group(1))


def protocol_content_sha256(protocol: Protocol) -> str:
    """sha256 of the protocol's canonical JSON (sorted keys), for plans made without a file."""
    canonical = json.dumps(protocol.model_dump(mode="json"), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(canonical.encode("utf-8")).hexdigest()


def derive_seed(protocol_sha256: str, participant_id: str, protocol_seed: int | None) -> int:
    """Participant's ordering seed: the first 63 bits of sha256("<sha>:<id>:<seed>")."""
    digest = hashlib.sha256(f"{protocol_sha256}:{participant_id}:{protocol_seed}".encode()).hexdigest()
    return int(digest[:16], 16) >> 1


def plan_session(
    protocol: Protocol,
    participant_id: str,
    *,
    enrolment: int | None = None,
    protocol_sha256: str | None = None,
) -> Plan:
    """Expand ``protocol`` into the ordered trials of one participant.

    ``protocol_sha256`` is the sha256 of the protocol file's bytes (as in the
    session manifest); without it the canonical JSON of the model is hashed,
    so a plan from the file and a plan from the bare model differ. The seed is
    :func:`derive_seed`; each block draws from its own generator
    ``numpy.random.default_rng([seed, k])`` (``k`` from the block id), so a
    block's order does not depend on the blocks before it. ``enrolment``
    (1-based) defaults to :func:`enrolment_from_id`; it picks the Latin square
    row of ``latin_square`` orders.

    Durations: pressure_range ``2 * (ceiling_kpa / ramp_rate_kpa_s +`` a vent
    allowance ``)`` (an upper bound: a ramp stops at the target angle);
    calibration ``loops * loop_period_s + chirp_duration_s`` (Section III-B);
    target_reaching ``len(targets) * timeout_s`` (an upper bound: a target
    usually advances well before its timeout). Pauses between the trials of a
    block (``rest_between_s``, the MVC ``rest_s``) go into
    ``details["rest_after_s"]`` of every trial of the block but its last.

    The plan's size is bounded before it is made: a validated protocol's blocks'
    ``plan_size()`` (the trials and planned time made here) add up to at most
    :data:`~data_schema.protocol.MAX_PLAN_TRIALS` trials and
    :data:`~data_schema.protocol.MAX_PLAN_DURATION_S`.
    """
    if not is_participant_id(participant_id):
        raise PlanError(f"participant id {participant_id!r} is not valid: use {PARTICIPANT_ID_RULE}")
    if enrolment is not None and (isinstance(enrolment, bool) or not isinstance(enrolment, int) or enrolment < 1):
        raise PlanError(f"enrolment must be a whole number of at least 1, got {enrolment!r}")
    if enrolment is None:
        enrolment = enrolment_from_id(participant_id)
    sha = protocol_sha256 or protocol_content_sha256(protocol)
    seed = derive_seed(sha, participant_id, protocol.seed)
    rows: list[dict[str, Any]] = []
    for block in protocol.blocks:
        rng = np.random.default_rng([seed, int(hashlib.sha256(block.id.encode()).hexdigest()[:8], 16)])
        expand = _EXPANDERS[type(block)]
        block_rows = expand(block, rng, enrolment)
        rest_s = _rest_between(block)
        for row in block_rows[:-1]:
            if rest_s > 0:
                row.setdefault("details", {})["rest_after_s"] = rest_s
        rows.extend({"block_id": block.id, "kind": block.kind, **row} for row in block_rows)
    trials = [PlannedTrial(index=i, **row) for i, row in enumerate(rows, start=1)]
    return Plan(
        study_id=protocol.study_id,
        protocol_version=protocol.version,
        participant_id=participant_id,
        enrolment=enrolment,
        seed=seed,
        protocol_sha256=sha,
        trials=trials,
        s3_inverse=protocol.controller.s3_inverse,
    )


def _rest_between(block: Any) -> float:
    if isinstance(block, MVCBlock):
        return float(block.rest_s)
    return float(getattr(block, "rest_between_s", 0.0))


def _instruction(block: InstructionBlock, rng: np.random.Generator, enrolment: int | None) -> list[dict]:
    details = {"text": block.text, "wait_for_operator": block.wait_for_operator}
    return [{"planned_duration_s": block.duration_s, "details": details}]


def _rest(block: RestBlock, rng: np.random.Generator, enrolment: int | None) -> list[dict]:
    return [{"planned_duration_s": block.duration_s, "details": {"duration_s": block.duration_s}}]


def _pressure_range(block: PressureRangeBlock, rng: np.random.Generator, enrolment: int | None) -> list[dict]:
    """Ramp each side to the target angle or the ceiling (Section III-B-1), then vent."""
    details = {
        "sides": ["flex", "ext"],
        "ceiling_kpa": block.ceiling_kpa,
        "ramp_rate_kpa_s": block.ramp_rate_kpa_s,
        "target_angle_deg": block.target_angle_deg,
        "vent_s": PRESSURE_RANGE_VENT_S,
    }
    return [{"planned_duration_s": block.planned_duration_s, "details": details}]


def _calibration(block: CalibrationBlock, rng: np.random.Generator, enrolment: int | None) -> list[dict]:
    """Four concentric 20 s loops then a 60 s log chirp to 10 Hz: 140 s (Section III-B)."""
    details = block.model_dump(exclude={"id", "title", "kind"})
    return [{"planned_duration_s": block.planned_duration_s, "details": details}]


def _mvc(block: MVCBlock, rng: np.random.Generator, enrolment: int | None) -> list[dict]:
    """Isometric flexion and extension MVCs (Section V-A), directions alternating."""
    return [
        {
            "condition": direction,
            "repetition": rep,
            "planned_duration_s": block.duration_s,
            "details": {"direction": direction, "duration_s": block.duration_s},
        }
        for rep in range(1, block.repetitions + 1)
        for direction in block.directions
    ]


def _feedforward(block: FeedforwardTrackingBlock, rng: np.random.Generator, enrolment: int | None) -> list[dict]:
    """Study 1 (Section IV-A): every model at every frequency, ``trials_per_model`` times."""
    def model_is(name: str, item: Any) -> bool:
        return name == (item[1] if isinstance(item, tuple) else item)

    pairs: list[tuple[FrequencySpec, str, int]] = []
    if block.mix_frequencies:
        items = [(spec, model) for spec in block.frequencies for model in block.models]
        ordered = order_items(items, block.model_order, rng, rounds=block.trials_per_model,
                              enrolment=enrolment, matches=model_is)
        pairs = [(spec, model, rep) for (spec, model), rep in ordered]
    else:
        freq_order = order_items(block.frequencies, block.frequency_order, rng, enrolment=enrolment,
                                 matches=_value_matcher("frequency_hz", "Hz"))
        for spec, _ in freq_order:
            ordered = order_items(block.models, block.model_order, rng, rounds=block.trials_per_model,
                                  enrolment=enrolment)
            pairs.extend((spec, model, rep) for model, rep in ordered)
    return [
        {
            "condition": model,
            "parameter_value": spec.frequency_hz,
            "parameter_unit": "hz",
            "repetition": rep,
            "planned_duration_s": spec.duration_s,
            "details": {"amplitude_deg": block.amplitude_deg, "frequency_hz": spec.frequency_hz},
        }
        for spec, model, rep in pairs
    ]


def _assisted(block: AssistedTrackingBlock, rng: np.random.Generator, enrolment: int | None) -> list[dict]:
    """Study 2 (Section V-A): triangle waves per speed; per speed ``first`` conditions,
    then the ordered rest, then ``last``; extra conditions only at their speed."""
    rows: list[dict] = []
    speeds = order_items(block.speeds, block.speed_order, rng, enrolment=enrolment,
                         matches=_value_matcher("speed_dps", "dps"))
    for spec, _ in speeds:
        conditions = list(block.conditions) + list(spec.extra_conditions)
        ordered = order_items(conditions, block.condition_order, rng, rounds=block.trials_per_condition,
                              enrolment=enrolment)
        period_s = 4.0 * block.amplitude_deg / spec.speed_dps
        rows.extend(
            {
                "condition": condition,
                "parameter_value": spec.speed_dps,
                "parameter_unit": "dps",
                "repetition": rep,
                "planned_duration_s": spec.duration_s,
                "details": {"amplitude_deg": block.amplitude_deg, "speed_dps": spec.speed_dps,
                            "period_s": period_s},
            }
            for condition, rep in ordered
        )
    return rows


def _reaching(block: TargetReachingBlock, rng: np.random.Generator, enrolment: int | None) -> list[dict]:
    """Target reaching (Section V-A): each trial visits every target ``repeats``
    times in an order drawn for that trial; a target advances after ``dwell_s``
    within ``tolerance_deg`` (or after ``timeout_s``)."""
    ordered = order_items(block.conditions, block.condition_order, rng, rounds=block.trials_per_condition,
                          enrolment=enrolment)
    rows: list[dict] = []
    per_trial_rows = block.repeats if block.target_order.repetitions == "interleaved" else 1
    for trial_number, (condition, rep) in enumerate(ordered):
        sequence = order_items(block.targets_deg, block.target_order, rng, rounds=block.repeats,
                               enrolment=enrolment, row_offset=trial_number * per_trial_rows,
                               avoid_immediate_repeat=True)
        targets = [float(t) for t, _ in sequence]
        rows.append({
            "condition": condition,
            "repetition": rep,
            "planned_duration_s": len(targets) * block.timeout_s,
            "details": {"targets_deg": targets, "tolerance_deg": block.tolerance_deg,
                        "dwell_s": block.dwell_s, "timeout_s": block.timeout_s},
        })
    return rows


def _value_matcher(attribute: str, unit: str) -> Callable[[str, Any], bool]:
    def matches(name: str, item: FrequencySpec | SpeedSpec) -> bool:
        return order_value_matches(name, getattr(item, attribute), unit)

    return matches


_EXPANDERS: dict[type, Callable[[Any, np.random.Generator, int | None], list[dict]]] = {
    InstructionBlock: _instruction,
    RestBlock: _rest,
    PressureRangeBlock: _pressure_range,
    CalibrationBlock: _calibration,
    MVCBlock: _mvc,
    FeedforwardTrackingBlock: _feedforward,
    AssistedTrackingBlock: _assisted,
    TargetReachingBlock: _reaching,
}


def _targets_text(targets: list[float] | None) -> str:
    if not targets:
        return ""
    return f"{len(targets)}: " + " ".join(f"{t:g}" for t in targets)


def format_plan_table(plan: Plan, *, countdown_s: float = 0.0) -> str:
    """The plan as a fixed-width text table with a header and the total planned time.

    ``countdown_s``: the protocol's ``display.countdown_s``; the last line then also says what
    the guide's countdowns before the tracking and reaching trials add (they run only when the
    guide is shown, so the planned time leaves them out).
    """
    header = ("#", "block", "kind", "condition", "parameter", "rep", "duration_s", "rest_s", "targets_deg")
    body = [
        (
            str(r["index"]),
            r["block_id"],
            r["kind"],
            r["condition"] or "-",
            r["parameter"] or "-",
            str(r["repetition"]),
            f"{r['planned_duration_s']:.1f}",
            f"{r['rest_after_s']:.1f}" if r["rest_after_s"] else "-",
            _targets_text(t.details.get("targets_deg")),
        )
        for r, t in zip(plan.to_rows(), plan.trials, strict=True)
    ]
    total = plan.total_duration_s
    minutes, seconds = divmod(round(total), 60)
    enrolment = plan.enrolment if plan.enrolment is not None else "-"
    lines = [
        f"study {plan.study_id} (version {plan.protocol_version}), participant {plan.participant_id}, "
        f"enrolment {enrolment}",
        f"protocol sha256 {plan.protocol_sha256}",
        f"seed {plan.seed}",
        f"S3 inverse {plan.s3_inverse} ({S3_INVERSE_TEXT[plan.s3_inverse]}, Section III-C)",
        "",
        *text_table(header, body, right={0, 5, 6, 7}),
        "",
        f"{len(plan.trials)} trials, total planned time {total:.1f} s ({minutes} min {seconds:02d} s; "
        "reaching and pressure-range times are upper bounds, operator waits not counted)",
    ]
    counted = sum(1 for t in plan.trials if t.kind in COUNTDOWN_KINDS)
    if countdown_s > 0 and counted:
        extra = counted * countdown_s
        minutes, seconds = divmod(round(total + extra), 60)
        lines.append(f"with the participant's guide: {counted} countdowns of {countdown_s:g} s add {extra:.1f} s "
                     f"({minutes} min {seconds:02d} s in all)")
    return "\n".join(lines)
