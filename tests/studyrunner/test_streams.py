"""TSV stream writers (studyrunner.storage.streams): format, hand-off, durability, failures.

Durability is checked from another process (``wc``/a child Python) so the test
sees what the OS has, not the writer's buffers; waits poll with a timeout.
"""
from __future__ import annotations

import signal
import subprocess
import textwrap
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from studyrunner.errors import SessionStoreError
from studyrunner.storage.streams import StreamWriter

POLL_TIMEOUT_S = 10.0


def _lines_on_disk(path: Path) -> int:
    """Line count as another process sees it."""
    out = subprocess.run(["wc", "-l", str(path)], capture_output=True, text=True, check=True).stdout
    return int(out.split()[0])


def _poll(predicate, timeout_s: float = POLL_TIMEOUT_S) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return predicate()


def test_header_and_rows_round_trip_with_documented_formats(tmp_path):
    path = tmp_path / "kin.tsv"
    rng = np.random.default_rng(3)
    rows = np.column_stack([np.arange(50) / 100.0 + 1e-7, np.arange(50), rng.normal(0, 30, size=50)])
    rows[5, 2] = np.nan
    writer = StreamWriter(path, ["t", "seq", "theta_deg"], fmt={"seq": "%.0f"})
    for row in rows:
        writer.append(list(row))
    writer.close()
    assert writer.rows_written == 50
    lines = path.read_text().splitlines()
    assert lines[0] == "t\tseq\ttheta_deg"
    assert lines[1].split("\t")[0] == "0.000000"  # %.6f for t
    assert lines[3].split("\t")[1] == "2"  # integer column without exponent
    table = pd.read_csv(path, sep="\t")
    assert list(table.columns) == ["t", "seq", "theta_deg"]
    np.testing.assert_allclose(table["t"], rows[:, 0], atol=5e-7, rtol=0)
    np.testing.assert_array_equal(table["seq"], rows[:, 1])
    np.testing.assert_allclose(table["theta_deg"], rows[:, 2], rtol=5e-6, equal_nan=True)  # %.6g
    assert np.isnan(table["theta_deg"][5])


def test_append_block_writes_every_row_in_order(tmp_path):
    path = tmp_path / "emg.tsv"
    writer = StreamWriter(path, ["t", "FCU", "FCR"])
    blocks = [np.column_stack([np.arange(i, i + 37) / 1037.0, np.sin(np.arange(i, i + 37)), np.ones(37)]) for i in range(0, 370, 37)]
    for block in blocks:
        writer.append_block(block)
    writer.append_block(np.empty((0, 3)))
    writer.close()
    table = pd.read_csv(path, sep="\t")
    expected = np.vstack(blocks)
    assert writer.rows_written == len(table) == 370
    np.testing.assert_allclose(table.to_numpy(), expected, atol=5e-7, rtol=5e-6)


def test_append_copies_the_row(tmp_path):
    writer = StreamWriter(tmp_path / "s.tsv", ["t", "x"])
    row = [0.0, 1.0]
    writer.append(row)
    row[1] = 99.0  # the loop reuses its buffer
    block = np.array([[0.01, 2.0]])
    writer.append_block(block)
    block[0, 1] = 99.0
    writer.close()
    assert pd.read_csv(tmp_path / "s.tsv", sep="\t")["x"].tolist() == [1.0, 2.0]


def test_wrong_shapes_are_refused_at_once(tmp_path):
    writer = StreamWriter(tmp_path / "s.tsv", ["t", "x", "y"])
    with pytest.raises(SessionStoreError, match="3 columns"):
        writer.append([0.0, 1.0])
    with pytest.raises(SessionStoreError, match="shape"):
        writer.append_block(np.zeros((4, 2)))
    with pytest.raises(SessionStoreError, match="shape"):
        writer.append_block(np.zeros(3))
    writer.close()


def test_close_is_idempotent_and_append_after_close_fails(tmp_path):
    writer = StreamWriter(tmp_path / "s.tsv", ["t"])
    writer.append([0.5])
    writer.close()
    writer.close()
    assert writer.closed and writer.rows_written == 1
    with pytest.raises(SessionStoreError, match="closed"):
        writer.append([1.0])


@pytest.mark.parametrize(
    ("columns", "kwargs", "match"),
    [
        ([], {}, "at least one column"),
        (["t", "t"], {}, "repeat"),
        (["t", "a\tb"], {}, "tabs"),
        (["t"], {"flush_interval_s": 0.0}, "flush_interval_s"),
        (["t"], {"flush_interval_s": float("nan")}, "flush_interval_s"),
        (["t"], {"fmt": {"x": "%.3f"}}, "does not have"),
        (["t"], {"fmt": {"t": "%.3f %d"}}, "invalid number format"),
    ],
)
def test_invalid_settings_are_refused(tmp_path, columns, kwargs, match):
    with pytest.raises(SessionStoreError, match=match):
        StreamWriter(tmp_path / "s.tsv", columns, **kwargs)
    assert not (tmp_path / "s.tsv").exists()


