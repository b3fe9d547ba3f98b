"""studyrunner/storage/guard.py: outputs never overwrite inputs (issue 11, "Outputs never overwrite inputs").

The commands that use it are tested through their command lines in
tests/studyrunner/test_cli_fit.py (``fit --out/--plots``) and tests/analysis/test_pipeline.py
(``analyze --out``).
"""
from __future__ import annotations

import pytest

from studyrunner.errors import OutputRefusedError, SessionStoreError
from studyrunner.storage.guard import (
    check_output_dir,
    check_output_file,
    protected_input,
    session_folder_of,
)


@pytest.fixture
def session(tmp_path):
    """A session folder with one trial and a models file, as the runner lays it out."""
    folder = tmp_path / "data" / "study" / "sub-P01" / "ses-20260101T100000"
    trial = folder / "trials" / "001_calib_calibration"
    trial.mkdir(parents=True)
    (folder / "models").mkdir()
    for path in (folder / "session.json", folder / "events.tsv", folder / "protocol.yaml",
                 folder / "models" / "models.json", trial / "kin.tsv", trial / "emg.tsv", trial / "trial.json"):
        path.write_text("recorded\n", encoding="utf-8")
    return folder


def test_the_session_folder_is_found_from_anywhere_inside_it(session, tmp_path):
    assert session_folder_of(session / "trials" / "001_calib_calibration" / "new" / "x.json") == session.resolve()
    assert session_folder_of(session) == session.resolve()
    assert session_folder_of(tmp_path / "data") is None


@pytest.mark.parametrize("name", ["session.json", "events.tsv", "protocol.yaml", "models/models.json",
                                  "trials/001_calib_calibration/kin.tsv", "trials/001_calib_calibration/emg.tsv",
                                  "trials/001_calib_calibration/trial.json",
                                  "trials/002_track_none/kin.tsv"])  # not written yet: still the runner's
def test_every_session_file_is_a_protected_input(session, name):
    assert protected_input(session / name) is not None


def test_a_raw_stream_outside_a_session_is_protected_only_when_it_exists(tmp_path):
    assert protected_input(tmp_path / "kin.tsv") is None
    (tmp_path / "kin.tsv").write_text("t\n", encoding="utf-8")
    assert protected_input(tmp_path / "kin.tsv") == "kin.tsv is a raw recording or session file"
    assert protected_input(tmp_path / "model.json") is None


def test_a_link_to_a_raw_stream_is_followed(session, tmp_path):
    link = tmp_path / "harmless.json"
    link.symlink_to(session / "trials" / "001_calib_calibration" / "kin.tsv")
    with pytest.raises(OutputRefusedError, match="not even with --force"):
        check_output_file(link, force=True)


def test_outputs_into_a_session_need_force_and_inputs_are_refused_even_then(session):
    out = session / "models" / "refit.json"
    with pytest.raises(OutputRefusedError, match=r"inside the session folder .*; choose another place or pass --force"):
        check_output_file(out)
    check_output_file(out, force=True)  # a new file beside the session's own: allowed when asked for
    with pytest.raises(OutputRefusedError, match="models.json is a file of the session"):
        check_output_file(session / "models" / "models.json", force=True)


def test_an_existing_file_needs_force_and_a_folder_is_never_a_file(tmp_path):
    out = tmp_path / "model.json"
    check_output_file(out)
    out.write_text("{}", encoding="utf-8")
    with pytest.raises(OutputRefusedError, match="the file exists"):
        check_output_file(out)
    check_output_file(out, force=True)
    with pytest.raises(OutputRefusedError, match="is a folder, not a file"):
        check_output_file(tmp_path, force=True)


def test_refusals_are_store_errors_of_one_line(session):
    with pytest.raises(SessionStoreError) as refused:
        check_output_file(session / "session.json")
    assert "\n" not in str(refused.value)


def test_an_output_folder_that_is_a_file_is_refused_even_with_force(tmp_path):
    (tmp_path / "plots").write_bytes(b"png")
    with pytest.raises(OutputRefusedError, match="is a file, not a folder"):
        check_output_dir(tmp_path / "plots", force=True)


@pytest.mark.parametrize("where", [".", "trials", "models", "trials/001_calib_calibration", "results/new"])
def test_an_output_folder_in_a_session_needs_force(session, where):
    with pytest.raises(OutputRefusedError, match="inside the session folder"):
        check_output_dir(session / where)
    check_output_dir(session / where, force=True)


def test_an_output_folder_in_the_data_folder_needs_force(session, tmp_path):
    data = tmp_path / "data"
    for out in (data, data / "results"):
        with pytest.raises(OutputRefusedError, match="inside the data folder"):
            check_output_dir(out, data_dir=data)
    check_output_dir(tmp_path / "results", data_dir=data)


def test_a_folder_holding_someone_elses_results_needs_force_unless_marked_as_ours(tmp_path):
    out = tmp_path / "results"
    out.mkdir()
    (out / "notes.txt").write_text("mine\n", encoding="utf-8")
    check_output_dir(out, replaces=("tables", "report.md"), owner_marker=".ours")  # nothing would be replaced
    (out / "report.md").write_text("someone's\n", encoding="utf-8")
    with pytest.raises(OutputRefusedError, match="would replace report.md there"):
        check_output_dir(out, replaces=("tables", "report.md"), owner_marker=".ours")
    check_output_dir(out, replaces=("tables", "report.md"), owner_marker=".ours", force=True)
    (out / ".ours").write_text("", encoding="utf-8")
    check_output_dir(out, replaces=("tables", "report.md"), owner_marker=".ours")


@pytest.mark.parametrize("force", [False, True])
def test_an_output_under_a_file_is_refused_before_any_work(tmp_path, force):
    (tmp_path / "afile").write_text("x")
    for check, target in ((check_output_dir, tmp_path / "afile" / "sub" / "deeper"),
                          (check_output_file, tmp_path / "afile" / "model.json")):
        with pytest.raises(OutputRefusedError, match=r"cannot be written: .*afile is a file, not a folder"):
            check(target, force=force)
    check_output_dir(tmp_path / "new" / "sub", force=force)    # absent folders under a folder are fine
    check_output_file(tmp_path / "new" / "model.json", force=force)
