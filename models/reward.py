"""The team's reward, written once: the paper's normalised, discounted extinguishing reward.

Paper Sec. IV-C: "only an instant reward r_t is given on time t, when a target's task has been
extinguished ... proportional to the features of the target (e.g. a firespot's heat intensity).
Thus, the total amount of reward is fixed when the initial state is given". Here (docs/PAPER.md,
"the reward" row, has the decision and why):

* An initial spot k is worth ``V_k = 100 I0_k / sum_j I0_j`` over the initial spots j (those
  ignited with no parent), so one episode's undiscounted total is at most 100.
* A spot created by spotting takes ``f / (1 + f)`` of its parent's *remaining* value
  (``f`` = ``[fire] spotting_intensity_fraction``; the child starts at ``f`` times its parent's
  intensity, so this is the child's share of the pair's intensity at that instant); the parent
  keeps ``1 / (1 + f)``. The total stays 100.
* When retardant puts a spot out (an ``out`` whose cause is ``"retardant"``) the team earns the
  spot's value at that time ``t`` as one impulse, discounted by ``gamma^t`` (``gamma`` per sim
  second, ``[mission] gamma_per_s``). A natural burn-out (cause ``"decay"``) earns nothing and
  its value is gone. A spot id earns at most once: an ``out`` of a spot already out, or a second
  ``ignite`` of a known id (a re-ignition; the world never does this, a burnt cell cannot
  re-ignite), adds nothing.
* ``drop`` events earn nothing; they only name the cause of an ``out`` that carries none
  (an ``out`` at the time of a drop on that spot is a retardant kill).

So the undiscounted total is exactly 100 when the team puts every spot out with retardant.

Input: a plain, time-ordered event history, :class:`RewardEvent` (convert world events with
:func:`from_world_event`, the referee's TRUTH_EVENT payloads with :func:`truth_history`). The
initial spots' ignites come first (all at t = 0); the value is normalised at the first other
event. :class:`RewardLedger` is the same rule fed one event at a time (the learning environment
uses it that way); :func:`reward_impulses` and :func:`discounted_reward` run it over a whole list.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import NamedTuple

__all__ = [
    "CAUSE_RETARDANT",
    "CAUSE_DECAY",
    "REWARD_TOTAL",
    "RewardEvent",
    "Impulse",
    "RewardRule",
    "RewardLedger",
    "parse_detail",
    "from_world_event",
    "from_truth_event",
    "truth_history",
    "reward_impulses",
    "discounted_sum",
    "discounted_reward",
    "discounted_reward_curve",
]

REWARD_TOTAL = 100.0  # one episode's undiscounted total when every spot is put out
CAUSE_RETARDANT = "retardant"
CAUSE_DECAY = "decay"


@dataclass(frozen=True)
class RewardEvent:
    """One entry of a reward history.

    ``kind``: ``"ignite"`` (``parent`` = the spot it was spotted from, -1 for an initial spot;
    ``intensity_kw_m`` = its initial intensity I0), ``"out"`` (``cause`` = ``"retardant"``,
    ``"decay"``, or ``""`` when unknown) or ``"drop"`` (retardant hit this spot).
    """

    t_s: float
    kind: str
    spot_id: int
    parent: int = -1
    intensity_kw_m: float = 0.0
    cause: str = ""


class Impulse(NamedTuple):
    t_s: float
    spot_id: int
    reward: float  # undiscounted, of REWARD_TOTAL


@dataclass(frozen=True)
class RewardRule:
    """The scenario's two numbers the reward needs."""

    gamma_per_s: float
    spotting_fraction: float

    @classmethod
    def from_scenario(cls, scenario) -> RewardRule:
        return cls(float(scenario.mission.gamma_per_s), float(scenario.fire.spotting_intensity_fraction))


def parse_detail(kind: str, detail: str) -> tuple[int, str]:
    """``(parent, cause)`` from a world event's ``detail`` (models.world.FireEvent, TRUTH_EVENT):
    ignite ``"initial"`` | ``"spotting:<parent id>"``; out ``"retardant"`` | ``"decay"``."""
    detail = detail or ""
    if kind == "ignite":
        if detail.startswith("spotting:"):
            return int(detail.split(":", 1)[1]), ""
        return -1, ""
    if kind == "out":
        return -1, detail if detail in (CAUSE_RETARDANT, CAUSE_DECAY) else ""
    return -1, ""


def from_world_event(ev) -> RewardEvent:
    """A :class:`models.world.FireEvent` (or anything with its fields) as a reward event."""
    parent, cause = parse_detail(ev.kind, ev.detail)
    return RewardEvent(float(ev.t_s), ev.kind, int(ev.spot_id), parent, float(ev.intensity_kw_m), cause)


def from_truth_event(obj: dict) -> RewardEvent | None:
    """A TRUTH_EVENT payload (contracts.topics) as a reward event; None for ``all_found`` /
    ``all_out`` and for entries without a spot id or time."""
    kind, sid, t = obj.get("kind"), obj.get("spot_id"), obj.get("t")
    if kind not in ("ignite", "out", "drop") or not isinstance(sid, int) or not isinstance(t, (int, float)):
        return None
    detail = obj.get("detail")
    parent, cause = parse_detail(kind, detail if isinstance(detail, str) else "")
    i = obj.get("intensity_kw_m")
    return RewardEvent(float(t), kind, sid, parent, float(i) if isinstance(i, (int, float)) else 0.0, cause)


