"""Options objects that check themselves: every field at construction, unknown keywords too.

An options dataclass declares a rule per field; :func:`checked_options` makes its constructor
(and so ``dataclasses.replace``) refuse an unknown keyword, a value of the wrong type, one out
of range or one not among the allowed strings, before any work, with the package's
``InputError`` and one line naming the field and what it accepts.
"""

import dataclasses
import functools
import math
from collections.abc import Mapping
from numbers import Integral, Real


@dataclasses.dataclass(frozen=True)
class Rule:
    """What one field accepts: ``test(value)`` is true for a good value; ``wants`` says it."""

    test: object
    wants: str

    def __or__(self, other):
        return Rule(lambda v: self.test(v) or other.test(v), f"{self.wants} or {other.wants}")


def _is_bool(value):
    kind = type(value)
    return kind is bool or (kind.__module__ == "numpy" and kind.__name__ in ("bool", "bool_"))


def boolean():
    """``True`` or ``False``."""
    return Rule(_is_bool, "True or False")


def whole(minimum):
    """A whole number >= ``minimum`` (not a bool, not a float)."""
    return Rule(
        lambda v: isinstance(v, Integral) and not _is_bool(v) and v >= minimum,
        f"a whole number >= {minimum}",
    )


def positive(allow_inf=False):
    """A number > 0, finite unless ``allow_inf``."""
    wants = "a positive number" + (" (inf allowed)" if allow_inf else "")
    return Rule(
        lambda v: (
            isinstance(v, Real) and not _is_bool(v) and v > 0 and (allow_inf or math.isfinite(v))
        ),
        wants,
    )


def non_negative():
    """A finite number >= 0."""
    return Rule(
        lambda v: isinstance(v, Real) and not _is_bool(v) and math.isfinite(v) and v >= 0,
        "a finite number >= 0",
    )


def one_of(*choices):
    """One of the given strings."""
    return Rule(
        lambda v: isinstance(v, str) and v in choices, "one of " + ", ".join(map(repr, choices))
    )


def none():
    """``None``."""
    return Rule(lambda v: v is None, "None")


def a_callable():
    """Something callable."""
    return Rule(callable, "a callable")


def instance_of(cls):
    """An instance of ``cls``."""
    return Rule(lambda v: isinstance(v, cls), f"a {cls.__name__}")


def number_mapping():
    """A mapping of names (str) to finite numbers."""
    return Rule(
        lambda v: (
            isinstance(v, Mapping)
            and all(
                isinstance(k, str) and isinstance(x, Real) and not _is_bool(x) and math.isfinite(x)
                for k, x in v.items()
            )
        ),
        "a mapping of parameter names to finite numbers",
    )


def checked_options(error, **rules):
    """Class decorator: the dataclass checks every field at construction.

    Parameters
    ----------
    error : type of Exception
        The package's ``InputError``.
    **rules : Rule
        One per field of the dataclass (every field must have one).

    Returns
    -------
    callable
        The decorator; apply it above ``@dataclass``.
    """

    def decorate(cls):
        names = [f.name for f in dataclasses.fields(cls)]
        missing = sorted(set(names) ^ set(rules))
        if missing:  # a programming error: every field has a rule, every rule a field
            raise TypeError(f"{cls.__name__}: fields and rules differ: {', '.join(missing)}")
        init = cls.__init__
        known = ", ".join(names)

        @functools.wraps(init)
        def __init__(self, *args, **kwargs):
            if len(args) > len(names):
                raise error(
                    f"{cls.__name__}: {len(args)} settings given by position, it has "
                    f"{len(names)} ({known})"
                )
            for name in kwargs:
                if name not in rules:
                    raise error(
                        f"{cls.__name__}: unknown setting {name!r}; the settings are {known}"
                    )
            for name in names[: len(args)]:
                if name in kwargs:
                    raise error(f"{cls.__name__}: {name} given twice (by position and by name)")
            values = dict(zip(names, args, strict=False)) | kwargs
            for name, value in values.items():
                rule = rules[name]
                if not rule.test(value):
                    raise error(f"{cls.__name__}: {name}={value!r}; expected {rule.wants}")
            init(self, *args, **kwargs)

        cls.__init__ = __init__
        return cls

    return decorate


__all__ = [
    "Rule",
    "a_callable",
    "boolean",
    "checked_options",
    "instance_of",
    "non_negative",
    "none",
    "number_mapping",
    "one_of",
    "positive",
    "whole",
]
