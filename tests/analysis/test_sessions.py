"""Finding and checking session folders; bad input ends in one clear line (exit 2) or a reported skip."""
from __future__ import annotations

import io
import json

import pytest
from cli_output import error_lines
from fixtures import TrialSpec, emg_frame, rewrite_json, tracking_kin, write_session

from analysis.errors import NoSessionsError, SimulatedOnlyError, StreamError, UnsupportedSchemaError
from analysis.sessions import find_session_dirs, load_session, load_sessions, resolve_mvc
from data_schema.channels import KIN_COLUMNS, MUSCLES
from data_schema.session import PlannedTrial
from studyrunner.cli._console import StepProgress
from studyrunner.cli.main import main


def _tracking(index: int, condition: str = "none", speed: float = 40.0, status: str = "complete",
              end_reason: str | None = None, emg: bool = False) -> TrialSpec:
    planned = PlannedTrial(index=index, block_id="tracking", kind="assisted_tracking", condition=condition,
                           parameter_value=speed, parameter_unit="dps", planned_duration_s=4.0,
                           details={"amplitude_deg": 20.0})
    return TrialSpec(planned=planned, kin=tracking_kin("triangle", speed, 4.0, lag_s=0.05), status=status,
                     end_reason=end_reason, reference={"kind": "triangle", "amplitude_deg": 20.0, "speed_dps": speed},
                     emg=emg_frame(4.0, {m: 0.1 for m in MUSCLES}) if emg else None)


def _mvc_trial(index: int, levels: dict[str, float], results: bool) -> TrialSpec:
    planned = PlannedTrial(index=index, block_id="mvc", kind="mvc", condition="flexion", planned_duration_s=2.0)
    return TrialSpec(planned=planned, kin=tracking_kin("sine", 0.1, 2.0), emg=emg_frame(2.0, levels, seed=index),
                     results={"mvc_rms_mv": levels} if results else {})


def _session(root, pid="01", trials=None, **kwargs):
    trials = trials if trials is not None else [_tracking(1), _tracking(2, "static")]
    return write_session(root, study_id="study2_assistance", participant_id=pid, trials=trials,
                         mvc_mv=kwargs.pop("mvc_mv", {m: 0.5 for m in MUSCLES}), **kwargs)


def _forget_hashes(folder):
    """Drop every trial's file hashes from session.json, so only the stream checks can find damage."""
    manifest = json.loads((folder / "session.json").read_text())
    for trial in manifest["trials"]:
        trial["files"] = {}
    (folder / "session.json").write_text(json.dumps(manifest))


def _cli(capsys, data, out, *extra):
    code = main(["analyze", str(data), "--out", str(out), *extra])
    captured = capsys.readouterr()
    return code, error_lines(captured.err), captured.out


def _out(tmp_path):
    """A results folder beside the data folder (analyze refuses one inside it)."""
    return tmp_path.with_name(tmp_path.name + "-out")


def _assert_one_error_line(code, err, *needles):
    assert code == 2
    assert len(err) == 1, err
    assert err[0].startswith("studyrunner analyze: error: ")
    for needle in needles:
        assert needle in err[0]


# --- discovery ------------------------------------------------------------------------

def test_finds_sessions_at_any_depth_and_loads_complete_trials(tmp_path):
    a = _session(tmp_path, "01")
    _session(tmp_path, "02", stamp="20260106T100000")
    assert find_session_dirs(tmp_path) == sorted([a, a.parents[1] / "sub-02" / "ses-20260106T100000"])
    assert find_session_dirs(a) == [a]
    sessions, excluded = load_sessions(tmp_path)
    assert [s.participant_id for s in sessions] == ["01", "02"]
    assert excluded == []
    assert sessions[0].rel == "study2_assistance/sub-01/ses-20260105T100000"
    assert len(sessions[0].trials) == 2 and sessions[0].actuator == "small_pouch"
    kin = sessions[0].trials[0].kin()
    assert list(kin.columns)[:4] == ["t", "seq", "target_deg", "theta_deg"]


def test_empty_folder_is_one_clear_line(tmp_path, capsys):
    code, err, _ = _cli(capsys, tmp_path, _out(tmp_path))
    _assert_one_error_line(code, err, "no session folders")
    code, err, _ = _cli(capsys, tmp_path / "missing", _out(tmp_path))
    _assert_one_error_line(code, err, "does not exist")


