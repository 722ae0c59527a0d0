"""Command-line options generated from spec fields: each option's flag, type, default and help are declared
once, on its pydantic field (``fbconstrain.inference.spec``, ``fbconstrain.fb.spec``).

:func:`spec_params` turns fields into Typer options; :func:`with_options` puts them into a command's signature
(the command takes them as ``**values``); :func:`pick` hands each spec the values of its own fields. An option
carries no bounds of its own: the spec validates, and its error names the flag the user typed.
"""

from __future__ import annotations

import inspect
import types
from pathlib import Path
from typing import Annotated, Any, Callable, Literal, Optional, Union, get_args, get_origin

import typer
from pydantic import BaseModel
from pydantic_core import PydanticUndefined

from fbconstrain.cli.common import id_callback
from fbconstrain.options import field_flag, option_extra


def option_type(annotation: Any) -> tuple[type, Optional[str]]:
    """The option type and metavar of a field annotation: ``Optional``/``Annotated`` unwrapped, a ``Literal`` a
    string with its choices as metavar (the spec checks the choice, so a bad one is its one line); a list or a
    tuple a comma-separated string that the spec parses."""
    while get_origin(annotation) is Annotated:
        annotation = get_args(annotation)[0]
    if get_origin(annotation) in (Union, types.UnionType):
        inner = [a for a in get_args(annotation) if a is not type(None)]
        if len(inner) == 1:
            return option_type(inner[0])
    if get_origin(annotation) is Literal:
        return str, "<" + "|".join(str(a) for a in get_args(annotation)) + ">"
    if get_origin(annotation) in (tuple, list):
        item = get_args(annotation)[0] if get_args(annotation) else str
        while get_origin(item) is Annotated:
            item = get_args(item)[0]
        word = getattr(item, "__name__", "value")
        return str, f"<{word},{word},...>"
    if annotation in (bool, int, float, str):
        return annotation, None
    if annotation is Path:
        return Path, None
    raise TypeError(f"no option type for spec annotation {annotation!r}")


def _shown(value: Any) -> str:
    """A default as ``--help`` shows it (a list comma-separated)."""
    if isinstance(value, (list, tuple)):
        return ",".join(f"{v:g}" if isinstance(v, float) else str(v) for v in value)
    return f"{value:g}" if isinstance(value, float) else str(value)


def field_option(cls: type[BaseModel], name: str, *, default: Any = PydanticUndefined, help: Optional[str] = None,
                 panel: Optional[str] = None, aliases: tuple[str, ...] = (), unset: bool = False) -> inspect.Parameter:
    """One keyword parameter whose default is the ``typer.Option`` of field ``name`` of ``cls``; ``default`` and
    ``help`` override the field's (a command whose own default differs, as the demo's budget; pretrain's ``None``:
    the preset's value), ``aliases`` are extra flags. ``unset``: the option defaults to ``None`` (= not given, so a spec file or the spec
    decides) and its help names the field's default."""
    info = cls.model_fields[name]
    extra = option_extra(cls, name)
    kind, metavar = option_type(info.annotation)
    flag = field_flag(cls, name)
    text = help or info.description or ""
    if unset:
        own = info.get_default(call_default_factory=True)
        text += f" (default: {_shown(own)})" if own not in (None, [], (), PydanticUndefined) else ""
        default = None
    if default is not PydanticUndefined:
        value = default
    elif "shown" in extra:
        value = extra["shown"]
    elif info.default_factory is not None or isinstance(info.default, (list, tuple)):
        value = _shown(info.get_default(call_default_factory=True))  # as the command line writes it
    else:
        value = info.default
    required = value is PydanticUndefined
    decls = (f"{flag}/--no-{flag[2:]}",) if kind is bool else (flag,)
    option = typer.Option(... if required else value, *decls, *extra.get("aliases", ()), *aliases, help=text,
                          metavar=extra.get("metavar", metavar), show_default=not required and value is not None,
                          callback=id_callback if extra.get("id") else None,
                          rich_help_panel=panel or extra.get("group"))
    optional = not required and value is None
    return inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, default=option,
                             annotation=Optional[kind] if optional else kind)


def spec_params(*specs: type[BaseModel], only: Optional[tuple[str, ...]] = None, skip: tuple[str, ...] = (),
                defaults: Optional[dict[str, Any]] = None, helps: Optional[dict[str, str]] = None,
                panel: Optional[str] = None, unset: bool = False) -> list[inspect.Parameter]:
    """The options of the fields of ``specs`` (in their order, a spec's own fields before those it inherits; a name
    in two specs, e.g. ``seed``, once: the first spec's), ``only`` those or all but ``skip``."""
    params: dict[str, inspect.Parameter] = {}
    for cls in specs:
        own = [n for n in vars(cls).get("__annotations__", {}) if n in cls.model_fields]
        for name in own + [n for n in cls.model_fields if n not in own]:
            if name in params or name in skip or (only is not None and name not in only):
                continue
            params[name] = field_option(cls, name, default=(defaults or {}).get(name, PydanticUndefined),
                                        help=(helps or {}).get(name), panel=panel, unset=unset)
    missing = set(only or ()) - set(params)
    if missing:
        raise TypeError(f"no spec field named {', '.join(sorted(missing))}")
    return list(params.values())


def with_options(fn: Callable[..., Any], params: list[inspect.Parameter], before: str = "registry") -> Callable:
    """``fn`` (whose ``**values`` receives them) with ``params`` in its signature before its option ``before``."""
    own = [p.replace(kind=inspect.Parameter.KEYWORD_ONLY)  # typer passes every option by name
           for p in inspect.signature(inspect.unwrap(fn), eval_str=True).parameters.values()  # as written
           if p.kind is not p.VAR_KEYWORD]
    names = [p.name for p in own]
    cut = names.index(before) if before in names else len(own)
    signature = own[:cut] + params + own[cut:]
    fn.__signature__ = inspect.Signature(signature)  # type: ignore[attr-defined]
    fn.__annotations__ = {p.name: p.annotation for p in signature}
    return fn


def pick(cls: type[BaseModel], values: dict[str, Any], **fixed: Any) -> dict[str, Any]:
    """The entries of ``values`` that are fields of ``cls`` (plus ``fixed``), to build that spec from a command's
    options."""
    return {**{k: v for k, v in values.items() if k in cls.model_fields}, **fixed}
