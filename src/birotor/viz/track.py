"""A run folder (``birotor simulate --out DIR``) read into arrays: :func:`load_run`.

The one reader of a run folder's time series (``timeseries.parquet`` or ``timeseries.csv``) and
``run.json``.  It checks what it reads
and turns every defect into a one-line :class:`~birotor.config.ConfigError` naming the file, the
line or row and the value; :func:`read_timeseries` reads the whole table (every column), and
:func:`vehicle_of_run` rebuilds the run's :class:`~birotor.vehicle.Vehicle` from ``run.json``.
"""

from __future__ import annotations

import dataclasses
import io
import math
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from birotor.config import (
    Bound,
    ConfigError,
    check_float,
    check_path,
    decode_text,
    file_label,
    load_json,
    parse_number,
    shorten,
)

#: Columns of the time series that :func:`load_run` needs (any others are read and ignored).
REQUIRED_COLUMNS: tuple[str, ...] = (
    "t", "x", "y", "z", "phi", "theta", "psi", "x_ref", "y_ref", "z_ref", "tilt1", "tilt2",
)
#: Largest time series read (bytes, about 780 s logged at 1 kHz); longest header and line.
MAX_TIMESERIES_BYTES = 512 << 20
MAX_HEADER_BYTES = 64 << 10
MAX_LINE_CHARS = 1 << 20
#: Bounds on the logged values (|position| m, |t| s, |angle| rad) and the geometry (m).
MAX_POSITION, MAX_TIME, MAX_ANGLE, MAX_GEOMETRY, MIN_ARM = 1e9, 1e12, 1e6, 1e6, 1e-6
_LIMITS = {"t": MAX_TIME, "phi": MAX_ANGLE, "theta": MAX_ANGLE, "psi": MAX_ANGLE,
           "tilt1": MAX_ANGLE, "tilt2": MAX_ANGLE}


@dataclasses.dataclass(frozen=True)
class RunTrack:
    """The checked content of a run folder.

    ``t`` ``(n,)`` s, strictly increasing; ``position`` ``(n, 3)`` m (frame G); ``euler``
    ``(phi, theta, psi)`` ``(n, 3)`` rad; ``reference`` ``(n, 3)`` m; ``tilt`` ``(n, 2)`` rad;
    ``xc, l, zc``: the hubs at ``(xc, +-l, zc)`` in the body frame (m).  From ``run.json``:
    ``status``, ``reason``, ``failed``, ``end_time`` and the controller and trajectory names
    (None where it does not say).
    """

    run_dir: Path
    t: np.ndarray
    position: np.ndarray
    euler: np.ndarray
    reference: np.ndarray
    tilt: np.ndarray
    xc: float
    l: float
    zc: float
    status: str | None = None
    reason: str | None = None
    failed: bool = False
    end_time: float | None = None
    controller: str | None = None
    trajectory: str | None = None

    @property
    def n_rows(self) -> int:
        return int(self.t.shape[0])

    @property
    def flown(self) -> float:
        """Time flown, ``t_last - t_first`` (s)."""
        return float(self.t[-1] - self.t[0])

    @property
    def arm(self) -> float:
        """Centre of mass to a hub, ``|(xc, l, zc)|`` (m)."""
        return math.sqrt(self.xc ** 2 + self.l ** 2 + self.zc ** 2)


def _header(raw: bytes, where: str) -> tuple[str, ...]:
    if not raw:
        raise ConfigError(f"{where}: empty file, expected a header line ({', '.join(REQUIRED_COLUMNS)}, ...)")
    if len(raw) > MAX_HEADER_BYTES:
        raise ConfigError(f"{where}: header line longer than {MAX_HEADER_BYTES} bytes")
    text = decode_text(raw, where, " in the header line").rstrip("\r\n")
    names = tuple(n.strip() for n in text.split(","))
    _check_names(names, where, "header lacks", f"first line: {shorten(text)}", " in the header")
    return names


