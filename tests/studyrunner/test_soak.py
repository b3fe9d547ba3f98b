"""Signal soak (issue 11, "A fuzz and fault suite"): 50 random signals (SIGKILL, SIGTERM, bursts of
SIGINT) sent to ``studyrunner run`` / ``resume`` on a short dry run of the demo protocol, resuming
after each; then the session completes, every complete trial's sha256 is intact, and no process is
left (the guide's child included) after any of them."""
from __future__ import annotations

import hashlib
import random
import signal
import time
from pathlib import Path

import pytest
import yaml
from session_procs import (
    ROOT,
    Studyrunner,
    kill_marked,
    leftovers,
    manifest,
    new_marker,
    shell_status,
)

N_SIGNALS = 50
SEED = 11
ALLOWED_EXIT = {
    signal.SIGTERM: {0, 3, 143},   # complete before the signal / stopped in a session / stopped while starting
    signal.SIGINT: {0, 130},
}


def _short_demo(tmp_path: Path) -> Path:
    """protocols/demo.yaml with every block cut short (about 90 s of simulated time)."""
    doc = yaml.safe_load((ROOT / "protocols" / "demo.yaml").read_text())
    doc["study_id"] = "soak"
    blocks = {b["id"]: b for b in doc["blocks"]}
    blocks["settle"]["duration_s"] = 1
    blocks["mvc"].update(duration_s=1, rest_s=0.5)
    blocks["feedforward"]["frequencies"] = [{"frequency_hz": 1.0, "duration_s": 2}]
    blocks["tracking"]["speeds"] = [{"speed_dps": 40, "duration_s": 3, "extra_conditions": ["dynamic_nolpv"]}]
    blocks["reaching"].update(repeats=1, timeout_s=3)
    path = tmp_path / "soak.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _damaged(session: Path) -> list[str]:
    current = manifest(session)
    return [f"{rec.folder}/{name}" for rec in current.trials if rec.status == "complete"
            for name, digest in rec.files.items()
            if not (session / rec.folder / name).is_file() or _sha(session / rec.folder / name) != digest]


def _session(data: Path) -> Path | None:
    found = [p for p in data.glob("soak/sub-*/ses-*") if (p / "session.json").is_file()]
    assert len(found) <= 1, found
    return found[0] if found else None


def _send(rng: random.Random, proc: Studyrunner) -> signal.Signals:
    kind = rng.choice([signal.SIGKILL, signal.SIGTERM, signal.SIGINT])
    for _ in range(rng.randint(1, 12) if kind == signal.SIGINT else 1):
        proc.send(kind)
        time.sleep(0.004)
    return kind


def _manifest_bytes(session: Path | None) -> bytes | None:
    return (session / "session.json").read_bytes() if session is not None else None


def _check_after(proc: Studyrunner, kind: signal.Signals, code: int, session: Path | None, marker: str,
                 before: bytes | None) -> None:
    """After one signal: nothing left running, no traceback, complete trials intact, and the manifest
    consistent unless the signal came before the process opened the session (then it is as it was)."""
    history = f"signal {kind.name}, exit {code}\n{proc.stderr()[-2000:]}"
    assert leftovers(marker) == [], history
    if kind != signal.SIGKILL:
        assert shell_status(code) in ALLOWED_EXIT[kind], history
        assert "Traceback" not in proc.stderr(), history
        assert "Exception ignored" not in proc.stderr(), history
    if session is not None:
        current = manifest(session)                       # always parses: replaced atomically
        if kind != signal.SIGKILL and _manifest_bytes(session) != before:
            assert current.status != "running", history
            assert [t.index for t in current.trials if t.status == "running"] == [], history
        assert _damaged(session) == [], history


@pytest.fixture
def marker():
    value = new_marker()
    yield value
    kill_marked(value)


@pytest.mark.slow
@pytest.mark.long(235)
def test_fifty_random_signals_then_the_session_completes(tmp_path, marker):
    rng = random.Random(SEED)
    protocol = _short_demo(tmp_path)
    data = tmp_path / "data"
    run_args = ["run", str(protocol), "--participant", "S07", "--dry-run", "--yes", "--data", str(data)]
    for _ in range(N_SIGNALS):
        session = _session(data) if data.exists() else None
        args = run_args if session is None else ["resume", str(session), "--yes"]
        before = _manifest_bytes(session)
        proc = Studyrunner(tmp_path, marker, args, spy=False)
        time.sleep(rng.uniform(0.3, 6.0))
        kind = _send(rng, proc)
        code = proc.wait(timeout_s=120)
        _check_after(proc, kind, code, _session(data) if data.exists() else None, marker, before)
        if session is None:
            time.sleep(1.0)  # a new `run` must not get the same second-resolution folder name
    session = _session(data)
    for _ in range(3):  # no more signals: resume until complete
        final = Studyrunner(tmp_path, marker, ["resume", str(session), "--yes", "--no-display"], spy=False)
        if final.wait(timeout_s=240) == 0:
            break
    assert final.proc.returncode == 0, final.stderr()
    done = manifest(session)
    assert done.status == "complete"
    assert [t.status for t in done.trials] == ["complete"] * len(done.trials)
    assert _damaged(session) == []
    assert leftovers(marker) == []