def truth_history(events: Iterable[dict], fires_first_seen: Iterable[tuple[float, dict]] = ()) -> list[RewardEvent]:
    """The reward history of a SITL run from the referee's TRUTH_EVENT payloads.

    ``fires_first_seen``: ``(t, fire)`` with a TRUTH_FIRES fire entry (``id``, ``parent``,
    ``initial_intensity_kw_m``) at the first snapshot that held it. A spot that is there but has
    no ``ignite`` event (the log or the subscriber started late) gets a stand-in ignite: an
    initial one (parent -1) before everything else, a spotted one at the time it was first seen.
    """
    hist = [e for e in (from_truth_event(o) for o in events) if e is not None]
    ignited = {e.spot_id for e in hist if e.kind == "ignite"}
    first, later = [], []
    for t, f in fires_first_seen:
        sid = f.get("id")
        if not isinstance(sid, int) or sid in ignited:
            continue
        ignited.add(sid)
        parent = f.get("parent")
        parent = parent if isinstance(parent, int) else -1
        i0 = f.get("initial_intensity_kw_m")
        i0 = float(i0) if isinstance(i0, (int, float)) else 0.0
        if parent < 0:
            first.append(RewardEvent(-math.inf, "ignite", sid, -1, i0))
        else:
            later.append(RewardEvent(float(t), "ignite", sid, parent, i0))
    if not first and not later:
        return hist
    merged = sorted(later + hist, key=lambda e: e.t_s)  # stable: a stand-in goes before a real event at its time
    return sorted(first, key=lambda e: e.spot_id) + merged


class RewardLedger:
    """The reward rule, one event at a time: ``feed(event)`` returns the impulse it earned, if any.

    ``value`` holds every live spot's current share of 100 once the first non-initial event has
    been fed (the initial spots' share needs all of them)."""

    def __init__(self, spotting_fraction: float):
        self.f = float(spotting_fraction)
        self._i0: dict[int, float] = {}
        self.value: dict[int, float] | None = None
        self.known: set[int] = set()
        self.impulses: list[Impulse] = []
        self._drop_t: dict[int, float] = {}

    @property
    def initial_ids(self) -> list[int]:
        return list(self._i0)

    def _normalise(self) -> dict[int, float]:
        if self.value is None:
            tot = sum(self._i0.values()) or 1.0
            self.value = {sid: REWARD_TOTAL * v / tot for sid, v in self._i0.items()}
        return self.value

    def share(self, spot_id: int) -> float:
        """The spot's current value (0 once it is out); ends the initial spots' ignites."""
        return self._normalise().get(spot_id, 0.0)

    def feed(self, ev: RewardEvent) -> Impulse | None:
        sid = ev.spot_id
        if ev.kind == "ignite":
            if sid in self.known:
                return None  # a re-ignition (or a repeated event) of a known spot: no new value
            self.known.add(sid)
            if ev.parent < 0:
                if self.value is not None:
                    raise ValueError(f"initial spot {sid} ignites at t={ev.t_s} after the episode started")
                self._i0[sid] = float(ev.intensity_kw_m)
                return None
            value = self._normalise()
            share = value.get(ev.parent, 0.0) * self.f / (1.0 + self.f)
            value[ev.parent] = value.get(ev.parent, 0.0) - share
            value[sid] = share
            return None
        value = self._normalise()
        if ev.kind == "drop":
            self._drop_t[sid] = ev.t_s
            return None
        if ev.kind != "out":
            return None
        cause = ev.cause or (CAUSE_RETARDANT if self._drop_t.get(sid) == ev.t_s else CAUSE_DECAY)
        r = value.pop(sid, 0.0)
        if cause == CAUSE_RETARDANT and r > 0.0:
            imp = Impulse(ev.t_s, sid, r)
            self.impulses.append(imp)
            return imp
        return None

    def feed_all(self, events: Iterable[RewardEvent]) -> list[Impulse]:
        out = []
        for ev in events:
            imp = self.feed(ev)
            if imp is not None:
                out.append(imp)
        return out


def reward_impulses(events: Iterable[RewardEvent], spotting_fraction: float) -> list[Impulse]:
    """Every reward impulse of a history, in order."""
    return RewardLedger(spotting_fraction).feed_all(events)


def discounted_sum(rewards: Iterable[tuple[float, float]], gamma_per_s: float) -> float:
    """``sum_k r_k gamma^t_k`` over ``(t_k, r_k)`` pairs."""
    g = gamma_per_s
    return sum(r * g**t for t, r in rewards)


def discounted_reward(events: Iterable[RewardEvent], rule: RewardRule) -> float:
    """``sum_k r_k gamma^t_k`` over the history's impulses (of 100)."""
    return discounted_sum(((i.t_s, i.reward) for i in reward_impulses(events, rule.spotting_fraction)),
                          rule.gamma_per_s)


def discounted_reward_curve(events: Iterable[RewardEvent], rule: RewardRule) -> list[tuple[float, float]]:
    """Cumulative discounted reward after each impulse: ``[(t, reward so far)]``."""
    g, acc, out = rule.gamma_per_s, 0.0, []
    for t, _, r in reward_impulses(events, rule.spotting_fraction):
        acc += r * g**t
        out.append((t, acc))
    return out
