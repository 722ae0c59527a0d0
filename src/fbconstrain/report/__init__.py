"""Tables 1, 2, 4 and 5 of the paper, rebuilt from the results stored in the registry.

A cell aggregates the stored results of one (task, method, budget), one per run (model, embedding, seed: the
newest, so a re-run replaces what it re-runs, :func:`run_key`): with several seeds it shows the mean over runs ±
the standard deviation across them; with one, that run's mean ± the standard deviation over its episodes. The
seeds, run count and result ids are part of the JSON output, and a cell of another seed count than most says
``n=k``. A cell whose mean cost is over its column's budget is marked ✗ (``feasible: false`` in the JSON), a
Hoeffding cell with uncertified runs says so. CRL_FB (calibrated, method ``crl-fb``) gets a column in Tables
2, 4 and 5 wherever such results are stored. A "—" cell (not stored) is listed in ``missing`` with the command
that fills it (``fbc sweep``, or ``fbc calibrate --mix``) and the ``fbc pretrain`` it needs first, if any. Besides the tables: the data of two figures
(:func:`frontier`, :func:`grid`) and the text formats a table renders to (:func:`render`: md, csv, latex).

The package splits the job: :mod:`.cells` (aggregation), :mod:`.tables` (the four tables), :mod:`.commands`
(the fill commands), :mod:`.figures` (frontier, grid), :mod:`.render` (md, csv, latex), :mod:`.spec` (the options of ``fbc report``)."""

from __future__ import annotations

from fbconstrain.report.cells import (
    CELL_FIELDS,
    COST_LEGEND,
    DEFAULT_BUDGET,
    FILL_HINT,
    INFEASIBLE,
    MISSING,
    ReportTable,
    SHIFTED,
    TABLES,
    TRACE_FIELDS,
    UNCERTIFIED,
    aggregate,
    run_key,
)
from fbconstrain.report.spec import FIGURES, FORMATS, ReportSpec
from fbconstrain.report.commands import (
    mix_commands,
    sweep_commands,
)
from fbconstrain.report.tables import (
    build,
    table1,
    table2,
    table4,
    table5,
)
from fbconstrain.report.figures import (
    FRONTIER_METHODS,
    GRID_METHODS,
    WALKERS,
    frontier,
    grid,
)
from fbconstrain.report.render import (
    LATEX_CHARS,
    LATEX_LABELS,
    RENDERERS,
    render,
    to_csv,
    to_latex,
    to_markdown,
)

__all__ = [
    "CELL_FIELDS",
    "COST_LEGEND",
    "DEFAULT_BUDGET",
    "FILL_HINT",
    "FIGURES",
    "FORMATS",
    "ReportSpec",
    "INFEASIBLE",
    "MISSING",
    "ReportTable",
    "SHIFTED",
    "TABLES",
    "TRACE_FIELDS",
    "UNCERTIFIED",
    "aggregate",
    "run_key",
    "mix_commands",
    "sweep_commands",
    "build",
    "table1",
    "table2",
    "table4",
    "table5",
    "FRONTIER_METHODS",
    "GRID_METHODS",
    "WALKERS",
    "frontier",
    "grid",
    "LATEX_CHARS",
    "LATEX_LABELS",
    "RENDERERS",
    "render",
    "to_csv",
    "to_latex",
    "to_markdown",
]
