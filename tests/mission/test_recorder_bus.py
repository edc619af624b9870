"""MCAP recorder read back by the mcap library; Zenoh bus seen by `mission.listen` in another process."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader
from pymavlink.dialects.v20 import ardupilotmega as mav

from contracts import topics
from contracts.bus import Bus, BusError
from mission.recorder import Recorder

PY = sys.executable


def test_mcap_read_back_with_summary_location_fix_and_mavlink(tmp_path):
    path = tmp_path / "run.mcap"
    rec = Recorder(path, metadata={"scenario": "test"}, chunk_size=4096)
    enc = mav.MAVLink(None, 1, 1)
    sent = {1: 0, 2: 0}
    for k in range(200):
        sysid = 1 + k % 2
        msg = enc.heartbeat_encode(2, 3, 0, 4, 4)
        raw = msg.pack(enc)
        rec.write_mavlink("in", sysid, msg, raw, t_s=k * 0.1)
        sent[sysid] += 1
        state = {"t": k * 0.1, "sysid": sysid, "lat_deg": -35.0 + k * 1e-6, "lon_deg": 149.0, "alt_amsl_m": 600.0,
                 "e_m": math.nan}
        rec.write(topics.topic_vehicle_state(sysid), state)
        rec.write_location(state)
    # COMMAND_LONG with NaN parameters must still be strict JSON
    cmd = enc.command_long_encode(1, 1, 22, 0, 0, 0, 0, math.nan, 0, 0, 30.0)
    rec.write_mavlink("out", 1, cmd, cmd.pack(enc), t_s=20.0)
    rec.close()

    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count == 2 * 200 + 200 + 1
        assert len(summary.chunk_indexes) > 1  # chunked
        by_topic = {}
        for schema, channel, message in reader.iter_messages():
            by_topic.setdefault(channel.topic, []).append((schema, channel, json.loads(message.data)))
    fixes = {t: v for t, v in by_topic.items() if t.endswith("/location")}
    assert sorted(fixes) == [topics.topic_location(1), topics.topic_location(2)]
    schema, channel, fix = fixes[topics.topic_location(1)][3]
    assert schema.name == "foxglove.LocationFix" and schema.encoding == "jsonschema"
    assert channel.message_encoding == "json"
    assert set(json.loads(schema.data)["properties"]) <= set(fix)
    assert len(fix["position_covariance"]) == 9
    assert [len(by_topic[topics.topic_mavlink("in", s)]) for s in (1, 2)] == [sent[1], sent[2]]
    (out,) = by_topic[topics.topic_mavlink("out", 1)]
    assert out[2]["fields"]["param4"] is None and out[2]["type"] == "COMMAND_LONG"
    assert by_topic[topics.topic_vehicle_state(1)][0][2]["e_m"] is None


_WRITER = textwrap.dedent("""
    import sys, time
    from mission.recorder import Recorder
    rec = Recorder(sys.argv[1], flush_interval_s=0.2)
    k = 0
    while True:
        rec.write("/tracks", {"t": k * 0.01, "tracks": [], "k": k})
        k += 1
        if k == 2000:
            print("ready", flush=True)
        time.sleep(0.0005)
""")


def test_killed_recorder_leaves_a_readable_file(tmp_path):
    path = tmp_path / "killed.mcap"
    proc = subprocess.Popen([PY, "-c", _WRITER, str(path)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "ready"
    time.sleep(0.5)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    ks = []
    with open(path, "rb") as f:
        try:
            for _s, _c, m in NonSeekingReader(f).iter_messages(log_time_order=False):
                ks.append(json.loads(m.data)["k"])
        except (McapError, EOFError, ValueError):
            pass  # the cut end
    assert len(ks) >= 2000 and ks == list(range(len(ks)))


def _listen(port, *extra):
    return subprocess.Popen([PY, "-m", "mission.listen", "firefight/**", "--connect", f"tcp/127.0.0.1:{port}",
                             *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_listen_in_another_process_prints_json_lines(tcp_port):
    bus = Bus(listen=[f"tcp/127.0.0.1:{tcp_port}"])
    proc = _listen(tcp_port, "--count", "3", "--duration", "20")
    try:
        deadline = time.monotonic() + 15
        k = 0
        while proc.poll() is None and time.monotonic() < deadline:
            bus.publish(topics.KEY_TRACKS, {"t": k, "tracks": [], "x": math.nan})
            bus.publish(topics.key_vehicle_state(2), {"t": k, "sysid": 2})
            k += 1
            time.sleep(0.1)
        out, err = proc.communicate(timeout=10)
    finally:
        bus.close()
    lines = [json.loads(ln) for ln in out.splitlines()]
    assert proc.returncode == 0 and len(lines) == 3, err
    keys = {ln["key"] for ln in lines}
    assert keys <= {topics.KEY_TRACKS, topics.key_vehicle_state(2)}
    tracks = [ln["value"] for ln in lines if ln["key"] == topics.KEY_TRACKS]
    assert all(v["x"] is None for v in tracks)  # NaN went out as null


def test_bad_endpoint_is_a_clear_error():
    with pytest.raises(BusError, match="endpoint"):
        Bus(listen=["not-an-endpoint"])


def test_listen_bad_endpoint_exits_nonzero_without_traceback():
    r = subprocess.run([PY, "-m", "mission.listen", "--connect", "nonsense"], capture_output=True, text=True,
                       timeout=30)
    assert r.returncode == 2 and "Traceback" not in r.stderr and "endpoint" in r.stderr
