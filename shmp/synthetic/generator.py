"""Write a synthetic dataset in the UMD layout: presets, frame plan, parallel generation.

Beside the UMD-like tool data, the generator writes the synthetic stand-in
for the extended dataset of thesis chapter 4 (section 4.4.1) when asked
(:class:`DataOptions`, ``shmp generate --extended``): per-pixel material
labels (``<stem>_material.png``), non-tool objects that afford nothing, alone
on the turntable and beside tools, and the material-aware depth noise; and
either sensor of :data:`~shmp.synthetic.sensor.SENSORS` (``--sensor kinect``
or the close-range ``tof``). Capture conditions beyond UMD's
(``DataOptions.support``, ``distance_scale``, ``depth_offset`` and the
``other`` sensor): a folded cloth or towel instead of the board, the camera
nearer, depth not registered to colour, ripple noise and thin parts missing
from the depth. Without them the output is byte for byte that of generator
version 2.1.

The QA sheets (:mod:`~shmp.synthetic.qa.sheets`) are consumers of a
generated dataset, written by ``shmp generate`` after :func:`generate`.
"""

from __future__ import annotations

import json
import operator
import os
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from joblib import Parallel, delayed
from tqdm.auto import tqdm

from shmp.core.errors import ConfigError, DataError
from shmp.core.files import read_json
from shmp.core.runtime import limit_process_threads
from shmp.io.frame import Frame, FrameId, Intrinsics, category_of
from shmp.io.splits import load_split, meta_path
from shmp.io.umd import atomic_write_bytes, write_frame
from shmp.synthetic.randomize import (
    RANDOMIZATION_LEVELS,
    Randomization,
    randomize_scene,
    randomize_sensor,
    resolve_randomization,
)
from shmp.synthetic.ranges import PartRanges, resolve_part_ranges
from shmp.synthetic.render import rasterize_scene, render_scene
from shmp.synthetic.scenes import (
    N_CLUTTER_SCENES,
    clutter_scene,
    scene_index,
    scene_name,
    turntable_companions,
    turntable_scene,
)
from shmp.synthetic.seeding import rng_for
from shmp.synthetic.sensor import SENSORS, SensorModel, sensor_model
from shmp.synthetic.support import SUPPORTS
from shmp.synthetic.tools import build_tool, categories, object_names, tool_names

__all__ = ["GENERATOR_VERSION", "Preset", "PRESETS", "generate", "sample_frame", "render_tool_frame",
           "render_clutter_frame", "frame_sensor", "plan", "intrinsics_for", "frame_number", "META_FILES",
           "GENERATOR_NAME", "OWN_ENTRIES", "check_output_folder",
           "RANDOMIZATION_LEVELS", "DEFAULT_RANDOMIZATION", "DataOptions", "CLOSE_RANGE_SCALE", "data_options",
           "default_distance_scale"]

#: Bumped whenever the bytes a seed produces change; the manifest's ``generator_version``.
GENERATOR_VERSION = "2.2.0"
#: The randomisation level of the presets and of the in-memory renderers.
DEFAULT_RANDOMIZATION = "default"
META_FILES = ("category_split.txt", "novel_split.txt", "category_10_fold.txt", "tool_categories.txt",
              "tool_type.txt")
JPEG_QUALITY = 90
#: ``generator`` field of the manifest that :func:`generate` writes.
GENERATOR_NAME = "shmp.synthetic"
#: What :func:`generate` writes at the top of its folder (besides dot files); anything else stops it.
OWN_ENTRIES = frozenset({"tools", "clutter", "manifest.json", "intrinsics.json", "contact_sheet.png",
                         "comparison.png", *META_FILES})


#: Camera distance factor of the close-range (``tof``) sensor: the turntable's
#: 0.58 to 1.0 m become 0.35 to 0.6 m, inside its 0.3 to 1.2 m range.
CLOSE_RANGE_SCALE = 0.6


