"""Dry runs of ``protocols/demo.yaml`` recording EMG from an LSL stream the test publishes (issue 10).

``emg.driver: lsl`` with ``RunOptions.dry_run_emg = "protocol"`` opens an inlet on the
test's EMG outlet (``tests/lsl/lsl_loopback.EMGTestOutlet``, fed at 1037 Hz by a thread)
beside the simulated rig, on the wall clock. The recording must look like the simulated
source's: the same ``emg.tsv`` columns, each trial's rows within one loop tick's worth of
samples of its duration, the device values exact, the sample times from the LSL stamps
(``trial.json`` ``emg_clock`` gives the rule, and re-deriving ``t`` from it gives the file's
``t``). The whole demo is ``-m slow``.
"""
from __future__ import annotations

import json
import math
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "studyrunner"))
from demo_sessions import demo_protocol, emg_tables, options  # noqa: E402
from lsl_loopback import EMGTestOutlet, emg_value  # noqa: E402

from data_schema.channels import MUSCLES  # noqa: E402
from data_schema.layout import SIDECAR_FILE  # noqa: E402
from hardware.lsl_inlet import lsl_to_local_s  # noqa: E402
from studyrunner.emgsync import strictly_increasing  # noqa: E402
from studyrunner.session import start_session  # noqa: E402

RATE_HZ, LOOP_HZ = 1037.0, 100.0
BLOCK = math.ceil(RATE_HZ / LOOP_HZ)  # the samples one tick reads


class FedOutlet:
    """The test's EMG outlet, fed at 1037 Hz of wall-clock time by a thread until the test ends."""

    def __init__(self):
        self.outlet = EMGTestOutlet(list(MUSCLES), RATE_HZ, name="DryRunEMG")
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._feed, daemon=True)

    def _feed(self) -> None:
        """Push every sample as it falls due on the wall clock (a device's pace), 5 ms at a time."""
        start = time.monotonic()
        while not self._stop.wait(0.005):
            due = int((time.monotonic() - start) * RATE_HZ)
            self.outlet.push(due - self.outlet.sent)

    def __enter__(self) -> FedOutlet:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.outlet.close()

    def emg_section(self) -> dict:
        return {"driver": "lsl", "options": {"source_id": self.outlet.source_id, "resolve_timeout_s": 10}}


def _record(tmp_path: Path, *, short: bool):
    simulated = start_session(demo_protocol(tmp_path, {}, short=short, name="sim"), "P01",
                              options(tmp_path / "sim", "simulated"))
    with FedOutlet() as fed:
        lsl = start_session(demo_protocol(tmp_path, fed.emg_section(), short=short, name="lsl"), "P01",
                            options(tmp_path / "lsl", "protocol"))
    return simulated, lsl


def _check_like_simulated(simulated, lsl) -> None:
    assert simulated.status == "complete"
    assert lsl.status == "complete", lsl.reason
    sim_tables, lsl_tables = emg_tables(simulated.path), emg_tables(lsl.path)
    assert sorted(lsl_tables) == sorted(sim_tables)
    for name, (emg, kin) in lsl_tables.items():
        assert list(emg.columns) == list(sim_tables[name][0].columns)
        last_tick_s = float(kin["t"].iloc[-1])  # a late last tick (a loaded machine) moves the end with it
        inside = emg[emg["t"] >= 0]  # from the first tick on (an inlet also gets what came just before it)
        assert abs(len(inside) - (last_tick_s * RATE_HZ + 1)) <= BLOCK, name  # up to the last tick
        assert emg["t"].is_monotonic_increasing
        index = emg["sample_index"].to_numpy()
        np.testing.assert_array_equal(np.diff(index), 1)  # no sample lost inside a trial
        # the outlet's value of each sample is a function of its own index on the sender's side
        sent = np.rint((emg["FCU"].to_numpy() - 0) / 0.001).astype(int) % 100_000
        np.testing.assert_array_equal(np.diff(sent) % 100_000, 1)
        np.testing.assert_allclose(emg["FCR"] - emg["FCU"], 1.0, atol=1e-4)  # channel c carries + c


def _check_times_rederive(session: Path) -> None:
    for folder in sorted((session / "trials").iterdir()):
        sidecar = json.loads((folder / SIDECAR_FILE).read_text())
        if not sidecar["samples_emg"]:
            continue
        clock = sidecar["emg_clock"]
        assert clock["kind"] == "lsl"
        emg = emg_tables(session)[folder.name.split("_", 1)[1]][0]
        t = lsl_to_local_s(emg["source_time_s"].to_numpy(), np.array(clock["clock_offsets"]).reshape(-1, 2)) \
            + clock["loop_minus_lsl_local_s"]
        strictly_increasing(t, -np.inf, 0.1 / RATE_HZ)  # as the recorder does (the rule says so)
        # online each block used the clock offsets known when it was read; offline all of them are
        # known, so the two agree to the offsets' change over a trial (tens of microseconds here)
        np.testing.assert_allclose(t, emg["t"].to_numpy(), rtol=0, atol=1e-4)


@pytest.mark.slow  # several seconds of wall-clock time: CI runs it (-m slow)
@pytest.mark.paced  # a stalled tick fails the calibration: beside other paced tests only (.ci/run)
def test_short_demo_with_an_lsl_emg_stream_records_like_the_simulated_source(tmp_path):
    simulated, lsl = _record(tmp_path, short=True)
    _check_like_simulated(simulated, lsl)
    _check_times_rederive(lsl.path)


@pytest.mark.slow
@pytest.mark.paced  # a stalled tick fails the calibration: beside other paced tests only (.ci/run)
def test_whole_demo_with_an_lsl_emg_stream_records_like_the_simulated_source(tmp_path, tolerate_loop_stalls):
    simulated, lsl = _record(tmp_path, short=False)
    _check_like_simulated(simulated, lsl)


def test_emg_value_helper_is_what_the_check_assumes():
    np.testing.assert_allclose(emg_value(np.array([5, 6]), 1), [1.005, 1.006])
