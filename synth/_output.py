"""Footage to a folder: frames/, truth.csv, rig.toml and meta.json, streamed.

The camera exposes one *slot* per motion sample (mid-exposure at the sample time), and
frames/ holds one file per slot named by the slot number, as a high-speed camera numbers its
frames: a dropped slot has no file (a gap in the numbering, hence in time), and a duplicated
slot's file repeats the previous slot's picture (the recorder showed a frame twice).
truth.csv has one row per slot, with the file that shows it (empty when dropped), so its
times are the true ones and strictly increasing. (Film digitised without frame numbers, in
which a loss or a repeat shifts every later frame, is not what synth writes.)
"""

import concurrent.futures
import json
import math
import platform
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from synth._defects import PRESET_NAMES, Defects, defects_preset
from synth._errors import InputError
from synth._render import Renderer, jitter_matrix
from synth._rigfile import SynthRig, load_synth_rig, seed_rig
from synth._scene import Appearance

FORMATS = ("png", "tiff")
TRUTH_COLUMNS = (
    "frame",
    "t_s",
    "alpha_rad",
    "beta_rad",
    "alpha_dot_rad_s",
    "beta_dot_rad_s",
    "dropped",
    "duplicated",
    "jitter_dx_px",
    "jitter_dy_px",
    "jitter_rotation_rad",
    "gain",
    "sub_exposures",
)
_PENDING_WRITES = 4  # frames encoded concurrently at most (bounded memory)


@dataclass(frozen=True)
class RenderSummary:
    """What :func:`render` wrote.

    Attributes
    ----------
    out : pathlib.Path
        The output folder.
    n_slots, n_files : int
        Camera slots (truth rows) and frame files written.
    dropped, duplicated : int
        Slots with no file, slots whose file repeats the previous picture.
    """

    out: Path
    n_slots: int
    n_files: int
    dropped: int
    duplicated: int


def resolve_rig(rig):
    """A :class:`SynthRig` from None (seed rig), a path, a parsed dict or a SynthRig."""
    if rig is None:
        return seed_rig()
    if isinstance(rig, SynthRig):
        return rig
    return load_synth_rig(rig)


def resolve_defects(defects):
    """A :class:`Defects` from a preset name, a dict of magnitudes, or a Defects."""
    if defects is None:
        return Defects()
    if isinstance(defects, Defects):
        return defects
    if isinstance(defects, str):
        return defects_preset(defects)
    if isinstance(defects, dict):
        return Defects().replace(**defects)
    raise InputError(f"defects: expected a preset name, a dict or Defects, got {defects!r}")


def frame_name(index, n_files, image_format):
    """File name of frame ``index`` (zero-padded to at least 6 digits)."""
    digits = max(6, len(str(max(n_files - 1, 0))))
    ext = "png" if image_format == "png" else "tif"
    return f"frame_{index:0{digits}d}.{ext}"


def _exposure_times(t, exposure, n):
    if n == 1:
        return np.array([t])
    return t + exposure * ((np.arange(n) + 0.5) / n - 0.5)


def check_in_frame(motion, renderer, exposure):
    """Raise InputError if a mark (with its surround) would leave the frame.

    Checked at every sample and at the ends of its exposure, with a margin of three
    standard deviations of the registration jitter.
    """
    g = renderer.geometry
    cam = g.camera
    d = renderer.defects
    times = [motion.t]
    if exposure:
        times += [motion.t - exposure / 2, motion.t + exposure / 2]
    jitter = 3 * d.jitter_shift + 3 * d.jitter_rotation * math.hypot(cam.width, cam.height) / 2
    radius = np.array([m.radius for m in g.model_marks])
    for tt in times:
        states = motion.states if tt is motion.t else motion.evaluate(tt)
        pts = g.mark_positions_T(states[:, 0], states[:, 2])  # (N, M, 3)
        depth = pts @ cam.rotation[2] + cam.tvec[2]
        if np.any(depth <= 0):
            i = int(np.flatnonzero(np.any(depth <= 0, axis=1))[0])
            raise InputError(
                f"{motion.source}: at t = {motion.t[i]:.6g} s a mark is behind the camera; "
                "check the angles (radians?) and the rig"
            )
        px = cam.project(pts.reshape(-1, 3)).reshape(pts.shape[:2] + (2,))
        reach = cam.focal_length * radius / depth * renderer.margin_px() + jitter + 1
        bad = (
            (px[..., 0] - reach < 0)
            | (px[..., 0] + reach > cam.width - 1)
            | (px[..., 1] - reach < 0)
            | (px[..., 1] + reach > cam.height - 1)
        )
        if np.any(bad):
            i, m = (int(v[0]) for v in np.nonzero(bad))
            raise InputError(
                f"{motion.source}: at t = {motion.t[i]:.6g} s (sample {i}, alpha = "
                f"{math.degrees(motion.states[i, 0]):.2f} deg, beta = "
                f"{math.degrees(motion.states[i, 2]):.2f} deg) mark {g.model_marks[m].name!r} "
                f"would be at ({px[i, m, 0]:.1f}, {px[i, m, 1]:.1f}) px, outside the "
                f"{cam.width} x {cam.height} frame; reduce the angles or change the rig"
            )


