"""Every figure ``analyze`` writes: its file name by content, the paper figure it reproduces, one sentence.

File names say what a figure shows; the paper's figure number is in its title
(:func:`figure_title`), never in the name (Fig. 2b keeps the name the
``frequency-response`` command shares with it). Three shapes::

    <study>_<content>[_<detail>]            study figures, e.g. study2_assistance_torque_emg_change_by_speed
    <content>_<study>_sub-<id>_<session>    one per session: calibration (Fig. 4b), quality
    fig2b_effort_response                   the design study (controller.design_study.FILE_STEM)

:func:`figure_sentence` turns a stem back into the sentence ``report.md`` prints beside the link.
"""
from __future__ import annotations

__all__ = [
    "FigureKind",
    "FIGURE_KINDS",
    "PER_SESSION_KINDS",
    "figure_kind",
    "figure_title",
    "figure_sentence",
    "study_stem",
    "session_stem",
]

from dataclasses import dataclass


@dataclass(frozen=True)
class FigureKind:
    """One kind of figure: the content part of its file name, the paper figure, what it shows."""

    content: str
    paper: str
    """``Fig. 7``, ``Fig. 8b-c``, ... or a section (``Section V-A``) when the paper has no such figure."""
    sentence: str
    """What the figure shows; ``{detail}`` is the stem's part after the content (a speed, a session)."""
    per_session: bool = False


FIGURE_KINDS: tuple[FigureKind, ...] = (
    FigureKind("effort_response", "Fig. 2b",
               "Frequency-domain design study of the static and dynamic controllers, Eq. 10 (Fig. 2b)."),
    FigureKind("chirp_transfer_function", "Fig. 4b right",
               "Empirical transfer function of the calibration chirp from the static map's output v to theta "
               "(Welch cross-spectral estimate, with coherence) beside the fitted P(z) of D3, per pouch, "
               "{detail} (Fig. 4b right)."),
    FigureKind("inverse_filter_bode", "Fig. 4c",
               "Bode plots of the inverse filter: F(z)P(z) and F(z) of D3 per pouch against the reference "
               "model M(z) of Eq. 17, {detail} (Fig. 4c)."),
    FigureKind("nrmse_lag_by_model", "Fig. 5a",
               "NRMSE and normalised lag per model and frequency: mean +- SD bars, each participant's value "
               "joined across the static/dynamic pair, pairs' tests marked (Fig. 5a)."),
    FigureKind("nrmse_lag_by_pouch", "Fig. 5b",
               "Models S3 and D3 on the small and the large pouch, each participant's S3 and D3 joined (Fig. 5b)."),
    FigureKind("acceleration_by_condition", "Fig. 6b",
               "Mean absolute acceleration per condition at 8 deg/s, each participant joined across conditions, "
               "marks vs no control and between controllers (Fig. 6b)."),
    FigureKind("example_tracking", "Fig. 7 example",
               "A representative participant at {detail}: position, reference, pressure, torque and EMG envelopes "
               "(Fig. 7 example)."),
    FigureKind("torque_emg_change_by_speed", "Fig. 7",
               "Change of interaction torque and per-muscle activation vs no control per speed: model estimate "
               "+- SE bars, each participant's own change joined across conditions (Fig. 7)."),
    FigureKind("example_reaching", "Fig. 8a",
               "A representative target-reaching trial with the dynamic controller (Fig. 8a)."),
    FigureKind("reaching_change_and_finish_time", "Fig. 8b-c",
               "Target reaching: change of torque and activation vs no control, and finish time, with each "
               "participant's value (Fig. 8b-c)."),
    FigureKind("torque_kinematics_by_trial", "Section V-A",
               "Interaction torque, tracking RMSE, acceleration and finish time against trial number per condition "
               "and trajectory (the mixed models' trial term, Section V-A)."),
    FigureKind("emg_by_trial", "Section V-A",
               "Per-muscle activation against trial number per condition and trajectory (the mixed models' trial "
               "term, Section V-A)."),
    FigureKind("calibration", "Fig. 4b", "Calibration loops (u vs theta) of {detail} (Fig. 4b).", per_session=True),
    FigureKind("quality", "session quality",
               "Recording quality of {detail}: loop lateness and overruns, EMG spectrum per channel with the "
               "power-line frequency, pressure command vs measured.", per_session=True),
)
"""Every figure kind, looked up by content name in :func:`figure_kind`."""

PER_SESSION_KINDS: tuple[str, ...] = tuple(k.content for k in FIGURE_KINDS if k.per_session)
"""Contents of the figures drawn once per session (their stems start with the content)."""

_BY_CONTENT = {kind.content: kind for kind in FIGURE_KINDS}
_DESIGN_STEM = "fig2b_effort_response"


def study_stem(study: str, content: str, detail: str | None = None) -> str:
    """``<study>_<content>[_<detail>]``; ``content`` must be a study figure's in :data:`FIGURE_KINDS`."""
    kind = _BY_CONTENT[content]
    if kind.per_session:
        raise ValueError(f"{content} is drawn per session: use session_stem")
    return f"{study}_{content}" + (f"_{detail}" if detail else "")


def session_stem(content: str, study: str, participant_id: str, session_id: str) -> str:
    """``<content>_<study>_sub-<id>_<session>`` for a per-session kind."""
    if not _BY_CONTENT[content].per_session:
        raise ValueError(f"{content} is a study figure: use study_stem")
    return f"{content}_{study}_sub-{participant_id}_{session_id}"


def figure_title(content: str, text: str) -> str:
    """``"<paper figure>: <text>"``: the paper figure number leads every title."""
    return f"{_BY_CONTENT[content].paper}: {text}"


def figure_kind(stem: str) -> tuple[FigureKind, str] | None:
    """The kind of the figure ``stem`` and its detail (the part after the content), or None."""
    if stem == _DESIGN_STEM:
        return _BY_CONTENT["effort_response"], ""
    for kind in FIGURE_KINDS:
        if kind.per_session:
            if stem.startswith(f"{kind.content}_") and "_sub-" in stem:
                return kind, "sub-" + stem.split("_sub-", 1)[1].replace("_", ", ")
            continue
        _, found, rest = stem.rpartition(f"_{kind.content}")
        if found and (not rest or rest.startswith("_")):
            return kind, rest[1:]
    return None


def figure_sentence(stem: str) -> str:
    """One sentence saying what the figure ``stem`` shows (``Figure.`` for an unknown stem)."""
    found = figure_kind(stem)
    if found is None:
        return "Figure."
    kind, detail = found
    if kind.content == "example_tracking":
        detail = detail.rsplit("_", 1)[-1]
    return kind.sentence.format(detail=detail)
