"""The simulated streams of a fixed-seed dry run are what they were before issue 17's speed-ups.

``golden/sim_streams.json`` was written by ``make_sim_golden.py`` from the code before the
simulator and the runner's tick were made faster; the same run now must give every
``kin.tsv`` and ``emg.tsv`` of every trial (calibration, MVC, feed-forward, the four assisted
conditions, reaching) with the same rows and the same values, up to floating-point reordering
(the values are read back from the files, so reordering can at most flip a last printed digit:
1e-8 of a value, summed over the rows; a real change of the simulation moves them far more).
"""
from __future__ import annotations

import json

import numpy as np
import pytest
from sim_fingerprint import GOLDEN, fingerprint, run_fixed_seed

STATS = ("rows", "sum", "sum of squares", "index-weighted sum", "min", "max", "first", "last")


@pytest.fixture(scope="module")
def streams(tmp_path_factory):
    return fingerprint(run_fixed_seed(tmp_path_factory.mktemp("fingerprint")))


def test_the_same_trials_and_columns_are_written(streams):
    golden = json.loads(GOLDEN.read_text())["streams"]
    assert {key: sorted(cols) for key, cols in streams.items()} == {key: sorted(cols) for key, cols in golden.items()}


def test_every_stream_has_the_values_it_had(streams):
    golden = json.loads(GOLDEN.read_text())["streams"]
    for key, columns in golden.items():
        for name, expected in columns.items():
            got = streams[key][name]
            n, max_abs = expected[0], max(abs(expected[4]), abs(expected[5]))
            max_abs = 0.0 if max_abs != max_abs else max_abs  # an all-NaN column (the NaN filters): NaN == NaN
            # a last printed digit may flip under reordering: 1e-8 of a value, n of them in a sum
            atol = {"sum": n, "sum of squares": n * max_abs, "index-weighted sum": n}
            for stat, g, e in zip(STATS, got, expected, strict=True):
                np.testing.assert_allclose(g, e, rtol=1e-8, atol=1e-8 * max_abs * atol.get(stat, 1.0),
                                           err_msg=f"{key} {name} {stat}")
