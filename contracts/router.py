"""``python -m contracts.router [--listen tcp/HOST:PORT]``: a Zenoh router for telemetry across hosts.

    python -m contracts.router --listen tcp/0.0.0.0:7447                     # on the host everyone can reach
    python -m mission.ground_station --sitl --zenoh-mode client --zenoh-connect tcp/ROUTER:7447
    python -m mission.listen --zenoh-mode client --connect tcp/ROUTER:7447   # on any other host

A router is the one known address: the ground station and every subscriber connect to it as
clients and it forwards each sample to whoever subscribed, on any host. It is a plain Zenoh
router (the ``zenohd`` binary, or any Zenoh 1.x router, serves the same purpose). Multicast
scouting is off, as everywhere in this project. On start it prints ``router ready: LOCATOR ...``
(the real port, also for port 0); SIGINT/SIGTERM stop it.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading

from .bus import GROUND_STATION_ENDPOINT, BusError, zenoh_config
from .stopsignals import stop_on_signals

__all__ = ["Router", "main"]


class Router:
    """A Zenoh session in router mode. ``listen``: endpoints (``tcp/127.0.0.1:0`` = OS-chosen port;
    :meth:`locators` tells which); ``connect``: other routers to join."""

    def __init__(self, listen: list[str] | None = None, connect: list[str] | None = None):
        import zenoh

        listen = list(listen or [GROUND_STATION_ENDPOINT])
        for ep in listen + list(connect or []):
            if not isinstance(ep, str) or "/" not in ep:
                raise BusError(f"bad Zenoh endpoint {ep!r} (expected e.g. tcp/127.0.0.1:7447)")
        try:
            self.session = zenoh.open(zenoh_config(listen, connect, mode="router"))
        except Exception as exc:  # noqa: BLE001 - zenoh raises ZError with the reason
            raise BusError(f"cannot open a Zenoh router (listen {listen}): {exc}") from None

    def _admin(self) -> dict:
        zid = self.session.info.zid()
        for reply in self.session.get(f"@/{zid}/router", timeout=5.0):
            if reply.ok is not None:
                return json.loads(reply.ok.payload.to_bytes())
        raise BusError("the Zenoh router did not answer its own admin query")

    def locators(self) -> list[str]:
        """Where clients connect, e.g. ``["tcp/127.0.0.1:40571"]``."""
        return list(self._admin()["locators"])

    def sessions(self) -> list[dict]:
        """The sessions linked to this router: ``[{"zid": ..., "whatami": "client" | "peer" | ...}]``."""
        return [{"zid": s["peer"], "whatami": s["whatami"]} for s in self._admin()["sessions"]]

    def close(self) -> None:
        try:
            self.session.close()
        except Exception:  # noqa: BLE001 - closing twice or during interpreter exit
            pass

    def __enter__(self) -> Router:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m contracts.router", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                    help=f"endpoint to listen on (repeatable; default {GROUND_STATION_ENDPOINT})")
    ap.add_argument("--connect", action="append", default=[], metavar="ENDPOINT", help="another router to join")
    args = ap.parse_args(argv)
    try:
        router = Router(args.listen, args.connect)
        locators = router.locators()
    except BusError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    stop_on_signals(stop)
    print("router ready: " + " ".join(locators), flush=True)
    try:
        while not stop.wait(0.5):
            pass
    finally:
        router.close()
    print("router done", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