@dataclass(frozen=True)
class DataOptions:
    """What a dataset holds beyond the UMD-like tool frames (thesis chapter 4, section 4.4.1).

    Attributes
    ----------
    materials : bool
        Write ``<stem>_material.png`` (material ids,
        :data:`shmp.core.labels.MATERIAL_NAMES`) beside the label files.
    objects : bool
        Add the non-tool objects (:func:`~shmp.synthetic.catalog.object_names`:
        one of each kind in the tiny preset, three in the others) on the
        turntable alone (``tools/<object>/``, affordance 0 everywhere), one
        beside half of the tools on the board
        (:func:`~shmp.synthetic.scenes.turntable_companions`) and 2 or 3
        among the tools of each clutter scene.
    sensor : str
        A name of :data:`~shmp.synthetic.sensor.SENSORS`: ``kinect`` (the
        UMD captures' structured light) or ``tof`` (close-range time of
        flight: 0.3 to 1.2 m, the camera at :data:`CLOSE_RANGE_SCALE` of its
        distance).
    material_noise : float
        Strength of the material-driven depth noise
        (``SensorModel.material_noise``) on the Kinect sensor: 0 off (as in
        version 2.1), 1 the gains of
        :data:`~shmp.synthetic.sensor.MATERIAL_DEPTH`. The ``tof`` sensor
        has it on whatever this says.
    support : {"board", "cloth"}
        What the tools lie on: the UMD captures' blue board (clutter: the
        bare table) or a folded cloth or towel
        (:func:`~shmp.synthetic.scenes.session_cloth`; over a box or on the
        table).
    distance_scale : float
        Factor on the camera's distance (0: the sensor's own,
        :func:`default_distance_scale`: :data:`CLOSE_RANGE_SCALE` for the
        close-range ``tof`` and ``other``, 1 for ``kinect``). The Kinect-like
        sensor's range starts at 0.45 m, so below about 0.75 it loses the
        near part of the scene; ``other`` is the Kinect-like model that
        senses from 0.2 m.
    depth_offset : float
        Position (m) of the depth camera along the colour camera's x axis:
        the depth is rendered from there and not registered to the colour
        (``SensorModel.depth_offset``; 0.025 is the Kinect's colour to
        infrared baseline). 0: registered.
    """

    materials: bool = False
    objects: bool = False
    sensor: str = "kinect"
    material_noise: float = 0.0
    support: str = "board"
    distance_scale: float = 0.0
    depth_offset: float = 0.0

    @property
    def default(self) -> bool:
        """Whether these are the options of version 2.1 (UMD-like data only)."""
        return self == DataOptions()

    def sensor_model(self) -> SensorModel:
        """The base sensor of every frame."""
        base = sensor_model(self.sensor)
        if base.kind == "kinect" and self.material_noise != base.material_noise:
            base = replace(base, material_noise=float(self.material_noise))
        if self.depth_offset:
            base = replace(base, depth_offset=(float(self.depth_offset), 0.0, 0.0))
        return base

    def camera_scale(self) -> float:
        """The factor on the camera's distance of every frame (``distance_scale`` or the sensor's own)."""
        return float(self.distance_scale) if self.distance_scale else default_distance_scale(self.sensor_model())

    def manifest(self) -> dict:
        """The manifest's ``data_options``: every field of version 2.2.0, and the later ones where not default."""
        d = asdict(self)
        return {k: v for k, v in d.items() if k not in _LATER_FIELDS or v != _LATER_FIELDS[k]}


#: Fields of :class:`DataOptions` added after version 2.2.0 and their defaults:
#: the manifest names them only when set, so earlier options keep their bytes.
_LATER_FIELDS = {"support": "board", "distance_scale": 0.0, "depth_offset": 0.0}


def default_distance_scale(sensor: SensorModel) -> float:
    """:data:`CLOSE_RANGE_SCALE` for a close-range sensor (``tof``, or one sensing from 0.3 m or nearer), else 1."""
    return CLOSE_RANGE_SCALE if sensor.kind == "tof" or sensor.z_min <= 0.3 else 1.0


