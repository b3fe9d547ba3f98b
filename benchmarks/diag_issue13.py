"""Issue 13 diagnostics: why the simulated study 2 departs from the paper (see hardware/sim/FINDINGS.md).

Runs the study-2 tracking trials (20 deg triangles, Section V-A) for one simulated
participant on a :class:`~hardware.sim.rig.SimulatedRig` with a virtual clock at
the protocol's 100 Hz, with the models and pressure range that participant's own
dry-run session identified, and logs ``rig.state`` every tick. Per speed the
conditions run in the session's order (none, static, dynamic; dynamic_nolpv at
8 deg/s), ``--trials`` trials each on one rig (the internal model carries over);
the last trial of each condition is measured after the 10 % start transient, as
``analysis.metrics`` does. Reports, per speed and condition:

* mean |tau_interaction| and its change vs none; the rig-side load
  ``L = k_rig theta + b_rig omega + z + J_support theta''`` and the pouch torque
  through the coupling ``tc`` (tau_interaction = L - tc);
* the gain and lag of ``tc`` behind the ideal assist ``(1 - alpha) N^-1(theta)``
  in kPa times the pouch gain, at the triangle's fundamental;
* mean |muscle torque|, the person's learned stiffness ``k_hat`` and RMS tracking error;
* mean |Savitzky-Golay acceleration| of the encoder angle and the power of theta,
  of the command and of the acceleration in 2-8, 8-12 and 12-50 Hz.

What-ifs (diagnostic only, the simulator is not changed): ``--tremor-nm`` adds a
narrow-band 8-12 Hz torque to the person's command (physiological tremor),
``--angle-noise-deg`` white noise on the angle the law sees, ``--deadband-kpa`` a
regulator deadband on the command, ``--flow-tau-s`` and ``--coupling-tau-s`` other time constants of
the air flow and the soft coupling, ``--slew-kpa-s`` a rate limit on the pressure command,
``--flow-max-kpa-s`` choked flow (a rate limit on the pouch pressure itself, after the regulator),
``--flow-knee-kpa`` orifice flow (linear for small pressure drops, as their square root beyond),
``--person FIELD=SCALE ...`` a participant parameter scaled (the person's controller is rebuilt), and
``--k-floor F`` the person's learned stiffness kept above F times the true load. A changed chain is
not re-identified: the session's models stay, so only the static law's numbers stay meaningful.

    python benchmarks/diag_issue13.py SESSION_DIR [--trials 2] [--speeds 8 40 80 120]
"""
from __future__ import annotations

import argparse
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy import signal

from analysis.signals import second_derivative
from controller.hammerstein import load_models
from controller.laws import make_law
from data_schema.model_file import read_model_file
from data_schema.rig import ParticipantTask
from hardware.sim.rig import SimulatedRig
from studyrunner.clock import SimClock
from studyrunner.trajectories import triangle_deg

RATE_HZ = 100.0
AMP_DEG = 20.0
BANDS_HZ = ((0.05, 2.0), (2.0, 8.0), (8.0, 12.0), (12.0, 50.0))


def load_session(session_dir: Path):
    """Models (at the loop's 100 Hz), user pressure range and protocol controller settings of a session."""
    manifest = json.loads((session_dir / "session.json").read_text())
    model_file = read_model_file(session_dir / manifest["models_file"])
    models = load_models(model_file, dt_s=1.0 / RATE_HZ)
    rng = manifest["user_pressure_range_kpa"]
    return manifest["participant_id"], models, (-rng["ext"], rng["flex"])


