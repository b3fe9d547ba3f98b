"""Tests of data_schema.protocol_io: loading protocols with located, actionable errors.

The malformed fixtures in ``malformed/`` carry their own expectation: line 1 is
``# expect: <dotted.path> | <message fragment>`` and the offending line ends in
``#<`` optionally followed by the token whose first character is the expected
column (no marker: line 1). The positions are read off the fixture text, not
off the loader.
"""
from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

from data_schema.errors import ProtocolError, ProtocolIssue
from data_schema.protocol import BLOCK_KINDS, FeedforwardTrackingBlock, Protocol
from data_schema.protocol_io import LoadedProtocol, load_protocol, parse_protocol_text

ROOT = Path(__file__).resolve().parents[2]
PROTOCOLS = ROOT / "protocols"
MALFORMED = sorted((Path(__file__).parent / "malformed").glob("*.yaml"))

MINIMAL = """\
study_id: t
version: "1"
blocks:
  - id: r
    kind: rest
    duration_s: 5
"""


def expectation(path: Path) -> tuple[str, str, int, int | None]:
    """(dotted path, message fragment, line, column or None) written in the fixture."""
    lines = path.read_text(encoding="utf-8").splitlines()
    field, message = (part.strip() for part in lines[0].removeprefix("# expect:").split("|", 1))
    marked = [(n, text) for n, text in enumerate(lines, start=1) if "#<" in text and n > 1]
    if not marked:
        return field, message, 1, None
    (line_no, text), = marked
    token = text.split("#<", 1)[1].strip()
    col = text.index(token) + 1 if token else None
    return field, message, line_no, col


def issues_of(call, *args) -> list[ProtocolIssue]:
    with pytest.raises(ProtocolError) as info:
        call(*args)
    return info.value.issues


def test_there_are_at_least_25_distinct_malformed_fixtures():
    cases = {expectation(p)[:2] for p in MALFORMED}
    assert len(MALFORMED) >= 25
    assert len(cases) == len(MALFORMED)


@pytest.mark.parametrize("path", MALFORMED, ids=[p.stem for p in MALFORMED])
def test_malformed_protocol_is_reported_with_file_line_and_field(path):
    field, fragment, line, col = expectation(path)
    issues = issues_of(load_protocol, path)
    assert all(issue.file == str(path) for issue in issues)
    matching = [i for i in issues if (i.path or "<root>") == field and fragment in i.message]
    assert matching, f"no issue at {field!r} containing {fragment!r}: {[str(i) for i in issues]}"
    issue = matching[0]
    assert issue.line == line
    if col is not None:
        assert issue.col == col
    assert str(issue).startswith(f"{path}:{line}:{issue.col}: {field}: ")


@pytest.mark.parametrize("path", sorted(PROTOCOLS.glob("*.yaml")), ids=lambda p: p.stem)
def test_shipped_protocols_load_and_hash_their_bytes(path):
    loaded = load_protocol(path)
    assert isinstance(loaded, LoadedProtocol)
    assert isinstance(loaded.protocol, Protocol)
    assert loaded.raw_bytes == path.read_bytes()
    assert loaded.sha256 == hashlib.sha256(path.read_bytes()).hexdigest()
    assert loaded.path == path


def test_study1_protocol_matches_section_iv_a():
    protocol = load_protocol(PROTOCOLS / "study1_model_comparison.yaml").protocol
    assert protocol.study_id == "study1_model_comparison"
    assert protocol.rig.springs is False and protocol.rig.actuator == "small_pouch"
    assert protocol.emg is None
    kinds = [b.kind for b in protocol.blocks]
    assert {"instruction", "pressure_range", "calibration", "feedforward_tracking"} <= set(kinds)
    calibration = next(b for b in protocol.blocks if b.kind == "calibration")
    assert calibration.loops * calibration.loop_period_s + calibration.chirp_duration_s == 140
    (ff,) = [b for b in protocol.blocks if isinstance(b, FeedforwardTrackingBlock)]
    assert ff.models == ["S1", "S2", "S3", "D1", "D2", "D3"]
    assert {(f.frequency_hz, f.duration_s) for f in ff.frequencies} == {(0.1, 30), (1.0, 10), (2.0, 10)}
    assert ff.amplitude_deg == 20 and ff.mix_frequencies and ff.model_order.mode == "shuffled"


def test_study2_protocol_matches_section_v_a():
    protocol = load_protocol(PROTOCOLS / "study2_assistance.yaml").protocol
    assert protocol.study_id == "study2_assistance"
    assert protocol.rig.springs is True
    assert protocol.emg is not None and protocol.emg.channels == ["FCU", "FCR", "ECU", "ECR"]
    assert protocol.emg.rate_hz == 1037
    assert (protocol.controller.alpha, protocol.controller.lpv_gamma) == (0.3, 0.83)
    assert (protocol.controller.lpv_lower_deg, protocol.controller.lpv_upper_deg) == (5, 10)
    blocks = {b.kind: b for b in protocol.blocks}
    assert blocks["mvc"].directions == ["flexion", "extension"]
    tracking = blocks["assisted_tracking"]
    assert [s.speed_dps for s in tracking.speeds] == [8, 40, 80, 120]
    assert tracking.amplitude_deg == 20 and tracking.trials_per_condition == 3
    assert tracking.conditions == ["none", "static", "dynamic"]
    assert [s.extra_conditions for s in tracking.speeds] == [["dynamic_nolpv"], [], [], []]
    order = tracking.condition_order
    assert (order.mode, order.first, order.last) == ("shuffled", ["none"], ["dynamic_nolpv"])
    reaching = blocks["target_reaching"]
    assert sorted(reaching.targets_deg) == [-20, -10, 0, 10, 20] and reaching.repeats == 3
    assert (reaching.tolerance_deg, reaching.dwell_s, reaching.trials_per_condition) == (2.5, 0.5, 3)
    assert reaching.condition_order.first == ["none"]