def data_options(extended: bool = False, materials=None, objects=None, sensor: str = "kinect",
                 support: str = "board", distance_scale: float = 0.0, depth_offset: float = 0.0) -> DataOptions:
    """The :class:`DataOptions` of ``shmp generate``'s flags.

    ``extended`` turns on materials, objects and the material noise; an
    explicit ``materials`` or ``objects`` overrides it. ``support``,
    ``distance_scale`` and ``depth_offset`` as in :class:`DataOptions`.

    Raises
    ------
    ConfigError
        For an unknown sensor or support name, a negative distance scale or
        a depth offset beyond 0.2 m.
    """
    if sensor not in SENSORS:
        raise ConfigError(f"unknown sensor {sensor!r}; choose one of {', '.join(SENSORS)}")
    if support not in SUPPORTS:
        raise ConfigError(f"unknown support {support!r}; choose one of {', '.join(SUPPORTS)}")
    if not (distance_scale == 0 or 0.2 <= distance_scale <= 3.0):
        raise ConfigError(f"distance scale must be 0 (the sensor's own) or 0.2 to 3, got {distance_scale}")
    if abs(depth_offset) > 0.2:
        raise ConfigError(f"depth offset must be within 0.2 m, got {depth_offset}")
    return DataOptions(materials=bool(extended if materials is None else materials),
                       objects=bool(extended if objects is None else objects), sensor=sensor,
                       material_noise=1.0 if extended else 0.0, support=support,
                       distance_scale=float(distance_scale), depth_offset=float(depth_offset))


@dataclass(frozen=True)
class Preset:
    """Size of a synthetic dataset.

    Attributes
    ----------
    name : str
    size : (width, height)
        Image size; intrinsics are the Primesense ones scaled by ``width / 640``.
    views_per_tool : int
        Turntable views of each tool.
    tools : tuple of str or None
        Tool names to render (None: all 105).
    clutter_frames : int
        Frames of each of the three clutter scenes (0: no clutter).
    n_scenes : int
    randomize : str or Randomization
        Domain randomisation: a level of :data:`RANDOMIZATION_LEVELS`
        (``none``, ``default``, ``strong``) or a
        :class:`~shmp.synthetic.randomize.Randomization`.
    part_ranges : PartRanges or None
        Ranges of part dimensions that replace the catalogue's
        (:mod:`~shmp.synthetic.ranges`; e.g. computed from labelled real
        frames by :func:`shmp.synthetic.qa.parts.part_ranges_from_frames`);
        None: the catalogue's own (every shipped preset).
    """

    name: str
    size: tuple
    views_per_tool: int
    tools: tuple | None
    clutter_frames: int
    n_scenes: int = N_CLUTTER_SCENES
    randomize: str | Randomization = DEFAULT_RANDOMIZATION
    part_ranges: PartRanges | None = None


def _tiny_tools() -> tuple:
    """One training and one test tool of every category (the shipped ``category_split.txt``)."""
    split = load_split("category_split")
    out = []
    for cat in categories():
        pool = [t for t in tool_names() if category_of(t) == cat]
        for side in (split.train, split.test):
            out.append(next(t for t in pool if t in side))
    return tuple(out)


PRESETS: dict[str, Preset] = {
    "tiny": Preset("tiny", (160, 120), 2, _tiny_tools(), 2, 1),
    "demo": Preset("demo", (640, 480), 3, None, 4, N_CLUTTER_SCENES),
    "thesis": Preset("thesis", (640, 480), 300, None, 150, N_CLUTTER_SCENES),
}


def frame_number(view: int) -> int:
    """Frame number of the 0-based view: 1, 4, 7, ... (``frame % 3 == 1`` as the labelled real frames)."""
    return 1 + 3 * int(view)


def intrinsics_for(size) -> Intrinsics:
    """Primesense intrinsics for an image of ``size = (width, height)``.

    640x480 gives :meth:`Intrinsics.primesense`; other sizes scale it by
    ``width / 640`` (pixel centres kept), with the principal point at the
    image centre when the aspect ratio is not 4:3.
    """
    W, H = int(size[0]), int(size[1])
    if W < 8 or H < 8:
        raise ConfigError(f"image size must be at least 8x8, got {W}x{H}")
    base = Intrinsics.primesense()
    if (W, H) == (640, 480):
        return base
    s = W / 640.0
    k = base.scaled(s)
    if abs(H - 480 * s) > 1e-9:
        return Intrinsics(k.fx, k.fy, (W - 1) / 2.0, (H - 1) / 2.0)
    return k


