"""Strict TOML reading: every error names the file, the key and the problem.

Both programs (the companion and the simulated vehicle) read user-edited TOML. A
typo must never be silently ignored, and a wrong value must never surface later
as a traceback from inside CasADi. `Section` hands out typed values and, on
`finish()`, refuses any key nobody asked for.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Iterable
from pathlib import Path
from typing import Any


class SpecError(ValueError):
    """A user file is missing, unreadable or invalid; the message says where and why."""


def load_toml(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    if not path.is_file():
        raise SpecError(f"{path}: file not found")
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{path}: not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:  # found by fuzzing: tomllib decodes UTF-8 itself
        raise SpecError(f"{path}: not valid TOML: not UTF-8 text (byte {exc.start})") from None
    except OSError as exc:
        raise SpecError(f"{path}: cannot read: {exc}") from None


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


class Section:
    """A view on one TOML table that records which keys were consumed."""

    def __init__(self, source: str | Path, data: dict[str, Any], where: str = ""):
        if not isinstance(data, dict):
            raise SpecError(f"{source}: [{where}] must be a table, got {type(data).__name__}")
        self.source = str(source)
        self.data = data
        self.where = where
        self._used: set[str] = set()

    # -- error helpers -------------------------------------------------------------
    def key_path(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where else key

    def error(self, key: str, problem: str) -> SpecError:
        return SpecError(f"{self.source}: {self.key_path(key)}: {problem}")

    def has(self, key: str) -> bool:
        return key in self.data

    def _get(self, key: str, default: Any) -> Any:
        self._used.add(key)
        if key in self.data:
            return self.data[key]
        if default is _REQUIRED:
            raise self.error(key, "missing (required)")
        return default

    # -- typed getters -------------------------------------------------------------
    def number(
        self,
        key: str,
        default: Any = None,
        *,
        min: float | None = None,
        max: float | None = None,
        positive: bool = False,
    ) -> float:
        value = self._get(key, _REQUIRED if default is None else default)
        if not _is_number(value):
            raise self.error(key, f"expected a number, got {type(value).__name__} {value!r}")
        value = float(value)
        self._check_scalar(key, value, min, max, positive)
        return value

    def integer(self, key: str, default: Any = None, *, min: int | None = None, max: int | None = None) -> int:
        value = self._get(key, _REQUIRED if default is None else default)
        if not isinstance(value, int) or isinstance(value, bool):
            raise self.error(key, f"expected an integer, got {type(value).__name__} {value!r}")
        self._check_scalar(key, float(value), min, max, False)
        return int(value)

    def string(self, key: str, default: Any = None, *, choices: Iterable[str] | None = None) -> str:
        value = self._get(key, _REQUIRED if default is None else default)
        if not isinstance(value, str):
            raise self.error(key, f"expected a string, got {type(value).__name__} {value!r}")
        if choices is not None:
            choices = tuple(choices)
            if value not in choices:
                raise self.error(key, f"must be one of {', '.join(choices)}; got {value!r}")
        return value

    def boolean(self, key: str, default: Any = None) -> bool:
        value = self._get(key, _REQUIRED if default is None else default)
        if not isinstance(value, bool):
            raise self.error(key, f"expected true or false, got {value!r}")
        return value

    def vector(
        self,
        key: str,
        length: int | None = None,
        default: Any = None,
        *,
        min: float | None = None,
        max: float | None = None,
        positive: bool = False,
    ) -> tuple[float, ...]:
        value = self._get(key, _REQUIRED if default is None else default)
        if not isinstance(value, (list, tuple)):
            raise self.error(key, f"expected a list of numbers, got {type(value).__name__} {value!r}")
        if length is not None and len(value) != length:
            raise self.error(key, f"expected {length} numbers, got {len(value)}")
        out = []
        for i, item in enumerate(value):
            if not _is_number(item):
                raise self.error(key, f"item {i}: expected a number, got {type(item).__name__} {item!r}")
            item = float(item)
            self._check_scalar(f"{key}[{i}]", item, min, max, positive)
            out.append(item)
        return tuple(out)

    def section(self, key: str, *, optional: bool = False) -> Section | None:
        if optional and key not in self.data:
            self._used.add(key)
            return None
        value = self._get(key, _REQUIRED)
        if not isinstance(value, dict):
            raise self.error(key, f"expected a table, got {type(value).__name__}")
        return Section(self.source, value, self.key_path(key))

    def sections(self, key: str) -> list[Section]:
        """An array of tables (`[[key]]`), possibly empty."""
        value = self._get(key, [])
        if isinstance(value, dict):
            value = [value]
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            raise self.error(key, "expected an array of tables ([[...]])")
        return [Section(self.source, v, f"{self.key_path(key)}[{i}]") for i, v in enumerate(value)]

    def raw(self, key: str, default: Any = None) -> Any:
        return self._get(key, default)

    def ignore(self, *keys: str) -> None:
        """Mark keys owned by another reader (e.g. the other program's sections)."""
        self._used.update(keys)

    def finish(self) -> None:
        unknown = sorted(set(self.data) - self._used)
        if unknown:
            raise self.error(
                unknown[0], "unknown key" + (f" (also unknown: {', '.join(unknown[1:])})" if len(unknown) > 1 else "")
            )

    def _check_scalar(self, key: str, value: float, lo: float | None, hi: float | None, positive: bool) -> None:
        if not math.isfinite(value):
            raise self.error(key, f"must be finite, got {value!r}")
        if positive and value <= 0:
            raise self.error(key, f"must be > 0, got {value!r}")
        if lo is not None and value < lo:
            raise self.error(key, f"must be >= {lo}, got {value!r}")
        if hi is not None and value > hi:
            raise self.error(key, f"must be <= {hi}, got {value!r}")


class _Required:
    def __repr__(self) -> str:
        return "<required>"


_REQUIRED = _Required()