def test_existing_file_or_missing_folder_is_refused(tmp_path):
    (tmp_path / "old.tsv").write_text("keep me\n")
    with pytest.raises(SessionStoreError, match="cannot create"):
        StreamWriter(tmp_path / "old.tsv", ["t"])
    assert (tmp_path / "old.tsv").read_text() == "keep me\n"
    with pytest.raises(SessionStoreError, match="cannot create"):
        StreamWriter(tmp_path / "missing" / "s.tsv", ["t"])


def test_rows_reach_the_disk_without_close(tmp_path):
    path = tmp_path / "s.tsv"
    writer = StreamWriter(path, ["t", "x"], flush_interval_s=0.05)
    try:
        assert _poll(lambda: _lines_on_disk(path) == 1)  # header written at once
        writer.append([0.0, 1.0])
        assert _poll(lambda: _lines_on_disk(path) == 2)
        for i in range(1, 6):
            writer.append([i / 100.0, 1.0])
        assert _poll(lambda: _lines_on_disk(path) == 7)
        assert not writer.closed
    finally:
        writer.close()


_CHILD = textwrap.dedent(
    """
    import sys, time
    from pathlib import Path
    import numpy as np
    from studyrunner.storage.streams import StreamWriter
    n, interval = int(sys.argv[2]), float(sys.argv[3])
    writer = StreamWriter(Path(sys.argv[1]), ["t", "FCU"], flush_interval_s=interval)
    for i in range(n // 2):
        writer.append([i / 1037.0, 0.5])
    writer.append_block(np.column_stack([np.arange(n // 2, n) / 1037.0, np.full(n - n // 2, 0.25)]))
    time.sleep(3 * interval)
    print("ready", flush=True)
    time.sleep(60)
    """
)


def test_sigkill_after_flush_interval_keeps_every_appended_row(tmp_path, children):
    path = tmp_path / "emg.tsv"
    n, interval = 2000, 0.05
    child = children.spawn(_CHILD, path, n, interval)
    assert child.stdout.readline().strip() == "ready"
    assert children.sigkill(child) == -signal.SIGKILL
    table = pd.read_csv(path, sep="\t")
    assert len(table) >= n
    np.testing.assert_allclose(table["t"].to_numpy()[:n], np.arange(n) / 1037.0, atol=5e-7, rtol=0)


def test_writer_thread_failure_surfaces_on_next_append_and_on_close(tmp_path):
    writer = StreamWriter(tmp_path / "s.tsv", ["t", "x"], flush_interval_s=0.01)
    writer.append([0.0, 1.0])
    writer.append([0.01, "not a number"])  # only the writer thread can find out

    def append_fails() -> bool:
        try:
            writer.append([0.02, 1.0])
        except SessionStoreError:
            return True
        return False

    assert _poll(append_fails)
    with pytest.raises(SessionStoreError, match="failed after 1 rows"):
        writer.close()
    with pytest.raises(SessionStoreError):  # still reported, never swallowed
        writer.close()
    assert pd.read_csv(tmp_path / "s.tsv", sep="\t")["x"].tolist() == [1.0]  # the good row is kept


class _DiskFillsAfter:
    """The stream's file, taking ``room`` more bytes (a partial write of the rest), then ENOSPC."""

    def __init__(self, inner, room: int):
        self.inner, self.room = inner, room

    def write(self, text: str) -> int:
        import errno

        if len(text) > self.room:
            self.inner.write(text[: self.room])
            self.inner.flush()
            self.room = 0
            raise OSError(errno.ENOSPC, "No space left on device")
        self.room -= len(text)
        return self.inner.write(text)

    def __getattr__(self, name):
        return getattr(self.inner, name)


def test_after_a_full_disk_rows_written_counts_the_whole_rows_on_disk(tmp_path, monkeypatch):
    """Review: the count was of rows handed to Python's buffer, so trial.json claimed rows the disk
    never took (samples_kin 20975 against 20854 complete rows)."""
    from studyrunner.storage import streams

    def stream_file(path, mode="r", **kwargs):
        return _DiskFillsAfter(open(path, mode, **kwargs), room=10_000) if mode == "x" else open(path, mode, **kwargs)

    monkeypatch.setattr(streams, "open", stream_file, raising=False)
    path = tmp_path / "s.tsv"
    writer = StreamWriter(path, ["t", "x"], flush_interval_s=60.0)
    writer.append_block(np.column_stack([np.arange(2000) / 100.0, np.ones(2000)]))
    with pytest.raises(SessionStoreError, match="No space left"):
        writer.close()
    whole = path.read_bytes().count(b"\n") - 1
    assert 0 < whole < 2000
    assert writer.rows_written == whole
