"""The simulated person: tracking, assistance, EMG, population, determinism.

References are computed here: triangle targets, RMS errors, the passive map
measured from relaxed pressure steps, the RMS a band-limited Gaussian EMG
must have for the plant's activations (sqrt of the sum of the powers).
"""
from __future__ import annotations

import math
import os
import subprocess
import sys

import numpy as np
import pytest

from data_schema.channels import MUSCLES
from data_schema.rig import ParticipantTask
from hardware.errors import RigConfigError
from hardware.sim import SimulatedParticipant, SimulatedRig
from hardware.sim.population import POPULATION, draw_parameters
from hardware.sim.sensorimotor import MVC_ANTAGONIST


class VirtualClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def triangle(frequency_hz: float, amplitude_deg: float):
    def target(t: float) -> float:
        phase = (t * frequency_hz) % 1.0
        return amplitude_deg * (4 * phase if phase < 0.25 else (2 - 4 * phase if phase < 0.75 else 4 * phase - 4))

    return target


def session(participant_id: str, springs: bool = False, **kw):
    clock = VirtualClock()
    rig = SimulatedRig(participant_id=participant_id, springs=springs, time_source=clock, **kw)
    return rig.open(), clock


def run(rig, clock, duration_s, *, task=ParticipantTask.TRACK, target=None, law=None, emg=None, rate_hz=100.0):
    """The runner's loop: read, cue, command, read EMG. Returns (t, target, theta, torque, activations), emg."""
    n = int(round(duration_s * rate_hz))
    t0 = clock.t
    rows, blocks = [], []
    for k in range(n):
        t = k / rate_hz
        clock.t = t0 + t
        sample = rig.read()
        r = target(t) if target else None
        rig.cue(r, task)
        rig.command(law(sample) if law else 0.0)
        state = rig.state
        rows.append((t, np.nan if r is None else r, sample.theta_deg, sample.torque_nm,
                     state["activation_flexor"], state["activation_extensor"]))
        if emg is not None:
            blocks.append(emg.read_available()[1])
    data = np.array(rows).T
    return data, (np.vstack(blocks) if blocks else None)


@pytest.mark.parametrize("participant_id", ["TRK01", "TRK02", "TRK03"])
@pytest.mark.parametrize("springs", [False, True])
def test_tracks_a_half_hertz_triangle_without_assistance(participant_id, springs):
    rig, clock = session(participant_id, springs=springs)
    (t, target, theta, *_), _ = run(rig, clock, 10.0, target=triangle(0.5, 20.0))
    keep = t >= 1.0
    rms = math.sqrt(np.mean((theta[keep] - target[keep]) ** 2))
    assert rms < 4.0, rms
    # the wrist really moved through the range
    assert np.ptp(theta[keep]) > 35.0


def passive_map_deg_per_kpa(participant_id: str) -> float:
    """Slope of the relaxed pressure-to-angle map, from steps of +/-40 and +/-80 kPa (least squares through 0)."""
    pressures, angles = [], []
    for p_kpa in (-80.0, -40.0, 40.0, 80.0):
        rig, clock = session(participant_id, springs=True)
        (_, _, theta, *_), _ = run(rig, clock, 4.0, task=ParticipantTask.RELAXED, law=lambda s, p=p_kpa: p)
        pressures.append(p_kpa)
        angles.append(theta[-1])
    p, a = np.array(pressures), np.array(angles)
    return float(p @ a / (p @ p))


def test_in_phase_assistance_lowers_interaction_torque_and_emg():
    """u = c * theta at a slow 0.1 Hz triangle, c supplying ~70 % of the passive map's pressure."""
    pid = "ASSIST01"
    c = 0.7 / passive_map_deg_per_kpa(pid)
    results = {}
    for name, law in (("none", None), ("assisted", lambda s: c * s.theta_deg)):
        rig, clock = session(pid, springs=True)
        emg = rig.emg().start()
        run(rig, clock, 20.0, target=triangle(0.1, 20.0), law=law)  # the person adapts to the condition
        emg.read_available()
        (t, target, theta, torque, *_), raw = run(rig, clock, 20.0, target=triangle(0.1, 20.0), law=law, emg=emg)
        results[name] = (np.mean(np.abs(torque)), np.sqrt(np.mean(raw**2, axis=0)),
                         math.sqrt(np.mean((theta - target) ** 2)))
    torque_none, emg_none, rms_none = results["none"]
    torque_assist, emg_assist, rms_assist = results["assisted"]
    assert torque_assist < 0.8 * torque_none
    assert np.all(emg_assist < 0.85 * emg_none), (emg_none, emg_assist)
    assert rms_assist < rms_none + 2.0  # still tracks


