"""``abort_reason``: the one-line end reason every aborted trial and session records."""
from __future__ import annotations

import errno
import json
import os

from studyrunner.storage.trial_writer import abort_reason


def test_an_os_error_names_its_errno():
    error = OSError(errno.ENOSPC, "No space left on device", "/data/kin.tsv")
    assert abort_reason(error) == "OSError: [Errno 28] No space left on device: '/data/kin.tsv' (ENOSPC)"


def test_a_path_that_is_not_utf8_still_gives_a_reason_the_json_files_can_hold():
    """Review: a data folder whose name is not UTF-8 (os.fsdecode gives surrogates) made the reason
    unwritable, so the session was left 'running' with a traceback instead of closed down."""
    path = os.fsdecode(b"/data/caf\xe9/kin.tsv")
    reason = abort_reason(OSError(errno.ENOSPC, "No space left on device", path))
    reason.encode("utf-8")  # raised UnicodeEncodeError before
    assert "caf\\udce9" in reason
    assert json.loads(json.dumps({"end_reason": reason}, ensure_ascii=False))["end_reason"] == reason