def plan(preset, objects: bool = False) -> list[tuple]:
    """The frames a preset writes, without rendering them.

    Parameters
    ----------
    preset : str or Preset
    objects : bool
        Add the non-tool objects (:attr:`DataOptions.objects`), after the tools.

    Returns
    -------
    list of (kind, name, category, frames)
        ``kind`` is ``"tool"``, ``"object"`` or ``"clutter"``; ``frames`` the frame numbers.
    """
    p = _preset(preset)
    tools = p.tools if p.tools is not None else tool_names()
    frames = [frame_number(i) for i in range(p.views_per_tool)]
    out = [("tool", t, category_of(t), frames) for t in tools]
    if objects:
        objs = object_names(1) if p.name == "tiny" else object_names()
        out += [("object", o, category_of(o), frames) for o in objs]
    if p.clutter_frames:
        cf = [frame_number(i) for i in range(p.clutter_frames)]
        out += [("clutter", scene_name(k), "clutter", cf) for k in range(p.n_scenes)]
    return out


def _preset(preset) -> Preset:
    if isinstance(preset, Preset):
        return preset
    if preset not in PRESETS:
        raise ConfigError(f"unknown preset {preset!r}; choose one of {', '.join(PRESETS)}")
    return PRESETS[preset]


def frame_sensor(name: str, frame: int, seed: int = 0, randomize=DEFAULT_RANDOMIZATION,
                 sensor: SensorModel = SensorModel()) -> SensorModel:
    """The sensor of one frame: ``sensor`` itself, or drawn around it by an active randomisation.

    Parameters
    ----------
    name : str
        Tool or clutter scene name.
    frame : int
        Frame number (``1 + 3 view``).
    seed : int
    randomize : str or Randomization
        A level of :data:`RANDOMIZATION_LEVELS` or a Randomization.
    sensor : SensorModel
        The base model.

    Returns
    -------
    SensorModel
        Its ``jpeg_quality`` is the quality the frame is written with.
    """
    rz = resolve_randomization(randomize)
    return randomize_sensor(sensor, rng_for(seed, "dr-sensor", name, frame), rz)


def render_tool_frame(tool: str, view: int = 0, n_views: int = 300, seed: int = 0, size=(640, 480),
                      sensor: SensorModel | str = SensorModel(), randomize=DEFAULT_RANDOMIZATION,
                      companions: bool = False, part_ranges: PartRanges | None = None, support: str = "board",
                      distance_scale: float | None = None, return_parts: bool = False):
    """Render view ``view`` (0-based) of ``n_views`` turntable views of ``tool`` in memory.

    The frame number in its id is ``1 + 3 view``. ``tool`` may also be a
    non-tool object (``"apple_01"``). ``randomize`` is a level of
    :data:`RANDOMIZATION_LEVELS` or a Randomization (``none``: fixed
    scenes, no randomisation). ``sensor`` is a SensorModel or a name of
    :data:`~shmp.synthetic.sensor.SENSORS`; a close-range one (``tof``,
    ``other``) brings the camera to :data:`CLOSE_RANGE_SCALE` of its
    distance unless ``distance_scale`` says otherwise
    (:func:`default_distance_scale`). ``support``: ``board`` or ``cloth``
    (:func:`~shmp.synthetic.scenes.turntable_scene`). ``companions``: lay the
    tool's non-tool objects (:func:`~shmp.synthetic.scenes.turntable_companions`)
    beside it. ``part_ranges`` sizes the tool
    (:func:`~shmp.synthetic.tools.build_tool`; None: the catalogue's ranges).
    The RGB is before JPEG compression (at :func:`frame_sensor`'s
    ``jpeg_quality`` when written); the frame's ``materials`` holds the
    material ids. ``return_parts``: return ``(frame, parts)``, ``parts`` the
    scene part id of each colour pixel (int32; the background parts
    :data:`~shmp.synthetic.render.SCENE_PARTS` first, the objects' after them,
    -1 where nothing is hit), e.g. to tell the board's sides and markers apart.
    """
    rz = resolve_randomization(randomize)
    sensor = sensor_model(sensor)
    model = build_tool(tool, seed, part_ranges)
    fn = frame_number(view)
    others = [build_tool(o, seed) for o in turntable_companions(tool, seed)] if companions else []
    scale = default_distance_scale(sensor) if distance_scale is None else float(distance_scale)
    scene = turntable_scene(model, view, n_views, seed, rz, others, scale, support)
    scene = randomize_scene(scene, rng_for(seed, "dr-scene", tool, fn), rz)
    fid = FrameId(tool, fn)
    frame = render_scene(scene, intrinsics_for(size), size, rng_for(seed, "sensor", tool, fn),
                         frame_sensor(tool, fn, seed, rz, sensor), fid)
    return (frame, rasterize_scene(scene, intrinsics_for(size), size)[2]) if return_parts else frame


