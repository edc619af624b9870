"""``python -m mission.replay logs/<run-id>/ [--speedup X]``: republish a recorded mission on Zenoh.

Every recorded bus payload (the topics with a Zenoh key in :mod:`contracts.topics`: vehicle
states, tracks, decisions, tasks, summary, truth) is put again, byte for byte, on its key
(``/tracks`` -> ``firefight/tracks``) at the recorded pace divided by ``--speedup``, so live tools
(``mission.listen``, dashboards) can be developed against a recorded mission. MAVLink records and
LocationFix copies exist only in the log and are not republished.

The schedule is absolute (sample ``i`` goes out at ``start + (t_i - t_0) / speedup`` of the
monotonic clock), so sleeping jitter never accumulates into drift. Zenoh runs in peer mode with
multicast scouting off; by default it listens on tcp/127.0.0.1:7447 like the ground station
(``--zenoh-listen``/``--zenoh-connect`` change that). ``--wait-s`` gives subscribers time to connect
before the first sample. A truncated log is replayed up to where it ends.
"""

from __future__ import annotations

import argparse
import re
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from contracts import topics
from mission.logread import LogError, McapScan, find_mcap

__all__ = ["ReplaySample", "ReplayStats", "zenoh_key_of_topic", "load_samples", "replay", "main"]

_KEYED = re.compile(r"^/(vehicle/\d+/state|tracks|decision|tasks/\d+|summary|truth/fires|truth/events)$")


def zenoh_key_of_topic(topic: str) -> str | None:
    """The Zenoh key a recorded topic was published on, or None for log-only topics."""
    return topics.ZENOH_PREFIX + topic if _KEYED.match(topic) else None


@dataclass(frozen=True)
class ReplaySample:
    t_s: float
    key: str
    data: bytes


@dataclass
class ReplayStats:
    n_published: int = 0
    first_t_s: float | None = None
    last_t_s: float | None = None
    wall_s: float = 0.0
    max_lateness_s: float = 0.0  # how far behind schedule the worst sample went out
    truncated: bool = False
    detail: str = ""


def load_samples(path: str | Path, start_s: float | None = None, end_s: float | None = None,
                 progress: Callable[[int, int], None] | None = None) -> tuple[list[ReplaySample], McapScan]:
    """The replayable samples of a run in log-time order (file order among equal times)."""
    scan = McapScan(find_mcap(path), want=lambda tp: zenoh_key_of_topic(tp) is not None, progress=progress)
    out = []
    for m in scan.messages():
        t = m.log_time_ns / 1e9
        if (start_s is not None and t < start_s) or (end_s is not None and t > end_s):
            continue
        out.append(ReplaySample(t, zenoh_key_of_topic(m.topic), m.data))
    out.sort(key=lambda s: s.t_s)
    return out, scan


def replay(samples: list[ReplaySample], put: Callable[[str, bytes], None], speedup: float = 1.0,
           clock: Callable[[], float] = time.monotonic, sleep: Callable[[float], None] = time.sleep,
           on_sample: Callable[[int], None] | None = None) -> ReplayStats:
    """Call ``put(key, data)`` for each sample at its recorded time / ``speedup`` (0 = no pacing)."""
    st = ReplayStats()
    if not samples:
        return st
    t0, wall0 = samples[0].t_s, clock()
    st.first_t_s, st.last_t_s = t0, samples[-1].t_s
    for i, s in enumerate(samples):
        if speedup > 0:
            due = wall0 + (s.t_s - t0) / speedup
            wait = due - clock()
            if wait > 0:
                sleep(wait)
            st.max_lateness_s = max(st.max_lateness_s, clock() - due)
        put(s.key, s.data)
        st.n_published += 1
        if on_sample:
            on_sample(i)
    st.wall_s = clock() - wall0
    return st


def _parser() -> argparse.ArgumentParser:
    from contracts.bus import DEFAULT_LISTEN

    ap = argparse.ArgumentParser(prog="python -m mission.replay", description=__doc__.split("\n\n")[0])
    ap.add_argument("run", help="run directory logs/<run-id>/ (or its .mcap file)")
    ap.add_argument("--speedup", type=float, default=1.0, help="replay this many times faster (0 = no pacing)")
    ap.add_argument("--zenoh-listen", action="append", default=None, help=f"endpoint (default {DEFAULT_LISTEN})")
    ap.add_argument("--zenoh-connect", action="append", default=[], help="join this router/peer")
    ap.add_argument("--wait-s", type=float, default=1.0, help="pause before the first sample (subscribers join)")
    ap.add_argument("--start-s", type=float, default=None, help="replay from this sim time")
    ap.add_argument("--end-s", type=float, default=None, help="replay up to this sim time")
    ap.add_argument("--no-progress", action="store_true")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.speedup < 0:
        print(f"error: --speedup must be >= 0, got {args.speedup}", file=sys.stderr)
        return 2
    try:
        samples, scan = load_samples(args.run, args.start_s, args.end_s)
    except LogError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if scan.status.truncated:
        print(f"warning: {scan.path.name} is truncated ({scan.status.detail}); replaying up to "
              f"t = {scan.status.last_log_time_s or 0.0:.6g} s", file=sys.stderr)
    if not samples:
        print(f"error: {scan.path}: no replayable (bus) messages in this log", file=sys.stderr)
        return 2
    import zenoh

    from contracts.bus import DEFAULT_LISTEN, zenoh_config

    listen = [DEFAULT_LISTEN] if args.zenoh_listen is None else args.zenoh_listen
    try:
        session = zenoh.open(zenoh_config(listen, args.zenoh_connect))
    except Exception as exc:  # noqa: BLE001 - zenoh raises ZError carrying the reason
        print(f"error: cannot open Zenoh session (listen {listen}, connect {args.zenoh_connect}): {exc}",
              file=sys.stderr)
        return 2
    pubs: dict = {}

    def put(key: str, data: bytes) -> None:
        pub = pubs.get(key)
        if pub is None:
            pub = pubs[key] = session.declare_publisher(key, encoding=zenoh.Encoding.APPLICATION_JSON)
        if data is not None:
            pub.put(data)

    try:
        for key in dict.fromkeys(s.key for s in samples):  # declared up front: no set-up cost mid-replay
            put(key, None)
        time.sleep(max(args.wait_s, 0.0))
        stats = _run_with_progress(samples, put, args.speedup, sys.stderr.isatty() and not args.no_progress)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    finally:
        for p in pubs.values():
            p.undeclare()
        session.close()
    span = (stats.last_t_s or 0.0) - (stats.first_t_s or 0.0)
    print(f"replayed {stats.n_published} samples, sim t {stats.first_t_s:.3f}..{stats.last_t_s:.3f} s "
          f"({span:.1f} s) in {stats.wall_s:.2f} s wall; worst lateness {stats.max_lateness_s * 1e3:.1f} ms")
    return 0


def _run_with_progress(samples, put, speedup: float, show: bool) -> ReplayStats:
    if not show:
        return replay(samples, put, speedup)
    from rich.console import Console
    from rich.progress import Progress

    with Progress(console=Console(stderr=True), transient=True) as prog:
        task = prog.add_task("replaying", total=len(samples))
        return replay(samples, put, speedup, on_sample=lambda i: prog.update(task, completed=i + 1))


if __name__ == "__main__":
    raise SystemExit(main())