def _check_names(names: tuple[str, ...], where: str, lacks: str, shown: str, place: str = "") -> None:
    """The columns of a time series hold :data:`REQUIRED_COLUMNS`, each once."""
    missing = [c for c in REQUIRED_COLUMNS if c not in names]
    if missing:
        raise ConfigError(f"{where}: {lacks} column(s) {', '.join(repr(m) for m in missing)}; {shown}")
    twice = next((n for i, n in enumerate(names) if n in names[:i]), None)
    if twice is not None:
        raise ConfigError(f"{where}: column {shorten(twice)} appears twice{place}")


def _first_bad_line(path: Path, names: Sequence[str], where: str) -> str | None:
    """Why numpy could not read the table: its first bad line (lines split as numpy split them,
    at ``\\n``, ``\\r\\n`` or a lone ``\\r``), or None where every line is fine."""
    with path.open("rb") as fh:
        fh.readline(MAX_HEADER_BYTES + 1)
        lineno = 1
        while raw := fh.readline(MAX_LINE_CHARS + 1):
            if len(raw) > MAX_LINE_CHARS:
                return f"line {lineno + 1} is longer than {MAX_LINE_CHARS} bytes"
            for part in raw.removesuffix(b"\n").removesuffix(b"\r").split(b"\r"):
                lineno += 1
                if not part:
                    continue  # numpy skips empty lines too
                if b"\x00" in part:
                    return f"a binary file, not text (NUL byte on line {lineno})"
                try:
                    fields = part.decode("utf-8").split(",")
                except UnicodeDecodeError as err:
                    return f"not a text (UTF-8) file: invalid byte on line {lineno}, column {err.start + 1}"
                if len(fields) != len(names):
                    return (f"line {lineno} has {len(fields)} fields, the header has {len(names)}: "
                            f"{shorten(','.join(fields))}")
                for name, field in zip(names, fields, strict=True):
                    try:
                        parse_number(field)
                    except ValueError:
                        return f"line {lineno}, column {shorten(name)}: not a number: {shorten(field)}"
    return None


