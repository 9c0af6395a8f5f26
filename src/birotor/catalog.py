"""What the command line offers, as plain constants (importing this imports nothing heavy).

``birotor --help``, each command's ``--help`` and a refused argument are answered from these,
before JAX, MuJoCo or Dask load.  The modules that own each name import it from here (one
definition): the plant registry (:mod:`birotor.plants`), the analytic references
(:mod:`birotor.references`, checked against its registry by ``tests/test_cli.py``), the
controller registry's built-ins (:mod:`birotor.controllers`) and the Monte-Carlo runner.
"""

from __future__ import annotations

#: The built-in controllers (``birotor.controllers.CONTROLLERS``; a user may register more).
CONTROLLER_NAMES: tuple[str, ...] = ("bs", "cbfl", "fl", "lqr")
#: The plants (``birotor.plants.make_plant``).
PLANT_NAMES: tuple[str, ...] = ("paper", "rigid", "mujoco")
#: The reference paths (``birotor.references``: the analytic ones, then waypoints).
TRAJECTORY_NAMES: tuple[str, ...] = ("circle", "paraboloid", "hover", "figure8", "waypoints")
#: The tables of a run config (``--config``, ``birotor.experiment.resolve``), in order.
CONFIG_SECTIONS: tuple[str, ...] = ("vehicle", "plant", "actuators", "sensors", "wind", "controller",
                                    "trajectory", "sim", "initial")
#: Formats of a run's time series (``simulate --format``; ``birotor.experiment.TIMESERIES_FILES``).
TIMESERIES_FORMATS: tuple[str, ...] = ("parquet", "csv")
#: A Monte-Carlo study: runs per chunk of a Study built in Python (birotor.montecarlo.Study), most
#: runs per chunk that ``birotor montecarlo`` chooses by itself, and at most this many runs.
MC_CHUNK = 256
MC_AUTO_CHUNK = 2000
MC_MAX_RUNS = 10_000_000
