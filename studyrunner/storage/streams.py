"""TSV stream files appended while a trial runs, written off the loop's thread.

DESIGN.md "Session data" and "The control loop": the loop only hands rows
over (a queue put); a background thread formats them, writes them and
flushes to the OS at least every ``flush_interval_s``, so a crash or SIGKILL
of the runner loses at most the last fraction of a second. ``close()``
drains the queue and fsyncs the file.

Number format: the ``t`` column is written with ``%.6f`` (microseconds),
every other column with ``%.6g`` (six significant digits, ``nan``/``inf`` as
such). ``fmt`` overrides the format of named columns (e.g. ``{"seq": "%.0f"}``
for a counter that may grow past a million).
"""
from __future__ import annotations

__all__ = ["StreamWriter", "TIME_FORMAT", "SIGNAL_FORMAT"]

import math
import os
import queue
import threading
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..clock import LOOP_BUSY
from ..errors import SessionStoreError
from ..handoff import BackgroundHandoff
from ..realtime import follow_loop

TIME_FORMAT = "%.6f"
SIGNAL_FORMAT = "%.6g"

_STOP = object()


class StreamWriter(BackgroundHandoff):
    """One TSV file: a header line of ``columns``, then one line per row.

    ``append(row)`` and ``append_block(block)`` copy the data and put it on a
    queue; they never wait for the disk. A failure in the writer thread
    (full disk, a value that cannot be formatted) is raised as
    ``SessionStoreError`` by the next ``append``/``append_block``/``close``,
    so data is never lost silently. ``rows_written`` counts the rows handed
    to the file so far; once ``close()`` has returned it is the file's row count (after a failure, the
    whole rows that reached the file, so a full disk is not counted as data).

    The file must not exist yet (a stream never overwrites data). The thread
    is a daemon: a process that exits without ``close()`` loses what was not
    yet flushed, as a crash would.
    """

    def __init__(
        self,
        path: Path,
        columns: Sequence[str],
        *,
        flush_interval_s: float = 0.1,
        fmt: dict[str, str] | None = None,
    ):
        columns = [str(c) for c in columns]
        if not columns:
            raise SessionStoreError(f"{path}: a stream needs at least one column")
        if len(set(columns)) != len(columns):
            raise SessionStoreError(f"{path}: column names repeat: {columns}")
        bad = [c for c in columns if not c or any(ch in c for ch in "\t\r\n")]
        if bad:
            raise SessionStoreError(f"{path}: column names must be non-empty without tabs or newlines: {bad}")
        if not (isinstance(flush_interval_s, int | float) and math.isfinite(flush_interval_s) and flush_interval_s > 0):
            raise SessionStoreError(f"{path}: flush_interval_s must be a finite number > 0, got {flush_interval_s!r}")
        fmt = dict(fmt or {})
        unknown = sorted(set(fmt) - set(columns))
        if unknown:
            raise SessionStoreError(f"{path}: fmt names columns the stream does not have: {unknown}")
        formats = [fmt.get(c, TIME_FORMAT if c == "t" else SIGNAL_FORMAT) for c in columns]
        self._row_format = "\t".join(formats)
        try:
            self._row_format % tuple(0.0 for _ in columns)
        except (TypeError, ValueError) as error:
            raise SessionStoreError(f"{path}: invalid number format in {formats}: {error}") from error

        self.path = Path(path)
        self.columns: tuple[str, ...] = tuple(columns)
        self.flush_interval_s = float(flush_interval_s)
        self.rows_written = 0
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._error: BaseException | None = None
        self._closed = False
        self._close_lock = threading.Lock()
        try:
            self._file = open(self.path, "x", encoding="utf-8", newline="\n")
            self._file.write("\t".join(columns) + "\n")
            self._file.flush()
        except OSError as error:
            raise SessionStoreError(f"cannot create stream file {self.path}: {error}") from error
        self._thread = threading.Thread(target=self._run, name=f"stream:{self.path.name}", daemon=True)
        self._thread.start()

    def append(self, row: Sequence[float]) -> None:
        """Hand one row (one value per column) to the writer thread."""
        self._check_open()
        if len(row) != len(self.columns):
            raise SessionStoreError(
                f"{self.path.name}: row has {len(row)} values, the stream has {len(self.columns)} columns"
            )
        self._queue.put(tuple(row))

    def append_block(self, block: np.ndarray) -> None:
        """Hand many rows at once (shape ``(n, len(columns))``, e.g. an EMG packet)."""
        self._check_open()
        array = np.array(block, dtype=float, copy=True)
        if array.ndim != 2 or array.shape[1] != len(self.columns):
            raise SessionStoreError(
                f"{self.path.name}: block has shape {array.shape}, expected (n, {len(self.columns)})"
            )
        if array.shape[0]:
            self._queue.put(array)

    def close(self) -> None:
        """Write everything queued, flush, fsync and close the file; idempotent.

        Raises ``SessionStoreError`` (on every call) when the writer thread failed.
        """
        with self._close_lock:
            if not self._closed:
                self._closed = True
                self._queue.put(_STOP)
                self._thread.join()
        self._raise_if_failed()

    @property
    def closed(self) -> bool:
        return self._closed

    def _closed_error(self) -> Exception:
        return SessionStoreError(f"{self.path.name}: stream is closed")

    def _failure(self, error: BaseException) -> Exception:
        return SessionStoreError(f"writing {self.path} failed after {self.rows_written} rows: "
                                 f"{type(error).__name__}: {error}")

    def _format(self, item: tuple | np.ndarray) -> tuple[str, int]:
        if isinstance(item, np.ndarray):  # one format call for the block: a fifth cheaper than one per row
            n = item.shape[0]
            return (self._row_format + "\n") * n % tuple(item.ravel().tolist()), n
        return self._row_format % item + "\n", 1

    def _run(self) -> None:
        fh = self._file
        follow_loop()  # real-time below the loop when it is: never descheduled while holding the GIL
        try:
            last_flush = time.monotonic()
            dirty = False
            while True:
                timeout = max(0.0, last_flush + self.flush_interval_s - time.monotonic()) if dirty else None
                try:
                    item = self._queue.get(timeout=timeout)
                except queue.Empty:
                    item = None
                if item is _STOP:
                    break
                if item is not None:
                    LOOP_BUSY.wait_outside()  # never hold the GIL while the loop spins for a deadline
                    text, n_rows = self._format(item)
                    fh.write(text)
                    self.rows_written += n_rows
                    dirty = True
                if dirty and time.monotonic() - last_flush >= self.flush_interval_s:
                    fh.flush()
                    last_flush = time.monotonic()
                    dirty = False
            fh.flush()
            os.fsync(fh.fileno())
        except BaseException as error:  # surfaced to the loop thread by append/close
            self._error = error
        finally:
            try:
                fh.close()
            except OSError as error:
                if self._error is None:
                    self._error = error
            if self._error is not None:  # what reached the file, not what was handed to it (a full disk)
                self.rows_written = _complete_rows(self.path)


def _complete_rows(path: Path) -> int:
    """Whole rows in a stream file after its header (a torn last row is not one); 0 when unreadable."""
    try:
        with open(path, "rb") as fh:
            lines = sum(chunk.count(b"\n") for chunk in iter(lambda: fh.read(1 << 20), b""))
    except OSError:
        return 0
    return max(0, lines - 1)