def render_clutter_frame(scene: int, index: int = 0, n_frames: int = 150, seed: int = 0, size=(640, 480),
                         sensor: SensorModel | str = SensorModel(), randomize=DEFAULT_RANDOMIZATION,
                         objects: bool = False, part_ranges: PartRanges | None = None, support: str = "board",
                         distance_scale: float | None = None) -> Frame:
    """Render frame ``index`` of ``n_frames`` of clutter scene ``scene`` (0-based) in memory.

    ``randomize``, ``sensor``, ``part_ranges``, ``support``, ``distance_scale`` and the RGB as in
    :func:`render_tool_frame`; ``objects``: non-tool objects lie among the
    tools (:func:`~shmp.synthetic.scenes.clutter_objects`).
    """
    if not 0 <= scene < N_CLUTTER_SCENES:
        raise ConfigError(f"clutter scene must be 0..{N_CLUTTER_SCENES - 1}, got {scene}")
    rz = resolve_randomization(randomize)
    sensor = sensor_model(sensor)
    fn = frame_number(index)
    name = scene_name(scene)
    scale = default_distance_scale(sensor) if distance_scale is None else float(distance_scale)
    sc = clutter_scene(scene, index, n_frames, seed, rz, objects, scale, part_ranges, support)
    sc = randomize_scene(sc, rng_for(seed, "dr-scene", name, fn), rz)
    fid = FrameId(name, fn)
    return render_scene(sc, intrinsics_for(size), size, rng_for(seed, "sensor", name, fn),
                        frame_sensor(name, fn, seed, rz, sensor), fid)


def sample_frame(tool: str = "mug_03", seed: int = 0, size=(640, 480), view: int = 0,
                 randomize=DEFAULT_RANDOMIZATION) -> Frame:
    """One synthetic labelled RGB-D frame in memory (for tests and benchmarks).

    Parameters
    ----------
    tool : str
        A UMD tool name (``"mug_03"``) or a clutter scene (``"scene_01"``).
    seed : int
    size : (width, height)
    view : int
        0-based view index (turntable angle / camera position).
    randomize : str or Randomization
        Domain randomisation level (:data:`RANDOMIZATION_LEVELS`).

    Returns
    -------
    Frame
    """
    if category_of(tool) == "clutter":
        return render_clutter_frame(scene_index(tool), view, 150, seed, size, randomize=randomize)
    return render_tool_frame(tool, view, 300, seed, size, randomize=randomize)


def _write_unit(kind: str, name: str, frames, p: Preset, seed: int, out: Path, threads: int = 0,
                options: DataOptions = DataOptions()) -> int:
    """Render and write the frames of one tool, object or scene; ``threads``: the worker's thread limit (0: leave)."""
    limit_process_threads(threads)  # one thread per worker process: the processes already fill the cores
    folder = out / ("clutter" if kind == "clutter" else "tools") / name
    folder.mkdir(parents=True, exist_ok=True)
    rz = resolve_randomization(p.randomize)
    sensor = options.sensor_model()
    for i, fn in enumerate(frames):
        if kind == "clutter":
            fr = render_clutter_frame(scene_index(name), i, len(frames), seed, p.size, sensor, rz, options.objects,
                                      p.part_ranges, options.support, options.camera_scale())
        else:
            fr = render_tool_frame(name, i, len(frames), seed, p.size, sensor, rz, options.objects, p.part_ranges,
                                   options.support, options.camera_scale())
        if not options.materials:
            fr.materials = None
        write_frame(fr, folder, jpeg_quality=frame_sensor(name, fn, seed, rz, sensor).jpeg_quality)
    return len(frames)


