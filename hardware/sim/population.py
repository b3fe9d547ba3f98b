"""Seeded population of simulated participants (DESIGN.md "hardware/sim").

Every person-specific parameter of :class:`~hardware.sim.participant.SimulatedParticipant`
is drawn from a documented distribution. Each parameter has its own random
stream, seeded by ``hashlib.sha256`` of ``(participant_id, seed, parameter)``
(never Python's ``hash()``, never a global generator), so a participant is the
same on every machine and adding a parameter does not change the others.

The paper (Section II-C) gives the relaxed human-robot stiffness and damping
(k = 1.5 N m/rad, b = 0.03 N m s/rad, after Charles & Hogan 2011) and the 60 ms
muscle rise time (after Crevecoeur & Scott 2013); the rest comes from the
wrist and motor-control literature named in each entry's ``source``. The
medians of wrist stiffness and damping leave room for the rig's own passive
stiffness and damping (:class:`~hardware.sim.physics.RigSpec`) so that the
relaxed human-robot system matches the paper's k and b.
"""
from __future__ import annotations

__all__ = ["Distribution", "POPULATION", "stream_seed", "draw_parameters", "gaussian_stream"]

import hashlib
import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from data_schema.channels import MUSCLES


def stream_seed(participant_id: str, seed: int, stream: str) -> int:
    """A 64-bit seed from sha256 of ``participant_id``, ``seed`` and a stream name."""
    text = f"{stream}\x1f{participant_id}\x1f{int(seed)}".encode()
    return int.from_bytes(hashlib.sha256(text).digest()[:8], "little")


def gaussian_stream(seed: int, block: int = 4096) -> Iterator[float]:
    """Endless standard-normal floats from a seeded numpy generator, drawn in blocks.

    ``next()`` on it costs far less than ``random.gauss`` in the simulator's hot loops.
    """
    rng = np.random.default_rng(seed)
    while True:
        yield from rng.standard_normal(block).tolist()


@dataclass(frozen=True)
class Distribution:
    """One parameter's between-person distribution.

    ``kind``: ``lognormal`` (``center`` is the median, ``spread`` the geometric
    standard deviation), ``normal`` (mean, standard deviation) or ``uniform``
    (``center`` +/- ``spread``). Draws are clipped to ``[low, high]``.
    """

    name: str
    kind: str
    center: float
    spread: float
    low: float
    high: float
    source: str

    def draw(self, rng: np.random.Generator) -> float:
        if self.kind == "lognormal":
            value = self.center * math.exp(math.log(self.spread) * rng.standard_normal())
        elif self.kind == "normal":
            value = self.center + self.spread * rng.standard_normal()
        elif self.kind == "uniform":
            value = self.center + self.spread * (2.0 * rng.random() - 1.0)
        else:  # pragma: no cover - the table below is fixed
            raise ValueError(f"unknown distribution kind {self.kind!r}")
        return float(min(max(value, self.low), self.high))


_CH = "Charles & Hogan 2011 (paper ref.): relaxed wrist FE dynamics dominated by stiffness"

