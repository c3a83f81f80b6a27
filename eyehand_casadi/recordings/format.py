"""The trial data format: a tidy table of samples and a small metadata file (docs/data.md).

A data set is a directory holding `metadata.yaml` and the samples table it names (CSV or
Parquet), one row per sample:

    subject  trial  scene  t  gaze_x  gaze_y  left_x  left_y  right_x  right_y

`subject` (text), `trial` (integer, unique within a subject), `scene` (a key of the metadata's
`scenes`), `t` in seconds from the trial's start, the positions in scene units (the model's: the
scene is the unit square, x to the right, y up), NaN where the tracker lost the eye (blinks).

metadata.yaml:

    format: eyehand-trials/1
    synthetic: true                  # true for generated data: shown wherever the data are
    sampling_rate_hz: 500
    samples: samples.parquet         # relative to the metadata file
    screen:                          # the display, for the conversion to degrees (pymovements)
      resolution_px: [1920, 1080]
      size_cm: [100.0, 56.25]
      distance_cm: 67.9
      scene_px: [420, 1080, 1080]    # the scene's unit square: left edge x, bottom edge y (pixel
                                     # row, origin upper left), width, in pixels
    scenes:                          # scene name -> config file (relative to the metadata file)
      default: ../../configs/default.yaml

Every mistake is a `DataError` (a `ConfigError`: one line, exit 2 on the command line) naming
the file and, for the samples, the row (1-based, the header not counted) and the column.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from eyehand_casadi.errors import ConfigError

FORMAT = "eyehand-trials/1"
METADATA_NAME = "metadata.yaml"
ID_COLUMNS = ("subject", "trial", "scene")
POSITION_COLUMNS = ("gaze_x", "gaze_y", "left_x", "left_y", "right_x", "right_y")
COLUMNS = ID_COLUMNS + ("t",) + POSITION_COLUMNS
# The hands' columns by the model's names (layout: hand1 the left hand, hand2 the right).
HAND_COLUMNS = {"hand1": ("left_x", "left_y"), "hand2": ("right_x", "right_y")}
GAZE_COLUMNS = ("gaze_x", "gaze_y")
SAMPLE_SUFFIXES = (".csv", ".parquet")


class DataError(ConfigError):
    """A mistake in a data set: one line naming the file (row, column) and what was expected."""


@dataclass(frozen=True)
class Screen:
    """The display: pixels, centimetres, viewing distance, and where the scene lies on it."""

    resolution_px: tuple[float, float]
    size_cm: tuple[float, float]
    distance_cm: float
    scene_px: tuple[float, float, float]  # left x, bottom y (pixel row), width

    def scene_to_px(self, xy: np.ndarray) -> np.ndarray:
        """Scene units (y up) -> pixels (origin upper left, y down)."""
        left, bottom, width = self.scene_px
        xy = np.asarray(xy, dtype=float)
        return np.stack([left + xy[..., 0] * width, bottom - xy[..., 1] * width], axis=-1)

    def px_to_scene(self, px: np.ndarray) -> np.ndarray:
        """Pixels (origin upper left) -> scene units (y up)."""
        left, bottom, width = self.scene_px
        px = np.asarray(px, dtype=float)
        return np.stack([(px[..., 0] - left) / width, (bottom - px[..., 1]) / width], axis=-1)

    def degrees_per_scene_width(self) -> float:
        """The visual angle of the scene's width, centred on the screen (the paper: 45 degrees)."""
        width_cm = self.scene_px[2] * self.size_cm[0] / self.resolution_px[0]
        return 2.0 * math.degrees(math.atan(0.5 * width_cm / self.distance_cm))


@dataclass(frozen=True)
class Metadata:
    """A data set's metadata.yaml, checked; paths resolved against its directory."""

    path: Path
    synthetic: bool
    sampling_rate_hz: float
    samples: Path
    screen: Screen
    scenes: dict[str, Path]
    description: str = ""


def _need(tree: dict, key: str, where: str):
    if key not in tree:
        raise DataError(f"{where}: {key}: required")
    return tree[key]


