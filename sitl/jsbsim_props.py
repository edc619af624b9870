"""JSBSim access for the SITL vehicles: property names with units, quiet model loading, cached nodes.

Everything that knows JSBSim's property tree or file layout lives here (gym-jsbsim's
``properties.py`` style: names as typed constants with their units), so ``vehicles.py`` and the
autopilots deal in SI floats only.

Two bundled models are used as they ship, with one derived copy:

* ``F450`` (the scout): its FCS has rate loops behind ``fcs/ScasEngage``; the pilot inputs
  ``fcs/{aileron,elevator,rudder}-cmd-norm`` are body-rate references (0.75 rad/s per unit)
  and ``fcs/throttle-cmd-norm`` is the collective. One change: the IMU, barometer and GPS
  sensor systems are left out (our autopilot reads the true state, and they cost ~20 % of the
  model's frame time), so the yaw-rate loop reads ``velocities/r-rad_sec`` instead of the IMU
  gyro -- the alternative the model's own FlightControl.xml carries commented out; its header
  says format version 3.0 and is set to the 2.0 JSBSim reads (JSBSim logs an error otherwise).
* ``C130`` (the tanker): a copy written at run time into a cache directory with two changes,
  (1) the T56 turbine engines drive JSBSim's ``direct`` thruster instead of ``t56_prop``
  (a turbine engine hands thrust in lbf to its thruster; a propeller thruster reads that as
  shaft power, so the stock model makes ~25 lbf per engine and cannot fly), and
  (2) ``n_loads`` retardant point masses at the CG (``inertia/pointmass-weight-lbs[i]``), so a
  drop changes mass without changing trim.

JSBSim 1.3 routes its messages (banner, "incompatible CFG file" version warnings, ...) through a
per-thread logger whose default prints with Python's ``print``; :func:`load_fdm` installs
:class:`QuietLogger`, which drops everything below ERROR and hands errors to Python ``logging``
(logger ``sitl.jsbsim``). A few lines ("Failed to tie property") still come from C++ on fd 1/2,
so :func:`quiet_stdio` also silences those file descriptors while a model loads.
"""

from __future__ import annotations

import contextlib
import hashlib
import logging
import math
import os
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

__all__ = [
    "FT_M",
    "KG_LBS",
    "Prop",
    "P",
    "quiet_stdio",
    "jsbsim_root",
    "tanker_model_dir",
    "scout_model_dir",
    "load_fdm",
    "Nodes",
]

FT_M = 0.3048  # metres per foot
KG_LBS = 2.2046226218  # pounds per kilogram


@dataclass(frozen=True)
class Prop:
    """One JSBSim property: its name, unit and (when it has them) bounds."""

    name: str
    unit: str = ""
    lo: float = -math.inf
    hi: float = math.inf
    doc: str = ""


class P:
    """The JSBSim properties the vehicles read or write."""

    lat_deg = Prop("position/lat-geod-deg", "deg")
    lon_deg = Prop("position/long-gc-deg", "deg")
    h_sl_m = Prop("position/h-sl-meters", "m", doc="CG altitude above sea level")
    h_agl_ft = Prop("position/h-agl-ft", "ft")
    v_north_fps = Prop("velocities/v-north-fps", "ft/s")
    v_east_fps = Prop("velocities/v-east-fps", "ft/s")
    v_down_fps = Prop("velocities/v-down-fps", "ft/s")
    vt_fps = Prop("velocities/vt-fps", "ft/s", doc="true airspeed")
    phi_rad = Prop("attitude/phi-rad", "rad")
    theta_rad = Prop("attitude/theta-rad", "rad")
    psi_rad = Prop("attitude/psi-rad", "rad", 0.0, 2 * math.pi, "true heading, from north clockwise")
    p_rad_s = Prop("velocities/p-rad_sec", "rad/s")
    q_rad_s = Prop("velocities/q-rad_sec", "rad/s")
    r_rad_s = Prop("velocities/r-rad_sec", "rad/s")
    alpha_rad = Prop("aero/alpha-rad", "rad")
    beta_rad = Prop("aero/beta-rad", "rad")
    aileron = Prop("fcs/aileron-cmd-norm", "", -1.0, 1.0)
    elevator = Prop("fcs/elevator-cmd-norm", "", -1.0, 1.0, "positive = nose down (C130)")
    rudder = Prop("fcs/rudder-cmd-norm", "", -1.0, 1.0)
    pitch_trim = Prop("fcs/pitch-trim-cmd-norm", "", -1.0, 1.0)
    flaps = Prop("fcs/flap-cmd-norm", "", 0.0, 1.0, "C130: 0.5 = 15 deg")
    throttle = Prop("fcs/throttle-cmd-norm", "", 0.0, 1.0, "F450: collective into the mixer")
    scas_engage = Prop("fcs/ScasEngage", "", 0.0, 1.0, "F450: rate loops on")
    gear = Prop("gear/gear-cmd-norm", "", 0.0, 1.0)
    weight_lbs = Prop("inertia/weight-lbs", "lbf")
    fuel_freeze = Prop("propulsion/fuel_freeze", "", 0.0, 1.0)
    set_running = Prop("propulsion/set-running", "", -1.0, 3.0)

    @staticmethod
    def throttle_n(i: int) -> Prop:
        return Prop(f"fcs/throttle-cmd-norm[{i}]", "", 0.0, 1.0)

    @staticmethod
    def pointmass_lbs(i: int) -> Prop:
        return Prop(f"inertia/pointmass-weight-lbs[{i}]", "lbf", 0.0)


