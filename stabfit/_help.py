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


#: The effect names of the vocabulary (``fitting.EFFECTS``), written out so that ``stabfit
#: fit --help`` and ``stabfit synth --help`` need not import fitting (seconds: numpy, scipy,
#: numba) only to list them (issue 11). tests/test_docs.py holds them equal to
#: ``fitting.EFFECTS``.
EFFECT_NAMES = (
    "asymmetric_stiffness_pitch",
    "asymmetric_stiffness_yaw",
    "axis_misalignment",
    "coulomb_friction_pitch",
    "coulomb_friction_yaw",
    "cross_coupling_pitch_from_yaw",
    "cross_coupling_yaw_from_pitch",
    "dynamic_pressure_drift",
    "periodic_forcing_pitch",
    "periodic_forcing_yaw",
    "quadratic_damping_pitch",
    "quadratic_damping_yaw",
)


def effect_names():
    """The effect names of the vocabulary, comma-separated."""
    return ", ".join(sorted(EFFECT_NAMES))
