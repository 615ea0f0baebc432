"""The flight recorder, replay and analysis, on real MCAP files read back with the
independent ``mcap`` library."""

from __future__ import annotations

import base64
import json
import os
import signal
import struct
import time
from pathlib import Path

import jsonschema
import pytest
import yaml
from mcap.reader import make_reader
from mcap.writer import Writer

from omni_hil.recording import logs, schemas
from omni_hil.tools import sim
from omni_hil.config import with_overrides
from omni_hil.recording.recorder import Recorder
from omni_hil.tools.replay import replay
from tests.support import REPO
from tests.support.cli import run_cli
from tests.support.guard import process_fixture
from tests.support.harness import start_running
from tests.support.net import free_port


def read_all_and_validate(path: Path) -> dict[str, int]:
    """Every message decoded and validated against the schema stored in the file."""
    counts: dict[str, int] = {}
    validators: dict[int, jsonschema.Draft202012Validator] = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None, "file not finished"
        for schema, channel, message in reader.iter_messages():
            assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
            if schema.id not in validators:
                validators[schema.id] = jsonschema.Draft202012Validator(json.loads(schema.data))
            validators[schema.id].validate(json.loads(message.data))
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
        names = {m.name for m in reader.iter_metadata()}
    assert {"omni_hil.config", "omni_hil.software", "omni_hil.run"} <= names
    return counts


@pytest.fixture(scope="module")
@process_fixture
def sim_log(tmp_path_factory):
    out = tmp_path_factory.mktemp("simlog")
    res = run_cli("omni_hil.cli", "sim", "--duration", "60", "--out", str(out))
    assert res.returncode == 0, res.stderr
    return out / "sim.mcap", json.loads((out / "summary.json").read_text())


@pytest.mark.process
def test_sim_log_reads_back_whole_with_an_independent_reader(sim_log):
    path, summary = sim_log
    counts = read_all_and_validate(path)
    assert counts[schemas.TOPIC_IO] == counts[schemas.TOPIC_CYCLE] == summary["cycles"] == 6000
    assert counts[schemas.TOPIC_TF] == counts[schemas.TOPIC_JOINTS] > 0


def _library_messages(path: Path, topics=None) -> list[tuple[str, int, bytes]]:
    with open(path, "rb") as f:
        return [(c.topic, m.log_time, m.data) for _, c, m in make_reader(f).iter_messages(topics, log_time_order=False)]


@pytest.mark.process
@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_the_fast_reader_yields_what_the_library_reads(tmp_path, compression):
    """logs.iter_messages splits chunks itself (for replay's speed): the same messages, in
    the same order, as the mcap library's reader, whole and filtered by topic."""
    path = _short_sim_log(tmp_path, "--set", f"recording.compression={compression}")
    for topics in (None, [schemas.TOPIC_IO, schemas.TOPIC_CYCLE], [schemas.TOPIC_TF]):
        info = logs.read_info(path)
        ours = list(logs.iter_messages(info, topics))
        assert not info.truncated, info.end_note
        assert ours == _library_messages(path, topics) and len(ours) > 0


def _short_sim_log(tmp_path: Path, *args: str) -> Path:
    res = run_cli("omni_hil.cli", "sim", "--duration", "10", "--out", str(tmp_path), *args)
    assert res.returncode == 0, res.stderr
    path = tmp_path / "sim.mcap"
    with open(path, "rb") as f:
        assert len(make_reader(f).get_summary().chunk_indexes) >= 3
    return path


@pytest.mark.process
def test_a_chunk_damaged_inside_is_reported_not_read_past(tmp_path):
    path = _short_sim_log(tmp_path)
    data = bytearray(path.read_bytes())
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    ci = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)[1]
    bad = tmp_path / "bad.mcap"
    # the second chunk's compressed bytes garbled: it cannot decompress
    start = ci.chunk_start_offset + ci.chunk_length - ci.compressed_size
    data[start:start + 64] = bytes(64)
    bad.write_bytes(bytes(data))
    info = logs.read_info(bad)
    got = list(logs.iter_messages(info))
    assert info.truncated and "damaged" in info.end_note
    assert got == _library_messages(path)[:len(got)] and len(got) > 0   # the first chunk, intact