def check_output_folder(out, overwrite: bool = False) -> None:
    """Refuse to write a dataset into ``out`` unless it is missing, empty or :func:`generate`'s own earlier output.

    Earlier output is a folder whose ``manifest.json`` names
    :data:`GENERATOR_NAME` (complete or not) and that holds nothing at its
    top but :data:`OWN_ENTRIES` and dot files.

    Raises
    ------
    DataError
        Naming ``out``: it is not a folder, or (without ``overwrite``) holds
        other files, such as a copy of a real dataset.
    """
    out = Path(out)
    if not out.exists():
        return
    if not out.is_dir():
        raise DataError(out, "output path exists and is not a folder")
    try:
        names = sorted(e.name for e in os.scandir(out))
    except OSError as e:
        raise DataError(out, f"cannot list the output folder: {e.strerror or e}") from None
    if not names or overwrite:
        return
    advice = "choose an empty or new folder, or pass --overwrite (overwrite=True) to replace its frames"
    others = [n for n in names if n not in OWN_ENTRIES and not n.startswith(".")]
    if others:
        raise DataError(out, f"holds files that shmp generate does not write ({', '.join(others[:5])}"
                             f"{', ...' if len(others) > 5 else ''}); not overwritten: {advice}")
    manifest = out / "manifest.json"
    try:
        earlier = read_json(manifest, what="manifest", limit=1 << 24)
    except DataError:
        earlier = None
    if not (isinstance(earlier, dict) and earlier.get("generator") == GENERATOR_NAME):
        raise DataError(out, f"is not a dataset written by shmp generate (no manifest.json of it); not "
                             f"overwritten: {advice}")


