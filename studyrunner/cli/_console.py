"""The operator console: plan, trial i of N, condition, time left, live values, overruns, progress."""
from __future__ import annotations

import sys

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

from studyrunner.observer import LiveStatus, RunObserver


class OperatorConsole(RunObserver):
    """Rich console on stderr/stdout; prompts on stdin unless ``assume_yes``."""

    def __init__(self, *, assume_yes: bool, quiet: bool = False):
        self.assume_yes = assume_yes
        self.quiet = quiet
        self.out = Console(highlight=False)
        self.err = Console(stderr=True, highlight=False)
        self._progress: Progress | None = None
        self._session_task = None
        if self.out.is_terminal and not quiet:
            self._progress = Progress(
                TextColumn("{task.description}"), BarColumn(), TextColumn("{task.percentage:>3.0f}%"),
                TimeRemainingColumn(), console=self.out, transient=True,
                auto_refresh=False,  # no refresh thread competing with the loop for the GIL
            )
            self._progress.start()
            self._session_task = self._progress.add_task("session", total=1.0)

    def close(self) -> None:
        if self._progress is not None:
            self._progress.stop()
            self._progress = None

    def message(self, text: str) -> None:
        if not self.quiet:
            self.out.print(text)

    def instruction(self, text: str) -> None:
        if not self.quiet:
            self.out.print(f"[bold]INSTRUCTION:[/bold] {text}")

    def confirm(self, prompt: str) -> bool:
        if self.assume_yes:
            return True
        if not sys.stdin or not sys.stdin.isatty():
            self.err.print(f"{prompt} -> no terminal to answer on; use --yes to answer yes")
            return False
        if self._progress is not None:
            self._progress.stop()
        answer = self.out.input(f"{prompt} [y/N] ").strip().lower()
        if self._progress is not None:
            self._progress.start()
        return answer in ("y", "yes")

    def trial_started(self, index: int, n_trials: int, label: str, planned_s: float) -> None:
        if not self.quiet:
            self.out.print(f"trial {index}/{n_trials}  {label}  ({planned_s:.0f} s planned)")

    def live(self, s: LiveStatus) -> None:
        if self._progress is None:
            return
        left = max(0.0, s.planned_s - s.t_s)
        desc = (f"{s.trial_index}/{s.n_trials} {s.block_id} {s.condition or ''} {s.parameter or ''} "
                f"{left:4.0f}s left | angle {s.theta_deg:6.1f} target {s.target_deg:6.1f} deg | "
                f"torque {s.torque_nm:5.2f} Nm | p {s.p_flex_kpa:5.1f}/{s.p_ext_kpa:5.1f} kPa | overruns {s.overruns}")
        fraction = s.session_done_s / s.session_total_s if s.session_total_s else 0.0
        self._progress.update(self._session_task, completed=min(fraction, 1.0), description=desc)
        self._progress.refresh()  # drawn right after a tick, a few times a second, never near a deadline

    def trial_finished(self, index: int, status: str, reason: str | None) -> None:
        if status != "complete":
            self.err.print(f"trial {index} {status}: {reason}")

    def done(self, text: str) -> None:
        self.close()
        self.out.print(text, soft_wrap=True, markup=False)

    def error(self, text: str) -> None:
        """Never wrapped or marked up: paths and the resume command must copy-paste intact."""
        self.close()
        self.err.print(text, soft_wrap=True, markup=False)
