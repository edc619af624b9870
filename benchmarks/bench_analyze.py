"""Benchmark: offline analysis of a 30-minute demo mission log against a plain pass of the mcap reader.

The log is written once per run by ``write_synthetic_run`` of the test fixture tests/mission/synthlog.py on the
``demo`` scenario (3 scouts, 2 tankers, 1800 s of sim time, vehicle states at 2 Hz, every bus
topic, and MAVLink records at 20 Hz per vehicle -- the rate of a real SITL flight's log) through
the ground station's recorder. Baselines in the same run: ``mcap.reader`` iterating every
message without decoding, and the same pass plus ``json.loads`` of every payload.
"""

from __future__ import annotations

import importlib.util
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

__all__ = ["run"]

SYNTHLOG = Path(__file__).resolve().parent.parent / "tests" / "mission" / "synthlog.py"


def _write_synthetic_run():
    """The test fixture's ``write_synthetic_run`` (a scripted mission simulator; not part of the product)."""
    spec = importlib.util.spec_from_file_location("synthlog", SYNTHLOG)
    mod = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("synthlog", mod)
    spec.loader.exec_module(mod)
    return mod.write_synthetic_run


def _median_s(fn, reps: int) -> float:
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def run(quick: bool = False) -> str:
    from mcap.reader import make_reader

    from mission.analyze.metrics import compute_metrics
    from mission.analyze.report import build_report
    from mission.logread import read_run

    write_synthetic_run = _write_synthetic_run()

    reps = 1 if quick else 5
    duration_s = 300.0 if quick else 1800.0
    with tempfile.TemporaryDirectory() as tmp:
        res = write_synthetic_run(tmp, "demo", duration_s=duration_s, stop_when_out=False, mavlink_rate_hz=20.0,
                                  chunk_size=256 * 1024)
        path = res.mcap_path

        def plain_pass():
            with open(path, "rb") as f:
                return sum(1 for _ in make_reader(f).iter_messages(log_time_order=False))

        def decode_all():
            with open(path, "rb") as f:
                return sum(len(json.loads(m.data)) for _, _, m in make_reader(f).iter_messages(log_time_order=False))

        n_msgs = plain_pass()
        rows = [("mcap reader, plain pass (baseline)", _median_s(plain_pass, reps)),
                ("mcap reader + json.loads of every message", _median_s(decode_all, reps)),
                ("mission.logread.read_run (decodes analysis topics)", _median_s(lambda: read_run(res.run_dir), reps)),
                ("read_run + compute_metrics", _median_s(lambda: compute_metrics(read_run(res.run_dir)), reps)),
                ("full report (read, metrics, 5 figures, Markdown)",
                 _median_s(lambda: build_report(read_run(res.run_dir), Path(tmp) / "report"), reps))]
        size_mb = path.stat().st_size / 1e6
    base = rows[0][1]
    lines = ["## Flight-log analysis (`mission.analyze`)", "",
             "Reproduce: `python -m benchmarks analyze`. Log: synthetic demo mission through the recorder, "
             f"{duration_s:.0f} s sim, {n_msgs} messages, {size_mb:.1f} MB (zstd chunks of 256 KiB). "
             f"Median of {reps} repetition(s).", "",
             "| step | median (s) | x plain mcap pass |", "|---|---|---|"]
    lines += [f"| {name} | {t:.3f} | {t / base:.2f} |" for name, t in rows]
    return "\n".join(lines)


if __name__ == "__main__":
    print(run(quick=True))