def test_folder_without_complete_session_is_one_clear_line(tmp_path, capsys):
    _session(tmp_path, status="running")
    with pytest.raises(NoSessionsError, match="session status is 'running'"):
        load_sessions(tmp_path)
    code, err, _ = _cli(capsys, tmp_path, _out(tmp_path))
    _assert_one_error_line(code, err, "no complete session", "running")
    assert not (_out(tmp_path) / "report.md").exists()


def test_unwritable_results_folder_is_one_clear_line(tmp_path, capsys):
    _session(tmp_path / "data")
    (tmp_path / "taken").write_text("a file, not a folder")
    code, err, _ = _cli(capsys, tmp_path / "data", tmp_path / "taken")
    _assert_one_error_line(code, err, "is a file, not a folder", "taken")


def test_session_folder_without_manifest_is_reported(tmp_path):
    _session(tmp_path, "01")
    (tmp_path / "study2_assistance" / "sub-02" / "ses-20260101T000000").mkdir(parents=True)
    sessions, excluded = load_sessions(tmp_path)
    assert len(sessions) == 1
    assert [(e.level, e.reason) for e in excluded] == [("session", "no session.json")]


# --- corrupted and truncated streams --------------------------------------------------

def test_corrupted_stream_with_manifest_hash_is_skipped(tmp_path):
    folder = _session(tmp_path)
    kin = folder / "trials" / "002_tracking_static_40dps" / "kin.tsv"
    kin.write_bytes(kin.read_bytes()[:2000] + b"\x00\xffgarbage\n" + kin.read_bytes()[2000:])
    session = load_session(folder, tmp_path)
    with pytest.raises(StreamError, match="sha256 differs"):
        session.trials[1].kin()


def _edit_line(data: bytes, number: int, edit) -> bytes:
    """``data`` with line ``number`` (1 = the header) split at tabs, edited, joined again."""
    lines = data.split(b"\n")
    lines[number - 1] = b"\t".join(edit(lines[number - 1].split(b"\t")))
    return b"\n".join(lines)


