"""``python -m sitl.relay``: a UDP relay that impairs a MAVLink link, for tests and experiments.

    python -m sitl --scenario test --mavlink-out udp:127.0.0.1:14560
    python -m sitl.relay --listen udpin:127.0.0.1:14560 --to udpout:127.0.0.1:14550 \\
        --up loss=0.1,delay_ms=50,jitter_ms=20 --down dup=0.05,reorder=0.1,corrupt=0.01 --seed 7
    python -m mission.ground_station --mavlink udpin:127.0.0.1:14550 --scenario test

The ``--listen`` side faces the vehicles (they send to it: the SITL's ``--mavlink-out``); ``--to``
is the ground station. Each vehicle sends from its own socket and the ground station replies to
each vehicle's source address, so the relay keeps one upstream socket per vehicle (a NAT-like
mapping): the ground station still sees one address per vehicle, and a reply that comes back on
a vehicle's upstream socket is sent to that vehicle only, from the listen socket (the address the
vehicle sends to, so it is not taken for a second peer).

Directions: ``up`` = ground -> vehicle, ``down`` = vehicle -> ground. Each has its own
:class:`Impairment` and its own seeded ``numpy`` Generator (from ``--seed``), applied per datagram
in this order by :class:`LinkImpairment`:

* ``loss``: drop with this probability;
* ``corrupt``: with this probability flip ``corrupt_bits`` distinct bits (default 1);
* ``delay_ms`` + ``jitter_ms``: delay uniform in [delay - jitter, delay + jitter] (clamped at 0).
  Jitter alone does not reorder: like a serial radio link the queue stays first-in first-out;
* ``reorder``: with this probability hold the datagram ``reorder_ms`` (default 50) longer, out of
  the queue's order, so the datagrams behind it overtake it;
* ``dup``: with this probability send a second copy right after the first.

The statistics (datagrams in/out, dropped, duplicated, reordered, corrupted, bits flipped,
delayed) are printed on exit and are :meth:`Relay.stats` in Python.
"""

from __future__ import annotations

import argparse
import dataclasses
import heapq
import json
import selectors
import socket
import sys
import threading
import time
from dataclasses import dataclass

import numpy as np

from contracts.links import LinkUrlError, parse_link_url
from contracts.stopsignals import stop_on_signals

__all__ = ["Impairment", "ImpairmentError", "LinkImpairment", "Relay", "parse_impairment", "main"]

DIRECTIONS = ("up", "down")
_PROBABILITIES = ("loss", "dup", "reorder", "corrupt")
_RCVBUF = 4 << 20  # a burst from five vehicles at full speed must wait in the kernel, not be lost there


class ImpairmentError(ValueError):
    """A bad impairment spec (unknown key, value out of range)."""


@dataclass(frozen=True)
class Impairment:
    """One direction's impairments. Probabilities are per datagram."""

    loss: float = 0.0
    delay_ms: float = 0.0
    jitter_ms: float = 0.0
    dup: float = 0.0
    reorder: float = 0.0
    reorder_ms: float = 50.0
    corrupt: float = 0.0
    corrupt_bits: int = 1

    def __post_init__(self):
        for name in _PROBABILITIES:
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ImpairmentError(f"{name}={v} must be a probability in 0..1")
        for name in ("delay_ms", "jitter_ms", "reorder_ms"):
            v = getattr(self, name)
            if not 0.0 <= v < 3.6e6:
                raise ImpairmentError(f"{name}={v} must be >= 0 (and under an hour)")
        if self.corrupt_bits < 1:
            raise ImpairmentError(f"corrupt_bits={self.corrupt_bits} must be >= 1")

    def __str__(self) -> str:
        d = dataclasses.asdict(self)
        default = dataclasses.asdict(Impairment())
        return ",".join(f"{k}={v:g}" for k, v in d.items() if v != default[k]) or "none"


def parse_impairment(text: str) -> Impairment:
    """``"loss=0.1,delay_ms=50"`` -> ``Impairment(loss=0.1, delay_ms=50.0)``; ``""``/``"none"``: none."""
    fields = {f.name: f.type for f in dataclasses.fields(Impairment)}
    kw = {}
    s = text.strip()
    if s in ("", "none"):
        return Impairment()
    for part in s.split(","):
        key, sep, value = part.strip().partition("=")
        if not sep or key not in fields:
            raise ImpairmentError(f"impairment {part.strip()!r} in {text!r}: expected KEY=VALUE with KEY one of "
                                  f"{', '.join(fields)}")
        if key in kw:
            raise ImpairmentError(f"impairment {text!r}: {key} given twice")
        try:
            kw[key] = int(value) if key == "corrupt_bits" else float(value)
        except ValueError:
            raise ImpairmentError(f"impairment {part.strip()!r}: {value!r} is not a number") from None
        if kw[key] != kw[key] or kw[key] in (float("inf"), float("-inf")):
            raise ImpairmentError(f"impairment {part.strip()!r}: must be finite")
    return Impairment(**kw)


