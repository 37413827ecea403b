"""Typed YAML configuration with one-line errors naming the offending field.

Loading goes through Drake's ``pydrake.common.yaml.yaml_load_typed``; before
that, the raw YAML is checked against the dataclass schema so that an unknown
key is reported with its full dotted path (``prosthesis.shank_mas_kg``), and
after it each dataclass's own ``validate()`` (if any) checks value ranges.
"""

from __future__ import annotations

import dataclasses
import typing
from pathlib import Path
from typing import TypeVar

from pydrake.common.yaml import yaml_dump_typed, yaml_load, yaml_load_typed

from drake_prosthesis.common.errors import UserError

T = TypeVar("T")


_SCALARS = {float: ((int, float), "a number"), int: ((int,), "an integer"),
            bool: ((bool,), "true or false"), str: ((str,), "a string")}


def _check_keys(raw: object, schema: type, path: str) -> None:
    """Names the full path of an unknown key or a scalar of the wrong type."""
    if schema in _SCALARS:
        kinds, what = _SCALARS[schema]
        wrong_bool = isinstance(raw, bool) and schema is not bool
        if wrong_bool or not isinstance(raw, kinds):
            raise UserError(f"'{path.rstrip('.')}' must be {what}, got {raw!r}")
        return
    if typing.get_origin(schema) is list:
        if not isinstance(raw, list):
            raise UserError(f"'{path.rstrip('.')}' must be a list, got {raw!r}")
        (item,) = typing.get_args(schema)
        for i, value in enumerate(raw):
            _check_keys(value, item, f"{path.rstrip('.')}[{i}].")
        return
    if dataclasses.is_dataclass(schema) and not isinstance(raw, dict):
        raise UserError(f"'{path.rstrip('.')}' must be a mapping of keys to values")
    if not dataclasses.is_dataclass(schema):
        return
    hints = typing.get_type_hints(schema)
    for key, value in raw.items():
        where = f"{path}{key}"
        if key not in hints:
            valid = ", ".join(f.name for f in dataclasses.fields(schema))
            raise UserError(f"unknown key '{where}' (valid keys here: {valid})")
        _check_keys(value, hints[key], where + ".")


def validate_tree(obj: object, path: str = "") -> None:
    """Calls ``validate()`` on ``obj`` and every dataclass inside it."""
    if isinstance(obj, list):
        for i, item in enumerate(obj):
            validate_tree(item, f"{path.rstrip('.')}[{i}].")
        return
    if not dataclasses.is_dataclass(obj):
        return
    for f in dataclasses.fields(obj):
        validate_tree(getattr(obj, f.name), f"{path}{f.name}.")
    check = getattr(obj, "validate", None)
    if callable(check):
        check(path)


def read_config_text(filename: Path | str) -> str:
    """A config file's text, read once (a pipe such as /dev/stdin can be read only once);
    UserError when it cannot be read."""
    try:
        return Path(filename).read_text()
    except OSError as e:
        raise UserError(f"cannot read {filename}: {e.strerror}") from None


def load_typed(schema: type[T], *, filename: Path | str | None = None, data: str | None = None,
               defaults: T | None = None, source: str | None = None) -> T:
    """Loads ``schema`` from a YAML file or string (``source``: the name the errors give
    for a string); raises UserError on bad input."""
    if filename is not None:
        source, text = str(filename), read_config_text(filename)
    else:
        source, text = source or "<yaml>", data or "{}"
    try:
        raw = yaml_load(data=text) if text.strip() else {}
    except Exception as e:  # the YAML parser's own message, on one line
        raise UserError(f"{source}: not valid YAML ({_one_line(e)})") from None
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise UserError(f"{source}: expected a mapping of keys to values at the top level")
    _check_keys(raw, schema, "")
    try:
        kwargs = {"defaults": defaults} if defaults is not None else {"schema": schema}
        result = yaml_load_typed(data=text if raw else "{}", **kwargs)
    except (RuntimeError, ValueError, TypeError) as e:
        raise UserError(f"{source}: {_one_line(e)}") from None
    validate_tree(result)
    return result


def dump_typed(obj: object) -> str:
    """The YAML text of a typed config (Drake's own dumper)."""
    return yaml_dump_typed(obj)


def _one_line(e: BaseException) -> str:
    return " ".join(str(e).split())


def require_positive(path: str, name: str, value: float) -> None:
    """Raises UserError unless ``value`` is a finite number greater than zero."""
    if not (value > 0 and value < float("inf")):
        raise UserError(f"{path}{name} must be positive, got {value}")
