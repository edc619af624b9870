"""The ground-truth fire world: moving, growing, spotting firespots on a burnable map.

One model serves both simulators (the discrete-event policy environment and the JSBSim
SITL). Time is explicit: :meth:`FireWorld.advance_to` jumps to a given sim time; nothing
here reads a wall clock. All quantities are SI: metres (ENU, origin at the map's south-west
corner), seconds, kW/m.

The laws (see docs/WORLD.md for the derivation and the reasons):

* Motion (paper Eq. 1-2): a spot moves in a straight line at ``qdot = k C(R,U) D(theta)``
  with its own constant R, U, theta. The map edge is a fire break: a spot that reaches it
  stops there.
* Intensity: ``dI/dt = g I (1 - I / I_max) - (lambda / R) I`` -- logistic growth while the
  spot is left alone (Sec. VI) plus the paper's fuel-exhaustion decay ``I exp(-lambda dt/R)``.
  It is integrated in closed form, so advancing in one call or in many gives the same result.
* Retardant: a drop multiplies the intensity of every spot inside its footprint by a
  coefficient ``c ~ U(c_min, c_max)`` drawn from a stream keyed by (seed, spot, drop number),
  so the outcome does not depend on when or in which simulator the drop happens.
* Pruning: a spot below ``prune_threshold_kw_m`` is out; its cell is burnt and never ignites.
* Spotting: each live spot throws new spots downwind as a Poisson process whose event times
  and offsets come from the spot's own seeded stream; events are processed in time order, so
  the history is the same however the caller slices time.
* Heat radiation: each spot radiates ``I exp(-d^2 / 2 sigma^2)`` up to ``radiation_range_m``;
  overlapping spots add linearly.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np

from contracts.scenario import FireConfig, MapConfig, Scenario

from .aircraft import DropFootprint
from .fire import fireline_intensity_kw_m, spread_rate

__all__ = [
    "DropFootprint",
    "DropResult",
    "FireEvent",
    "SpotTruth",
    "WorldSnapshot",
    "FireWorld",
    "logistic_intensity",
    "logistic_time_to_reach",
]

_STREAM_SPOTTING = 1
_STREAM_RETARDANT = 2


def logistic_intensity(i0: float, a: float, b: float, dt: float) -> float:
    """Solution of ``dI/dt = a I - b I^2`` after ``dt`` from ``I(0) = i0`` (closed form)."""
    if dt <= 0.0 or i0 <= 0.0:
        return i0
    if abs(a) < 1e-15:
        return i0 / (1.0 + b * i0 * dt)
    ad = a * dt
    if ad > 700.0:  # e^{ad} overflows; the logistic has reached its carrying capacity a/b
        return a / b if b > 0 else math.inf
    e = math.exp(ad)
    den = a + b * i0 * (e - 1.0)
    return a * i0 * e / den


def logistic_time_to_reach(i0: float, a: float, b: float, level: float) -> float:
    """First ``dt > 0`` with ``I(dt) = level`` for a decreasing trajectory, else ``inf``."""
    if level <= 0.0 or i0 <= level:
        return 0.0 if i0 <= level else math.inf
    # I decreases towards a/b (or 0 when a <= 0); it reaches ``level`` only if that limit is lower.
    limit = max(a / b, 0.0) if b > 0 else (0.0 if a < 0 else math.inf)
    if limit >= level:
        return math.inf
    if abs(a) < 1e-15:
        return (i0 / level - 1.0) / (b * i0)
    # a I0 e / (a + b I0 (e - 1)) = L  <=>  e = L (a - b I0) / (I0 (a - b L))
    num = level * (a - b * i0)
    den = i0 * (a - b * level)
    ratio = num / den
    if ratio <= 0.0:
        return math.inf
    dt = math.log(ratio) / a
    return dt if dt > 0.0 else math.inf


@dataclass(frozen=True)
class DropResult:
    t_s: float
    footprint: DropFootprint
    hit_ids: tuple[int, ...]
    coefficients: tuple[float, ...]
    extinguished_ids: tuple[int, ...]


@dataclass(frozen=True)
class FireEvent:
    t_s: float
    kind: str  # "ignite" | "out" | "drop"
    spot_id: int
    detail: str = ""  # "initial", "spotting:<parent>", "decay", "retardant", ...
    intensity_kw_m: float = 0.0


@dataclass(frozen=True)
class SpotTruth:
    """What the referee knows about one spot at a snapshot time."""

    id: int
    x_m: float
    y_m: float
    vx_m_s: float
    vy_m_s: float
    intensity_kw_m: float
    initial_intensity_kw_m: float
    r: float
    u: float
    theta_rad: float
    born_t_s: float
    parent: int  # -1 for an initial spot
    drops: int


@dataclass(frozen=True)
class WorldSnapshot:
    t_s: float
    spots: tuple[SpotTruth, ...]
    n_born: int
    n_out: int
    burnt_cells: tuple[tuple[int, int], ...]

    @property
    def positions(self) -> np.ndarray:
        return np.array([[s.x_m, s.y_m] for s in self.spots]).reshape(-1, 2)


@dataclass
class _Spot:
    id: int
    parent: int
    born_t: float
    q0: np.ndarray
    v: np.ndarray
    t_stop: float
    r: float
    u: float
    theta: float
    initial_intensity: float
    ref_t: float
    ref_i: float
    a: float
    b: float
    rng: np.random.Generator
    next_spot_t: float = math.inf
    death_t: float = math.inf
    alive: bool = True
    died_t: float = math.inf
    drops: int = 0
    version: int = 0

    def position(self, t: float) -> np.ndarray:
        return self.q0 + self.v * (min(t, self.t_stop) - self.born_t)

    def intensity(self, t: float) -> float:
        return logistic_intensity(self.ref_i, self.a, self.b, t - self.ref_t)

    def velocity(self, t: float) -> np.ndarray:
        return self.v if t < self.t_stop else np.zeros(2)


def _edge_time(q0: np.ndarray, v: np.ndarray, width: float, height: float) -> float:
    """Time for a point moving at ``v`` from ``q0`` to leave ``[0,w] x [0,h]`` (inf if never)."""
    t = math.inf
    for k, hi in ((0, width), (1, height)):
        if v[k] > 0:
            t = min(t, (hi - q0[k]) / v[k])
        elif v[k] < 0:
            t = min(t, (0.0 - q0[k]) / v[k])
    return max(t, 0.0)


class FireWorld:
    """Ground truth of all firespots. Create, then alternate ``advance_to`` and ``apply_drop``."""

    def __init__(self, scenario: Scenario, seed: int | None = None):
        self.scenario = scenario
        self.map: MapConfig = scenario.map
        self.cfg: FireConfig = scenario.fire
        self.seed = int(scenario.seed if seed is None else seed)
        self.terrain_id = self.seed % self.map.n_terrains
        self.t_s = 0.0
        self._spots: dict[int, _Spot] = {}
        self._alive: dict[int, _Spot] = {}  # the live subset of _spots, in the same (id) order
        #: (ids, [q0x q0y vx vy t_stop born_t] rows, ids as a list) of _alive; None after a birth or a death
        self._alive_cols: tuple[np.ndarray, np.ndarray, list[int]] | None = None
        self._next_id = 0
        self._heap: list[tuple[float, int, int, int, int]] = []  # (t, kind, id, version, seq)
        self._seq = 0
        self.burnt = np.zeros((self.map.height_cells, self.map.width_cells), dtype=bool)
        self.events: list[FireEvent] = []
        self.n_out = 0
        self.n_spotting_blocked = 0  # spotting attempts that fell on a burnt cell
        self._init_spots()

    # ------------------------------------------------------------------ set-up
    def _init_spots(self) -> None:
        c, m = self.cfg, self.map
        rng = np.random.default_rng([m.terrain_base_seed, self.terrain_id])
        margin_x = min(c.margin_m, m.width_m / 2)
        margin_y = min(c.margin_m, m.height_m / 2)
        centres = np.column_stack(
            [
                rng.uniform(margin_x, m.width_m - margin_x, c.n_clusters),
                rng.uniform(margin_y, m.height_m - margin_y, c.n_clusters),
            ]
        )
        for k in range(c.n_initial):
            centre = centres[k % c.n_clusters]
            q = centre + rng.normal(0.0, c.cluster_radius_m, 2)
            q = np.clip(q, [0.0, 0.0], [m.width_m - 1e-6, m.height_m - 1e-6])
            r = max(rng.normal(c.r_mean, c.r_std), c.r_min)
            u = max(rng.normal(c.u_mean, c.u_std), c.u_min)
            theta = rng.normal(c.theta_mean_rad, c.theta_std_rad)
            h = rng.uniform(c.flame_height_min_m, c.flame_height_max_m)
            tilt = rng.uniform(0.0, c.tilt_max_deg)
            i0 = float(fireline_intensity_kw_m(h, tilt))
            self._add_spot(q, r, u, theta, i0, parent=-1, detail="initial")

    def _add_spot(self, q, r, u, theta, i0, parent: int, detail: str) -> int:
        c = self.cfg
        sid = self._next_id
        self._next_id += 1
        speed = c.spread_scale_m_s * float(spread_rate(r, u))
        v = np.array([speed * math.sin(theta), speed * math.cos(theta)])
        q = np.asarray(q, dtype=float)
        t = self.t_s
        sp = _Spot(
            id=sid, parent=parent, born_t=t, q0=q, v=v,
            t_stop=t + _edge_time(q, v, self.map.width_m, self.map.height_m),
            r=float(r), u=float(u), theta=float(theta), initial_intensity=float(i0),
            ref_t=t, ref_i=float(i0),
            a=c.growth_rate_per_s - c.decay_lambda / float(r),
            b=c.growth_rate_per_s / c.intensity_max_kw_m,
            rng=np.random.default_rng([self.seed, _STREAM_SPOTTING, sid]),
        )
        self._spots[sid] = sp
        self._alive[sid] = sp
        self._alive_cols = None
        self.events.append(FireEvent(t, "ignite", sid, detail, float(i0)))
        if c.spotting_rate_per_s > 0:
            sp.next_spot_t = t + sp.rng.exponential(1.0 / c.spotting_rate_per_s)
            self._push(sp.next_spot_t, 1, sp)
        self._schedule_death(sp)
        return sid

    def _push(self, t: float, kind: int, sp: _Spot) -> None:
        if math.isfinite(t):
            heapq.heappush(self._heap, (t, kind, sp.id, sp.version, self._seq))
            self._seq += 1

    def _schedule_death(self, sp: _Spot) -> None:
        sp.death_t = sp.ref_t + logistic_time_to_reach(
            sp.ref_i, sp.a, sp.b, self.cfg.prune_threshold_kw_m
        )
        self._push(sp.death_t, 0, sp)

    # ------------------------------------------------------------------ time
    def advance_to(self, t_s: float) -> list[FireEvent]:
        """Advance the world to sim time ``t_s`` (never backwards); return the new events."""
        if t_s < self.t_s - 1e-9:
            raise ValueError(f"advance_to({t_s}) is before the world time {self.t_s}")
        n0 = len(self.events)
        while self._heap and self._heap[0][0] <= t_s:
            t, kind, sid, version, _ = heapq.heappop(self._heap)
            sp = self._spots[sid]
            if not sp.alive or version != sp.version:
                continue
            self.t_s = max(self.t_s, t)
            if kind == 0:
                if abs(t - sp.death_t) < 1e-12:
                    self._kill(sp, t, "decay")
            else:
                if abs(t - sp.next_spot_t) < 1e-12:
                    self._spotting(sp, t)
        self.t_s = max(self.t_s, float(t_s))
        return self.events[n0:]

    def _kill(self, sp: _Spot, t: float, cause: str) -> None:
        sp.alive = False
        del self._alive[sp.id]
        self._alive_cols = None
        sp.died_t = t
        sp.version += 1
        self.n_out += 1
        cell = self.cell_of(sp.position(t))
        if cell is not None:
            self.burnt[cell[1], cell[0]] = True
        self.events.append(FireEvent(t, "out", sp.id, cause, sp.intensity(t)))

    def _spotting(self, sp: _Spot, t: float) -> None:
        c = self.cfg
        rng = sp.rng
        dist = rng.exponential(c.spotting_distance_m) if c.spotting_distance_m > 0 else 0.0
        lateral = rng.normal(0.0, c.spotting_lateral_m) if c.spotting_lateral_m > 0 else 0.0
        d_theta = rng.normal(0.0, 0.1)
        sp.next_spot_t = t + rng.exponential(1.0 / c.spotting_rate_per_s)
        self._push(sp.next_spot_t, 1, sp)
        st, ct = math.sin(sp.theta), math.cos(sp.theta)
        q = sp.position(t) + dist * np.array([st, ct]) + lateral * np.array([ct, -st])
        i_child = c.spotting_intensity_fraction * sp.intensity(t)
        cell = self.cell_of(q)
        if cell is not None and self.burnt[cell[1], cell[0]]:
            self.n_spotting_blocked += 1
            return
        if (
            cell is None
            or self._next_id >= c.max_spots
            or i_child <= c.prune_threshold_kw_m
        ):
            return
        self._add_spot(q, sp.r, sp.u, sp.theta + d_theta, i_child, parent=sp.id,
                       detail=f"spotting:{sp.id}")

    # ------------------------------------------------------------------ actions
    def apply_drop(self, footprint: DropFootprint) -> DropResult:
        """Drop retardant now (at ``self.t_s``) over ``footprint``."""
        t = self.t_s
        alive = list(self._alive.values())
        hits, coefs, out = [], [], []
        if alive:
            pos = self.positions()[1]  # = [sp.position(t) for sp in alive], same order and operations
            inside = footprint.contains(pos)
            c = self.cfg
            for sp, hit in zip(alive, inside):
                if not hit:
                    continue
                k = sp.drops
                sp.drops += 1
                g = np.random.default_rng([self.seed, _STREAM_RETARDANT, sp.id, k])
                coef = float(g.uniform(c.retardant_coefficient_min, c.retardant_coefficient_max))
                sp.ref_i = sp.intensity(t) * coef
                sp.ref_t = t
                sp.version += 1
                hits.append(sp.id)
                coefs.append(coef)
                self.events.append(FireEvent(t, "drop", sp.id, f"c={coef:.4f}", sp.ref_i))
                if sp.ref_i < c.prune_threshold_kw_m:
                    self._kill(sp, t, "retardant")
                    out.append(sp.id)
                else:
                    self._schedule_death(sp)
                    self._push(sp.next_spot_t, 1, sp)
        return DropResult(t, footprint, tuple(hits), tuple(coefs), tuple(out))

    # ------------------------------------------------------------------ queries
    def cell_of(self, xy) -> tuple[int, int] | None:
        """``(ix, iy)`` of the cell holding ENU point ``xy``, or None outside the map."""
        ix = math.floor(xy[0] / self.map.cell_size_m)
        iy = math.floor(xy[1] / self.map.cell_size_m)
        if 0 <= ix < self.map.width_cells and 0 <= iy < self.map.height_cells:
            return ix, iy
        return None

    def alive_ids(self) -> list[int]:
        return list(self._alive)

    @property
    def n_alive(self) -> int:
        return len(self._alive)

    @property
    def n_born(self) -> int:
        return self._next_id

    def all_out(self) -> bool:
        return self.n_alive == 0

    def positions(self, exclude=()) -> tuple[np.ndarray, np.ndarray]:
        """``(ids, xy)`` of the live spots at the current time, leaving out the ids in ``exclude``."""
        if self._alive_cols is None:  # the motion columns change only at births and deaths
            sps = self._alive.values()
            self._alive_cols = (
                np.array([sp.id for sp in sps], dtype=int),
                np.array([(sp.q0[0], sp.q0[1], sp.v[0], sp.v[1], sp.t_stop, sp.born_t) for sp in sps],
                         dtype=float).reshape(-1, 6),
                list(self._alive))  # the ids again, as ints
        ids, m, id_list = self._alive_cols
        dt = np.minimum(self.t_s, m[:, 4]) - m[:, 5]  # _Spot.position, over all live spots at once
        xy = m[:, 0:2] + m[:, 2:4] * dt[:, None]
        if exclude is not None and len(exclude):
            keep = np.fromiter((sid not in exclude for sid in id_list), dtype=bool, count=len(ids))
            return ids[keep], xy[keep]
        return ids.copy(), xy

    def intensities(self) -> np.ndarray:
        return np.array([sp.intensity(self.t_s) for sp in self._alive.values()])

    def spot(self, spot_id: int) -> SpotTruth:
        return self._truth(self._spots[spot_id], self.t_s)

    def initial_intensity(self, spot_id: int) -> float:
        return self._spots[spot_id].initial_intensity

    def intensity_at(self, xy) -> np.ndarray:
        """Summed Gaussian heat radiation (kW/m) at ENU points ``xy`` (shape ``(M, 2)``)."""
        pts = np.atleast_2d(np.asarray(xy, dtype=float))
        out = np.zeros(len(pts))
        ids, q = self.positions()
        if len(ids) == 0:
            return out
        inten = self.intensities()
        c = self.cfg
        for start in range(0, len(pts), 4096):
            p = pts[start : start + 4096]
            d2 = ((p[:, None, :] - q[None, :, :]) ** 2).sum(-1)
            w = np.exp(-d2 / (2 * c.radiation_sigma_m**2))
            w[d2 > c.radiation_range_m**2] = 0.0
            out[start : start + 4096] = w @ inten
        return out

    def intensity_grid(self) -> np.ndarray:
        """Heat radiation at every cell centre, shape ``(height_cells, width_cells)``."""
        m, c = self.map, self.cfg
        grid = np.zeros((m.height_cells, m.width_cells))
        ids, q = self.positions()
        inten = self.intensities()
        reach = int(math.ceil(c.radiation_range_m / m.cell_size_m))
        xs = (np.arange(m.width_cells) + 0.5) * m.cell_size_m
        ys = (np.arange(m.height_cells) + 0.5) * m.cell_size_m
        for (x, y), i in zip(q, inten):
            cx, cy = int(x // m.cell_size_m), int(y // m.cell_size_m)
            x0, x1 = max(cx - reach, 0), min(cx + reach + 1, m.width_cells)
            y0, y1 = max(cy - reach, 0), min(cy + reach + 1, m.height_cells)
            if x0 >= x1 or y0 >= y1:
                continue
            dx2 = (xs[x0:x1] - x) ** 2
            dy2 = (ys[y0:y1] - y) ** 2
            d2 = dy2[:, None] + dx2[None, :]
            w = np.exp(-d2 / (2 * c.radiation_sigma_m**2))
            w[d2 > c.radiation_range_m**2] = 0.0
            grid[y0:y1, x0:x1] += i * w
        return grid

    def _truth(self, sp: _Spot, t: float) -> SpotTruth:
        # _Spot.position and .velocity, per axis on floats: the same multiply and add
        (qx, qy), (vx, vy) = sp.q0.tolist(), sp.v.tolist()
        dt = min(t, sp.t_stop) - sp.born_t
        moving = t < sp.t_stop
        return SpotTruth(
            id=sp.id, x_m=qx + vx * dt, y_m=qy + vy * dt, vx_m_s=vx if moving else 0.0, vy_m_s=vy if moving else 0.0,
            intensity_kw_m=sp.intensity(t), initial_intensity_kw_m=sp.initial_intensity,
            r=sp.r, u=sp.u, theta_rad=sp.theta, born_t_s=sp.born_t, parent=sp.parent,
            drops=sp.drops,
        )

    def snapshot(self) -> WorldSnapshot:
        """Truth at the current time: for the referee and for scoring, never for decisions."""
        spots = tuple(self._truth(sp, self.t_s) for sp in self._alive.values())
        burnt = tuple((int(x), int(y)) for y, x in zip(*np.nonzero(self.burnt)))
        return WorldSnapshot(self.t_s, spots, self.n_born, self.n_out, burnt)
