"""Known motions and realistic mirror-view footage of them."""

from synth._board import calibration_poses, render_board
from synth._calibration_footage import board_views, write_calibration_footage
from synth._defaults import EFFECT_DEFAULTS, TABLE1_EXPERIMENTAL, TABLE1_SIMULATION
from synth._defects import Defects, defects_preset
from synth._errors import InputError
from synth._motion import Motion, motion_from_arrays
from synth._motion_file import load_motion
from synth._output import RenderSummary, iter_frames, render, resolve_rig
from synth._render import Renderer, check_appearance
from synth._rigfile import SynthRig, load_synth_rig, seed_rig, seed_rig_toml
from synth._scenarios import scenario, scenario_names
from synth._scene import Appearance, ModelShape, default_shape
from synth._simulate import simulate

__all__ = [
    "EFFECT_DEFAULTS",
    "TABLE1_EXPERIMENTAL",
    "TABLE1_SIMULATION",
    "Appearance",
    "Defects",
    "InputError",
    "ModelShape",
    "Motion",
    "RenderSummary",
    "Renderer",
    "SynthRig",
    "board_views",
    "calibration_poses",
    "check_appearance",
    "default_shape",
    "defects_preset",
    "iter_frames",
    "load_motion",
    "load_synth_rig",
    "motion_from_arrays",
    "render",
    "render_board",
    "resolve_rig",
    "scenario",
    "scenario_names",
    "seed_rig",
    "seed_rig_toml",
    "simulate",
    "write_calibration_footage",
]