def _patch_flow(args) -> None:
    """Swap the air-flow lag of ``PlantEngine.advance`` for a nonlinear flow law (what-if only).

    ``--flow-max-kpa-s R``: choked flow, the pouch pressure changes at most R kPa/s.
    ``--flow-knee-kpa D``: orifice flow, the flow rises as the pressure drop d for d << D and
    as sqrt(d) beyond (effective time constant ``tau sqrt(1 + |d|/D)``).
    """
    import inspect
    import textwrap

    from hardware.sim import physics

    src = textwrap.dedent(inspect.getsource(physics.PlantEngine.advance))
    for side in ("f", "e"):
        old = f"pp_{side} += a_flow * (pr_{side} - pp_{side})"
        new = f"d_ = pr_{side} - pp_{side}\n"
        if args.flow_knee_kpa is not None:
            new += f"d_ = d_ / math.sqrt(1.0 + abs(d_) * {1.0 / args.flow_knee_kpa!r})\n"
        new += "d_ *= a_flow\n"
        if args.flow_max_kpa_s is not None:
            r = args.flow_max_kpa_s * 0.001
            new += f"d_ = {r!r} if d_ > {r!r} else (-{r!r} if d_ < -{r!r} else d_)\n"
        new += f"pp_{side} += d_"
        if old not in src:
            raise SystemExit("diag: PlantEngine.advance has no air-flow line to patch")
        indent = next(line[: len(line) - len(line.lstrip())] for line in src.splitlines() if old in line)
        src = src.replace(old, new.replace("\n", "\n" + indent))
    ns: dict = {}
    exec(compile(src, "<patched advance>", "exec"), vars(physics), ns)
    physics.PlantEngine.advance = ns["advance"]


def make_rig(pid: str, clock: SimClock, args) -> SimulatedRig:
    rig = SimulatedRig(participant_id=pid, seed=0, actuator="small_pouch", springs=True,
                       time_source=clock.now, emg_channels=["FCR"])
    if args.flow_tau_s is not None or args.coupling_tau_s is not None:
        act = rig.actuator
        rig.actuator = replace(act, flow_time_constant_s=args.flow_tau_s or act.flow_time_constant_s,
                               coupling_time_constant_s=args.coupling_tau_s or act.coupling_time_constant_s)
        rig._build_engine(0.001, rig.options["neural_step_s"])
    if args.person:
        scales = {k: float(v) for k, v in (item.split("=") for item in args.person)}
        rig.participant = replace(rig.participant, **{k: getattr(rig.participant, k) * v for k, v in scales.items()})
        rig._build_engine(0.001, rig.options["neural_step_s"])
    if args.k_floor is not None:
        ctrl, adapt = rig._controller, rig._controller._adapt
        floor = args.k_floor * ctrl.k_hat / (1.0 + rig.participant.internal_model_error)

        def floored(e, x, v):
            adapt(e, x, v)
            ctrl.k_hat = max(ctrl.k_hat, floor)

        ctrl._adapt = floored
    if args.tremor_nm > 0:
        _add_tremor(rig, args.tremor_nm)
    return rig


def _add_tremor(rig: SimulatedRig, amp_nm: float) -> None:
    """Wrap the person's neural update: add band-limited 8-12 Hz noise torque (physiological tremor)."""
    ctrl = rig._controller
    sos = signal.butter(2, (8.0, 12.0), btype="bandpass", fs=1.0 / ctrl.T, output="sos")
    raw = signal.sosfilt(sos, np.random.default_rng(7).standard_normal(400_000))
    noise = (raw / raw.std() * amp_nm).tolist()
    inner, tf, te, k = ctrl.update, ctrl.tf, ctrl.te, [0]

    def update(t, th, om):
        uf, ue, eq, veq = inner(t, th, om)
        if ctrl.task is ParticipantTask.TRACK:
            k[0] = (k[0] + 1) % len(noise)
            d = noise[k[0]]
            uf, ue = (uf + d / tf, ue) if d > 0 else (uf, ue - d / te)
        return uf, ue, eq, veq

    ctrl.update = update
    rig._engine.controller = ctrl  # engine reads controller.update at each advance()


