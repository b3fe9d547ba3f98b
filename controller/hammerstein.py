"""The identified Hammerstein model u -> N(u) -> P(z) -> theta and its inverse F(z) (Section III).

A :class:`HammersteinModel` bundles one of the six study-1 models (Section
IV-A): the static map N (S1 linear spring, S2 polynomial, S3 Preisach), for
D1-D3 the linear dynamics P(z) of Eq. 15 and the approximate inverse F(z) of
Eq. 16-18, and the figures of its fit. S1-S3 have no P(z): their dynamics are
the identity with unit DC gain (the gain split between N and P is not
identifiable, so the static map carries all of the gain; the identified P(z)
of D1-D3 is normalised to unit DC gain for the same reason, see
:func:`controller.identify.identify`).

:func:`load_models` and :func:`models_to_file` convert to and from the JSON
contract :class:`data_schema.model_file.ModelFile`; a round trip gives models
whose outputs are bit-for-bit identical.
"""
from __future__ import annotations

import math

__all__ = ["HammersteinModel", "load_models", "models_to_file"]

import datetime as _dt
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pydantic import ValidationError

from data_schema.channels import MODEL_NAMES
from data_schema.model_file import InputRange, ModelEntry, ModelFile

from ._validate import everett_surface
from .errors import ModelError
from .lti import DiscreteTF
from .preisach import PreisachMap
from .static_maps import StaticMap
from .static_models import static_map_from_dict


@dataclass
class HammersteinModel:
    """One identified model: static map N, optional P(z) and F(z), fit figures.

    ``plant`` and ``inverse`` are both given for D1-D3 and both None for
    S1-S3 (P = 1). ``fit`` holds the :class:`~data_schema.model_file.FitFigures`
    fields as a plain dict.
    """

    name: str
    static: StaticMap
    plant: DiscreteTF | None = None
    inverse: DiscreteTF | None = None
    fit: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.name not in MODEL_NAMES:
            raise ModelError(f"model name {self.name!r} is not one of {list(MODEL_NAMES)}")
        if self.is_dynamic:
            if self.plant is None or self.inverse is None:
                raise ModelError(f"model {self.name} is dynamic and needs both a plant P(z) and an inverse F(z)")
            if self.plant.dt != self.inverse.dt:
                raise ModelError(
                    f"model {self.name}: plant dt {self.plant.dt} differs from inverse dt {self.inverse.dt}"
                )
            _check_dynamics(self.name, self.plant, self.inverse)
        elif self.plant is not None or self.inverse is not None:
            raise ModelError(f"model {self.name} is static: plant and inverse must be None")
        if isinstance(self.static, PreisachMap):
            _check_preisach(self.name, self.static)

    @property
    def is_dynamic(self) -> bool:
        """True for D1-D3 (Hammerstein with dynamics), False for S1-S3."""
        return self.name.startswith("D")

    def predict(self, u_kpa: np.ndarray) -> np.ndarray:
        """Forward model theta = P(N(u)) over a sequence, from a reset static-map memory.

        P(z) starts in the steady state of the first mapped input (the
        recording starts at rest), i.e. ``v0 + P(v - v0)`` with unit-DC P.
        S models return N(u).
        """
        self.static.reset()
        try:
            v = np.asarray(self.static.forward_array(np.asarray(u_kpa, dtype=float)), dtype=float)
        finally:
            self.static.reset()
        if self.plant is None or v.size == 0:
            return v
        v0 = float(v[0])
        return v0 * self.plant.dc_gain() + self.plant.simulate(v - v0)

    def to_entry(self) -> dict[str, Any]:
        """The :class:`~data_schema.model_file.ModelEntry` payload (plain dict)."""
        entry: dict[str, Any] = {
            "name": self.name,
            "static": self.static.to_dict(),
            "lti": None,
            "inverse": None,
            "fit": dict(self.fit),
        }
        if self.plant is not None and self.inverse is not None:
            entry["lti"] = {"num": list(self.plant.num), "den": list(self.plant.den), "dt": self.plant.dt}
            entry["inverse"] = {"num": list(self.inverse.num), "den": list(self.inverse.den)}
        return entry

    @classmethod
    def from_entry(cls, entry: ModelEntry | Mapping[str, Any]) -> HammersteinModel:
        """Rebuild from a model-file entry (validated here when given as a dict)."""
        if not isinstance(entry, ModelEntry):
            try:
                entry = ModelEntry.model_validate(dict(entry))
            except ValidationError as error:
                raise ModelError(f"invalid model entry: {error.errors()[0]['msg']}") from error
        static = static_map_from_dict(dict(entry.static))
        plant = inverse = None
        if entry.lti is not None and entry.inverse is not None:
            dt = entry.lti.dt
            plant = DiscreteTF(entry.lti.num, entry.lti.den, dt)
            inverse = DiscreteTF(entry.inverse.num, entry.inverse.den, dt)
        fit = entry.fit.model_dump(exclude_none=True)
        return cls(entry.name, static, plant, inverse, fit)


_DC_TOLERANCE = 1e-9