@contextlib.contextmanager
def quiet_stdio():
    """Silence C/C++ output on fds 1 and 2 (JSBSim writes there directly, not through Python)."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = []
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
    except OSError:  # pragma: no cover - no /dev/null: just be loud
        yield
        return
    try:
        for fd in (1, 2):
            try:
                saved.append((fd, os.dup(fd)))
                os.dup2(devnull, fd)
            except OSError:
                pass
        yield
    finally:
        _flush_c_stdio()  # JSBSim's std::cout is buffered: empty it while it still goes to /dev/null
        for fd, copy in saved:
            os.dup2(copy, fd)
            os.close(copy)
        os.close(devnull)


_QUIET_LOGGER_CLS = None
_log = logging.getLogger("sitl.jsbsim")


def _quiet_logger():
    """A JSBSim logger that keeps only ERROR/FATAL records and sends them to ``logging``."""
    global _QUIET_LOGGER_CLS
    import jsbsim

    if _QUIET_LOGGER_CLS is None:

        class QuietLogger(jsbsim.FGLogger):
            def __init__(self):
                super().__init__()
                self._level = 0
                self._parts: list[str] = []

            def set_level(self, level) -> None:
                self._level = int(level)
                self._parts = []

            def file_location(self, filename: str, line: int) -> None:
                pass

            def message(self, message: str) -> None:
                if 4 <= self._level <= 5:  # ERROR, FATAL (STDOUT = 6 is console chatter)
                    self._parts.append(message)

            def format(self, format) -> None:
                pass

            def flush(self) -> None:
                if self._parts:
                    _log.error("JSBSim: %s", "".join(self._parts).strip())
                    self._parts = []

        _QUIET_LOGGER_CLS = QuietLogger
    return _QUIET_LOGGER_CLS()


def _flush_c_stdio() -> None:
    try:
        import ctypes

        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):  # pragma: no cover - no libc symbols (e.g. Windows)
        pass


def jsbsim_root() -> Path:
    import jsbsim

    return Path(jsbsim.get_default_root_dir())


def _c130_text(n_loads: int, load_kg: float) -> str:
    root = jsbsim_root()
    text = (root / "aircraft" / "C130" / "C130.xml").read_text(encoding="utf-8")
    if "t56_prop" not in text or "</mass_balance>" not in text:
        raise RuntimeError("the bundled C130 model is not the one sitl.jsbsim_props knows how to adapt")
    text = text.replace('thruster file="t56_prop"', 'thruster file="direct"')
    # At the CG (x 586.5 in, z -29.3 in): releasing a load changes weight, not trim.
    masses = "".join(
        f'\n        <pointmass name="retardant{i}"><weight unit="LBS"> {load_kg * KG_LBS:.3f} </weight>'
        f'<location unit="IN"><x> 586.5 </x><y> 0 </y><z> -29.3 </z></location></pointmass>'
        for i in range(n_loads)
    )
    return text.replace("</mass_balance>", masses + "\n    </mass_balance>", 1)


def _write_model(model: str, files: dict[str, str]) -> Path:
    """Write ``files`` (name -> text) as aircraft ``model`` under a content-addressed cache dir."""
    digest = hashlib.sha1("".join(k + v for k, v in sorted(files.items())).encode()).hexdigest()[:12]
    uid = os.getuid() if hasattr(os, "getuid") else 0
    base = Path(tempfile.gettempdir()) / f"sitl-jsbsim-{uid}-{model}-{digest}"
    for name, text in files.items():
        path = base / model / name
        if not path.is_file():
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f".{os.getpid()}.tmp")
            tmp.write_text(text, encoding="utf-8")
            os.replace(tmp, path)  # atomic: parallel test processes may race here
    return base


def tanker_model_dir(n_loads: int, load_kg: float) -> Path:
    """An aircraft directory holding ``C130/C130.xml`` adapted as described above (cached)."""
    return _write_model("C130", {"C130.xml": _c130_text(n_loads, load_kg)})


def scout_model_dir() -> Path:
    """An aircraft directory holding the F450 without its sensor systems (see above; cached)."""
    src = jsbsim_root() / "aircraft" / "F450"
    files = {p.name: p.read_text(encoding="utf-8") for p in src.glob("*.xml")}
    main, fcs = files.get("F450.xml", ""), files.get("FlightControl.xml", "")
    gyro = "<input>-sensor/imu/gyroZ_rps</input>"
    if gyro not in fcs or '<system file="SensorImu.xml"/>' not in main:
        raise RuntimeError("the bundled F450 model is not the one sitl.jsbsim_props knows how to adapt")
    for sensor in ("SensorImu", "SensorBaro", "SensorGps"):
        main = main.replace(f'<system file="{sensor}.xml"/>', "")
    # The file says version="3.0"; JSBSim 1.3 reads format 2.0 and logs an "INCOMPATIBLE CFG FILE"
    # error for anything else, although the content is plain 2.0.
    files["F450.xml"] = main.replace('version="3.0"', 'version="2.0"', 1)
    files["FlightControl.xml"] = fcs.replace(gyro, "<input>-velocities/r-rad_sec</input>")
    return _write_model("F450", files)


def load_fdm(model: str, rate_hz: float, aircraft_dir: Path | None = None):
    """A quiet ``FGFDMExec`` with ``model`` loaded and its time step set."""
    import jsbsim

    root = jsbsim_root()
    if hasattr(jsbsim, "set_logger"):  # JSBSim >= 1.3: per-thread logger
        jsbsim.set_logger(_quiet_logger())
    with quiet_stdio():
        jsbsim.FGJSBBase().debug_lvl = 0
        fdm = jsbsim.FGFDMExec(str(root))
        fdm.set_debug_level(0)
        if aircraft_dir is None:
            ok = fdm.load_model(model)
        else:
            ok = fdm.load_model_with_paths(model, str(aircraft_dir), str(root / "engine"), str(root / "systems"), True)
    if not ok:
        raise RuntimeError(f"JSBSim could not load model {model!r}")
    fdm.set_dt(1.0 / rate_hz)
    return fdm


class Nodes:
    """Cached property nodes of one FDM: ``nodes.get(P.lat_deg)``, ``nodes.set(P.throttle, 0.5)``.

    A node lookup by name walks the property tree; the cache makes reads ~0.1 us.
    """

    def __init__(self, fdm):
        self._pm = fdm.get_property_manager()
        self._cache: dict[str, object] = {}

    def node(self, prop: Prop | str):
        name = prop.name if isinstance(prop, Prop) else prop
        n = self._cache.get(name)
        if n is None:
            n = self._pm.get_node(name, False)
            if n is None:
                raise KeyError(f"JSBSim has no property {name!r}")
            self._cache[name] = n
        return n

    def get(self, prop: Prop | str) -> float:
        return self.node(prop).get_double_value()

    def set(self, prop: Prop | str, value: float) -> None:
        self.node(prop).set_double_value(float(value))
