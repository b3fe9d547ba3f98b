"""Dry-run both shipped studies on simulated populations, analyse them, and check the
paper's direction of effect (issue 6 acceptance; Sections IV-B and V-B).

8 participants through study 2 and 12 through study 1, as in the paper. The
sessions run two at a time (the machine has two cores). Marked slow; CI runs it.
"""
from __future__ import annotations

import multiprocessing as mp
from pathlib import Path

import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[2]
PROTOCOLS = ROOT / "protocols"


def _dry_run(job: tuple[str, str, str]) -> tuple[str, str | None]:
    protocol, participant, data_dir = job
    from studyrunner.session import RunOptions, start_session

    outcome = start_session(PROTOCOLS / protocol, participant,
                            RunOptions(data_dir=Path(data_dir), dry_run=True, display=False))
    return outcome.status, outcome.reason


@pytest.fixture(scope="module")
def study_results(tmp_path_factory):
    from analysis.pipeline import analyze

    data = tmp_path_factory.mktemp("replication_data")
    jobs = [("study2_assistance.yaml", f"S{i:02d}", str(data)) for i in range(1, 9)]
    jobs += [("study1_model_comparison.yaml", f"P{i:02d}", str(data)) for i in range(1, 13)]
    with mp.get_context("spawn").Pool(2) as pool:
        outcomes = pool.map(_dry_run, jobs)
    assert all(status == "complete" for status, _ in outcomes), outcomes
    out = tmp_path_factory.mktemp("replication_results")
    analyze(data, out, include_simulated=True, figure_formats=())  # the tables are checked, not the drawings
    return out


def _means(out: Path) -> pd.DataFrame:
    metrics = pd.read_csv(out / "tables" / "trial_metrics.csv")
    assert metrics["participant"].nunique() == 20
    return metrics


@pytest.mark.slow
@pytest.mark.long(500)
def test_study1_dynamic_models_beat_static_at_1_and_2_hz(study_results):
    metrics = _means(study_results)
    s1 = metrics[metrics["study"] == "study1_model_comparison"]
    means = s1.groupby(["trajectory", "condition"])[["nrmse", "lag_norm"]].mean()
    for trajectory in ("sine_1.0Hz", "sine_2.0Hz"):
        for static, dynamic in (("S1", "D1"), ("S2", "D2"), ("S3", "D3")):
            for metric in ("nrmse", "lag_norm"):
                assert means.loc[(trajectory, dynamic), metric] < means.loc[(trajectory, static), metric], (
                    trajectory, static, dynamic, metric)
    tests = pd.read_csv(study_results / "tables" / "study1_paired_tests.csv")
    assert len(tests) > 0
    assert set(tests["test"]) <= {"paired_t", "wilcoxon", "none"}
    tested = tests.dropna(subset=["p_unc", "p_bh"])
    assert len(tested) > 0
    assert (tested["p_bh"] >= tested["p_unc"]).all()  # Benjamini-Hochberg never lowers a p-value


@pytest.mark.slow
def test_study2_dynamic_lowers_torque_everywhere_and_beats_static_when_fast(study_results):
    metrics = _means(study_results)
    s2 = metrics[metrics["study"] == "study2_assistance"]
    torque = s2.groupby(["trajectory", "condition"])["torque_mean_abs_nm"].mean()
    for speed in (8, 40, 80, 120):
        trajectory = f"triangle_{speed}dps"
        assert torque[(trajectory, "dynamic")] < torque[(trajectory, "none")], trajectory
    for speed in (80, 120):
        trajectory = f"triangle_{speed}dps"
        assert torque[(trajectory, "dynamic")] < torque[(trajectory, "static")], trajectory
    contrasts = pd.read_csv(study_results / "tables" / "study2_contrasts.csv")
    dyn = contrasts[(contrasts["metric"] == "torque_mean_abs_nm") & (contrasts["contrast"] == "dynamic - none")]
    assert {f"triangle_{speed}dps" for speed in (8, 40, 80, 120)} <= set(dyn["trajectory"])
    assert (dyn["estimate"] < 0).all()
    assert (study_results / "report.md").is_file()
