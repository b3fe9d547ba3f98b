"""The static maps S1-S3 together: their table by type name and their combined fit (Sections III-B-1, IV-A).

:data:`STATIC_MAPS` lists the three map types a model file may hold (the
``"type"`` of each map's ``to_dict``); :func:`static_map_from_dict` reads any of
them back. :func:`fit_static_maps` fits all three on one set of calibration
loops (the last few fits remembered by the loops' content, so identifying the same
recording again skips the splines' GCV); :func:`loop_smoothing` gives the smoothing
parameters that fit chose, for the joint refinement's refits (:mod:`controller.refine`).
Kept apart from :mod:`controller.static_maps` (the base class, S1 and S2) and
:mod:`controller.preisach` (S3), which both stand on their own.
"""
from __future__ import annotations

import hashlib
import threading
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .calibration_loops import preprocess_loops
from .errors import ModelError
from .preisach import PreisachMap, preisach_from_branches
from .static_maps import (
    LinearSpringMap,
    PolynomialMap,
    StaticMap,
    fit_linear_spring,
    fit_polynomial,
)

__all__ = ["STATIC_MAPS", "static_map_from_dict", "fit_static_maps", "fit_static_map", "loop_smoothing"]

_MEMORY = 8
"""How many loop sets :func:`fit_static_maps` remembers (their maps, and their smoothing for :func:`loop_smoothing`)."""
_smoothing_memo: OrderedDict[str, list[tuple[float, float]]] = OrderedDict()
_maps_memo: OrderedDict[str, dict[str, StaticMap]] = OrderedDict()
_memo_lock = threading.Lock()  # identification may run off the main thread

STATIC_MAPS: dict[str, type[StaticMap]] = {
    LinearSpringMap.name: LinearSpringMap,  # S1
    PolynomialMap.name: PolynomialMap,  # S2
    PreisachMap.name: PreisachMap,  # S3
}
"""Every static map type by the ``"type"`` its ``to_dict`` writes."""


def static_map_from_dict(d: Mapping[str, Any]) -> StaticMap:
    """Rebuild any static map from its ``to_dict`` (dispatch on ``d["type"]`` through :data:`STATIC_MAPS`, exact)."""
    if not isinstance(d, Mapping) or "type" not in d:
        raise ModelError("static map: payload must be a mapping with a 'type'")
    cls = STATIC_MAPS.get(d["type"])
    if cls is None:
        raise ModelError(f"static map: unknown type {d['type']!r} (known: {sorted(STATIC_MAPS)})")
    return cls.from_dict(d)


def _digest(loops: Sequence[tuple[Any, Any]]) -> str:
    h = hashlib.sha1()
    for u, y in loops:
        for a in (u, y):
            arr = np.ascontiguousarray(a, dtype=float)
            h.update(str(arr.shape).encode())
            h.update(arr.tobytes())
    return h.hexdigest()


def _keep(memo: OrderedDict[str, Any], key: str, value: Any) -> None:
    with _memo_lock:
        memo[key] = value
        memo.move_to_end(key)
        while len(memo) > _MEMORY:
            memo.popitem(last=False)


def _recall(memo: OrderedDict[str, Any], key: str | None) -> Any:
    if key is None:
        return None
    with _memo_lock:
        found = memo.get(key)
        if found is not None:
            memo.move_to_end(key)
        return found


def _remember(loops: Sequence[tuple[Any, Any]], branches: Sequence[Any]) -> None:
    _keep(_smoothing_memo, _digest(loops), [b.smoothing for b in branches])


def loop_smoothing(loops: Sequence[tuple[Any, Any]]) -> list[tuple[float, float]]:
    """Per loop, the (loading, unloading) smoothing-spline parameters the GCV of the loop processing
    (Section III-B-1, :func:`controller.calibration_loops.preprocess_loops`) chooses for ``loops``.

    Remembered from the last :func:`fit_static_maps` calls on the same data (so the joint
    refinement can refit the map on the deconvolved loops without tuning the splines again);
    computed when not remembered.
    """
    found = _recall(_smoothing_memo, _digest(loops) if _is_pairs(loops) else None)
    if found is not None:
        return list(found)
    branches = preprocess_loops(loops)
    _remember(loops, branches)
    return [b.smoothing for b in branches]


def fit_static_map(name: str, loops: Sequence[tuple[Any, Any]], like: StaticMap | None = None,
                   smoothing: Sequence[tuple[float, float]] | None = None) -> StaticMap:
    """One of S1-S3 (``name``) from the loops, exactly as :func:`fit_static_maps` fits it.

    Used by the joint refinement (:mod:`controller.refine`), which refits the map on the loops'
    output with the dynamics removed. ``like``: an S3 map whose ``inverse_method`` the new one
    keeps. ``smoothing``: the loop processing's spline parameters per loop (e.g.
    :func:`loop_smoothing` of the measured loops); default: chosen by GCV.
    """
    branches = preprocess_loops(loops, smoothing=smoothing)
    if name == "S3":
        if isinstance(like, PreisachMap):
            return preisach_from_branches(branches, inverse_method=like.inverse_method)
        return preisach_from_branches(branches)
    major = branches[0]
    u = np.r_[major.u_kpa, major.u_kpa]
    theta = np.r_[major.theta_loading_deg, major.theta_unloading_deg]
    if name == "S1":
        return fit_linear_spring(u, theta, segment=major.name)
    if name == "S2":
        return fit_polynomial(u, theta, segment=major.name)
    raise ModelError(f"fit_static_map: name must be S1, S2 or S3, got {name!r}")


def fit_static_maps(loops: Sequence[tuple[Any, Any]]) -> dict[str, StaticMap]:
    """S1, S2 and S3 from the concentric calibration loops (Sections III-B-1, IV-A).

    ``loops``: ``[(u_kpa, theta_deg), ...]``, loop1 (major) first, each one full
    cycle. The loops are pre-processed once (:func:`controller.calibration_loops.preprocess_loops`);
    S1 and S2 are fitted on the major loop's processed branches, S3 on all loops.
    Returns ``{"S1": ..., "S2": ..., "S3": ...}``, each with a fresh memory. The fit is a pure
    function of the loops and costs most of a second (the splines' GCV), so the last
    :data:`_MEMORY` fits are remembered by the loops' content and a repeated call returns
    exact copies (``StaticMap.copy``) of the remembered maps.
    """
    key = _digest(loops) if _is_pairs(loops) else None
    known = _recall(_maps_memo, key)
    if known is not None:
        return {name: static.copy() for name, static in known.items()}
    branches = preprocess_loops(loops)
    major = branches[0]
    u = np.r_[major.u_kpa, major.u_kpa]
    theta = np.r_[major.theta_loading_deg, major.theta_unloading_deg]
    maps = {
        "S1": fit_linear_spring(u, theta, segment=major.name),
        "S2": fit_polynomial(u, theta, segment=major.name),
        "S3": preisach_from_branches(branches),
    }
    if key is not None:
        _keep(_smoothing_memo, key, [b.smoothing for b in branches])
        _keep(_maps_memo, key, {name: static.copy() for name, static in maps.items()})
    return maps


def _is_pairs(loops: Any) -> bool:
    """Loops that :func:`_digest` can key (validation itself is left to the loop processing)."""
    if isinstance(loops, (str, bytes)) or not isinstance(loops, Sequence):
        return False
    try:
        return all(np.asarray(u, dtype=float).ndim == 1 and np.asarray(y, dtype=float).ndim == 1
                   for u, y in loops)
    except (TypeError, ValueError):
        return False
