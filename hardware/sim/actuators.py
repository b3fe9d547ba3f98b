"""Pouch motors, pressure regulators and air flow (paper Section III-A, Fig. 3d).

Two pouch motors act on the wrist, one per side, each fed by its own Festo
VEAB proportional regulator. The signed input of Section III-A never
pressurises both at once; each side is modelled alike:

* regulator: the outlet pressure (which the regulator's own sensor reports)
  follows the set point as a first-order lag;
* air flow: the pouch pressure follows the outlet pressure through the tube
  and the pouch volume, a first-order lag whose time constant is
  proportional to the pouch volume (isothermal filling through a fixed
  restriction, tau = R C with C proportional to V); this is the slow
  "air-flow" part of the paper's 0.5 Hz low-pass S (Section II-C,
  Mosadegh et al. 2014);
* pouch force: proportional to pressure and to the pouch's projected area,
  falling linearly as the pouch shortens (pouch motors, Niiyama et al. 2015:
  force drops from its blocked value to zero at full contraction); flexing
  the wrist shortens the flexor pouch and lengthens the extensor pouch;
* soft coupling: the textile loop between pouch and hand is compliant and
  the pouch's internal flow damps it, so the transmitted torque follows the
  pouch torque as a first-order lag (the "soft coupling" part of S).

The large pouch is 25 % larger in each dimension (37.5 x 15 mm against
30 x 12 mm): 1.25^2 the force per kPa, 1.25 the stroke and 1.25^3 (about
1.95) the volume, hence the slower regulator and air flow.
"""
from __future__ import annotations

__all__ = ["ActuatorSpec", "ACTUATORS", "actuator_spec", "force_factor", "pouch_torque_nm"]

import math
from dataclasses import dataclass, replace

from ..errors import RigConfigError


@dataclass(frozen=True)
class ActuatorSpec:
    """One pouch-motor pair with its regulators.

    ``torque_per_kpa_nm``: torque about the wrist per kPa at the neutral angle.
    ``contraction_span_deg``: wrist rotation over which a pouch's force falls
    from its neutral value to zero (linear force-contraction law).
    ``max_force_factor``: cap of the force factor on the lengthened side.
    ``regulator_time_constant_s``, ``flow_time_constant_s``,
    ``coupling_time_constant_s``: the three first-order lags above.
    """

    name: str
    torque_per_kpa_nm: float
    contraction_span_deg: float
    max_force_factor: float
    regulator_time_constant_s: float
    flow_time_constant_s: float
    coupling_time_constant_s: float
    pouch_width_mm: float
    pouch_length_mm: float

    def __post_init__(self) -> None:
        for name in ("torque_per_kpa_nm", "contraction_span_deg", "max_force_factor",
                     "regulator_time_constant_s", "flow_time_constant_s", "coupling_time_constant_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise RigConfigError(f"actuator {self.name}: {name} must be > 0, got {value!r}")

    def scaled(self, name: str, linear_scale: float) -> ActuatorSpec:
        """The same design with every pouch dimension times ``linear_scale``."""
        volume = linear_scale**3
        return replace(
            self,
            name=name,
            torque_per_kpa_nm=self.torque_per_kpa_nm * linear_scale**2,
            contraction_span_deg=self.contraction_span_deg * linear_scale,
            regulator_time_constant_s=self.regulator_time_constant_s * volume,
            flow_time_constant_s=self.flow_time_constant_s * volume,
            pouch_width_mm=self.pouch_width_mm * linear_scale,
            pouch_length_mm=self.pouch_length_mm * linear_scale,
        )


_SMALL = ActuatorSpec(
    name="small_pouch",
    # 0.019 N m/kPa: with the relaxed k = 1.5 N m/rad and the hysteresis torque
    # on the loading branch, 30 deg needs about 70 kPa (about 125 kPa with the
    # springs), within the ranges the runner's pressure-range step expects.
    torque_per_kpa_nm=0.019,
    contraction_span_deg=120.0,
    max_force_factor=1.6,
    # Festo VEAB into a small volume: tens of ms.
    regulator_time_constant_s=0.015,
    # 0.16 s with the mechanics gives a pressure-to-angle -3 dB point near 0.8 Hz.
    flow_time_constant_s=0.16,
    coupling_time_constant_s=0.03,
    pouch_width_mm=30.0,
    pouch_length_mm=12.0,
)

ACTUATORS: dict[str, ActuatorSpec] = {
    "small_pouch": _SMALL,
    "large_pouch": _SMALL.scaled("large_pouch", 1.25),
}
"""The two pouch geometries of Section III-A."""


def actuator_spec(name: str) -> ActuatorSpec:
    try:
        return ACTUATORS[name]
    except KeyError:
        raise RigConfigError(f"unknown actuator {name!r} (known: {sorted(ACTUATORS)})") from None


def force_factor(theta_rad: float, spec: ActuatorSpec, side: int) -> float:
    """Linear force-contraction factor of the flexor (``side=+1``) or extensor (``-1``) pouch.

    1 at the neutral angle, 0 once the pouch has shortened by the contraction
    span, capped at ``max_force_factor`` on the lengthened side.
    """
    value = 1.0 - side * theta_rad / math.radians(spec.contraction_span_deg)
    return min(max(value, 0.0), spec.max_force_factor)


def pouch_torque_nm(p_flex_kpa: float, p_ext_kpa: float, theta_rad: float, spec: ActuatorSpec) -> float:
    """Static torque of both pouches at pouch pressures ``p_*`` (>0 flexion)."""
    g = spec.torque_per_kpa_nm
    return g * (p_flex_kpa * force_factor(theta_rad, spec, +1) - p_ext_kpa * force_factor(theta_rad, spec, -1))
