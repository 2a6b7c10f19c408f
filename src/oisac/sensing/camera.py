"""Camera intrinsics, lens distortion and camera_info files.

Image coordinates are pixels as in OpenCV: origin at the centre of the top-left pixel, x right,
y down. Camera-frame points are in the optical frame: z forward, x right, y down, metres.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np
import numpy.typing as npt
import yaml

from oisac.core.camera import DISTORTION_MODELS, CameraIntrinsics
from oisac.errors import ConfigError, InputError
from oisac.files import MAX_CONFIG_BYTES, one_line, read_bounded

__all__ = ["DISTORTION_MODELS", "CameraIntrinsics", "load_camera_info", "save_camera_info"]


FloatArray = npt.NDArray[np.float64]


def _fs_to_py(node: Any) -> Any:
    """Convert a cv2.FileNode tree into plain dicts, lists, numbers and strings."""
    if node.isMap():
        return {key: _fs_to_py(node.getNode(key)) for key in node.keys()}  # noqa: SIM118
    if node.isSeq():
        return [_fs_to_py(node.at(i)) for i in range(node.size())]
    if node.isInt() or node.isReal():
        return int(node.real()) if node.isInt() else float(node.real())
    return str(node.string()) if node.isString() else None


#: Deepest nesting of lists and mappings read from a camera file (a camera_info file needs 3).
MAX_CAMERA_DEPTH = 32


# libyaml when PyYAML has it (ten times faster than the pure-Python parser), else pure Python.
_YAML_LOADER: Any = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def _load_yaml(text: str) -> Any:
    """Parse YAML as plain data, refusing anchors, aliases and deep nesting.

    A first pass over the parser's events refuses anchors and aliases (no "billion laughs")
    and nesting over :data:`MAX_CAMERA_DEPTH` levels, before anything is composed.

    Raises:
        yaml.YAMLError: Not valid YAML, an anchor or alias, or nested too deeply.
    """
    depth = 0
    for event in yaml.parse(text, Loader=_YAML_LOADER):
        mark = event.start_mark
        where = "" if mark is None else f" (line {mark.line + 1}, column {mark.column + 1})"
        if isinstance(event, yaml.AliasEvent) or getattr(event, "anchor", None) is not None:
            raise yaml.YAMLError(f"YAML anchors and aliases are not allowed{where}")
        if isinstance(event, yaml.CollectionStartEvent):
            depth += 1
            if depth > MAX_CAMERA_DEPTH:
                raise yaml.YAMLError(f"nested over {MAX_CAMERA_DEPTH} levels deep{where}")
        elif isinstance(event, yaml.CollectionEndEvent):
            depth -= 1
    return yaml.load(text, Loader=_YAML_LOADER)  # a safe loader: plain data only


def _read(path: str | os.PathLike[str]) -> dict[str, Any]:
    raw = read_bounded(path, MAX_CONFIG_BYTES, "camera file", ConfigError)
    try:
        text = raw.decode("utf-8-sig")
        if text.lstrip().startswith(("<", "%YAML")):  # OpenCV FileStorage: XML or YAML directive
            fs = cv2.FileStorage(text, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
            data = _fs_to_py(fs.root()) if fs.isOpened() else None
        else:
            data = _load_yaml(text)
    except RecursionError:
        raise ConfigError(f"{path}: cannot read camera info: nested too deeply") from None
    # cv2 reports some parse failures as a SystemError wrapping the cv2.error.
    except (UnicodeDecodeError, yaml.YAMLError, cv2.error, SystemError) as exc:
        why = one_line(str(exc.__cause__ or exc))
        if "nesting depth" in why:  # PyYAML >= 6.0.2's own limit, in its words
            why = "nested too deeply"
        raise ConfigError(f"{path}: cannot read camera info: {why}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of camera info fields")
    return data


def _get(data: dict[str, Any], path: object, *names: str, required: bool = True) -> Any:
    value = next((data[name] for name in names if name in data), None)
    if value is None and required:
        raise ConfigError(f"{path}: missing field {' / '.join(names)}")
    return value


def _number(value: Any, path: object, field: str) -> float:
    # str too: PyYAML (YAML 1.1) reads floats such as "1e-3" as strings.
    if isinstance(value, int | float | str) and not isinstance(value, bool):
        with contextlib.suppress(ValueError):
            return float(value)
    raise ConfigError(f"{path}: {field}: expected a number, got {value!r}")


def _matrix(value: Any, path: object, field: str) -> FloatArray:
    """Parse ``{rows, cols, data}`` or a flat list (returned as 1xN)."""
    rows, cols, values = None, None, value
    if isinstance(value, dict):
        rows, cols, values = value.get("rows"), value.get("cols"), value.get("data")
        values = [] if values is None else values  # cv2 reads an empty XML <data> as None
    if not isinstance(values, list):
        raise ConfigError(f"{path}: {field}: expected a list of numbers, got {values!r}")
    flat = np.array([_number(v, path, field) for v in values], dtype=np.float64)
    if rows is None and cols is None:
        return flat.reshape(1, -1)
    if not isinstance(rows, int) or not isinstance(cols, int) or rows * cols != flat.size:
        raise ConfigError(f"{path}: {field}: rows/cols {rows}x{cols} do not match the data")
    return flat.reshape(rows, cols)


def load_camera_info(path: str | os.PathLike[str]) -> CameraIntrinsics:
    """Load intrinsics from a ROS camera_info YAML or an OpenCV FileStorage file (YAML or XML).

    ROS files are as written by ``camera_calibration``/``camera_info_manager``. OpenCV files (a
    ``%YAML`` directive, or XML) may name nodes ``camera_matrix``/``cameraMatrix``,
    ``distortion_coefficients``/``dist_coeffs``/``distCoeffs``, ``image_width``/``width`` and
    ``image_height``/``height``. Absent distortion coefficients mean none.

    Raises:
        ConfigError: If the file is missing or unparsable, or a field is missing or malformed.
    """
    data = _read(path)
    size = _get(data, path, "image_width", "width"), _get(data, path, "image_height", "height")
    k = _matrix(_get(data, path, "camera_matrix", "cameraMatrix"), path, "camera_matrix")
    k = k.reshape(3, 3) if k.shape == (1, 9) else k  # flat list without rows/cols
    if k.shape != (3, 3):
        raise ConfigError(f"{path}: camera_matrix: expected 3x3, got {k.shape[0]}x{k.shape[1]}")
    if k[0, 1] != 0 or k[1, 0] != 0 or not np.array_equal(k[2], [0, 0, 1]):
        raise ConfigError(f"{path}: camera_matrix: skew or a last row other than 0 0 1")
    raw = _get(data, path, "distortion_coefficients", "dist_coeffs", "distCoeffs", required=False)
    dist = () if raw is None else tuple(_matrix(raw, path, "distortion_coefficients").flat)
    model = _get(data, path, "distortion_model", required=False)
    if not model:  # absent or "" (uncalibrated): infer from the coefficient count
        model = "rational_polynomial" if len(dist) == 8 else "plumb_bob"
    try:
        return CameraIntrinsics(size[0], size[1], k[0, 0], k[1, 1], k[0, 2], k[1, 2], dist, model)
    except InputError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def save_camera_info(
    intrinsics: CameraIntrinsics,
    path: str | os.PathLike[str],
    fmt: Literal["ros", "opencv"] = "ros",
    camera_name: str = "camera",
) -> None:
    """Write intrinsics to ``path`` as a ROS camera_info YAML or an OpenCV FileStorage file.

    ROS (``fmt="ros"``) files get an identity rectification and projection ``[K | 0]``. OpenCV
    (``fmt="opencv"``) files are XML if ``path`` ends in ``.xml``, else YAML.

    Raises:
        InputError: If ``fmt`` or ``camera_name`` is invalid.
        OSError: If the file cannot be written.
    """
    if fmt not in ("ros", "opencv"):
        raise InputError(f"fmt must be 'ros' or 'opencv', got {fmt!r}")
    if not isinstance(camera_name, str):
        raise InputError(f"camera_name must be a string, got {camera_name!r}")
    k = intrinsics.matrix
    doc: dict[str, Any] = {
        "image_width": intrinsics.width,
        "image_height": intrinsics.height,
        "camera_name": camera_name,
        "camera_matrix": k,
        "distortion_model": intrinsics.distortion_model,
        "distortion_coefficients": np.array(intrinsics.dist, dtype=np.float64).reshape(1, -1),
    }
    if fmt == "ros":
        doc["rectification_matrix"] = np.eye(3)
        doc["projection_matrix"] = np.hstack([k, np.zeros((3, 1))])
        for key, a in doc.items():
            if isinstance(a, np.ndarray):
                doc[key] = {"rows": a.shape[0], "cols": a.shape[1], "data": a.ravel().tolist()}
        text = yaml.safe_dump(doc, sort_keys=False, default_flow_style=None)
    else:
        xml = os.fspath(path).lower().endswith(".xml")
        kind = cv2.FILE_STORAGE_FORMAT_XML if xml else cv2.FILE_STORAGE_FORMAT_YAML
        fs = cv2.FileStorage("", cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY | kind)
        for key, value in doc.items():
            fs.write(key, value)
        text = fs.releaseAndGetString()
    Path(path).write_text(text, encoding="utf-8")