def test_positive_feedback_assistance_stays_stable_at_faster_speeds():
    pid = "ASSIST02"
    c = 0.7 / passive_map_deg_per_kpa(pid)
    for f in (0.5, 1.0):
        rig, clock = session(pid, springs=True)
        (t, target, theta, *_), _ = run(rig, clock, 12.0, target=triangle(f, 20.0), law=lambda s: c * s.theta_deg)
        last = t >= 6.0
        assert np.max(np.abs(theta[last])) < 45.0
        assert math.sqrt(np.mean((theta[last] - target[last]) ** 2)) < 12.0


def expected_rms(rig, a_flex, a_ext):
    """RMS of envelope * unit noise + electrode noise + hum, per channel, for constant activations."""
    p = rig.participant
    out = []
    for m in MUSCLES:
        own, other = (a_flex, a_ext) if m in ("FCU", "FCR") else (a_ext, a_flex)
        env = p.emg_mvc(m) * (own + p.emg_crosstalk * other)
        out.append(math.sqrt(env**2 + p.emg_noise_rms_mv**2 + (1.5 * p.emg_hum_mv) ** 2 / 2))
    return np.array(out)


def test_emg_rms_follows_activation():
    rig, clock = session("EMG01", springs=True)
    emg = rig.emg().start()
    flexor_rms, checked = [], 0
    for hold_deg in (0.0, 10.0, 20.0, 30.0):
        run(rig, clock, 2.0, target=lambda t, h=hold_deg: h)
        emg.read_available()
        (_, _, _, _, a_f, a_e), raw = run(rig, clock, 2.0, target=lambda t, h=hold_deg: h, emg=emg)
        rms = np.sqrt(np.mean(raw**2, axis=0))
        flexor_rms.append(rms[:2])
        # against the band-limited-noise reference; hum amplitude is drawn in [0.5, 1.5] x emg_hum_mv
        low = expected_rms(rig, a_f.mean(), a_e.mean()) * 0.85 - rig.participant.emg_hum_mv
        high = expected_rms(rig, a_f.mean(), a_e.mean()) * 1.15
        assert np.all((low < rms) & (rms < high)), (hold_deg, rms, low, high)
        checked += 1
    flexor_rms = np.array(flexor_rms)
    assert np.all(np.diff(flexor_rms, axis=0) > 0), flexor_rms
    assert checked == 4


def test_mvc_is_isometric_and_reaches_the_participants_maximum():
    rig, clock = session("MVC01")
    p = rig.participant
    emg = rig.emg().start()
    for task, sign, muscles in ((ParticipantTask.MVC_FLEXION, +1, (0, 1)), (ParticipantTask.MVC_EXTENSION, -1, (2, 3))):
        (t, _, theta, torque, a_f, a_e), raw = run(rig, clock, 5.0, task=task, emg=emg)
        assert np.ptp(theta) < 0.05  # the hand is held
        agonist, antagonist = p.max_flexion_torque_nm, p.max_extension_torque_nm
        if sign < 0:
            agonist, antagonist = antagonist, agonist
        expected = p.mvc_effort * (agonist - MVC_ANTAGONIST * antagonist)  # passive wrist ~0 near neutral
        assert np.max(sign * torque) == pytest.approx(expected, rel=0.08)
        rms = np.sqrt(np.mean(raw[-2000:] ** 2, axis=0))
        for i in muscles:
            assert rms[i] == pytest.approx(p.emg_mvc_rms_mv[i] * p.mvc_effort, rel=0.15)
        run(rig, clock, 2.0, task=ParticipantTask.RELAXED, emg=emg)