def _check_dynamics(name: str, plant: DiscreteTF, inverse: DiscreteTF) -> None:
    """What a usable D model must satisfy before it drives a person (Eq. 15, 16-18).

    P(z) and F(z) stable, F with unity DC gain (Eq. 18) and P stored with unit
    DC gain (the static map carries the gain). A file that breaks any of these
    was corrupted or produced by something else than ``identify``.
    """
    for label, tf in (("plant P(z)", plant), ("inverse F(z)", inverse)):
        if not tf.is_stable():
            radius = max(abs(p) for p in tf.poles()) if len(tf.poles()) else float("nan")
            raise ModelError(f"model {name}: {label} is unstable (pole radius {radius:.4f})")
        gain = tf.dc_gain()
        if not abs(gain - 1.0) <= _DC_TOLERANCE:
            raise ModelError(f"model {name}: {label} must have unit DC gain, has {gain:.6g}")


PREISACH_RANGE_MARGIN = 0.05
"""How far (a fraction of the recorded span) a Preisach map's outputs may reach beyond the range it was built on."""


def _within(claim: str, reach: tuple[float, float], recorded: tuple[float, float], unit: str) -> None:
    lo, hi = recorded
    slack = PREISACH_RANGE_MARGIN * (hi - lo)
    if not (lo - slack <= reach[0] and reach[1] <= hi + slack):
        raise ModelError(f"{claim} {reach[0]:.6g} to {reach[1]:.6g} {unit}, outside the calibration's "
                         f"{lo:.6g} to {hi:.6g} {unit} (+-{100 * PREISACH_RANGE_MARGIN:g} %)")


def _check_preisach(name: str, static: PreisachMap) -> None:
    """What a usable S3/D3 static map must satisfy before it drives a person (Section III-B-1, III-C).

    Both Everett surfaces are ones a Preisach model can have
    (:func:`controller._validate.everett_surface`: non-negative, monotone). Such a
    map's outputs lie between its saturation values ``y_min`` and ``y_max``, so
    these must stay within the range the calibration recorded: the forward map's
    angles within the swapped surface's input range (the major loop's recorded
    angle extremes), the swapped map's pressures within the calibrated input range,
    each with :data:`PREISACH_RANGE_MARGIN` of slack.
    """
    forward, inverse = static.forward_map, static.inverse_map
    everett_surface(f"model {name}: forward", forward.everett)
    everett_surface(f"model {name}: inverse", inverse.everett)
    _within(f"model {name}: the forward Preisach map predicts angles from", (forward.y_min, forward.y_max),
            (inverse.x_lo, inverse.x_hi), "deg")
    _within(f"model {name}: the inverse Preisach map commands from", (inverse.y_min, inverse.y_max),
            (forward.x_lo, forward.x_hi), "kPa")


def load_models(model_file: ModelFile, *, dt_s: float | None = None) -> dict[str, HammersteinModel]:
    """All models of a file, by name in S1..D3 order, each validated (:class:`ModelError`).

    ``dt_s``, when given, is the loop's sample time: F(z) and P(z) hold only at
    the sample time they were identified at, so a file fitted at another rate
    is refused. The static maps must cover the file's calibrated input range;
    Preisach maps must be monotone and predict within the calibration's range
    (:func:`_check_preisach`).
    """
    if dt_s is not None and not math.isclose(model_file.dt_s, dt_s, rel_tol=1e-9):
        raise ModelError(f"models were identified at dt = {model_file.dt_s:g} s, the loop runs at dt = {dt_s:g} s")
    models = {name: HammersteinModel.from_entry(model_file.models[name]) for name in MODEL_NAMES}
    lo, hi = model_file.input_range.u_min_kpa, model_file.input_range.u_max_kpa
    for name, model in models.items():
        s_lo, s_hi = model.static.u_range_kpa
        if not (math.isclose(s_lo, lo, abs_tol=1e-6) and math.isclose(s_hi, hi, abs_tol=1e-6)):
            raise ModelError(
                f"model {name}: static map range [{s_lo:g}, {s_hi:g}] kPa differs from the file's "
                f"input range [{lo:g}, {hi:g}] kPa"
            )
    return models


def models_to_file(
    models: Mapping[str, HammersteinModel],
    *,
    source_sha256: str,
    dt_s: float,
    u_range_kpa: tuple[float, float],
    created_at: str | None = None,
) -> ModelFile:
    """Pack the six models into a :class:`~data_schema.model_file.ModelFile`.

    Invalid content (missing model, bad hash, wrong dt) raises :class:`ModelError`.
    """
    if created_at is None:
        created_at = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    try:
        return ModelFile(
            created_at=created_at,
            source_sha256=source_sha256,
            dt_s=dt_s,
            input_range=InputRange(u_min_kpa=u_range_kpa[0], u_max_kpa=u_range_kpa[1]),
            models={name: ModelEntry.model_validate(m.to_entry()) for name, m in models.items()},
        )
    except ValidationError as error:
        problems = "; ".join(
            f"{'.'.join(str(p) for p in e['loc']) or '<root>'}: {e['msg']}" for e in error.errors()
        )
        raise ModelError(f"cannot build the model file: {problems}") from error

