"""The RGB-D frame type, its identity (tool, category, frame number) and camera intrinsics."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from shmp.core.errors import ConfigError, DataError, FrameError
from shmp.core.files import parse_json, read_limited
from shmp.core.labels import MATERIAL_NAMES, N_AFFORDANCES, N_CLASSES, N_MATERIAL_CLASSES

__all__ = ["Intrinsics", "FrameId", "Frame", "category_of", "split_stem"]


def category_of(tool: str) -> str:
    """Category of a tool name: ``"mug_03" -> "mug"``; scenes (``"scene_01"``) are ``"clutter"``.

    The one place shmp parses tool names; a name without ``_`` is its own category.
    """
    if tool.startswith("scene_"):
        return "clutter"
    return tool.rsplit("_", 1)[0] if "_" in tool else tool


def split_stem(stem: str) -> tuple[str, int]:
    """Tool and frame number of a frame stem: ``"mug_03_00000001" -> ("mug_03", 1)``.

    A stem without a numeric ``_<frame>`` suffix is its own tool, frame 0.
    """
    t, _, f = stem.rpartition("_")
    if not f.isdigit():
        return stem, 0
    return (t or stem), int(f)


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole camera intrinsics with a **0-based** principal point.

    A pixel at column ``u`` and row ``v`` (0-based, ``u = 0`` the centre of
    the leftmost pixel) with depth ``Z`` back-projects to
    ``X = (u - cx) Z / fx``, ``Y = (v - cy) Z / fy``.

    Parameters
    ----------
    fx, fy : float
        Focal lengths in pixels.
    cx, cy : float
        Principal point in 0-based pixel coordinates.

    Notes
    -----
    The authors' MATLAB code uses ``cx = 320, cy = 240`` in 1-based pixel
    coordinates; that is ``cx = 319, cy = 239`` 0-based, which is what
    :meth:`primesense` returns.
    """

    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self):
        for name in ("fx", "fy", "cx", "cy"):
            v = getattr(self, name)
            if not np.isfinite(v):
                raise ConfigError(f"Intrinsics.{name} must be finite, got {v!r}")
        if self.fx <= 0 or self.fy <= 0:
            raise ConfigError(f"focal lengths must be positive, got fx={self.fx}, fy={self.fy}")

    @classmethod
    def primesense(cls, width: int = 640, height: int = 480) -> "Intrinsics":
        """The Primesense/Kinect v1 constants of the UMD dataset.

        f = 570.3 px; principal point (320, 240) 1-based = (319, 239) 0-based
        for a 640x480 frame. For another size the principal point is put at
        the image centre, ``((width - 1) / 2, (height - 1) / 2)``.
        """
        if (width, height) == (640, 480):
            return cls(570.3, 570.3, 319.0, 239.0)
        return cls(570.3, 570.3, (width - 1) / 2.0, (height - 1) / 2.0)

    def scaled(self, factor: float) -> "Intrinsics":
        """Intrinsics of the image resized by ``factor`` (pixel centres kept)."""
        return Intrinsics(
            self.fx * factor,
            self.fy * factor,
            (self.cx + 0.5) * factor - 0.5,
            (self.cy + 0.5) * factor - 0.5,
        )

    def cropped(self, x0: int, y0: int) -> "Intrinsics":
        """Intrinsics of the crop whose top-left pixel is (x0, y0)."""
        return Intrinsics(self.fx, self.fy, self.cx - x0, self.cy - y0)

    def check(self, width: int | None = None, height: int | None = None, where=None) -> "Intrinsics":
        """Refuse intrinsics no camera has; return ``self``.

        Without a size: focal lengths in ``[1e-3, 1e7]`` px and a principal
        point within ``1e7`` px of the origin. With the frame's ``width`` and
        ``height`` (``S`` the larger): focal lengths in ``[0.01 S, 1000 S]``,
        ``fx / fy`` in ``[0.1, 10]``, and the principal point at most two
        frame sizes outside the frame (``-2 W <= cx <= 3 W``, likewise
        ``cy``), which a crop of a larger frame keeps.

        Parameters
        ----------
        width, height : int, optional
            The frame's size in pixels.
        where : path-like, optional
            The file the frame came from, named in the error.

        Raises
        ------
        ConfigError
            Without ``where``; :class:`~shmp.core.errors.FrameError` naming
            ``where`` otherwise.
        """
        desc = f"intrinsics fx={self.fx:g} fy={self.fy:g} cx={self.cx:g} cy={self.cy:g}"
        problem = None
        if not (1e-3 <= self.fx <= 1e7 and 1e-3 <= self.fy <= 1e7):
            problem = "focal lengths must lie in 1e-3 .. 1e7 pixels"
        elif not (abs(self.cx) <= 1e7 and abs(self.cy) <= 1e7):
            problem = "the principal point is more than 1e7 pixels away"
        elif width is not None and height is not None:
            w, h = int(width), int(height)
            size = max(w, h, 1)
            if not (0.01 * size <= min(self.fx, self.fy) and max(self.fx, self.fy) <= 1000 * size):
                problem = f"focal lengths must lie in 0.01 .. 1000 times the frame size ({size} px)"
            elif not 0.1 <= self.fx / self.fy <= 10:
                problem = "fx / fy must lie in 0.1 .. 10"
            elif not (-2 * w <= self.cx <= 3 * w and -2 * h <= self.cy <= 3 * h):
                problem = "the principal point lies more than two frame sizes outside the frame"
            if problem is not None:
                problem += f" for a {w}x{h} frame"
        if problem is None:
            return self
        if where is None:
            raise ConfigError(f"implausible {desc}: {problem}")
        raise FrameError(where, f"implausible {desc}: {problem}")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_json(cls, path) -> "Intrinsics":
        """Read ``{"fx":..,"fy":..,"cx":..,"cy":..}`` (0-based principal point).

        Raises
        ------
        DataError
            Naming the file: missing, a folder or not a regular file,
            unreadable, larger than 1 MiB, nested too deep, holding NaN or
            infinite numbers (:func:`shmp.core.files.parse_json`), not such a
            JSON object, or values that fail :meth:`check` (without a size).
        """
        path = Path(path)
        try:
            data = read_limited(path, 1 << 20, what="intrinsics file")
        except DataError as e:
            problem = "intrinsics file not found" if e.problem == "file not found" else e.problem
            raise DataError(path, problem) from None
        try:
            d = parse_json(data, path, what="the file")
        except DataError as e:
            raise DataError(path, f"not a valid intrinsics JSON with fx, fy, cx, cy: {e.problem}") from None
        try:
            if not isinstance(d, dict) or any(isinstance(d[k], bool) for k in ("fx", "fy", "cx", "cy")):
                raise TypeError("expected a JSON object of four numbers")
            k = cls(float(d["fx"]), float(d["fy"]), float(d["cx"]), float(d["cy"]))
            if not all(np.isfinite([k.fx, k.fy, k.cx, k.cy])):
                raise ValueError("the values must be finite numbers")
        except (ValueError, KeyError, TypeError, OverflowError) as e:
            raise DataError(path, f"not a valid intrinsics JSON with fx, fy, cx, cy: {e}") from None
        try:
            return k.check()
        except ConfigError as e:
            raise DataError(path, str(e)) from None


