"""Named implementations found through entry points (as python-can finds its interfaces and
pytest its plugins): a package registers a plant, for instance, under the group
``omni_hil.plants``, and omni_hil loads it by name without importing that package itself.
Control laws come the same way, the built-in ones too (group ``omni_hil.laws``)."""

from __future__ import annotations

from importlib.metadata import EntryPoint, entry_points
from typing import Any

PLANTS = "omni_hil.plants"
LAWS = "omni_hil.laws"      # name -> a subclass of omni_hil.control.laws.Law


class PluginError(LookupError):
    """No installed implementation by that name; str() lists the installed ones."""


def names(group: str) -> list[str]:
    return sorted(ep.name for ep in entry_points(group=group))


def find(group: str, name: str) -> EntryPoint | None:
    """The entry point ``name`` of ``group``, not loaded; None if none is installed."""
    for ep in entry_points(group=group, name=name):
        return ep
    return None


def load(group: str, name: str) -> Any:
    """The object the entry point ``name`` of ``group`` names."""
    for ep in entry_points(group=group, name=name):
        return ep.load()
    installed = ", ".join(names(group)) or "none"
    raise PluginError(f"no {group} entry point named {name!r} (installed: {installed})")
