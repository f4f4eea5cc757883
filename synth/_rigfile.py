"""The rig synth renders with: physics (fitting), geometry (tracking) and the model's shape.

The seed rig is generated from code (``seed_rig_toml()``), not shipped as a data file: its
physics is the seed rig of docs/contracts.md, its geometry ``tracking.default_geometry()``
and its shape ``synth._scene.default_shape()``.
"""

import tomllib
from dataclasses import dataclass
from pathlib import Path

from stabfit_common import toml_document, toml_table
from synth._errors import InputError
from synth._scene import ModelShape, default_shape, shape_from_table
from tracking import default_geometry, geometry_to_toml, load_geometry

SEED_PHYSICS = {
    "units": {"system": "imperial", "polynomial_angle": "rad"},
    "flow": {"speed": 50.0, "density": 0.002377},
    "model": {"reference_length": 1.0 / 12.0, "Iy": 5.1e-4, "Iz": 4.5e-4},
}

#: The comment after each physics key, by table, in the order the tables are written.
_PHYSICS_COMMENTS = {
    "units": {
        "system": '"imperial" (ft, slug, s, lbf) or "si" (m, kg, s, N)',
        "polynomial_angle": 'unit of delta in the *2 coefficients: "rad" or "deg"',
    },
    "flow": {
        "speed": "u [ft/s | m/s]",
        "density": "rho [slug/ft^3 | kg/m^3]; Q = rho u^2 / 2 unless dynamic_pressure",
        "dynamic_pressure": "Q [lbf/ft^2 | Pa]",
    },
    "model": {
        "reference_length": "d, body diameter [ft | m]",
        "reference_area": "S [ft^2 | m^2]; defaults to pi d^2 / 4",
        "Iy": "pitch moment of inertia [slug ft^2 | kg m^2]",
        "Iz": "yaw moment of inertia [slug ft^2 | kg m^2]",
    },
}


@dataclass(frozen=True, eq=False)
class SynthRig:
    """Everything needed to simulate and render.

    Attributes
    ----------
    physics : fitting.Rig
        Flow and model constants.
    physics_tables : dict
        The ``[units]``, ``[flow]`` and ``[model]`` tables as read (written back verbatim).
    geometry : tracking RigGeometry
        Camera, gimbal, marks, fiducials.
    shape : ModelShape
        The rendered model.
    source : str
        Path of the rig file, or "seed rig".
    """

    physics: object
    physics_tables: dict
    geometry: object
    shape: ModelShape
    source: str

    def to_toml(self, header=()):
        """The complete, commented rig.toml text of this rig.

        Parameters
        ----------
        header : sequence of str
            Comment lines at the top (without the ``#``).

        Returns
        -------
        str
            The physics tables, the geometry (:func:`tracking.geometry_to_toml`) and the
            ``[shape]`` table, each written by stabfit_common's TOML writer.
        """
        physics = toml_document(
            [
                (table, toml_table(self.physics_tables.get(table, {}), notes))
                for table, notes in _PHYSICS_COMMENTS.items()
            ],
            header=[
                *header,
                "rig.toml: physics (docs/contracts.md), geometry and shape (docs/rig.md).",
            ],
        )
        parts = (physics, geometry_to_toml(self.geometry), self.shape.to_toml())
        return "\n".join(part.rstrip("\n") + "\n" for part in parts)


def _physics(data, label):
    import fitting

    try:
        rig = fitting.rig_from_dict(data, source=label)
    except fitting.InputError as exc:
        raise InputError(str(exc)) from None
    tables = {t: dict(data.get(t, {})) for t in ("units", "flow", "model")}
    return rig, tables


def seed_rig():
    """The seed rig of docs/contracts.md with the default geometry and model shape."""
    rig, tables = _physics(SEED_PHYSICS, "seed rig")
    return SynthRig(
        rig, tables, default_geometry(), default_shape(rig.reference_length), "seed rig"
    )


def seed_rig_toml():
    """The seed rig as a complete, commented rig.toml text."""
    return seed_rig().to_toml(header=("The stabfit seed rig (an assumption, docs/contracts.md).",))


def load_synth_rig(source):
    """Read a rig.toml for synth: physics, geometry and the optional ``[shape]`` table.

    Parameters
    ----------
    source : path-like or dict
        The file, or its parsed tables.

    Returns
    -------
    SynthRig
        Without a ``[shape]`` table the default model scaled to ``[model].reference_length``
        is used (and written out with the footage).
    """
    import tracking

    if isinstance(source, dict):
        data, label = source, "rig"
    else:
        path = Path(source)
        label = str(path)
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise InputError(f"{path}: rig file not found") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise InputError(f"{path}: cannot read the rig file ({exc})") from None
        except tomllib.TOMLDecodeError as exc:
            raise InputError(f"{path}: not valid TOML ({exc})") from None
    rig, tables = _physics(data, label)
    try:
        geometry = load_geometry(data)
    except tracking.InputError as exc:
        raise InputError(str(exc).replace("rig:", f"{label}:", 1)) from None
    if "shape" in data:
        shape = shape_from_table(data["shape"], rig.reference_length, label)
    else:
        shape = default_shape(rig.reference_length)
    return SynthRig(rig, tables, geometry, shape, label)
