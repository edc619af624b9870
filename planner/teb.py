"""Tracking-error bound TEB (paper Sec. V-C, Eq. 21).

``TEB = u(T_UB) / E <= 1``, where ``u`` is an uncertainty measure of the track propagated
``T_UB`` ahead with prediction steps only (the tanker cannot sense) and ``E`` a threshold.

* ``"position"`` (default): ``u = trace(P_pos(tau))`` in m^2 against ``E = r^2`` with ``r``
  the drop-zone radius: "when the tanker arrives, the fire is still inside its footprint".
* ``"trace"`` (literal Eq. 21): ``u = trace(Lambda(tau))`` of the predicted 5x5 innovation
  covariance (angles and fire parameters mixed, so ``E`` has no physical unit).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["teb_position", "teb_trace", "teb_value", "zone_teb"]


def teb_position(target, tau_s: float, radius_m: float) -> float:
    """``trace(P_pos(tau)) / r^2``."""
    fast = getattr(target, "position_cov_trace_at", None)
    tr = fast(tau_s) if fast is not None else float(np.trace(target.position_cov_at(tau_s)))
    return tr / (radius_m * radius_m)


def teb_trace(target, tau_s: float, threshold: float, scout_pose=None) -> float:
    """Literal Eq. 21: ``trace(Lambda(tau)) / E``."""
    return float(np.trace(target.innovation_cov_at(tau_s, scout_pose))) / threshold


def teb_value(target, tau_s: float, config) -> float:
    """The configured TEB form; ``inf`` for a non-finite result (fails the check)."""
    if config.teb_mode == "position":
        v = teb_position(target, tau_s, config.teb_radius_m)
    else:
        v = teb_trace(target, tau_s, config.teb_trace_threshold)
    return v if math.isfinite(v) else math.inf


def zone_teb(targets, tau_s: float, config) -> float:
    """A zone's TEB is its worst member's (every fire of the zone must stay in the footprint)."""
    return max(teb_value(t, tau_s, config) for t in targets)
