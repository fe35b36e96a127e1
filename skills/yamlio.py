"""YAML files with positions: every value knows the file, line and column it came from.

Robot, world, path and mission files are written by people. When one is wrong, the error
must say where, so loading keeps a map from each value's path in the document (a tuple of
keys and indices) to its position in the file. :class:`FileError` is the one error type for
bad input files; its message reads ``file:line:col: field: what is wrong (what to do)``.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

__all__ = ["FileError", "Doc", "load_yaml", "parse_yaml"]

Key = tuple[Any, ...]


@dataclass(frozen=True)
class FileError(Exception):
    """A problem in an input file, located to the line and column.

    Attributes:
        file: the file's path as given.
        line: 1-based line (0 if unknown).
        col: 1-based column (0 if unknown).
        field: dotted path of the offending field ("sections[3].length_mm").
        message: what is wrong.
        hint: what to do about it.
    """

    file: str
    line: int
    col: int
    field: str
    message: str
    hint: str = ""

    def __str__(self) -> str:
        where = f"{self.file}:{self.line}:{self.col}" if self.line else self.file
        fld = f" {self.field}:" if self.field else ""
        hint = f" ({self.hint})" if self.hint else ""
        return f"{where}:{fld} {self.message}{hint}"


def dotted(path: Key) -> str:
    """Render a document path as ``a.b[2].c``."""
    out = ""
    for p in path:
        if isinstance(p, int):
            out += f"[{p}]"
        else:
            out += ("." if out else "") + str(p)
    return out


@dataclass
class Doc:
    """A loaded YAML document and the positions of its values.

    Attributes:
        file: path of the file (for messages).
        data: the plain Python value (dicts, lists, scalars).
        marks: document path -> (line, col), 1-based, for every mapping value and list item.
    """

    file: str
    data: Any
    marks: dict[Key, tuple[int, int]] = field(default_factory=dict)

    def where(self, path: Key) -> tuple[int, int]:
        """Position of ``path``, or of its nearest located ancestor."""
        p = tuple(path)
        while p:
            if p in self.marks:
                return self.marks[p]
            p = p[:-1]
        return self.marks.get((), (1, 1))

    def error(self, path: Key, message: str, hint: str = "") -> FileError:
        """A :class:`FileError` located at ``path``."""
        line, col = self.where(path)
        return FileError(self.file, line, col, dotted(path), message, hint)

    def get(self, path: Key, default: Any = None) -> Any:
        """Value at ``path`` or ``default`` where any step is missing."""
        cur = self.data
        for p in path:
            try:
                cur = cur[p]
            except (KeyError, IndexError, TypeError):
                return default
        return cur

    def number(
        self,
        path: Key,
        *,
        minimum: float | None = None,
        maximum: float | None = None,
        exclusive_min: bool = False,
        required: bool = True,
        default: float | None = None,
        unit: str = "",
    ) -> float:
        """A finite number at ``path``, checked against its range.

        Raises:
            FileError: missing, not a number, not finite, or out of range.
        """
        sentinel = object()
        val = self.get(path, sentinel)
        if val is sentinel or val is None:
            if not required and default is not None:
                return float(default)
            raise self.error(path, "missing", f"add it{f' (in {unit})' if unit else ''}")
        if isinstance(val, bool) or not isinstance(val, int | float):
            raise self.error(path, f"expected a number, got {val!r}", f"write a number{f' in {unit}' if unit else ''}")
        v = float(val)
        if not math.isfinite(v):
            raise self.error(path, f"must be finite, got {val!r}", "write a finite number")
        if minimum is not None and (v <= minimum if exclusive_min else v < minimum):
            rel = ">" if exclusive_min else ">="
            raise self.error(path, f"{v:g} is out of range", f"it must be {rel} {minimum:g}{f' {unit}' if unit else ''}")
        if maximum is not None and v > maximum:
            raise self.error(path, f"{v:g} is out of range", f"it must be <= {maximum:g}{f' {unit}' if unit else ''}")
        return v


def _convert(node: yaml.Node, path: Key, marks: dict[Key, tuple[int, int]], file: str) -> Any:
    marks[path] = (node.start_mark.line + 1, node.start_mark.column + 1)
    if isinstance(node, yaml.MappingNode):
        out: dict[Any, Any] = {}
        for knode, vnode in node.value:
            key = yaml.SafeLoader.construct_object(_LOADER, knode, deep=True)  # type: ignore[arg-type]
            if isinstance(key, list | dict):
                raise FileError(
                    file, knode.start_mark.line + 1, knode.start_mark.column + 1, dotted(path), "a mapping key must be a scalar"
                )
            if key in out:
                raise FileError(
                    file, knode.start_mark.line + 1, knode.start_mark.column + 1, dotted((*path, key)), "duplicate key", "keep one of them"
                )
            out[key] = _convert(vnode, (*path, key), marks, file)
            marks[(*path, key)] = (knode.start_mark.line + 1, knode.start_mark.column + 1)
        return out
    if isinstance(node, yaml.SequenceNode):
        return [_convert(v, (*path, i), marks, file) for i, v in enumerate(node.value)]
    value = yaml.SafeLoader.construct_object(_LOADER, node, deep=True)  # type: ignore[arg-type]
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) > sys.float_info.max:
        raise FileError(
            file, node.start_mark.line + 1, node.start_mark.column + 1, dotted(path), "number too large", "write a number below 1e308"
        )
    return value


#: Limits on a document's shape: deeper nesting or more values (aliases expanded) are refused
#: before the document is built, so that no file can exhaust the stack or the memory.
MAX_DEPTH = 100
MAX_VALUES = 100_000


def _check_shape(text: str, file: str) -> None:
    """Refuse documents nested deeper than MAX_DEPTH, with more than MAX_VALUES values once
    aliases are expanded ("billion laughs"), or with an alias inside its own anchor."""
    depth = 0
    count = 0
    sizes: dict[str, int] = {}
    open_: list[tuple[str | None, int]] = []
    for ev in yaml.parse(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader)):  # libyaml when present: the scan is cheap
        mark = ev.start_mark
        if isinstance(ev, yaml.MappingStartEvent | yaml.SequenceStartEvent):
            depth += 1
            count += 1
            if depth > MAX_DEPTH:
                raise FileError(
                    file,
                    mark.line + 1,
                    mark.column + 1,
                    "",
                    f"nested more than {MAX_DEPTH} levels deep",
                    "flatten it; a mission can use include",
                )
            open_.append((ev.anchor, count))
        elif isinstance(ev, yaml.MappingEndEvent | yaml.SequenceEndEvent):
            depth -= 1
            anchor, start = open_.pop()
            if anchor is not None:
                sizes[anchor] = count - start + 1
        elif isinstance(ev, yaml.ScalarEvent):
            count += 1
            if ev.anchor is not None:
                sizes[ev.anchor] = 1
        elif isinstance(ev, yaml.AliasEvent):
            if ev.anchor in sizes:
                count += sizes[ev.anchor]
            elif any(a == ev.anchor for a, _ in open_):
                raise FileError(
                    file,
                    mark.line + 1,
                    mark.column + 1,
                    "",
                    f"alias *{ev.anchor} is inside its own anchor",
                    "a document must not contain itself",
                )
        if count > MAX_VALUES:
            raise FileError(
                file, mark.line + 1, mark.column + 1, "", f"more than {MAX_VALUES} values (aliases expanded)", "make the document smaller"
            )


class _Loader(yaml.SafeLoader):
    pass


_LOADER = _Loader("")


def parse_yaml(text: str, file: str = "<string>") -> Doc:
    """Parse YAML text into a :class:`Doc`.

    Raises:
        FileError: on a syntax error (with its line and column), or an empty document.
    """
    try:
        _check_shape(text, file)
        node = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line, col = (mark.line + 1, mark.column + 1) if mark else (0, 0)
        raise FileError(file, line, col, "", f"YAML syntax error: {exc.problem or exc}", "fix the syntax at that position") from None
    except yaml.YAMLError as exc:
        raise FileError(file, 0, 0, "", f"YAML error: {exc}", "fix the file") from None
    if node is None:
        raise FileError(file, 1, 1, "", "the file is empty", "write the document")
    marks: dict[Key, tuple[int, int]] = {}
    try:
        data = _convert(node, (), marks, file)
    except yaml.YAMLError as exc:
        raise FileError(file, 0, 0, "", f"YAML error: {exc}", "fix the file") from None
    return Doc(file=file, data=data, marks=marks)


def load_yaml(path: str | Path) -> Doc:
    """Read and parse a YAML file.

    Raises:
        FileError: the file does not exist, cannot be read, or does not parse.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise FileError(str(path), 0, 0, "", "file not found", "check the path") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise FileError(str(path), 0, 0, "", f"cannot read the file: {exc}", "check the file") from None
    return parse_yaml(text, str(path))
