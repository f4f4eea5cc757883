"""Help texts finished only when argparse shows them (so building the parser stays cheap)."""


class LazyHelp(str):
    """An argparse help string whose text is made when the help is formatted.

    argparse expands a help string with ``help % params`` just before printing it; this
    subclass builds its text there, so a long list (the effect names) costs nothing unless
    that ``--help`` is asked for.

    Parameters
    ----------
    make : callable
        Returns the full help text (``%`` signs doubled, as argparse expects).
    """

    def __new__(cls, make):
        # the stored text holds a "%" so that argparse always expands (and so calls __mod__)
        obj = super().__new__(cls, "%%")
        obj._make = make
        return obj

    def __mod__(self, params):
        return self._make() % params


def effect_names():
    """The effect names of the vocabulary, comma-separated.

    Read from the effect registry, ``fitting.effects``, which imports nothing numerical: a
    ``--help`` that lists them stays fast (issue 11), and a new effect is listed by itself.
    """
    from fitting.effects import EFFECT_NAMES

    return ", ".join(sorted(EFFECT_NAMES))
