"""Sweeps: a base scenario times axes of inputs, run on Dask, results in a Parquet dataset.

``spec`` reads a sweep file into the ordered, deduplicated list of runs (each keyed by the hash
of its resolved scenario); ``worker`` runs one of them; ``store`` streams rows to Parquet;
``engine`` drives a Dask cluster (local or remote) with a progress bar; ``report`` draws the
maps and the Markdown summary. Schema and usage: ``docs/sweep.md``.
"""

from spacearm.experiments.sweep.spec import Run, SweepPlan, load_sweep

__all__ = ["Run", "SweepPlan", "load_sweep"]
