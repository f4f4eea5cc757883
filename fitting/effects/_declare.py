"""What an effect declares: its parameters, terms, default, readings and detection threshold.

Plain data, no numerical imports: the command line lists the vocabulary from here without
loading numpy (its ``--help`` answers in a fraction of a second).
"""

from dataclasses import dataclass, field

# Regressor kinds g(x_v, delta^2) of a dynamic term; x_v is the state component it reads.
CONST = 0  # 1
LIN = 1  # x_v
D2LIN = 2  # delta^2 x_v
ABSLIN = 3  # x_v |x_v|
TANH = 4  # tanh(x_v / width): a smooth sign(x_v) (exact Coulomb friction in the integrator)

ALPHA, ALPHA_DOT, BETA, BETA_DOT = range(4)
STATE_NAMES = ("alpha", "alpha_dot", "beta", "beta_dot")
AXIS_NAMES = ("pitch", "yaw")

# How a shared parameter carries over between tunnel conditions (docs/fitting.md, "Campaigns
# across tunnel conditions"): the rig factor its value is proportional to at a fixed physical
# quantity. "pitch_damping" is Q S d^2 / (2 u Iy) (a damping coefficient is what is shared),
# "pitch_stiffness" Q S d / Iy (a moment coefficient), "pitch_inertia" 1 / Iy (a torque), the
# yaw ones likewise with Iz; "none": the value itself is shared (a rate, an angle, a frequency).
SCALINGS = (
    "pitch_damping",
    "pitch_stiffness",
    "pitch_inertia",
    "yaw_damping",
    "yaw_stiffness",
    "yaw_inertia",
    "none",
)

#: Effect kinds: "dynamic" (terms added to the accelerations), "drift" (the dynamic-pressure
#: factor 1 + r t on the baseline aerodynamic terms), "forcing" (a sinusoid of fitted
#: amplitude, frequency and phase on one axis's acceleration) and "output" (a change of the
#: recorded angles: a rotation, or readout terms added to them).
KINDS = ("dynamic", "drift", "forcing", "output")


@dataclass(frozen=True)
class Term:
    """One additive term ``sign * p * q(t) * g(x)`` of alpha'' (axis 0) or beta'' (axis 1)."""

    parameter: str
    axis: int
    kind: int
    variable: int
    sign: float = 1.0
    dynamic_pressure: bool = False


@dataclass(frozen=True)
class Readout:
    """A term ``p * t**power`` added to the recorded angle of ``axis`` (0 alpha, 1 beta).

    t counts from each record's first sample; the term is added after any rotation of the
    recorded axes.
    """

    parameter: str
    axis: int
    power: int = 1


@dataclass(frozen=True)
class Parameter:
    """A model parameter with its unit and how it carries over between tunnel conditions.

    ``scaling`` is one of :data:`SCALINGS`; ``trend`` marks a parameter that acts in
    proportion to a record's relative dynamic pressure, ``Q / Q_ref - 1`` (the
    ``*_varies_with_q`` trends); ``non_negative`` a magnitude that cannot be negative
    (a dissipation, an amplitude, a frequency): synth refuses a negative value.
    """

    name: str
    unit: str
    description: str
    scaling: str = "none"
    trend: bool = False
    non_negative: bool = False


@dataclass(frozen=True)
class Reading:
    """What a fitted parameter means physically: ``value * factor(rig)`` in ``unit``.

    ``unit`` may name the rig's units as ``{torque}``, ``{force}``, ``{length}``.
    """

    label: str
    factor: object  # callable: Rig -> float
    unit: str

    def of(self, value, std, rig):
        """(label, value, std, unit) of a parameter's value and standard error on ``rig``."""
        factor = self.factor(rig)
        return (self.label, float(value * factor), float(abs(std * factor)),
                self.unit.format(**rig.units))  # fmt: skip


@dataclass(frozen=True)
class Detection:
    """How small an effect the diagnosis names, as measured by its benchmark.

    ``benchmarks/diagnose_detection.py thresholds --seeds 10`` (Table-1 coefficients, random
    20-35 deg releases, 0.03 deg white noise, 3 s at 250 frames/s) names the effect alone in
    a fraction of the records at each magnitude of its primary parameter on a factor-2 grid
    whose top is ``grid_top``. ``measured`` is (the grid value below the 90 % point, its
    rate, the grid value at or above it, its rate); the latter is the documented minimum
    detectable magnitude, :attr:`threshold`. ``first`` is the unit of the named-alone
    benchmark's "k x" (the first version's threshold); ``ceiling`` a physical bound on the
    magnitudes that benchmark flies, or None; ``fixed`` the values ({parameter: value}) the
    benchmark holds the parameters that are not sizes at (a forcing's frequency and phase),
    which a predicted threshold (``fitting.plan``) takes too.
    """

    grid_top: float
    measured: tuple
    first: float
    ceiling: float | None = None
    fixed: dict = field(default_factory=dict)

    @property
    def threshold(self):
        """The minimum detectable magnitude of the primary parameter [its unit]."""
        return self.measured[2]


