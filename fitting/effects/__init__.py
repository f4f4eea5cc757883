"""The effect registry: every named effect of the vocabulary, declared once.

Each module of this package declares one family of effects (``EFFECTS``, a tuple of
:class:`Effect`) and its place in the vocabulary's order (``RANK``): the physical cause,
the parameters with their units and sign constraints, the terms (or the special kind), synth's
demonstration magnitude, the physical readings and the detection threshold the benchmarks
measured. The model, synth, the diagnosis, the readings, the command line's help, the docs
tables and the tests all read them from here, so a new effect is one module more (and its
tests). The package imports nothing numerical.
"""

import importlib
import pkgutil

from fitting.effects._declare import (
    ABSLIN,
    ALPHA,
    ALPHA_DOT,
    AXIS_NAMES,
    BETA,
    BETA_DOT,
    CONST,
    D2LIN,
    KINDS,
    LIN,
    SCALINGS,
    STATE_NAMES,
    TANH,
    Detection,
    Effect,
    Parameter,
    Reading,
    Readout,
    Term,
    damping,
    inertia,
    stiffness,
)


def _collect():
    """{name: Effect} over this package's modules, in the order of their RANK."""
    modules = [
        importlib.import_module(f"{__name__}.{info.name}")
        for info in pkgutil.iter_modules(__path__)
        if not info.name.startswith("_")
    ]
    out = {}
    for module in sorted(modules, key=lambda m: (m.RANK, m.__name__)):
        for effect in module.EFFECTS:
            if effect.name in out:
                raise ValueError(f"effect {effect.name} is declared twice ({module.__name__})")
            out[effect.name] = effect
    return out


#: The vocabulary: effect name -> :class:`Effect`, in canonical order (the order of a model's
#: parameters).
EFFECTS = _collect()
#: The effect names, in canonical order.
EFFECT_NAMES = tuple(EFFECTS)

__all__ = [
    "ABSLIN",
    "ALPHA",
    "ALPHA_DOT",
    "AXIS_NAMES",
    "BETA",
    "BETA_DOT",
    "CONST",
    "D2LIN",
    "EFFECTS",
    "EFFECT_NAMES",
    "KINDS",
    "LIN",
    "SCALINGS",
    "STATE_NAMES",
    "TANH",
    "Detection",
    "Effect",
    "Parameter",
    "Reading",
    "Readout",
    "Term",
    "damping",
    "inertia",
    "stiffness",
]
