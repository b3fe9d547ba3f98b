"""Regenerate ``tests/analysis/golden_tables/``: what ``analyze`` writes for a small fixed data set.

The golden files were first produced by the ``analysis`` package of commit
06c147dc99402f2a2425106934882d9712933c7d (the analysis before the speed work of issue 17; run as
``PYTHONPATH=<that package's parent> python tests/analysis/make_golden_tables.py``) and
``tests/analysis/test_tables_unchanged.py`` compares the current code against them, byte for byte.
Regenerated once since, for issue 12 (intended changes, checked against the earlier golden files):
new columns (df, CIs, inference, bh_family, Cohen's d_z, the trial slope's df and CI, the
reaching speed), the two normalised tables, the contrast dynamic - dynamic_nolpv, p values from
Satterthwaite t instead of Wald z, standard errors from lme4's covariance (up to 0.9 % apart on
the unbalanced cells; every estimate and every study-1 number unchanged to the last digit), the
singular-fit SD values in ``warnings`` (all below 1e-6 residual SDs, at the boundary either way),
Fig. 6b's normalised panel and Figs. 4b right and 4c; and on 2026-12-24 for ``var_participant`` of
the singular fits in ``study2_models.csv`` (lme4's 0 where statsmodels' start floor gave 1e-15-1e-19;
nothing else changed). Regenerate them ONLY when a change of results
is intended, and explain that change in the commit that regenerates them:

    python tests/analysis/make_golden_tables.py

Written into the golden folder:

- ``tables/``: every file of the results' ``tables/`` folder, as the pipeline writes it;
- ``report.md``: the report with the data folder and the software version replaced by
  ``<DATA>`` and ``<VERSION>`` (the only parts that depend on where and what is installed);
- ``figures.json``: the figure files written (sorted), the order ``AnalysisResult.figures``
  lists them in, the sha256 of every figure CSV (the numbers drawn), and per figure a
  signature of its artists (:func:`figure_signature`: texts, and sha256 digests of the data
  of every line, bar, collection and image), taken when the figure is saved.

The data set (:func:`build_golden_dataset`): study 1 with three participants at 0.1 and 1 Hz
(one with a large-pouch session), study 2 with three participants at 8 and 80 deg/s, one of them without
MVC in session.json, one aborted session, one truncated trial and one simulated session (left
out), with short trials so the comparison runs in a few seconds.
"""
from __future__ import annotations

import hashlib
import json
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
GOLDEN = HERE / "golden_tables"
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

from fixtures import build_study1, build_study2, rewrite_json  # noqa: E402

PRODUCED_BY = "06c147dc99402f2a2425106934882d9712933c7d"


def build_golden_dataset(root: Path) -> Path:
    """The small fixed data set of the golden tables (module docstring); returns ``root``."""
    build_study1(root, participants=("01", "02", "03"), large_pouch=("01",), frequencies_hz=(0.1, 1.0),
                 duration_s={0.1: 12.0, 1.0: 4.0}, calibration_s=8.0)
    folders = build_study2(root, participants=("01", "02", "03", "04"), speeds_dps=(8.0, 80.0),
                           trials_per_condition=2, tracking_s={8.0: 6.0, 80.0: 3.0}, calibration_s=8.0,
                           reaching_hold_s=0.8)
    for folder, change in ((folders[2], {"mvc_mv": None}), (folders[3], {"status": "aborted"})):
        rewrite_json(folder / "session.json", **change)  # 03: MVC from the MVC trials; 04: not analysed
    truncated = next((folders[0] / "trials").glob("*_tracking_static_80dps")) / "kin.tsv"
    truncated.write_bytes(truncated.read_bytes()[:-300])  # a crash after the file was hashed
    build_study2(root, participants=("09",), speeds_dps=(8.0,), trials_per_condition=1, calibration_s=8.0,
                 reaching_hold_s=0.8, simulated=True)  # left out: simulated
    return root


def _digest(values) -> str:
    """sha256 of an array's float64 values (NaN and -0.0 made canonical)."""
    array = np.ma.filled(np.ma.asarray(values, dtype=float), np.nan)
    array = np.where(np.isnan(array), 1.2345e300, array) + 0.0
    return hashlib.sha256(np.ascontiguousarray(array, dtype="<f8").tobytes()).hexdigest()[:16]


