"""mission.replay: an outside Zenoh subscriber gets the recorded samples, in order, at the recorded pace."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh
from mcap.reader import make_reader
from synthlog import write_synthetic_run

from contracts import topics
from mission.replay import ReplaySample, load_samples, main, replay, zenoh_key_of_topic

REPO = Path(__file__).resolve().parents[2]
SPEEDUP = 10.0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    return write_synthetic_run(tmp_path_factory.mktemp("logs"), "test", duration_s=30.0)


def recorded(mcap_path: Path) -> list[tuple[float, str, bytes]]:
    """What should come out, read with mcap's own reader: (t, key, payload) for bus topics."""
    out = []
    with open(mcap_path, "rb") as f:
        for _s, ch, msg in make_reader(f).iter_messages(log_time_order=True):
            if ch.topic.startswith(("/mavlink/",)) or ch.topic.endswith("/location"):
                continue
            out.append((msg.log_time / 1e9, topics.ZENOH_PREFIX + ch.topic, bytes(msg.data)))
    return out


def test_topic_to_key_mapping_follows_the_contract():
    for sysid in (1, 7, 12):
        assert zenoh_key_of_topic(topics.topic_vehicle_state(sysid)) == topics.key_vehicle_state(sysid)
        assert zenoh_key_of_topic(topics.topic_tasks(sysid)) == topics.key_tasks(sysid)
        assert zenoh_key_of_topic(topics.topic_location(sysid)) is None
        assert zenoh_key_of_topic(topics.topic_mavlink("in", sysid)) is None
    for topic, key in [(topics.TOPIC_TRACKS, topics.KEY_TRACKS), (topics.TOPIC_DECISION, topics.KEY_DECISION),
                       (topics.TOPIC_SUMMARY, topics.KEY_SUMMARY), (topics.TOPIC_TRUTH_FIRES, topics.KEY_TRUTH_FIRES),
                       (topics.TOPIC_TRUTH_EVENTS, topics.KEY_TRUTH_EVENTS)]:
        assert zenoh_key_of_topic(topic) == key and topics.zenoh_key_to_topic(key) == topic


def test_schedule_is_absolute_so_jitter_does_not_accumulate():
    """With a sleep that always oversleeps by 3 ms, sample i still goes out at (t_i - t_0)/speedup + 3 ms."""
    now = [100.0]
    sent = []

    def sleep(dt):
        now[0] += dt + 0.003

    samples = [ReplaySample(t, "k", b"{}") for t in np.arange(0.0, 50.0, 0.5)]
    st = replay(samples, lambda k, d: sent.append(now[0]), speedup=4.0, clock=lambda: now[0], sleep=sleep)
    due = 100.0 + np.array([s.t_s for s in samples]) / 4.0
    assert st.n_published == len(samples)
    assert np.max(np.abs(np.array(sent) - due)) <= 0.003 + 1e-9


def test_outside_subscriber_receives_samples_in_order_with_recorded_spacing(run):
    want = recorded(run.mcap_path)
    assert len(want) > 100
    port = free_port()
    cfg = zenoh.Config()
    cfg.insert_json5("mode", '"peer"')
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    got, lock, done = [], threading.Lock(), threading.Event()

    def on_sample(s):
        with lock:
            got.append((time.monotonic(), str(s.key_expr), s.payload.to_bytes()))
            if len(got) == len(want):
                done.set()

    session = zenoh.open(cfg)
    sub = session.declare_subscriber("firefight/**", on_sample)
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "mission.replay", str(run.run_dir), "--speedup", str(SPEEDUP), "--wait-s", "1.5",
             "--zenoh-listen", "tcp/127.0.0.1:0", "--zenoh-connect", f"tcp/127.0.0.1:{port}", "--no-progress"],
            cwd=REPO, capture_output=True, text=True, timeout=120)
        assert proc.returncode == 0, proc.stderr
        done.wait(5.0)
    finally:
        sub.undeclare()
        session.close()
    assert [(k, d) for _, k, d in got] == [(k, d) for _, k, d in want]  # every sample, byte for byte, in order
    arrival = np.array([a for a, _, _ in got])
    t_rec = np.array([t for t, _, _ in want])
    err = (arrival - arrival[0]) - (t_rec - t_rec[0]) / SPEEDUP
    print(f"replay timing error over {len(err)} samples: median {np.median(np.abs(err)) * 1e3:.2f} ms, "
          f"max {np.max(np.abs(err)) * 1e3:.2f} ms")
    # The subscriber sits in another process on a shared 2-core machine: judge the pacing by the
    # median and the 95th percentile, and allow a rare scheduling hiccup in the maximum.
    abs_err = np.abs(err)
    assert np.median(abs_err) < 0.02 and np.percentile(abs_err, 95) < 0.06 and abs_err.max() < 0.5, (
        np.median(abs_err), np.percentile(abs_err, 95), abs_err.max())
    span = t_rec[-1] - t_rec[0]
    assert (arrival[-1] - arrival[0]) == pytest.approx(span / SPEEDUP, abs=0.15)
    assert f"replayed {len(want)} samples" in proc.stdout


def test_missing_log_is_a_clear_error(tmp_path, capsys):
    assert main([str(tmp_path / "missing"), "--zenoh-listen", "tcp/127.0.0.1:0"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "no such file" in err
    assert main([str(tmp_path), "--speedup", "-1"]) == 2


def test_truncated_log_replays_the_part_that_exists(run, tmp_path):
    full, _ = load_samples(run.run_dir)
    data = run.mcap_path.read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[: len(data) * 2 // 3])
    part, scan = load_samples(tmp_path / "cut.mcap")
    assert scan.status.truncated and 0 < len(part) < len(full)
    assert set(part) <= set(full) and part[-1].t_s < full[-1].t_s
