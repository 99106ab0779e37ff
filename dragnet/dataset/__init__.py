"""Datasets of resolved drags: case sources, a resumable sweep and its consolidated CSV.

- Case sources: :func:`grid_cases` (the Table 5.1 grid), :func:`random_cases` (seeded,
  uniform within the Table 5.1 ranges, invalid placements redrawn) and :func:`read_cases_csv`.
- :func:`run_case`: one case -> one flat record (the columns of :data:`SCHEMA`).
- :class:`Sweep`: one checksummed, atomically written record per case in
  ``OUT/records/<case_id>.json``; re-runs skip finished cases, a lock stops two sweeps writing
  one folder, a killed sweep loses only the cases in flight. Local process pool or MPI pool.
  :meth:`Sweep.status` says where a sweep stands without solving anything.
- :func:`consolidate`: every valid record -> one CSV sorted by case_id.
- :func:`relabel_resolutions`: a folder's records named after their own mesh settings.
- Symmetries of the cell problem (x <-> z swap; mirror image in y = L/2 with the flow
  reversed): :func:`swap_pairs` (rows whose cells a map takes onto each other: a check),
  :func:`reflect_record` (the record of an image cell from a solved one's,
  ``Sweep(reflect=True)``), :func:`image_key`, :func:`map_force`.

Importing this package is cheap (not even numpy): the names are loaded from the private modules
on first use, so that a worker process can set its thread counts before numpy, PETSc and gmsh
load.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from dragnet._lazy import attach

if TYPE_CHECKING:  # pragma: no cover - for linters and type checkers
    from ._cases import grid_cases, random_cases, read_cases_csv, unique_cases, write_cases_csv
    from ._consolidate import Consolidation, consolidate, read_dataset_csv
    from ._record import RecordError, read_record, record_checksum, run_case, write_record
    from ._schema import COLUMNS, RECORD_VERSION, SCHEMA, Column, schema_markdown
    from ._sweep import (
        CASE_STATES,
        EXECUTORS,
        Sweep,
        SweepLocked,
        SweepStatus,
        SweepSummary,
        relabel_resolutions,
        scan_records,
        sweep_lock,
    )
    from ._symmetry import image_key, map_force, reflect_record, swap_pairs

__all__ = [
    "CASE_STATES",
    "COLUMNS",
    "EXECUTORS",
    "RECORD_VERSION",
    "SCHEMA",
    "Column",
    "Consolidation",
    "RecordError",
    "Sweep",
    "SweepLocked",
    "SweepStatus",
    "SweepSummary",
    "consolidate",
    "grid_cases",
    "image_key",
    "map_force",
    "random_cases",
    "read_cases_csv",
    "read_dataset_csv",
    "read_record",
    "record_checksum",
    "reflect_record",
    "relabel_resolutions",
    "run_case",
    "scan_records",
    "schema_markdown",
    "swap_pairs",
    "sweep_lock",
    "unique_cases",
    "write_cases_csv",
    "write_record",
]

_WHERE = {
    **dict.fromkeys(
        ("grid_cases", "random_cases", "read_cases_csv", "unique_cases", "write_cases_csv"),
        "_cases",
    ),
    **dict.fromkeys(("Consolidation", "consolidate", "read_dataset_csv"), "_consolidate"),
    **dict.fromkeys(
        ("RecordError", "read_record", "record_checksum", "run_case", "write_record"), "_record"
    ),
    **dict.fromkeys(
        ("COLUMNS", "RECORD_VERSION", "SCHEMA", "Column", "schema_markdown"), "_schema"
    ),
    **dict.fromkeys(
        (
            "CASE_STATES",
            "EXECUTORS",
            "Sweep",
            "SweepLocked",
            "SweepStatus",
            "SweepSummary",
            "relabel_resolutions",
            "scan_records",
            "sweep_lock",
        ),
        "_sweep",
    ),
    **dict.fromkeys(("image_key", "map_force", "reflect_record", "swap_pairs"), "_symmetry"),
}


__getattr__, __dir__ = attach(__name__, _WHERE, __all__)
