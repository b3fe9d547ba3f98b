"""Write the fixed data sets that lmm_reference.R and test_mixed.py read.

Run once from this folder (``python generate_lmm_data.py``); the CSVs are
checked in, so the tests never call this script or R. Values are rounded to
four decimals so that R and Python read exactly the same numbers.

- ``lmm_additive.csv``: 8 participants, four conditions, trials 1-3; a common
  trial slope and no interaction (Section V-A, the usual final model).
- ``lmm_interaction.csv``: 8 participants, three conditions, trials 1-4; the
  trial slope differs between conditions (interaction kept).
- ``lmm_singular.csv``: 6 participants whose residuals are centred within
  each participant, so the participant means agree exactly once the fixed
  effects are removed: the random-intercept variance estimate is 0 (a
  singular fit, lme4's ``isSingular`` is TRUE).
- ``lmm_unbalanced.csv``: 7 participants, four conditions, unequal numbers
  of trials per participant and condition (1-5, trial numbers with gaps
  where a trial was lost), dynamic_nolpv run by four participants only
  (P01, P02, P05, P06: three empty participant x condition cells); a
  condition-specific trial slope. Written from its own seed, so adding it
  left the other three files unchanged.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

HERE = Path(__file__).resolve().parent


def _frame(
    rng: np.random.Generator,
    n_participants: int,
    effects: dict[str, float],
    slopes: dict[str, float],
    n_trials: int,
    sd_participant: float,
    sd_residual: float,
    center_within: bool = False,
) -> pd.DataFrame:
    rows = []
    for p in range(1, n_participants + 1):
        intercept = 10.0 + sd_participant * rng.standard_normal()
        cells = [(c, t) for c in effects for t in range(1, n_trials + 1)]
        noise = sd_residual * rng.standard_normal(len(cells))
        if center_within:
            noise -= noise.mean()
        for (condition, trial), e in zip(cells, noise, strict=True):
            y = intercept + effects[condition] + slopes[condition] * trial + e
            rows.append((f"P{p:02d}", condition, trial, round(y, 4)))
    return pd.DataFrame(rows, columns=["participant", "condition", "trial", "y"])


def _unbalanced(rng: np.random.Generator) -> pd.DataFrame:
    effects = {"none": 0.0, "static": -1.5, "dynamic": -2.5, "dynamic_nolpv": -0.5}
    slopes = {"none": -0.3, "static": -0.1, "dynamic": -0.5, "dynamic_nolpv": -0.3}
    with_nolpv = {"P01", "P02", "P05", "P06"}
    rows = []
    for p in range(1, 8):
        participant = f"P{p:02d}"
        intercept = 10.0 + 1.2 * rng.standard_normal()
        for condition in effects:
            if condition == "dynamic_nolpv" and participant not in with_nolpv:
                continue
            n_trials = int(rng.integers(1, 6))
            kept = np.sort(rng.choice(np.arange(1, 7), size=n_trials, replace=False))
            for trial in kept:
                e = 0.9 * rng.standard_normal()
                y = intercept + effects[condition] + slopes[condition] * trial + e
                rows.append((participant, condition, int(trial), round(y, 4)))
    return pd.DataFrame(rows, columns=["participant", "condition", "trial", "y"])


def main() -> None:
    rng = np.random.default_rng(20240611)
    additive = _frame(
        rng,
        8,
        {"none": 0.0, "static": -3.0, "dynamic": -4.0, "dynamic_nolpv": 1.0},
        {"none": -0.6, "static": -0.6, "dynamic": -0.6, "dynamic_nolpv": -0.6},
        3,
        2.0,
        1.0,
    )
    interaction = _frame(
        rng,
        8,
        {"none": 0.0, "static": -2.0, "dynamic": -3.0},
        {"none": 0.0, "static": -1.0, "dynamic": 0.8},
        4,
        1.5,
        0.8,
    )
    singular = _frame(
        rng,
        6,
        {"none": 0.0, "static": -1.0, "dynamic": -2.0},
        {"none": 0.0, "static": 0.0, "dynamic": 0.0},
        3,
        0.0,
        1.0,
        center_within=True,
    )
    additive.to_csv(HERE / "lmm_additive.csv", index=False)
    interaction.to_csv(HERE / "lmm_interaction.csv", index=False)
    singular.to_csv(HERE / "lmm_singular.csv", index=False)
    _unbalanced(np.random.default_rng(20250302)).to_csv(HERE / "lmm_unbalanced.csv", index=False)


if __name__ == "__main__":
    main()
