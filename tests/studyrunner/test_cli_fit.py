"""``studyrunner fit`` (studyrunner/cli/fit.py) and its library (studyrunner/storage/calibration_io.py).

The calibration trial folder is written here from a known Hammerstein system:
a play-operator hysteresis (backlash of half-width 6 kPa, plus a reversible
part) followed by a second-order P(z) (2 Hz, zeta 0.7, unit DC gain), driven
by the shared calibration excitation with 30 dB noise on the angle.
"""
from __future__ import annotations

import hashlib
import json
import re
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from cli_output import error_lines
from scipy import signal

from controller.excitation import calibration_excitation
from data_schema.channels import MODEL_NAMES
from data_schema.model_file import read_model_file
from studyrunner.cli.main import main
from studyrunner.errors import SessionStoreError
from studyrunner.storage.calibration_io import read_calibration_trial

DT = 0.01


def _system(u: np.ndarray, seed: int = 0) -> np.ndarray:
    state, v = 0.0, np.empty(u.size)
    for i, ui in enumerate(u.tolist()):
        state = min(max(state, ui - 6.0), ui + 6.0)
        v[i] = 0.35 * state + 0.1 * ui
    wn, zeta = 2 * np.pi * 2.0, 0.7
    p = np.exp((-zeta * wn + 1j * wn * np.sqrt(1 - zeta**2)) * DT)
    a = [1.0, -2 * p.real, abs(p) ** 2]
    b = [sum(a) / 1.2, 0.2 * sum(a) / 1.2]
    clean = signal.lfilter(b, a, v)
    return clean + np.random.default_rng(seed).normal(scale=np.std(clean) * 10 ** (-1.5), size=u.size)


def _write_trial(folder, *, break_loop3: bool = False, drop_column: str | None = None):
    exc = calibration_excitation(50.0, 40.0, DT)
    theta = _system(exc.u_kpa)
    if break_loop3:
        theta[exc.segment_slice("loop3")][100] = np.nan
    folder.mkdir(parents=True)
    kin = pd.DataFrame({"t": exc.t_s, "seq": np.arange(exc.t_s.size), "target_deg": np.nan,
                        "theta_deg": theta, "u_kpa": exc.u_kpa})
    if drop_column:
        kin = kin.drop(columns=[drop_column])
    kin.to_csv(folder / "kin.tsv", sep="\t", index=False)
    sidecar = {"status": "complete", "reference": {"kind": "calibration", "loops": 4}, "segments": exc.segments}
    (folder / "trial.json").write_text(json.dumps(sidecar), encoding="utf-8")
    return folder


@pytest.fixture(scope="module")
def good_trial(tmp_path_factory):
    return _write_trial(tmp_path_factory.mktemp("session") / "trials" / "002_calib_calibration")


def test_read_calibration_trial_returns_streams_segments_and_hash(good_trial):
    rec = read_calibration_trial(good_trial)
    assert rec.t_s.size == rec.u_kpa.size == rec.theta_deg.size == 14_000
    assert [s["name"] for s in rec.segments] == ["loop1", "loop2", "loop3", "loop4", "chirp"]
    assert rec.sha256 == hashlib.sha256((good_trial / "kin.tsv").read_bytes()).hexdigest()
    assert rec.n_loops == 4


def test_fit_writes_model_file_and_prints_the_table(good_trial, tmp_path, capsys):
    out = tmp_path / "models" / "model.json"
    plots = tmp_path / "plots"
    code = main(["fit", str(good_trial), "--out", str(out), "--plots", str(plots)])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    model_file = read_model_file(out)
    assert set(model_file.models) == set(MODEL_NAMES)
    assert model_file.source_sha256 == hashlib.sha256((good_trial / "kin.tsv").read_bytes()).hexdigest()
    assert model_file.dt_s == DT
    lines = captured.out.splitlines()
    header = lines[0].split()
    assert header[:4] == ["model", "static_map", "nrmse", "vaf_percent"] and "p_poles" in header
    assert [line.split()[0] for line in lines[1:7]] == list(MODEL_NAMES)
    assert f"wrote {out}" in captured.out
    assert sorted(p.name for p in plots.iterdir()) == ["fit_chirp.png", "fit_loops.png"]
    # the table printed is the file's figures
    d3 = next(line for line in lines if line.split()[:1] == ["D3"])
    assert f"{model_file.models['D3'].fit.nrmse:.4f}" in d3