@pytest.mark.parametrize("damage, message", [
    (lambda b: b[: len(b) // 2], "truncated"),                  # cut mid-line by a crash
    (lambda b: b"\n".join(b.split(b"\n")[:3]) + b"\n12.5\t7\n", "line 4: 2 fields, the header has 15"),
    (lambda b: _edit_line(b, 10, lambda f: f[:2] + f[3:]), "line 10: 14 fields, the header has 15"),  # a field lost
    (lambda b: _edit_line(b, 4, lambda f: f[:3] + [b"nan"] + f[4:]), "line 4: no finite theta_deg"),
    (lambda b: _edit_line(b, 7, lambda f: f[:3] + [b"1e+200"] + f[4:]),
     r"line 7: theta_deg is 1e\+200, beyond the physical bound of \+-360"),
    (lambda b: _edit_line(b, 5, lambda f: f[:4] + [b"-5000"] + f[5:]), r"line 5: u_kpa is -5000, beyond"),
    (lambda b: b[:500] + b[500:].replace(b"\t", b"\tabc", 3), "cannot be parsed as numbers"),
    (lambda b: b.split(b"\n", 1)[0] + b"\n", "no samples"),
    (lambda b: b"", "empty"),
])
def test_damaged_stream_without_hash_is_detected(tmp_path, damage, message):
    assert KIN_COLUMNS.index("theta_deg") == 3 and KIN_COLUMNS.index("u_kpa") == 4  # the edits above
    folder = _session(tmp_path)
    _forget_hashes(folder)
    kin = folder / "trials" / "002_tracking_static_40dps" / "kin.tsv"
    kin.write_bytes(damage(kin.read_bytes()))
    session = load_session(folder, tmp_path)
    with pytest.raises(StreamError, match=message):
        session.trials[1].kin()
    session.trials[0].kin()  # the intact trial still loads


def test_row_count_must_match_sidecar(tmp_path):
    folder = _session(tmp_path)
    _forget_hashes(folder)
    kin = folder / "trials" / "001_tracking_none_40dps" / "kin.tsv"
    lines = kin.read_text().splitlines(keepends=True)
    kin.write_text("".join(lines[:-10]))
    with pytest.raises(StreamError, match="samples_kin says 400"):
        load_session(folder, tmp_path).trials[0].kin()


def test_only_corrupted_trials_is_one_clear_line(tmp_path, capsys):
    folder = _session(tmp_path, trials=[_tracking(1)])
    kin = folder / "trials" / "001_tracking_none_40dps" / "kin.tsv"
    kin.write_bytes(kin.read_bytes()[:-500])
    code, err, _ = _cli(capsys, tmp_path, _out(tmp_path))
    _assert_one_error_line(code, err, "could be analysed", "kin.tsv")


def test_malformed_trial_json_is_a_trial_exclusion(tmp_path):
    folder = _session(tmp_path)
    (folder / "trials" / "001_tracking_none_40dps" / "trial.json").write_text("{not json")
    manifest = json.loads((folder / "session.json").read_text())
    manifest["trials"][0]["files"].pop("trial.json")
    (folder / "session.json").write_text(json.dumps(manifest))
    session = load_session(folder, tmp_path)
    assert [t.sidecar.trial.index for t in session.trials] == [2]
    (reason,) = [e.reason for e in session.exclusions]
    assert "trial.json is not valid JSON" in reason


# --- protocol/schema version, simulated data, statuses ---------------------------------

def test_unknown_schema_version_is_skipped_or_one_clear_line(tmp_path, capsys):
    future = _session(tmp_path, "01")
    _session(tmp_path, "02", stamp="20260106T100000")
    rewrite_json(future / "session.json", schema_version=99)
    sessions, excluded = load_sessions(tmp_path)
    assert [s.participant_id for s in sessions] == ["02"]
    assert "schema_version 99" in excluded[0].reason
    with pytest.raises(UnsupportedSchemaError):
        load_session(future, tmp_path)

    only = tmp_path / "only"
    folder = _session(only, "03")
    rewrite_json(folder / "session.json", schema_version="2.0")
    code, err, _ = _cli(capsys, only, _out(tmp_path))
    _assert_one_error_line(code, err, "schema_version '2.0'", "does not understand")


def test_unknown_trial_schema_version_skips_that_trial(tmp_path):
    folder = _session(tmp_path)
    rewrite_json(folder / "trials" / "002_tracking_static_40dps" / "trial.json", schema_version=5)
    manifest = json.loads((folder / "session.json").read_text())
    manifest["trials"][1]["files"].pop("trial.json")
    (folder / "session.json").write_text(json.dumps(manifest))
    session = load_session(folder, tmp_path)
    assert len(session.trials) == 1
    assert "schema_version 5" in session.exclusions[0].reason


def test_only_simulated_sessions_need_the_flag(tmp_path, capsys):
    _session(tmp_path, simulated=True)
    with pytest.raises(SimulatedOnlyError, match="--include-simulated"):
        load_sessions(tmp_path)
    code, err, _ = _cli(capsys, tmp_path, _out(tmp_path))
    _assert_one_error_line(code, err, "only simulated", "--include-simulated")
    sessions, _ = load_sessions(tmp_path, include_simulated=True)
    assert sessions[0].simulated and sessions[0].session_id.endswith("sim")


def test_real_and_simulated_are_not_mixed_unless_asked(tmp_path):
    _session(tmp_path, "01")
    _session(tmp_path, "02", simulated=True)
    sessions, excluded = load_sessions(tmp_path)
    assert [s.participant_id for s in sessions] == ["01"]
    assert "simulated session" in excluded[0].reason
    both, _ = load_sessions(tmp_path, include_simulated=True)
    assert [s.simulated for s in both] == [False, True]


def test_simulated_marking_must_agree(tmp_path):
    folder = _session(tmp_path)
    rewrite_json(folder / "session.json", simulated=True)
    with pytest.raises(StreamError, match="does not end in 'sim'"):
        load_session(folder, tmp_path)


def test_aborted_and_unfinished_trials_are_listed(tmp_path):
    trials = [_tracking(1), _tracking(2, "static", status="aborted", end_reason="operator abort (Ctrl-C)"),
              _tracking(3, "dynamic", status="planned")]
    folder = _session(tmp_path, trials=trials)
    manifest = json.loads((folder / "session.json").read_text())
    manifest["trials"][0]["attempts"] = ["trials/001_tracking_none_40dps_attempt1"]
    (folder / "session.json").write_text(json.dumps(manifest))
    session = load_session(folder, tmp_path)
    assert [t.sidecar.trial.index for t in session.trials] == [1]
    reasons = sorted(e.reason for e in session.exclusions)
    assert reasons == ["earlier attempt (trial re-run)", "trial status 'aborted': operator abort (Ctrl-C)",
                       "trial status 'planned'"]


# --- MVC ------------------------------------------------------------------------------

def test_mvc_from_manifest_then_trial_results_then_emg(tmp_path):
    levels = {"FCU": 0.6, "FCR": 0.5, "ECU": 0.4, "ECR": 0.3}
    folder = _session(tmp_path, "01", trials=[_mvc_trial(1, levels, results=True), _tracking(2, emg=True)])
    values, source = resolve_mvc(load_session(folder, tmp_path))
    assert values == {m: 0.5 for m in MUSCLES}
    assert source == ("session.json mvc_mv; differs from the MVC trials' own (FCU 0.5 against 0.6 mV; "
                      "ECU 0.5 against 0.4 mV; ECR 0.5 against 0.3 mV)")  # FCR agrees

    folder = _session(tmp_path, "02", trials=[_mvc_trial(1, levels, results=True), _tracking(2)], mvc_mv=None)
    values, source = resolve_mvc(load_session(folder, tmp_path))
    assert source == "MVC trial results" and values == levels

    folder = _session(tmp_path, "03", trials=[_mvc_trial(1, levels, results=False), _tracking(2)], mvc_mv=None)
    values, source = resolve_mvc(load_session(folder, tmp_path))
    assert source.startswith("MVC trial emg.tsv")
    # envelope peak of a constant-RMS carrier sum: the RMS, with a little ripple
    assert values == pytest.approx(levels, rel=0.05)
    assert all(values[m] >= levels[m] * 0.99 for m in MUSCLES)


def test_a_muscle_the_manifest_lacks_takes_the_mvc_trials_value(tmp_path):
    """Review: a muscle whose manifest MVC was 0 or missing got no EMG activation at all although the
    MVC trial gives one."""
    levels = {"FCU": 0.6, "FCR": 0.5, "ECU": 0.4, "ECR": 0.3}
    folder = _session(tmp_path, "01", trials=[_mvc_trial(1, levels, results=True), _tracking(2, emg=True)],
                      mvc_mv={"FCU": 0.6, "FCR": 0.5, "ECU": 0.0})
    values, source = resolve_mvc(load_session(folder, tmp_path))
    assert values == {"FCU": 0.6, "FCR": 0.5, "ECU": 0.4, "ECR": 0.3}
    assert source == "session.json mvc_mv for FCU, FCR; MVC trial results for ECU, ECR"


def test_missing_mvc_is_reported_not_fatal(tmp_path):
    folder = _session(tmp_path, trials=[_tracking(1, emg=True)], mvc_mv=None)
    from analysis.errors import MissingMVCError

    with pytest.raises(MissingMVCError, match="no MVC"):
        resolve_mvc(load_session(folder, tmp_path))


# --- CLI progress -------------------------------------------------------------------

class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_is_a_live_line_on_a_terminal_and_plain_lines_otherwise():
    tty = _Tty()
    progress = StepProgress("analyze", tty, terminal=True)
    progress("metrics 3/10 trial")
    progress.close()
    assert "metrics 3/10 trial" in tty.getvalue()
    assert "\x1b[" in tty.getvalue()  # drawn and erased with terminal control, not as lines
    plain = io.StringIO()
    with StepProgress("analyze", plain, terminal=False) as lines:
        lines("metrics 1/2")
    assert plain.getvalue().startswith("analyze: metrics 1/2 (")


def test_an_emg_sample_beyond_any_amplifier_is_a_damaged_stream(tmp_path):
    folder = _session(tmp_path, trials=[_tracking(1, emg=True), _tracking(2, "static", emg=True)])
    _forget_hashes(folder)
    emg = next((folder / "trials").glob("002_*")) / "emg.tsv"
    header, *rows = emg.read_bytes().split(b"\n")
    fields = rows[20].split(b"\t")
    fields[header.split(b"\t").index(b"FCR")] = b"123456789"  # 123 kV: BDF cannot hold it, no amplifier gives it
    rows[20] = b"\t".join(fields)
    emg.write_bytes(b"\n".join([header, *rows]))
    session = load_session(folder, tmp_path)
    with pytest.raises(StreamError, match=r"emg.tsv: line 22: an EMG sample \(mV\) is 1.23457e\+08, beyond the "
                                          r"physical bound of \+-1000"):
        session.trials[1].emg()
    session.trials[0].emg()