def _read_parquet(p: Path, where: str) -> tuple[tuple[str, ...], np.ndarray]:
    """A ``timeseries.parquet``: float64 columns, :data:`REQUIRED_COLUMNS` among them."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        schema = pq.read_schema(p)
    except (pa.ArrowException, OSError, ValueError) as exc:
        raise ConfigError(f"{where}: not a Parquet file: {shorten(str(exc), 200)}") from None
    names = tuple(schema.names)
    _check_names(names, where, "lacks", f"columns: {shorten(list(names))}")
    other = next((f for f in schema if f.type != pa.float64()), None)
    if other is not None:
        raise ConfigError(f"{where}: column {shorten(other.name)} must be float64, got {other.type}")
    try:
        table = pq.read_table(p)
    except (pa.ArrowException, OSError, ValueError) as exc:
        raise ConfigError(f"{where}: cannot read the table: {shorten(str(exc), 200)}") from None
    if table.num_rows == 0:
        raise ConfigError(f"{where}: no data rows (at least 1 is needed)")
    data = np.stack([table.column(n).to_numpy(zero_copy_only=False) for n in names], axis=1)
    return names, np.asarray(data, dtype=np.float64)


def read_timeseries(path: str | Path, what: str | None = None) -> tuple[tuple[str, ...], np.ndarray]:
    """A run's time series, ``timeseries.parquet`` or ``timeseries.csv`` (by the suffix): its
    column names and its rows, a float array ``(n, columns)``.

    Every row must have a number per column; the columns must hold :data:`REQUIRED_COLUMNS`
    (Parquet: float64 columns; CSV: empty lines are skipped).  Values are checked by
    :func:`load_run`, not here.
    """
    p = check_path(path, what or "timeseries")
    where = what or file_label(p)
    try:
        if p.is_dir():
            raise ConfigError(f"{where}: is a folder, not a file")
        if not p.is_file():
            raise ConfigError(f"{where}: " + ("not a regular file" if p.exists() else "file not found"))
        if (size := p.stat().st_size) > MAX_TIMESERIES_BYTES:
            raise ConfigError(f"{where}: {size} bytes, larger than {MAX_TIMESERIES_BYTES} bytes")
        if p.suffix == ".parquet":
            return _read_parquet(p, where)
        with p.open("rb") as fh:
            names = _header(fh.readline(MAX_HEADER_BYTES + 1), where)
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")  # "input contained no data": checked below
                    data = np.loadtxt(io.TextIOWrapper(fh, encoding="utf-8", newline=None), delimiter=",",
                                      comments=None, ndmin=2, dtype=np.float64)
            except (ValueError, UnicodeError, OverflowError) as exc:
                why = _first_bad_line(p, names, where) or f"cannot read the table: {shorten(str(exc), 200)}"
                raise ConfigError(f"{where}: {why}") from None
    except OSError as exc:
        raise ConfigError(f"{where}: cannot read: {exc.strerror or exc}") from None
    if data.shape[0] == 0:
        raise ConfigError(f"{where}: no data rows (at least 1 is needed)")
    if data.shape[1] != len(names):
        raise ConfigError(f"{where}: the rows have {data.shape[1]} fields, the header has {len(names)}")
    return names, data


def _check_column(where: str, name: str, col: np.ndarray) -> None:
    limit = _LIMITS.get(name, MAX_POSITION)
    bad = np.flatnonzero(~(np.abs(col) <= limit))  # NaN fails the comparison too
    if bad.size:
        v = float(col[bad[0]])
        what = "finite" if not math.isfinite(v) else f"at most {limit:g} in magnitude"
        raise ConfigError(f"{where}: column '{name}' must be {what}, got {v!r} in data row {bad[0] + 1}")


def _text(info: dict[str, Any], key: str, where: str | None) -> str | None:
    """``info[key]``: a string or None; anything else raises where ``where`` is given."""
    v = info.get(key)
    if v is None or isinstance(v, str):
        return v
    if where is not None:
        raise ConfigError(f"{where}: '{key}' must be a string, got {shorten(v)}")
    return None


def check_folder(path: str | Path, what: str) -> Path:
    """``path`` as a folder that exists, or one line naming ``what`` and why not."""
    d = check_path(path, what)
    try:
        if not d.is_dir():
            why = "not a folder" if d.exists() else "no such folder"
            raise ConfigError(f"{what} {file_label(d)}: {why}")
    except OSError as exc:
        raise ConfigError(f"{what} {file_label(d)}: cannot read: {exc.strerror or exc}") from None
    return d


def timeseries_path(run_dir: Path) -> Path:
    """The time series of a run folder: ``timeseries.parquet``, else ``timeseries.csv`` (the
    Parquet name where neither is there)."""
    pq_path, csv_path = run_dir / "timeseries.parquet", run_dir / "timeseries.csv"
    return pq_path if pq_path.exists() or not csv_path.exists() else csv_path


def load_run(run_dir: str | Path) -> RunTrack:
    """Read and check a run folder: its time series (:func:`timeseries_path`; its
    :data:`REQUIRED_COLUMNS`) and ``run.json``.

    Raises
    ------
    ConfigError
        One line naming the file and the value: the folder or a file missing; a header without
        :data:`REQUIRED_COLUMNS`; a field that is not a number; a non-finite or implausibly
        large value in a required column; no data row; ``t`` not strictly increasing;
        ``run.json`` not strict JSON or without numbers ``config.vehicle`` ``xc``, ``l`` (> 0), ``zc``.
    """
    d = check_folder(run_dir, "run folder")
    csv_path, json_path = timeseries_path(d), d / "run.json"
    for f in (csv_path, json_path):
        if not f.exists():
            raise ConfigError(f"{file_label(f)}: file not found (a run folder, as written by "
                              "'birotor simulate --out DIR', holds timeseries.parquet or "
                              "timeseries.csv, and run.json)")
    jwhere = file_label(json_path)
    info = load_json(json_path, jwhere)
    if not isinstance(info, dict):
        raise ConfigError(f"{jwhere}: must be a JSON object, got {shorten(info)}")
    config = info.get("config")
    if not isinstance(config, dict):
        raise ConfigError(f"{jwhere}: 'config' must be an object holding the run's config, got "
                          f"{shorten(config)}")
    vehicle = config.get("vehicle")
    if not isinstance(vehicle, dict):
        raise ConfigError(f"{jwhere}: 'config.vehicle' must be an object holding xc, l, zc, got "
                          f"{shorten(vehicle)}")
    geometry = {}
    for key, bound in (("xc", Bound(ge=-MAX_GEOMETRY, le=MAX_GEOMETRY)),
                       ("l", Bound(ge=MIN_ARM, le=MAX_GEOMETRY, why="the arm length is positive")),
                       ("zc", Bound(ge=-MAX_GEOMETRY, le=MAX_GEOMETRY))):
        if key not in vehicle:
            raise ConfigError(f"{jwhere}: 'config.vehicle' lacks '{key}' (the rotor hubs sit at "
                              "(xc, +-l, zc) in the body frame)")
        geometry[key] = check_float(f"config.vehicle.{key}", vehicle[key], jwhere, bound)
    meta = {"status": _text(info, "status", jwhere), "reason": _text(info, "reason", jwhere)}
    meta["failed"] = info.get("failed", False)
    if not isinstance(meta["failed"], bool):
        raise ConfigError(f"{jwhere}: 'failed' must be true or false, got {shorten(meta['failed'])}")
    if info.get("end_time") is not None:
        meta["end_time"] = check_float("end_time", info["end_time"], jwhere)
    ctrl, traj = config.get("controller"), config.get("trajectory")

    cwhere = file_label(csv_path)
    names, data = read_timeseries(csv_path, cwhere)
    col = {n: data[:, names.index(n)] for n in REQUIRED_COLUMNS}
    for n in REQUIRED_COLUMNS:
        _check_column(cwhere, n, col[n])
    t = np.ascontiguousarray(col["t"])
    bad = np.flatnonzero(~(np.diff(t) > 0))
    if bad.size:
        i = int(bad[0])
        raise ConfigError(f"{cwhere}: 't' must increase strictly, but data row {i + 2} has t = "
                          f"{float(t[i + 1])!r} after t = {float(t[i])!r}")
    stack = lambda *ns: np.stack([col[n] for n in ns], axis=1)
    return RunTrack(
        run_dir=d, t=t, position=stack("x", "y", "z"), euler=stack("phi", "theta", "psi"),
        reference=stack("x_ref", "y_ref", "z_ref"), tilt=stack("tilt1", "tilt2"), **geometry, **meta,
        controller=_text(ctrl, "name", None) if isinstance(ctrl, dict) else None,
        trajectory=_text(traj, "kind", None) if isinstance(traj, dict) else None,
    )


def vehicle_of_run(run_dir: str | Path) -> Any:
    """The :class:`~birotor.vehicle.Vehicle` of a run folder, rebuilt from every field of
    ``run.json``'s ``config.vehicle`` (less ``file``, the file it came from).

    Raises :class:`~birotor.config.ConfigError` (one line naming ``run.json``) where the table is
    missing or incomplete.
    """
    from birotor.vehicle import vehicle_from_mapping

    path = Path(run_dir) / "run.json"
    where = file_label(path)
    info = load_json(path, where)
    config = info.get("config") if isinstance(info, dict) else None
    vehicle = config.get("vehicle") if isinstance(config, dict) else None
    if not isinstance(vehicle, dict):
        raise ConfigError(f"{where}: no 'config.vehicle' table to rebuild the vehicle from")
    return vehicle_from_mapping({k: v for k, v in vehicle.items() if k != "file"}, f"{where} config.vehicle")
