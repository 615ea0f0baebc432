"""The recorder's encoder alone (omni_hil/recording/recorder.py, RecordEncoder): the record
tuples a RecordIntake builds, in process, no file, no thread."""

from __future__ import annotations

import orjson

from omni_hil.config import with_overrides
from omni_hil.recording import schemas
from omni_hil.recording.recorder import RecordEncoder, RecordIntake
from omni_hil.tools import sim


class Capture(RecordIntake):
    def __init__(self) -> None:
        self.items: list[tuple] = []

    def _put(self, item: tuple) -> None:
        self.items.append(item)


def _cycles(cfg, duration_s: float = 1.0) -> list[tuple]:
    cap = Capture()
    sim.run(cfg, duration_s, recorder=cap)
    return cap.items


def test_a_cycle_is_io_and_cycle_and_at_the_viz_rate_joints_and_tf(cfg):
    c = with_overrides(cfg, {"recording.viz_rate_hz": 25.0})      # every 4th cycle at 100 Hz
    items = _cycles(c)
    enc = RecordEncoder(c, log_time_offset_ns=1000)
    out = [enc.encode(item) for item in items]
    for item, msgs in zip(items, out):
        topics = [topic for topic, _, _ in msgs]
        assert topics[:2] == [schemas.TOPIC_IO, schemas.TOPIC_CYCLE]
        assert topics[2:] in ([], [schemas.TOPIC_JOINTS, schemas.TOPIC_TF])
        assert {t for _, t, _ in msgs} == {item[2] + 1000}                # rx_ns + the offset
        io, cyc = orjson.loads(msgs[0][2]), orjson.loads(msgs[1][2])
        assert io["seq"] == cyc["seq"] == item[1] and io["state"] is not None
        assert schemas.diagnostics_from_cycle(cyc).torque_nm == item[6].torque_nm
    viz = [i for i, msgs in enumerate(out) if len(msgs) == 4]
    assert viz[0] == 0 and set(b - a for a, b in zip(viz, viz[1:])) == {4}
    # the same records through a second encoder: the same bytes
    again = RecordEncoder(c, log_time_offset_ns=1000)
    assert [again.encode(item) for item in items] == out


def test_the_other_records_are_one_message_each_on_their_topic(cfg):
    cap = Capture()
    cap.rejected(10, b"\x01" * 20, "bad_size", ["rejected: bad size"])
    cap.input("operator", 20, b'{"request": "enable"}', ["IDLE->ARMING"])
    cap.event(30, schemas.LOG_WARNING, "deadline miss: late")
    cap.status(40, {"mode": "RUNNING"})
    cap.cycle(7, 50, 1, b"s" * 96, b"c" * 72, None, None, 1234, None, ["ok"])   # no diagnostics: io only
    enc = RecordEncoder(cfg, log_time_offset_ns=5)
    (rej,), (inp,), (log,), (st,), (io,) = [enc.encode(item) for item in cap.items]
    assert [m[:2] for m in (rej, inp, log, st, io)] == [
        (schemas.TOPIC_IO, 15), (schemas.TOPIC_IO, 25), (schemas.TOPIC_LOG, 35), (schemas.TOPIC_STATUS, 45),
        (schemas.TOPIC_IO, 55)]
    assert orjson.loads(rej[2])["rejected"] == "bad_size" and orjson.loads(rej[2])["seq"] == -1
    assert orjson.loads(inp[2])["input"] == "operator" and orjson.loads(inp[2])["request"] == '{"request": "enable"}'
    assert orjson.loads(log[2])["message"] == "deadline miss: late" and orjson.loads(log[2])["timestamp"]["nsec"] == 35
    assert orjson.loads(st[2]) == {"mode": "RUNNING"}
    assert orjson.loads(io[2])["compute_ns"] == 1234 and orjson.loads(io[2])["decisions"] == ["ok"]
