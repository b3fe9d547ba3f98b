"""Model file contract (data_schema/model_file.py): validation, exact JSON round trip, atomic write."""
from __future__ import annotations

import copy
import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from data_schema.errors import SchemaError
from data_schema.model_file import ModelFile, read_model_file, write_model_file

SHA = "ab" * 32


def _fit(dynamic: bool, preisach: bool) -> dict:
    fit = {"nrmse": 0.21, "vaf_percent": 95.5, "loops_nrmse": 0.05}
    if preisach:
        fit["everett_error_percent"] = {f"loop{i}": 1.0 + 0.1 * i for i in range(1, 5)}
        fit.update(s3_inverse_error_swap_percent=0.8, s3_inverse_error_exact_percent=1e-12)
    if dynamic:
        fit.update(p_dc_gain=0.98, inverse_weighted_error=0.01, oe_converged=True, oe_iterations=7)
    return fit


def _payload(rng: np.random.Generator | None = None, dt: float = 0.01, s3_inverse: str = "swap") -> dict:
    rng = rng or np.random.default_rng(0)
    models = {}
    for name in ("S1", "S2", "S3", "D1", "D2", "D3"):
        k = int(name[1])
        static = {"type": ["linear", "polynomial", "preisach"][k - 1], "coef": rng.normal(size=5).tolist()}
        if k == 3:
            static["inverse_method"] = s3_inverse
        entry = {"name": name, "static": static, "lti": None, "inverse": None,
                 "fit": _fit(name[0] == "D", k == 3)}
        if name[0] == "D":
            entry["lti"] = {"num": rng.normal(size=2).tolist(), "den": [1.0, *rng.normal(size=2)], "dt": dt}
            entry["inverse"] = {"num": rng.normal(size=3).tolist(), "den": [1.0, *rng.normal(size=2)]}
        models[name] = entry
    return {"created_at": "2026-01-02T03:04:05+00:00", "source_sha256": SHA, "dt_s": dt,
            "input_range": {"u_min_kpa": -40.0, "u_max_kpa": 60.0}, "models": models}


def test_valid_payload_loads_and_keeps_plain_dicts():
    mf = ModelFile.model_validate(_payload())
    assert set(mf.models) == {"S1", "S2", "S3", "D1", "D2", "D3"}
    assert mf.models["S1"].lti is None and mf.models["D2"].inverse is not None
    assert isinstance(mf.models["S3"].static, dict)
    assert mf.models["D3"].fit.everett_error_percent["loop4"] == pytest.approx(1.4)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_json_round_trip_is_exact(seed):
    payload = _payload(np.random.default_rng(seed))
    mf = ModelFile.model_validate(payload)
    back = ModelFile.from_json(mf.to_json())
    assert back == mf
    # every float survives bit for bit
    assert back.models["D1"].lti.num == payload["models"]["D1"]["lti"]["num"]
    assert back.models["D3"].inverse.den == payload["models"]["D3"]["inverse"]["den"]
    assert back.models["S2"].static == payload["models"]["S2"]["static"]


def _broken(mutate) -> dict:
    payload = copy.deepcopy(_payload())
    mutate(payload)
    return payload


@pytest.mark.parametrize(
    ("mutate", "needle"),
    [
        (lambda p: p.update(extra=1), "extra"),
        (lambda p: p["models"]["D1"].update(colour="red"), "colour"),
        (lambda p: p["models"]["D1"]["fit"].update(r2=0.9), "r2"),
        (lambda p: p["models"]["D2"].update(lti=None), "needs both 'lti' and 'inverse'"),
        (lambda p: p["models"]["S1"].update(inverse={"num": [1, 0, 0], "den": [1, 0, 0]}), "must be null"),
        (lambda p: p["models"].pop("S2"), "missing"),
        (lambda p: p["models"]["D3"]["lti"].update(den=[2.0, 0.1, 0.1]), "den[0] must be 1"),
        (lambda p: p["models"]["D3"]["lti"].update(num=[1.0]), "at least 2"),
        (lambda p: p["models"]["D3"]["lti"].update(dt=0.02), "differs from dt_s"),
        (lambda p: p["models"]["D3"]["inverse"].update(num=[1.0, float("nan"), 0.0]), "non-finite"),
        (lambda p: p.update(source_sha256="xyz"), "source_sha256"),
        (lambda p: p.update(input_range={"u_min_kpa": 5.0, "u_max_kpa": -5.0}), "must be below"),
        (lambda p: p["models"].update(S1=p["models"]["S2"]), "holds model 'S2'"),
        (lambda p: p["models"]["S3"].update(static={"g": 1.0}), "no 'type'"),
        (lambda p: p["models"]["S3"]["static"].pop("inverse_method"), "inverse_method must be one of"),
        (lambda p: p["models"]["D3"]["static"].update(inverse_method="newton"), "got 'newton'"),
        (lambda p: p["models"]["S3"]["static"].update(inverse_method="exact"), "inverted differently"),
        (lambda p: p["models"]["D3"]["fit"].update(s3_inverse_error_swap_percent=-1.0), "greater than or equal"),
        (lambda p: p.update(schema_version=99), "schema_version"),
    ],
)
def test_invalid_content_raises_schema_error_naming_the_problem(mutate, needle):
    text = json.dumps(_broken(mutate))
    with pytest.raises(SchemaError) as info:
        ModelFile.from_json(text, source="m.json")
    assert needle in str(info.value)
    assert str(info.value).startswith("m.json: invalid model file")


@pytest.mark.parametrize("method", ["swap", "exact"])
def test_the_s3_inverse_and_its_errors_round_trip(tmp_path, method):
    mf = ModelFile.model_validate(_payload(s3_inverse=method))
    back = read_model_file(write_model_file(mf, tmp_path / "model.json"))
    assert back.s3_inverse == method
    assert [back.models[n].s3_inverse for n in ("S1", "S2", "S3", "D1", "D2", "D3")] == [None, None, method,
                                                                                         None, None, method]
    assert back.models["D3"].fit.s3_inverse_error_swap_percent == 0.8
    assert back.models["S3"].fit.s3_inverse_error_exact_percent == 1e-12
    assert back.models["D1"].fit.s3_inverse_error_swap_percent is None


def test_write_then_read_gives_the_same_file_and_leaves_no_temporaries(tmp_path):
    mf = ModelFile.model_validate(_payload())
    path = write_model_file(mf, tmp_path / "models" / "model.json")
    assert read_model_file(path) == mf
    assert sorted(p.name for p in path.parent.iterdir()) == ["model.json"]


def test_read_missing_or_garbled_file_raises_schema_error(tmp_path):
    with pytest.raises(SchemaError, match="cannot read"):
        read_model_file(tmp_path / "absent.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json", encoding="utf-8")
    with pytest.raises(SchemaError, match="invalid model file"):
        read_model_file(bad)
