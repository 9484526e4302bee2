"""Batch runs: a folder of videos (thousands) through track, fit and export, resumably.

:mod:`.inputs` (what a batch runs on, and where each output goes), :mod:`.steps` (the
steps of one input, in a worker process) and :mod:`.runner` (the workers, the manifest,
retries). ``facemime batch`` is the command.
"""

from .inputs import BatchInput, expand_inputs
from .runner import MANIFEST_COLUMNS, BatchReport, default_jobs, read_manifest, run_batch
from .steps import STEPS, parse_steps

__all__ = ["BatchInput", "expand_inputs", "MANIFEST_COLUMNS", "BatchReport", "default_jobs",
           "read_manifest", "run_batch", "STEPS", "parse_steps"]
