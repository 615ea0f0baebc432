"""The documentation (README.md, docs/*.md) against the commands it documents.

- Every subcommand and option that ``--help`` shows for ``omni-hil`` (and each of its
  subcommands), ``omni-emulator`` and ``omni-bridge`` appears in the docs, in a mention of
  its own command (``omni-hil analyze ... --no-progress``), and so does each choice of a
  positional argument (``omni-hil ctl status|enable|...``).
- A mention of a command names only options (and, for ``omni-hil``, subcommands) that its
  ``--help`` shows, and no ``--option`` anywhere in the docs is one none of them has.
- Every relative link points at a file and a heading that exist, and every repository path
  the docs quote in backticks exists (a file the docs cite and the repository lacks fails).

The parsers are taken in-process: ``omni_hil.cli.build_parser()``, one subcommand for each
command of the registry (``omni_hil.commands.COMMANDS``, and every command module in
omni_hil/commands/ must be in it), ``omni_bridge.cli.build_parser()``, and the one
``device_emulator.cli.main`` builds, caught at ``parse_args``. A mention is a command's name in code (an inline code span, or a line of
a fenced block, with its ``\\`` continuations) up to the end of that code or a shell
separator."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PROGRAMS = ("omni-hil", "omni-emulator", "omni-bridge")
# --options of other tools the docs show, and the tool: allowed, and nowhere near our commands
FOREIGN_OPTIONS = {"--now": "systemctl enable --now", "--system": "useradd --system"}


def doc_files() -> list[Path]:
    return [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]


# ------------------------------------------------------------------------ the parsers
class _Caught(Exception):
    def __init__(self, parser: argparse.ArgumentParser):
        self.parser = parser


def _emulator_parser() -> argparse.ArgumentParser:
    """device_emulator.cli.main builds its parser inside main(): take it at parse_args."""
    from device_emulator import cli

    original = argparse.ArgumentParser.parse_args

    def catch(self, *args, **kwargs):
        raise _Caught(self)

    argparse.ArgumentParser.parse_args = catch
    try:
        cli.main(["--help"])
    except _Caught as caught:
        return caught.parser
    finally:
        argparse.ArgumentParser.parse_args = original
    raise AssertionError("device_emulator.cli.main did not parse its arguments")


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def commands() -> dict[str, argparse.ArgumentParser]:
    """'omni-hil', 'omni-hil sim', ..., 'omni-emulator', 'omni-bridge' -> its parser; the
    omni-hil subcommands are those of the registry, each with the parser build_parser gave it."""
    from omni_bridge import cli as bridge_cli
    from omni_hil import cli as hil_cli
    from omni_hil import commands as registry

    top = hil_cli.build_parser()
    subs = _subparsers(top)
    assert list(subs) == [c.NAME for c in registry.COMMANDS], "omni-hil's subcommands are not the registry's"
    out = {"omni-hil": top}
    out.update({f"omni-hil {c.NAME}": subs[c.NAME] for c in registry.COMMANDS})
    out["omni-emulator"] = _emulator_parser()
    out["omni-bridge"] = bridge_cli.build_parser()
    return out


COMMANDS_DIR = REPO / "omni_hil" / "commands"


def unregistered(directory: Path = COMMANDS_DIR) -> list[str]:
    """The command modules in ``directory`` (every module whose name does not start with
    ``_``) that the registry lacks: omni-hil --help would not show them."""
    from omni_hil import commands as registry

    registered = {c.__name__.rpartition(".")[2] for c in registry.COMMANDS}
    return [f"omni_hil/commands/{p.name}: not in omni_hil.commands.COMMANDS" for p in sorted(directory.glob("*.py"))
            if not p.stem.startswith("_") and p.stem not in registered]


def long_options(parser: argparse.ArgumentParser) -> set[str]:
    return {s for a in parser._actions for s in a.option_strings if s.startswith("--")}


def positional_choices(parser: argparse.ArgumentParser) -> set[str]:
    return {str(c) for a in parser._actions
            if not a.option_strings and a.choices and not isinstance(a, argparse._SubParsersAction)
            for c in a.choices}


# ------------------------------------------------------------------------ the docs
FENCE = re.compile(r"^ *```[^\n]*\n(.*?)^ *```", re.S | re.M)
INLINE = re.compile(r"`([^`]+)`")
OPTION = re.compile(r"(?<![\w-])--[a-z][a-z0-9-]*")
MENTION = re.compile(r"(?:^|(?<=[\s/(]))(omni-hil|omni-emulator|omni-bridge)(?![\w@./-])")
# where a command line ends inside code: a shell separator, a redirection, a comment
END = re.compile(r";|&|>|(?:^|\s)#")
WORD = re.compile(r"\s+([a-z][a-z-]*)")


def code_texts(text: str) -> list[str]:
    """Every inline code span and every logical line of every fenced block."""
    out = []
    for block in FENCE.findall(text):
        out.extend(block.replace("\\\n", " ").splitlines())
    out.extend(INLINE.findall(FENCE.sub("", text)))
    return out


def mentions(text: str) -> list[tuple[str, str, str]]:
    """(program, subcommand word or '', the rest) for every command mention in code."""
    found = []
    for code in code_texts(text):
        hits = list(MENTION.finditer(code))
        for i, m in enumerate(hits):
            rest = code[m.end():hits[i + 1].start() if i + 1 < len(hits) else len(code)]
            end = END.search(rest)
            rest = rest[:end.start()] if end else rest
            word = WORD.match(rest)
            found.append((m.group(1), word.group(1) if word else "", rest))
    return found


@pytest.fixture(scope="module")
def cmds():
    return commands()


@pytest.fixture(scope="module")
def docs() -> dict[Path, str]:
    return {p: p.read_text() for p in doc_files()}


def resolve(program: str, word: str, cmds) -> str:
    """The command a mention is of: 'omni-hil run' for 'omni-hil run ...', else the program."""
    return f"{program} {word}" if program == "omni-hil" and f"omni-hil {word}" in cmds else program


def usage(docs: dict[Path, str], cmds) -> tuple[dict[str, list[str]], list[str]]:
    """Per command, the text of its mentions; and the mentions that name what --help lacks."""
    per: dict[str, list[str]] = {name: [] for name in cmds}
    wrong = []
    for path, text in docs.items():
        for program, word, rest in mentions(text):
            name = resolve(program, word, cmds)
            if program == "omni-hil" and name == program and word:
                wrong.append(f"{path.name}: `omni-hil {word}`: no such subcommand")
                continue
            per[name].append(rest)
            for opt in set(OPTION.findall(rest)) - long_options(cmds[name]):
                wrong.append(f"{path.name}: `{name} ... {opt}`: {name} --help has no {opt}")
    return per, wrong


# ------------------------------------------------------------------------ the tests
def test_the_parsers_are_found(cmds):
    assert {"omni-hil sim", "omni-hil run", "omni-hil replay", "omni-emulator", "omni-bridge"} <= set(cmds)
    assert "--print-model" in long_options(cmds["omni-emulator"])
    assert "--fit-joint-map" in long_options(cmds["omni-bridge"])
    assert positional_choices(cmds["omni-hil ctl"]) == {"status", "enable", "disable", "reset"}


def test_every_command_module_is_in_the_registry_once():
    from omni_hil import commands as registry

    assert not unregistered(), "\n".join(unregistered())
    names = [c.NAME for c in registry.COMMANDS]
    assert len(names) == len(set(names)) == len(registry.COMMANDS), names


def test_a_command_module_not_in_the_registry_fails_the_docs_check(tmp_path, monkeypatch, docs):
    """A module put in omni_hil/commands/ and not registered is named; a command taken out
    of the registry is named too, and the docs that show it then fail: it has no --help."""
    from omni_hil import commands as registry

    for p in COMMANDS_DIR.glob("*.py"):
        (tmp_path / p.name).touch()
    (tmp_path / "export.py").touch()
    assert unregistered(tmp_path) == ["omni_hil/commands/export.py: not in omni_hil.commands.COMMANDS"]

    monkeypatch.setattr(registry, "COMMANDS", tuple(c for c in registry.COMMANDS if c.NAME != "twin"))
    assert unregistered() == ["omni_hil/commands/twin.py: not in omni_hil.commands.COMMANDS"]
    with pytest.raises(AssertionError):
        test_every_command_module_is_in_the_registry_once()
    cmds = commands()
    assert "omni-hil twin" not in cmds
    with pytest.raises(AssertionError, match="`omni-hil twin`: no such subcommand"):
        test_the_docs_name_no_option_or_subcommand_that_help_lacks(cmds, docs)


def test_every_subcommand_option_and_choice_is_documented_with_its_command(cmds, docs):
    per, _ = usage(docs, cmds)
    missing = []
    for name, parser in cmds.items():
        if not per[name]:
            missing.append(f"`{name}`: never shown in code in README.md or docs/*.md")
            continue
        shown = set().union(*(OPTION.findall(r) for r in per[name]))
        words = set().union(*(re.findall(r"[\w-]+", r) for r in per[name]))
        missing += [f"`{name} {opt}`" for opt in sorted(long_options(parser) - shown - {"--help"})]
        missing += [f"`{name} {c}`" for c in sorted(positional_choices(parser) - words)]
    assert not missing, "in --help, not in the docs:\n" + "\n".join(missing)


def test_the_docs_name_no_option_or_subcommand_that_help_lacks(cmds, docs):
    _, wrong = usage(docs, cmds)
    known = set().union(*(long_options(p) for p in cmds.values())) | set(FOREIGN_OPTIONS)
    for path, text in docs.items():
        wrong += [f"{path.name}: {opt}: no command's --help has it"
                  for opt in sorted(set(OPTION.findall(text)) - known)]
    assert not wrong, "\n".join(wrong)


def slug(heading: str) -> str:
    """GitHub's anchor for a heading."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def anchors(text: str) -> set[str]:
    return {slug(h) for h in re.findall(r"^#{1,6} +(.+)$", FENCE.sub("", text), re.M)}


