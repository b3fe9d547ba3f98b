"""Physics of the simulated rig, checked against references computed here.

Static balance: solved with scipy's brentq from the model's parameters.
Bandwidth: measured from sine responses by lock-in demodulation.
Hysteresis: loop areas by the shoelace formula.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from data_schema.rig import ParticipantTask
from hardware.sim import SimulatedParticipant, SimulatedRig
from hardware.sim.actuators import ACTUATORS
from hardware.sim.physics import RigSpec


class VirtualClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def drive_relaxed(rig: SimulatedRig, clock: VirtualClock, duration_s: float, u_of_t, rate_hz: float = 100.0):
    """Relaxed participant, signed pressure ``u_of_t(t)``; returns arrays t, u, theta_meas, theta_true."""
    n = int(round(duration_s * rate_hz))
    t0 = clock.t
    out = np.empty((n, 4))
    for k in range(n):
        t = k / rate_hz
        clock.t = t0 + t
        sample = rig.read()
        rig.cue(None, ParticipantTask.RELAXED)
        u = u_of_t(t)
        rig.command(u)
        out[k] = (t, u, sample.theta_deg, rig.state["theta_deg"])
    return out.T


def make_rig(participant=None, **kw):
    clock = VirtualClock()
    rig = SimulatedRig(participant=participant or SimulatedParticipant("TEST"), time_source=clock,
                       sensor_noise=False, **kw)
    return rig.open(), clock


def static_angle_deg(person, actuator, springs, p_kpa, hysteresis_nm):
    """Angle where pouch torque balances the person's and the rig's stiffness plus the hysteresis torque."""
    spec, act = RigSpec(), ACTUATORS[actuator]
    # relaxed tone: balanced torque tone*min(Tf, Te) on both sides -> extra stiffness about the rest angle
    tone_nm = person.relaxed_tone * min(person.max_flexion_torque_nm, person.max_extension_torque_nm)
    s = tone_nm / person.max_flexion_torque_nm + tone_nm / person.max_extension_torque_nm
    k_person = person.stiffness_nm_per_rad + person.activation_stiffness_nm_per_rad * s
    k_rig = spec.stiffness_nm_per_rad + (spec.spring_stiffness_nm_per_rad if springs else 0.0)
    rest = math.radians(person.rest_angle_deg)
    span = math.radians(act.contraction_span_deg)

    def balance(theta):
        pouch = act.torque_per_kpa_nm * p_kpa * (1.0 - theta / span)  # linear force-contraction law
        return pouch - k_person * (theta - rest) - k_rig * theta - hysteresis_nm

    return math.degrees(brentq(balance, -0.5, 1.2))


@pytest.mark.parametrize("springs", [False, True])
@pytest.mark.parametrize("actuator", ["small_pouch", "large_pouch"])
def test_pressure_step_settles_where_the_stiffness_says(actuator, springs):
    person = SimulatedParticipant("TEST", rest_angle_deg=2.0)
    z_max = RigSpec().hysteresis_max_nm
    p_kpa = 60.0
    # slow monotonic loading: the hysteresis torque saturates at +z_max
    rig, clock = make_rig(person, actuator=actuator, springs=springs)
    drive_relaxed(rig, clock, 10.0, lambda t: p_kpa * min(1.0, t / 4.0))
    loading = static_angle_deg(person, actuator, springs, p_kpa, z_max)
    state = rig.state
    assert state["theta_deg"] == pytest.approx(loading, abs=0.05)
    assert abs(state["omega_dps"]) < 0.05
    assert state["p_flex_pouch_kpa"] == pytest.approx(p_kpa, rel=1e-3)
    assert state["p_ext_pouch_kpa"] == pytest.approx(0.0, abs=1e-6)
    sample = rig.read()  # the encoder reports it to within half a 14-bit step
    assert abs(sample.theta_deg - state["theta_deg"]) <= 360.0 / 16384 / 2 + 1e-9
    # a step rings the wrist a little, so it settles inside the hysteresis band, at the
    # balance of the friction torque it ended with
    rig, clock = make_rig(person, actuator=actuator, springs=springs)
    drive_relaxed(rig, clock, 8.0, lambda t: p_kpa)
    state = rig.state
    unloading = static_angle_deg(person, actuator, springs, p_kpa, -z_max)
    assert loading - 0.01 <= state["theta_deg"] <= unloading
    assert state["theta_deg"] == pytest.approx(
        static_angle_deg(person, actuator, springs, p_kpa, state["tau_hysteresis_nm"]), abs=0.05)
    rig.close()


def test_relaxed_sizing_pressures_for_30_deg():
    """What the runner's pressure-range step relies on: +/-30 deg at 40-90 kPa, 60-140 kPa with springs."""
    for springs, (low, high) in ((False, (40.0, 90.0)), (True, (60.0, 140.0))):
        for side in (+1, -1):
            rig, clock = make_rig(SimulatedParticipant.from_population("SIZE01"), springs=springs)
            _, u, theta, _ = drive_relaxed(rig, clock, 15.0, lambda t, s=side: s * 10.0 * t)  # 10 kPa/s
            reached = np.flatnonzero(side * theta >= 30.0)
            assert reached.size, f"springs={springs} side={side}: 30 deg not reached"
            p_at_30 = abs(u[reached[0]])
            assert low <= p_at_30 <= high, (springs, side, p_at_30)


