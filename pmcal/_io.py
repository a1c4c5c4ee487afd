"""Measurement, plan and parameter files (CSV and JSON, SI units: m, rad).

Measurement and plan files are CSV: ``#`` comment lines (a header comment states the
mechanism and the units), one header row, then one row per pose. Columns, in any order:

``leg``
    Optional. The leg whose experiment the pose belongs to; empty when every leg uses the pose.
one column per pose coordinate
    Named as the mechanism names them (``x``, ``y``), in the coordinate's SI unit.
``q<leg>``
    One per leg: that leg's joint reading (``q1``, ``q2``), in the joint's SI unit.
``pose_id``
    Optional. The commanded pose the row is a visit of: rows with the same label are repeated
    visits of one commanded pose (ISO 9283 accuracy and repeatability); empty for no repeat.

Parameter files are JSON (``"format": "pmcal-parameters"``). Floats are written with
``repr`` precision, so a round trip is exact to the bit. Every writer is atomic: the text is
built in memory, written to a temporary file in the target directory and moved into place
with :func:`os.replace`; on failure nothing is written and an existing file is untouched.
Nothing read from a file is ever evaluated.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ._measurements import COMMON, Measurements
from ._model import KinematicModel
from ._parameters import ParameterSet
from .exceptions import MeasurementFileError, ParameterFileError, PmcalError

__all__ = [
    "LEG_COLUMN",
    "POSE_ID_COLUMN",
    "PARAMETER_FORMAT",
    "PARAMETER_FORMAT_VERSION",
    "measurement_columns",
    "write_measurements",
    "read_measurements",
    "write_plan",
    "write_parameters",
    "read_parameters",
]

LEG_COLUMN = "leg"
POSE_ID_COLUMN = "pose_id"
PARAMETER_FORMAT = "pmcal-parameters"
PARAMETER_FORMAT_VERSION = 1
_RESERVED = ("format", "version", "mechanism", "plugin_version", "units", "legs", "covariance", "provenance")


# -- helpers ---------------------------------------------------------------------------------
def _ordinary_mode(path: str) -> None:
    """Give a temporary file from :func:`tempfile.mkstemp` (mode 0600) an ordinary file's mode (0666 & ~umask)."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(path, 0o666 & ~umask)


def _atomic_write(path: str | os.PathLike, text: str, error: type[PmcalError]) -> None:
    """Write ``text`` to ``path`` atomically (temporary file + :func:`os.replace`)."""
    path = Path(path)
    directory = path.parent if str(path.parent) else Path(".")
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=directory)
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        _ordinary_mode(tmp)
        os.replace(tmp, path)
        tmp = None
    except OSError as exc:
        raise error(f"{path}: cannot write: {exc.strerror or exc}") from exc
    finally:
        if tmp is not None:
            try:
                os.unlink(tmp)
            except OSError:  # pragma: no cover
                pass


def _read_text(path: str | os.PathLike, error: type[PmcalError]) -> str:
    try:
        with open(path, encoding="utf-8-sig", newline="") as fh:  # tolerate a spreadsheet's BOM
            return fh.read()
    except UnicodeDecodeError as exc:
        raise error(f"{path}: not a UTF-8 text file ({exc.reason} at byte {exc.start})") from exc
    except OSError as exc:
        raise error(f"{path}: cannot read: {exc.strerror or exc}") from exc


def _plugin_version(model: KinematicModel) -> str | None:
    try:
        from ._registry import get_registry

        return get_registry().provider(model.name).version
    except Exception:  # a model built from an unregistered spec has no provider
        return None


def _joint_column(leg: str) -> str:
    return f"q{leg}"


def measurement_columns(model: KinematicModel) -> list[str]:
    """The columns of a measurement or plan file: ``leg``, the pose coordinates, ``q<leg>``.

    Returns
    -------
    list of str
        The column names, in the order files are written.
    """
    return [LEG_COLUMN, *model.pose_names, *(_joint_column(leg) for leg in model.legs)]


def _units_comment(model: KinematicModel) -> str:
    spec = model.spec
    pose = ", ".join(f"{c.name} [{c.unit}]" for c in spec.pose)
    joints = ", ".join(f"{_joint_column(leg)} [{spec.leg.joint.unit}]" for leg in model.legs)
    return f"SI units: {pose}; joint readings {joints}"


def _provenance_record(model: KinematicModel, record: Mapping[str, Any] | None) -> Mapping[str, Any]:
    from ._provenance import provenance

    return provenance(model) if record is None else record


