"""Calibration files: ``calibration.toml`` (aniposelib's layout) and EasyMocap's ``intri.yml``/``extri.yml``.

The camera model they describe is :mod:`markerless.cameras` (OpenCV's);
this module reads it from files and writes it back::

    rig = load_calibration("SEQ/calibration.toml")     # a Rig, translations in mm
    save_calibration(rig, "calibration.toml", units="m")
    rig = load_easymocap("intri.yml", "extri.yml")

calibration.toml
----------------
``calibration.toml`` (docs/conventions.md) uses the layout that aniposelib writes:
one table per camera, ``[cam_0]``, ``[cam_1]``, ... in that order, with keys
``name``, ``size`` (width, height), ``matrix`` (K), ``distortions``,
``rotation`` (Rodrigues vector) and ``translation``, plus a ``[metadata]``
table whose ``units`` is ``"mm"`` (the default when absent) or ``"m"``; only
the translation carries units.  Keys this module does not know (aniposelib's
``fisheye = false``, ``[metadata] adjusted``/``error``, ...) are ignored; a
camera with ``fisheye = true`` is refused, because its distortion model is a
different one.  :func:`load_calibration` returns a :class:`Rig` in mm,
:func:`save_calibration` writes one; numbers are written with full precision
and metres are converted by moving the decimal point, so a save/load round
trip gives back bit-identical arrays in either unit.  Every problem with a
file is an :class:`~markerless.errors.InputError` that names the file, the
camera and the field.

A well-formed file can still be wrong: both readers check the rig with
:func:`markerless.cameras.rig_findings` and refuse what cannot be right (cameras
a few mm apart: a file in metres without ``[metadata] units = "m"``; a principal
point outside the image), naming the likely cause, and warn
(:class:`~markerless.errors.InputWarning`) of what is only unusual.

EasyMocap
---------
EasyMocap keeps its calibration in two OpenCV FileStorage YAML files,
``intri.yml`` (``names``, ``K_<name>``, ``dist_<name>``, optionally
``H_<name>``/``W_<name>``) and ``extri.yml`` (``R_<name>`` Rodrigues,
``Rot_<name>`` 3×3, ``T_<name>`` in metres); :func:`load_easymocap` reads them.

References
----------
- P. Karashchuk et al., "Anipose: a toolkit for robust markerless 3D pose
  estimation", *Cell Reports* 36(13), 2021 (aniposelib's calibration.toml).
- EasyMocap, Zhejiang University 3DV group,
  https://github.com/zju3dv/EasyMocap (``easymocap/mytools/camera_utils.py``).
- OpenCV, ``cv::FileStorage`` (the YAML files EasyMocap writes).
"""

from __future__ import annotations

import tomllib
from collections.abc import Callable, Mapping
from decimal import Decimal
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from markerless.cameras import (
    UNITS,
    Camera,
    Rig,
    check_camera_name,
    check_image_size,
    check_intrinsics,
    check_numbers,
    check_units,
    rig_findings,
    rotation_matrix,
    rotation_vector,
)
from markerless.errors import InputError, warn_input
from markerless.io.toml_text import toml_list, toml_string

__all__ = ["format_calibration", "load_calibration", "load_easymocap", "parse_calibration", "save_calibration"]


# --------------------------------------------------------------------------
# calibration.toml
# --------------------------------------------------------------------------


def _camera_tables(doc: Mapping[str, Any], path: Path | None) -> list[tuple[str, Mapping]]:
    tables = []
    for key, value in doc.items():
        if not key.startswith("cam_"):
            continue
        if not key[4:].isdigit():
            raise InputError("camera tables must be named cam_0, cam_1, ...",
                             path=path, camera=key)
        if not isinstance(value, Mapping):
            raise InputError("expected a table", path=path, camera=key)
        tables.append((int(key[4:]), key, value))
    tables.sort()
    return [(key, value) for _, key, value in tables]


