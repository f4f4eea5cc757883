"""Film defects: what turns an ideal rendering into realistic footage.

Every defect has one magnitude; 0 switches it off. All random draws come from the one
``numpy.random.Generator`` of a rendering, so the same seed gives the same footage.
"""

from dataclasses import asdict, dataclass, fields, replace

from synth._errors import InputError

_UNITS = {
    "exposure": "shutter time [s]; the motion is integrated over it (motion blur)",
    "defocus": "standard deviation of an extra Gaussian blur [px]",
    "grain": "noise standard deviation at full scale, sigma(I) = grain sqrt((I + 0.05) / 1.05)",
    "vignetting": "relative fall-off of the level at the image corners (cos^4-like, quadratic)",
    "flicker": "standard deviation of the frame-to-frame relative exposure gain",
    "jitter_shift": "standard deviation of the frame-registration shift, per axis [px]",
    "jitter_rotation": "standard deviation of the frame-registration rotation [rad]",
    "dust": "mean number of dust specks per frame (Poisson)",
    "scratches": "mean number of new scratches per frame; each lasts ~25 frames",
    "dropped": "probability that a camera frame is missing from the footage",
    "duplicated": "probability that a frame repeats the previous image",
}

PRESET_NAMES = ("none", "default", "heavy")
# The named presets' magnitudes, one row a defect: (default, heavy). "none" is all zeros.
_PRESETS = {
    "exposure": (1.0e-3, 2.0e-3),
    "defocus": (0.4, 1.0),
    "grain": (0.015, 0.04),
    "vignetting": (0.15, 0.35),
    "flicker": (0.01, 0.03),
    "jitter_shift": (0.15, 0.5),
    "jitter_rotation": (2.0e-4, 1.0e-3),
    "dust": (1.0, 5.0),
    "scratches": (0.01, 0.05),
    "dropped": (0.002, 0.01),
    "duplicated": (0.002, 0.01),
}


@dataclass(frozen=True)
class Defects:
    """Magnitudes of the film defects (0 = off); see docs/synth.md.

    Parameters
    ----------
    exposure : float
        Shutter time [s]; each frame is the average of sub-exposure renderings spread
        over it, the truth being the mid-exposure angle.
    defocus : float
        Extra Gaussian blur of the whole frame, standard deviation [px].
    grain : float
        Signal-dependent noise: standard deviation ``grain * sqrt((I + 0.05) / 1.05)`` at
        level ``I`` (full scale = 1).
    vignetting : float
        Relative darkening of the corners, ``1 - vignetting * (r / r_corner)^2``.
    flicker : float
        Standard deviation of a per-frame exposure gain ``1 + flicker * N(0, 1)``.
    jitter_shift, jitter_rotation : float
        Standard deviations of the frame-registration error: shift per axis [px] and
        rotation about the image centre [rad].
    dust : float
        Mean number of dust specks per frame.
    scratches : float
        Mean number of new vertical scratches per frame (each lasts ~25 frames).
    dropped, duplicated : float
        Probabilities that a camera frame is missing, or that a frame repeats the previous
        image, in [0, 0.5].
    """

    exposure: float = 0.0
    defocus: float = 0.0
    grain: float = 0.0
    vignetting: float = 0.0
    flicker: float = 0.0
    jitter_shift: float = 0.0
    jitter_rotation: float = 0.0
    dust: float = 0.0
    scratches: float = 0.0
    dropped: float = 0.0
    duplicated: float = 0.0

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise InputError(f"defect {f.name!r}: magnitude must be a number, got {value!r}")
            if not value >= 0 or value == float("inf"):
                raise InputError(
                    f"defect {f.name!r}: magnitude must be finite and >= 0 (0 = off), got {value!r}"
                )
            object.__setattr__(self, f.name, float(value))
        for name in ("dropped", "duplicated"):
            if getattr(self, name) > 0.5:
                raise InputError(
                    f"defect {name!r}: probability must be <= 0.5, got {getattr(self, name)!r}"
                )
        if self.vignetting >= 1:
            raise InputError(f"defect 'vignetting': must be < 1, got {self.vignetting!r}")

    def replace(self, **changes):
        """Return a copy with the given magnitudes changed (unknown names are an error)."""
        unknown = sorted(set(changes) - {f.name for f in fields(self)})
        if unknown:
            raise InputError(
                f"unknown defect {unknown[0]!r}; known defects are {[f.name for f in fields(self)]}"
            )
        return replace(self, **changes)

    def to_dict(self):
        """The magnitudes as a JSON-safe dict."""
        return asdict(self)

    @staticmethod
    def describe():
        """Name -> meaning and unit of each magnitude."""
        return dict(_UNITS)


def defects_preset(name):
    """A named set of defect magnitudes.

    Parameters
    ----------
    name : {"none", "default", "heavy"}
        "none": ideal footage (instantaneous shutter, no noise); "default": a good
        high-speed film digitised with care; "heavy": worn film, poor registration.

    Returns
    -------
    Defects
    """
    if name == "none":
        return Defects()
    if name in PRESET_NAMES:
        level = PRESET_NAMES.index(name) - 1
        return Defects(**{magnitude: levels[level] for magnitude, levels in _PRESETS.items()})
    raise InputError(f"unknown defects preset {name!r}; use one of {list(PRESET_NAMES)}")
