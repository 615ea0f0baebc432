"""The layout's rules, read from the code's own imports (every import, inside functions too):
omni_hil's subpackages depend downward only, no modules import each other in a loop, and
omni_hil never imports device_emulator or omni_bridge (they depend on it; it finds a plant
through entry points, omni_hil.plugins)."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

from tests.support import REPO

PACKAGES = ("omni_hil", "device_emulator", "omni_bridge")

# omni_hil's layers, bottom first: a module may import its own layer and those below.
# testing (check_law, for a law's tests) sits on top: nothing of the package's own imports it.
LAYERS = [("config", "plugins"), ("control",), ("protocol",), ("runtime",), ("recording",), ("daemon",),
          ("tools",), ("commands",), ("cli",), ("testing",)]
LAYER_OF = {name: i for i, names in enumerate(LAYERS) for name in names}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports(path: Path, text: str | None = None) -> list[tuple[int, str]]:
    """(line, absolute module) of every import in the file that names one of PACKAGES.
    ``from pkg import name`` counts as an import of pkg.name when that is a module."""
    me = module_name(path)
    here = me.split(".") if path.name == "__init__.py" else me.split(".")[:-1]
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8") if text is None else text)):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = (here[: len(here) - node.level + 1] if node.level else [])
            mod = ".".join(base + ([node.module] if node.module else []))
            for a in node.names:
                sub = f"{mod}.{a.name}"
                is_module = (REPO / sub.replace(".", "/")).is_dir() or (REPO / (sub.replace(".", "/") + ".py")).is_file()
                out.append((node.lineno, sub if is_module else mod))
    return [(ln, m) for ln, m in out if m.split(".")[0] in PACKAGES]


def sources() -> list[Path]:
    return sorted(p for pkg in PACKAGES for p in (REPO / pkg).rglob("*.py"))


GRAPH = {module_name(p): (p, imports(p)) for p in sources()}


def layer(mod: str) -> int | None:
    parts = mod.split(".")
    if parts[0] != "omni_hil":
        return None
    return LAYER_OF.get(parts[1], 0) if len(parts) > 1 else 0


def test_omni_hil_imports_neither_device_package_and_they_import_not_each_other():
    wrong = []
    for mod, (path, deps) in GRAPH.items():
        top = mod.split(".")[0]
        for ln, dep in deps:
            dtop = dep.split(".")[0]
            if dtop != top and dtop != "omni_hil":
                wrong.append(f"{path.relative_to(REPO)}:{ln} imports {dep}")
    assert not wrong, "imports against the packages' direction:\n" + "\n".join(wrong)


def test_omni_hil_subpackages_import_downward_only():
    wrong = []
    for mod, (path, deps) in GRAPH.items():
        if layer(mod) is None:
            continue
        for ln, dep in deps:
            if layer(dep) is not None and layer(dep) > layer(mod):
                wrong.append(f"{path.relative_to(REPO)}:{ln} ({mod.split('.')[1]}) imports {dep} from a layer above")
    assert not wrong, "upward imports:\n" + "\n".join(wrong)


def test_every_omni_hil_subpackage_has_a_layer_and_a_docstring_saying_what_it_decides():
    for d in sorted(p for p in (REPO / "omni_hil").iterdir() if p.is_dir() and (p / "__init__.py").is_file()):
        assert d.name in LAYER_OF, f"omni_hil/{d.name} has no place in LAYERS"
        assert ast.get_docstring(ast.parse((d / "__init__.py").read_text(encoding="utf-8"))), d


def test_no_modules_import_each_other_in_a_loop():
    index, low, stack, on, cycles = {}, {}, [], set(), []

    def visit(v: str) -> None:        # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for _, w in GRAPH[v][1]:
            w = w if w in GRAPH else w.rpartition(".")[0]   # a name imported from a module
            if w not in GRAPH:
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in GRAPH:
        if v not in index:
            visit(v)
    assert not cycles, f"modules that import each other in a loop: {cycles}"


def test_omni_hil_loads_nothing_by_a_computed_name():
    """A plant or a law comes through omni_hil.plugins (entry points), not import_module."""
    found = [f"{p.relative_to(REPO)}:{n.lineno}" for p in (REPO / "omni_hil").rglob("*.py")
             for n in ast.walk(ast.parse(p.read_text(encoding="utf-8")))
             if isinstance(n, ast.Attribute) and n.attr == "import_module"
             or isinstance(n, ast.Name) and n.id == "__import__"]
    assert not found, found


MAX_LINES = 420      # "about 400": a module longer than that says in its docstring why it is one module


def long_modules_without_a_reason(paths) -> list[str]:
    """The modules over MAX_LINES whose docstring does not give their length a reason (the
    reason names it in lines: "its length (some 660 lines ...) is the tree's")."""
    out = []
    for p in paths:
        text = p.read_text(encoding="utf-8")
        n = len(text.splitlines())
        if n > MAX_LINES and " lines" not in (ast.get_docstring(ast.parse(text)) or ""):
            out.append(f"{p.relative_to(REPO)}: {n} lines, and its docstring does not say why")
    return out


def test_no_module_is_long_without_saying_why():
    """A long module is split along a seam (cli.py into omni_hil/commands/, bench.py's report
    apart from its measurements) or says why it is one (config/schema.py: the one tree)."""
    found = long_modules_without_a_reason(sorted((REPO / "omni_hil").rglob("*.py")))
    assert not found, "\n".join(found)


def test_a_long_module_without_a_reason_is_found(tmp_path, monkeypatch):
    monkeypatch.setattr(sys.modules[__name__], "REPO", tmp_path)
    long = tmp_path / "long.py"
    long.write_text('"""A module."""\n' + "x = 1\n" * MAX_LINES)
    assert long_modules_without_a_reason([long]) == [f"long.py: {MAX_LINES + 1} lines, and its docstring does not say why"]
    long.write_text('"""A module, one of 421 lines: the reason."""\n' + "x = 1\n" * MAX_LINES)
    assert long_modules_without_a_reason([long]) == []


@pytest.mark.parametrize("bad, rule", [
    ("from omni_hil.tools import sim\n", test_omni_hil_subpackages_import_downward_only),
    ("from device_emulator import plant\n", test_omni_hil_imports_neither_device_package_and_they_import_not_each_other),
    ("def f():\n    from omni_hil.control import cycle\n", test_no_modules_import_each_other_in_a_loop),
])
def test_the_rules_catch_a_violation(bad, rule, monkeypatch):
    """Each rule fails on a module that breaks it: an upward import in control, the
    emulator imported by omni_hil, safety importing the cycle that imports it."""
    victim = REPO / "omni_hil" / "control" / "safety.py"
    real = victim.read_text(encoding="utf-8")
    monkeypatch.setitem(GRAPH, "omni_hil.control.safety", (victim, imports(victim, real + bad)))
    with pytest.raises(AssertionError):
        rule()
