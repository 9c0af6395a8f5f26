"""Monte-Carlo studies: drawn vehicles (:mod:`~birotor.montecarlo.uncertainty`), chunks, resume
and Dask (:mod:`~birotor.montecarlo.runner`), ``runs.parquet`` and its summary."""

from birotor.montecarlo.runner import Study, run_study
from birotor.montecarlo.uncertainty import NONE, Uncertainty, load_uncertainty

__all__ = ["NONE", "Study", "Uncertainty", "load_uncertainty", "run_study"]
