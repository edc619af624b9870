"""Scenario files: TOML on disk, frozen dataclasses in memory, one clear error for bad input.

A scenario is looked up by name among the shipped files (``sitl/scenarios/NAME.toml``) or
opened as a path. Every field has a default, so a file only states what it changes; an
unknown key, a wrong type, an out-of-range value or a missing file raises
:class:`ScenarioError` with a message that names the file, the table and the field.

Units are in the field names (``_m``, ``_s``, ``_m_s``, ``_deg``, ``_rad``, ``_kw_m``).
The map is ``width_cells x height_cells`` square cells of ``cell_size_m`` metres; its
south-west corner is the local ENU origin, which is also the scenario's home (lat/lon below).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path

__all__ = [
    "ScenarioError",
    "MapConfig",
    "FireConfig",
    "ScoutConfig",
    "TankerConfig",
    "EstimatorConfig",
    "MissionConfig",
    "SiteConfig",
    "SimConfig",
    "FailureConfig",
    "FAILURE_KINDS",
    "parse_failure",
    "Scenario",
    "load_scenario",
    "shipped_scenarios",
    "scenario_to_dict",
    "scenario_to_toml",
    "SCENARIO_DIR",
]

SCENARIO_DIR = Path(__file__).with_name("scenarios")


class ScenarioError(ValueError):
    """A scenario file or field is wrong; the message says which and why."""


def _f(default, lo=None, hi=None, choices=None, doc=""):
    """A dataclass field with validation metadata (inclusive bounds, allowed choices)."""
    return field(default=default, metadata={"lo": lo, "hi": hi, "choices": choices, "doc": doc})


@dataclass(frozen=True)
class MapConfig:
    width_cells: int = _f(100, 1, 10_000, doc="east-west size in cells")
    height_cells: int = _f(100, 1, 10_000, doc="north-south size in cells")
    cell_size_m: float = _f(10.0, 0.1, 10_000.0, doc="side of one square cell")
    n_terrains: int = _f(10, 1, 100_000, doc="distinct initial fire layouts; seed % n_terrains picks one")
    terrain_base_seed: int = _f(20_210_617, 0, 2**63 - 1, doc="seed family of the terrain layouts")

    @property
    def width_m(self) -> float:
        return self.width_cells * self.cell_size_m

    @property
    def height_m(self) -> float:
        return self.height_cells * self.cell_size_m


@dataclass(frozen=True)
class FireConfig:
    n_initial: int = _f(30, 0, 100_000, doc="firespots at t = 0")
    n_clusters: int = _f(6, 1, 100_000, doc="fire areas the initial spots are grouped in")
    cluster_radius_m: float = _f(60.0, 0.0, 1e6, doc="std of a spot's offset from its cluster centre")
    margin_m: float = _f(50.0, 0.0, 1e6, doc="cluster centres keep this far from the map edge")
    r_mean: float = _f(6.0, 0.0, 1e3, doc="fuel/vegetation coefficient R ~ N(mean, std)")
    r_std: float = _f(3.0, 0.0, 1e3)
    r_min: float = _f(0.1, 0.0, 1e3, doc="R is clipped below at this value")
    u_mean: float = _f(5.0, 0.0, 1e3, doc="mid-flame wind speed U ~ N(mean, std)")
    u_std: float = _f(2.0, 0.0, 1e3)
    u_min: float = _f(0.1, 0.001, 1e3, doc="U is clipped below at this value (C(R,0) = 0)")
    theta_mean_rad: float = _f(math.pi / 4, -10.0, 10.0, doc="wind azimuth from north, ~ N(mean, std)")
    theta_std_rad: float = _f(1.0, 0.0, 10.0)
    spread_scale_m_s: float = _f(1.0 / 60.0, 0.0, 1e3, doc="qdot = spread_scale * C(R,U) * D(theta): C in m/min")
    flame_height_min_m: float = _f(0.8, 0.01, 100.0, doc="initial flame height ~ U(min, max)")
    flame_height_max_m: float = _f(2.0, 0.01, 100.0)
    tilt_max_deg: float = _f(30.0, 0.0, 80.0, doc="flame tilt ~ U(0, max)")
    growth_rate_per_s: float = _f(2e-3, 0.0, 10.0, doc="logistic growth rate g of an unexploited spot")
    intensity_max_kw_m: float = _f(4000.0, 1.0, 1e7, doc="logistic carrying capacity I_max")
    decay_lambda: float = _f(2e-3, 0.0, 100.0, doc="fuel exhaustion: I <- I exp(-lambda dt / R)")
    prune_threshold_kw_m: float = _f(60.0, 0.0, 1e7, doc="a spot below this is out and its cell burnt")
    radiation_sigma_m: float = _f(15.0, 0.01, 1e6, doc="Gaussian heat radiation width")
    radiation_range_m: float = _f(45.0, 0.0, 1e6, doc="radiation is summed only within this range")
    spotting_rate_per_s: float = _f(2e-4, 0.0, 10.0, doc="Poisson rate of new downwind spots per live spot")
    spotting_distance_m: float = _f(40.0, 0.0, 1e6, doc="mean downwind distance of a new spot")
    spotting_lateral_m: float = _f(10.0, 0.0, 1e6, doc="std of a new spot's crosswind offset")
    spotting_intensity_fraction: float = _f(0.5, 0.0, 1.0, doc="a new spot starts at this share of its parent")
    max_spots: int = _f(400, 1, 1_000_000, doc="no spotting beyond this many spots ever born")
    retardant_coefficient_min: float = _f(0.05, 0.0, 1.0, doc="a drop multiplies intensity by c ~ U(min, max)")
    retardant_coefficient_max: float = _f(0.3, 0.0, 1.0)


@dataclass(frozen=True)
class ScoutConfig:
    """Quadrotor perception agents (JSBSim F450 in the SITL)."""

    count: int = _f(3, 0, 1000)
    cruise_speed_m_s: float = _f(10.0, 0.1, 100.0)
    max_speed_m_s: float = _f(12.0, 0.1, 100.0)
    altitude_m: float = _f(60.0, 1.0, 5000.0, doc="search/observation altitude above home")
    camera_half_angle_deg: float = _f(35.0, 1.0, 89.0, doc="camera footprint half-angle (SITL)")
    fov_cells: int = _f(1, 1, 99, choices=None, doc="policy-level square FOV: 1, 3 or 5 cells")
    detection_probability: float = _f(0.95, 0.0, 1.0)
    angle_noise_rad: float = _f(0.01, 0.0, 1.0, doc="std of each looking angle")
    r_noise: float = _f(0.5, 0.0, 100.0, doc="std of a direct R measurement")
    u_noise: float = _f(0.5, 0.0, 100.0, doc="std of a direct U measurement")
    theta_noise_rad: float = _f(0.1, 0.0, 10.0, doc="std of a direct theta measurement")
    clutter_rate_per_s: float = _f(0.0, 0.0, 100.0, doc="false detections per second per scout")
    observe_time_s: float = _f(20.0, 0.0, 1e5, doc="time spent observing a fire on exploit")
    battery_s: float = _f(1800.0, 1.0, 1e6, doc="endurance at full battery")
    battery_swap_s: float = _f(60.0, 0.0, 1e6, doc="time landed and disarmed at home before the crew has "
                               "swapped the battery (SITL; the scout says \"Battery swapped\")")
    home_offsets_m: tuple = _f((), doc="optional [[e, n], ...] take-off spots relative to home")


@dataclass(frozen=True)
class TankerConfig:
    """Fixed-wing action agents (JSBSim C130 in the SITL)."""

    count: int = _f(2, 0, 1000)
    v_min_m_s: float = _f(50.0, 0.0, 500.0)
    v_max_m_s: float = _f(80.0, 0.1, 500.0)
    cruise_speed_m_s: float = _f(65.0, 0.1, 500.0)
    bank_max_deg: float = _f(35.0, 1.0, 80.0, doc="max bank: omega_max = g tan(bank) / v")
    altitude_m: float = _f(150.0, 1.0, 10_000.0, doc="drop-run altitude above home")
    capacity_drops: int = _f(4, 1, 1000, doc="retardant loads carried per sortie")
    load_mass_kg: float = _f(3000.0, 0.0, 1e6, doc="mass of one load (JSBSim point mass)")
    drop_length_m: float = _f(120.0, 0.1, 1e5, doc="footprint length along track")
    drop_width_m: float = _f(40.0, 0.1, 1e5, doc="footprint width across track")
    battery_s: float = _f(3600.0, 1.0, 1e6, doc="endurance at full fuel/battery")
    reload_time_s: float = _f(120.0, 0.0, 1e6, doc="time on the ground at the airbase to reload")
    run_in_m: float = _f(2700.0, 0.0, 1e5, doc="straight flown along the drop heading up to each drop point "
                         "(the autopilot lines up on it); the planner's T_UB and the ground station's "
                         "missions both use it")


@dataclass(frozen=True)
class EstimatorConfig:
    # The EKF's process noise is the diffusion of the world's fire motion. FireWorld's spots move in
    # straight lines with R, U, theta fixed at birth (the paper's Eq. 1-2, Sec. VI): no random motion,
    # so every intensity is 0 (derivation in docs/ESTIMATORS.md). Raise them only for a world that drifts.
    q_pos_m2_s: float = _f(0.0, 0.0, 1e6, doc="position random-walk intensity")
    q_r_per_s: float = _f(0.0, 0.0, 1e6, doc="R random-walk intensity")
    q_u_per_s: float = _f(0.0, 0.0, 1e6, doc="U random-walk intensity")
    q_theta_rad2_s: float = _f(0.0, 0.0, 1e6, doc="theta random-walk intensity")
    gate_probability: float = _f(0.997, 0.5, 0.999999, doc="association gate (chi-square quantile)")
    confirm_hits: int = _f(3, 1, 1000, doc="detections before a track is confirmed")
    max_position_std_m: float = _f(200.0, 0.1, 1e6, doc="a track beyond this is dropped")
    merge_probability: float = _f(0.9, 0.5, 0.999999, doc="duplicate tracks closer than this quantile merge")
    miss_limit_tentative: int = _f(2, 1, 1000, doc="in-view misses that remove a tentative track")
    miss_limit_confirmed: int = _f(3, 1, 1000, doc="in-view misses that declare a confirmed fire out")
    max_lag_s: float = _f(1.0, 0.0, 60.0, doc="detections up to this late are still used")


@dataclass(frozen=True)
class MissionConfig:
    exploration_pattern: str = _f("horizontal", choices=("horizontal", "diagonal", "spiral"))
    alpha: float = _f(0.05, 1e-6, 0.5, doc="speed quantile level of the service-time bounds")
    teb_mode: str = _f("position", choices=("position", "trace"), doc="TEB form; see planner.teb")
    teb_radius_m: float = _f(20.0, 0.01, 1e5, doc="E = radius^2 for the position-covariance TEB")
    steiner_delta_m: float = _f(20.0, 0.0, 1e5, doc="close-enough radius of CE-TSP zones")
    gamma_per_s: float = _f(0.999, 0.0, 1.0, doc="reward discount per second")
    max_sim_time_s: float = _f(7200.0, 1.0, 1e8, doc="an episode/mission stops here")
    reachable_rule: str = _f("off", choices=("off", "leg", "step"),
                             doc="paper Sec. V-B: a further waypoint only inside the reachable polygon (Eq. 18) "
                                 "of the tanker at the previous one; off / leg (dt = the leg's flight time) / "
                                 "step (dt = reachable_dt_s); see docs/PLANNER.md")
    reachable_dt_s: float = _f(10.0, 0.01, 1e5, doc="the polygon's window dt for reachable_rule = step")


@dataclass(frozen=True)
class SiteConfig:
    """Where the map is on Earth and where the aircraft live (SITL and MAVLink edge only)."""

    home_lat_deg: float = _f(-35.363262, -90.0, 90.0)
    home_lon_deg: float = _f(149.165237, -180.0, 180.0)
    home_alt_m: float = _f(584.0, -500.0, 9000.0, doc="home altitude AMSL")
    airbase_e_m: float = _f(-600.0, -1e6, 1e6, doc="tanker airbase east of home")
    airbase_n_m: float = _f(-600.0, -1e6, 1e6, doc="tanker airbase north of home")


@dataclass(frozen=True)
class SimConfig:
    jsbsim_rate_hz: float = _f(120.0, 10.0, 2000.0)
    autopilot_rate_hz: float = _f(40.0, 1.0, 2000.0)
    world_rate_hz: float = _f(2.0, 0.01, 1000.0)
    speedup: float = _f(0.0, 0.0, 1e6, doc="wall-clock pacing; 0 = as fast as it goes")
    base_port: int = _f(14560, 1024, 65000, doc="vehicle i listens on base_port + i")


#: What a ``[[failures]]`` entry (or ``python -m sitl --fail``) can break; see docs/SITL.md.
FAILURE_KINDS = ("motor", "link", "battery")


@dataclass(frozen=True)
class FailureConfig:
    """One injected vehicle failure (SITL only; the ground station learns of it from MAVLink alone).

    ``motor``: the vehicle's motors stop producing thrust at ``t_s`` (a scout falls, a tanker
    glides down); ``link``: its MAVLink endpoint neither sends nor receives from ``t_s`` for
    ``duration_s`` (0 = for good); ``battery``: its battery reports failed and empty at ``t_s``
    (the autopilot's critical-battery failsafe follows)."""

    sysid: int = _f(1, 1, 255, doc="the vehicle (1..N, scouts first)")
    kind: str = _f("motor", choices=FAILURE_KINDS)
    t_s: float = _f(0.0, 0.0, 1e8, doc="sim time of the failure")
    duration_s: float = _f(0.0, 0.0, 1e8, doc="link only: how long the link stays cut (0 = for good)")


def parse_failure(text: str) -> FailureConfig:
    """``SYSID:KIND:T_S[:DURATION_S]`` (the ``--fail`` argument) -> a validated FailureConfig."""
    parts = text.split(":")
    if len(parts) not in (3, 4):
        raise ScenarioError(f"--fail {text!r}: expected SYSID:KIND:T_S[:DURATION_S], e.g. 2:motor:120")
    try:
        raw = {"sysid": int(parts[0]), "kind": parts[1].strip().lower(), "t_s": float(parts[2])}
        if len(parts) == 4:
            raw["duration_s"] = float(parts[3])
    except ValueError:
        raise ScenarioError(f"--fail {text!r}: SYSID must be an integer and T_S a number") from None
    return _build_table("--fail", "failures", FailureConfig, raw)


@dataclass(frozen=True)
class Scenario:
    name: str = _f("unnamed")
    description: str = _f("")
    seed: int = _f(0, 0, 2**63 - 1)
    map: MapConfig = field(default_factory=MapConfig)
    fire: FireConfig = field(default_factory=FireConfig)
    scouts: ScoutConfig = field(default_factory=ScoutConfig)
    tankers: TankerConfig = field(default_factory=TankerConfig)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    mission: MissionConfig = field(default_factory=MissionConfig)
    site: SiteConfig = field(default_factory=SiteConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    failures: tuple = field(default=(), metadata={"doc": "[[failures]]: FailureConfig entries (SITL only)"})
    source: str = field(default="", compare=False, metadata={"internal": True})

    def replace(self, **changes) -> Scenario:
        """A copy with top-level fields or ``"table.field"`` keys changed (validated)."""
        d = scenario_to_dict(self)
        for key, value in changes.items():
            parts = key.replace("__", ".").split(".")
            tgt = d
            for p in parts[:-1]:
                tgt = tgt[p]
            tgt[parts[-1]] = value
        return _build(d, self.source or "<replace>")


_TABLE_TYPES = {
    "map": MapConfig, "fire": FireConfig, "scouts": ScoutConfig, "tankers": TankerConfig,
    "estimator": EstimatorConfig, "mission": MissionConfig, "site": SiteConfig, "sim": SimConfig,
}


def _check_value(src: str, where: str, f: dataclasses.Field, value):
    want = f.type if not isinstance(f.type, str) else eval(f.type, vars(typing), {})  # noqa: S307
    name = f"{src}: {where}"
    if want is bool:
        if not isinstance(value, bool):
            raise ScenarioError(f"{name} must be true or false, got {value!r}")
    elif want is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{name} must be an integer, got {value!r}")
    elif want is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(f"{name} must be a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ScenarioError(f"{name} must be finite, got {value!r}")
    elif want is str:
        if not isinstance(value, str):
            raise ScenarioError(f"{name} must be a string, got {value!r}")
    elif want is tuple:
        if not isinstance(value, (list, tuple)):
            raise ScenarioError(f"{name} must be a list, got {value!r}")
        value = tuple(tuple(v) if isinstance(v, list) else v for v in value)
    md = f.metadata
    lo, hi, choices = md.get("lo"), md.get("hi"), md.get("choices")
    if lo is not None and value < lo:
        raise ScenarioError(f"{name} = {value!r} is below its minimum {lo}")
    if hi is not None and value > hi:
        raise ScenarioError(f"{name} = {value!r} is above its maximum {hi}")
    if choices is not None and value not in choices:
        raise ScenarioError(f"{name} = {value!r} is not one of {', '.join(map(repr, choices))}")
    return value


def _build_table(src: str, table: str, cls, raw) -> object:
    if not isinstance(raw, dict):
        raise ScenarioError(f"{src}: [{table}] must be a table, got {raw!r}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    kwargs = {}
    for key, value in raw.items():
        if key not in fields:
            known = ", ".join(sorted(fields))
            raise ScenarioError(f"{src}: [{table}] unknown key {key!r} (known keys: {known})")
        kwargs[key] = _check_value(src, f"[{table}] {key}", fields[key], value)
    obj = cls(**kwargs)
    _cross_check(src, table, obj)
    return obj


def _cross_check(src: str, table: str, obj) -> None:
    def bad(msg):
        raise ScenarioError(f"{src}: [{table}] {msg}")

    if isinstance(obj, FireConfig):
        if obj.flame_height_min_m > obj.flame_height_max_m:
            bad("flame_height_min_m must not exceed flame_height_max_m")
        if obj.retardant_coefficient_min > obj.retardant_coefficient_max:
            bad("retardant_coefficient_min must not exceed retardant_coefficient_max")
    if isinstance(obj, TankerConfig):
        if obj.v_min_m_s > obj.v_max_m_s:
            bad("v_min_m_s must not exceed v_max_m_s")
        if not obj.v_min_m_s <= obj.cruise_speed_m_s <= obj.v_max_m_s:
            bad("cruise_speed_m_s must lie in [v_min_m_s, v_max_m_s]")
    if isinstance(obj, ScoutConfig):
        if obj.cruise_speed_m_s > obj.max_speed_m_s:
            bad("cruise_speed_m_s must not exceed max_speed_m_s")
        if obj.fov_cells % 2 != 1:
            bad(f"fov_cells = {obj.fov_cells} must be odd (1, 3, 5, ...)")
        for off in obj.home_offsets_m:
            if not (isinstance(off, tuple) and len(off) == 2 and all(isinstance(v, (int, float)) for v in off)):
                bad(f"home_offsets_m entries must be [east_m, north_m] pairs, got {off!r}")
    if isinstance(obj, SimConfig):
        ratio = obj.jsbsim_rate_hz / obj.autopilot_rate_hz
        if abs(ratio - round(ratio)) > 1e-9:
            bad("autopilot_rate_hz must divide jsbsim_rate_hz")


def _build(raw: dict, src: str) -> Scenario:
    top = {f.name: f for f in dataclasses.fields(Scenario) if not f.metadata.get("internal")}
    kwargs = {}
    for key, value in raw.items():
        if key in _TABLE_TYPES:
            kwargs[key] = _build_table(src, key, _TABLE_TYPES[key], value)
        elif key == "failures":
            if not isinstance(value, (list, tuple)):
                raise ScenarioError(f"{src}: failures must be an array of tables ([[failures]]), got {value!r}")
            kwargs[key] = tuple(v if isinstance(v, FailureConfig) else _build_table(src, "failures", FailureConfig, v)
                                for v in value)
        elif key in top:
            kwargs[key] = _check_value(src, key, top[key], value)
        else:
            known = ", ".join(sorted(top))
            raise ScenarioError(f"{src}: unknown top-level key {key!r} (known keys: {known})")
    sc = Scenario(**kwargs, source=src)
    if sc.fire.n_initial and sc.fire.n_clusters > sc.fire.n_initial:
        raise ScenarioError(f"{src}: [fire] n_clusters must not exceed n_initial")
    n_vehicles = sc.scouts.count + sc.tankers.count
    for f in sc.failures:
        if f.sysid > n_vehicles:
            raise ScenarioError(f"{src}: [[failures]] sysid {f.sysid} is not a vehicle (sysids 1..{n_vehicles})")
    return sc


def shipped_scenarios() -> list[str]:
    """Names of the scenario files that ship with the package."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def load_scenario(name_or_path: str | Path, **overrides) -> Scenario:
    """Load a shipped scenario by name, or a TOML file by path; ``overrides`` as in ``replace``."""
    text_path = Path(name_or_path)
    if text_path.suffix == ".toml" or text_path.exists() or "/" in str(name_or_path):
        path = text_path
    else:
        path = SCENARIO_DIR / f"{name_or_path}.toml"
    if not path.is_file():
        raise ScenarioError(
            f"scenario {str(name_or_path)!r} not found (looked for {path}; "
            f"shipped scenarios: {', '.join(shipped_scenarios())})"
        )
    src = path.name
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{src}: not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{src}: not UTF-8 text: {exc}") from None
    sc = _build(raw, src)
    return sc.replace(**overrides) if overrides else sc


def scenario_to_dict(sc: Scenario) -> dict:
    """Plain nested dict (TOML/JSON-ready) of a scenario, without internal fields."""
    out = {}
    for f in dataclasses.fields(sc):
        if f.metadata.get("internal"):
            continue
        v = getattr(sc, f.name)
        if dataclasses.is_dataclass(v):
            out[f.name] = {g.name: _plain(getattr(v, g.name)) for g in dataclasses.fields(v)}
        elif f.name == "failures":
            out[f.name] = [dataclasses.asdict(x) for x in v]
        else:
            out[f.name] = v
    return out


def _plain(v):
    if isinstance(v, tuple):
        return [list(x) if isinstance(x, tuple) else x for x in v]
    return v


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(v)


def scenario_to_toml(sc: Scenario) -> str:
    """The resolved scenario as a TOML document that ``load_scenario`` reads back equal."""
    d = scenario_to_dict(sc)
    lines = []
    for k, v in d.items():
        if not isinstance(v, dict) and k != "failures":
            lines.append(f"{k} = {_toml_value(v)}")
    for k, v in d.items():
        if isinstance(v, dict):
            lines.append(f"\n[{k}]")
            lines.extend(f"{kk} = {_toml_value(vv)}" for kk, vv in v.items())
    for fail in d.get("failures", []):
        lines.append("\n[[failures]]")
        lines.extend(f"{kk} = {_toml_value(vv)}" for kk, vv in fail.items())
    return "\n".join(lines) + "\n"
