"""The docs are true (docs/contributing.md, "Test tiers"): every scenario key of the
schema is in docs/scenarios.md's key table, every repository path and module a doc
names exists, every `rollobs` command and option a doc names is real, and the README
starts with the two commands of a fresh machine, the second of which .ci/run runs.

The docs are README.md and docs/*.md. What counts as named: the text of a code span
(`...`), each line of a code block, and a link's target. Placeholders such as FILE.rrd,
OUT.png or out.csv do not start with a folder of the repository, and are not paths here.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import re
import types
import typing
from functools import cache
from pathlib import Path

import pytest

from rollobs_app.cli import parser
from rollobs_app.models import DEFAULT, MODELS, Model
from rollobs_app.scenario.schema import Scenario, model_tables

pytestmark = pytest.mark.unit

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "rollobs_app"
TOP = {"rollobs_app", "docs", "tests", "scenarios", "static", ".ci", "examples"}  # folders a path may start with
LAYERS = {p.name for p in PACKAGE.iterdir() if (p / "__init__.py").exists()}  # core, vehicle, ...: rollobs_app/…
TOP_FILES = {"README.md", "pyproject.toml"}
PLACEHOLDERS = {"NAME", "FILE", "OUT", "DIR", "LOG", "LOGS", "SCENARIO", "PATH"}  # rollobs_app/cli/NAME.py


def docs() -> list[Path]:
    return [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def _named(text: str) -> list[str]:
    """The code spans of a Markdown text, and each line of its code blocks."""
    out, fenced = [], False
    prose = []
    for line in text.splitlines():
        if line.startswith("```"):
            fenced = not fenced
            continue
        if fenced or line.startswith("    "):
            out.append(line)
        else:
            prose.append(line)
    out += re.findall(r"`([^`\n]+)`", "\n".join(prose))
    return out


def _links(text: str) -> list[str]:
    return re.findall(r"\]\(([^)\s]+)\)", text)


# --- (a) the scenario keys ------------------------------------------------------------
def _table_type(tp):
    """The dataclass a field's type holds (``X | None``, ``tuple[X, ...]``), or None."""
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return _table_type(args[0]) if len(args) == 1 else None
    if typing.get_origin(tp) is tuple:
        args = typing.get_args(tp)
        return args[0] if len(args) == 2 and args[1] is Ellipsis and dataclasses.is_dataclass(args[0]) else None
    return tp if dataclasses.is_dataclass(tp) else None


def schema_keys(cls: type = Scenario, table: str = "", model: Model = MODELS[DEFAULT]) -> list[tuple[str, str]]:
    """(TOML table, key) of every key a scenario file of ``model`` can set: a dataclass
    field is a key of its table (a field of dataclass type is a table, ``tuple[X, ...]``
    an array of tables), as ``schema.from_dict`` reads them, with the model's own tables
    in their places. Fields with ``init=False`` are not in a file."""
    hints = typing.get_type_hints(cls) | (model_tables(model) if cls is Scenario else {})
    keys = []
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        sub = _table_type(hints[f.name])
        name = model.section if cls is Scenario and f.name == "plant" else f.name
        if sub is not None:
            keys += schema_keys(sub, f"{table}.{name}" if table else name, model)
        else:
            keys.append((table, name))
    return keys


def documented_keys() -> dict[str, set[str]]:
    """docs/scenarios.md's key table: TOML table → the keys its rows name."""
    tables: dict[str, set[str]] = {}
    current: list[str] = []
    for line in (ROOT / "docs" / "scenarios.md").read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")] if line.startswith("|") else []
        if len(cells) < 2:
            continue
        if cells[0]:
            current = re.findall(r"`\[\[?([\w.]+)\]\]?`", cells[0])
        for table in current:
            tables.setdefault(table, set()).update(re.findall(r"`(\w+)`", cells[1]))
    return tables


