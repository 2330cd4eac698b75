"""Typed, bounded settings: the one check of a value against what its field declares.

A field says what it takes by its annotation, bounds included: ``steps: PositiveInt = 1000``,
``val_fraction: Annotated[float, Bounds(0, 1, high_open=True)]``, ``device: Literal["cpu", "cuda"]``.
:func:`check` holds a value from a YAML file or the command line to that declaration (ints, floats,
bools, strings, tuples, lists, mappings, ``Literal``, enums, ``X | None``, nested dataclasses);
:func:`check_fields` a whole mapping to a dataclass (unknown keys refused, required ones demanded),
which is how config files and scenario files are read; :func:`check_config` a config built in code, from
its ``__post_init__``. A mistake is one :class:`~mghdata.errors.BadArgumentError` line naming where it
is: ``config.yaml: steps: expected a positive integer, got 'abc'``.

Nothing is coerced that a user could have meant otherwise: YAML lists become tuples and ints become
floats, but a float where an int is due, a string for a number or a bool for either is refused.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import math
import numbers
import os
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Annotated, Any, Literal

from mghdata.errors import BadArgumentError

_UNIONS = (typing.Union, types.UnionType)


@dataclass(frozen=True)
class Bounds:
    """The range a number must lie in, declared in a field's ``Annotated`` metadata."""

    low: float | None = None
    high: float | None = None
    low_open: bool = False
    """``low`` itself is excluded."""
    high_open: bool = False

    def holds(self, value: float) -> bool:
        if self.low is not None and not (value > self.low if self.low_open else value >= self.low):
            return False
        return self.high is None or (value < self.high if self.high_open else value <= self.high)

    def phrase(self, noun: str) -> str:
        """``"a positive integer"``, ``"a number in [0, 1)"``, ``"an integer >= 8"``."""
        integer = noun == "integer"
        if self.high is None and self.low == 0:
            return f"a {'positive' if self.low_open else 'non-negative'} {noun}"
        if self.high is None and integer and self.low == 1 and not self.low_open:
            return "a positive integer"
        article = "an" if integer else "a"
        if self.low is not None and self.high is not None:
            return (f"{article} {noun} in {'(' if self.low_open else '['}{_number(self.low)}, "
                    f"{_number(self.high)}{')' if self.high_open else ']'}")
        if self.low is not None:
            return f"{article} {noun} {'>' if self.low_open else '>='} {_number(self.low)}"
        return f"{article} {noun} {'<' if self.high_open else '<='} {_number(self.high)}"


POSITIVE = Bounds(0, low_open=True)
NON_NEGATIVE = Bounds(0)
UNIT = Bounds(0, 1)
SEED = Bounds(0, 2**32 - 1)
"""What numpy's and torch's generators all accept."""
PORT = Bounds(0, 65535)
"""A TCP or UDP port (0: any free one)."""

PositiveInt = Annotated[int, POSITIVE]
"""Counts, steps, sizes, widths."""
NonNegativeInt = Annotated[int, NON_NEGATIVE]
PositiveFloat = Annotated[float, POSITIVE]
"""Learning rates, durations, scales."""
NonNegativeFloat = Annotated[float, NON_NEGATIVE]
Probability = Annotated[float, UNIT]
"""Probabilities and fractions in [0, 1]."""
Discount = Annotated[float, Bounds(0, 1, low_open=True)]
"""A discount factor (or a soft-update rate) in (0, 1]."""
Seed = Annotated[int, SEED]
Device = Literal["auto", "cpu", "cuda"]


