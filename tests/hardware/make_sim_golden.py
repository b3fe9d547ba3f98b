"""Write ``golden/sim_streams.json``: the fixed-seed streams' fingerprint (see ``sim_fingerprint``).

    python tests/hardware/make_sim_golden.py

Produced first by commit 477b578, before issue 17's changes to the simulator and the runner's
tick, so that ``test_sim_streams_unchanged.py`` shows those changes leave what is simulated as it
was. Regenerate it only for a change of the simulation that is intended, and say why in the
commit (the replication tests, ``tests/analysis/test_replication.py``, must still pass).

Regenerated once since, on purpose: a dry run now reads the EMG every 0.1 s of loop time
(``studyrunner.trial.VIRTUAL_EMG_READ_S``) instead of every tick. Every ``kin.tsv`` stayed as it
was to the last digit and every ``emg.tsv`` has the same rows; what moved is (1) the simulated
EMG's envelope, which over a 0.1 s block is the activation interpolated between the 10 ms
history points instead of the mean of the one 10 ms chunk a tick covered (signal energy per
trial within 0.3 %, 3 % in one 2 s trial), and (2) the EMG times, by microseconds, because the
counter-to-clock map sees a tenth of the arrivals.

Regenerated a second time, on purpose, for issue 12: identification refines S3/D3's static map and
P(z) together (``controller.refine``) and keeps P(z)'s zero inside radius 0.99, so the identified
models change, and with them every stream from the first trial that uses a model on: the
pressure-range, calibration and MVC streams are unchanged (the runner's NaN filter columns
included); the feedforward S3/D3 trials and every later trial moved, the no-control ones too
(the simulated person carries its adaptation and its noise streams from trial to trial, and the
reaching trials' lengths follow the person's movements).

Regenerated a third time, on purpose, for issue 12 again: D3's P(z) is now fitted on the chirp
with the static part left free (``controller.chirp_plant``) and the map refitted after it, so the
identified S3/D3 models change once more, and the same streams as above move for the same
reasons (pressure range, calibration and MVC unchanged).

Regenerated a fourth time, on purpose, for issue 13 (2026-12-24): the simulated person's
signal-dependent motor noise is drawn for each muscle's command (the signed torque's share plus
co-contraction) instead of the net torque (Harris & Wolpert 1998; Jones, Hamilton & Wolpert 2002;
``hardware/sim/FINDINGS.md``), with the noise fraction scaled by 0.75 so the unassisted net-torque
noise stays near a 3 % CV. Only tracking and reaching move (two draws a tick instead of one);
pressure range, calibration, MVC and study 1's feedforward trials are unchanged to the last digit
(the person is relaxed there).

Regenerated a fifth time, on purpose (2026-12-24): ``kin.tsv`` has a new last column, ``rig_flags``
(the rig's status bits with each sample). Only that column was added to each kin stream; every other
column of every stream is unchanged to the last digit.
"""
from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from sim_fingerprint import GOLDEN, fingerprint, run_fixed_seed  # noqa: E402


def main() -> int:
    with tempfile.TemporaryDirectory() as tmp:
        session = run_fixed_seed(Path(tmp))
        golden = {"streams": fingerprint(session)}
    GOLDEN.write_text(json.dumps(golden, indent=1, sort_keys=True) + "\n")
    print(f"wrote {GOLDEN} ({len(golden['streams'])} streams)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
