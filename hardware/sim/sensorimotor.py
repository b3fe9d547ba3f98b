"""The simulated person's sensorimotor controller (paper Section II-B, H = F + B; Section II-C).

Run every neural tick (a few ms) by :class:`~hardware.sim.physics.PlantEngine`;
it returns the muscle excitations and the intended position that the
intrinsic muscle impedance pulls towards. Modes follow
:class:`~data_schema.rig.ParticipantTask`:

* ``track``: the person sees the target after the visual ``reaction_delay_s``
  and extrapolates it with its (low-passed) velocity to the present and a
  muscle time constant ahead (predictive pursuit), but not beyond the range
  the target covered in the last ``_RANGE_MEMORY_S`` seconds (the turning
  points of a repetitive target are anticipated after its first cycle). A jump of the target (a
  target-reaching step or a trial start) is not extrapolated: the offset
  between the intended position and the new target decays along a
  minimum-jerk profile whose duration grows with the distance.
  The torque command is feedforward F through an internal model of the load
  (stiffness, damping, friction and bias) plus feedback B: moderate gains on
  the error between the intended and the felt position and velocity, both
  ``proprioceptive_delay_s`` old, smoothed by ``_FEEDBACK_TAU_S`` (a stiff,
  fast feedback would ring the lightly damped wrist through the delay). Flexor and
  extensor commands are the signed torque's share plus co-contraction, and each
  muscle gets its own signal-dependent motor noise (Harris & Wolpert 1998; Jones,
  Hamilton & Wolpert 2002), so assistance that supplies the torque lowers the
  excitations while co-contraction keeps its noise.
* Adaptation (our choice, after Wolpert & Kawato 1998): the internal model
  learns the net load from the visual tracking error (target and cursor, both
  seen after the reaction delay) by normalised least-mean-squares on
  position, velocity, the sign of velocity (friction, the textile hysteresis)
  and a bias, with time constant ``adaptation_time_s``.
  With positive-feedback assistance the net load falls, the wrist overshoots,
  and the stiffness estimate falls until the overshoot is gone; delayed
  feedback alone would not keep a person stable at 70 % assistance.
  Co-contraction rises with the recent tracking error (Selen et al. 2006).
* ``relaxed`` / ``rest``: no voluntary command, a tiny balanced tone.
* ``mvc_flexion`` / ``mvc_extension``: the hand is held (isometric); the
  agonist ramps to ``mvc_effort`` within ``MVC_RAMP_S`` with a little
  antagonist co-activation.
"""
from __future__ import annotations

__all__ = ["MotorController", "MVC_RAMP_S", "MVC_ANTAGONIST", "MIN_JERK_BASE_S", "MIN_JERK_SPEED_DPS"]

import math
from collections.abc import Iterator

from data_schema.rig import ParticipantTask

from .participant import SimulatedParticipant

MVC_RAMP_S = 1.5
"""Time to ramp up to the maximal effort in an MVC trial."""
MVC_ANTAGONIST = 0.08
"""Antagonist co-activation during an MVC, as a fraction of the agonist's."""
MIN_JERK_BASE_S = 0.3
MIN_JERK_SPEED_DPS = 100.0
"""A reach of D degrees takes ``MIN_JERK_BASE_S + D / MIN_JERK_SPEED_DPS`` seconds."""

_VELOCITY_TAU_S = 0.04          # low-pass of the perceived target velocity
_JUMP_DPS = 600.0               # faster target motion is perceived as a jump
_MAX_PURSUIT_DPS = 400.0        # cap of the extrapolation velocity
_RANGE_MEMORY_S = 12            # seconds of target range the person remembers
_RANGE_MARGIN_RAD = math.radians(0.5)
_FEEDBACK_TAU_S = 0.05          # smoothing of the delayed feedback torque
_ERROR_TAU_S = 1.0              # low-pass of |tracking error| driving co-contraction
_ADAPT_MAX_ERROR_RAD = math.radians(25.0)
_X_REF_RAD = 0.35               # NLMS scale of the position regressor (20 deg)
_V_REF_RPS = 1.0                # ... of the velocity regressor
_NLMS_EPS = 0.1
_B_MAX = 1.5                    # bound of the learned damping (N m s/rad)
_FRICTION_V0_RPS = math.radians(1.0)  # smooth sign of the friction regressor
_COCONTRACTION_CAP = 4.0        # adaptive co-contraction at most this times the baseline
_SQRT_HALF = math.sqrt(0.5)     # the noise floor is shared by the two muscles

