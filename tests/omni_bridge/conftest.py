"""Fixtures only: the fake HD library, built once per session with cc, and omni-bridge
on it beside a real daemon (tests/support/bridge.py)."""

from __future__ import annotations

import pytest

from omni_bridge.fakelib import build
from tests.support.bridge import BridgeHarness
from tests.support.config import make_config
from tests.support.factory import closing_factory
from tests.support.guard import process_fixture


@pytest.fixture(scope="session")
@process_fixture
def fake_hd_lib(tmp_path_factory):
    out = build(tmp_path_factory.mktemp("fakehd"))
    if isinstance(out, str):
        pytest.skip(f"the fake OpenHaptics library cannot be built: {out}")
    return out


@pytest.fixture
@process_fixture
def bridge_loop(tmp_path, fake_hd_lib):
    """make(**dotted): a BridgeHarness on the default config with those overrides; all of
    them closed at teardown."""
    def build(**dotted) -> BridgeHarness:
        return BridgeHarness(tmp_path, make_config(**{"bridge.library": str(fake_hd_lib), **dotted}))

    yield from closing_factory(build)
