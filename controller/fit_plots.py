"""Plots of an identification (Fig. 4b style): loops with the static maps, chirp measured vs predicted.

Drawn on matplotlib ``Figure`` objects with the Agg canvas, so no global
backend is touched and no window opens. Called by
:meth:`controller.identify.IdentificationResult.plot`.
"""
from __future__ import annotations

__all__ = ["plot_loops_fit", "plot_chirp_fit", "write_fit_plots"]

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

if TYPE_CHECKING:
    from .identify import FitTrace

_STATIC_STYLES = {"S1": ":", "S2": "--", "S3": "-"}


def plot_loops_fit(trace: FitTrace, ax: Any) -> Any:
    """Measured loops (u, theta) and each static map's reconstruction (Section III-B-1)."""
    for k, (u, theta) in enumerate(zip(trace.loop_u_kpa, trace.loop_theta_deg, strict=True)):
        ax.plot(u, theta, ".", ms=1.5, color="0.6", label="measured" if k == 0 else None)
    for name, preds in trace.loop_pred_deg.items():
        u_all = np.concatenate(trace.loop_u_kpa)
        ax.plot(u_all, np.concatenate(preds), _STATIC_STYLES.get(name, "-"), lw=1.0, label=name)
    ax.set_xlabel("u (kPa, >0 flexor)")
    ax.set_ylabel("theta (deg)")
    ax.set_title("Calibration loops and static maps")
    ax.legend(loc="best", fontsize="small")
    return ax


def plot_chirp_fit(trace: FitTrace, ax: Any, models: tuple[str, ...] = ("S3", "D1", "D2", "D3")) -> Any:
    """Chirp: measured angle and the models' output-error predictions (Eq. 13)."""
    t = trace.chirp_t_s
    for name in models:
        if name in trace.chirp_pred_deg:
            ax.plot(t, trace.chirp_pred_deg[name], lw=0.8, label=name)
    ax.plot(t, trace.chirp_theta_deg, color="k", lw=0.6, alpha=0.7, zorder=5, label="measured")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("theta (deg)")
    ax.set_title("Chirp: measured vs predicted")
    ax.legend(loc="upper left", fontsize="small", ncol=3)
    return ax


def _save(fig: Figure, path: Path) -> Path:
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=120)
    return path


def write_fit_plots(trace: FitTrace, out_dir: Path) -> list[Path]:
    """Write ``fit_loops.png`` and ``fit_chirp.png`` into ``out_dir``; returns their paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    fig = Figure(figsize=(6.0, 4.5), layout="constrained")
    plot_loops_fit(trace, fig.add_subplot())
    loops_png = _save(fig, out_dir / "fit_loops.png")

    fig = Figure(figsize=(10.0, 6.0), layout="constrained")
    ax_full, ax_zoom = fig.subplots(2, 1)
    plot_chirp_fit(trace, ax_full)
    plot_chirp_fit(trace, ax_zoom)
    t = trace.chirp_t_s
    if t.size:
        ax_zoom.set_xlim(t[0] + 0.8 * (t[-1] - t[0]), t[-1])
        ax_zoom.set_title("Chirp, last 20 % (fastest part)")
    chirp_png = _save(fig, out_dir / "fit_chirp.png")
    return [loops_png, chirp_png]
