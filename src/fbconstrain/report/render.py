"""The text formats a table renders to (the CLI prints them): GitHub markdown, LaTeX and CSV."""

from __future__ import annotations

import csv
import io
import json
import math
import re
from typing import Any

from fbconstrain.errors import FbcError
from fbconstrain.report.cells import FILL_HINT, INFEASIBLE, MISSING, ReportTable
from fbconstrain.report.spec import FORMATS

#: Column labels and characters as LaTeX (anything else is escaped character by character).
LATEX_LABELS = {"FB (z_r)": r"FB ($z_r$)", "FB (z_r − z_c)": r"FB ($z_r - z_c$)", "F^T z_c": r"$F^\top z_c$",
                "C_real": r"$C_\mathrm{real}$", "η′": r"$\eta'$"}
LATEX_CHARS = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_", "{": r"\{",
               "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}", "±": r"$\pm$", "η": r"$\eta$",
               "λ": r"$\lambda$", "δ": r"$\delta$", "′": "$'$", "−": "$-$", "≤": r"$\le$",
               INFEASIBLE: r"$\times$", MISSING: "---"}


def _latex(text: str) -> str:
    """Text as LaTeX: special characters escaped, symbols in math mode (adjacent math merged: ``$\\eta'$``)."""
    if text in LATEX_LABELS:
        return LATEX_LABELS[text]
    return re.sub(r"(?<!\\)\$\$", "", "".join(LATEX_CHARS.get(ch, ch) for ch in text))


def _lines(row: list[str]) -> list[list[str]]:
    """A row whose cells hold several lines (return over cost) as that many rows of single lines."""
    split = [cell.split("\n") for cell in row]
    depth = max(len(c) for c in split)
    return [[c[i] if i < len(c) else "" for c in split] for i in range(depth)]


def to_markdown(table: ReportTable) -> str:
    """A GitHub markdown table (multi-line cells joined by ``<br>``) under its bold title, the note below."""
    def cells(row: list[str]) -> str:
        return "| " + " | ".join(c.replace("|", "\\|").replace("\n", "<br>") for c in row) + " |"

    out = [f"**{table.title}**", "", cells(table.columns),
           "|" + "|".join(":---" if c == "task" else "---:" for c in table.columns) + "|",
           *(cells(r) for r in table.rows)]
    if table.note:
        out += ["", table.note]
    if table.fill_commands:
        out += ["", FILL_HINT, "", "```sh", *table.fill_commands, "```"]
    return "\n".join(out) + "\n"


def to_latex(table: ReportTable) -> str:
    """A booktabs ``tabular`` (a cell's return and cost on two lines), the title and note as comments above and
    below, for a table environment of the reader's own."""
    def line(row: list[str]) -> str:
        return " & ".join(_latex(c) for c in row) + r" \\"

    spec = "".join("l" if c == "task" else "r" for c in table.columns)
    out = [f"% {table.title}", rf"\begin{{tabular}}{{{spec}}}", r"\toprule", line(table.columns), r"\midrule"]
    for i, row in enumerate(table.rows):
        split = _lines(row)
        if i and len(split) > 1:
            out.append(r"\addlinespace")
        out += [line(r) for r in split]
    out += [r"\bottomrule", r"\end{tabular}"]
    out += [f"% {ln}" for ln in table.full_note.splitlines() if ln]
    return "\n".join(out) + "\n"


def _csv_value(v: Any) -> str:
    """One CSV field: numbers in full precision, nan and None empty (pandas reads NaN), lists as JSON."""
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return ""
    if isinstance(v, (list, dict)):
        return json.dumps(v)
    return str(v)


def to_csv(table: ReportTable) -> str:
    """The table's numbers, one line per stored cell (Tables 2, 4, 5: return and cost mean/std in their own
    columns) or per calibration iteration (Table 1), with a header; "—" cells have no line."""
    fields = list(dict.fromkeys([*table.fields, *(k for d in table.data for k in d)]))
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(fields)
    writer.writerows([_csv_value(d.get(k)) for k in fields] for d in table.data)
    return buf.getvalue()


RENDERERS = {"md": to_markdown, "csv": to_csv, "latex": to_latex}


def render(table: ReportTable, fmt: str) -> str:
    """The table as md, csv or latex text (the CLI draws ``table`` with rich and prints ``json`` itself)."""
    if fmt not in RENDERERS:
        raise FbcError(f"--format must be one of {', '.join(FORMATS)}, not {fmt!r}")
    return RENDERERS[fmt](table)