@dataclass(frozen=True)
class Effect:
    """A named physical effect: its parameters, how it enters, and all that is known of it.

    ``kind`` is one of :data:`KINDS`; ``axis`` says which axis a forcing acts on;
    ``rotation`` marks the output effect that rotates the recorded axes (its one parameter
    the angle) and ``readout`` holds the terms an output effect adds to the recorded angles.
    ``default`` is synth's demonstration magnitude ({parameter: value}); ``readings`` maps
    parameter names to their :class:`Reading`; ``signed`` says whether the physics allows
    either sign of the primary (first) parameter; ``detection`` its measured threshold.
    """

    name: str
    parameters: tuple
    terms: tuple = ()
    kind: str = "dynamic"
    description: str = ""
    axis: int | None = None
    rotation: bool = False
    readout: tuple = ()
    default: dict = field(default_factory=dict)
    readings: dict = field(default_factory=dict)
    signed: bool = True
    detection: Detection | None = None
    term_text: str = ""

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"effect {self.name}: kind {self.kind!r} is not one of {KINDS}")
        names = {p.name for p in self.parameters}
        for p in self.parameters:
            if self.name != "baseline" and not p.name.startswith(self.name + "."):
                raise ValueError(f"effect {self.name}: parameter {p.name} lacks its prefix")
        used = {t.parameter for t in (*self.terms, *self.readout)} | set(self.default)
        used |= set(self.readings) | set(self.detection.fixed if self.detection else ())
        if not used <= names:
            raise ValueError(f"effect {self.name}: unknown parameters {sorted(used - names)}")
        if self.readout and self.kind != "output":
            raise ValueError(f"effect {self.name}: readout terms make an 'output' effect")

    @property
    def primary(self):
        """The parameter whose size is the effect's size (the first)."""
        return self.parameters[0]


# The rig factors readings are made of (docs/contracts.md signs: yaw moments enter beta''
# with a minus sign, as Cnb does in K8).
def inertia(rig, axis):
    """Moment of inertia of the axis (0 pitch: Iy, 1 yaw: Iz) [slug ft^2 or kg m^2]."""
    return (rig.Iy, rig.Iz)[axis]


def stiffness(rig, axis):
    """Q S d / I of the axis: a moment coefficient's acceleration per rad [1/s^2]."""
    return rig.dynamic_pressure * rig.reference_area * rig.reference_length / inertia(rig, axis)


def damping(rig, axis):
    """Q S d^2 / (2 u I) of the axis: a damping derivative's acceleration per rate [1/s]."""
    q, s, d = rig.dynamic_pressure, rig.reference_area, rig.reference_length
    return q * s * d**2 / (2 * rig.speed * inertia(rig, axis))


def bearing_effects(prefix, symbol, kind, unit, meaning, reading, default, detections):
    """The pitch and yaw effects of one dissipative torque of the rig's own bearing.

    On each axis ``axis'' += -p g(rate)``, ``g`` the regressor ``kind`` of the axis's own
    rate and ``p >= 0`` scaled by the axis's inertia (so neither sign of it is physical);
    the reading is the torque ``p I``.

    Parameters
    ----------
    prefix : str
        The effects are ``<prefix>_pitch`` and ``<prefix>_yaw``, their parameter ``symbol``.
    kind : int
        The regressor kind (:data:`TANH`, :data:`ABSLIN`).
    unit, meaning : str
        The parameter's unit and meaning (the effect's description too).
    reading : (str, str)
        The reading's label and unit.
    default : float
        synth's demonstration magnitude.
    detections : (Detection, Detection)
        The measured detection figures of the pitch and yaw effects.
    """
    effects = []
    for axis, suffix in enumerate(AXIS_NAMES):
        name = f"{prefix}_{suffix}.{symbol}"
        effects.append(
            Effect(
                name=f"{prefix}_{suffix}",
                parameters=(
                    Parameter(name, unit, meaning, f"{suffix}_inertia", non_negative=True),
                ),
                terms=(Term(name, axis, kind, 2 * axis + 1, -1.0),),
                description=f"{meaning} ({suffix})",
                default={name: default},
                readings={name: Reading(reading[0], lambda rig, axis=axis: inertia(rig, axis),
                                        reading[1])},
                signed=False,
                detection=detections[axis],
            )
        )  # fmt: skip
    return tuple(effects)