class LinkImpairment:
    """One direction's impairment model, pure: no sockets, no clock.

    :meth:`process` takes one datagram and the time it arrived and returns what to send and when,
    ``[(release_t_s, bytes), ...]`` (empty if lost). ``rng``: this direction's own Generator.
    """

    def __init__(self, spec: Impairment, rng: np.random.Generator):
        self.spec = spec
        self.rng = rng
        self._bit_rng = rng.spawn(1)[0]  # bit positions: their count varies, so not from ``rng``
        self._fifo_t_s = -np.inf  # release time of the last in-order datagram
        self.n_in = self.n_out = self.n_dropped = self.n_duplicated = 0
        self.n_reordered = self.n_corrupted = self.n_bits_flipped = self.n_delayed = 0

    def process(self, data: bytes, t_s: float) -> list[tuple[float, bytes]]:
        s, rng = self.spec, self.rng
        self.n_in += 1
        # Every draw is made whether or not it is used, so one impairment's setting does not shift
        # another's random stream (changing loss keeps the same datagrams delayed, and so on).
        u_loss, u_corrupt, u_reorder, u_dup, u_delay = rng.random(5)
        if u_loss < s.loss:
            self.n_dropped += 1
            return []
        if u_corrupt < s.corrupt and data:
            data = self.corrupt(data)
        delay_s = max(0.0, s.delay_ms + s.jitter_ms * (2.0 * u_delay - 1.0)) / 1000.0
        if u_reorder < s.reorder:
            release = t_s + delay_s + s.reorder_ms / 1000.0
            self.n_reordered += 1
        else:
            release = max(t_s + delay_s, self._fifo_t_s)
            self._fifo_t_s = release
        if release > t_s:
            self.n_delayed += 1
        out = [(release, data)]
        if u_dup < s.dup:
            out.append((release, data))
            self.n_duplicated += 1
        self.n_out += len(out)
        return out

    def corrupt(self, data: bytes) -> bytes:
        """Flip ``corrupt_bits`` distinct bits (all of them if the datagram is shorter)."""
        n_bits = len(data) * 8
        k = min(self.spec.corrupt_bits, n_bits)
        buf = bytearray(data)
        for bit in self._bit_rng.choice(n_bits, size=k, replace=False):
            buf[bit >> 3] ^= 1 << (bit & 7)
        self.n_corrupted += 1
        self.n_bits_flipped += k
        return bytes(buf)

    def stats(self) -> dict:
        return {"datagrams_in": self.n_in, "datagrams_out": self.n_out, "dropped": self.n_dropped,
                "duplicated": self.n_duplicated, "reordered": self.n_reordered, "corrupted": self.n_corrupted,
                "bits_flipped": self.n_bits_flipped, "delayed": self.n_delayed}


def direction_rngs(seed: int | None) -> dict[str, np.random.Generator]:
    """One independent Generator per direction from one seed."""
    up, down = np.random.SeedSequence(seed).spawn(2)
    return {"up": np.random.default_rng(up), "down": np.random.default_rng(down)}


