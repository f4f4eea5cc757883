"""What the renderer draws: the model's shape and its outline points, the tones, the rig geometry.

The model (docs/contracts.md, the Note): a body of diameter d with a pointed nose and a flat base,
and cruciform rectangular lifting surfaces at the tail. The horizontal pair (span along y_B;
its lift acts in the pitch plane x-z) has aspect ratio 1.0 and the vertical pair (span along
z_B, the yaw plane) 1.5, with the aspect ratio of a pair taken as tip-to-tip span / chord.
The shape lives in the optional ``[shape]`` table of rig.toml (read by synth only; see
docs/rig.md); lengths are in the rig's length unit, x in the body frame B relative to the
pivot.
"""

import math
from dataclasses import asdict, dataclass, fields

import numpy as np

from stabfit_common import (
    Rule,
    check_table_keys,
    checked_options,
    non_negative,
    one_of,
    toml_document,
    toml_table,
    whole,
)
from synth._errors import InputError
from tracking import SEED_DIAMETER

_RING = 32  # points per body ring

_SHAPE_COMMENTS = {
    "base_x": "x of the flat base (aft end) [length]",
    "shoulder_x": "x where the cylinder meets the nose [length]",
    "nose_x": "x of the nose tip [length]",
    "fin_trailing_edge_x": "x of the fins' trailing edge [length]",
    "fin_chord": "chord of the rectangular fins [length]",
    "fin_span_pitch": "tip-to-tip span of the horizontal pair (AR = span / chord = 1.0)",
    "fin_span_yaw": "tip-to-tip span of the vertical pair (AR 1.5)",
    "fin_thickness": "[length]",
}


@dataclass(frozen=True)
class ModelShape:
    """Dimensions of the rendered model (body frame B, relative to the pivot).

    Parameters
    ----------
    diameter : float
        Body diameter d, the rig's ``[model].reference_length`` [length].
    base_x, shoulder_x, nose_x : float
        x of the base, of the start of the nose and of the nose tip [length].
    fin_trailing_edge_x, fin_chord : float
        x of the fins' trailing edge and their chord [length].
    fin_span_pitch, fin_span_yaw : float
        Tip-to-tip spans of the horizontal and the vertical pair [length].
    fin_thickness : float
        Thickness of the fins [length].
    """

    diameter: float
    base_x: float
    shoulder_x: float
    nose_x: float
    fin_trailing_edge_x: float
    fin_chord: float
    fin_span_pitch: float
    fin_span_yaw: float
    fin_thickness: float

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, int | float | np.number):
                raise InputError(f"[shape] {f.name}: expected a number, got {value!r}")
            if not np.isfinite(value):
                raise InputError(f"[shape] {f.name}: expected a finite number, got {value!r}")
            object.__setattr__(self, f.name, float(value))
        for name in ("diameter", "fin_chord", "fin_span_pitch", "fin_span_yaw", "fin_thickness"):
            if getattr(self, name) <= 0:
                raise InputError(f"[shape] {name}: must be positive, got {getattr(self, name)!r}")
        if not self.base_x < self.shoulder_x < self.nose_x:
            raise InputError(
                "[shape]: need base_x < shoulder_x < nose_x, got "
                f"{self.base_x!r}, {self.shoulder_x!r}, {self.nose_x!r}"
            )
        for name in ("fin_span_pitch", "fin_span_yaw"):
            if getattr(self, name) <= self.diameter:
                raise InputError(f"[shape] {name}: must exceed the body diameter {self.diameter!r}")

    def to_dict(self):
        """The ``[shape]`` table (without the diameter, which is ``[model].reference_length``)."""
        d = asdict(self)
        d.pop("diameter")
        return d

    def to_toml(self):
        """The ``[shape]`` table as commented TOML text."""
        table = toml_table(
            self.to_dict(), _SHAPE_COMMENTS, "the rendered model (synth only), B frame"
        )
        return toml_document([("shape", table)])


def default_shape(diameter=SEED_DIAMETER):
    """The seed model: 6.5 d long, pivot 3 d ahead of the base, fins of chord 2.5 d.

    Parameters
    ----------
    diameter : float
        Body diameter d [length].

    Returns
    -------
    ModelShape
        Base at -3 d, nose from 2 d to 3.5 d, fins with trailing edge on the base, spans
        2.5 d (AR 1.0, horizontal) and 3.75 d (AR 1.5, vertical), thickness 0.08 d. The seed
        rig's fin-tip marks sit on these tips.
    """
    d = float(diameter)
    return ModelShape(
        diameter=d,
        base_x=-3.0 * d,
        shoulder_x=2.0 * d,
        nose_x=3.5 * d,
        fin_trailing_edge_x=-3.0 * d,
        fin_chord=2.5 * d,
        fin_span_pitch=2.5 * d,
        fin_span_yaw=3.75 * d,
        fin_thickness=0.08 * d,
    )