def generate(preset: str = "demo", out=None, seed: int = 0, progress: bool = True, jobs: int = 1,
             randomize=None, views: int | None = None, overwrite: bool = False,
             options: DataOptions | None = None, part_ranges=None, tools=None) -> Path:
    """Write a synthetic RGB-D tool dataset in the UMD layout.

    Parameters
    ----------
    preset : {"tiny", "demo", "thesis"} or Preset
        ``tiny``: 34 tools (one train and one test tool per category of
        ``category_split.txt``) x 2 views at 160x120 plus one clutter scene,
        seconds; ``demo``: all 105 tools x 3 views at 640x480 plus 3 clutter
        scenes x 4 frames; ``thesis``: 105 x 300 views and 3 x 150 clutter frames
        (the size of the real dataset).
    out : path-like
        Dataset root; created. It must be missing, empty or hold an earlier
        output of :func:`generate` (:func:`check_output_folder`), whose frames
        of the same names are replaced.
    seed : int
        Same seed and preset give the same bytes, for any ``jobs``.
    progress : bool
        Show a tqdm progress bar over tools.
    jobs : int
        Worker processes (joblib); 1 renders in this process.
    randomize : {"none", "default", "strong"}, Randomization or None
        Domain randomisation (:mod:`~shmp.synthetic.randomize`); None:
        the preset's (``default`` in every shipped preset). ``none`` renders
        fixed scenes: no randomisation of appearance, lights, pose or sensor.
    views : int, optional
        Turntable views of each tool, instead of the preset's
        (``views_per_tool``): more training data at the same image size.
        The views are spread over the turntable, so view ``i`` of a run with
        ``views=n`` is not view ``i`` of the preset.
    overwrite : bool
        Write into ``out`` whatever it holds (frames of the same names are
        replaced).
    options : DataOptions or None
        The chapter-4 additions (material maps, non-tool objects, material
        noise, sensor; :func:`data_options`); None: none of them, and the
        bytes of the default dataset. Non-default options are written to
        the manifest (``data_options``, ``objects``).
    part_ranges : PartRanges, dict, path or None
        Ranges of part dimensions that replace the catalogue's
        (:class:`~shmp.synthetic.ranges.PartRanges`, its JSON form or a JSON
        file of it); None: the preset's (the catalogue's in every shipped
        preset). Written to the manifest (``part_ranges``).
    tools : sequence of str, optional
        The tools to render instead of the preset's (e.g. a fold's training
        tools only).

    Returns
    -------
    pathlib.Path
        The dataset root, holding ``tools/``, ``clutter/``, the five split
        files, ``intrinsics.json`` and ``manifest.json``. The manifest is
        written first with ``"status": "incomplete"`` and last with
        ``"status": "complete"``, so an interrupted run leaves a dataset
        that :class:`~shmp.io.UMDDataset` refuses.

    Raises
    ------
    ConfigError
        Unknown preset or randomisation level, negative seed, ``jobs < 1``
        or ``views < 1``.
    DataError
        ``out`` holds something other than an earlier output and
        ``overwrite`` is False.

    See Also
    --------
    shmp.synthetic.qa.sheets.write_sheets : the QA sheets of the written dataset.
    """
    p = _preset(preset)
    options = DataOptions() if options is None else options
    if not isinstance(options, DataOptions):
        raise ConfigError(f"options must be a DataOptions, got {type(options).__name__}")
    sensor_model(options.sensor)  # an unknown sensor or support fails before anything is written
    if options.support not in SUPPORTS:
        raise ConfigError(f"unknown support {options.support!r}; choose one of {', '.join(SUPPORTS)}")
    if randomize is not None:
        p = replace(p, randomize=randomize)
    if views is not None:
        try:
            n_views = operator.index(views)
        except TypeError:
            n_views = 0
        if isinstance(views, bool) or n_views < 1:
            raise ConfigError(f"views must be a positive integer, got {views!r}")
        p = replace(p, views_per_tool=n_views)
    if part_ranges is not None:
        p = replace(p, part_ranges=resolve_part_ranges(part_ranges))
    if tools is not None:
        unknown = sorted(set(tools) - set(tool_names()))
        if unknown:
            raise ConfigError(f"unknown tool(s) {unknown[:5]}")
        p = replace(p, tools=tuple(sorted(set(tools))))
    rz = resolve_randomization(p.randomize)
    if out is None:
        raise ConfigError("generate needs an output folder (out=...)")
    if int(seed) < 0:
        raise ConfigError(f"seed must be >= 0, got {seed}")
    if int(jobs) < 1:
        raise ConfigError(f"jobs must be >= 1, got {jobs}")
    out = Path(out)
    check_output_folder(out, overwrite)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise DataError(out, f"cannot create the output folder: {e.strerror or e}") from None
    manifest = out / "manifest.json"
    units = plan(p, objects=options.objects)
    intr = intrinsics_for(p.size)
    info = {
        "generator": GENERATOR_NAME,
        "generator_version": GENERATOR_VERSION,
        "status": "incomplete",
        "preset": p.name,
        "seed": int(seed),
        "image_size": {"width": p.size[0], "height": p.size[1]},
        "intrinsics": intr.to_dict(),
        "all_frames_labelled": True,
        "frame_numbering": "1 + 3 * view (frame % 3 == 1)",
        "n_tools": sum(1 for u in units if u[0] == "tool"),
        "n_clutter_scenes": sum(1 for u in units if u[0] == "clutter"),
        "frames": {u[1]: len(u[3]) for u in units},
        "n_frames": sum(len(u[3]) for u in units),
        "preset_definition": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(p).items()
                              if k not in ("randomize", "part_ranges")},
        "part_ranges": p.part_ranges.to_dict() if p.part_ranges else None,
        "randomization": rz.name,
        "randomization_definition": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(rz).items()},
        "jpeg_quality": "per frame" if rz.active else JPEG_QUALITY,
    }
    if not options.default:  # only then: the manifest of the UMD-like data keeps its bytes
        info["data_options"] = options.manifest()
        info["objects"] = [u[1] for u in units if u[0] == "object"]
    # first as incomplete: an interrupted run leaves a dataset that readers refuse
    atomic_write_bytes(manifest, (json.dumps(info, indent=2, sort_keys=True) + "\n").encode())

    bar = tqdm(total=sum(len(u[3]) for u in units), desc=f"generate {p.name}", unit="frame", disable=not progress)
    try:
        if jobs == 1:
            for kind, name, _, frames in units:
                bar.update(_write_unit(kind, name, frames, p, seed, out, 0, options))
        else:
            par = Parallel(n_jobs=int(jobs), return_as="generator_unordered")
            for n in par(delayed(_write_unit)(k, nm, fr, p, seed, out, 1, options) for k, nm, _, fr in units):
                bar.update(n)
    finally:
        bar.close()
    for name in META_FILES:
        atomic_write_bytes(out / name, meta_path(name).read_bytes())
    atomic_write_bytes(out / "intrinsics.json", (json.dumps(intr.to_dict(), indent=2) + "\n").encode())
    info["status"] = "complete"
    atomic_write_bytes(manifest, (json.dumps(info, indent=2, sort_keys=True) + "\n").encode())
    return out