def _table_row(out: str, model: str) -> dict[str, str]:
    lines = out.splitlines()
    header = lines[0].split()
    row = next(line for line in lines if line.split()[:1] == [model])
    n = header.index("p_poles")  # the columns before it hold no spaces
    return dict(zip(header[:n], row.split()[:n], strict=True))


@pytest.mark.parametrize("method", ["swap", "exact", None])
def test_fit_takes_the_s3_inverse_and_shows_both_inverse_errors(good_trial, tmp_path, capsys, method):
    out = tmp_path / "model.json"
    assert main(["fit", str(good_trial), "--out", str(out), *(["--s3-inverse", method] if method else [])]) == 0
    printed = capsys.readouterr().out
    chosen = method or "exact"  # the default is the protocol's default
    model_file = read_model_file(out)
    assert model_file.s3_inverse == chosen
    assert model_file.models["S3"].static["inverse_method"] == model_file.models["D3"].static["inverse_method"]
    for model in ("S3", "D3"):
        row, fit = _table_row(printed, model), model_file.models[model].fit
        assert row["s3_inverse"] == chosen
        assert row["s3_inverse_error_swap_percent"] == f"{fit.s3_inverse_error_swap_percent:.2f}"
        assert row["s3_inverse_error_exact_percent"] == f"{fit.s3_inverse_error_exact_percent:.2f}"
    assert fit.s3_inverse_error_exact_percent < 1e-6 < fit.s3_inverse_error_swap_percent
    row = _table_row(printed, "D1")
    assert (row["s3_inverse"], row["s3_inverse_error_swap_percent"]) == ("-", "-")


def test_the_s3_inverse_choices_are_the_protocols():
    from data_schema.protocol import DEFAULT_S3_INVERSE, S3_INVERSE_METHODS
    from studyrunner.cli import fit

    assert fit.S3_INVERSE_CHOICES == S3_INVERSE_METHODS
    assert fit.DEFAULT_S3_INVERSE == DEFAULT_S3_INVERSE


def test_fit_refuses_an_unknown_s3_inverse(good_trial, tmp_path, capsys):
    with pytest.raises(SystemExit) as info:
        main(["fit", str(good_trial), "--out", str(tmp_path / "m.json"), "--s3-inverse", "newton"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert "--s3-inverse: invalid choice: 'newton'" in err and "swap" in err and "exact" in err
    assert not (tmp_path / "m.json").exists()


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"break_loop3": True}, "loop3: non-finite"),
        ({"drop_column": "theta_deg"}, "missing column(s) ['theta_deg']"),
    ],
)
def test_bad_data_gives_one_stderr_line_exit_2_and_no_file(tmp_path, capsys, kwargs, needle):
    trial = _write_trial(tmp_path / "trial", **kwargs)
    out = tmp_path / "model.json"
    code = main(["fit", str(trial), "--out", str(out), "--plots", str(tmp_path / "plots")])
    captured = capsys.readouterr()
    assert code == 2
    assert captured.out == ""
    err_lines = error_lines(captured.err)
    assert len(err_lines) == 1
    assert err_lines[0].startswith("studyrunner fit: error: ")
    assert needle in err_lines[0]
    assert not out.exists()
    assert not (tmp_path / "plots").exists()


def test_missing_folder_content_is_a_store_error(tmp_path, capsys):
    with pytest.raises(SessionStoreError, match="kin.tsv: not found"):
        read_calibration_trial(tmp_path)
    assert main(["fit", str(tmp_path), "--out", str(tmp_path / "m.json")]) == 2
    assert "not found" in capsys.readouterr().err


