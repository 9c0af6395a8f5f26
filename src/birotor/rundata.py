"""What a command wrote, read back into Python: :func:`load_run`, :func:`load_study`,
:func:`load_tuning` and :func:`folder_kind`.

A run folder (``birotor simulate --out DIR``) holds its time series (``timeseries.parquet``, or
``timeseries.csv`` with ``--format csv``; none with ``sim.series`` other than ``"full"``),
``metrics.json`` and ``run.json``; a study folder (``birotor montecarlo``) ``runs.parquet`` (one
row per run), ``summary.json`` and ``run.json``; a tuning folder (``birotor tune``)
``history.csv``, ``gains.toml`` and ``run.json``.  Every file is checked as it is read: a missing
or damaged one is refused in one line (:class:`~birotor.config.ConfigError`) naming it.

The columns of a time series are those of :mod:`birotor.recorder` (:data:`birotor.conventions`
frames and units: SI, radians): ``t``, the 12 states, the reference, the virtual inputs, the
actuator commands and the controller's logged ``info``.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING, Any

from birotor.config import ConfigError, file_label, load_json, shorten

if TYPE_CHECKING:
    import pandas as pd

#: The kinds of output folder :func:`folder_kind` tells apart, by the file that marks each.
MARKERS: dict[str, str] = {
    "run": "metrics.json",
    "study": "runs.parquet",
    "tuning": "history.csv",
    "compare": "compare.json",
}


def _folder(path: str | Path, what: str) -> Path:
    from birotor.viz.track import check_folder

    return check_folder(path, what)


def _required(d: Path, name: str, kind: str, command: str) -> Path:
    """``d / name``, which a ``kind`` folder holds, or one line saying so."""
    p = d / name
    if not p.is_file():
        raise ConfigError(f"{file_label(p)}: file not found (a {kind} folder, as written by "
                          f"'{command} --out DIR', holds {name})")
    return p


def folder_kind(path: str | Path) -> str:
    """``"run"``, ``"study"``, ``"tuning"`` or ``"compare"``: what wrote the folder ``path``
    (:data:`MARKERS`); one line naming the folder where it is none of them."""
    d = _folder(path, "folder")
    for kind, marker in MARKERS.items():
        if (d / marker).is_file():
            return kind
    raise ConfigError(
        f"folder {file_label(d)}: not an output folder of birotor (a run holds metrics.json, a study "
        "runs.parquet, a tuning history.csv, a comparison compare.json)"
    )


def _record(d: Path, name: str) -> dict[str, Any]:
    p = d / name
    if not p.is_file():
        raise ConfigError(f"{file_label(p)}: file not found")
    data = load_json(p, file_label(p))
    if not isinstance(data, dict):
        raise ConfigError(f"{file_label(p)}: must be a JSON object, got {shorten(data)}")
    return data


def _label(config: dict[str, Any]) -> str:
    """``"cbfl on circle (rigid)"`` from a resolved config."""
    ctrl = config.get("controller") if isinstance(config.get("controller"), dict) else {}
    traj = config.get("trajectory") if isinstance(config.get("trajectory"), dict) else {}
    plant = config.get("plant") if isinstance(config.get("plant"), dict) else {}
    text = f"{ctrl.get('name', '?')} on {traj.get('kind', '?')}"
    return text + ("" if plant.get("name", "paper") == "paper" else f" ({plant.get('name')})")


@dataclasses.dataclass(frozen=True)
class Run:
    """A run folder read back (:func:`load_run`).

    Attributes
    ----------
    path : the folder.
    timeseries : one row per logged step (``t`` s, states, reference, virtual inputs, actuator
        commands, the controller's info; float64), or None where the run logged no full rows.
    metrics : ``metrics.json`` (Table 4 integrals, errors, status, reason, end time, ...).
    record : ``run.json`` (the resolved config, seed, versions, status, timing, argv).
    """

    path: Path
    timeseries: pd.DataFrame | None
    metrics: dict[str, Any]
    record: dict[str, Any]

    @property
    def config(self) -> dict[str, Any]:
        """The resolved config the run flew (``run.json``'s ``config``)."""
        return self.record.get("config", {})

    @property
    def status(self) -> str:
        return str(self.metrics.get("status", self.record.get("status", "?")))

    @property
    def reason(self) -> str:
        return str(self.metrics.get("reason", self.record.get("reason", "")))

    @property
    def end_time(self) -> float:
        return float(self.metrics.get("end_time", float("nan")))

    @property
    def label(self) -> str:
        """``"cbfl on circle (rigid)"``."""
        return _label(self.config)


def load_run(path: str | Path) -> Run:
    """Read a run folder (``birotor simulate --out DIR``; the reproduction's ``runs/*``).

    Returns
    -------
    Run
        Its time series as a :class:`pandas.DataFrame` (``timeseries.parquet`` or
        ``timeseries.csv``; None where the run logged none), ``metrics.json`` and ``run.json``.

    Raises
    ------
    ConfigError
        One line naming the file: the folder or ``metrics.json``/``run.json`` missing or not
        JSON objects; a time series that does not read back (:func:`birotor.viz.track.read_timeseries`:
        not a table of numbers, a required column missing).
    """
    import pandas as pd

    from birotor.viz.track import read_timeseries, timeseries_path

    d = _folder(path, "run folder")
    metrics, record = _record(d, "metrics.json"), _record(d, "run.json")
    ts_path = timeseries_path(d)
    frame = None
    if ts_path.exists():
        names, data = read_timeseries(ts_path)
        frame = pd.DataFrame(data, columns=list(names))
    return Run(d, frame, metrics, record)


@dataclasses.dataclass(frozen=True)
class Study:
    """A study folder read back (:func:`load_study`): ``runs`` one row per run (its drawn
    parameters ``p_*``, status, reason, metrics), ``summary`` (``summary.json``), ``record``
    (``run.json``) and ``series`` (``series.npz``'s arrays: the error envelopes, where written)."""

    path: Path
    runs: pd.DataFrame
    summary: dict[str, Any]
    record: dict[str, Any]
    series: dict[str, Any]

    @property
    def label(self) -> str:
        """``"cbfl on circle (rigid)"``: the run every draw flies (``run.json``'s ``config.run``)."""
        config = self.record.get("config", {})
        return _label(config.get("run", {}) if isinstance(config, dict) else {})


def load_study(path: str | Path) -> Study:
    """Read a study folder (``birotor montecarlo --out DIR``): ``runs.parquet``, ``summary.json``,
    ``run.json`` and ``series.npz`` (where written); one line naming the file that is missing or
    does not read."""
    import numpy as np
    import pyarrow as pa
    import pyarrow.parquet as pq

    d = _folder(path, "study folder")
    p = _required(d, "runs.parquet", "study", "birotor montecarlo")
    try:
        runs = pq.read_table(p).to_pandas()
    except (pa.ArrowException, OSError, ValueError) as exc:
        raise ConfigError(f"{file_label(p)}: not a Parquet table: {shorten(str(exc), 200)}") from None
    series: dict[str, Any] = {}
    s = d / "series.npz"
    if s.is_file():
        try:
            with np.load(s, allow_pickle=False) as z:
                series = {k: z[k] for k in z.files}
        except (OSError, ValueError) as exc:
            raise ConfigError(f"{file_label(s)}: cannot read: {shorten(str(exc), 200)}") from None
    return Study(d, runs, _record(d, "summary.json"), _record(d, "run.json"), series)


@dataclasses.dataclass(frozen=True)
class Tuning:
    """A tuning folder read back (:func:`load_tuning`): ``history`` one row per iteration or
    generation (``history.csv``), ``gains`` the tuned ``[controller]`` table (``gains.toml``),
    ``record`` (``run.json``)."""

    path: Path
    history: pd.DataFrame
    gains: dict[str, Any]
    record: dict[str, Any]

    @property
    def method(self) -> str:
        """``"cmaes"`` (a ``generation`` column) or ``"gradient"``."""
        return "cmaes" if "generation" in self.history.columns else "gradient"


def load_tuning(path: str | Path) -> Tuning:
    """Read a tuning folder (``birotor tune --out DIR``): ``history.csv``, ``gains.toml`` and
    ``run.json``; one line naming the file that is missing or does not read."""
    import pandas as pd

    from birotor.config import load_toml

    d = _folder(path, "tuning folder")
    h = _required(d, "history.csv", "tuning", "birotor tune")
    try:
        history = pd.read_csv(h)
    except (OSError, ValueError, UnicodeError) as exc:
        raise ConfigError(f"{file_label(h)}: cannot read the table: {shorten(str(exc), 200)}") from None
    if history.empty:
        raise ConfigError(f"{file_label(h)}: no rows")
    g = d / "gains.toml"
    gains = dict(load_toml(g).get("controller", {})) if g.is_file() else {}
    return Tuning(d, history, gains, _record(d, "run.json"))


__all__ = ["MARKERS", "Run", "Study", "Tuning", "folder_kind", "load_run", "load_study", "load_tuning"]
