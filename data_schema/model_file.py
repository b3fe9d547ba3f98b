"""The identified-models file: static maps, P(z) and F(z) of S1-D3.

One JSON document per calibration. In a session folder the runner writes it as
``models/models.json`` (:data:`data_schema.layout.MODELS_FILE`, DESIGN.md
"Session data") and records its sha256 in ``session.json``; ``studyrunner fit``
writes it wherever ``--out`` says. :func:`write_model_file` and
:func:`read_model_file` are the one writer and the one reader. It
stores plain numbers only (lists, floats, strings) so that ``data_schema``
never imports ``controller``; :func:`controller.hammerstein.load_models` turns
it back into working models.

Layout::

    {"schema_version": 1, "created_at": "...", "source_sha256": "<kin.tsv>",
     "dt_s": 0.01, "input_range": {"u_min_kpa": -40.0, "u_max_kpa": 60.0},
     "models": {"S1": {"name": "S1", "static": {...StaticMap.to_dict()...},
                       "lti": null, "inverse": null, "fit": {...}},
                "D1": {"name": "D1", "static": {...},
                       "lti": {"num": [b0, b1], "den": [1, a1, a2], "dt": 0.01},
                       "inverse": {"num": [c0, c1, c2], "den": [1, d1, d2]},
                       "fit": {...}}, ...}}

``lti`` is P(z) of Eq. 15 and ``inverse`` is F(z) of Eq. 16 (same ``dt`` as
``lti``); both are present for D1-D3 and null for S1-S3, whose P(z) is the
identity (Section IV-A). Unknown keys are errors everywhere.
"""
from __future__ import annotations

__all__ = [
    "MODEL_FILE_SCHEMA_VERSION",
    "InputRange",
    "LTIEntry",
    "InverseEntry",
    "FitFigures",
    "ModelEntry",
    "ModelFile",
    "read_model_file",
    "write_model_file",
]

import hashlib
import math
import os
import secrets
from pathlib import Path
from typing import Annotated, Any

from pydantic import Field, ValidationError, field_validator, model_validator

from .channels import MODEL_NAMES
from .errors import SchemaError
from .protocol import S3_INVERSE_METHODS, ModelName, StrictModel

MODEL_FILE_SCHEMA_VERSION = 1
PREISACH_TYPE = "preisach"
"""The ``static["type"]`` of an S3/D3 map (``controller.preisach.PreisachMap.name``)."""

FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]


def _finite_list(values: list[float], name: str) -> list[float]:
    bad = [v for v in values if not math.isfinite(v)]
    if bad:
        raise ValueError(f"{name} has non-finite coefficients {bad}")
    return values


class InputRange(StrictModel):
    """Calibrated per-user signed input range (Section III-B-1), kPa."""

    u_min_kpa: FiniteFloat
    u_max_kpa: FiniteFloat

    @model_validator(mode="after")
    def _ordered(self) -> InputRange:
        if not self.u_min_kpa < self.u_max_kpa:
            raise ValueError(f"u_min_kpa ({self.u_min_kpa}) must be below u_max_kpa ({self.u_max_kpa})")
        return self


class _Coefficients(StrictModel):
    """Numerator and denominator in powers of z^-1; finite, monic denominator."""

    num: list[float]
    den: list[float]

    @field_validator("num", "den")
    @classmethod
    def _finite(cls, value: list[float], info: Any) -> list[float]:
        return _finite_list(value, info.field_name)

    @field_validator("den")
    @classmethod
    def _monic(cls, value: list[float]) -> list[float]:
        if value[0] != 1.0:
            raise ValueError(f"den[0] must be 1, got {value[0]}")
        return value


class LTIEntry(_Coefficients):
    """P(z) = (b0 + b1 z^-1) / (1 + a1 z^-1 + a2 z^-2), Eq. 15."""

    num: list[float] = Field(min_length=2, max_length=2)
    den: list[float] = Field(min_length=3, max_length=3)
    dt: Annotated[float, Field(gt=0, allow_inf_nan=False)]


