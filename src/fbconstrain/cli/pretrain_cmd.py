"""``fbc pretrain``: train a reward-free FB model on a registry dataset, checkpointed and resumable.

The options that set spec fields are derived from :class:`fbconstrain.fb.spec.PretrainSpec` (:func:`spec_options`),
one per field: flag from the field's name (``latent_dim`` → ``--latent-dim``), help from its description and
what the presets set it to, type and choices from its annotation, help panel from its group. Only the CLI's
own options (what to train on, the preset, a spec file, threads, registry, ``--json``) are declared here.
"""

from __future__ import annotations

import inspect
from pathlib import Path
from typing import Any, Callable, Optional

import typer
from typer.core import TyperCommand

from fbconstrain.cli.common import (
    JsonOpt, RegistryOpt, emit_json, err_console, fail, flag_name, handle_errors, out_console, progress_bar,
    id_callback, registry_from,
)
from fbconstrain.cli.spec_options import field_option, with_options
from fbconstrain.errors import SpecError
from fbconstrain.fb.interrupts import Interrupted
from fbconstrain.fb.presets import PRESETS, describe
from fbconstrain.fb.spec import GROUPS, RESUMABLE_FIELDS, PretrainSpec, fields_by_group
from fbconstrain.progress import ProgressFn

#: Short aliases of spec options, by field.
ALIASES: dict[str, tuple[str, ...]] = {"latent_dim": ("-d",)}
INPUT_PANEL = "Input"


def option_help(name: str) -> str:
    """Help of spec field ``name``'s option: its description, what the presets set, whether resume may change it."""
    info = PretrainSpec.model_fields[name]
    text = f"{info.description} {describe(name, info.default)}"
    return text + (" May change on --resume." if name in RESUMABLE_FIELDS else "")


def spec_options() -> list[inspect.Parameter]:
    """One keyword parameter with a ``typer.Option`` (default ``None``: the preset's or spec file's value) per
    grouped spec field, in group order."""
    return [field_option(PretrainSpec, name, default=None, help=option_help(name), panel=GROUPS[group],
                         aliases=ALIASES.get(name, ()))
            for group, names in fields_by_group().items() for name in names]


class PretrainCommand(TyperCommand):
    """One help section per panel (the app's plain help shows no rich panels); a usage error is one line."""

    def format_options(self, ctx: Any, formatter: Any) -> None:
        sections: dict[str, list[tuple[str, str]]] = {}
        for param in self.get_params(ctx):
            record = param.get_help_record(ctx)
            if record is not None:
                sections.setdefault(getattr(param, "rich_help_panel", None) or "Options", []).append(record)
        for title, records in sections.items():
            with formatter.section(title):
                formatter.write_dl(records)

    def parse_args(self, ctx: Any, args: list[str]) -> list[str]:
        try:
            return super().parse_args(ctx, args)
        except typer.TyperException as exc:  # click's UsageError (bad value, unknown option): exit 2
            if getattr(exc, "exit_code", None) != 2 or not hasattr(exc, "format_message"):
                raise
            fail(exc.format_message().splitlines()[0])
            raise


def _fmt(v: Any) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def _listing(words: list[str]) -> str:
    return ", ".join(words[:-1]) + f" and {words[-1]}" if len(words) > 1 else "".join(words)


DomainOpt = typer.Option(None, "--domain", help="Domain to train: walker, quadruped or maze (= point_mass_maze). "
                         "Uses the domain's newest dataset unless --dataset is given.", show_default=False,
                         rich_help_panel=INPUT_PANEL)
DatasetOpt = typer.Option(None, "--dataset", callback=id_callback, help="Dataset id to train on (default: the newest "
                          "dataset of --domain).", show_default=False, rich_help_panel=INPUT_PANEL)
ResumeOpt = typer.Option(
    None, "--resume", callback=id_callback, help="Continue the run of this model id from its last checkpoint (only "
    f"{_listing([flag_name(f) for f in RESUMABLE_FIELDS])} may change).", show_default=False,
    rich_help_panel=INPUT_PANEL)