def _numbers(value, n: int, key: str, where: str, positive: bool = True) -> tuple[float, ...]:
    ok = isinstance(value, (list, tuple)) and len(value) == n and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value)
    if not ok or (positive and any(v <= 0 for v in value)):
        raise DataError(f"{where}: {key}: expected {n} {'positive ' if positive else ''}numbers, got {value!r}")
    return tuple(float(v) for v in value)


def _screen(tree, where: str) -> Screen:
    if not isinstance(tree, dict):
        raise DataError(f"{where}: screen: expected a mapping, got {tree!r}")
    res = _numbers(_need(tree, "resolution_px", where), 2, "screen.resolution_px", where)
    size = _numbers(_need(tree, "size_cm", where), 2, "screen.size_cm", where)
    dist = _numbers([_need(tree, "distance_cm", where)], 1, "screen.distance_cm", where)[0]
    scene_px = _numbers(_need(tree, "scene_px", where), 3, "screen.scene_px", where, positive=False)
    if scene_px[2] <= 0:
        raise DataError(f"{where}: screen.scene_px: expected a positive width, got {scene_px[2]}")
    return Screen(res, size, dist, scene_px)


def _scenes(tree, base: Path, where: str) -> dict[str, Path]:
    if not isinstance(tree, dict) or not tree or not all(isinstance(k, str) and isinstance(v, str) for k, v in tree.items()):
        raise DataError(f"{where}: scenes: expected a mapping of scene names to config files, got {tree!r}")
    out = {}
    for name, rel in tree.items():
        path = (base / rel).resolve()
        if not path.is_file():
            raise DataError(f"{where}: scenes.{name}: {rel} not found (relative to {base})")
        out[name] = path
    return out


def read_metadata(data: str | Path) -> Metadata:
    """The metadata of a data set: `data` is its directory or its metadata file."""
    path = Path(data)
    if path.is_dir():
        path = path / METADATA_NAME
    where = str(path)
    try:
        tree = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise DataError(f"{where}: not found (a data set is a directory with {METADATA_NAME})")
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as e:
        raise DataError(f"{where}: cannot read as YAML ({str(e).splitlines()[0] if str(e) else type(e).__name__})")
    if not isinstance(tree, dict):
        raise DataError(f"{where}: expected a mapping, got {type(tree).__name__}")
    if tree.get("format") != FORMAT:
        raise DataError(f"{where}: format: expected {FORMAT!r}, got {tree.get('format')!r}")
    rate = _numbers([_need(tree, "sampling_rate_hz", where)], 1, "sampling_rate_hz", where)[0]
    synthetic = _need(tree, "synthetic", where)
    if not isinstance(synthetic, bool):
        raise DataError(f"{where}: synthetic: expected true or false, got {synthetic!r}")
    samples = _need(tree, "samples", where)
    if not isinstance(samples, str) or Path(samples).suffix.lower() not in SAMPLE_SUFFIXES:
        raise DataError(f"{where}: samples: expected a .csv or .parquet file name, got {samples!r}")
    base = path.parent
    return Metadata(path=path, synthetic=synthetic, sampling_rate_hz=rate, samples=base / samples,
                    screen=_screen(_need(tree, "screen", where), where),
                    scenes=_scenes(_need(tree, "scenes", where), base, where),
                    description=str(tree.get("description", "")))


def metadata_tree(rate_hz: float, samples: str, screen: Screen, scenes: dict[str, str], synthetic: bool,
                  description: str = "") -> dict:
    """The metadata.yaml content of a data set (the inverse of read_metadata)."""
    return {"format": FORMAT, "synthetic": synthetic, "description": description,
            "sampling_rate_hz": float(rate_hz), "samples": samples,
            "screen": {"resolution_px": list(screen.resolution_px), "size_cm": list(screen.size_cm),
                       "distance_cm": screen.distance_cm, "scene_px": list(screen.scene_px)},
            "scenes": dict(scenes)}
