"""Ground station: decision latency during a whole SITL mission, and MCAP recording throughput.

Latency: one ``python -m mission.ground_station --sitl`` mission (``demo``; ``test`` with
``--quick``); each explore/exploit choice records ``latency_ms`` = arrival of the telemetry
message that made the scout idle -> the GUIDED command sent (queue wait + decision), and the
dispatch stage records the planner + upload hand-over time. Throughput: the run's own recorded
vehicle packets written again through :class:`mission.recorder.Recorder` (JSON + base64 +
chunked zstd, what the live recorder does) against ``mcap.writer.Writer`` alone given the same
already-encoded payloads, same machine, same run; medians of repetitions.
"""

from __future__ import annotations

import base64
import io
import json
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

__all__ = ["run"]


def _free_tcp() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _pick_policy(scenario: str) -> tuple[str, str]:
    from mission.policies import PolicySpecError, resolve_policy
    from sitl.scenario import load_scenario

    try:
        resolve_policy("sartsa", load_scenario(scenario))
        return "sartsa", ""
    except PolicySpecError as exc:
        return "myopic", f" (sartsa unavailable for {scenario}: {str(exc).split(';')[0]})"


def _mission(scenario: str, policy: str, tmp: Path, speedup: str | None) -> tuple[dict, list, list, float]:
    cmd = [sys.executable, "-m", "mission.ground_station", "--sitl", "--scenario", scenario, "--policy", policy,
           "--log-dir", str(tmp), "--zenoh-listen", f"tcp/127.0.0.1:{_free_tcp()}",
           "--summary-json", str(tmp / "summary.json")]
    if speedup:
        cmd += ["--speedup", speedup]
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise RuntimeError(f"mission failed ({r.returncode}): {r.stderr[-500:]}")
    from mcap.reader import make_reader

    (path,) = next(p for p in tmp.iterdir() if p.is_dir()).glob("*.mcap")
    decisions, packets = [], []
    with open(path, "rb") as f:
        for _, ch, m in make_reader(f).iter_messages(log_time_order=False):
            if ch.topic == "/decision":
                decisions.append(json.loads(m.data))
            elif ch.topic.startswith("/mavlink/"):
                rec = json.loads(m.data)
                packets.append((rec["sysid"], base64.b64decode(rec["raw_b64"]), rec["t"]))
    return json.loads((tmp / "summary.json").read_text()), decisions, packets, wall


def _throughput(packets: list, reps: int) -> tuple[float, float]:
    from mcap.writer import CompressionType, Writer

    from mission.dialect import mavlink
    from mission.recorder import Recorder, mavlink_record

    parser = mavlink.MAVLink(None)
    msgs = [(sid, parser.parse_buffer(raw)[0], raw, t) for sid, raw, t in packets]
    encoded = [json.dumps(mavlink_record(t, sid, m, raw), separators=(",", ":")).encode() for sid, m, raw, t in msgs]
    ours, bare = [], []
    for _ in range(reps):
        with tempfile.TemporaryDirectory() as d:
            rec = Recorder(Path(d) / "b.mcap")
            t0 = time.perf_counter()
            for sid, m, raw, t in msgs:
                rec.write_mavlink("in", sid, m, raw, t)
            rec.close()
            ours.append(len(msgs) / (time.perf_counter() - t0))
        buf = io.BytesIO()
        w = Writer(buf, chunk_size=256 * 1024, compression=CompressionType.ZSTD)
        w.start()
        sid = w.register_schema("firefight.MavlinkRecord", "jsonschema", b'{"type":"object"}')
        chans = {}
        t0 = time.perf_counter()
        for (s, _, _, t), data in zip(msgs, encoded):
            c = chans.get(s)
            if c is None:
                c = chans[s] = w.register_channel(f"/mavlink/in/{s}", "json", sid)
            w.add_message(c, int(t * 1e9), data, int(t * 1e9))
        w.finish()
        bare.append(len(msgs) / (time.perf_counter() - t0))
    return statistics.median(ours), statistics.median(bare)


def run(quick: bool = False) -> str:
    scenario = "test" if quick else "demo"
    policy, note = _pick_policy(scenario)
    with tempfile.TemporaryDirectory() as d:
        summary, decisions, packets, wall = _mission(scenario, policy, Path(d), "30" if quick else None)
    choose = np.array([x["latency_ms"] for x in decisions if x.get("stage") == "choose"])
    queue = np.array([x.get("queue_ms", 0.0) for x in decisions if x.get("stage") == "choose"])
    dispatch = np.array([x["latency_ms"] for x in decisions if x.get("stage") == "dispatch"])
    sample = packets if quick else packets[:40_000]
    ours, bare = _throughput(sample, 2 if quick else 5)
    live_rate = len(packets) / wall

    def pct(a, q):
        return f"{np.percentile(a, q):.2f}" if a.size else "n/a"

    rows = [
        ("decision latency (idle telemetry -> GUIDED command), ms", pct(choose, 50), pct(choose, 99),
         f"{choose.size} decisions"),
        ("  of which queue wait (receiver -> mission loop), ms", pct(queue, 50), pct(queue, 99), ""),
        ("dispatch (planner + mission hand-over), ms", pct(dispatch, 50), pct(dispatch, 99),
         f"{dispatch.size} dispatches"),
    ]
    lines = [
        "## mission (ground station)",
        "",
        "`python -m benchmarks mission` -- one whole SITL mission "
        f"(`{scenario}`, policy `{policy}`{note}): "
        f"{summary['t']:.0f} s sim in {wall:.0f} s wall, {summary['fires_out']}/{summary['fires_total']} fires out, "
        f"{summary['sorties']} sorties, {len(packets)} MAVLink packets recorded ({live_rate:.0f}/s live).",
        "",
        "| what | p50 | p99 | n |",
        "|---|---:|---:|---|",
    ] + [f"| {a} | {b} | {c} | {n} |" for a, b, c, n in rows] + [
        "",
        "Goal: decision latency p99 <= 50 ms.",
        "",
        "| MCAP writing (same packets, same run) | messages/s (median) | ratio |",
        "|---|---:|---:|",
        f"| `mcap.writer.Writer` alone, payloads pre-encoded (baseline) | {bare:,.0f} | 1.00 |",
        f"| `mission.recorder.Recorder.write_mavlink` (to_dict + JSON + base64 + lock + chunked zstd) | {ours:,.0f} | "
        f"{ours / bare:.2f} |",
        f"| needed live in this run | {live_rate:,.0f} | {live_rate / bare:.3f} |",
    ]
    return "\n".join(lines)