_TRACK, _MVC_F, _MVC_E = ParticipantTask.TRACK, ParticipantTask.MVC_FLEXION, ParticipantTask.MVC_EXTENSION


class MotorController:
    """The person's neural controller; ``update`` is called every ``neural_step_s``.

    ``load_stiffness_nm_per_rad``, ``load_damping_nms_per_rad`` and
    ``friction_nm``: the unassisted load the person has learned in training
    (own wrist plus rig); the initial stiffness estimate is off by the
    participant's ``internal_model_error``.
    """

    def __init__(self, participant: SimulatedParticipant, *, neural_step_s: float,
                 load_stiffness_nm_per_rad: float, load_damping_nms_per_rad: float,
                 friction_nm: float, gauss: Iterator[float]):
        p = participant
        self.p = p
        self.T = float(neural_step_s)
        self.gauss = gauss
        self.n_r = max(1, round(p.reaction_delay_s / self.T))
        self.n_p = max(1, round(p.proprioceptive_delay_s / self.T))
        self.L = max(self.n_r, self.n_p) + 2
        self.d_r = self.n_r * self.T
        self.d_p = self.n_p * self.T
        self.lead = p.muscle_time_constant_s
        self.tf, self.te = p.max_flexion_torque_nm, p.max_extension_torque_nm
        self.tone_nm = p.relaxed_tone * min(self.tf, self.te)
        self.theta_rest = math.radians(p.rest_angle_deg)
        self.a_v = 1.0 - math.exp(-self.T / _VELOCITY_TAU_S)
        self.a_e = 1.0 - math.exp(-self.T / _ERROR_TAU_S)
        self.a_fb = 1.0 - math.exp(-self.T / _FEEDBACK_TAU_S)
        self.jump_rad = math.radians(_JUMP_DPS) * self.T
        self.vmax = math.radians(_MAX_PURSUIT_DPS)
        # noise per tick so that the muscle-filtered torque noise has the stated size
        self.noise_scale = math.sqrt(2.0 * p.muscle_time_constant_s / self.T)
        # NLMS step: torque per radian of visual error (closed-loop stiffness) per adaptation time
        k_cl = load_stiffness_nm_per_rad + p.feedback_stiffness_nm_per_rad
        self.mu = self.T * k_cl / p.adaptation_time_s
        self.k_max = 3.0 * load_stiffness_nm_per_rad
        self.k_hat = load_stiffness_nm_per_rad * (1.0 + p.internal_model_error)
        self.b_hat = load_damping_nms_per_rad
        self.f_hat = friction_nm
        self.tau0_hat = -p.stiffness_nm_per_rad * self.theta_rest
        self.task = ParticipantTask.RELAXED
        self.target = math.nan
        self.t_task = 0.0
        self.reset_buffers(0.0)

    def reset_buffers(self, theta_rad: float) -> None:
        """Forget what was seen and felt (a new ``open()``); the internal model is kept."""
        self.th_buf = [theta_rad] * self.L
        self.om_buf = [0.0] * self.L
        self.r_buf = [math.nan] * self.L
        self.int_buf = [theta_rad] * self.L
        self.vint_buf = [0.0] * self.L
        self.tau_fb = 0.0
        self.i = 0
        self.r_prev = math.nan
        self.v_hat = 0.0
        self.plan_t0 = -1.0e9
        self.plan_T = 1.0
        self.plan_offset = 0.0
        self.e_bar_deg = 0.0
        self.hold_off = 0
        # range of the target seen recently, in one-second bins
        self.bin_t = 0.0
        self.bins_lo: list[float] = []
        self.bins_hi: list[float] = []
        self.cur_lo = math.inf
        self.cur_hi = -math.inf
        self.range_lo = -math.inf
        self.range_hi = math.inf

    def set_cue(self, target_rad: float | None, task: ParticipantTask, t_s: float) -> None:
        """What the screen shows from ``t_s`` on (``None``/NaN: no target)."""
        self.target = math.nan if target_rad is None or not math.isfinite(target_rad) else float(target_rad)
        if task != self.task:
            self.task = task
            self.t_task = t_s

    def internal_model(self) -> dict[str, float]:
        return {"k_hat_nm_per_rad": self.k_hat, "b_hat_nms_per_rad": self.b_hat,
                "tau0_hat_nm": self.tau0_hat, "friction_hat_nm": self.f_hat,
                "tracking_error_lp_deg": self.e_bar_deg}

    # the neural tick --------------------------------------------------------
    def update(self, t: float, th: float, om: float) -> tuple[float, float, float, float]:
        L = self.L
        i = self.i = (self.i + 1) % L
        self.th_buf[i] = th
        self.om_buf[i] = om
        self.r_buf[i] = self.target
        task = self.task
        if task is _TRACK:
            return self._track(t, i)
        if task is _MVC_F or task is _MVC_E:
            return self._mvc(t, th)
        self.r_prev = math.nan
        self.e_bar_deg -= self.a_e * self.e_bar_deg
        tone = self.tone_nm
        return tone / self.tf, tone / self.te, self.theta_rest, 0.0

    def _track(self, t: float, i: int) -> tuple[float, float, float, float]:
        L, p = self.L, self.p
        j = (i - self.n_p) % L
        th_p = self.th_buf[j]
        om_p = self.om_buf[j]
        th_est = th_p + self.d_p * om_p
        r_d = self.r_buf[(i - self.n_r) % L]
        seen = r_d == r_d  # not NaN
        if not seen:
            r_d = th_est
        r_prev = self.r_prev
        if seen and (r_prev != r_prev or abs(r_d - r_prev) > self.jump_rad):
            # a jump: plan a minimum-jerk removal of the offset to the new target
            v_old = self.v_hat if r_prev == r_prev else 0.0
            self.v_hat = 0.0
            current = self._intended(t, 0.0, r_prev, v_old)[0] if r_prev == r_prev else th_est
            self.plan_offset = current - r_d
            self.plan_T = MIN_JERK_BASE_S + math.degrees(abs(self.plan_offset)) / MIN_JERK_SPEED_DPS
            self.plan_t0 = t
            self.hold_off = self.n_r + round(self.plan_T / self.T)
        elif seen:
            v = (r_d - r_prev) / self.T
            self.v_hat += self.a_v * (v - self.v_hat)
            if self.v_hat > self.vmax:
                self.v_hat = self.vmax
            elif self.v_hat < -self.vmax:
                self.v_hat = -self.vmax
        self.r_prev = r_d if seen else math.nan
        if seen:
            self._remember_range(t, r_d)
        v_hat = self.v_hat
        pos_now, vel_now = self._intended(t, 0.0, r_d, v_hat)
        pos_ff, vel_ff = self._intended(t, self.lead, r_d, v_hat)
        self.int_buf[i] = pos_now
        self.vint_buf[i] = vel_now
        # delayed feedback on the proprioceptive error, smoothed by the long-latency pathway
        fb = (p.feedback_stiffness_nm_per_rad * (self.int_buf[j] - th_p)
              + p.feedback_damping_nms_per_rad * (self.vint_buf[j] - om_p))
        self.tau_fb += self.a_fb * (fb - self.tau_fb)
        # visual error (target and cursor both seen after the reaction delay) -> adaptation
        e_vis = r_d - self.th_buf[(i - self.n_r) % L] if seen else 0.0
        self.e_bar_deg += self.a_e * (math.degrees(abs(e_vis)) - self.e_bar_deg)
        if self.hold_off > 0:
            self.hold_off -= 1
        elif seen and abs(e_vis) < _ADAPT_MAX_ERROR_RAD:
            self._adapt(e_vis, r_d, v_hat)
        # feedforward through the internal model + delayed feedback
        tau = (self.k_hat * pos_ff + self.b_hat * vel_ff + self.tau0_hat
               + self.f_hat * vel_ff / (abs(vel_ff) + _FRICTION_V0_RPS) + self.tau_fb)
        uf, ue = self._muscle_commands(tau)
        return uf, ue, pos_ff, vel_ff

    def _muscle_commands(self, tau: float) -> tuple[float, float]:
        """Flexor and extensor excitations for the net torque ``tau``: each muscle's command (the signed
        torque's share plus co-contraction) with its own signal-dependent noise, the floor split between
        the two (Harris & Wolpert 1998; Jones, Hamilton & Wolpert 2002), over its strength, within [0, 1]."""
        p = self.p
        cc = p.cocontraction_torque_nm + p.adaptive_cocontraction_nm_per_deg * self.e_bar_deg
        cc_cap = _COCONTRACTION_CAP * p.cocontraction_torque_nm
        if cc > cc_cap:
            cc = cc_cap
        t_f = (tau if tau > 0.0 else 0.0) + cc
        t_e = (-tau if tau < 0.0 else 0.0) + cc
        floor, frac = p.motor_noise_floor_nm * _SQRT_HALF, p.motor_noise_fraction
        t_f += (floor + frac * t_f) * self.noise_scale * next(self.gauss)
        t_e += (floor + frac * t_e) * self.noise_scale * next(self.gauss)
        uf = (t_f if t_f > 0.0 else 0.0) / self.tf
        ue = (t_e if t_e > 0.0 else 0.0) / self.te
        return (1.0 if uf > 1.0 else uf), (1.0 if ue > 1.0 else ue)

    def _adapt(self, e: float, x: float, v: float) -> None:
        """Normalised LMS on the regressors (position, velocity, friction sign, bias)."""
        px, pv = x / _X_REF_RAD, v / _V_REF_RPS
        ps = v / (abs(v) + _FRICTION_V0_RPS)
        step = self.mu * e / (px * px + pv * pv + ps * ps + 1.0 + _NLMS_EPS)
        k_hat = self.k_hat + step * px / _X_REF_RAD
        self.k_hat = 0.0 if k_hat < 0.0 else (self.k_max if k_hat > self.k_max else k_hat)
        b_hat = self.b_hat + step * pv / _V_REF_RPS
        self.b_hat = -_B_MAX if b_hat < -_B_MAX else (_B_MAX if b_hat > _B_MAX else b_hat)
        f_hat = self.f_hat + step * ps
        self.f_hat = 0.0 if f_hat < 0.0 else (1.0 if f_hat > 1.0 else f_hat)
        tau0 = self.tau0_hat + step
        self.tau0_hat = -1.0 if tau0 < -1.0 else (1.0 if tau0 > 1.0 else tau0)

    def _remember_range(self, t: float, r_d: float) -> None:
        """Keep the target's range over the last ``_RANGE_MEMORY_S`` (one-second bins)."""
        if r_d < self.cur_lo:
            self.cur_lo = r_d
        if r_d > self.cur_hi:
            self.cur_hi = r_d
        if t - self.bin_t >= 1.0:
            self.bin_t = t
            self.bins_lo.append(self.cur_lo)
            self.bins_hi.append(self.cur_hi)
            if len(self.bins_lo) > _RANGE_MEMORY_S:
                del self.bins_lo[0], self.bins_hi[0]
            self.cur_lo, self.cur_hi = r_d, r_d
            if len(self.bins_lo) >= 2:
                self.range_lo = min(self.bins_lo) - _RANGE_MARGIN_RAD
                self.range_hi = max(self.bins_hi) + _RANGE_MARGIN_RAD

    def _intended(self, t: float, ahead: float, r_d: float, v_hat: float) -> tuple[float, float]:
        """Intended position and velocity ``ahead`` seconds after ``t``.

        The delayed target extrapolated over the reaction delay plus ``ahead``
        but kept within the range the target has recently covered (a person
        tracking a repetitive target knows where it turns), plus the reach
        offset decaying along a minimum-jerk profile.
        """
        pos = r_d + (self.d_r + ahead) * v_hat
        vel = v_hat
        if pos > self.range_hi and r_d <= self.range_hi:
            pos, vel = self.range_hi, 0.0
        elif pos < self.range_lo and r_d >= self.range_lo:
            pos, vel = self.range_lo, 0.0
        s = (t + ahead - self.plan_t0) / self.plan_T
        if s < 1.0:
            if s < 0.0:
                s = 0.0
            s2 = s * s
            pos += self.plan_offset * (1.0 - s2 * s * (10.0 - 15.0 * s + 6.0 * s2))
            vel -= self.plan_offset * 30.0 * s2 * (1.0 - s) * (1.0 - s) / self.plan_T
        return pos, vel

    def _mvc(self, t: float, th: float) -> tuple[float, float, float, float]:
        p = self.p
        effort = p.mvc_effort * min(1.0, (t - self.t_task) / MVC_RAMP_S)
        effort *= 1.0 + 0.02 * next(self.gauss)
        effort = min(max(effort, 0.0), 1.0)
        anta = MVC_ANTAGONIST * effort
        if self.task is _MVC_F:
            return effort, anta, th, 0.0
        return anta, effort, th, 0.0
