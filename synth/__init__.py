"""Known motions and realistic mirror-view footage of them."""

from synth._errors import InputError

__all__ = ["InputError"]
