"""Run options declared once: each :class:`kamlog.config.RunConfig` field carries its :class:`Option`.

A field declared with :func:`option` (default, help, consumer, allowed values or range) is at once a
``kamlog run`` option, a ``--config`` TOML key, a checked value, a key of the recorded ``/run/config``
and, by its consumer, an argument of ``ChainSettings`` or of the grasp evaluator. :func:`table` reads
the declarations back; the CLI, the config loader and the runner are built from it, and a test checks
that every field is declared.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass
from typing import Any, Literal, TypeVar

Consumer = Literal["chain", "evaluator", "run", "view"]
"""Who uses an option: ``chain`` (``ChainSettings``), ``evaluator`` (``GraspEvaluator``), ``run`` (the
runner itself: target, object, initial history, seed) or ``view``."""
Scope = Literal["any", "kameleon", "grasp"]
"""Where an option has an effect: every run, Kameleon runs only, or grasp-target runs only."""

T = TypeVar("T")
_KINDS = (bool, int, float, str)
_KIND_NAMES = {int: "an integer", float: "a number", bool: "true or false", str: "a string"}


@dataclass(frozen=True)
class Range:
    """An interval of allowed numbers.

    Attributes:
        low: the lower bound.
        high: the upper bound (None: unbounded; a float option's value must be finite then).
        low_open: the lower bound itself is excluded.
        high_open: the upper bound itself is excluded.
        text: how the interval reads in messages and docs (default: from the bounds).
    """

    low: float
    high: float | None = None
    low_open: bool = False
    high_open: bool = True
    text: str | None = None

    def __contains__(self, value: float) -> bool:
        if not (value > self.low if self.low_open else value >= self.low):
            return False
        if self.high is None:
            return not isinstance(value, float) or math.isfinite(value)  # an int is finite (and may not fit a float)
        return value < self.high if self.high_open else value <= self.high

    def describe(self, kind: type) -> str:
        """What a value must be, e.g. ``"positive"``, ``"a positive number"``, ``"an integer in [0, 2**63)"``."""
        if self.high is None:
            if self.low == 0 and self.low_open:
                return "a positive number" if kind is float else "positive"
            return f"{'>' if self.low_open else '≥'} {self.low:g}"
        opening, closing = "(" if self.low_open else "[", ")" if self.high_open else "]"
        return f"{_KIND_NAMES[kind]} in {self.text or f'{opening}{self.low:g}, {self.high:g}{closing}'}"


POSITIVE = Range(0, low_open=True)
NON_NEGATIVE = Range(0)


@dataclass(frozen=True)
class Option:
    """One run option.

    Attributes:
        name: the ``RunConfig`` field, TOML key and ``/run/config`` key (``--name-with-dashes`` on the CLI).
        kind: ``bool``, ``int``, ``float`` or ``str``.
        optional: None is a value (e.g. "draw a seed", "median heuristic").
        default: the value when nobody sets it.
        help: the ``kamlog run --help`` text.
        consumer: who uses it (:data:`Consumer`).
        choices: the allowed values of a ``str`` option (empty: any).
        range: the allowed numbers (None: any).
        scope: where it has an effect (:data:`Scope`); elsewhere setting it gets one warning line.
        cli: whether ``kamlog run`` has it as an option (False: a ``--config`` key only).
        setting: its name in the consumer's arguments when that differs (``sampler`` is ``ChainSettings.method``).
        method: whether it is a method option, one that changes how a run samples (False: what is sampled,
            the target and object; the prior, whose kind is the paper's [b, p] notation; the seed). Runs that
            differ in a method option are two configurations (:mod:`kamlog.method_options`).
    """

    name: str
    kind: type
    optional: bool
    default: Any
    help: str
    consumer: Consumer
    choices: tuple[str, ...] = ()
    range: Range | None = None
    scope: Scope = "any"
    cli: bool = True
    setting: str | None = None
    method: bool = True

    @property
    def flag(self) -> str:
        return "--" + self.name.replace("_", "-")

    def type_problem(self, value: Any) -> str | None:
        """Why ``value`` (from TOML, JSON or the CLI) is not of this option's type, or None."""
        if value is None:
            return None if self.optional else f"{self.name} must be {_KIND_NAMES[self.kind]} (got None)"
        if isinstance(value, bool) != (self.kind is bool):  # bool is an int in Python; not here
            ok = False
        elif self.kind is float:  # TOML and JSON give ints for whole floats, which are fine as floats
            ok = isinstance(value, (int, float))
        else:
            ok = isinstance(value, self.kind)
        return None if ok else f"{self.name} must be {_KIND_NAMES[self.kind]} (got {value!r})"

    def value_problem(self, value: Any) -> str | None:
        """Why ``value`` is not an allowed value (choices, range), or None."""
        if value is None:
            return None
        if self.choices and value not in self.choices:
            *rest, last = self.choices
            allowed = f"{', '.join(rest)} or {last}" if rest else last
            return f"{self.name} must be {allowed} (got {value!r})"
        number = isinstance(value, (int, float)) and not isinstance(value, bool)
        if self.range is not None and number and value not in self.range:
            return f"{self.name} must be {self.range.describe(self.kind)} (got {value})"
        return None


@dataclass(frozen=True)
class _Declaration:
    help: str
    consumer: Consumer
    choices: tuple[str, ...]
    range: Range | None
    scope: Scope
    cli: bool
    setting: str | None
    method: bool


def option(
    default: T,
    *,
    help: str,
    consumer: Consumer,
    choices: tuple[str, ...] = (),
    range: Range | None = None,
    scope: Scope = "any",
    cli: bool = True,
    setting: str | None = None,
    method: bool = True,
) -> T:
    """Declare a ``RunConfig`` field as a run option (see :class:`Option` for the arguments)."""
    declaration = _Declaration(help, consumer, tuple(choices), range, scope, cli, setting, method)
    # A dataclass field that carries its declaration (type checkers see it as a value of its default's type).
    return dataclasses.field(default=default, metadata={"option": declaration})


def _kind(annotation: Any) -> tuple[Any, bool]:
    """``(kind, optional)`` of a field's resolved annotation: ``int | None`` is ``(int, True)``."""
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        args = typing.get_args(annotation)
        rest = [a for a in args if a is not type(None)]
        return (rest[0] if len(rest) == 1 else annotation), type(None) in args
    return annotation, False


def table(cls: type) -> tuple[Option, ...]:
    """The options declared on a dataclass, in field order (fields without :func:`option` are left out).

    Raises:
        TypeError: a declared field's type is not bool, int, float or str (optionally ``| None``).
    """
    hints = typing.get_type_hints(cls)
    options = []
    for f in dataclasses.fields(cls):
        declaration = f.metadata.get("option")
        if declaration is None:
            continue
        kind, optional = _kind(hints[f.name])
        if kind not in _KINDS:
            raise TypeError(f"option {f.name}: type {hints[f.name]} is not bool, int, float or str")
        given = {k.name: getattr(declaration, k.name) for k in dataclasses.fields(declaration)}
        options.append(Option(name=f.name, kind=kind, optional=optional, default=f.default, **given))
    return tuple(options)