def parse_calibration(doc: Mapping[str, Any], path: str | Path | None = None, *, check: bool = True) -> Rig:
    """Build a rig from a parsed calibration.toml document.

    Parameters
    ----------
    doc : mapping
        The document as ``tomllib`` returns it (floats may be ``Decimal``,
        which makes metre-to-millimetre conversion exact).
    path : path, optional
        The file it came from, for error messages.
    check : bool
        Refuse a rig that cannot be right and warn of an unusual one
        (:func:`~markerless.cameras.rig_findings`); False takes the numbers as
        they are (a format converter's round trip).

    Returns
    -------
    Rig
        Cameras in the order of their ``cam_<i>`` index, translations in mm.
    """
    meta = doc.get("metadata", {})
    if not isinstance(meta, Mapping):
        raise InputError("expected a table", path=path, field="metadata")
    units = check_units(meta.get("units", "mm"), path=path, field="metadata.units")
    exp10 = UNITS[units]
    tables = _camera_tables(doc, path)
    if not tables:
        raise InputError("no camera tables ([cam_0], [cam_1], ...)", path=path, field="cam_0")
    cameras = []
    seen: dict[str, str] = {}
    for key, table in tables:
        def where(fld: str, camera: str) -> dict[str, Any]:
            return {"path": path, "camera": camera, "field": f"{key}.{fld}"}

        for fld in ("name", "size", "matrix", "distortions", "rotation", "translation"):
            if fld not in table:
                cam = table.get("name") if isinstance(table.get("name"), str) else key
                raise InputError("missing field", **where(fld, cam))
        name = check_camera_name(table["name"], **where("name", key))
        if name in seen:
            raise InputError(f"duplicate camera name (also in [{seen[name]}])",
                             **where("name", name))
        seen[name] = key
        if table.get("fisheye", False) is not False:
            raise InputError("fisheye cameras are not supported (their distortion model "
                             "differs); only fisheye = false", **where("fisheye", name))
        size = check_image_size(table["size"], **where("size", name))
        K = check_intrinsics(check_numbers(table["matrix"], (3, 3), **where("matrix", name)),
                        **where("matrix", name))
        dist = check_numbers(table["distortions"], (5,), **where("distortions", name))
        rvec = check_numbers(table["rotation"], (3,), **where("rotation", name))
        tvec = check_numbers(table["translation"], (3,), exp10=exp10, **where("translation", name))
        cameras.append(Camera(name, size, K, dist, rvec, tvec))
    rig = Rig(tuple(cameras))
    if not check:
        return rig
    declared = meta.get("units")
    advice = {("metres", None): 'looks like metres: add [metadata] units = "m"',
              ("metres", "mm"): 'looks like metres, but [metadata] says units = "mm": should it be "m"?',
              ("millimetres", "m"): 'looks like millimetres, but [metadata] says units = "m": should it be "mm"?'}
    keys = {table["name"]: key for key, table in tables}
    _check_plausible(rig, lambda f: advice.get((f.cause, declared)),
                     lambda f: {"path": path, "field": "metadata.units"} if f.camera is None else
                     {"path": path, "camera": f.camera, "field": f"{keys[f.camera]}.{f.entry}"})
    return rig


def _check_plausible(rig: Rig, advice, where) -> None:
    """Raise the first fatal :func:`~markerless.cameras.rig_findings` of a rig; without one, warn of each.

    ``advice(finding)`` is the format's way to fix a units mistake (or None);
    ``where(finding)`` the error's ``path``, ``camera`` and ``field``.
    """
    findings = rig_findings(rig)
    for finding in sorted(findings, key=lambda f: not f.fatal):
        hint = advice(finding)
        message = finding.message + (f": {hint}" if hint else "")
        if finding.fatal:
            raise InputError(message, **where(finding))
        warn_input(message, stacklevel=4, **where(finding))