class InverseEntry(_Coefficients):
    """F(z) = (c0 + c1 z^-1 + c2 z^-2) / (1 + d1 z^-1 + d2 z^-2), Eq. 16; dt is the P(z) one."""

    num: list[float] = Field(min_length=3, max_length=3)
    den: list[float] = Field(min_length=3, max_length=3)


class FitFigures(StrictModel):
    """Fit quality of one model on its calibration recording.

    ``nrmse`` and ``vaf_percent``: the stored model's output-error prediction
    of the chirp (Eq. 13), ``nrmse = rms(e) / std(theta)``, ``vaf = 100 (1 -
    var(e) / var(theta))``. ``loops_nrmse``: the static map on the four loops.
    ``everett_error_percent`` (S3/D3 only): per loop, the RMS error of the
    Everett/Preisach reconstruction in percent of the major loop's output
    range. ``s3_inverse_error_swap_percent`` and ``s3_inverse_error_exact_percent``
    (S3/D3 only): the RMS of ``inverse(forward(u)) - u`` over the loops for each
    S3 inverse (Section III-C), in percent of the input range; the one the model
    runs is its static payload's ``inverse_method``. ``p_dc_gain`` (D only): the
    DC gain of P(z) as fitted, before it was normalised to 1 (for a D3 from the joint refinement,
    whose P comes with the static part free, the least-squares scale of the stored model's chirp
    response onto the measured angle, :func:`controller.refine.refine_hammerstein`).
    ``inverse_weighted_error`` (D only): the Eq. 17 cost.
    """

    nrmse: FiniteFloat
    vaf_percent: FiniteFloat
    loops_nrmse: FiniteFloat
    everett_error_percent: dict[str, FiniteFloat] | None = None
    s3_inverse_error_swap_percent: Annotated[float, Field(ge=0, allow_inf_nan=False)] | None = None
    s3_inverse_error_exact_percent: Annotated[float, Field(ge=0, allow_inf_nan=False)] | None = None
    p_dc_gain: FiniteFloat | None = None
    inverse_weighted_error: FiniteFloat | None = None
    oe_converged: bool | None = None
    oe_iterations: int | None = None


class ModelEntry(StrictModel):
    """One of S1-D3: its static map payload, P(z) and F(z) (D only), fit figures."""

    name: ModelName
    static: dict[str, Any]
    """``StaticMap.to_dict()``: JSON-able parameters, dispatched on ``static["type"]``; a Preisach
    map (S3, D3) says how it is inverted in ``inverse_method`` (one of :data:`S3_INVERSE_METHODS`)."""
    lti: LTIEntry | None = None
    inverse: InverseEntry | None = None
    fit: FitFigures

    @property
    def s3_inverse(self) -> str | None:
        """The Preisach map's ``inverse_method`` (``swap`` | ``exact``), None for S1, S2, D1, D2."""
        return self.static.get("inverse_method") if self.static.get("type") == PREISACH_TYPE else None

    @model_validator(mode="after")
    def _dynamic_parts(self) -> ModelEntry:
        if "type" not in self.static:
            raise ValueError(f"model {self.name}: static map payload has no 'type'")
        if self.static["type"] == PREISACH_TYPE and self.static.get("inverse_method") not in S3_INVERSE_METHODS:
            raise ValueError(f"model {self.name}: the Preisach map's inverse_method must be one of "
                             f"{list(S3_INVERSE_METHODS)}, got {self.static.get('inverse_method')!r}")
        dynamic = self.name.startswith("D")
        if dynamic and (self.lti is None or self.inverse is None):
            raise ValueError(f"model {self.name} is dynamic and needs both 'lti' and 'inverse'")
        if not dynamic and (self.lti is not None or self.inverse is not None):
            raise ValueError(f"model {self.name} is static: 'lti' and 'inverse' must be null")
        return self