def shape_from_table(table, diameter, label="rig"):
    """Read a ``[shape]`` table (all keys required, no others).

    Parameters
    ----------
    table : dict
        The parsed ``[shape]`` table.
    diameter : float
        ``[model].reference_length`` [length].
    label : str
        Name of the file, for messages.

    Returns
    -------
    ModelShape
    """
    if not isinstance(table, dict):
        raise InputError(f"{label}: [shape] must be a table; see docs/rig.md")
    keys = list(_SHAPE_COMMENTS)
    check_table_keys(table, keys, keys, f"{label}: [shape]", InputError)
    try:
        return ModelShape(diameter=diameter, **table)
    except InputError as exc:
        raise InputError(f"{label}: {exc}") from None


PSF_NAMES = ("gaussian", "defocus")
#: Sub-pixels per pixel and axis of the flat-disc ray tracing
SUPERSAMPLE_RANGE = (2, 16)
#: The grey levels of the scene, each a finite number >= 0 of the full scale
_LEVELS = ("background", "background_gradient", "body", "base", "fin", "mark_light", "mark_dark")


@checked_options(
    InputError,
    **dict.fromkeys(_LEVELS, non_negative()),
    surround_ratio=Rule(
        lambda v: non_negative().test(v) and (v == 0 or v >= 1.5),
        "0 (no surround) or a number >= 1.5",
    ),
    psf=one_of(*PSF_NAMES),
    psf_sigma=non_negative(),
    psf_radius=non_negative(),
    supersample=Rule(
        lambda v: whole(SUPERSAMPLE_RANGE[0]).test(v) and v <= SUPERSAMPLE_RANGE[1],
        f"a whole number {SUPERSAMPLE_RANGE[0]}..{SUPERSAMPLE_RANGE[1]}",
    ),
)
@dataclass(frozen=True)
class Appearance:
    """Grey levels of the scene, in [0, 1] of the full scale, and the optical blur.

    Parameters
    ----------
    background : float
        Mean level of the tunnel wall seen behind the model.
    background_gradient : float
        Peak-to-peak variation of the wall's level across the frame (a smooth gradient).
    body, base, fin : float
        Levels of the body's side, its flat base and the fins.
    mark_light, mark_dark : float
        Levels of a mark's dot and of its surround ("light" marks; swapped for "dark").
    surround_ratio : float
        Radius of the surround disc drawn around each mark, in mark radii; 0 paints the
        marks straight onto the model, fins and wall (no surround).
    psf : {"gaussian", "defocus"}
        Point-spread function of the optics for flat-disc marks: a Gaussian of
        ``psf_sigma``, or a defocus disc (uniform) of radius ``psf_radius``. Bead marks
        take the Gaussian only.
    psf_sigma : float
        Standard deviation of the in-focus optical blur applied to the marks [px].
    psf_radius : float
        Radius of the defocus disc when ``psf = "defocus"`` [px].
    supersample : int
        Sub-pixels per pixel and axis over which flat-disc marks are ray-traced and
        integrated (pixel area, then the PSF on the sub-pixel grid).
    """

    background: float = 0.42
    background_gradient: float = 0.12
    body: float = 0.24
    base: float = 0.30
    fin: float = 0.55
    mark_light: float = 0.92
    mark_dark: float = 0.06
    surround_ratio: float = 2.2
    psf: str = "gaussian"
    psf_sigma: float = 0.5
    psf_radius: float = 1.0
    supersample: int = 8


def _ring(x, radius, n=_RING):
    phi = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    return np.column_stack([np.full(n, x), radius * np.cos(phi), radius * np.sin(phi)])


def _box(x0, x1, y0, y1, z0, z1):
    return np.array([[x, y, z] for x in (x0, x1) for y in (y0, y1) for z in (z0, z1)])


class ModelPoints:
    """Outline points of the model in B, concatenated, with the slices of each part."""

    def __init__(self, shape: ModelShape):
        r = shape.diameter / 2
        body = [_ring(shape.base_x, r), _ring(shape.shoulder_x, r)]
        nose = shape.nose_x - shape.shoulder_x
        for f in (0.3, 0.55, 0.75, 0.9):
            body.append(_ring(shape.shoulder_x + f * nose, r * math.sqrt(1 - f * f), 16))
        body.append(np.array([[shape.nose_x, 0.0, 0.0]]))
        body = np.concatenate(body)
        base = _ring(shape.base_x, r, 48)
        te, le = shape.fin_trailing_edge_x, shape.fin_trailing_edge_x + shape.fin_chord
        t = shape.fin_thickness / 2
        ys, zs = shape.fin_span_pitch / 2, shape.fin_span_yaw / 2
        root = r * 0.98  # just inside the surface so no gap shows at the root
        fins = [
            _box(te, le, root, ys, -t, t),
            _box(te, le, -ys, -root, -t, t),
            _box(te, le, -t, t, root, zs),
            _box(te, le, -t, t, -zs, -root),
        ]
        # Points on the axis at the fins' mid-chord: the depth the fins are sorted against.
        axis = np.array([[(te + le) / 2, 0.0, 0.0]])
        parts = [body, base, *fins, axis]
        self.points = np.concatenate(parts)
        bounds = np.cumsum([0] + [len(p) for p in parts])
        self.body = slice(bounds[0], bounds[1])
        self.base = slice(bounds[1], bounds[2])
        self.fins = [slice(bounds[2 + k], bounds[3 + k]) for k in range(4)]
        self.axis = bounds[6]
        self.base_centre = np.array([shape.base_x, 0.0, 0.0])