def load_calibration(path: str | Path, *, check: bool = True) -> Rig:
    """Read a ``calibration.toml`` (docs/conventions.md; aniposelib layout) into a rig in mm.

    Parameters
    ----------
    path : path
        The TOML file.
    check : bool
        Judge the rig's plausibility (see :func:`parse_calibration`).

    Returns
    -------
    Rig
        One camera per ``[cam_<i>]`` table, in index order.

    Raises
    ------
    InputError
        The file is missing or not valid TOML, a camera table has a missing
        or malformed field, or the rig cannot be right (cameras a few mm
        apart, a principal point outside the image, ...); the message names
        file, camera and field, and the likely cause.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(f"cannot read calibration file: {exc.strerror or exc}", path=path) from exc
    try:
        doc = tomllib.loads(data.decode("utf-8"), parse_float=Decimal)
    except UnicodeDecodeError as exc:
        raise InputError(f"not UTF-8 text: {exc}", path=path) from exc
    except ValueError as exc:  # TOMLDecodeError, or an integer of more than 4300 digits
        raise InputError(f"not valid TOML: {exc}", path=path) from exc
    return parse_calibration(doc, path, check=check)


def format_calibration(rig: Rig, units: str = "mm") -> str:
    """The calibration.toml text of a rig (aniposelib layout plus ``[metadata] units``).

    Parameters
    ----------
    rig : Rig
        Cameras, translations in mm.
    units : {"mm", "m"}
        Units of the written translations.

    Returns
    -------
    str
        TOML text; floats are written with full precision, so
        :func:`parse_calibration` gives back identical arrays.
    """
    exp10 = -UNITS[check_units(units, field="units")]
    lines = [
        "# Camera calibration (markerless; aniposelib layout; docs/conventions.md, calibration.toml).",
        "# x_cam = R @ X_world + t;  rotation = Rodrigues vector of R (world -> camera);",
        "# size = [width, height] px;  distortions = [k1, k2, p1, p2, k3] (OpenCV);",
        "# translation = t in the units of [metadata].",
        "",
    ]
    for i, cam in enumerate(rig):
        lines += [
            f"[cam_{i}]",
            f"name = {toml_string(cam.name)}",
            f"size = [{cam.size[0]}, {cam.size[1]}]",
            "matrix = [" + ", ".join(toml_list(row) for row in cam.K) + "]",
            f"distortions = {toml_list(cam.dist)}",
            f"rotation = {toml_list(cam.rvec)}",
            f"translation = {toml_list(cam.tvec, exp10)}",
            "",
        ]
    lines += ["[metadata]", f"units = {toml_string(units)}", ""]
    return "\n".join(lines)


def save_calibration(rig: Rig, path: str | Path, units: str = "mm") -> None:
    """Write a rig to ``calibration.toml``; see :func:`format_calibration`.

    Parameters
    ----------
    rig : Rig
        Cameras, translations in mm.
    path : path
        File to write (overwritten).
    units : {"mm", "m"}
        Units of the written translations.
    """
    text = format_calibration(rig, units)
    Path(path).write_text(text, encoding="utf-8", newline="\n")


# --------------------------------------------------------------------------
# EasyMocap intri.yml / extri.yml
# --------------------------------------------------------------------------


def _fs_open(path: Path) -> cv2.FileStorage:
    if not path.is_file():
        raise InputError("file not found", path=path)
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    # OpenCV raises cv2.error on a YAML parse error, which its Python binding
    # reports as a SystemError raised from the constructor.
    except (cv2.error, SystemError) as exc:
        raise InputError(f"not a valid OpenCV FileStorage file: {exc}", path=path) from exc
    if not fs.isOpened():
        raise InputError("cannot open as an OpenCV FileStorage file", path=path)
    return fs


def _fs_array(fs: cv2.FileStorage, key: str, **where: Any) -> np.ndarray | None:
    """An ``!!opencv-matrix`` or a plain number sequence, or None if absent."""
    node = fs.getNode(key)
    if node.isNone():
        return None
    try:
        if node.isMap():
            arr = node.mat()
        elif node.isSeq():
            items = [node.at(i) for i in range(node.size())]
            if not all(it.isReal() or it.isInt() for it in items):
                raise InputError("expected numbers", field=key, **where)
            arr = np.array([it.real() for it in items])
        else:
            arr = None
    except cv2.error as exc:
        raise InputError(f"not a valid matrix: {exc}", field=key, **where) from exc
    if arr is None:
        raise InputError("expected an !!opencv-matrix", field=key, **where)
    return np.asarray(arr, dtype=np.float64)


def _fs_names(fs: cv2.FileStorage, path: Path) -> list[str]:
    node = fs.getNode("names")
    if node.isNone() or not node.isSeq() or node.size() == 0:
        raise InputError("missing or empty list of camera names", path=path, field="names")
    names = []
    for i in range(node.size()):
        item = node.at(i)
        if item.isString():
            names.append(item.string())
        elif item.isInt():
            names.append(str(int(item.real())))
        else:
            raise InputError(f"item {i} is not a camera name", path=path, field="names")
    return names


def _fs_int(fs: cv2.FileStorage, key: str, **where: Any) -> int | None:
    node = fs.getNode(key)
    if node.isNone():
        return None
    if not node.isInt():
        raise InputError("expected an integer", field=key, **where)
    return int(node.real())


def load_easymocap(
    intri_path: str | Path,
    extri_path: str | Path,
    *,
    size: tuple[int, int] | Mapping[str, tuple[int, int]] | None = None,
    units: str = "m",
    check: bool = True,
    fallback_size: Callable[[str], tuple[int, int] | None] | None = None,
) -> Rig:
    """Read an EasyMocap calibration (``intri.yml`` + ``extri.yml``) into a rig in mm.

    Parameters
    ----------
    intri_path : path
        ``intri.yml``: ``names`` (the camera order), ``K_<name>`` (3×3),
        ``dist_<name>`` (1×5, or 1×4 meaning k3 = 0; ``D_<name>`` also
        accepted), optionally ``H_<name>`` and ``W_<name>`` (image size).
    extri_path : path
        ``extri.yml``: ``R_<name>`` (3×1 Rodrigues) and/or ``Rot_<name>``
        (3×3), and ``T_<name>`` (3×1).  When both rotations are present they
        must agree (to 1e-4, EasyMocap writes 6 decimals); ``R_`` is used.
    size : (width, height), or mapping name -> (width, height), optional
        Image size.  EasyMocap files hold it only as the optional
        ``H_``/``W_`` entries, so give it here when they are missing; a
        given size overrides them.
    units : {"m", "mm"}
        Units of ``T_<name>``; EasyMocap uses metres.
    check : bool
        Judge the rig's plausibility (see :func:`parse_calibration`).
    fallback_size : callable, optional
        ``fallback_size(name)``: the size of a camera whose file has no
        ``H_``/``W_`` entries and that ``size`` does not give (a sequence
        folder reads it from the camera's frames), or None if unknown.

    Returns
    -------
    Rig
        Cameras in the order of ``names``.
    """
    intri_path, extri_path = Path(intri_path), Path(extri_path)
    exp10 = UNITS[check_units(units, field="units")]
    intri, extri = _fs_open(intri_path), _fs_open(extri_path)
    try:
        cameras = []
        for name in _fs_names(intri, intri_path):
            wi = {"path": intri_path, "camera": name}
            we = {"path": extri_path, "camera": name}
            check_camera_name(name, path=intri_path, field="names")
            K = _fs_array(intri, f"K_{name}", **wi)
            if K is None:
                raise InputError("missing field", field=f"K_{name}", **wi)
            K = check_intrinsics(check_numbers(K, (3, 3), field=f"K_{name}", **wi), field=f"K_{name}", **wi)
            dkey = f"dist_{name}" if not intri.getNode(f"dist_{name}").isNone() else f"D_{name}"
            dist = _fs_array(intri, dkey, **wi)
            if dist is None:
                raise InputError("missing field", field=f"dist_{name}", **wi)
            if dist.size == 4:
                dist = np.append(dist.reshape(4), 0.0)
            dist = check_numbers(dist, (5,), field=dkey, **wi)
            rvec = _fs_array(extri, f"R_{name}", **we)
            rot = _fs_array(extri, f"Rot_{name}", **we)
            if rvec is None and rot is None:
                raise InputError("missing field (neither R_ nor Rot_ is given)",
                                 field=f"R_{name}", **we)
            if rot is not None:
                rot = check_numbers(rot, (3, 3), field=f"Rot_{name}", **we)
                if not np.allclose(rot @ rot.T, np.eye(3), atol=1e-4) or np.linalg.det(rot) <= 0:
                    raise InputError("not a rotation matrix", field=f"Rot_{name}", **we)
            if rvec is not None:
                rvec = check_numbers(rvec, (3,), field=f"R_{name}", **we)
                if rot is not None and not np.allclose(rotation_matrix(rvec), rot, atol=1e-4):
                    raise InputError(f"R_{name} and Rot_{name} are different rotations",
                                     field=f"R_{name}", **we)
            else:
                rvec = rotation_vector(rot)
            T = _fs_array(extri, f"T_{name}", **we)
            if T is None:
                raise InputError("missing field", field=f"T_{name}", **we)
            tvec = check_numbers(T, (3,), exp10=exp10, field=f"T_{name}", **we)
            cameras.append(Camera(name, _easymocap_size(intri, name, size, intri_path, fallback_size),
                                  K, dist, rvec, tvec))
    finally:
        intri.release()
        extri.release()
    rig = Rig(tuple(cameras))
    if not check:
        return rig
    advice = {("millimetres", "m"): 'looks like millimetres, not the metres EasyMocap writes: load with units="mm"',
              ("metres", "mm"): 'looks like metres (as EasyMocap writes them), but read as mm: load with units="m"'}
    _check_plausible(rig, lambda f: advice.get((f.cause, units)),
                     lambda f: {"path": extri_path, "field": "T_*"} if f.camera is None else
                     {"path": intri_path, "camera": f.camera,
                      "field": f"K_{f.camera}" if f.entry == "matrix" else f"W_{f.camera}, H_{f.camera}"})
    return rig


def _easymocap_size(fs: cv2.FileStorage, name: str,
                    size: tuple[int, int] | Mapping[str, tuple[int, int]] | None,
                    path: Path, fallback: Callable[[str], tuple[int, int] | None] | None) -> tuple[int, int]:
    if isinstance(size, Mapping):
        if name not in size:
            raise InputError("no image size given for this camera", camera=name, field="size")
        return check_image_size(size[name], camera=name, field="size")
    if size is not None:
        return check_image_size(size, camera=name, field="size")
    w = _fs_int(fs, f"W_{name}", path=path, camera=name)
    h = _fs_int(fs, f"H_{name}", path=path, camera=name)
    if (w is None or h is None) and fallback is not None:
        found = fallback(name)
        if found is None:
            raise InputError("image size unknown: the file has no H_/W_ entries and the camera no frames",
                             path=path, camera=name, field=f"W_{name}")
        return check_image_size(found, path=path, camera=name, field=f"W_{name}, H_{name}")
    if w is None or h is None:
        raise InputError("image size unknown: the file has no H_/W_ entries; pass size=",
                         path=path, camera=name, field=f"W_{name}")
    return check_image_size((w, h), path=path, camera=name, field=f"W_{name}, H_{name}")
