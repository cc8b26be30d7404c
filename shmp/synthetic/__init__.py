"""The embedded default dataset: synthetic RGB-D tool frames in the UMD layout.

``generate(preset, out, seed)`` writes a dataset that the UMD reader reads
unchanged; ``sample_frame(tool, seed, size)`` renders one labelled frame in
memory. See ``docs/synthetic_calibration.md`` for how the sensor model was
matched to the real Primesense samples.

Modules, bottom up: :mod:`~.mesh` (triangle meshes), :mod:`~.support` (cloth and towel
supports with folds), :mod:`~.catalog` (tool
names, part roles, materials), :mod:`~.builders` (the shapes of the 17
categories), :mod:`~.tools` (:func:`build_tool`), :mod:`~.render` and its
numba :mod:`~._kernels` (z-buffer, shading), :mod:`~.sensor` (Primesense,
time-of-flight and another lab's depth models, failing by material), :mod:`~.randomize` (domain randomisation: appearance, lights,
pose and sensor per frame), :mod:`~.scenes` (turntable and clutter),
:mod:`~.generator` (presets, :func:`generate`); on top, consumers of a written dataset:
:mod:`~.calibration` (depth statistics against the real samples) and
:mod:`~.sheets` (QA contact sheets).
"""

from shmp.synthetic.generator import (
    GENERATOR_VERSION,
    PRESETS,
    DataOptions,
    Preset,
    data_options,
    frame_sensor,
    generate,
    intrinsics_for,
    plan,
    render_clutter_frame,
    render_tool_frame,
    sample_frame,
)
from shmp.synthetic.randomize import RANDOMIZATION_LEVELS, Randomization
from shmp.synthetic.sensor import SENSORS, SensorModel
from shmp.synthetic.tools import build_tool, tool_names

__all__ = [
    "GENERATOR_VERSION",
    "PRESETS",
    "Preset",
    "generate",
    "plan",
    "sample_frame",
    "render_tool_frame",
    "render_clutter_frame",
    "intrinsics_for",
    "frame_sensor",
    "Randomization",
    "RANDOMIZATION_LEVELS",
    "SensorModel",
    "SENSORS",
    "DataOptions",
    "data_options",
    "build_tool",
    "tool_names",
]