PresetOpt = typer.Option(None, "--preset", metavar="<" + "|".join(PRESETS) + ">",
                         help="paper = Table 3 of the paper (a GPU job); cpu = 2 CPU cores, ≈ 25 min for the maze; "
                         "tiny = seconds, for tests. Default: paper with CUDA, else cpu.", show_default=False,
                         rich_help_panel=INPUT_PANEL)
SpecFileOpt = typer.Option(None, "--spec", help="TOML or JSON file of spec fields (flat, or under [pretrain]); flags "
                           "override it.", show_default=False, rich_help_panel=INPUT_PANEL)
CollectEpisodesOpt = typer.Option(
    None, "--collect-episodes", min=1, show_default=False, rich_help_panel=INPUT_PANEL,
    help="With no dataset of --domain in the registry, pretrain first collects the domain's default "
    "dataset (the recipe of its shipped model, docs/data.md); this overrides that recipe's episode count.")
ThreadsOpt = typer.Option(None, "--threads", help="CPU threads for torch in this process (default: torch's choice, "
                          "usually all cores).", show_default=False, rich_help_panel=GROUPS["run"])


def _command() -> Callable[..., None]:
    @handle_errors
    def pretrain(
        domain: Optional[str] = DomainOpt,
        dataset: Optional[str] = DatasetOpt,
        resume: Optional[str] = ResumeOpt,
        preset: Optional[str] = PresetOpt,
        spec_file: Optional[Path] = SpecFileOpt,
        collect_episodes: Optional[int] = CollectEpisodesOpt,
        threads: Optional[int] = ThreadsOpt,
        registry: Optional[Path] = RegistryOpt,
        as_json: bool = JsonOpt,
        **fields: Any,
    ) -> None:
        """Pretrain a reward-free FB model (F, B, actor) on a dataset and save it as a resumable checkpoint.

        With --method crl-fb, the paper's primal-dual baseline CRL_FB instead (F, B, actor and multiplier λ
        conditioned on z_r, z_c and the budget η; docs/pretraining.md).
        """
        _set_threads(threads)
        reg = registry_from(registry, writes=("model",))
        model_id: Optional[str] = None
        try:
            if resume is not None:
                model_id, label, run = _resume_job(reg, resume, domain, dataset, preset, spec_file, fields)
            else:
                model_id, label, run = _domain_job(reg, domain, dataset, preset, spec_file, fields, collect_episodes)
            with progress_bar(label) as progress:
                result = run(progress)
        except Interrupted as stop:  # a checkpoint at the step reached was written
            fail(f"{stop}; checkpoint saved there; resume with: fbc pretrain --resume {stop.model_id}",
                 stop.exit_code)
            return
        except KeyboardInterrupt:
            hint = f"; resume with: fbc pretrain --resume {model_id}" if model_id and _exists(reg, model_id) else ""
            fail(f"interrupted{hint}", 130)
            return
        _render(result, reg, as_json)

    return with_options(pretrain, spec_options(), before="threads")


#: What ``fbc pretrain`` runs: the model id, the progress bar's label and the engine call given the bar's callback.
Job = tuple[str, str, Callable[[ProgressFn], Any]]


def _set_threads(threads: Optional[int]) -> None:
    """``--threads``: torch's CPU threads in this process (validated first)."""
    if threads is None:
        return
    if threads < 1:
        raise SpecError(f"--threads must be ≥ 1, got {threads}")
    import torch

    torch.set_num_threads(threads)


def _resume_job(reg: Any, resume: str, domain: Optional[str], dataset: Optional[str], preset: Optional[str],
                spec_file: Optional[Path], fields: dict[str, Any]) -> Job:
    """``--resume ID``: continue that run as it was, with only the resumable fields changed."""
    from fbconstrain.fb import train as engine

    if dataset is not None or preset is not None or spec_file is not None:
        raise SpecError("--resume continues a run as it was; drop --dataset, --preset and --spec")
    return resume, f"pretrain (resume {resume})", lambda progress: engine.resume(
        reg, resume, domain=domain, overrides=fields, progress=progress)