def check(kind: Any, value: Any, where: str) -> Any:
    """``value`` as a field annotated ``kind`` holds it (lists as tuples, ints as floats), or one
    :class:`BadArgumentError` ``where: expected <what kind describes>, got <value>``."""
    base, bounds = _unwrap(kind)
    origin, args = typing.get_origin(base), typing.get_args(base)
    if base is Any or base is object:
        return value
    if origin in _UNIONS:
        if value is None and type(None) in args:
            return None
        for option in (a for a in args if a is not type(None)):
            try:
                return _bounded(check(option, value, where), bounds, kind, where)
            except BadArgumentError as exc:
                if _nested(exc, where):  # the alternative fits, but something inside it does not
                    raise
        raise _wrong(kind, value, where)
    if origin is Literal:
        if any(type(value) is type(a) and value == a for a in args):
            return value
        raise _wrong(kind, value, where)
    if isinstance(base, type) and issubclass(base, enum.Enum):
        try:
            return base(value)
        except (ValueError, TypeError):
            raise _wrong(kind, value, where) from None
    if base in (bool, int, str, float):
        number = isinstance(value, numbers.Real) and not isinstance(value, bool)  # numpy's numbers too
        as_float = _finite(value) if base is float and number else None
        ok = {bool: isinstance(value, bool), int: number and isinstance(value, numbers.Integral),
              float: as_float is not None, str: isinstance(value, str)}[base]
        if not ok:
            raise _wrong(kind, value, where)
        return _bounded(as_float if base is float else int(value) if base is int else value, bounds, kind, where)
    if origin in (tuple, list) or base in (tuple, list):
        if not isinstance(value, list | tuple):
            raise _wrong(kind, value, where)
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                raise _wrong(kind, value, where)
            items = [check(a, v, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, value))]
        else:
            item = args[0] if args else Any
            items = [check(item, v, f"{where}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if (origin or base) is tuple else items
    if origin is dict or base is dict:
        if not isinstance(value, Mapping):
            raise _wrong(kind, value, where)
        key_kind, value_kind = args or (Any, Any)
        return {check(key_kind, k, where): check(value_kind, v, _at(where, k)) for k, v in value.items()}
    if dataclasses.is_dataclass(base):
        if isinstance(value, base):
            return value
        if not isinstance(value, Mapping):
            raise _wrong(kind, value, where)
        return base(**check_fields(base, value, where))
    return value  # a type with no rule here (a path, a callable): its own constructor judges it


def check_fields(cls: type, values: Any, where: str = "", *, partial: bool = False,
                 problems: list[str] | None = None) -> dict[str, Any]:
    """A mapping held to dataclass ``cls``: every value checked against its field, keys that are no field
    refused, and (unless ``partial``: a config file gives only what it changes) fields without a default
    demanded. ``where`` prefixes every message (``"config.yaml: "``, ``"entities[2]"``). With ``problems``,
    each mistake is added to it and its key left out, rather than raised: a file's every problem at once."""
    def refuse(message: str) -> None:
        if problems is None:
            raise BadArgumentError(message)
        problems.append(message)

    prefix = f"{where.rstrip(': ')}: " if where.rstrip(": ") else ""
    if not isinstance(values, Mapping):
        refuse(f"{prefix}expected a mapping, got {_shown(values)}")
        return {}
    hints = _hints(cls)
    names = [f.name for f in dataclasses.fields(cls) if f.init]
    unknown = sorted(key_label(k) for k in values if k not in names)
    if unknown:
        refuse(f"{prefix}unknown key{'s' if len(unknown) > 1 else ''} {', '.join(unknown)} "
               f"(known: {', '.join(names)})")
    if not partial:
        missing = [f.name for f in dataclasses.fields(cls) if f.init and f.name not in values
                   and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
        if missing:
            refuse(f"{prefix}missing key{'s' if len(missing) > 1 else ''} {', '.join(missing)}")
    out = {}
    for key, value in values.items():
        if key in names:
            try:
                out[key] = check(hints[key], value, _at(where, key))
            except BadArgumentError as exc:
                refuse(str(exc))
    return out


def check_config(config: Any) -> None:
    """Hold every field of a config dataclass to its declaration (from ``__post_init__``: a config built in
    code meets the same rules as one from a file or the command line); lists become tuples, ints floats.
    A field is named as its command-line option (``--batch-size``): a config class is its stage's CLI."""
    for f in dataclasses.fields(config):
        old = getattr(config, f.name)
        new = check(_hints(type(config))[f.name], old, f"--{f.name.replace('_', '-')}")
        if new is not old:
            object.__setattr__(config, f.name, new)  # frozen configs too: this is their construction


def constrained(kind: Any) -> bool:
    """Whether ``kind`` says more than its type: bounds, or a set of choices (``int | None`` does not)."""
    base, bounds = _unwrap(kind)
    if bounds or typing.get_origin(base) is Literal:
        return True
    return typing.get_origin(base) in _UNIONS and any(constrained(a) for a in typing.get_args(base))


def describe(kind: Any) -> str:
    """What a value of ``kind`` must be, in words: ``"a positive integer or none"``."""
    base, bounds = _unwrap(kind)
    origin, args = typing.get_origin(base), typing.get_args(base)
    if origin in _UNIONS:  # "none" left unsaid: a flag cannot give it, and a file's null is never the mistake
        return " or ".join(describe(Annotated[(a, *bounds)] if bounds else a) for a in args if a is not type(None))
    if origin is Literal:
        return f"one of {', '.join(map(repr, args))}"
    if isinstance(base, type) and issubclass(base, enum.Enum):
        return f"one of {', '.join(repr(m.value) for m in base)}"
    if base is bool:
        return "true or false"
    if base in (int, float):
        noun = "integer" if base is int else "number"
        return bounds[0].phrase(noun) if bounds else f"{'an' if base is int else 'a'} {noun}"
    if base is str:
        return "a string"
    if origin is tuple and args and args[-1] is not Ellipsis:
        items = {describe(a) for a in args}
        return f"a list of {len(args)} values" + (f", each {items.pop()}" if len(items) == 1 else "")
    if origin in (tuple, list) or base in (tuple, list):
        return f"a list ({describe(args[0])} each)" if args else "a list"
    if origin is dict or base is dict or dataclasses.is_dataclass(base):
        return "a mapping"
    return getattr(base, "__name__", str(base))


def machine_memory() -> int:
    """This machine's physical memory in bytes."""
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def check_fits(nbytes: float, what: str, share: float = 1 / 16) -> None:
    """Refuse an image whose pixels would take more than ``share`` of this machine's memory (a frame of a
    recording is held several times over: rendered, encoded, queued), saying the limit."""
    limit = machine_memory() * share
    if nbytes > limit:
        raise BadArgumentError(f"{what} needs {_gib(nbytes)} for one image; this machine allows {_gib(limit)} "
                               f"(1/{round(1 / share)} of its {_gib(machine_memory())} of memory)")


# --- helpers -------------------------------------------------------------------------------------------

@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls, include_extras=True)


def _unwrap(kind: Any) -> tuple[Any, list[Bounds]]:
    """``Annotated[int, Bounds(...)]`` -> ``(int, [Bounds(...)])``; other metadata (typer's) is left out."""
    bounds: list[Bounds] = []
    while typing.get_origin(kind) is Annotated:
        kind, *metadata = typing.get_args(kind)
        bounds += [m for m in metadata if isinstance(m, Bounds)]
    return kind, bounds


def _finite(value: float) -> float | None:
    """``value`` as a float, or None where it is infinite, NaN or too large for one."""
    try:
        value = float(value)
    except OverflowError:
        return None
    return value if math.isfinite(value) else None


def _bounded(value: Any, bounds: list[Bounds], kind: Any, where: str) -> Any:
    if isinstance(value, numbers.Real) and not all(b.holds(value) for b in bounds):
        raise _wrong(kind, value, where)
    return value


def _at(where: str, key: object) -> str:
    """The location of ``key`` inside ``where``: ``"f.yaml: "`` + ``steps``, ``"start"`` + ``.x``."""
    return f"{where}{key_label(key)}" if not where or where.endswith(": ") else f"{where}.{key_label(key)}"


def key_label(key: object) -> str:
    """A key (or a name) as a message shows it: as written, unless that would break the message's one line."""
    text = key if isinstance(key, str) and key.isprintable() else repr(key)
    return text if len(text) <= 40 else f"{text[:37]}..."


def _nested(exc: BadArgumentError, where: str) -> bool:
    return not str(exc).startswith(f"{where}: expected")


def _shown(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else f"{text[:57]}..."


def _wrong(kind: Any, value: Any, where: str) -> BadArgumentError:
    return BadArgumentError(f"{where.rstrip(': ') or 'value'}: expected {describe(kind)}, got {_shown(value)}")


def _number(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else f"{x:g}"


def _gib(nbytes: float) -> str:
    return f"{nbytes / 2**30:.1f} GiB"