def test_trial_json_without_segments_is_rejected(good_trial, tmp_path):
    folder = tmp_path / "t"
    folder.mkdir()
    (folder / "kin.tsv").write_bytes((good_trial / "kin.tsv").read_bytes())
    (folder / "trial.json").write_text(json.dumps({"status": "complete"}), encoding="utf-8")
    with pytest.raises(SessionStoreError, match="has no 'segments' list"):
        read_calibration_trial(folder)


@pytest.mark.slow  # several seconds of wall-clock time: CI runs it (-m slow)
def test_installed_entry_point_knows_the_command():
    done = subprocess.run([sys.executable, "-m", "studyrunner", "fit", "--help"], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0
    assert "--out" in done.stdout and "TRIAL_DIR" in done.stdout


# --- issue 11: outputs never overwrite inputs (item 3), one line for bad plots / absurd data (item 9),
# --- a tracking trial is not a calibration (item 11)


@pytest.fixture
def session(good_trial, tmp_path):
    """A session folder: session.json, the calibration trial, models/models.json."""
    folder = tmp_path / "sub-P01" / "ses-20260101T100000sim"
    trial = folder / "trials" / "002_calib_calibration"
    trial.mkdir(parents=True)
    for name in ("kin.tsv", "trial.json"):
        (trial / name).write_bytes((good_trial / name).read_bytes())
    (folder / "session.json").write_text("{}", encoding="utf-8")
    (folder / "models").mkdir()
    (folder / "models" / "models.json").write_text('{"kept": true}', encoding="utf-8")
    return folder


def _fit_refused(capsys, argv: list[str], needle: str) -> None:
    code = main(["fit", *argv])
    err_lines = error_lines(capsys.readouterr().err)
    assert code == 2
    assert len(err_lines) == 1, err_lines
    assert re.fullmatch(f"studyrunner fit: error: .*{re.escape(needle)}.*", err_lines[0]), err_lines[0]


@pytest.mark.parametrize("force", [False, True])
@pytest.mark.parametrize("target", ["trials/002_calib_calibration/kin.tsv", "trials/002_calib_calibration/trial.json",
                                    "models/models.json", "session.json"])
def test_fit_never_writes_over_a_recording_or_a_session_file(session, capsys, target, force):
    trial = session / "trials" / "002_calib_calibration"
    before = (session / target).read_bytes()
    _fit_refused(capsys, [str(trial), "--out", str(session / target)] + (["--force"] if force else []),
                 "not even with --force")
    assert (session / target).read_bytes() == before


def test_fit_never_writes_over_a_raw_stream_outside_a_session(good_trial, capsys):
    before = (good_trial / "kin.tsv").read_bytes()
    _fit_refused(capsys, [str(good_trial), "--out", str(good_trial / "kin.tsv"), "--force"], "raw recording")
    assert (good_trial / "kin.tsv").read_bytes() == before


def test_fit_into_a_session_folder_needs_force(session, capsys):
    trial, out = session / "trials" / "002_calib_calibration", session / "models" / "refit.json"
    _fit_refused(capsys, [str(trial), "--out", str(out)], "inside the session folder")
    assert not out.exists()
    assert main(["fit", str(trial), "--out", str(out), "--force"]) == 0
    assert set(read_model_file(out).models) == set(MODEL_NAMES)


def test_fit_plots_into_a_session_folder_are_refused(session, tmp_path, capsys):
    trial = session / "trials" / "002_calib_calibration"
    _fit_refused(capsys, [str(trial), "--out", str(tmp_path / "m.json"), "--plots", str(session / "models")],
                 "inside the session folder")
    assert sorted(p.name for p in (session / "models").iterdir()) == ["models.json"]


def test_fit_over_an_existing_file_needs_force(good_trial, tmp_path, capsys):
    out = tmp_path / "model.json"
    out.write_text("earlier", encoding="utf-8")
    _fit_refused(capsys, [str(good_trial), "--out", str(out)], "the file exists")
    assert out.read_text(encoding="utf-8") == "earlier"
    assert main(["fit", str(good_trial), "--out", str(out), "--force"]) == 0
    assert read_model_file(out).dt_s == DT


def test_fit_plots_over_existing_plots_need_force_and_write_no_model(good_trial, tmp_path, capsys):
    plots, out = tmp_path / "plots", tmp_path / "model.json"
    plots.mkdir()
    (plots / "fit_loops.png").write_bytes(b"earlier")
    _fit_refused(capsys, [str(good_trial), "--out", str(out), "--plots", str(plots)], "fit_loops.png: refused")
    assert (plots / "fit_loops.png").read_bytes() == b"earlier"
    assert not out.exists()


def test_fit_plots_pointing_at_a_file_is_one_line(good_trial, tmp_path, capsys):
    plots = tmp_path / "plots.png"
    plots.write_bytes(b"not a folder")
    _fit_refused(capsys, [str(good_trial), "--out", str(tmp_path / "m.json"), "--plots", str(plots), "--force"],
                 "is a file, not a folder")
    assert plots.read_bytes() == b"not a folder"
    assert not (tmp_path / "m.json").exists()


@pytest.mark.slow  # three fresh interpreters that import the analysis stack, about 12 s: CI runs them (-m slow)
@pytest.mark.parametrize(("column", "factor", "needle"), [
    ("theta_deg", 1e300, "beyond the physical bound of +-360"),
    ("u_kpa", 1e300, "beyond the physical bound of +-1000"),
    ("u_kpa", 1e-200, "u_kpa spans only"),
])
def test_fit_on_absurd_values_prints_one_line_and_no_warnings(good_trial, tmp_path, column, factor, needle):
    trial = tmp_path / "trial"
    trial.mkdir()
    kin = pd.read_csv(good_trial / "kin.tsv", sep="\t")
    kin[column] = kin[column] * factor
    kin.to_csv(trial / "kin.tsv", sep="\t", index=False)
    (trial / "trial.json").write_bytes((good_trial / "trial.json").read_bytes())
    done = subprocess.run([sys.executable, "-m", "studyrunner", "fit", str(trial), "--out", str(tmp_path / "m.json")],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    assert len(error_lines(done.stderr)) == 1, done.stderr
    assert needle in done.stderr
    assert not (tmp_path / "m.json").exists()


def test_identification_runs_without_floating_point_warnings(good_trial, tmp_path, recwarn):
    """The warnings numpy raises inside identify on bad data never reach the user (np.errstate + filters)."""
    import warnings

    from studyrunner.storage.calibration_io import fit_calibration_trial

    trial = tmp_path / "trial"
    trial.mkdir()
    kin = pd.read_csv(good_trial / "kin.tsv", sep="\t")
    kin["theta_deg"] = np.where(np.arange(len(kin)) % 2, 300.0, -300.0)
    kin.to_csv(trial / "kin.tsv", sep="\t", index=False)
    (trial / "trial.json").write_bytes((good_trial / "trial.json").read_bytes())
    warnings.simplefilter("always")
    with pytest.raises(Exception, match="saturated"):
        fit_calibration_trial(trial, tmp_path / "m.json")
    assert [w for w in recwarn if issubclass(w.category, RuntimeWarning)] == []


def test_fit_on_a_tracking_trial_says_it_is_not_a_calibration(good_trial, tmp_path, capsys):
    trial = tmp_path / "005_track_dynamic_0.1hz"
    trial.mkdir()
    (trial / "kin.tsv").write_bytes((good_trial / "kin.tsv").read_bytes())
    sidecar = {"status": "complete", "trial": {"kind": "tracking_sine"}, "reference": {"kind": "sine"},
               "segments": []}
    (trial / "trial.json").write_text(json.dumps(sidecar), encoding="utf-8")
    _fit_refused(capsys, [str(trial), "--out", str(tmp_path / "m.json")], "not a calibration trial (trial.kind is")
