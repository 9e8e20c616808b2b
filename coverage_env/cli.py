"""Argument types and error reporting shared by the command lines (`python -m imitation`,
`python -m benchmarks`).

Each type is an `argparse` ``type=`` callable: it returns the parsed value or raises
`argparse.ArgumentTypeError`, which argparse reports as one line naming the option, with exit
status 2. `one_line_errors` reports the errors of a command's own checks the same way, with exit
status 1. `add_dataclass_arguments` makes the options of a config dataclass from its fields and
their docstrings, and `dataclass_from_arguments` builds the dataclass back, so that a default is
written once.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import re
import sys
from collections.abc import Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable, Iterator


def positive_int(text: str) -> int:
    """An integer >= 1."""
    return _integer(text, 1)


def nonnegative_int(text: str) -> int:
    """An integer >= 0 (seeds, counts that may be zero)."""
    return _integer(text, 0)


def _integer(text: str, low: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < low:
        raise argparse.ArgumentTypeError(f"{value} must be >= {low}")
    return value


def positive_float(text: str) -> float:
    """A finite number > 0."""
    value = _number(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"{value:g} must be > 0")
    return value


def nonnegative_float(text: str) -> float:
    """A finite number >= 0."""
    value = _number(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"{value:g} must be >= 0")
    return value


def fraction(text: str) -> float:
    """A number in [0, 1]."""
    value = _number(text)
    if not 0 <= value <= 1:
        raise argparse.ArgumentTypeError(f"{value:g} must be in [0, 1]")
    return value


def _number(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return value


def existing_folder(text: str) -> Path:
    """A folder that exists."""
    path = Path(text)
    if not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is not a folder" if path.exists() else f"{text} does not exist")
    return path


def existing_file(text: str) -> Path:
    """A file that exists."""
    path = Path(text)
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"{text} is not a file" if path.exists() else f"{text} does not exist")
    return path


def output_folder(text: str) -> Path:
    """A folder to write into: an existing folder, or a path that can be created as one (its
    nearest existing ancestor is a folder this process may write in)."""
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} exists and is not a folder")
    _check_creatable(path)
    return path


def output_file(suffix: str) -> Callable[[str], Path]:
    """The type of a file to write, whose name ends in `suffix` (e.g. ``".pt"``), in a folder
    `output_folder` accepts."""

    def parse(text: str) -> Path:
        path = Path(text)
        if path.suffix != suffix:
            raise argparse.ArgumentTypeError(f"{text} must end in {suffix}")
        if path.is_dir():
            raise argparse.ArgumentTypeError(f"{text} is a folder")
        if path.parent.exists() and not path.parent.is_dir():
            raise argparse.ArgumentTypeError(f"{path.parent} exists and is not a folder")
        _check_creatable(path.parent)
        return path

    return parse


def _check_creatable(folder: Path) -> None:
    ancestor = folder.absolute()
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise argparse.ArgumentTypeError(f"cannot make {folder}: {ancestor} is not a folder")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"cannot write in {ancestor}")


@contextmanager
def one_line_errors(*errors: type[BaseException]) -> Iterator[None]:
    """Report any of `errors` raised in the block as ``error: <message>`` on stderr and exit
    with status 1, instead of a traceback."""
    try:
        yield
    except errors as error:
        print(f"error: {error}", file=sys.stderr)
        raise SystemExit(1) from error


def add_dataclass_arguments(parser: Any, cls: type, names: Sequence[str] | None = None,
                            title: str | None = None, defaults: Mapping[str, Any] | None = None) -> Any:
    """Add an option ``--field-name`` for each field of dataclass `cls` (`names`: a subset), so
    that a default and its documentation are written once, in the dataclass. Its help is the
    field's docstring and the default `defaults` gives or else the dataclass's; the option's value
    is parsed by the field's annotated type (int, float with ``inf``, str, bool as
    ``--name/--no-name``, tuple of floats) and checked by the dataclass's own validation of that
    field (a value it refuses is argparse's one-line error), and left None when not given, so that
    `dataclass_from_arguments` builds the dataclass with its own defaults. Returns the argument
    group the options are in.

    A field's ``metadata`` may refine its option (all keys optional): ``"aliases"``, more option
    strings (e.g. an older spelling, ``("--clip",)``); ``"type"``, an argparse type that parses
    the value instead of the annotation's (e.g. `positive_int`; the dataclass's check still
    follows); ``"choices"``, the values argparse accepts (argparse then checks membership instead of the
    dataclass)."""
    group = parser.add_argument_group(title or f"{cls.__name__} fields")
    docs = field_docstrings(cls)
    defaults = dict(defaults or {})
    for field in _cli_fields(cls, names):
        default = defaults.get(field.name, field.default)
        help_text = f"{' '.join(docs.get(field.name, '').split())} (default: {default!r})".replace("%", "%%")
        options = ["--" + field.name.replace("_", "-"), *field.metadata.get("aliases", ())]
        kind = _annotation(field)
        if kind == "bool":
            group.add_argument(*options, dest=field.name, action=argparse.BooleanOptionalAction, default=None,
                               help=help_text)
        elif kind == "pair":
            group.add_argument(*options, dest=field.name, type=field.metadata.get("type", _any_float), nargs=2,
                               default=None, metavar=("LOW", "HIGH"), help=help_text)
        else:
            parse = field.metadata.get("type") or {"int": _any_int, "float": _any_float, "str": str}[kind]
            choices = field.metadata.get("choices")
            group.add_argument(*options, dest=field.name, type=parse if choices else _checked_by(cls, field.name, parse),
                               default=None, choices=choices, help=help_text)
    return group


def dataclass_from_arguments(cls: type, args: argparse.Namespace, names: Sequence[str] | None = None,
                             defaults: Mapping[str, Any] | None = None) -> Any:
    """`cls` built from the options `add_dataclass_arguments` added: given values, else `defaults`,
    else the dataclass's own defaults. An invalid value raises the dataclass's `ValueError`."""
    values = dict(defaults or {})
    for field in _cli_fields(cls, names):
        given = getattr(args, field.name, None)
        if given is not None:
            values[field.name] = tuple(given) if isinstance(given, list) else given
    return cls(**values)


def field_docstrings(cls: type) -> dict[str, str]:
    """The attribute docstrings of a dataclass: the string literal after each field."""
    import ast
    import inspect
    import textwrap

    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        body = ast.parse(textwrap.dedent(inspect.getsource(klass))).body[0].body
        for statement, following in zip(body, body[1:]):
            if (isinstance(statement, ast.AnnAssign) and isinstance(statement.target, ast.Name)
                    and isinstance(following, ast.Expr) and isinstance(following.value, ast.Constant)
                    and isinstance(following.value.value, str)):
                docs[statement.target.id] = inspect.cleandoc(following.value.value)
    return docs


def _cli_fields(cls: type, names: Sequence[str] | None) -> list[dataclasses.Field]:
    fields = {field.name: field for field in dataclasses.fields(cls)}
    unknown = sorted(set(names or ()) - set(fields))
    if unknown:
        raise ValueError(f"{cls.__name__} has no field(s) {unknown}")
    chosen = [fields[name] for name in names] if names is not None else list(fields.values())
    return [field for field in chosen if _annotation(field) is not None]


def _annotation(field: dataclasses.Field) -> str | None:
    """The command-line kind of a field's type: "int", "float", "str", "bool", "pair", or None
    for types no option can give (arrays, polygons)."""
    annotation = field.type if isinstance(field.type, str) else getattr(field.type, "__name__", str(field.type))
    parts = {part.strip() for part in annotation.split("|")} - {"None"}
    if parts == {"tuple[float, float]"}:
        return "pair"
    if len(parts) == 1 and (kind := next(iter(parts))) in ("int", "float", "str", "bool"):
        return kind
    return None


def _checked_by(cls: type, name: str, parse: Callable[[str], Any]) -> Callable[[str], Any]:
    """An argparse type: `parse`, then the value must pass `cls`'s validation of field `name`."""

    def check(text: str) -> Any:
        value = parse(text)
        try:
            cls(**{name: value})
        except ValueError as error:
            # Only the field's own rule is checked here: a rule that names another field ties the
            # two, and is checked when `dataclass_from_arguments` builds the whole dataclass.
            field, _, reason = str(error).partition(": ")
            others = [other for other in _field_names(cls) if other != name]
            if field.startswith(f"{cls.__name__}.{name}=") and not any(re.search(rf"\b{other}\b", reason)
                                                                     for other in others):
                raise argparse.ArgumentTypeError(str(error)) from None
        return value

    return check


def _field_names(cls: type) -> list[str]:
    return [field.name for field in dataclasses.fields(cls)]


def _any_int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None


def _any_float(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