def _domain_job(reg: Any, domain: Optional[str], dataset: Optional[str], preset: Optional[str],
                spec_file: Optional[Path], fields: dict[str, Any], collect_episodes: Optional[int]) -> Job:
    """A run of the spec on ``dataset`` (or the domain's newest, collected first if there is none); the same
    command after an interrupt continues that run instead."""
    from fbconstrain.data.dataset import latest_dataset
    from fbconstrain.envs import get_domain
    from fbconstrain.fb import train as engine
    from fbconstrain.fb.datasets import find_dataset
    from fbconstrain.fb.runs import resume_overrides, unfinished_run
    from fbconstrain.fb.spec import resolve_spec
    from fbconstrain.registry import Registry

    if domain is None and dataset is None:
        raise SpecError("say what to train on: --domain NAME (newest dataset) or --dataset ID")
    dom = get_domain(domain if domain is not None else reg.resolve(str(dataset), "dataset").domain)
    spec = resolve_spec(dom.name, preset=preset, spec_file=spec_file, overrides=fields, name_flags=True)
    if dataset is None and latest_dataset(reg, dom.name) is None:
        dataset = _collect_default(reg, dom.name, collect_episodes)
    dataset = find_dataset(reg, dom.name, dataset).id
    earlier = unfinished_run(reg, dom.name, spec, dataset)
    if earlier is not None:  # the same command after an interrupt continues that run
        from fbconstrain.fb.checkpoint import training_progress

        err_console.print(f"resuming unfinished model {earlier.id} ({training_progress(earlier)}, same "
                          f"dataset and spec)", highlight=False, soft_wrap=True)
        return earlier.id, f"pretrain {dom.short} (resume {earlier.id})", lambda progress: engine.resume(
            reg, earlier.id, overrides=resume_overrides(spec), progress=progress)
    model_id = Registry.new_id("model", dom.name)
    return model_id, f"pretrain {dom.short} ({spec.preset})", lambda progress: engine.pretrain(
        reg, dom.name, spec, dataset=dataset, model_id=model_id, progress=progress)


def register(app: typer.Typer) -> None:
    app.command("pretrain", cls=PretrainCommand)(_command())


def _collect_default(reg: Any, domain: str, episodes: Optional[int]) -> str:
    """Collect the domain's default dataset into the registry (announced in one line) and return its id."""
    from fbconstrain.data.collect import collect
    from fbconstrain.data.recipes import default_collect_spec, recipe_command
    from fbconstrain.envs import get_domain

    spec = default_collect_spec(domain)
    if episodes is not None:
        spec = spec.model_copy(update={"episodes": episodes})
    command = recipe_command(domain) + ("" if episodes is None else f" (episodes: {episodes})")
    short = get_domain(domain).short
    err_console.print(f"no {short} dataset in registry {reg.root}: collecting the default one first: {command}",
                      highlight=False, soft_wrap=True)
    with progress_bar(f"collect {short} ({spec.agent})") as progress:
        return collect(reg, spec, progress=progress).id


def _render(result: Any, reg: Any, as_json: bool) -> None:
    if as_json:
        emit_json(result.summary())
        return
    s = result.summary()
    out_console.print(
        f"model [bold]{result.id}[/]  ({result.domain}, {'CRL_FB, ' if result.spec.method == 'crl-fb' else ''}"
        f"preset {result.spec.preset}, {result.steps} steps on "
        f"{result.dataset}, {result.seconds:.1f} s, {s['updates_per_s']:.1f} updates/s on {result.device})",
        highlight=False,
    )
    if result.final_metrics:
        m = result.final_metrics
        keys = ("fb_loss", "fb_offdiag", "fb_diag", "ortho_loss", "actor_loss", "q_mean", "lambda_mean",
                "latent_violation")
        out_console.print("final metrics: " + "  ".join(f"{k} {_fmt(m[k])}" for k in keys if k in m),
                          highlight=False)
    err_console.print(f"metrics: {reg.folder('model') / (str(result.id) + '.metrics.csv')}", highlight=False)


def _exists(reg: Any, model_id: str) -> bool:
    try:
        reg.resolve(model_id, "model")
        return True
    except Exception:  # noqa: BLE001 - only deciding whether to print a hint
        return False
