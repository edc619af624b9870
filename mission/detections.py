"""FIRE_DETECTION messages to the estimator, in windows of sim time.

Every ``window_s`` of sim time the detections up to the window's end go to
``estimators.FirespotTracker`` with the poses of the scouts that looked: a track under a
footprint without a detection gets a miss, which is how fires that went out leave the team's
picture. A window is processed half a window late, so detections still in flight are not stale.
"""

from __future__ import annotations

from estimators import Detection, FirespotTracker

from .stats import MissionStats

__all__ = ["DetectionWindows", "detection_from_message"]


def detection_from_message(msg) -> Detection:
    """A FIRE_DETECTION message as the estimator's Detection (sim time from ``time_usec``)."""
    return Detection(
        t_s=msg.time_usec * 1e-6, scout_sysid=int(msg.scout_sysid), scout_e_m=msg.scout_e_m,
        scout_n_m=msg.scout_n_m, scout_u_m=msg.scout_u_m, phi_x_rad=msg.phi_x_rad, phi_y_rad=msg.phi_y_rad,
        r_meas=msg.r_meas, u_meas=msg.u_meas, theta_meas_rad=msg.theta_meas_rad,
        intensity_kw_m=msg.intensity_kw_m, angle_std_rad=msg.angle_std_rad, r_std=msg.r_std,
        u_std=msg.u_std, theta_std_rad=msg.theta_std_rad,
    )


class DetectionWindows:
    def __init__(self, tracker: FirespotTracker, window_s: float, stats: MissionStats):
        self.tracker = tracker
        self.window_s = window_s
        self.stats = stats
        self.pending: list[Detection] = []
        self.window_end = window_s

    def add(self, msg) -> None:
        """One FIRE_DETECTION; a malformed or implausible one is counted and dropped."""
        try:
            det = detection_from_message(msg)
        except (TypeError, ValueError, AttributeError):
            self.stats.bad_detections += 1
            return
        if det.problem() is not None:
            self.stats.bad_detections += 1
            return
        self.stats.detections += 1
        self.pending.append(det)

    def start(self, t_s: float) -> None:
        """The first window ends ``window_s`` after ``t_s``."""
        self.window_end = t_s + self.window_s

    def due(self, t_s: float) -> bool:
        return t_s >= self.window_end + 0.5 * self.window_s  # late detections of the window still arrive

    def flush(self, scout_poses: dict) -> list[tuple[Detection, int | None]]:
        """The window's detections to the tracker; each with the track it went to (None: dropped)."""
        t_end = self.window_end
        dets = [d for d in self.pending if d.t_s <= t_end]
        self.pending = [d for d in self.pending if d.t_s > t_end]
        ids = self.tracker.update(t_end, dets, scout_poses=scout_poses)
        self.window_end = t_end + self.window_s
        return list(zip(dets, ids))
