"""Scenario files: TOML text in (``tomllib``) and out (``tomli_w``). A file that
cannot be read, is not UTF-8 or not TOML is one ``ScenarioError`` line naming it."""

from __future__ import annotations

import tomllib
from pathlib import Path

import tomli_w

from ..errors import ScenarioError
from .schema import Scenario, from_dict

dumps_toml = tomli_w.dumps  # plain data → TOML text (``Scenario.dumps`` for a scenario)


def load(path: str | Path) -> Scenario:
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise ScenarioError(f"{path}: cannot read: {e.strerror}") from None
    return loads(decode(data, path), source=str(path), base=path.parent)


def decode(data: bytes, source: str | Path) -> str:
    """TOML is UTF-8 (a BOM is allowed); anything else is one line naming the source."""
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        hint = " (it looks like UTF-16)" if data[:2] in (b"\xff\xfe", b"\xfe\xff") else ""
        raise ScenarioError(f"{source}: not a UTF-8 text file{hint}: byte {e.start} is 0x{data[e.start]:02x}") from None


def loads(text: str, source: str = "<string>", base: Path | None = None) -> Scenario:
    """The scenario of TOML ``text``; a relative ``[model] path`` is relative to ``base``
    (the scenario file's folder; None: the working directory)."""
    return from_data(parse(text, source, base), source)


def parse(text: str, source: str, base: Path | None = None) -> dict:
    """The plain data of TOML ``text``, its ``[model] path`` made absolute."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{source}: not valid TOML: {e}") from None
    table = data.get("model")
    if isinstance(table, dict) and isinstance(table.get("path"), str):
        table["path"] = str((base or Path.cwd()) / Path(table["path"]).expanduser())
    return data


def from_data(data: dict, source: str) -> Scenario:
    try:
        return from_dict(data)
    except ScenarioError as e:
        raise ScenarioError(f"{source}: {e}") from None