def _write_image(path, image, image_format):
    if image_format == "png":
        # Fast deflate with run-length matching: grain makes frames incompressible by long
        # matches anyway; this is ~1.5x faster than level 1 and smaller.
        params = [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_STRATEGY]
        ok, buf = cv2.imencode(".png", image, [*params, cv2.IMWRITE_PNG_STRATEGY_RLE])
        if not ok:
            raise OSError(f"{path}: PNG encoding failed")
        path.write_bytes(buf.tobytes())
    else:
        import tifffile

        tifffile.imwrite(path, image, compression=None, photometric="minisblack")


def _fmt(value):
    if value is None:
        return ""
    if isinstance(value, int | np.integer):
        return str(int(value))
    return repr(float(value))


def iter_frames(motion, renderer, seed):
    """Render a motion slot by slot.

    Parameters
    ----------
    motion : Motion
    renderer : Renderer
    seed : int or numpy.random.Generator
        All random draws (defects) come from this one generator.

    Yields
    ------
    image : ndarray (height, width) of uint8/uint16, or None for a dropped slot
        A duplicated slot yields the previous slot's image.
    row : dict
        The truth row of the slot (``frame`` filled in by the writer).
    copies : int
        How many files the slot has: 0 when dropped, else 1.
    """
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    d = renderer.defects
    cam = renderer.geometry.camera
    previous = None
    for i, t in enumerate(motion.t):
        state = motion.states[i]
        dropped = bool(d.dropped and rng.random() < d.dropped)
        duplicated = bool(d.duplicated and rng.random() < d.duplicated) and not dropped
        duplicated = duplicated and previous is not None
        row = {
            "t_s": float(t),
            "alpha_rad": state[0],
            "beta_rad": state[2],
            "alpha_dot_rad_s": state[1],
            "beta_dot_rad_s": state[3],
            "dropped": int(dropped),
            "duplicated": int(duplicated),
        }
        if motion.dynamic_states is not None:
            row["alpha_dynamic_rad"] = motion.dynamic_states[i, 0]
            row["beta_dynamic_rad"] = motion.dynamic_states[i, 2]
        if dropped or duplicated:
            row.update(jitter_dx_px=None, jitter_dy_px=None, jitter_rotation_rad=None)
            row.update(gain=None, sub_exposures=None)
            yield (None, row, 0) if dropped else (previous, row, 1)
            continue
        if d.exposure:
            ends = motion.evaluate([t - d.exposure / 2, t + d.exposure / 2])
            n = renderer.sub_exposures(ends[0, 0], ends[0, 2], ends[1, 0], ends[1, 2])
        else:
            n = 1
        if n == 1:
            alphas, betas = np.array([state[0]]), np.array([state[2]])
        else:
            sub = motion.evaluate(_exposure_times(t, d.exposure, n))
            alphas, betas = sub[:, 0], sub[:, 2]
        dx, dy, rot = renderer.draw_jitter(rng)
        affine = jitter_matrix(cam.width, cam.height, dx, dy, rot) if (dx or dy or rot) else None
        frame = renderer.render(alphas, betas, affine)
        image, gain = renderer.degrade(frame, rng)
        row.update(jitter_dx_px=dx, jitter_dy_px=dy, jitter_rotation_rad=rot)
        row.update(gain=gain, sub_exposures=n)
        previous = image
        yield image, row, 1


def _truth_csv(rows, header_lines):
    columns = list(TRUTH_COLUMNS)
    if rows and "alpha_dynamic_rad" in rows[0]:
        columns += ["alpha_dynamic_rad", "beta_dynamic_rad"]
    lines = [f"# {h}" for h in header_lines]
    lines.append(",".join(columns))
    for row in rows:
        lines.append(",".join(_fmt(row.get(c)) for c in columns))
    return "\n".join(lines) + "\n"