def run_trial(rig: SimulatedRig, clock: SimClock, law, speed: float, duration_s: float, args, rng):
    """One tracking trial at 100 Hz; returns the logged arrays."""
    rig.cue(None, ParticipantTask.TRACK)
    rig.open()
    t0 = clock.now()
    law.reset()
    rows = []
    u_prev = 0.0
    for i in range(int(duration_s * RATE_HZ)):
        t = i / RATE_HZ
        target = triangle_deg(t, AMP_DEG, speed)
        rig.cue(target, ParticipantTask.TRACK)
        s = rig.read()
        theta_seen = s.theta_deg + (args.angle_noise_deg * rng.standard_normal() if args.angle_noise_deg else 0.0)
        u = law.step(theta_seen, target, t)
        if args.deadband_kpa > 0 and abs(u) < args.deadband_kpa:
            u = 0.0
        if args.slew_kpa_s is not None:
            step = args.slew_kpa_s / RATE_HZ
            u = u_prev + min(max(u - u_prev, -step), step)
        u_prev = u
        rig.command(u)
        st = rig.state
        rows.append((t, target, s.theta_deg, st["theta_deg"], st["omega_dps"], u, st["tau_actuator_nm"],
                     st["tau_interaction_nm"], st["tau_human_nm"], st["tau_hysteresis_nm"], st["k_hat_nm_per_rad"],
                     st["p_flex_pouch_kpa"] - st["p_ext_pouch_kpa"]))
        clock.sleep_until(t0 + (i + 1) / RATE_HZ)
    rig.vent()
    rig.close()
    clock.advance(10.0)
    names = "t target theta theta_true omega u tc tau_int tau_musc z k_hat p_pouch".split()
    return {n: np.array(col) for n, col in zip(names, zip(*rows, strict=True), strict=True)}


def band_power(x: np.ndarray) -> list[float]:
    f, pxx = signal.welch(x - x.mean(), fs=RATE_HZ, nperseg=min(len(x), 512))
    return [float(np.trapezoid(pxx[(f >= lo) & (f < hi)], f[(f >= lo) & (f < hi)])) for lo, hi in BANDS_HZ]


def fundamental(x: np.ndarray, t: np.ndarray, f_hz: float) -> complex:
    return complex(np.mean(x * np.exp(-2j * math.pi * f_hz * t)))


def measure(d: dict, rig: SimulatedRig, law_static, speed: float) -> dict:
    keep = d["t"] >= 0.1 * d["t"][-1]
    eng = rig._engine
    th = np.radians(d["theta_true"])
    acc_true = np.gradient(np.radians(d["omega"]), 1.0 / RATE_HZ)
    load = eng.k_rig * th + rig.rig_spec.damping_nms_per_rad * np.radians(d["omega"]) + d["z"] \
        + rig.rig_spec.support_inertia_kgm2 * acc_true
    law_static.reset()
    ideal = np.array([law_static.step(x, 0.0, 0.0) for x in d["theta"]]) * rig.actuator.torque_per_kpa_nm
    f0 = speed / (4 * AMP_DEG)
    t = d["t"][keep]
    g = fundamental(d["tc"][keep], t, f0) / fundamental(ideal[keep], t, f0)
    acc = second_derivative(d["theta"], RATE_HZ)
    k = keep
    return {
        "tau_int": float(np.mean(np.abs(d["tau_int"][k]))), "load": float(np.mean(np.abs(load[k]))),
        "tc": float(np.mean(np.abs(d["tc"][k]))), "musc": float(np.mean(np.abs(d["tau_musc"][k]))),
        "tc_gain": abs(g), "tc_lag_deg": -math.degrees(np.angle(g)),
        "theta_pp": float(np.ptp(d["theta_true"][k])), "rmse": float(np.sqrt(np.mean((d["theta"] - d["target"])[k] ** 2))),
        "tau_split": periodic_split(d["tau_int"][k], t, f0), "load_split": periodic_split(load[k], t, f0),
        "k_hat": float(d["k_hat"][-1]), "acc": float(np.mean(np.abs(acc[k]))),
        "bp_theta": band_power(d["theta"][k]), "bp_u": band_power(d["u"][k]), "bp_acc": band_power(acc[k]),
    }


