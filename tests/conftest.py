"""Fixtures only (what tests share besides fixtures is in tests/support): the default
config and a factory of variants, real emulator and daemon processes, and the guard that
keeps the ``process`` marker honest."""

from __future__ import annotations

import pytest

from omni_hil.config import OmniConfig
from tests.support import guard
from tests.support.config import make_config
from tests.support.factory import closing_factory
from tests.support.harness import LoopHarness


@pytest.fixture(autouse=True)
def process_guard(request, monkeypatch):
    """A test without the ``process`` mark may not start a process nor open a Zenoh
    session (tests/support/guard.py): each attempt raises, and fails the test at teardown
    even if caught. Yields the Guard (None for a process test)."""
    if request.node.get_closest_marker("process") is not None:
        yield None
        return
    uses = sorted(guard.PROCESS_FIXTURES.intersection(request.fixturenames))
    if uses:
        pytest.fail(f"{request.node.nodeid} uses {', '.join(uses)} (fixtures that start processes): mark it process",
                    pytrace=False)
    g = guard.Guard(request.node.nodeid)
    g.install(monkeypatch)
    yield g
    if g.refused:
        pytest.fail(f"{request.node.nodeid}: {guard.MESSAGE}; refused: {'; '.join(g.refused)}", pytrace=False)


@pytest.fixture(scope="session")
def cfg() -> OmniConfig:
    return make_config()


@pytest.fixture
def cfg_with(cfg):
    """make(**dotted): the default config with overrides, ``section__field=value``."""
    def make(**dotted) -> OmniConfig:
        return make_config(cfg, **dotted)
    return make


@pytest.fixture
@guard.process_fixture
def loop(tmp_path):
    """make(**dotted): a LoopHarness on the default config with those overrides; all of
    them closed at teardown."""
    def build(**dotted) -> LoopHarness:
        return LoopHarness(tmp_path, make_config(**dotted))

    yield from closing_factory(build)