def test_every_relative_link_points_at_a_file_and_heading_that_exist(docs):
    broken = []
    for path, text in docs.items():
        for target in re.findall(r"\]\(([^)\s]+)\)", FENCE.sub("", text)):
            if re.match(r"[a-z]+:", target):
                continue
            file, _, anchor = target.partition("#")
            dest = (path.parent / file).resolve() if file else path
            if not dest.exists():
                broken.append(f"{path.name}: ({target}): no file {file}")
            elif anchor and dest.suffix == ".md" and anchor not in anchors(dest.read_text()):
                broken.append(f"{path.name}: ({target}): no heading #{anchor} in {dest.name}")
    assert not broken, "\n".join(broken)


REPO_PATH = re.compile(r"[a-z_][\w.-]*(?:/[\w.@-]+)+/?")


def test_every_repository_path_the_docs_quote_exists(docs):
    """`configs/1khz.yaml`, `omni_hil/daemon/core.py`, `runtime/lifecycle.py` (in omni_hil/):
    a path in backticks is a promise that the file is there."""
    missing = []
    for path, text in docs.items():
        for code in INLINE.findall(FENCE.sub("", text)):
            if not REPO_PATH.fullmatch(code) or code.split("/")[0] == "out":
                continue
            if not any((base / code).exists() for base in (REPO, REPO / "omni_hil")):
                missing.append(f"{path.name}: `{code}`")
    assert not missing, "quoted, not in the repository:\n" + "\n".join(missing)


