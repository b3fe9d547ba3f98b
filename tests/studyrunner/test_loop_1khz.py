"""A 1 kHz loop (issue 17): dry-run sessions at rig.loop_rate_hz 1000, and the real clock fitted to it.

The session tests check the files against counts computed here: one kin.tsv row per
millisecond (t = k * 1 ms on virtual time), the EMG rows of 1037 Hz over the trial's
ticks, trial.json's rates. The clock tests check logic only (what RealClock spins and
which busy window it marks), never wall-clock thresholds, except the one marked slow.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from data_schema.session import SessionManifest, TrialSidecar
from studyrunner.clock import LOOP_BUSY, RealClock
from studyrunner.loop import run_fixed_rate
from studyrunner.session import RunOptions, start_session
from studyrunner.storage.streams import StreamWriter

RATE_HZ = 1000.0
EMG_HZ = 1037.0


def _session(tmp_path: Path, blocks: list[dict], participant: str = "K01") -> Path:
    doc = {"study_id": "khz", "version": "1", "rig": {"springs": True, "loop_rate_hz": RATE_HZ},
           "emg": {"rate_hz": EMG_HZ}, "blocks": blocks}
    path = tmp_path / "khz.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    outcome = start_session(path, participant, RunOptions(data_dir=tmp_path / "data", dry_run=True, display=False))
    assert outcome.status == "complete", outcome.reason
    return outcome.path


def _trials(session: Path) -> list[tuple[Path, TrialSidecar]]:
    manifest = SessionManifest.model_validate_json((session / "session.json").read_text())
    return [(session / rec.folder, TrialSidecar.model_validate_json((session / rec.folder / "trial.json").read_text()))
            for rec in manifest.trials]


def _check_rates(folder: Path, sidecar: TrialSidecar) -> pd.DataFrame:
    """kin.tsv at 1 kHz on the deadlines, emg.tsv at 1037 Hz up to the last tick; returns kin."""
    assert sidecar.loop_rate_hz == RATE_HZ
    assert sidecar.emg_rate_hz == EMG_HZ
    kin = pd.read_csv(folder / "kin.tsv", sep="\t")
    n = int(round(sidecar.trial.planned_duration_s * RATE_HZ))
    assert len(kin) == sidecar.samples_kin == n
    np.testing.assert_allclose(kin["t"], np.arange(n) / RATE_HZ, atol=1e-6)  # written with %.6f
    assert (np.diff(kin["seq"]) == 1).all()  # one rig read per tick
    assert sidecar.duration_s == pytest.approx(n / RATE_HZ, abs=1e-9)
    emg = pd.read_csv(folder / "emg.tsv", sep="\t")
    assert len(emg) == sidecar.samples_emg
    last_tick_s = (n - 1) / RATE_HZ
    assert len(emg) == math.floor(last_tick_s * EMG_HZ) + 1  # samples 0..i taken by the last tick, i / 1037 <= it
    assert np.all(np.diff(emg["t"]) > 0)
    assert emg["t"].iloc[-1] <= last_tick_s + 0.5 / EMG_HZ
    return kin


def test_a_1khz_dry_run_records_1000_kin_rows_a_second_and_the_emg_beside_them(tmp_path):
    session = _session(tmp_path, [
        {"id": "settle", "kind": "rest", "duration_s": 2},
        {"id": "mvc", "kind": "mvc", "directions": ["flexion"], "repetitions": 1, "duration_s": 2, "rest_s": 1},
    ])
    trials = _trials(session)
    assert [sidecar.status for _, sidecar in trials] == ["complete", "complete"]
    for folder, sidecar in trials:
        kin = _check_rates(folder, sidecar)
        assert kin["overrun"].sum() == 0  # virtual time never overruns
        assert sidecar.loop_timing.ticks == len(kin)
    manifest = json.loads((session / "session.json").read_text())
    assert manifest["rig"]["loop_rate_hz"] == RATE_HZ
    assert manifest["mvc_mv"]["FCU"] > 0


@pytest.mark.slow
def test_a_1khz_session_identifies_at_1ms_and_runs_the_dynamic_law(tmp_path):
    session = _session(tmp_path, [
        {"id": "range", "kind": "pressure_range", "ceiling_kpa": 150, "ramp_rate_kpa_s": 50},
        {"id": "cal", "kind": "calibration", "loop_period_s": 8, "chirp_duration_s": 30},
        {"id": "track", "kind": "assisted_tracking", "amplitude_deg": 20,
         "speeds": [{"speed_dps": 40, "duration_s": 4}], "conditions": ["dynamic"], "trials_per_condition": 1},
    ])
    manifest = SessionManifest.model_validate_json((session / "session.json").read_text())
    models = json.loads((session / manifest.models_file).read_text())
    assert models["dt_s"] == 1.0 / RATE_HZ
    assert models["models"]["D3"]["lti"]["dt"] == 1.0 / RATE_HZ
    folder, sidecar = _trials(session)[-1]
    assert sidecar.trial.condition == "dynamic"
    kin = _check_rates(folder, sidecar)
    assert np.isfinite(kin[["u_kpa", "inv_out", "filt_out", "rho"]].to_numpy()).all()
    assert kin["u_kpa"].abs().max() > 1.0  # the law assisted
    # H(z, rho) ran with the pole designed for 1 ms: each recorded output from the one before it
    # (Eq. 19 with p = 0.83 (1 - rho) replaced by 10 p / (1 - p + 10 p), controller/lpv.py)
    p = 0.83 * (1.0 - kin["rho"].to_numpy()[1:])
    g = 10.0 * p / (1.0 - p + 10.0 * p)
    filt, inv = kin["filt_out"].to_numpy(), kin["inv_out"].to_numpy()
    np.testing.assert_allclose(filt[1:], g * filt[:-1] + (1.0 - g) * inv[1:], rtol=0, atol=1e-4)
    # the low-pass at work (rho < 1, a gain g > 0) on a quarter of the trial at least, so the check above
    # bites on a thousand ticks (half of them with the simulated person of 2026-12-24)
    assert np.sum(kin["rho"].to_numpy() < 1.0) >= 1000


def test_real_clock_fits_its_spin_and_busy_window_to_the_period():
    clock = RealClock()
    clock.pace(0.01)  # 100 Hz: as before issue 17
    assert (clock.active_spin_s, clock.guard_s, clock.tick_budget_s) == (0.002, 0.0005, 0.001)
    clock.pace(1.0 / RATE_HZ)  # 1 kHz: the loop sleeps each period, writers get a gap
    assert clock.active_spin_s == pytest.approx(0.0003, rel=1e-12)
    assert clock.guard_s == pytest.approx(0.0002, rel=1e-12)
    assert clock.tick_budget_s == pytest.approx(0.001, rel=1e-12)
    assert clock.spin_at(1.0 / RATE_HZ) == clock.active_spin_s
    assert clock.active_spin_s + clock.guard_s < 1.0 / RATE_HZ
    assert RealClock(spin_s=0.0001).spin_at(1.0 / RATE_HZ) == 0.0001  # a smaller spin is kept


def test_a_1khz_real_loop_marks_each_busy_window_from_its_own_deadline():
    clock = RealClock()
    seen = []

    def tick(k, t_due):
        seen.append((t_due, LOOP_BUSY.start, LOOP_BUSY.end))
        return True

    run_fixed_rate(clock, RATE_HZ, tick, max_ticks=20)
    for t_due, start, end in seen:
        assert start == pytest.approx(t_due - 0.0005, abs=1e-12)
        assert end == pytest.approx(t_due + 0.001, abs=1e-12)


@pytest.mark.slow
@pytest.mark.wallclock  # a real 1 kHz loop: a test beside it stalls it (535 rows behind, 284 overruns, measured)
def test_stream_writer_keeps_up_with_a_1khz_real_loop(tmp_path):
    # with a spin longer than the period (2 ms at 1 kHz) the busy window never closed: the writer
    # waited out its 50 ms limit per row and fell a second behind (measured 1001-1080 rows of
    # 3000); now it follows the loop (measured 11-130 rows behind on the loaded 2-core machine)
    writer = StreamWriter(tmp_path / "kin.tsv", ["t", "x"])
    behind = []

    def tick(k, t_due):
        writer.append((t_due, float(k)))
        if k % 50 == 49:
            behind.append(k + 1 - writer.rows_written)
        return True

    try:
        stats = run_fixed_rate(RealClock(), RATE_HZ, tick, max_ticks=3000)
    finally:
        writer.close()
    assert writer.rows_written == 3000
    assert max(behind) < 500, (behind, stats.overruns)