def _axes_signature(ax) -> dict:
    texts = [ax.get_title(), ax.get_xlabel(), ax.get_ylabel(), *[t.get_text() for t in ax.texts]]
    legend = ax.get_legend()
    return {
        "texts": texts,
        "legend": [t.get_text() for t in legend.get_texts()] if legend is not None else [],
        "lines": [[line.get_label() if not line.get_label().startswith("_") else "",
                   _digest(line.get_xydata())] for line in ax.lines],
        "patches": [_digest([p.get_x(), p.get_y(), p.get_width(), p.get_height()])
                    for p in ax.patches if hasattr(p, "get_width")],
        "collections": [[_digest(c.get_offsets()), _digest(np.concatenate(
            [p.vertices.ravel() for p in c.get_paths()] or [np.zeros(0)]))] for c in ax.collections],
        "images": [_digest(im.get_array()) for im in ax.images],
        "visible": bool(ax.axison),
    }


def figure_signature(fig) -> dict:
    """What a figure shows, independent of rendering: its texts and digests of its artists' data."""
    return {
        "texts": [t.get_text() for t in fig.texts],
        "legends": [[t.get_text() for t in legend.get_texts()] for legend in fig.legends],
        "axes": [_axes_signature(ax) for ax in fig.axes],
    }


@contextmanager
def recorded_figures() -> Iterator[dict[str, dict]]:
    """While active, every figure saved in this process records its signature by file stem (where
    ``analysis.figures`` renders it, so also when no format is rendered)."""
    from analysis import figures

    recorded: dict[str, dict] = {}
    original = figures._save_png_pdf

    def save(fig, out_dir, stem, dpi):
        recorded.setdefault(stem, figure_signature(fig))
        return original(fig, out_dir, stem, dpi)

    figures._save_png_pdf = save
    try:
        yield recorded
    finally:
        figures._save_png_pdf = original


def normalised_report(text: str, data_dir: Path) -> str:
    """``report.md`` with the data folder and the software version replaced by placeholders."""
    from analysis.report import software_version

    return text.replace(str(data_dir), "<DATA>").replace(f"exosuit-studyrunner {software_version()} ",
                                                         "exosuit-studyrunner <VERSION> ")


def run_golden_analysis(data_dir: Path, out_dir: Path, **options) -> dict:
    """Analyse ``data_dir`` into ``out_dir`` in this process; returns the content of ``figures.json``."""
    from analysis.pipeline import analyze

    with recorded_figures() as recorded:
        result = analyze(data_dir, out_dir, **options)
    figures_dir = out_dir / "figures"
    return {
        "files": sorted(p.name for p in figures_dir.iterdir()),
        "result_order": [p.relative_to(out_dir).as_posix() for p in result.figures],
        "csv_sha256": {p.name: hashlib.sha256(p.read_bytes()).hexdigest()
                       for p in sorted(figures_dir.glob("*.csv"))},
        "signatures": {stem: recorded[stem] for stem in sorted(recorded)},
    }


def main() -> int:
    import shutil
    import tempfile

    with tempfile.TemporaryDirectory(prefix="golden_tables_") as tmp:
        data_dir = build_golden_dataset(Path(tmp) / "data")
        out = Path(tmp) / "results"
        # in this process: the figures' signatures are recorded where they are saved
        figures = run_golden_analysis(data_dir, out, jobs=1)
        if GOLDEN.exists():
            shutil.rmtree(GOLDEN)
        shutil.copytree(out / "tables", GOLDEN / "tables")
        report = normalised_report((out / "report.md").read_text(encoding="utf-8"), data_dir)
        (GOLDEN / "report.md").write_text(report, encoding="utf-8")
        (GOLDEN / "figures.json").write_text(json.dumps(figures, indent=1, sort_keys=True) + "\n", encoding="utf-8")
        (GOLDEN / "README.md").write_text(
            f"Written by tests/analysis/make_golden_tables.py; the first version by commit {PRODUCED_BY}.\n"
            "Regenerate only for an intended, explained change of results (see that script's docstring).\n",
            encoding="utf-8")
    import analysis

    print(f"wrote {GOLDEN} with the analysis package in {Path(analysis.__file__).parent}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