def test_relaxed_participant_lets_the_rig_move_the_wrist():
    rig, clock = session("REL01")
    (_, _, theta, torque, a_f, a_e), _ = run(rig, clock, 5.0, task=ParticipantTask.RELAXED, law=lambda s: 50.0)
    assert theta[-1] > 15.0
    assert np.all(a_f < 0.01) and np.all(a_e < 0.01)
    assert torque[-1] < 0  # the relaxed hand resists: it pushes the support towards extension


def test_same_participant_gives_identical_traces_and_different_ones_differ():
    def trace(pid, seed=0):
        rig, clock = session(pid, seed=seed)
        emg = rig.emg().start()
        (t, _, theta, torque, *_), raw = run(rig, clock, 3.0, target=triangle(0.5, 20.0),
                                              law=lambda s: 20.0 * math.sin(s.t), emg=emg)
        return theta, torque, raw

    a, b, c = trace("SAME01"), trace("SAME01"), trace("OTHER01")
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x, y)
    assert not np.array_equal(a[0], c[0])
    assert not np.array_equal(a[2], c[2])
    d = trace("SAME01", seed=1)
    assert not np.array_equal(a[1], d[1])


def test_population_is_deterministic_spread_and_within_bounds():
    people = [SimulatedParticipant.from_population(f"POP{i:02d}") for i in range(40)]
    assert SimulatedParticipant.from_population("POP00") == people[0]
    assert SimulatedParticipant.from_population("POP00", seed=1) != people[0]
    for dist in POPULATION:
        if dist.name.startswith("emg_mvc_rms_mv_"):
            m = MUSCLES.index(dist.name.rsplit("_", 1)[1])
            values = np.array([p.emg_mvc_rms_mv[m] for p in people])
        else:
            values = np.array([getattr(p, dist.name) for p in people])
        assert np.all((values >= dist.low) & (values <= dist.high)), dist.name
        assert np.std(values) > 0, dist.name  # between-person spread
    stiffness = np.array([p.stiffness_nm_per_rad for p in people])
    assert 0.9 < np.median(stiffness) < 1.5


@pytest.mark.slow  # two fresh interpreters, about 6 s: CI runs it (-m slow)
def test_population_does_not_depend_on_pythons_hash_seed():
    code = "from hardware.sim.population import draw_parameters as d; print(repr(sorted(d('HASH01', 3).items())))"
    outputs = set()
    for hash_seed in ("1", "2"):
        env = {**os.environ, "PYTHONHASHSEED": hash_seed}
        outputs.add(subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                                   check=True).stdout)
    assert len(outputs) == 1
    assert outputs.pop().strip() == repr(sorted(draw_parameters("HASH01", 3).items()))


def test_participant_validation_names_the_field():
    with pytest.raises(RigConfigError, match="stiffness_nm_per_rad"):
        SimulatedParticipant("BAD", stiffness_nm_per_rad=-1.0)
    with pytest.raises(RigConfigError, match="emg_mvc_rms_mv"):
        SimulatedParticipant("BAD", emg_mvc_rms_mv=(0.5, 0.5))


def test_raw_emg_is_band_limited_with_a_little_mains_hum():
    from scipy import signal

    rig, clock = session("SPEC01", mains_hz=50.0)
    emg = rig.emg().start()
    _, raw = run(rig, clock, 6.0, task=ParticipantTask.MVC_FLEXION, emg=emg)
    freqs, psd = signal.welch(raw[2 * 1037:, 1], fs=1037.0, nperseg=1024)  # FCR, the agonist
    in_band = psd[(freqs > 40) & (freqs < 400)].mean()
    assert psd[freqs < 8].mean() < 0.05 * in_band
    assert psd[freqs > 500].mean() < 0.1 * in_band
    rig2, clock2 = session("SPEC01", mains_hz=50.0)
    emg2 = rig2.emg().start()
    _, rest = run(rig2, clock2, 8.0, task=ParticipantTask.RELAXED, emg=emg2)
    freqs, psd = signal.welch(rest[:, 0], fs=1037.0, nperseg=2048)
    hum = psd[np.argmin(np.abs(freqs - 50.0))]
    around = psd[(np.abs(freqs - 50.0) > 3) & (np.abs(freqs - 50.0) < 20)].mean()
    assert hum > 5 * around
