"""Excite and identify through omni-bridge on the fake HD library, as real processes (the
bridge's 1 kHz servo loop, the daemon at 100 Hz). The fake's arm is not an Omni: per HD
joint an inertia of 1e-3 kg·m² with viscous damping 5e-3 N·m·s/rad, no gravity, no
coupling (omni_bridge/fakehd.c); identification must find that arm."""

from __future__ import annotations

import signal
import time

import pytest

from omni_hil.tools import excite, identify
from tests.support.bridge import BridgeHarness
from tests.support.config import TOLERANT, make_config

Q0_HD = (0.0, -0.26, -0.5)


@pytest.mark.process
@pytest.mark.slow     # an excitation of 24 s in real time through the bridge, then identify: 30-90 s
def test_identify_finds_the_fake_arm_through_the_bridge(tmp_path, fake_hd_lib):
    base = make_config()
    ec, ev = excite.design(base, excite.Design(duration_s=24.0, starts=1))
    assert ev["within_limits"]
    cfg = make_config(**{**TOLERANT, "bridge.library": str(fake_hd_lib), "controller.law": "excitation",
                         "controller.excitation": ec.model_dump(mode="json"), "reference.blend_s": 0.0})
    h = BridgeHarness(tmp_path, cfg)
    try:
        h.fake.set_angles(Q0_HD, hold=False)
        daemon = h.start_daemon()
        h.start_bridge()
        h.running()
        time.sleep(ec.duration_s + 1.0)
        assert h.status()["mode"] == "RUNNING"
        daemon.send_signal(signal.SIGTERM)
        daemon.wait(timeout=20)
    finally:
        h.close()
    (log,) = (tmp_path / "out").glob("run-*.mcap")
    r = identify.identify([log], [])
    p = dict(zip(r["fit"]["names"], r["fit"]["p"]))
    for name in ("m11_const", "m22", "m33"):
        assert p[name] == pytest.approx(1e-3, rel=0.10), (name, p)
    for name in ("c2sq", "s3sq", "k"):
        assert abs(p[name]) < 1e-4, (name, p)                 # no coupling: a tenth of the inertia
    for j in (1, 2, 3):
        assert p[f"b{j}"] == pytest.approx(5e-3, rel=0.20), p
        assert p[f"f{j}"] < 1e-3, p
    assert abs(p["g2"]) < 2e-3 and abs(p["g3"]) < 2e-3, p      # no gravity (the nominal's: 81 and 49 mN·m)
    # not an Omni: no emulator plant has these, and identify says which parameter
    assert r["twin"] is None and any(n in r["mapping_error"] for n in ("g2", "g3", "k"))
