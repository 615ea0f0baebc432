"""Control laws for the tests: the example plugin (examples/law_plugin), and a law
"installed" in this process: a module and a .dist-info with its entry point in a temporary
directory put on sys.path, which importlib.metadata finds as it finds an installed package."""

from __future__ import annotations

import sys
import textwrap
from pathlib import Path

from . import REPO

PLUGIN = REPO / "examples" / "law_plugin"
PLUGIN_CONFIG = PLUGIN / "joint_pd.yaml"


def plugin_module():
    """The example plugin's module, imported from its source (not installed)."""
    if str(PLUGIN) not in sys.path:
        sys.path.insert(0, str(PLUGIN))
    import omni_hil_joint_pd

    return omni_hil_joint_pd


def install_law(root: Path, monkeypatch, name: str, module: str, source: str, attr: str) -> None:
    """Make ``module`` (its ``source``) an installed distribution whose entry point ``name``
    in the group omni_hil.laws names ``module:attr``; undone at the test's end."""
    from omni_hil.config import schema

    root.mkdir(parents=True, exist_ok=True)
    (root / f"{module}.py").write_text(textwrap.dedent(source))
    info = root / f"{module}-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {module}\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[omni_hil.laws]\n{name} = {module}:{attr}\n")
    monkeypatch.syspath_prepend(str(root))
    monkeypatch.setattr(schema, "_LAW_CLASSES", {})       # forget what was looked up before
    monkeypatch.delitem(sys.modules, module, raising=False)


def install_plugin(root: Path, monkeypatch) -> None:
    """The example plugin as if installed, in this process: its source directory on
    sys.path and a .dist-info with its entry point (as its pyproject.toml declares it)."""
    from omni_hil.config import schema

    info = root / "omni_hil_joint_pd-0.1.0.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: omni-hil-joint-pd\nVersion: 0.1.0\n")
    (info / "entry_points.txt").write_text("[omni_hil.laws]\njoint_pd = omni_hil_joint_pd:JointPd\n")
    monkeypatch.syspath_prepend(str(PLUGIN))
    monkeypatch.syspath_prepend(str(root))
    monkeypatch.setattr(schema, "_LAW_CLASSES", {})
