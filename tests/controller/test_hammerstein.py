"""HammersteinModel and the model-file conversion (controller/hammerstein.py)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from controller.errors import ModelError
from controller.hammerstein import HammersteinModel, load_models, models_to_file
from controller.lti import DiscreteTF
from controller.static_maps import LinearSpringMap, PolynomialMap
from data_schema.model_file import ModelFile

DT = 0.01
P = DiscreteTF([0.06, 0.02], [1.0, -1.5, 0.58], DT)
F = DiscreteTF([1.0 - 1.2 + 0.5 + 0.8 - 0.2, -0.8, 0.2], [1.0, -1.2, 0.5], DT)
FIT = {"nrmse": 0.1, "vaf_percent": 99.0, "loops_nrmse": 0.05}


def _models() -> dict[str, HammersteinModel]:
    maps = {"1": LinearSpringMap(0.5, (-40.0, 60.0)), "2": PolynomialMap([2.0, 0.45, 1e-3, 0.0, 0.0], (-40.0, 60.0))}
    maps["3"] = maps["2"]
    out = {}
    for k, static in maps.items():
        out[f"S{k}"] = HammersteinModel(f"S{k}", static, fit=dict(FIT))
        out[f"D{k}"] = HammersteinModel(f"D{k}", static, P, F, fit={**FIT, "p_dc_gain": 0.9})
    return out


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (("X1", None, None), "is not one of"),
        (("D1", P, None), "needs both a plant"),
        (("S2", P, F), "must be None"),
        (("D2", P, DiscreteTF(F.num, F.den, 0.02)), "differs from inverse dt"),
    ],
)
def test_constructor_validates(args, needle):
    name, plant, inverse = args
    with pytest.raises(ModelError, match=needle):
        HammersteinModel(name, LinearSpringMap(0.5, (-1.0, 1.0)), plant, inverse)


def test_predict_is_static_map_then_plant_from_rest():
    m = _models()["D2"]
    u = 30.0 * np.sin(2 * np.pi * 0.5 * np.arange(1000) * DT) + 5.0
    v = 2.0 + 0.45 * u + 1e-3 * u**2
    zi = signal.lfilter_zi(P.num, P.den) * v[0]
    expected = signal.lfilter(P.num, P.den, v, zi=zi)[0]
    np.testing.assert_allclose(m.predict(u), expected, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(_models()["S2"].predict(u), v, rtol=1e-9, atol=1e-9)


def test_entry_round_trip_through_json_is_exact():
    models = _models()
    mf = models_to_file(models, source_sha256="f" * 64, dt_s=DT, u_range_kpa=(-40.0, 60.0))
    back = load_models(ModelFile.from_json(mf.to_json()))
    u = np.random.default_rng(0).uniform(-50, 70, 3000)
    for name, model in models.items():
        assert back[name].to_entry() == model.to_entry()
        np.testing.assert_array_equal(back[name].predict(u), model.predict(u))
    assert back["D1"].plant == P and back["D1"].inverse == F


def test_from_entry_rejects_invalid_dicts_and_models_to_file_needs_all_six():
    entry = _models()["D1"].to_entry()
    entry["lti"] = None
    with pytest.raises(ModelError, match="invalid model entry"):
        HammersteinModel.from_entry(entry)
    models = _models()
    del models["S3"]
    with pytest.raises(ModelError, match="missing"):
        models_to_file(models, source_sha256="f" * 64, dt_s=DT, u_range_kpa=(-40.0, 60.0))
