"""Participant metadata declarations and the check of given values (data_schema/participant_info.py),
and the EMG metadata of a protocol (data_schema/emg_metadata.py)."""
from __future__ import annotations

import pytest
from pydantic import ValidationError

from data_schema.emg_metadata import DEFAULT_MUSCLE_SITES, EMGMetadata, MuscleSite
from data_schema.errors import ParticipantInfoError, ProtocolError
from data_schema.participant_info import ParticipantField, parse_value, validate_participant_info
from data_schema.protocol_io import load_protocol

AGE = ParticipantField(name="age", type="int", unit="years", minimum=18, maximum=100)
SEX = ParticipantField(name="sex", type="choice", choices={"F": "female", "M": "male"})
ARM = ParticipantField(name="forearm_length_cm", type="float", unit="cm", minimum=10, maximum=45)
NOTES = ParticipantField(name="notes", type="str", required=False)
FIELDS = [AGE, SEX, ARM, NOTES]


@pytest.mark.parametrize("declaration, problem", [
    ({"name": "sex", "type": "choice"}, "'choices' is needed"),
    ({"name": "age", "type": "int", "choices": ["a"]}, "only allowed for, type 'choice'"),
    ({"name": "notes", "type": "str", "unit": "cm"}, "'unit' is only allowed for type int or float"),
    ({"name": "age", "type": "int", "minimum": 50, "maximum": 20}, "minimum 50 is above maximum 20"),
    ({"name": "participant_id", "type": "str"}, "a column the export writes itself"),
    ({"name": "Age", "type": "int"}, "String should match pattern"),
    ({"name": "sex", "type": "choice", "choices": ["n/a"]}, "not 'n/a'"),
])
def test_inconsistent_declarations_are_refused_with_the_reason(declaration, problem):
    with pytest.raises(ValidationError, match=problem):
        ParticipantField.model_validate(declaration)


def test_a_list_of_choices_means_values_that_mean_themselves():
    field = ParticipantField.model_validate({"name": "handedness", "type": "choice", "choices": ["R", "L"]})
    assert field.choices == {"R": "R", "L": "L"}


@pytest.mark.parametrize("field, given, expected", [
    (AGE, "27", 27), (AGE, 27, 27), (AGE, " 18 ", 18), (AGE, "30.0", 30), (ARM, "26.5", 26.5), (ARM, 26, 26.0),
    (SEX, "F", "F"), (NOTES, " left-handed writer ", "left-handed writer"),
])
def test_values_typed_on_a_command_line_become_the_declared_type(field, given, expected):
    value = parse_value(field, given)
    assert value == expected
    assert type(value) is type(expected)


@pytest.mark.parametrize("field, given, problem", [
    (AGE, "27.5", "whole number"), (AGE, "17", "outside 18 to 100"), (AGE, "old", "must be a number"),
    (AGE, True, "must be a number"), (ARM, "nan", "finite"), (ARM, "46", "outside 10 to 45"),
    (SEX, "X", "'X' is not one of F, M"), (NOTES, "a\tb", "one line of text"), (NOTES, "", "not empty"),
])
def test_invalid_values_are_refused_naming_the_field_and_its_rule(field, given, problem):
    with pytest.raises(ParticipantInfoError, match=problem) as caught:
        parse_value(field, given)
    assert f"'{field.name}'" in str(caught.value)


def test_validation_keeps_declaration_order_and_refuses_undeclared_keys():
    values = validate_participant_info(FIELDS, {"sex": "M", "forearm_length_cm": "25", "age": "40"})
    assert list(values) == ["age", "sex", "forearm_length_cm"]
    with pytest.raises(ParticipantInfoError, match="'weight' is not declared by the protocol"):
        validate_participant_info(FIELDS, {"weight": "70"})


def test_a_complete_set_needs_every_required_field_but_no_optional_one():
    with pytest.raises(ParticipantInfoError, match=r"missing: sex \(one of F, M\)"):
        validate_participant_info(FIELDS, {"age": 30, "forearm_length_cm": 25})
    assert "notes" not in validate_participant_info(FIELDS, {"age": 30, "sex": "F", "forearm_length_cm": 25})


def test_the_prompt_description_says_type_unit_and_range():
    assert AGE.describe() == "age (int, years, 18 to 100)"
    assert NOTES.describe() == "notes (str, optional)"


def test_the_shipped_protocols_declare_age_sex_handedness_forearm_and_notes():
    for name in ("demo", "study1_model_comparison", "study1_large_pouch", "study2_assistance"):
        fields = load_protocol(f"protocols/{name}.yaml").protocol.participant_info
        assert [f.name for f in fields] == ["age", "sex", "handedness", "forearm_length_cm", "notes"]


def test_a_name_declared_twice_is_located_in_the_yaml(tmp_path):
    text = (tmp_path / "p.yaml")
    text.write_text("study_id: s\nversion: '1'\nparticipant_info:\n  - {name: age, type: int}\n"
                    "  - {name: age, type: float}\nblocks:\n  - {id: r, kind: rest, duration_s: 1}\n")
    with pytest.raises(ProtocolError) as caught:
        load_protocol(text)
    assert caught.value.issues[0].path == "participant_info.1.name"
    assert caught.value.issues[0].line == 5


def test_emg_metadata_defaults_describe_the_trigno_setup_and_every_muscle():
    metadata = EMGMetadata()
    assert (metadata.placement_scheme, metadata.reference, metadata.power_line_frequency_hz) == ("Other", "Bipolar", 50)
    assert (metadata.hardware_high_pass_hz, metadata.hardware_low_pass_hz) == (20.0, 450.0)
    assert metadata.site("FCR") == DEFAULT_MUSCLE_SITES["FCR"]


def test_a_protocol_muscle_site_replaces_only_that_muscles_default():
    site = MuscleSite(target_muscle="flexor carpi ulnaris", placement="two fingers distal to the epicondyle")
    metadata = EMGMetadata(muscles={"FCU": site})
    assert metadata.site("FCU") == site
    assert metadata.site("ECU") == DEFAULT_MUSCLE_SITES["ECU"]


@pytest.mark.parametrize("values, problem", [
    ({"placement_scheme": "Other", "placement_description": None}, "needs a placement_description"),
    ({"hardware_high_pass_hz": 500}, "must be below hardware_low_pass_hz"),
    ({"power_line_frequency_hz": 55}, "Input should be 50 or 60"),
    ({"muscles": {"BIC": {"target_muscle": "biceps", "placement": "belly"}}}, "Input should be 'FCU'"),
])
def test_emg_metadata_that_bids_could_not_hold_is_refused(values, problem):
    with pytest.raises(ValidationError, match=problem):
        EMGMetadata.model_validate(values)
