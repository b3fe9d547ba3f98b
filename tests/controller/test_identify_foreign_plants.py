"""identify() on random plants it was not tuned on (controller/identify.py, refine.py, lti.py).

The plants are generated in ``foreign_plants.py``: play-operator (Prandtl-Ishlinskii)
or Bouc-Wen hysteresis, then a second-order P(z) with unit DC gain, complex poles
of 0.5-3 Hz and a zero anywhere in (-0.9, 0.9), recorded with the runner's
calibration excitation, sensor noise, drift and 14-bit encoder quantisation.
References: the true P(z) (``scipy.signal.freqz``), and output-error fits that
are given what identification never has: the true intermediate signal ``v``.

A fast subset runs by default (seed 2, a play plant with 0.64 Hz poles, where the
paper's two-step estimate misses P by 12 % / 15 deg; seed 5, a strong Bouc-Wen plant, where it
misses by 67 % / 39 deg, in the two-step test); ``-m slow`` runs 24 plants, play and Bouc-Wen alternating.
"""
from __future__ import annotations

from functools import cache

import numpy as np
import pytest
from foreign_plants import frequency_errors, random_plant

from controller.identify import identify
from controller.lti import DiscreteTF, fit_output_error
from controller.refine import refine_hammerstein
from controller.static_models import fit_static_map, fit_static_maps

FAST_SEEDS = (2,)  # seed 5 (strong Bouc-Wen) by default too, in the two-step test below
SLOW_SEEDS = tuple(range(24))
GAIN_TOL, PHASE_TOL_DEG = 0.05, 5.0  # D3's P(z) against the truth, 0.1-5 Hz
ZERO_SIDE_MIN = 0.25  # a zero nearer the origin moves P's phase by under 5 deg up to 5 Hz


@cache
def _case(seed: int):
    plant = random_plant(seed)
    rec = plant.recording()
    return plant, rec, identify(rec.t_s, rec.u_kpa, rec.theta_deg, rec.segments)


def _zero(tf: DiscreteTF) -> float:
    return -tf.num[1] / tf.num[0]


def _check_d3(seeds) -> None:
    misses = []
    for seed in seeds:
        plant, _, result = _case(seed)
        gain, phase = frequency_errors(result.models["D3"].plant.num, result.models["D3"].plant.den, plant)
        if not (gain <= GAIN_TOL and phase <= PHASE_TOL_DEG):
            misses.append(f"seed {seed} ({plant.kind}): {100 * gain:.1f} % / {phase:.1f} deg")
    assert misses == [], f"D3 misses 5 % / 5 deg on {misses}"


def _check_zeros(seeds) -> None:
    for seed in seeds:
        plant, _, result = _case(seed)
        for name in ("D1", "D2", "D3"):
            assert abs(_zero(result.models[name].plant)) < 1.0, (seed, name)  # the truth's is inside
        gain, phase = frequency_errors(result.models["D3"].plant.num, result.models["D3"].plant.den, plant)
        if abs(plant.zero) >= ZERO_SIDE_MIN and gain <= GAIN_TOL and phase <= PHASE_TOL_DEG:
            assert np.sign(_zero(result.models["D3"].plant)) == np.sign(plant.zero), seed


def test_output_error_on_the_true_intermediate_signal_recovers_the_plant():
    # the noise is realistic but not what limits identification: given v, P comes back within 1 %
    for seed in FAST_SEEDS:
        plant = random_plant(seed)
        rec = plant.recording()
        chirp = rec.excitation.segment_slice("chirp")
        oe = fit_output_error(rec.v_deg[chirp], rec.theta_deg[chirp], plant.dt)
        gain, phase = frequency_errors(np.asarray(oe.tf.num) / oe.tf.dc_gain(), oe.tf.den, plant)
        assert gain < 0.01 and phase < 2.0, seed


def test_d3_matches_the_plant_within_5_percent_and_5_degrees():
    _check_d3(FAST_SEEDS)


def test_zeros_inside_the_unit_circle_and_d3_zero_on_the_right_side():
    _check_zeros(FAST_SEEDS)


def test_the_two_step_estimate_alone_misses_where_the_refinement_holds():
    # seed 2 (0.64 Hz poles): the loops carry P's lag, so the two-step P is off; refined, it is not.
    # seed 5 (strong Bouc-Wen): the Preisach map's chirp loops are not the plant's, so the two-step
    # P is off by tens of degrees, and so is any P fitted after a map of that class
    for seed, two_step_phase_deg in ((2, 10.0), (5, 30.0)):
        plant = random_plant(seed)
        rec = plant.recording()
        exc = rec.excitation
        spans = [(exc.segment_slice(f"loop{i}").start, exc.segment_slice(f"loop{i}").stop) for i in range(1, 5)]
        chirp = exc.segment_slice("chirp")
        loops = [(rec.u_kpa[a:b], rec.theta_deg[a:b]) for a, b in spans]
        static = fit_static_maps(loops)["S3"]
        args = (rec.u_kpa, rec.theta_deg, spans, (chirp.start, chirp.stop), plant.dt, static,
                lambda lp: fit_static_map("S3", lp))
        two_step = refine_hammerstein(*args, joint=False)
        refined = refine_hammerstein(*args)
        assert not two_step.joint and two_step.chirp is None
        assert frequency_errors(two_step.fit.plant.num, two_step.fit.plant.den, plant)[1] > two_step_phase_deg
        gain, phase = frequency_errors(refined.fit.plant.num, refined.fit.plant.den, plant)
        assert gain < GAIN_TOL and phase < PHASE_TOL_DEG, seed
        assert refined.joint and refined.fit.plant is refined.chirp.plant
        assert refined.fit.plant.dc_gain() == pytest.approx(1.0, abs=1e-12)


def test_inverse_filters_of_the_refined_models_are_usable():
    for seed in FAST_SEEDS:
        _, _, result = _case(seed)
        for name in ("D1", "D2", "D3"):
            inv = result.models[name].inverse
            assert inv.dc_gain() == pytest.approx(1.0, abs=1e-12)
            assert inv.is_stable() and result.models[name].plant.is_stable()
        # S3 and D3 share the refined map (the paper's S3 is D3's static part)
        assert result.models["D3"].static.to_dict() == result.models["S3"].static.to_dict()


@pytest.mark.slow
def test_d3_matches_many_plants():
    _check_d3(SLOW_SEEDS)


@pytest.mark.slow
def test_zeros_on_many_plants():
    _check_zeros(SLOW_SEEDS)
