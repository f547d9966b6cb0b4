"""Dimensional scaling of the law's parameters: the paper's tuning carried to a real airframe.

The paper flies toy aircraft (slots 1.5 m apart, 2.5 m/s, R_min = 0.5 m) and every default of
`LawParams` is tuned at that scale. Eq 20 is a sum of accelerations, so the law is
dimensionally consistent: with every length multiplied by L and every time by T, each
parameter multiplied by its own dimension (a length by L, a speed by L/T, a gain of 1/s^2 by
1/T^2, ...) gives the same flight, scaled (tests/core/test_scaling.py checks it bit for bit
with L and T powers of two, where every multiplication is exact). A mission for a real
airframe (tens of metres between slots, 15 m/s) names its scale and gets the paper's tuning
carried over instead of retuning forty numbers; its fixed-wing `Limits` are the airframe's
own and are not scaled.

The dimension of each field is written out below (not inferred from its name): eq 7's
delta is per metre (P = (A/2 pi) e^{-delta (dr_max - dr)}, spec D6), the barrier heights b of
eq 9-10 are potentials per unit mass (m^2/s^2, their force is b/c), eq 11's lambda is a
distance per 0.01 s step (a speed) and its persistence a number of 0.01 s steps (a time).
"""

from __future__ import annotations

import dataclasses
import math

from guidance.core.params import EXTRA_DEFAULTS, LawParams

# (power of the length scale, power of the time scale) of every LawParams field
DIMENSIONS: dict[str, tuple[int, int]] = {
    "delta": (-1, 0),
    "k_p": (0, 0),
    "k_p_boost": (0, 0),
    "dr_max_m": (1, 0),
    "ltm_normalize": (0, 0),
    "p_floor": (0, 0),
    "w_cap": (0, 0),
    "tau_p_s": (0, 1),
    "k_a": (0, -2),
    "c1_alpha": (0, 0),
    "c2_alpha": (0, -1),
    "c1_beta": (0, 0),
    "c2_beta": (0, -1),
    "m_s_m": (1, 0),
    "rho0_m": (1, 0),
    "b0_bar": (2, -2),
    "c0_m": (1, 0),
    "d_lim_u_m": (1, 0),
    "rho1_m": (1, 0),
    "b1_bar": (2, -2),
    "c1_m": (1, 0),
    "d_coll_u_m": (1, 0),
    "c1_gamma": (0, -2),
    "c2_gamma": (0, -1),
    "v_ref_m_s": (1, -1),
    "r_goal_m": (1, 0),
    "nav_mode": (0, 0),
    "lambda_w_m": (1, 0),
    "t_w_s": (0, 1),
    "lambda_literal_m": (1, -1),
    "literal_persist_steps": (0, 1),
    "t_esc_min_s": (0, 1),
    "t_esc_max_s": (0, 1),
    "m_a_m": (1, 0),
    "l_b_m": (1, 0),
    "tie_tolerance": (0, 0),
    "f_dis": (0, 0),
    "sep_enabled": (0, 0),
    "sep_d_m": (1, 0),
    "sep_horizon_s": (0, 1),
    "sep_range_m": (1, 0),
    "sep_gain": (0, 0),
    "sep_t_floor_s": (0, 1),
    "sep_a_max_m_s2": (1, -2),
    "sep_tau_s": (0, 1),
    "sep_latch": (0, 0),
    "sep_deadband_m": (1, 0),
    "sep_overtake": (0, 0),
    "sep_trail_m": (1, 0),
    "capture_r_m": (1, 0),
    "e1_keep_side": (0, 0),
    "guard_react_s": (0, 1),
    "e1_gap_ahead": (0, 0),
    "e1_gap_out_of_view": (0, 0),
    "e1_no_turn_back": (0, 0),
    "keep_orbit_r_m": (1, 0),
    "keep_orbit_v_m_s": (1, -1),
    "keep_orbit_wait_s": (0, 1),
    "extra": (0, 0),  # per key, below
}

# The documented tuning knobs of `LawParams.extra` read by formation_law.tick, with the
# defaults it uses when a key is absent: a scaled law must carry the default too, or a
# 1 s hold would stay 1 s at any scale.
EXTRA: dict[str, tuple[tuple[int, int], float | None]] = {
    "frozen_r_m": ((1, 0), None),  # default d_coll_u_m, which is scaled already
    "frozen_look_m": ((1, 0), EXTRA_DEFAULTS["frozen_look_m"]),
    "e1_hold_s": ((0, 1), EXTRA_DEFAULTS["e1_hold_s"]),
    "e1_hold_ratio": ((0, 0), None),  # a ratio of transmissions: the same at any scale
}


def _factor(dim: tuple[int, int], length: float, time: float) -> float:
    return float(length ** dim[0] * time ** dim[1])


def scale_params(params: LawParams, length: float, time: float) -> LawParams:
    """`params` with every length multiplied by `length`, every time by `time` (see module).

    Raises ValueError for a non-positive scale, an unknown `extra` key (its dimension is not
    known, so the scaled law could not be the same law) or a field without a dimension.
    """
    if not (math.isfinite(length) and length > 0.0 and math.isfinite(time) and time > 0.0):
        raise ValueError(f"scale: length and time must be finite and > 0, got {length}, {time}")
    changes: dict[str, object] = {}
    for f in dataclasses.fields(params):
        if f.name not in DIMENSIONS:
            raise ValueError(f"scale: LawParams.{f.name} has no dimension in guidance.core.scaling")
        dim = DIMENSIONS[f.name]
        if dim == (0, 0):
            continue
        value = getattr(params, f.name)
        k = _factor(dim, length, time)
        changes[f.name] = max(1, round(value * k)) if isinstance(value, int) else value * k
    extra: dict[str, float] = {}
    for key, value in params.extra.items():
        if key not in EXTRA:
            raise ValueError(f"scale: LawParams.extra[{key!r}] has no known dimension")
        extra[key] = value * _factor(EXTRA[key][0], length, time)
    for key, (dim, default) in EXTRA.items():
        if key not in extra and default is not None:
            extra[key] = default * _factor(dim, length, time)
    changes["extra"] = extra
    return dataclasses.replace(params, **changes)  # type: ignore[arg-type]