def test_the_walk_of_the_schema_finds_every_table():
    keys = schema_keys()
    tables = {t for t, _ in keys}
    assert {
        "meta",
        "vehicle",
        "vehicle.mu",
        "friction",
        "observer",
        "observer.variant",
        "steering",
        "steering.front",
        "steering.rear",
        "numerics",
        "run",
        "lyapunov",
    } <= tables
    assert ("steering.front", "sweep_time") in keys and ("observer.variant", "name") in keys
    assert len(keys) > 60


def test_every_scenario_key_is_in_the_key_table():
    table = documented_keys()
    every = [key for m in MODELS.values() for key in schema_keys(model=m)]
    missing = [f"[{t}] {k}" for t, k in every if k not in table.get(t, set())]
    assert not missing, f"docs/scenarios.md's key table lacks {missing}"


# --- (b) paths and modules --------------------------------------------------------------
def _module(parts: list[str]) -> Path | None:
    path = ROOT.joinpath(*parts)
    for candidate in (path.with_suffix(".py"), path / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


def _defines(source: Path, name: str) -> bool:
    text = source.read_text()
    defined = rf"^\s*(def|class)\s+{name}\b|^\s*{name}\s*[:=]|^(from|import)\s.*\b{name}\b"
    imported = rf"^(from\s+\S+\s+)?import\s*\((?:[^)]*\b{name}\b)"  # in a parenthesised import
    return bool(re.search(defined, text, re.MULTILINE) or re.search(imported, text, re.MULTILINE | re.DOTALL))


def dotted_problem(name: str, must_be_module: bool) -> str | None:
    """Why ``rollobs_app.a.b[.attr]`` (or ``a.b`` of a layer) is not real, or None: the
    longest prefix that is a module, and at most a name it defines after it."""
    parts = name.split(".")
    if parts[0] in LAYERS:
        parts = ["rollobs_app", *parts]
    for n in range(len(parts), 0, -1):
        source = _module(parts[:n])
        if source is None:
            continue
        rest = parts[n:]
        if not rest:
            return None
        if must_be_module:
            return f"no module {'.'.join(parts)}"
        if _defines(source, rest[0]):
            return None
        return f"{source.relative_to(ROOT)} defines no {rest[0]!r}"
    return f"no module {name}"


def path_problem(token: str, base: Path = ROOT) -> str | None:
    """Why a repository path is not there, or None; a test's name after ``::`` too."""
    path, _, test = token.partition("::")
    path = path.rstrip("/")
    matches = sorted(base.glob(path)) if "*" in path else [base / path]
    if not any(m.exists() for m in matches):
        return f"no {path}"
    if test:
        name = test.split("[")[0]
        if not re.search(rf"^\s*def {name}\b", matches[0].read_text(), re.MULTILINE):
            return f"{path} has no {name}"
    return None


TOKEN_EDGE = "()[]{},;:'\"“”.…"


def named_paths(text: str) -> list[tuple[str, str]]:
    """(token, kind) of what a doc names: "path" (repository-relative), "layer path"
    (under rollobs_app/), "module" (``python -m``) or "dotted" (a module or its name)."""
    out = []
    for span in _named(text):
        tokens = span.split("#")[0].split()
        for i, raw in enumerate(tokens):
            token = raw.strip(TOKEN_EDGE)
            token = re.sub(r"^[^\w.~/]+", "", token)
            if not token or "://" in token:
                continue
            first = token.split("/")[0]
            if any(part.split(".")[0] in PLACEHOLDERS for part in token.split("/")):
                continue
            if "/" in token and first in TOP or token in TOP_FILES:
                out.append((token, "path"))
            elif "/" in token and first in LAYERS:
                out.append((token, "layer path"))
            elif re.fullmatch(r"rollobs_app(\.\w+)+(:\w+)?", token):
                kind = "module" if i > 0 and tokens[i - 1] == "-m" else "dotted"
                out.append((token.split(":")[0], kind))
    return out


def test_every_path_and_module_a_doc_names_exists():
    problems = []
    for doc in docs():
        text = doc.read_text()
        for token, kind in named_paths(text):
            if kind == "path":
                why = path_problem(token)
            elif kind == "layer path":
                why = path_problem(token, PACKAGE)
            else:
                why = dotted_problem(token, must_be_module=kind == "module")
            if why:
                problems.append(f"{doc.relative_to(ROOT)}: `{token}`: {why}")
        for target in _links(text):
            if re.match(r"\w+:", target) or target.startswith("#"):
                continue  # a URL, an anchor
            target = target.split("#")[0]
            if not (doc.parent / target).exists():
                problems.append(f"{doc.relative_to(ROOT)}: link ({target}): no such file")
    assert not problems, "\n".join(problems)


# --- (c) commands and options -------------------------------------------------------------
@cache
def help_of(command: str | None) -> str | None:
    """What ``rollobs [COMMAND] --help`` prints (in this process), or None when argparse
    refuses the command."""
    out, err = io.StringIO(), io.StringIO()
    argv = [command, "--help"] if command else ["--help"]
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), pytest.raises(SystemExit) as e:
        parser().parse_args(argv)
    return out.getvalue() if e.value.code == 0 else None