def periodic_split(x: np.ndarray, t: np.ndarray, f_hz: float) -> tuple[float, float, float]:
    """RMS of x's fundamental, of its harmonics 2-10 and of the non-periodic rest (whole cycles only)."""
    n_per = int(round(RATE_HZ / f_hz))
    n_cyc = len(x) // n_per
    x = x[len(x) - n_cyc * n_per:] - np.mean(x)
    cyc = x.reshape(n_cyc, n_per).mean(axis=0)
    spec = np.fft.rfft(cyc) / n_per
    fund = float(np.sqrt(2) * abs(spec[1]))
    harm = float(np.sqrt(2 * np.sum(np.abs(spec[2:11]) ** 2)))
    rest = float(np.sqrt(max(np.mean(x**2) - np.mean(cyc**2), 0.0)))
    return fund, harm, rest


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("session", type=Path)
    ap.add_argument("--trials", type=int, default=2)
    ap.add_argument("--speeds", type=float, nargs="+", default=[8, 40, 80, 120])
    ap.add_argument("--tremor-nm", type=float, default=0.0)
    ap.add_argument("--angle-noise-deg", type=float, default=0.0)
    ap.add_argument("--deadband-kpa", type=float, default=0.0)
    ap.add_argument("--flow-tau-s", type=float, default=None)
    ap.add_argument("--coupling-tau-s", type=float, default=None)
    ap.add_argument("--flow-max-kpa-s", type=float, default=None, help="choked flow: pouch pressure rate limit")
    ap.add_argument("--flow-knee-kpa", type=float, default=None, help="orifice flow: sqrt law beyond this drop")
    ap.add_argument("--slew-kpa-s", type=float, default=None, help="rate limit of the pressure command (kPa/s)")
    ap.add_argument("--person", nargs="*", default=[], help="FIELD=SCALE: a participant parameter times SCALE")
    ap.add_argument("--k-floor", type=float, default=None, help="learned stiffness kept above this fraction of the true load")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    if args.flow_max_kpa_s is not None or args.flow_knee_kpa is not None:
        _patch_flow(args)
    pid, models, u_range = load_session(args.session)
    laws = {c: make_law(c, models, alpha=0.3, lpv_gamma=0.83, lpv_lower_deg=5, lpv_upper_deg=10, u_range_kpa=u_range)
            for c in ("none", "static", "dynamic", "dynamic_nolpv")}
    ref_static = make_law("static", models, alpha=0.3, lpv_gamma=0.83, lpv_lower_deg=5, lpv_upper_deg=10,
                          u_range_kpa=(-1e6, 1e6))
    clock, rng = SimClock(), np.random.default_rng(3)
    rig = make_rig(pid, clock, args)
    out = {}
    for speed in args.speeds:
        conds = ["none", "static", "dynamic"] + (["dynamic_nolpv"] if speed == 8 else [])
        for cond in conds:
            for _ in range(args.trials):
                d = run_trial(rig, clock, laws[cond], speed, 30.0 if speed == 8 else 20.0, args, rng)
            out[f"{speed:g}/{cond}"] = m = measure(d, rig, ref_static, speed)
            base = out[f"{speed:g}/none"]["tau_int"]
            print(f"{speed:5g} {cond:14s} |tau_int| {m['tau_int']:.3f} ({100 * (m['tau_int'] / base - 1):+5.0f} %) "
                  f"load {m['load']:.3f} tc {m['tc']:.3f} gain {m['tc_gain']:.2f} lag {m['tc_lag_deg']:5.1f} deg "
                  f"musc {m['musc']:.3f} k_hat {m['k_hat']:.2f} pp {m['theta_pp']:.1f} rmse {m['rmse']:.2f} "
                  f"acc {m['acc']:.1f}", flush=True)
            print("      tau_int rms fund/harm/rest " + "/".join(f"{v:.3f}" for v in m["tau_split"])
                  + "  load " + "/".join(f"{v:.3f}" for v in m["load_split"]), flush=True)
            if speed == 8:
                print("      bands " + " ".join(f"{n}=" + ",".join(f"{v:.2e}" for v in m[f"bp_{n}"])
                                        for n in ("theta", "u", "acc")), flush=True)
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