def render(
    motion,
    out,
    *,
    rig=None,
    defects="default",
    seed=0,
    image_format="png",
    bit_depth=8,
    appearance=None,
    force=False,
    progress=None,
    extra_meta=None,
):
    """Render a motion to a footage folder.

    Parameters
    ----------
    motion : Motion
        From :func:`synth.simulate`, :func:`synth.scenario` or :func:`synth.load_motion`.
    out : path-like
        Output folder; it must not exist unless ``force``. Nothing is left behind on failure.
    rig : path-like, dict or SynthRig, optional
        The rig (default: the seed rig of docs/contracts.md).
    defects : {"none", "default", "heavy"}, dict or Defects
        Film defects (a preset name, or magnitudes).
    seed : int
        Seed of the one random generator behind every defect.
    image_format : {"png", "tiff"}
        PNG (lossless) or uncompressed TIFF frames.
    bit_depth : {8, 16}
    appearance : Appearance, optional
    force : bool
        Replace an existing ``out``.
    progress : callable, optional
        Called with the number of slots done after each slot.
    extra_meta : dict, optional
        Merged into meta.json (e.g. the command line).

    Returns
    -------
    RenderSummary

    Raises
    ------
    InputError
        Bad settings, or angles that would take a mark out of the frame (before anything
        is written).
    """
    from stabfit_common import atomic_directory, check_writable

    if image_format not in FORMATS:
        raise InputError(f"format: expected one of {list(FORMATS)}, got {image_format!r}")
    if bit_depth not in (8, 16):
        raise InputError(f"bit depth: expected 8 or 16, got {bit_depth!r}")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise InputError(f"seed: expected a non-negative integer, got {seed!r}")
    synth_rig = resolve_rig(rig)
    d = resolve_defects(defects)
    preset = next((name for name in PRESET_NAMES if defects_preset(name) == d), None)
    rate = motion.frame_rate
    if d.exposure and len(motion.t) > 1 and d.exposure > float(np.min(np.diff(motion.t))):
        raise InputError(
            f"defect 'exposure': {d.exposure} s is longer than the frame interval "
            f"{float(np.min(np.diff(motion.t))):.6g} s"
        )
    appearance = appearance if appearance is not None else Appearance()
    geometry = synth_rig.geometry
    if math.isfinite(rate):
        geometry = geometry.replace(camera=geometry.camera.replace(frame_rate=float(rate)))
    renderer = Renderer(geometry, synth_rig.shape, appearance, d, bit_depth)
    check_in_frame(motion, renderer, d.exposure)
    out = Path(out)
    check_writable(out, force)
    rig_out = SynthRig(
        synth_rig.physics, synth_rig.physics_tables, geometry, synth_rig.shape, synth_rig.source
    )
    rows = []
    n_files = 0
    n_slots = len(motion.t)
    with atomic_directory(out, force) as tmp:
        frames = tmp / "frames"
        frames.mkdir()
        with concurrent.futures.ThreadPoolExecutor(max_workers=1) as pool:
            pending = []
            for k, (image, row, copies) in enumerate(iter_frames(motion, renderer, seed)):
                row["frame"] = k if copies else None
                if copies:
                    path = frames / frame_name(k, n_slots, image_format)
                    pending.append(pool.submit(_write_image, path, image, image_format))
                    n_files += 1
                while len(pending) > _PENDING_WRITES:
                    pending.pop(0).result()
                rows.append(row)
                if progress is not None:
                    progress(k + 1)
            for f in pending:
                f.result()
        header = [
            f"stabfit synth truth: {motion.source}, seed {seed}, defects "
            f"{preset or 'custom'}; one row per camera slot",
            "frame: the slot's file number (empty when dropped); angles at mid-exposure",
        ]
        (tmp / "truth.csv").write_text(_truth_csv(rows, header), encoding="utf-8")
        (tmp / "rig.toml").write_text(
            rig_out.to_toml(header=(f"Rig used by stabfit synth for {motion.source}.",)),
            encoding="utf-8",
        )
        dropped = sum(r["dropped"] for r in rows)
        duplicated = sum(r["duplicated"] for r in rows)
        meta = {
            "schema": "stabfit.synth/1",
            "seed": int(seed),
            "motion": {"source": motion.source, **motion.settings},
            "rig": {"source": synth_rig.source, "file": "rig.toml"},
            "defects": {"preset": preset, **d.to_dict()},
            "defect_units": Defects.describe(),
            "appearance": asdict(appearance),
            "render": {
                "format": image_format,
                "bit_depth": bit_depth,
                "width": geometry.camera.width,
                "height": geometry.camera.height,
                "frame_rate": geometry.camera.frame_rate,
                "sub_exposure_step_px": 0.5,
                "spot_sigma_px": math.sqrt(appearance.psf_sigma**2 + 1 / 12),
                "pixel_convention": "(x, y) = (column, row), origin at the top-left pixel centre",
            },
            "counts": {
                "slots": n_slots,
                "files": n_files,
                "dropped": dropped,
                "duplicated": duplicated,
            },
            "software": {
                "python": platform.python_version(),
                "numpy": np.__version__,
                "opencv": cv2.__version__,
            },
        }
        if extra_meta:
            meta.update(extra_meta)
        (tmp / "meta.json").write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")
    return RenderSummary(out, n_slots, n_files, dropped, duplicated)