def options_of(command: str | None) -> set[str]:
    """The options of ``rollobs [COMMAND]``, from its usage (the help's first paragraph,
    where argparse lists them all), not from the prose of the help texts."""
    usage = (help_of(command) or "").split("\n\n")[0]
    return {"--help", *re.findall(r"(?<![\w-])--[a-z][\w-]*", usage)}  # usage shows -h only


def named_commands(text: str) -> list[tuple[str | None, list[str]]]:
    """(command, the --options after it in the same span) of every ``rollobs …`` a doc
    writes; command None: ``rollobs --option``. ``rollobs word:`` is a line the program
    prints (``rollobs dashboard: http://…``), not a command."""
    out = []
    for span in _named(text):
        span = span.split(" #")[0]
        starts = [m for m in re.finditer(r"(?<![\w.-])rollobs[ \t]+(--[a-z][\w-]*|[a-z][\w-]*)(?![\w:-])", span)]
        for k, m in enumerate(starts):
            end = starts[k + 1].start() if k + 1 < len(starts) else len(span)
            word = m.group(1)
            command = None if word.startswith("--") else word
            tail = span[m.start(1) : end] if command is None else span[m.end(1) : end]
            out.append((command, re.findall(r"(?<![\w-])--[a-z][\w-]*", tail)))
    return out


def test_help_of_knows_real_commands_and_refuses_others():
    assert help_of("run") is not None and "--export" in options_of("run")
    assert help_of("nonsense") is None
    assert "--version" in options_of(None)


def test_named_commands_are_commands_not_the_programs_lines():
    text = "`rollobs dashboard: http://127.0.0.1:8080` then `rollobs run --export out.csv`"
    assert named_commands(text) == [("run", ["--export"])]


def test_every_command_and_option_a_doc_names_exists():
    problems = []
    for doc in docs():
        for command, options in named_commands(doc.read_text()):
            if command is not None and help_of(command) is None:
                problems.append(f"{doc.relative_to(ROOT)}: `rollobs {command}`: no such command")
                continue
            unknown = sorted(set(options) - options_of(command))
            if unknown:
                problems.append(f"{doc.relative_to(ROOT)}: `rollobs {command or ''}`: no option {unknown}")
    assert not problems, "\n".join(problems)


# --- the front door ------------------------------------------------------------------------
def test_the_readme_starts_with_the_two_commands_and_ci_runs_the_second():
    blocks = [line.strip() for line in (ROOT / "README.md").read_text().splitlines() if line.startswith("    ")]
    serve, tests = blocks[:2]
    assert serve == "python3 -m venv .venv && .venv/bin/pip install -q -e . && .venv/bin/rollobs serve"
    assert tests.startswith("python3 -m venv .venv && ") and tests.endswith(".venv/bin/python -m pytest -q")
    assert tests in (ROOT / ".ci" / "run").read_text().splitlines()
