"""Spec fields that are command-line options, declared once: the pydantic field holds the flag's help (its
description), type, default and bounds; ``fbconstrain.cli.spec_options`` generates the option from it.

Kept at the bottom layer so that every spec (data, fb, inference, sweep, report) declares its options alike, and
parses a comma-separated list option (``--budgets 50,100``) the same way.
"""

from __future__ import annotations

from typing import Any, Optional

from pydantic import BaseModel, Field

from fbconstrain.errors import SpecError


def option(description: str, *, flag: Optional[str] = None, id: bool = False, metavar: Optional[str] = None,
           aliases: tuple[str, ...] = (), panel: Optional[str] = None, shown: Optional[str] = None, **field: Any) -> Any:
    """A spec field that is also a command-line option: ``description`` is its help, ``flag`` its name where it
    is not ``--<field-name>``, ``id`` marks an object id (a name, never a path), ``metavar``/``aliases``/``panel``/
    ``shown`` (the default as written on the command line) how ``--help`` shows it."""
    extra = {k: v for k, v in (("flag", flag), ("id", id or None), ("metavar", metavar), ("aliases", list(aliases)),
                               ("group", panel), ("shown", shown)) if v}
    return Field(description=description, json_schema_extra=extra or None, **field)


def option_extra(cls: type[BaseModel], name: str) -> dict[str, Any]:
    """The option facts (flag, id, metavar, aliases, group, shown) of field ``name`` of ``cls``."""
    extra = cls.model_fields[name].json_schema_extra
    return extra if isinstance(extra, dict) else {}


def field_flag(cls: type[BaseModel], name: str) -> str:
    """The command-line flag of field ``name``: its ``flag=``, else ``--`` + its alias or name with dashes."""
    info = cls.model_fields[name]
    return str(option_extra(cls, name).get("flag") or "--" + (info.alias or name).replace("_", "-"))


def custom_flags(*specs: type[BaseModel]) -> dict[str, str]:
    """Fields of ``specs`` whose flag is not derived from their name (``z`` is ``--safe-z``), for error lines."""
    return {name: field_flag(cls, name) for cls in specs for name in cls.model_fields
            if "flag" in option_extra(cls, name)}


def parse_list(text: str) -> list[str]:
    """``"a, b,c"`` → ``["a", "b", "c"]`` (empty items dropped)."""
    return [p.strip() for p in text.split(",") if p.strip()]


def parse_budgets(text: str) -> list[float]:
    """``"50,100,150"`` → [50.0, 100.0, 150.0]."""
    try:
        return [float(p) for p in parse_list(text)]
    except ValueError:
        raise SpecError(f"--budgets: {text!r} is not a comma-separated list of numbers") from None