POPULATION: tuple[Distribution, ...] = (
    # passive wrist
    Distribution("stiffness_nm_per_rad", "lognormal", 1.2, 1.25, 0.6, 2.5,
                 _CH + "; median 1.2 plus the rig's 0.3 gives the paper's k = 1.5 N m/rad"),
    Distribution("damping_nms_per_rad", "lognormal", 0.025, 1.25, 0.012, 0.05,
                 _CH + "; median 0.025 plus the rig's 0.005 gives the paper's b = 0.03 N m s/rad"),
    Distribution("inertia_kgm2", "lognormal", 0.0020, 1.2, 0.0012, 0.0035,
                 "hand about the FE axis, of the order of the anthropometric values in Charles & Hogan 2011"),
    Distribution("rest_angle_deg", "normal", 0.0, 3.0, -8.0, 8.0,
                 "passive equilibrium near neutral; the paper's S2 map has a free equilibrium"),
    # muscles
    Distribution("max_flexion_torque_nm", "lognormal", 9.0, 1.3, 4.0, 18.0,
                 "isometric wrist flexion strength of healthy adults, order 5-15 N m"),
    Distribution("extension_to_flexion_strength", "normal", 0.65, 0.08, 0.45, 0.85,
                 "wrist extensors are weaker than flexors, roughly two thirds"),
    Distribution("muscle_rise_time_s", "normal", 0.060, 0.006, 0.045, 0.080,
                 "paper Section II-C: 60 ms rise of the muscle low-pass L"),
    Distribution("activation_stiffness_nm_per_rad", "lognormal", 5.0, 1.3, 2.0, 10.0,
                 "intrinsic stiffness grows with activation (Winters 1988, paper ref.)"),
    Distribution("activation_damping_nms_per_rad", "lognormal", 0.08, 1.3, 0.03, 0.2,
                 "intrinsic damping grows with activation (Winters 1988, paper ref.)"),
    Distribution("relaxed_tone", "uniform", 0.006, 0.003, 0.002, 0.01,
                 "resting tone of a relaxed forearm, below 1 % MVC"),
    Distribution("cocontraction_torque_nm", "lognormal", 0.15, 1.4, 0.05, 0.5,
                 "baseline co-contraction while tracking, a few % MVC"),
    Distribution("adaptive_cocontraction_nm_per_deg", "lognormal", 0.01, 1.4, 0.003, 0.03,
                 "impedance rises with tracking error (Selen et al. 2006, paper ref.)"),
    # sensorimotor control
    Distribution("reaction_delay_s", "uniform", 0.125, 0.025, 0.10, 0.15,
                 "visuomotor reaction delay of 100-150 ms"),
    Distribution("proprioceptive_delay_s", "uniform", 0.055, 0.01, 0.045, 0.065,
                 "long-latency feedback of about 50 ms (Crevecoeur & Scott 2013, paper ref.)"),
    Distribution("feedback_stiffness_nm_per_rad", "lognormal", 1.0, 1.3, 0.4, 2.0,
                 "moderate delayed position feedback; the paper's K_p = 50 is an undelayed idealisation"),
    Distribution("feedback_damping_nms_per_rad", "lognormal", 0.03, 1.3, 0.012, 0.06,
                 "delayed velocity feedback"),
    Distribution("internal_model_error", "normal", 0.0, 0.1, -0.3, 0.3,
                 "relative error of the person's initial load-stiffness estimate"),
    Distribution("adaptation_time_s", "lognormal", 1.5, 1.3, 0.8, 3.0,
                 "internal-model adaptation to a changed load within seconds of tracking (Wolpert & Kawato 1998)"),
    Distribution("motor_noise_fraction", "uniform", 0.0225, 0.0075, 0.015, 0.03,
                 "signal-dependent motor noise of each muscle's command, force CV of a few % (Harris & Wolpert "
                 "1998; Jones, Hamilton & Wolpert 2002); with co-contraction the unassisted net-torque noise is "
                 "that of a 3 % CV of the net torque"),
    Distribution("motor_noise_floor_nm", "uniform", 0.005, 0.002, 0.003, 0.007,
                 "physiological tremor floor"),
    Distribution("mvc_effort", "uniform", 0.95, 0.05, 0.9, 1.0,
                 "fraction of true maximum reached in an MVC trial"),
    # surface EMG (Section V-A: Trigno at 1037 Hz on FCU, FCR, ECU, ECR)
    *(
        Distribution(f"emg_mvc_rms_mv_{m}", "lognormal", 0.55, 1.35, 0.25, 1.2,
                     "surface EMG RMS at MVC of forearm muscles, about 0.3-1 mV")
        for m in MUSCLES
    ),
    Distribution("emg_crosstalk", "uniform", 0.06, 0.03, 0.03, 0.09,
                 "crosstalk of the antagonist group into each electrode, a few %"),
    Distribution("emg_noise_rms_mv", "uniform", 0.005, 0.002, 0.003, 0.007,
                 "electrode and amplifier noise of a few uV RMS"),
    Distribution("emg_hum_mv", "uniform", 0.003, 0.002, 0.001, 0.005,
                 "residual mains hum of a few uV"),
)
"""The population table; ``draw_parameters`` draws every entry."""


def draw_parameters(participant_id: str, seed: int = 0) -> dict[str, float]:
    """One value per :data:`POPULATION` entry, deterministic in ``(participant_id, seed)``."""
    values = {}
    for dist in POPULATION:
        rng = np.random.default_rng(stream_seed(participant_id, seed, "param:" + dist.name))
        values[dist.name] = dist.draw(rng)
    return values