def test_the_readme_shows_the_two_commands_on_its_first_screen():
    head = "\n".join((REPO / "README.md").read_text().splitlines()[:45])
    assert "make demo" in head and "make test" in head and "make test-fast" in head


# ------------------------------------------------------------------------ the README's command table
def readme_command_rows(cmds) -> list[tuple[str, set[str], str]]:
    """(command, the options its row names, the row's first cell) of every row of the
    README's "## Commands" table; a cell naming several commands (the --version row) gives
    a row for each."""
    text = (REPO / "README.md").read_text()
    section = text.split("\n## Commands\n", 1)[1].split("\n## ", 1)[0]
    rows = []
    for line in section.splitlines():
        cells = re.split(r"(?<!\\)\|", line)
        if len(cells) < 3 or not cells[1].strip().startswith("`"):
            continue
        cell = cells[1].replace("\\|", "|")
        for program, word, rest in mentions(cell):
            rows.append((resolve(program, word, cmds), set(OPTION.findall(rest)), cell.strip()))
    return rows


def test_the_readme_command_table_lists_every_option_of_every_command(cmds):
    """Each command's rows together name every option its parser takes (a mode's row, such
    as `omni-bridge --check-pose`, names those that mode takes), and a row of a command
    with --config names --set too: the table is where a user looks first."""
    rows = readme_command_rows(cmds)
    listed: dict[str, set[str]] = {}
    for name, opts, _ in rows:
        listed.setdefault(name, set()).update(opts)
    missing = [f"`{name}`: no row" for name in cmds if name not in listed]
    missing += [f"`{name} {opt}`" for name, parser in cmds.items() if name in listed
                for opt in sorted(long_options(parser) - listed[name] - {"--help"})]
    missing += [f"{cell}: has --config, not --set" for name, opts, cell in rows
                if "--config" in opts and "--set" in long_options(cmds[name]) and "--set" not in opts]
    assert not missing, "README.md, ## Commands, lacks:\n" + "\n".join(missing)


def test_every_command_says_in_its_help_what_it_does(cmds):
    """`omni-hil run --help` describes run, not only its options: argparse's help= shows
    in the top list alone, description= in the command's own --help."""
    bare = [name for name, parser in cmds.items() if len((parser.description or "").split()) < 12
            and name != "omni-hil"]
    assert not bare, "no description= (or a few words only): " + ", ".join(bare)