class ModelFile(StrictModel):
    """All six identified models of one calibration (Sections III-B, IV-A)."""

    schema_version: int = MODEL_FILE_SCHEMA_VERSION
    created_at: Annotated[str, Field(min_length=1)]
    """ISO 8601 wall-clock time of the identification."""
    source_sha256: Annotated[str, Field(pattern=r"^[0-9a-f]{64}$")]
    """sha256 of the calibration recording (``kin.tsv``)."""
    dt_s: Annotated[float, Field(gt=0, allow_inf_nan=False)]
    input_range: InputRange
    models: dict[str, ModelEntry]

    @model_validator(mode="after")
    def _check(self) -> ModelFile:
        if self.schema_version != MODEL_FILE_SCHEMA_VERSION:
            raise ValueError(
                f"schema_version {self.schema_version} is not supported (expected {MODEL_FILE_SCHEMA_VERSION})"
            )
        for key, entry in self.models.items():
            if key != entry.name:
                raise ValueError(f"models['{key}'] holds model '{entry.name}'")
            if entry.lti is not None and not math.isclose(entry.lti.dt, self.dt_s, rel_tol=1e-9):
                raise ValueError(f"model {key}: lti.dt {entry.lti.dt} differs from dt_s {self.dt_s}")
        missing = [m for m in MODEL_NAMES if m not in self.models]
        if missing:
            raise ValueError(f"models {missing} are missing (a model file holds all of {list(MODEL_NAMES)})")
        methods = {key: entry.s3_inverse for key, entry in self.models.items() if entry.s3_inverse is not None}
        if len(set(methods.values())) > 1:
            raise ValueError(f"the Preisach maps are inverted differently ({methods}): one calibration, one S3 inverse")
        return self

    @property
    def s3_inverse(self) -> str | None:
        """How the file's Preisach maps (S3, D3) are inverted, ``swap`` | ``exact``; None without one."""
        return next((e.s3_inverse for e in self.models.values() if e.s3_inverse is not None), None)

    def to_json(self) -> str:
        """JSON text (indented); floats round-trip exactly."""
        return self.model_dump_json(indent=2)

    @classmethod
    def from_json(cls, text: str, source: str = "<model file>") -> ModelFile:
        """Parse and validate; invalid content raises :class:`SchemaError` naming the fields."""
        try:
            return cls.model_validate_json(text)
        except ValidationError as error:
            problems = "; ".join(
                f"{'.'.join(str(p) for p in e['loc']) or '<root>'}: {e['msg']}" for e in error.errors()
            )
            raise SchemaError(f"{source}: invalid model file: {problems}") from error


def read_model_file(path: str | os.PathLike[str], *, expected_sha256: str | None = None) -> ModelFile:
    """Load a model file; unreadable or invalid files raise :class:`SchemaError`.

    With ``expected_sha256`` (hex, as ``session.json`` records it) a file whose
    bytes hash otherwise is refused before it is parsed.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as error:
        raise SchemaError(f"{path}: cannot read model file: {error.strerror or error}") from error
    if expected_sha256 and hashlib.sha256(data).hexdigest() != expected_sha256.lower():
        raise SchemaError(f"{path}: the model file's sha256 differs from the one recorded for it (file changed)")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as error:
        raise SchemaError(f"{path}: model file is not UTF-8 text ({error})") from error
    return ModelFile.from_json(text, source=str(path))


def write_model_file(model_file: ModelFile, path: str | os.PathLike[str]) -> Path:
    """Write atomically and durably; returns the path.

    A temporary file in the same folder (mode from the umask, like any data
    file), fsync, ``os.replace``, fsync of the folder: a crash leaves the old
    file or the new one, never a partial one. The bytes are :meth:`ModelFile.to_json`
    in UTF-8, so their sha256 is what a reader checks against.
    """
    path = Path(path)
    data = model_file.to_json().encode("utf-8")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.parent / f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp"
        try:
            with open(tmp, "xb") as handle:
                handle.write(data)
                handle.flush()
                os.fsync(handle.fileno())
            os.replace(tmp, path)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        if os.name == "posix":  # a folder cannot be opened for fsync elsewhere
            folder = os.open(path.parent, os.O_RDONLY)
            try:
                os.fsync(folder)
            finally:
                os.close(folder)
    except OSError as error:
        raise SchemaError(f"{path}: cannot write model file: {error.strerror or error}") from error
    return path