def test_the_replication_protocols_run_the_papers_s3_inverse():
    """Section III-C: the swapped Everett surface; a protocol that does not say gets the exact inverse."""
    for name in ("study1_model_comparison", "study2_assistance"):
        assert load_protocol(PROTOCOLS / f"{name}.yaml").protocol.controller.s3_inverse == "swap"
    assert load_protocol(PROTOCOLS / "demo.yaml").protocol.controller.s3_inverse == "exact"
    assert parse_protocol_text(MINIMAL).controller.s3_inverse == "exact"
    text = MINIMAL.replace("blocks:", "controller: {s3_inverse: Swap}\nblocks:")
    (issue,) = issues_of(parse_protocol_text, text)
    assert issue.path == "controller.s3_inverse" and issue.message == "unknown value 'Swap'; valid: swap, exact (did you mean 'swap'?)"


def test_demo_protocol_has_every_block_kind_and_emg():
    protocol = load_protocol(PROTOCOLS / "demo.yaml").protocol
    assert {b.kind for b in protocol.blocks} == set(BLOCK_KINDS)
    assert protocol.emg is not None
    calibration = next(b for b in protocol.blocks if b.kind == "calibration")
    assert calibration.loops == 4


def test_all_problems_are_reported_together_in_line_order():
    text = MINIMAL.replace('version: "1"', "version: 2") + "    extra: 1\n  - {id: q, kind: rest, duration_s: 0}\n"
    issues = issues_of(parse_protocol_text, text, "many.yaml")
    assert [(i.line, i.path) for i in issues] == [
        (2, "version"),
        (7, "blocks.0.extra"),
        (8, "blocks.1.duration_s"),
    ]
    assert all(i.file == "many.yaml" for i in issues)


def test_duplicate_keys_are_reported_alongside_validation_errors():
    text = MINIMAL + "    duration_s: -1\n"
    issues = issues_of(parse_protocol_text, text, "d.yaml")
    assert ("blocks.0.duration_s", 7) in {(i.path, i.line) for i in issues}
    assert any("duplicate key 'duration_s' (first given on line 6)" in i.message for i in issues)
    assert any("greater than 0" in i.message for i in issues)


def test_truly_empty_file(tmp_path):
    path = tmp_path / "empty.yaml"
    path.write_bytes(b"")
    (issue,) = issues_of(load_protocol, path)
    assert (issue.file, issue.line, issue.col) == (str(path), 1, 1)
    assert "file is empty" in issue.message


def test_missing_file_and_directory(tmp_path):
    (missing,) = issues_of(load_protocol, tmp_path / "nope.yaml")
    assert missing.message == "file not found" and missing.file == str(tmp_path / "nope.yaml")
    (directory,) = issues_of(load_protocol, tmp_path)
    assert "directory" in directory.message


def test_non_utf8_file_points_at_the_bad_byte(tmp_path):
    path = tmp_path / "latin1.yaml"
    path.write_bytes(b'study_id: t\nversion: "1"\ndescription: caf\xe9\n')
    (issue,) = issues_of(load_protocol, path)
    assert (issue.line, issue.col) == (3, len("description: caf") + 1)
    assert "UTF-8" in issue.message and "0xe9" in issue.message


def test_byte_order_mark_is_accepted(tmp_path):
    path = tmp_path / "bom.yaml"
    path.write_bytes(b"\xef\xbb\xbf" + MINIMAL.encode())
    assert load_protocol(path).protocol.study_id == "t"


def test_yaml_syntax_error_carries_the_parser_position():
    (issue,) = issues_of(parse_protocol_text, 'study_id: t\nversion: "1\n', "s.yaml")
    assert issue.message.startswith("YAML syntax error: ")
    assert issue.line >= 2 and issue.path == ""


def test_anchors_and_merge_keys_work_without_false_duplicates():
    text = """\
study_id: t
version: "1"
blocks:
  - &pause {id: r1, kind: rest, duration_s: 5}
  - <<: *pause
    id: r2
    duration_s: 7
"""
    protocol = parse_protocol_text(text)
    assert [(b.id, b.duration_s) for b in protocol.blocks] == [("r1", 5), ("r2", 7)]


def test_recursive_alias_and_non_text_keys_are_issues():
    issues = issues_of(parse_protocol_text, MINIMAL + "options: &a [*a]\n1: x\n", "r.yaml")
    messages = " | ".join(i.message for i in issues)
    assert "recursive" in messages
    assert "keys must be names" in messages


def test_parse_protocol_text_default_filename():
    (issue,) = issues_of(parse_protocol_text, "[1, 2]")
    assert issue.file == "<string>"


def test_cross_field_error_points_at_the_duplicated_id_value():
    text = MINIMAL + "  - id: r\n    kind: rest\n    duration_s: 3\n"
    (issue,) = issues_of(parse_protocol_text, text, "dup.yaml")
    assert (issue.line, issue.col, issue.path) == (7, len("  - id: ") + 1, "blocks.1.id")
    assert "already by blocks.0" in issue.message


def test_mix_frequencies_rejects_a_frequency_order():
    text = """\
study_id: t
version: "1"
blocks:
  - {id: pr, kind: pressure_range}
  - {id: cal, kind: calibration}
  - id: ff
    kind: feedforward_tracking
    frequencies: [{frequency_hz: 1.0, duration_s: 10}]
    mix_frequencies: true
    frequency_order: {mode: shuffled}
"""
    (issue,) = issues_of(parse_protocol_text, text, "mix.yaml")
    assert (issue.path, issue.line) == ("blocks.2.frequency_order", 10)
