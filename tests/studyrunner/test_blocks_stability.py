"""BlockContext's record of the law (studyrunner/blocks.py): the S3 inverse and the one stability check.

The runner's check before an assisted trial must be the check ``IdentificationResult.stability``
gives (controller.stability.law_stability: the law's own condition, lambda from the law's own
model), whatever the fit figures are. The models here are stand-ins carrying only ``fit``.
"""
from __future__ import annotations

from types import SimpleNamespace

import pytest

from controller.identify import IdentificationResult
from controller.stability import law_stability
from data_schema.protocol_io import parse_protocol_text
from studyrunner.blocks import BlockContext
from studyrunner.errors import TrialAborted

PROTOCOL = """\
study_id: t
version: "1"
controller: {alpha: 0.3, s3_inverse: swap}
blocks:
  - {id: r, kind: rest, duration_s: 5}
"""


class _Store:
    def __init__(self):
        self.manifest = SimpleNamespace(models_sha256="ab" * 32, models_file=None)
        self.events: list[tuple[str, str]] = []

    def log_event(self, kind: str, text: str, **_fields) -> None:
        self.events.append((kind, text))


class _Observer:
    def __init__(self, answer: bool):
        self.answer, self.messages, self.prompts = answer, [], []

    def message(self, text: str) -> None:
        self.messages.append(text)

    def confirm(self, prompt: str) -> bool:
        self.prompts.append(prompt)
        return self.answer


def _context(s3_loops_nrmse, d3_nrmse, *, simulated=True, answer=False):
    store, observer = _Store(), _Observer(answer)
    ctx = BlockContext(store, parse_protocol_text(PROTOCOL), observer, simulated=simulated)
    ctx.models = {"S3": SimpleNamespace(fit={"nrmse": 0.5, "loops_nrmse": s3_loops_nrmse}),
                  "D3": SimpleNamespace(fit={"nrmse": d3_nrmse, "loops_nrmse": 0.5})}
    return ctx, store, observer


@pytest.mark.parametrize("law", ["static", "dynamic", "dynamic_nolpv"])
@pytest.mark.parametrize(("s3_loops", "d3_chirp"), [(0.05, 0.1), (0.05, 0.6), (0.9, 0.9)])
def test_runner_and_identification_result_give_the_same_report(law, s3_loops, d3_chirp):
    ctx, _, _ = _context(s3_loops, d3_chirp)
    expected = law_stability(law, 0.3, ctx.models)
    as_identified = IdentificationResult(models=ctx.models, dt_s=0.01, u_range_kpa=(-40.0, 60.0), trace=None)
    assert as_identified.stability(0.3, law) == expected
    assert ctx.stability(law) == expected.to_dict()


def test_static_law_is_not_judged_by_eq8():
    """lambda + alpha < 1 (Eq. 8 would say unstable), yet the static law's own condition holds."""
    ctx, store, observer = _context(0.8, 0.1)
    report = ctx.stability("static")
    assert report["lam"] + report["alpha"] < 1 and report["stable"] is True
    assert store.events == [] and observer.messages == []


def test_not_shown_stable_warns_and_needs_the_operator():
    ctx, store, observer = _context(0.05, 0.6)  # D3: lambda 0.4, alpha 0.3
    report = ctx.stability("dynamic")  # a dry run goes on and logs it
    assert report["stable"] is False and report["model"] == "D3"
    assert store.events == [("stability_warning", report["message"])]
    assert observer.messages == [f"WARNING: {report['message']}"]
    live, _, live_observer = _context(0.05, 0.6, simulated=False, answer=False)
    with pytest.raises(TrialAborted, match="operator declined assistance"):
        live.stability("dynamic_nolpv")
    assert len(live_observer.prompts) == 1


def test_no_usable_fit_error_is_recorded_as_not_shown():
    ctx, store, _ = _context(0.05, float("nan"))
    report = ctx.stability("dynamic")
    assert report["stable"] is None and report["model"] == "D3" and report["law"] == "dynamic"
    assert report["message"] == "D3 has no usable fit error (nrmse=nan); stability not shown"
    assert store.events[0][0] == "stability_warning"


def test_controller_info_records_the_s3_inverse_for_every_law():
    ctx, _, _ = _context(0.05, 0.1)
    for law in ("none", "static", "dynamic", "S3", "D3"):
        info = ctx.controller_info(law)
        assert info["s3_inverse"] == "swap" and info["law"] == law
        assert ("stability" in info) == (law in ("static", "dynamic"))
