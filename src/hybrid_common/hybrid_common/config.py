"""Strict config parsing shared by every package: YAML in, frozen dataclasses out.

Every error is a :class:`ConfigError` whose message starts with the dotted key path that was
wrong and says what form was expected, e.g. ``follower.gains.K_pp: expected 6 positive numbers``.
"""

from __future__ import annotations

import ast
import math
import operator
from collections.abc import Callable, Mapping
from collections.abc import Set as AbstractSet
from pathlib import Path
from typing import Any

import numpy as np
import yaml


class ConfigError(ValueError):
    """A configuration file or value is malformed; the message names the key."""


_BINOPS: dict[type[ast.operator], Callable[[float, float], float]] = {
    ast.Add: operator.add,
    ast.Sub: operator.sub,
    ast.Mult: operator.mul,
    ast.Div: operator.truediv,
}
_UNARY: dict[type[ast.unaryop], Callable[[float], float]] = {ast.USub: operator.neg, ast.UAdd: operator.pos}


def _eval_expr(node: ast.AST) -> float:
    if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
        return float(node.value)
    if isinstance(node, ast.Name) and node.id == 'pi':
        return math.pi
    if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
        return _BINOPS[type(node.op)](_eval_expr(node.left), _eval_expr(node.right))
    if isinstance(node, ast.UnaryOp) and type(node.op) in _UNARY:
        return _UNARY[type(node.op)](_eval_expr(node.operand))
    raise ValueError('unsupported expression')


MAX_EXPRESSION_LENGTH = 100  # characters; deeper expressions would exhaust the parser's recursion


def as_float(value: Any, key: str) -> float:
    """A finite number; strings such as ``-pi`` or ``pi/2`` are accepted (numbers, pi, + - * /)."""
    if isinstance(value, bool):
        raise ConfigError(f'{key}: expected a number, got {value!r}')
    if isinstance(value, (int, float)):
        try:
            out = float(value)
        except OverflowError:  # an integer beyond the float range
            raise ConfigError(f'{key}: expected a finite number, got {value!r}') from None
    elif isinstance(value, str):
        text = value.strip()
        try:
            if len(text) > MAX_EXPRESSION_LENGTH:
                raise ValueError('expression too long')
            out = _eval_expr(ast.parse(text, mode='eval').body)
        except (SyntaxError, ValueError, ZeroDivisionError, OverflowError, RecursionError, MemoryError):
            shown = value if len(value) <= 40 else value[:40] + '...'
            raise ConfigError(f"{key}: expected a number or an expression like '-pi/2', got {shown!r}") from None
    else:
        raise ConfigError(f'{key}: expected a number, got {type(value).__name__} {value!r}')
    if not math.isfinite(out):
        raise ConfigError(f'{key}: expected a finite number, got {value!r}')
    return out


def as_positive(value: Any, key: str, allow_zero: bool = False) -> float:
    out = as_float(value, key)
    if out < 0 or (out == 0 and not allow_zero):
        raise ConfigError(f'{key}: expected a {"non-negative" if allow_zero else "positive"} number, got {value!r}')
    return out


def as_int(value: Any, key: str, minimum: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f'{key}: expected an integer, got {value!r}')
    if minimum is not None and value < minimum:
        raise ConfigError(f'{key}: expected an integer >= {minimum}, got {value}')
    return value


def as_vector(value: Any, key: str, length: int | None, positive: bool = False, allow_zero: bool = False) -> np.ndarray:
    """A list of ``length`` finite numbers (optionally all positive), returned read-only.

    ``length`` None: any non-empty list (the caller checks the length against something known later)."""
    if not isinstance(value, (list, tuple)) or (len(value) != length if length is not None else not value):
        kind = 'positive ' if positive else ''
        raise ConfigError(f'{key}: expected a list of {length or "one or more"} {kind}numbers, got {value!r}')
    if positive:
        out = np.array([as_positive(v, f'{key}[{i}]', allow_zero) for i, v in enumerate(value)])
    else:
        out = np.array([as_float(v, f'{key}[{i}]') for i, v in enumerate(value)])
    out.setflags(write=False)
    return out


def as_mapping(value: Any, key: str) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise ConfigError(f'{key}: expected a mapping, got {type(value).__name__}')
    return value


def _key_name(k: Any) -> str:
    """A key as it appears in a message: plain if printable on one line, else its repr."""
    return k if isinstance(k, str) and k and k.isprintable() and k.strip() == k else repr(k)


def check_keys(
    section: Mapping[str, Any], key: str, required: AbstractSet[str], optional: AbstractSet[str] = frozenset()
) -> None:
    """Refuse unknown keys (typos must not be silently ignored) and name missing ones."""
    missing = sorted(required - set(section), key=str)
    if missing:
        raise ConfigError(f"{key}.{missing[0]}: missing required key (section '{key}' needs {sorted(required)})")
    unknown = sorted(set(section) - required - set(optional), key=str)  # YAML keys need not be strings
    if unknown:
        allowed = sorted(required | set(optional), key=str)
        raise ConfigError(f'{key}.{_key_name(unknown[0])}: unknown key (allowed: {allowed})')


def choice(value: Any, key: str, options: tuple[str, ...]) -> str:
    if value not in options:
        raise ConfigError(f'{key}: expected one of {list(options)}, got {value!r}')
    return value


def load_yaml(path: str | Path) -> dict[str, Any]:
    try:
        path = Path(path)
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f'{path}: cannot read ({exc.strerror})') from None
    except (ValueError, TypeError) as exc:  # e.g. a NUL byte in the name
        raise ConfigError(f'{path!r}: not a usable file name ({exc})') from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f'{path}: not a text file ({exc.reason})') from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f'{path}: not valid YAML ({exc})') from None
    if not isinstance(data, dict):
        raise ConfigError(f'{path}: expected a mapping at the top level')
    return data


def deep_merge(base: Mapping[str, Any], override: Mapping[str, Any]) -> dict[str, Any]:
    """``override`` wins; nested mappings merge, everything else (lists included) is replaced.

    A mapping whose ``type`` differs from the base mapping's ``type`` replaces it whole (a circle
    trajectory does not inherit the keys of a constant one).
    """
    out = dict(base)
    for k, v in override.items():
        base_v = out.get(k)
        if (
            isinstance(v, Mapping)
            and isinstance(base_v, Mapping)
            and ('type' not in v or v.get('type') == base_v.get('type'))
        ):
            out[k] = deep_merge(out[k], v)
        else:
            out[k] = v
    return out