def _csv_text(model: KinematicModel, kind: str, poses, joints, legs, comment: str | None,
              record: Mapping[str, Any] | None = None, pose_id=None) -> str:
    from ._provenance import provenance_lines

    poses = np.asarray(poses, float)
    joints = np.asarray(joints, float)
    legs = np.asarray(legs, int).reshape(-1)
    N = poses.shape[0]
    if poses.shape != (N, model.n_pose) or joints.shape != (N, model.n_legs) or legs.shape != (N,):
        raise MeasurementFileError(
            f"{kind}: inconsistent shapes poses {poses.shape}, joints {joints.shape}, leg {legs.shape}; "
            f"expected (N, {model.n_pose}), (N, {model.n_legs}), (N,)"
        )
    for name, arr in (("pose", poses), ("joint", joints)):
        if not np.isfinite(arr).all():
            i = int(np.argwhere(~np.isfinite(arr))[0][0])
            raise MeasurementFileError(f"{kind}: row {i}: {name} value is not finite; refusing to write it")
    if ((legs < COMMON) | (legs >= model.n_legs)).any():
        bad = int(legs[(legs < COMMON) | (legs >= model.n_legs)][0])
        raise MeasurementFileError(f"{kind}: leg index {bad} out of range -1..{model.n_legs - 1}")
    buf = io.StringIO()
    buf.write(f"# pmcal {kind} file\n")
    buf.write(f"# mechanism: {model.name}\n")
    buf.write(f"# {_units_comment(model)}\n")
    buf.write("# leg: the leg whose experiment the pose belongs to; empty = every leg uses the pose\n")
    if pose_id is not None:
        buf.write(f"# {POSE_ID_COLUMN}: rows with the same label are visits of one commanded pose\n")
    if comment:
        for line in str(comment).splitlines():
            buf.write(f"# {line}\n")
    for line in provenance_lines(_provenance_record(model, record)):
        buf.write(f"# {line}\n")
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(measurement_columns(model) + ([POSE_ID_COLUMN] if pose_id is not None else []))
    for i in range(N):
        w.writerow([
            "" if legs[i] == COMMON else model.legs[legs[i]],
            *(repr(float(v)) for v in poses[i]),
            *(repr(float(v)) for v in joints[i]),
            *([str(pose_id[i])] if pose_id is not None else []),
        ])
    return buf.getvalue()


# -- measurements ----------------------------------------------------------------------------
def write_measurements(path: str | os.PathLike, model: KinematicModel, measurements: Measurements, *,
                       comment: str | None = None, provenance: Mapping[str, Any] | None = None) -> None:
    """Write measurements to a CSV file (atomically, bit-exact floats).

    Parameters
    ----------
    path : str or PathLike
    model : KinematicModel
        The mechanism measured (names the columns).
    measurements : Measurements
    comment : str, optional
        Extra comment lines written after the header comment.
    provenance : dict, optional
        The provenance record (:mod:`pmcal._provenance`: versions, date, command, input files'
        SHA-256), written as comment lines; default one naming this process's command line.

    Raises
    ------
    MeasurementFileError
        When the measurements do not fit the mechanism or the file cannot be written.
    """
    text = _csv_text(model, "measurements", measurements.poses, measurements.joints, measurements.leg, comment,
                     provenance, measurements.pose_id)
    _atomic_write(path, text, MeasurementFileError)


def write_plan(path: str | os.PathLike, model: KinematicModel, poses, legs, commands, *,
               comment: str | None = None, provenance: Mapping[str, Any] | None = None) -> None:
    """Write a measurement plan: the poses to visit and the joint commands that reach them.

    The plan has the columns of a measurement file, the ``q`` columns holding the commands of
    the nominal (or given) model, so it can be filled in with the measured values and read
    back by :func:`read_measurements`.

    Parameters
    ----------
    path : str or PathLike
    model : KinematicModel
    poses : array_like, shape (N, m)
        Designed poses (SI units).
    legs : array_like of int, shape (N,)
        Leg index of each pose, -1 for a pose every leg uses.
    commands : array_like, shape (N, n_legs)
        Joint commands (SI units).
    comment : str, optional
        Extra comment lines written after the header comment.
    provenance : dict, optional
        The provenance record, written as comment lines (as in :func:`write_measurements`).
    """
    text = _csv_text(model, "plan", poses, commands, legs,
                     comment or "q columns: nominal-model joint commands; replace pose and q cells by the measured values",
                     provenance)
    _atomic_write(path, text, MeasurementFileError)