@dataclass(frozen=True)
class FrameId:
    """Where a frame comes from.

    Attributes
    ----------
    tool : str
        Tool or scene name, e.g. ``"mug_03"`` or ``"scene_01"``.
    frame : int
        Frame number in the file names.
    paths : dict
        Source files by kind: ``rgb``, ``depth``, ``label``, ``rank`` and
        ``material``.
    """

    tool: str
    frame: int
    paths: dict = field(default_factory=dict, compare=False, hash=False)

    @property
    def category(self) -> str:
        """Tool category (:func:`category_of` of the tool): ``"mug"``; ``"clutter"`` for scenes."""
        return category_of(self.tool)

    @property
    def stem(self) -> str:
        return f"{self.tool}_{self.frame:08d}"


@dataclass(eq=False)
class Frame:
    """One registered RGB-D frame, optionally with ground truth.

    Attributes
    ----------
    rgb : ndarray of uint8, shape (H, W, 3)
    depth : ndarray of float32, shape (H, W)
        Metres; NaN where the sensor gave no reading.
    intrinsics : Intrinsics
    labels : ndarray of uint8, shape (H, W), or None
        0 background, 1..7 affordances (see :mod:`shmp.core.labels`).
    ranks : ndarray of uint8, shape (H, W, 7), or None
        ``ranks[..., k]`` is the rank of affordance ``k + 1`` (1 = most
        likely, 9 = does not apply, 0 = background).
    id : FrameId or None
    materials : ndarray of uint8, shape (H, W), or None
        Material id per pixel (:data:`shmp.core.labels.MATERIAL_NAMES`:
        0 none, 1 ceramic .. 9 wood; thesis section 4.4.1); None when the
        frame has no material labels (the UMD dataset has none).
    """

    rgb: np.ndarray
    depth: np.ndarray
    intrinsics: Intrinsics
    labels: np.ndarray | None = None
    ranks: np.ndarray | None = None
    id: FrameId | None = None
    materials: np.ndarray | None = None

    def __post_init__(self):
        where = None if self.id is None else self.id.paths.get("rgb")
        self.validate(where)

    @property
    def shape(self) -> tuple[int, int]:
        return self.depth.shape

    @property
    def name(self) -> str:
        return self.id.stem if self.id is not None else "<frame>"

    @property
    def category(self) -> str | None:
        """Tool category of the frame (``"mug"``, ``"clutter"`` for scenes); None without an id."""
        return self.id.category if self.id is not None else None

    def validate(self, where=None) -> None:
        """Check dtypes, shapes and label values; raise :class:`FrameError`."""
        if where is None:
            where = self.name
        rgb, depth = self.rgb, self.depth
        if not isinstance(rgb, np.ndarray) or rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
            raise FrameError(where, f"RGB must be uint8 HxWx3, got {_desc(rgb)}")
        if not isinstance(depth, np.ndarray) or depth.dtype != np.float32 or depth.ndim != 2:
            raise FrameError(where, f"depth must be float32 HxW in metres, got {_desc(depth)}")
        if rgb.shape[:2] != depth.shape:
            raise FrameError(where, f"RGB is {rgb.shape[1]}x{rgb.shape[0]} but depth is {depth.shape[1]}x{depth.shape[0]}")
        if np.any(depth[np.isfinite(depth)] <= 0) or np.any(np.isinf(depth)):
            raise FrameError(where, "depth must be positive metres with NaN for missing (found <= 0 or inf)")
        if self.labels is not None:
            lab = self.labels
            if not isinstance(lab, np.ndarray) or lab.dtype != np.uint8 or lab.shape != depth.shape:
                raise FrameError(where, f"labels must be uint8 of shape {depth.shape}, got {_desc(lab)}")
            if lab.size and lab.max() >= N_CLASSES:
                raise FrameError(where, f"labels outside 0..{N_CLASSES - 1} (max {int(lab.max())})")
        if self.ranks is not None:
            rk = self.ranks
            if not isinstance(rk, np.ndarray) or rk.dtype != np.uint8 or rk.shape != depth.shape + (N_AFFORDANCES,):
                raise FrameError(where, f"ranks must be uint8 of shape {depth.shape + (N_AFFORDANCES,)}, got {_desc(rk)}")
        if self.materials is not None:
            mt = self.materials
            if not isinstance(mt, np.ndarray) or mt.dtype != np.uint8 or mt.shape != depth.shape:
                raise FrameError(where, f"materials must be uint8 of shape {depth.shape}, got {_desc(mt)}")
            if mt.size and mt.max() >= N_MATERIAL_CLASSES:
                raise FrameError(where, f"material ids outside 0..{N_MATERIAL_CLASSES - 1} "
                                        f"({', '.join(MATERIAL_NAMES)}; max {int(mt.max())})")

    @property
    def valid(self) -> np.ndarray:
        """Boolean mask of pixels with a depth reading."""
        return np.isfinite(self.depth)


def _desc(a) -> str:
    if isinstance(a, np.ndarray):
        return f"{a.dtype} array of shape {a.shape}"
    return type(a).__name__