def sine_response(actuator: str, frequency_hz: float, amplitude_kpa: float = 40.0):
    rig, clock = make_rig(actuator=actuator)
    cycles = 4 if frequency_hz < 0.2 else 6
    duration = cycles / frequency_hz + 1.0 / frequency_hz
    t, _, _, theta = drive_relaxed(rig, clock, duration,
                                   lambda t: amplitude_kpa * math.sin(2 * math.pi * frequency_hz * t), rate_hz=200.0)
    keep = t >= duration - cycles / frequency_hz  # whole cycles after the first one
    w = 2 * math.pi * frequency_hz * t[keep]
    a = 2 * np.mean(theta[keep] * np.sin(w))
    b = 2 * np.mean(theta[keep] * np.cos(w))
    return math.hypot(a, b), math.degrees(math.atan2(b, a))


def minus_3db_hz(actuator: str) -> float:
    reference, _ = sine_response(actuator, 0.05)
    freqs = [0.2, 0.3, 0.4, 0.5, 0.6, 0.8, 1.0, 1.25, 1.6]
    gains_db = [20 * math.log10(sine_response(actuator, f)[0] / reference) for f in freqs]
    for i in range(len(freqs) - 1):
        (f0, g0), (f1, g1) = (freqs[i], gains_db[i]), (freqs[i + 1], gains_db[i + 1])
        if g0 >= -3.0 > g1:
            return f0 + (f1 - f0) * (g0 + 3.0) / (g0 - g1)
    raise AssertionError(f"{actuator}: no -3 dB crossing in {gains_db} at {freqs}")


@pytest.mark.slow  # sine responses of both pouches at many frequencies, about 10 s: CI runs it (-m slow)
def test_large_pouch_has_lower_measured_bandwidth():
    small = minus_3db_hz("small_pouch")
    large = minus_3db_hz("large_pouch")
    assert 0.6 <= small <= 1.1, small
    assert 0.35 <= large <= 0.65, large
    assert large < 0.8 * small
    # and it lags more at 1 Hz
    _, phase_small = sine_response("small_pouch", 1.0)
    _, phase_large = sine_response("large_pouch", 1.0)
    assert phase_large < phase_small - 10.0


def shoelace(x: np.ndarray, y: np.ndarray) -> float:
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def concentric_loop_areas(period_s: float, peak_kpa: float = 70.0, fractions=(1.0, 0.75, 0.5, 0.25)):
    """Signed pressure triangles -P..+P (major loop, then minor loops), relaxed participant."""
    rig, clock = make_rig(SimulatedParticipant.from_population("HYST01"))

    def u(t):
        k = int(t // period_s)
        if k >= len(fractions):
            return 0.0
        phase = (t - k * period_s) / period_s
        tri = 4 * phase if phase < 0.25 else (2 - 4 * phase if phase < 0.75 else 4 * phase - 4)
        return peak_kpa * fractions[k] * tri

    rate = max(20.0, 4000.0 / period_s)  # commands faster than the 100 ms watchdog
    t, uu, theta, _ = drive_relaxed(rig, clock, period_s * len(fractions), u, rate_hz=rate)
    areas = []
    for k in range(len(fractions)):
        m = (t >= k * period_s) & (t < (k + 1) * period_s)
        areas.append(shoelace(uu[m], theta[m]))
    return np.array(areas)


@pytest.mark.slow  # several seconds of wall-clock time: CI runs it (-m slow)
def test_hysteresis_loops_are_rate_independent_and_counter_clockwise():
    """Loop area in the (input pressure, angle) plane hardly changes when the loops are 10x slower.

    Direction: on the loading branch the textile friction (Bouc-Wen torque)
    opposes the motion, so the angle lags below the unloading branch at the
    same pressure: rising along the bottom, returning along the top, the loop
    in (u_kpa on x, theta_deg on y) runs counter-clockwise (positive shoelace
    area). The small remaining change is the linear air-flow lag, whose area
    shrinks with the loop frequency while the hysteresis area does not.
    """
    base = concentric_loop_areas(60.0)
    slow = concentric_loop_areas(600.0)
    assert np.all(slow > 0) and np.all(base > 0)  # counter-clockwise
    ratio = base / slow
    assert np.all(np.abs(ratio - 1.0) < 0.10), ratio
    # the loops are real hysteresis, not a line: the major loop spans a sizeable width
    assert slow[0] > 0.1 * (2 * 70.0) * 50.0
    # concentric: smaller excitation, smaller loop
    assert np.all(np.diff(slow) < 0)


def test_hard_stop_holds_and_is_flagged():
    from data_schema.rig import RigFlag

    rig, clock = make_rig(rig_spec={"joint_limit_deg": 40.0})
    drive_relaxed(rig, clock, 6.0, lambda t: 200.0)
    sample = rig.read()
    stop = RigSpec(joint_limit_deg=40.0)
    # beyond the stop the pouch torque is held by the stop's stiffness
    assert 40.0 < sample.theta_deg < 40.0 + math.degrees(1.5 / stop.stop_stiffness_nm_per_rad)
    assert sample.flags & RigFlag.JOINT_LIMIT
    drive_relaxed(rig, clock, 3.0, lambda t: 0.0)
    assert not rig.read().flags & RigFlag.JOINT_LIMIT