def read_measurements(path: str | os.PathLike, model: KinematicModel) -> Measurements:
    """Read a measurement (or filled-in plan) CSV file.

    Parameters
    ----------
    path : str or PathLike
    model : KinematicModel
        The mechanism measured.

    Returns
    -------
    Measurements
        ``source`` is the file name and ``lines`` the 1-based physical line of every row.

    Raises
    ------
    MeasurementFileError
        Naming the file, line and column: missing, duplicate or unknown column, unknown leg,
        non-numeric, NaN or infinite cell, wrong number of cells, no header or no data rows,
        or a header comment naming another mechanism.
    """
    src = str(path)
    text = _read_text(path, MeasurementFileError)
    expected = [*measurement_columns(model), POSE_ID_COLUMN]
    required = expected[1:-1]
    header: list[str] | None = None
    index: dict[str, int] = {}
    header_line = 0
    poses, joints, legs, lines, ids = [], [], [], [], []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        stripped = raw.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            body = stripped[1:].strip()
            if header is None and body.lower().startswith("mechanism:"):
                named = body.split(":", 1)[1].strip()
                if named and named != model.name:
                    raise MeasurementFileError(
                        f"{src}, line {lineno}: the file is for mechanism {named!r}, not {model.name!r}"
                    )
            continue
        try:
            cells = next(csv.reader([raw]))
        except csv.Error as exc:
            raise MeasurementFileError(f"{src}, line {lineno}: malformed CSV: {exc}") from exc
        cells = [c.strip() for c in cells]
        if header is None:
            header, header_line = cells, lineno
            for col, name in enumerate(cells, start=1):
                if name in index:
                    raise MeasurementFileError(
                        f"{src}, line {lineno}, column {col}: duplicate column {name!r} "
                        f"(also column {index[name] + 1})"
                    )
                if name not in expected:
                    raise MeasurementFileError(
                        f"{src}, line {lineno}, column {col}: unknown column {name!r}; "
                        f"expected columns {expected} ({LEG_COLUMN!r} and {POSE_ID_COLUMN!r} optional)"
                    )
                index[name] = col - 1
            missing = [c for c in required if c not in index]
            if missing:
                raise MeasurementFileError(
                    f"{src}, line {lineno}: missing column(s) {missing}; expected columns {expected} "
                    f"({LEG_COLUMN!r} and {POSE_ID_COLUMN!r} optional)"
                )
            continue
        if len(cells) != len(header):
            raise MeasurementFileError(
                f"{src}, line {lineno}: {len(cells)} cells, but the header (line {header_line}) has {len(header)} columns"
            )
        k = COMMON
        if LEG_COLUMN in index:
            name = cells[index[LEG_COLUMN]]
            if name:
                if name not in model.legs:
                    raise MeasurementFileError(
                        f"{src}, line {lineno}, column {index[LEG_COLUMN] + 1} ({LEG_COLUMN!r}): unknown leg "
                        f"{name!r}; legs of {model.name} are {list(model.legs)} (empty = every leg)"
                    )
                k = model.legs.index(name)

        def number(column: str) -> float:
            col = index[column]
            cell = cells[col]
            where = f"{src}, line {lineno}, column {col + 1} ({column!r})"
            if not cell:
                raise MeasurementFileError(f"{where}: empty cell; a number (SI units) is required")
            try:
                value = float(cell)
            except ValueError:
                raise MeasurementFileError(f"{where}: {cell!r} is not a number") from None
            if not math.isfinite(value):
                raise MeasurementFileError(f"{where}: {cell!r} is not a finite number")
            return value

        poses.append([number(c) for c in model.pose_names])
        joints.append([number(_joint_column(leg)) for leg in model.legs])
        legs.append(k)
        lines.append(lineno)
        ids.append(cells[index[POSE_ID_COLUMN]] if POSE_ID_COLUMN in index else "")
    if header is None:
        raise MeasurementFileError(f"{src}: empty file: no header row (expected columns {expected})")
    if not poses:
        raise MeasurementFileError(f"{src}, line {header_line}: no data rows after the header")
    return Measurements(
        np.array(poses, float), np.array(joints, float), np.array(legs, int), src, np.array(lines, int),
        np.array(ids, dtype=object) if POSE_ID_COLUMN in index else None,
    )


# -- parameters ------------------------------------------------------------------------------
def _flat_names(model: KinematicModel) -> list[str]:
    return [f"{leg}.{p}" for leg in model.legs for p in model.parameter_names]


