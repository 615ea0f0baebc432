"""The suite's own rules (issue 15, tests by kind): test modules share code only through
tests/support, never by importing each other; conftest.py files hold fixtures; and a test
that starts a process or opens a Zenoh session without the ``process`` mark fails."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest
import zenoh

from tests.support import REPO
from tests.support.guard import ProcessNotMarked

TESTS = REPO / "tests"
SUPPORT = TESTS / "support"


def _imported(path: Path) -> list[tuple[int, str, int]]:
    """(line, module, relative level) of every import in the file, inside functions too."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name, 0) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            out.append((node.lineno, node.module or "", node.level))
    return out


def test_no_test_module_imports_another_only_tests_support():
    wrong = []
    for path in sorted(TESTS.rglob("*.py")):
        in_support = SUPPORT in path.parents
        for ln, mod, level in _imported(path):
            where = f"{path.relative_to(REPO)}:{ln}"
            if level and not in_support:
                wrong.append(f"{where} imports relatively ({'.' * level}{mod}): import from tests.support")
            elif mod.split(".")[0] == "tests" and mod != "tests.support" and not mod.startswith("tests.support."):
                wrong.append(f"{where} imports {mod}")
    assert not wrong, "test modules share through tests/support only:\n" + "\n".join(wrong)


def test_conftest_files_hold_fixtures_and_hooks_only():
    wrong = []
    for path in sorted(TESTS.rglob("conftest.py")):
        for node in ast.parse(path.read_text(encoding="utf-8")).body:
            where = f"{path.relative_to(REPO)}:{node.lineno}"
            if isinstance(node, ast.ClassDef):
                wrong.append(f"{where} class {node.name}")
            elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and not node.name.startswith("pytest_"):
                if not any("fixture" in ast.unparse(d) for d in node.decorator_list):
                    wrong.append(f"{where} def {node.name} is not a fixture")
    assert not wrong, "helpers belong in tests/support:\n" + "\n".join(wrong)


def test_an_unmarked_test_can_start_no_process_and_open_no_session(process_guard):
    for attempt in (lambda: subprocess.run([sys.executable, "-c", "pass"]),
                    lambda: subprocess.Popen(["true"]),
                    lambda: zenoh.open(zenoh.Config())):
        with pytest.raises(ProcessNotMarked, match="this test starts a process / opens a Zenoh session: mark it process"):
            attempt()
    assert len(process_guard.refused) == 3
    process_guard.refused.clear()      # else the guard fails this test at teardown, as it should


@pytest.mark.process
def test_a_process_test_is_not_guarded(process_guard):
    assert process_guard is None
    assert subprocess.run([sys.executable, "-c", "pass"]).returncode == 0