class Relay:
    """The relay: a listen socket for the vehicles, one upstream socket per vehicle, one thread.

    ``listen``: ``udpin:HOST:PORT`` (``udp:`` too; port 0 = OS-chosen, see :attr:`listen_port`).
    ``to``: ``udpout:HOST:PORT`` (or ``udp:``), the ground station. ``up``/``down``: an
    :class:`Impairment` or its text. ``max_peers``: datagrams from further source addresses are
    dropped and counted (a flood from random ports must not open a socket each).
    Use :meth:`start`/:meth:`stop` or ``with Relay(...) as r:``.
    """

    def __init__(self, listen: str, to: str, *, up: Impairment | str = Impairment(),
                 down: Impairment | str = Impairment(), seed: int | None = None, max_peers: int = 64):
        self.listen_url = parse_link_url(listen, ("udpin", "udp"))
        self.to_url = parse_link_url(to, ("udpout", "udp"))
        self.to_addr = (socket.gethostbyname(self.to_url.host), self.to_url.port)
        specs = {"up": up, "down": down}
        rngs = direction_rngs(seed)
        self.models = {d: LinkImpairment(parse_impairment(s) if isinstance(s, str) else s, rngs[d])
                       for d, s in specs.items()}
        self.seed, self.max_peers = seed, max_peers
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, _RCVBUF)
        try:
            self.sock.bind(self.listen_url.address)
        except OSError as exc:
            self.sock.close()
            raise OSError(exc.errno, f"cannot listen on {self.listen_url}: {exc.strerror}") from None
        self.sock.setblocking(False)
        self._bind_host = "127.0.0.1" if self.to_addr[0].startswith("127.") else "0.0.0.0"
        self._up_socks: dict[tuple, socket.socket] = {}  # vehicle address -> its upstream socket
        self._sel = selectors.DefaultSelector()
        self._sel.register(self.sock, selectors.EVENT_READ, None)
        self._queue: list = []  # heap of (release_t_s, seq, socket, address, bytes)
        self._seq = 0
        self.n_peers_refused = self.n_send_errors = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def listen_port(self) -> int:
        return self.sock.getsockname()[1]

    def __enter__(self) -> Relay:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def start(self) -> Relay:
        self._thread = threading.Thread(target=self.run, daemon=True, name="relay")
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)
        self.close()

    def close(self) -> None:
        for s in (self.sock, *self._up_socks.values()):
            s.close()
        self._sel.close()

    def run(self) -> None:
        """Relay until :meth:`stop` (or ``stop_event`` set): receive, impair, release when due."""
        while not self._stop.is_set():
            now = time.monotonic()
            timeout = 0.1 if not self._queue else min(0.1, max(0.0, self._queue[0][0] - now))
            for key, _ in self._sel.select(timeout):
                self._drain(key.fileobj, key.data)
            self._release(time.monotonic())

    def _drain(self, sock: socket.socket, vehicle_addr) -> None:
        for _ in range(1000):  # then let the timers run
            try:
                data, addr = sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # ICMP port unreachable from a peer that went away
                self.n_send_errors += 1
                continue
            now = time.monotonic()
            if vehicle_addr is None:  # from a vehicle, down to the ground station
                up_sock = self._upstream(addr)
                if up_sock is None:
                    continue
                for t, out in self.models["down"].process(data, now):
                    self._schedule(t, up_sock, self.to_addr, out)
            else:  # from the ground station, up to that vehicle
                for t, out in self.models["up"].process(data, now):
                    self._schedule(t, self.sock, vehicle_addr, out)

    def _upstream(self, addr) -> socket.socket | None:
        s = self._up_socks.get(addr)
        if s is None:
            if len(self._up_socks) >= self.max_peers:
                self.n_peers_refused += 1
                return None
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, _RCVBUF)
            s.bind((self._bind_host, 0))
            s.setblocking(False)
            self._up_socks[addr] = s
            self._sel.register(s, selectors.EVENT_READ, addr)
        return s

    def _schedule(self, t_s: float, sock, addr, data: bytes) -> None:
        self._seq += 1
        heapq.heappush(self._queue, (t_s, self._seq, sock, addr, data))

    def _release(self, now: float) -> None:
        while self._queue and self._queue[0][0] <= now:
            _, _, sock, addr, data = heapq.heappop(self._queue)
            try:
                sock.sendto(data, addr)
            except OSError:  # nobody listening yet (ECONNREFUSED), buffer full: lost, as on a radio
                self.n_send_errors += 1

    def stats(self) -> dict:
        """``{"up": {...}, "down": {...}, "peers": n, "peers_refused": n, "send_errors": n}``."""
        return {"up": self.models["up"].stats(), "down": self.models["down"].stats(),
                "peers": len(self._up_socks), "peers_refused": self.n_peers_refused,
                "send_errors": self.n_send_errors}


def format_stats(stats: dict) -> str:
    cols = list(stats["up"])
    w = max(len(c) for c in cols)
    lines = [f"{'':{w}}  {'up (gs->vehicle)':>17}  {'down (vehicle->gs)':>19}"]
    lines += [f"{c:{w}}  {stats['up'][c]:>17}  {stats['down'][c]:>19}" for c in cols]
    lines.append(f"peers {stats['peers']} (refused {stats['peers_refused']}), send errors {stats['send_errors']}")
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m sitl.relay", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--listen", required=True, metavar="udpin:HOST:PORT", help="where the vehicles send")
    ap.add_argument("--to", required=True, metavar="udpout:HOST:PORT", help="the ground station")
    ap.add_argument("--up", default="", metavar="SPEC", help="ground -> vehicle impairments, e.g. loss=0.05")
    ap.add_argument("--down", default="", metavar="SPEC", help="vehicle -> ground impairments")
    ap.add_argument("--seed", type=int, default=None, help="seed of both directions' generators")
    ap.add_argument("--duration", type=float, default=0.0, help="stop after this many wall seconds (0 = never)")
    ap.add_argument("--stats-json", default=None, metavar="FILE", help="also write the statistics here at exit")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.seed is not None and args.seed < 0:
            raise ValueError(f"--seed must be >= 0, got {args.seed}")
        relay = Relay(args.listen, args.to, up=args.up, down=args.down, seed=args.seed)
    except (LinkUrlError, ImpairmentError, ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    stop_on_signals(relay._stop)
    print(f"relay ready: {relay.listen_url.host}:{relay.listen_port} <-> {relay.to_url} "
          f"up [{relay.models['up'].spec}] down [{relay.models['down'].spec}] seed {args.seed}", flush=True)
    if args.duration > 0:
        timer = threading.Timer(args.duration, relay._stop.set)
        timer.daemon = True
        timer.start()
    try:
        relay.run()
    finally:
        relay.close()
    stats = relay.stats()
    print(format_stats(stats), flush=True)
    print("relay done: " + json.dumps(stats, separators=(",", ":")), flush=True)
    if args.stats_json:
        with open(args.stats_json, "w", encoding="utf-8") as f:
            json.dump(stats, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