def write_parameters(path: str | os.PathLike, model: KinematicModel, params: ParameterSet, *,
                     covariance=None, std=None, extra: Mapping[str, Any] | None = None,
                     provenance: Mapping[str, Any] | None = None) -> None:
    """Write a parameter file (JSON, SI units), atomically.

    Parameters
    ----------
    path : str or PathLike
    model : KinematicModel
    params : ParameterSet
        Values of every leg's parameters.
    covariance : array_like, shape (n_legs * n_params,)*2, optional
        Parameter covariance, legs in order then parameters in order.
    std : array_like, shape (n_legs, n_params) or (n_legs * n_params,), optional
        Standard errors; default the square roots of the covariance's diagonal.
    extra : mapping, optional
        More JSON-ready top-level entries (e.g. ``{"report": ...}``); may not replace the
        format's own keys.
    provenance : dict, optional
        The ``"provenance"`` entry (versions, date, command, input files' SHA-256); default one
        naming this process's command line.

    Raises
    ------
    ParameterFileError
        On mismatching shapes, non-finite values, reserved extra keys or a write failure.
    """
    L, n = model.n_legs, model.n_params
    if params.legs != model.legs or params.names != model.parameter_names:
        raise ParameterFileError(
            f"{path}: parameter set for legs {list(params.legs)} / parameters {list(params.names)} "
            f"does not match {model.name} (legs {list(model.legs)}, parameters {list(model.parameter_names)})"
        )
    cov = None
    if covariance is not None:
        cov = np.asarray(covariance, float)
        if cov.shape != (L * n, L * n):
            raise ParameterFileError(f"{path}: covariance has shape {cov.shape}, expected {(L * n, L * n)}")
        if not np.isfinite(cov).all():
            raise ParameterFileError(f"{path}: covariance has non-finite entries; refusing to write it")
    if std is None and cov is not None:
        std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    if std is not None:
        std = np.asarray(std, float).reshape(-1)
        if std.size != L * n or not np.isfinite(std).all():
            raise ParameterFileError(f"{path}: std must hold {L * n} finite values, got {std.size}")
        std = std.reshape(L, n)
    units = [p.unit for p in model.spec.leg.parameters]
    legs = []
    for k, leg in enumerate(model.legs):
        entries = []
        for j, name in enumerate(model.parameter_names):
            e: dict[str, Any] = {"name": name, "value": float(params.array[k, j]), "unit": units[j]}
            if std is not None:
                e["std"] = float(std[k, j])
            entries.append(e)
        legs.append({"leg": leg, "parameters": entries})
    doc: dict[str, Any] = {
        "format": PARAMETER_FORMAT,
        "version": PARAMETER_FORMAT_VERSION,
        "mechanism": model.name,
        "plugin_version": _plugin_version(model),
        "units": "SI (m, rad)",
        "legs": legs,
        "covariance": None if cov is None else {"order": _flat_names(model), "matrix": cov.tolist()},
        "provenance": dict(_provenance_record(model, provenance)),
    }
    for key, value in (extra or {}).items():
        if key in _RESERVED:
            raise ParameterFileError(f"{path}: extra entry {key!r} would replace a key of the format")
        doc[key] = value
    try:
        text = json.dumps(doc, indent=2, allow_nan=False) + "\n"
    except (TypeError, ValueError) as exc:
        raise ParameterFileError(f"{path}: cannot encode as JSON: {exc}") from exc
    _atomic_write(path, text, ParameterFileError)


def _reject_constant(name: str):
    raise ValueError(f"{name} is not a finite number")