def test_channels_and_schemas_are_documented():
    readme = (REPO / "README.md").read_text()
    for topic, schema in schemas.CHANNELS.items():
        assert f"`{topic}`" in readme and f"`{schema['title']}`" in readme


@pytest.mark.process
def test_replay_of_a_sim_log_is_identical(sim_log):
    path, _ = sim_log
    res = run_cli("omni_hil.cli", "replay", str(path), "--check")
    assert res.returncode == 0, res.stdout + res.stderr
    assert "identical, 6000 cycles" in res.stdout


def _copy_log(src: Path, dst: Path, edit_metadata=lambda name, md: md, edit_message=lambda topic, data: data) -> None:
    """Copy a log record by record with the mcap library, through the two editors."""
    with open(src, "rb") as f, open(dst, "wb") as g:
        reader = make_reader(f)
        w = Writer(g)
        w.start()
        for m in reader.iter_metadata():
            w.add_metadata(m.name, edit_metadata(m.name, dict(m.metadata)))
        ids: dict[int, int] = {}
        sids: dict[int, int] = {}
        for schema, channel, message in reader.iter_messages():
            if schema.id not in sids:
                sids[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in ids:
                ids[channel.id] = w.register_channel(channel.topic, channel.message_encoding, sids[schema.id])
            w.add_message(ids[channel.id], message.log_time, edit_message(channel.topic, message.data),
                          message.publish_time)
        w.finish()


def _alter_one_torque(src: Path, dst: Path, at_seq: int) -> float:
    """Copy a log, changing one recorded command torque by one ulp."""
    changed = []

    def edit(topic: str, data: bytes) -> bytes:
        if topic != schemas.TOPIC_IO:
            return data
        rec = json.loads(data)
        if rec["seq"] != at_seq:
            return data
        cmd = bytearray(base64.b64decode(rec["command"]))
        (t1,) = struct.unpack_from("<d", cmd, 48)
        changed.append(t1)
        struct.pack_into("<d", cmd, 48, float.fromhex(t1.hex()) + abs(t1) * 2.0 ** -52 + 5e-324)
        rec["command"] = base64.b64encode(bytes(cmd)).decode()
        return json.dumps(rec).encode()

    _copy_log(src, dst, edit_message=edit)
    assert changed
    return changed[0]


def _edit_recorded_config(src: Path, dst: Path, edit) -> None:
    def md(name: str, m: dict) -> dict:
        if name == "omni_hil.config":
            data = yaml.safe_load(m["yaml"])
            edit(data)
            m["yaml"] = yaml.safe_dump(data)
        return m
    _copy_log(src, dst, edit_metadata=md)


@pytest.mark.process
def test_a_log_older_than_a_config_field_replays_with_its_default_and_says_so(sim_log, tmp_path):
    path, _ = sim_log
    old = tmp_path / "old.mcap"
    _edit_recorded_config(path, old, lambda d: (d["daemon"].pop("start_at_rest_window_s"),
                                                d["safety"].pop("device_time_tolerance_periods")))
    res = run_cli("omni_hil.cli", "replay", str(old), "--check")
    assert res.returncode == 0, res.stdout + res.stderr
    assert "identical, 6000 cycles" in res.stdout
    note = res.stderr.partition("predates the config fields ")[2].partition(":")[0]
    assert sorted(note.split(", ")) == ["daemon.start_at_rest_window_s", "safety.device_time_tolerance_periods"], res.stderr


@pytest.mark.process
def test_a_log_whose_config_does_not_fit_is_a_clear_error(sim_log, tmp_path):
    path, _ = sim_log
    bad = tmp_path / "bad.mcap"
    _edit_recorded_config(path, bad, lambda d: d["loop"].update(rate_hz="fast", from_the_future=1))
    res = run_cli("omni_hil.cli", "replay", str(bad), "--check")
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert "the recorded config does not load here" in res.stderr and "loop.rate_hz" in res.stderr
    assert "loop.from_the_future" in res.stderr


@pytest.mark.process
def test_replay_catches_a_log_altered_in_one_torque(sim_log, tmp_path):
    path, _ = sim_log
    bad = tmp_path / "altered.mcap"
    _alter_one_torque(path, bad, at_seq=4321)
    res = run_cli("omni_hil.cli", "replay", str(bad), "--check")
    assert res.returncode == 1
    assert "first divergence at seq 4321" in res.stdout and "torque_nm[1]" in res.stdout


@pytest.mark.process
def test_analyze_matches_the_run_and_draws_the_figures(sim_log, tmp_path):
    path, summary = sim_log
    res = run_cli("omni_hil.cli", "analyze", str(path), "--out", str(tmp_path / "a"), "--no-progress")
    assert res.returncode == 0, res.stderr
    m = json.loads((tmp_path / "a" / "metrics.json").read_text())
    assert abs(m["rms_error_m"] - summary["rms_error_m"]) <= 1e-9
    assert m["cycles"] == summary["cycles"] and m["max_abs_torque_nm"] == summary["max_abs_torque_nm"]
    assert m["truncated"] is False
    import matplotlib.image as mpimg

    assert not (tmp_path / "a" / "timing.png").exists()      # a sim has no wall-clock timing (test_analyze.py)
    for name in ("fig3_error.png", "fig4_trajectory.png", "fig5_torque.png", "fig6_phi_hat.png"):
        p = tmp_path / "a" / name
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        img = mpimg.imread(p)
        assert img.shape[0] > 300 and img.shape[1] > 500 and img.std() > 0.01  # not blank


def test_a_full_queue_drops_and_counts_never_blocks(cfg, tmp_path):
    c = with_overrides(cfg, {"recording.queue_records": 16})
    rec = Recorder(c, tmp_path, "q", "sim")
    diags = []
    sim.run(c, 1.0, on_cycle=lambda s, d: diags.append((s, d)))
    t0 = time.perf_counter()
    for s, d in diags * 20:
        rec.cycle(s.seq, s.t_ns, 0, b"x" * 96, b"y" * 72, d, None, None, None)  # ctrl None: encoder must not be reached
    enqueue_s = time.perf_counter() - t0
    rec._stop.set()
    rec._thread.join(timeout=5)
    total = len(diags) * 20
    assert rec.dropped > 0 and rec.enqueued + rec.dropped == total
    assert enqueue_s < 1.0  # 2000 hand-overs: nothing waited for the writer


@pytest.mark.long
def test_rotation_keeps_each_file_self_describing_and_replayable(cfg, tmp_path):
    c = with_overrides(cfg, {"recording.rotate_max_bytes": 1_000_000, "recording.chunk_interval_s": 0.05})
    rec = Recorder(c, tmp_path, "rot", "sim")
    # paced so that the writer thread flushes (and may rotate) between records
    sim.run(c, 60.0, recorder=rec, on_cycle=lambda s, d: time.sleep(0.0002) if s.seq % 10 == 0 else None)
    counters = rec.close()
    files = [Path(p) for p in counters["files"]]
    assert len(files) >= 2 and counters["records_dropped"] == 0
    total = 0
    for i, p in enumerate(files):
        counts = read_all_and_validate(p)
        r = replay(p)
        assert r.divergence is None, f"{p.name}: {r.divergence}"
        assert r.seeded_runs == (0 if i == 0 else 1)
        total += counts[schemas.TOPIC_CYCLE]
    assert total == 6000


@pytest.mark.process
def test_unwritable_log_path_fails_clearly_before_anything_opens(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    res = run_cli("omni_hil.cli", "run", "--out", str(blocker / "sub"), "--duration", "1")
    assert res.returncode == 1 and "cannot record" in res.stderr


@pytest.mark.process
def test_demo_log_replays_identical_and_reads_back(tmp_path):
    res = run_cli("omni_hil.cli", "demo", "--duration", "5", "--out", str(tmp_path / "d"),
                  "--set", "daemon.stale_after_periods=20", "--set", "device.watchdog_periods=20", timeout=120)
    assert res.returncode == 0, res.stderr + res.stdout
    logs = sorted((tmp_path / "d").glob("*.mcap"))
    assert len(logs) == 1
    counts = read_all_and_validate(logs[0])
    assert counts[schemas.TOPIC_CYCLE] > 400 and counts[schemas.TOPIC_STATUS] > 10
    res = run_cli("omni_hil.cli", "replay", str(logs[0]), "--check")
    assert res.returncode == 0 and "identical" in res.stdout, res.stdout
    # the daemon's decisions too: every input, the transitions and the stop among them
    assert "decisions identical" in res.stdout, res.stdout
    n_decisions = int(res.stdout.split("decisions identical, ")[1].split(" inputs, ")[1].split(" ")[0])
    assert n_decisions >= 3, res.stdout           # enable, arm still, stop at least
    # a receive time moved past the stale threshold while RUNNING would have faulted the
    # daemon: replay catches it, naming the record and the decision
    moved = tmp_path / "moved.mcap"
    stale_ns = round(0.25 * 1e9)                # past the default daemon.ride_through_s: a fault, not a stall
    hit = []
    target = _steadiest_running_seq(logs[0], round(1e9 / 100.0))

    def move(topic: str, data: bytes) -> bytes:
        rec = json.loads(data)
        if topic != schemas.TOPIC_IO or rec.get("run") is None or hit or rec["seq"] != target:
            return data
        hit.append(rec["seq"])
        rec["rx_ns"] += stale_ns + 1
        return json.dumps(rec).encode()

    _copy_log(logs[0], moved, edit_message=move)
    res = run_cli("omni_hil.cli", "replay", str(moved), "--check")
    assert res.returncode == 1, res.stdout + res.stderr
    assert "first decision divergence at /omni/io record" in res.stdout and "stale_input" in res.stdout, res.stdout
    assert f"seq {hit[0]}" in res.stdout
    summary = json.loads((tmp_path / "d" / "summary.json").read_text())
    assert summary["recording"]["records_dropped"] == 0
    res = run_cli("omni_hil.cli", "analyze", str(logs[0]), "--out", str(tmp_path / "a"), "--no-progress")
    m = json.loads((tmp_path / "a" / "metrics.json").read_text())
    assert abs(m["rms_error_m"] - summary["rms_error_m"]) <= 1e-9
    assert m["deadline_misses"] == summary["deadline_misses"]


def _steadiest_running_seq(log: Path, period_ns: int, half: int = 20) -> int:
    """The seq of a state, RUNNING, 200 or later, amid the steadiest stretch of the log: the
    least worst deviation from the period over the `half` states each side. A record moved
    there is judged by the stale rule alone; one inside a real stall of a busy host (a
    ride-through under way) was judged differently, and the test took that for a miss."""
    recs = [json.loads(d) for _, _, d in logs.iter_messages(logs.read_info(log), [schemas.TOPIC_IO])]
    recs = [r for r in recs if "seq" in r]
    best, best_dev = None, None
    for i in range(half, len(recs) - half):
        window = recs[i - half:i + half + 1]
        if recs[i]["seq"] < 200 or any(r.get("run") is None for r in window):
            continue
        dev = max(abs(b["rx_ns"] - a["rx_ns"] - period_ns) for a, b in zip(window, window[1:]))
        if best_dev is None or dev < best_dev:
            best, best_dev = recs[i]["seq"], dev
    assert best is not None, "no RUNNING stretch of 41 states from seq 200 on in the demo's log"
    return best


def _children(pid: int) -> list[int]:
    return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]


@pytest.mark.process
@pytest.mark.parametrize("killed", ["daemon", "daemon and recorder"])
def test_kill_9_leaves_a_log_analyze_and_replay_read_to_its_end(loop, tmp_path, killed):
    """kill -9 of the daemon: its recorder process sees the pipe close, drains and finishes
    the file, so the log is complete up to the last cycle and the recorder exits. kill -9
    of both (an OOM kill of the cgroup): the file is truncated, readable up to its last
    chunk (recording.chunk_interval_s)."""
    h = loop(daemon__stale_after_periods=20.0)
    start_running(h)
    time.sleep(2.0)
    st = h.status()
    daemon = h.procs[0]
    (recorder,) = _children(daemon.pid)
    if killed != "daemon":
        os.kill(recorder, signal.SIGKILL)
    daemon.send_signal(signal.SIGKILL)
    daemon.wait()
    deadline = time.monotonic() + 20.0
    while Path(f"/proc/{recorder}").exists() and time.monotonic() < deadline:
        time.sleep(0.05)                    # the recorder finishes the file and exits by itself
    assert not Path(f"/proc/{recorder}").exists(), "the recorder process outlived its daemon"
    running_s = st["cycles_this_run"] / h.cfg.loop.rate_hz
    logs = sorted((tmp_path / "out").glob("*.mcap"))
    assert len(logs) == 1
    res = run_cli("omni_hil.cli", "analyze", str(logs[0]), "--out", str(tmp_path / "a"), "--no-progress")
    assert res.returncode == 0, res.stderr
    m = json.loads((tmp_path / "a" / "metrics.json").read_text())
    if killed == "daemon":
        assert m["truncated"] is False and "TRUNCATED" not in res.stdout
        assert m["cycles"] >= running_s * h.cfg.loop.rate_hz      # every cycle up to the kill
    else:
        assert m["truncated"] is True and "TRUNCATED" in res.stdout and "ends at" in res.stdout
        # readable up to at most a second before the kill: at least what had run when we asked, minus 1 s
        assert m["cycles"] >= (running_s - 1.0) * h.cfg.loop.rate_hz
    res = run_cli("omni_hil.cli", "replay", str(logs[0]), "--check")
    assert res.returncode == 0 and "identical" in res.stdout, res.stdout + res.stderr


def _ws_messages(port: int, want: int, timeout_s: float = 10.0) -> list[dict]:
    """A minimal WebSocket client: handshake, then read text frames (JSON) until `want`."""
    import os
    import socket as _s

    sock = _s.create_connection(("127.0.0.1", port), timeout=timeout_s)
    key = base64.b64encode(os.urandom(16)).decode()
    sock.sendall((f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                  f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
                  "Sec-WebSocket-Protocol: foxglove.sdk.v1, foxglove.websocket.v1\r\n\r\n").encode())
    buf = b""
    while b"\r\n\r\n" not in buf:
        buf += sock.recv(4096)
    head, buf = buf.split(b"\r\n\r\n", 1)
    assert b" 101 " in head.split(b"\r\n")[0], head

    def need(n: int) -> bytes:
        nonlocal buf
        while len(buf) < n:
            chunk = sock.recv(65536)
            if not chunk:
                raise ConnectionError("closed")
            buf += chunk
        out, buf = buf[:n], buf[n:]
        return out

    msgs = []
    try:
        while len(msgs) < want:
            b0, b1 = need(2)
            n = b1 & 0x7F
            if n == 126:
                n = struct.unpack(">H", need(2))[0]
            elif n == 127:
                n = struct.unpack(">Q", need(8))[0]
            payload = need(n)
            if b0 & 0x0F == 1:
                msgs.append(json.loads(payload))
    finally:
        sock.close()
    return msgs


@pytest.mark.process
def test_foxglove_live_view_advertises_the_recorded_channels(loop):
    port = free_port()
    h = loop(recording__foxglove_port=port)
    h.start_emulator()
    h.start_daemon("--foxglove")
    h.wait_status(lambda s: s["link_up"], what="link up")
    msgs = _ws_messages(port, want=2)
    assert msgs[0]["op"] == "serverInfo"
    adv = [m for m in msgs if m["op"] == "advertise"]
    topics = {c["topic"]: c for m in adv for c in m["channels"]}
    assert set(schemas.CHANNELS) <= set(topics)
    assert topics[schemas.TOPIC_TF]["schemaName"] == "foxglove.FrameTransforms"
    assert topics[schemas.TOPIC_CYCLE]["encoding"] == "json"


def test_a_rotation_due_after_the_last_record_leaves_no_empty_file(cfg, tmp_path):
    """A file big enough to rotate is finished, and the next one opened, by the next
    message, not by the flush: a writer that caught up with the loop at the end and flushed
    past the size left an empty continuation (a file with no cycle, as a loaded host showed)."""
    from omni_hil.recording.recorder import McapSink

    c = with_overrides(cfg, {"recording.rotate_max_s": 1.0})
    sink = McapSink(c, tmp_path, "lazy", "sim", live=False)
    line = [(schemas.TOPIC_LOG, 1, schemas.encode_log(1, schemas.LOG_INFO, "a line"))]
    sink.write(line)
    sink.flush(time.monotonic() + 2.0)            # past the age: due, but no file yet
    assert sink.files == [tmp_path / "lazy.mcap"]
    sink.write(line)                              # the next message opens the next file
    sink.flush(time.monotonic())                  # a young file: not due
    sink.finish()
    assert sink.files == [tmp_path / "lazy.mcap", tmp_path / "lazy-001.mcap"]
    assert [sum(1 for _ in logs.iter_messages(logs.read_info(p), [schemas.TOPIC_LOG])) for p in sink.files] == [1, 1]
