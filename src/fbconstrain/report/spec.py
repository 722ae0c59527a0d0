"""The spec of ``fbc report``: which table or plot, which results, how printed. Each field is its option
(``fbconstrain.options``), and the checks across options (``--task`` only with ``--plot frontier``, ``--format``
only for tables) live here, so a bad combination is one line naming the flags."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal, Optional, get_args

from pydantic import BaseModel, ConfigDict, field_validator, model_validator

from fbconstrain.envs import get_domain
from fbconstrain.envs.costs import canonical_spec
from fbconstrain.options import option
from fbconstrain.report.cells import TABLES
from fbconstrain.results import Budget, CostShift

Format = Literal["table", "md", "csv", "latex", "json"]  # the engine renders md, csv and latex (:mod:`.render`)
FORMATS = get_args(Format)
#: ``--plot`` names that are figures, not object ids.
FIGURES = ("frontier", "grid")


class ReportSpec(BaseModel):
    """One ``fbc report``: a table (``table``) or a plot (``plot``) of the results that pass the filters."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

    table: Optional[int] = option(
        "Paper table to rebuild: 1 (η′ vs latent and real cost), 2 (methods at one budget), 4 (ours at budgets "
        "150/100/50), 5 (with/without Hoeffding). Cells not stored show — and the output lists the `fbc sweep` "
        "commands that fill them (--json: the \"missing\" list).", default=None)
    fmt: Format = option(
        "How to print the table: table (rich, for the terminal), md (GitHub markdown), csv (one line per stored cell "
        "with return_mean, return_std, cost_mean, cost_std, budget_use, … in full precision; Table 1: one line per "
        "calibration iteration), latex (a booktabs tabular) or json (the object of --json).", flag="--format",
        default="table")
    budget: Optional[Budget] = option(
        "Budget η for tables 2 and 5 and for the baselines of --plot grid (default 100); with --plot frontier, only "
        "the calibrations made for this budget (default: all).", default=None)
    model: Optional[str] = option("Only results of this model id (default: all).", default=None, id=True)
    domain: Optional[str] = option("Only this domain (walker, quadruped, maze).", default=None)
    speed_limit: Optional[float] = option("Only results measured at this speed limit (m/s); a cell that mixes "
                                          "limits is refused.", default=None, gt=0)
    cost: Optional[str] = option("Only results measured under this cost (e.g. velocity:1.2, height:1.1; `fbc tasks "
                                 "--costs` lists them); a cell that mixes costs is refused.", default=None)
    cost_shift: Optional[CostShift] = option("Only results of ours made with this cost embedding (max, mean or "
                                             "none); a cell that mixes them is refused.", default=None)
    plot: Optional[str] = option(
        "Instead of a table, plot to --out: a calibration result's trace (give the result id), a model's training "
        "curves (give the model id: every logged loss and Q estimate against the step), a stored frontier (give its "
        "id: the members' return vs cost, FB and FB(z_r − z_c) marked, each budget's pick), frontier (return vs cost "
        "along λ for --task: calibration iterates, z_λ probes, calibrated policies, fb at λ = 0 and fb-minus at "
        "λ = 1, the budget line) or grid (mean cost / η per task and method, baselines against --budget; feasible "
        "below 1).", default=None, id=True)
    task: Optional[str] = option("Task of --plot frontier (e.g. maze_reach_top_left).", default=None)
    out: Optional[Path] = option("PNG file for --plot (default: calibration.png for an id, frontier.png or "
                                 "grid.png).", default=None)

    @field_validator("table")
    @classmethod
    def _table(cls, v: Optional[int]) -> Optional[int]:
        if v is not None and v not in TABLES:
            raise ValueError(f"must be one of {', '.join(map(str, TABLES))}, got {v}")
        return v

    @field_validator("cost")
    @classmethod
    def _cost(cls, v: Optional[str]) -> Optional[str]:
        return canonical_spec(v) if v is not None else None

    @field_validator("domain")
    @classmethod
    def _domain(cls, v: Optional[str]) -> Optional[str]:
        return get_domain(v).name if v else None  # UnknownTaskError (an FbcError) passes through unchanged

    @model_validator(mode="after")
    def _combination(self) -> "ReportSpec":
        if self.task and self.plot != "frontier":
            raise ValueError("--task is for --plot frontier")
        if self.plot and self.fmt != "table":
            raise ValueError("--format is for tables; --plot writes a PNG (--json prints its path)")
        if self.plot is None and self.table is None:
            raise ValueError("choose --table 1, 2, 4 or 5 (or --plot RESULT_ID|MODEL_ID|frontier|grid)")
        return self

    def where(self) -> dict[str, Any]:
        """The result filters, as the report's engine takes them."""
        return {"model": self.model, "domain": self.domain, "speed_limit": self.speed_limit,
                "cost_shift": self.cost_shift, "cost": self.cost}