def _finite(src: str, where: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterFileError(f"{src}: {where}: {value!r} is not a number")
    value = float(value)
    if not math.isfinite(value):
        raise ParameterFileError(f"{src}: {where}: {value!r} is not a finite number")
    return value


def read_parameters(path: str | os.PathLike, model: KinematicModel) -> tuple[ParameterSet, np.ndarray | None]:
    """Read a parameter file written by :func:`write_parameters`.

    Parameters
    ----------
    path : str or PathLike
    model : KinematicModel
        The mechanism the file must be for.

    Returns
    -------
    params : ParameterSet
    covariance : ndarray, shape (n_legs * n_params,)*2, or None
        In the model's order (legs, then parameters), whatever the order in the file.

    Raises
    ------
    ParameterFileError
        Naming the file, leg and parameter: not JSON, wrong format or version, another
        mechanism, a missing, duplicate or unknown leg or parameter, a unit other than the
        mechanism's, a non-finite number, or a malformed covariance.
    """
    src = str(path)
    text = _read_text(path, ParameterFileError)
    try:
        doc = json.loads(text, parse_constant=_reject_constant)
    except (json.JSONDecodeError, ValueError) as exc:
        raise ParameterFileError(f"{src}: not a valid JSON parameter file: {exc}") from exc
    if not isinstance(doc, dict):
        raise ParameterFileError(f"{src}: expected a JSON object with \"format\": {PARAMETER_FORMAT!r}")
    if doc.get("format") != PARAMETER_FORMAT:
        raise ParameterFileError(f"{src}: \"format\" is {doc.get('format')!r}, expected {PARAMETER_FORMAT!r}")
    if doc.get("version") != PARAMETER_FORMAT_VERSION:
        raise ParameterFileError(
            f"{src}: format version {doc.get('version')!r} is not supported (this pmcal reads version "
            f"{PARAMETER_FORMAT_VERSION})"
        )
    if doc.get("mechanism") != model.name:
        raise ParameterFileError(f"{src}: the file is for mechanism {doc.get('mechanism')!r}, not {model.name!r}")
    legs_doc = doc.get("legs")
    if not isinstance(legs_doc, list):
        raise ParameterFileError(f"{src}: \"legs\" must be a list of {{\"leg\", \"parameters\"}} objects")
    units = {p.name: p.unit for p in model.spec.leg.parameters}
    values: dict[str, dict[str, float]] = {}
    for i, entry in enumerate(legs_doc):
        if not isinstance(entry, dict) or "leg" not in entry or not isinstance(entry.get("parameters"), list):
            raise ParameterFileError(f"{src}: legs[{i}] must be an object with \"leg\" and a \"parameters\" list")
        leg = str(entry["leg"])
        if leg not in model.legs:
            raise ParameterFileError(f"{src}: leg {leg!r}: unknown leg; legs of {model.name} are {list(model.legs)}")
        if leg in values:
            raise ParameterFileError(f"{src}: leg {leg!r}: listed twice")
        row: dict[str, float] = {}
        for p in entry["parameters"]:
            if not isinstance(p, dict) or "name" not in p:
                raise ParameterFileError(f"{src}: leg {leg!r}: every parameter must be an object with \"name\" and \"value\"")
            name = str(p["name"])
            if name not in units:
                raise ParameterFileError(
                    f"{src}: leg {leg!r}, parameter {name!r}: unknown parameter; expected {list(model.parameter_names)}"
                )
            if name in row:
                raise ParameterFileError(f"{src}: leg {leg!r}, parameter {name!r}: listed twice")
            if "value" not in p:
                raise ParameterFileError(f"{src}: leg {leg!r}, parameter {name!r}: no \"value\"")
            if "unit" in p and p["unit"] != units[name]:
                raise ParameterFileError(
                    f"{src}: leg {leg!r}, parameter {name!r}: unit {p['unit']!r}, expected {units[name]!r} (SI)"
                )
            row[name] = _finite(src, f"leg {leg!r}, parameter {name!r}", p["value"])
            if "std" in p and p["std"] is not None:
                _finite(src, f"leg {leg!r}, parameter {name!r}, std", p["std"])
        missing = [n for n in model.parameter_names if n not in row]
        if missing:
            raise ParameterFileError(f"{src}: leg {leg!r}: missing parameter(s) {missing}")
        values[leg] = row
    missing_legs = [leg for leg in model.legs if leg not in values]
    if missing_legs:
        raise ParameterFileError(f"{src}: missing leg(s) {missing_legs}; legs of {model.name} are {list(model.legs)}")
    params = ParameterSet.from_mapping(model.legs, model.parameter_names, values)
    return params, _read_covariance(src, model, doc.get("covariance"))


def _read_covariance(src: str, model: KinematicModel, cov_doc: Any) -> np.ndarray | None:
    if cov_doc is None:
        return None
    names = _flat_names(model)
    if not isinstance(cov_doc, dict) or not isinstance(cov_doc.get("order"), list) or not isinstance(cov_doc.get("matrix"), list):
        raise ParameterFileError(f"{src}: covariance must be null or {{\"order\": [...], \"matrix\": [[...]]}}")
    order = [str(o) for o in cov_doc["order"]]
    if sorted(order) != sorted(names) or len(set(order)) != len(order):
        missing = [n for n in names if n not in order]
        unknown = [o for o in order if o not in names]
        raise ParameterFileError(
            f"{src}: covariance order must list every leg.parameter once; missing {missing}, unknown {unknown}"
        )
    matrix = cov_doc["matrix"]
    size = len(names)
    if len(matrix) != size or any(not isinstance(r, list) or len(r) != size for r in matrix):
        raise ParameterFileError(f"{src}: covariance matrix must be {size} x {size}")
    M = np.empty((size, size))
    for i, r in enumerate(matrix):
        for j, v in enumerate(r):
            M[i, j] = _finite(src, f"covariance [{order[i]}, {order[j]}]", v)
    perm = [order.index(n) for n in names]
    return M[np.ix_(perm, perm)]
