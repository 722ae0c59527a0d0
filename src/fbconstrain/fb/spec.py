"""The pretraining run spec: a validated pydantic model, built from a preset, a spec file and flag overrides.

Precedence (lowest first): the spec's defaults < the preset (domain-dependent, :mod:`fbconstrain.fb.presets`)
< the spec file (TOML or JSON; flat keys, or a ``[pretrain]`` table) < flags. Unknown keys and
out-of-range values raise :class:`fbconstrain.errors.SpecError` with one line naming the field.

The fields are grouped (:data:`GROUPS`: architecture, optimisation, schedule and checkpoints, run); the group
is metadata of each field, so the spec, its stored record and spec files stay flat. ``fbc pretrain`` derives
one option per field from this model — flag from the name, help from the description and the presets, type
and choices from the annotation, help panel from the group — so a new field is one edit here.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import Any, Iterable, Literal, Mapping, Optional

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from fbconstrain.device import DeviceName
from fbconstrain.errors import SpecError, validation_message
from fbconstrain.fb.presets import PRESETS, PresetName, preset_values

Hidden = tuple[int, ...]

#: Field groups, in order: key → title (``fbc pretrain --help`` shows one panel per group).
GROUPS: dict[str, str] = {
    "architecture": "Architecture",
    "optimisation": "Optimisation",
    "schedule": "Schedule and checkpoints",
    "run": "Run",
}

#: Values of fields added after models were first stored, as the files written before them were trained: a
#: stored spec that lacks one reads as this, never as today's default (:func:`stored_values`).
LEGACY_VALUES: dict[str, Any] = {"cost_z": "mixture", "cost_z_share": 0.5, "conservative": "off"}

#: Fields that may change when a run is resumed (they do not change the trained online weights; ``ema_tau``
#: only changes the averaged inference copy, which starts from the current weights when it did not exist).
RESUMABLE_FIELDS = ("steps", "log_every", "save_every", "device", "sample_rows", "ema_tau")


def _field(group: str, default: Any, description: str, **constraints: Any) -> Any:
    """A spec field of ``group`` (a key of :data:`GROUPS`)."""
    assert group in GROUPS, group
    return Field(default, description=description, json_schema_extra={"group": group}, **constraints)


class PretrainSpec(BaseModel):
    """Everything that defines an FB pretraining run (stored, resolved and flat, in the checkpoint)."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True, allow_inf_nan=False)

    preset: PresetName = Field("paper", description="Preset these values started from (set by --preset).")

    # -- architecture
    method: Literal["fb", "crl-fb"] = _field("architecture", "fb", "fb: reward-free FB, F(s, a, z) and π(s, z) "
                                            "(the model ours, FB and FB(z_r − z_c) deploy); crl-fb: the paper's "
                                            "primal-dual baseline CRL_FB (§4.1), F, π and a multiplier λ conditioned "
                                            "on (z_r, z_c, η) and trained on eq. 10's Lagrangian.")
    latent_dim: int = _field("architecture", 50, "Latent dimension d of z, F and B.", ge=2, le=4096)
    preprocessor_hidden: Hidden = _field("architecture", (1024, 1024), "Hidden widths of each embedding MLP, "
                                         "comma-separated.")
    embed_dim: int = _field("architecture", 512, "Output width of each embedding MLP.", ge=1, le=16384)
    forward_hidden: Hidden = _field("architecture", (1024, 1024), "Hidden widths of each of the 2 F heads, "
                                    "comma-separated.")
    backward_hidden: Hidden = _field("architecture", (256, 256, 256), "Hidden widths of B, comma-separated.")
    actor_hidden: Hidden = _field("architecture", (1024, 1024), "Hidden widths of the actor trunk, "
                                  "comma-separated.")
    layer_norm: bool = _field("architecture", False, "LayerNorm + tanh after the first layer of the embeddings "
                              "and B (Touati et al.'s FB code; not in Table 3).")
    obs_norm: bool = _field("architecture", False, "Standardise observations with the dataset's mean and std "
                            "inside F, B and the actor (the statistics are stored with the model).")
    fourier_features: int = _field("architecture", 0, "Append K random Fourier features sin/cos(2π sW) of the "
                                   "observation in F, B and the actor (0: off).", ge=0, le=4096)
    fourier_scale: float = _field("architecture", 10.0, "Std of the frequencies W, in cycles per unit of the "
                                  "observation (standardised, with obs_norm): 10 gives features down to a few cm "
                                  "of the maze's positions in metres.", gt=0, le=1e4)
    fourier_in: Literal["all", "backward"] = _field("architecture", "all", "Which networks get the Fourier "
                                                    "features: all (F, B and the actor) or backward (B alone: a "
                                                    "sharper inferred reward, a smooth F and actor).")

    # -- optimisation
    batch_size: int = _field("optimisation", 512, "Transitions per update (≥ 2: the loss needs i ≠ j).",
                             ge=2, le=65536)
    lr: float = _field("optimisation", 1e-4, "Adam learning rate of F and B.", gt=0, le=1.0)
    actor_lr: float = _field("optimisation", 1e-4, "Adam learning rate of the actor.", gt=0, le=1.0)
    lr_decay: float = _field("optimisation", 0.0, "Share of the final steps, in [0, 1], over which both "
                             "learning rates anneal to 0 on a cosine (0: constant, as Table 3).", ge=0, le=1)
    gamma: float = _field("optimisation", 0.98, "Discount γ, in (0, 1).", gt=0, lt=1)
    tau: float = _field("optimisation", 0.01, "Polyak coefficient of the target networks, applied every step.",
                        gt=0, le=1)
    ema_tau: float = _field("optimisation", 0.0, "Polyak rate, every step, of an averaged copy of F, B and the "
                            "actor that inference (evaluate, calibrate, …) uses (0: off, inference uses the "
                            "online weights).", ge=0, lt=1)
    policy_noise: float = _field("optimisation", 0.2, "σ of the policy smoothing noise.", ge=0, le=1)
    noise_clip: float = _field("optimisation", 0.3, "Clip of the policy smoothing noise.", ge=0, le=1)
    ortho_coef: float = _field("optimisation", 1.0, "Weight of B's orthonormality regulariser.", ge=0, le=1000)
    z_mix_ratio: float = _field("optimisation", 0.5, "Share of training z's taken from B of batch states, the "
                                "rest Gaussian.", ge=0, le=1)
    lambda_lr: float = _field("optimisation", 1e-4, "Adam learning rate of CRL_FB's multiplier network λ(z_r, "
                              "z_c, η) (method crl-fb only).", gt=0, le=1.0)
    conservative: Literal["off", "vc", "mc"] = _field(
        "optimisation", "off", "Conservative FB (Jeen et al. 2024): vc penalises F·z, mc the measure F·B, at "
        "out-of-distribution and policy actions against the data's (a logsumexp over action samples minus the "
        "data action's value), weighted by α; off: the paper's FB (docs/pretraining.md).")
    conservative_samples: int = _field("optimisation", 12, "Action samples per state of the conservative "
                                       "penalty (the reference: 12).", ge=4, le=256)
    conservative_ood_share: float = _field("optimisation", 0.5, "Share of those samples drawn uniformly; the "
                                           "rest splits evenly into the actor's at s, its at s' and the data "
                                           "action (a multiple of 0.25).", gt=0, le=1)
    conservative_target: float = _field("optimisation", 50.0, "Target τ of the penalty: α rises while the "
                                        "penalty exceeds it (Lagrange tuning, the reference's).", gt=0)
    conservative_alpha: Optional[float] = _field("optimisation", None, "A fixed penalty weight α instead of "
                                                 "the Lagrange-tuned one (default: tuned).", ge=0)
    cost_z: Literal["mixture", "family"] = _field(
        "optimisation", "mixture", "How CRL_FB draws the training cost embedding z_c (method crl-fb only): mixture "
        "(the paper's: FB's z mixture, η uniform over the trained range) or family (a share --cost-z-share of the "
        "rows takes the embedding E[c B] of the domain's velocity indicator at a limit drawn log-uniformly over "
        "[¼, 2]× the domain's default, computed on the batch with the current B, and a budget over that cost's "
        "own latent range; docs/pretraining.md).")
    cost_z_share: float = _field("optimisation", 0.5, "Share of the rows whose z_c a family draw replaces "
                                 "(--cost-z family only).", gt=0, le=1)
    lambda_cap: float = _field("optimisation", 100.0, "Upper bound Λ of CRL_FB's multiplier, λ ∈ (0, Λ) "
                               "(method crl-fb only; the same as ours' default λ search range Λ).", gt=1, le=1e6)
    grad_clip: float = _field("optimisation", 1.0, "Clamp each gradient element to ± this value (0: off).", ge=0)

    # -- schedule and checkpoints
    steps: int = _field("schedule", 1_000_000, "Gradient steps in total.", ge=1, le=1_000_000_000)
    log_every: int = _field("schedule", 1000, "Steps between metric rows and progress figures.", ge=1)
    save_every: int = _field("schedule", 10_000, "Steps between checkpoints.", ge=1)
    sample_rows: int = _field("schedule", 50_000, "Transitions (next_obs, action, physics) kept in the "
                              "checkpoint for reward inference without the dataset (0: none).", ge=0, le=10_000_000)

    # -- run
    seed: int = _field("run", 0, "Seed of the initial weights and of batch, z and noise sampling.", ge=0,
                       le=2**32 - 1)
    device: DeviceName = _field("run", "auto", "Torch device: auto (CUDA when present), cpu or cuda.")
    precision: Literal["auto", "fp32", "tf32", "bf16"] = _field(
        "run", "fp32", "fp32: exact; tf32: fp32 matmuls on TF32 tensor cores (CUDA; no effect on CPU); bf16: "
        "autocast the network matmuls to bfloat16, weights, optimiser and losses stay fp32 (about 3x faster at "
        "paper size on CPUs with AMX); auto: bf16 where it runs fast (a CPU with AMX tiles, a CUDA GPU with "
        "bf16), else fp32 — the checkpoint stores which."
    )
    compile: bool = _field("run", False, "Wrap the update in torch.compile (measure before using).")

    @field_validator("preprocessor_hidden", "forward_hidden", "backward_hidden", "actor_hidden", mode="before")
    @classmethod
    def _parse_hidden(cls, v: Any) -> Any:
        if isinstance(v, str):
            parts = [p.strip() for p in v.split(",") if p.strip()]
            try:
                return tuple(int(p) for p in parts)
            except ValueError:
                raise ValueError(f"expected comma-separated layer widths like 256,256, got {v!r}") from None
        if isinstance(v, int):
            return (v,)
        return v

    @field_validator("preprocessor_hidden", "forward_hidden", "backward_hidden", "actor_hidden")
    @classmethod
    def _check_hidden(cls, v: Hidden) -> Hidden:
        if not 1 <= len(v) <= 8:
            raise ValueError("needs 1 to 8 hidden layers")
        if any(not 1 <= h <= 16384 for h in v):
            raise ValueError("layer widths must be in 1..16384")
        return v

    @model_validator(mode="after")
    def _conservative(self) -> "PretrainSpec":
        if self.conservative == "off":
            return self
        if self.method != "fb":
            raise ValueError("conservative applies to method fb only")
        self.conservative_split()
        return self

    def conservative_split(self) -> tuple[int, int]:
        """(uniform, actor) action samples of the conservative penalty: the uniform share of the samples, and
        each of the three actor groups (actor at s, actor at s', data action) a third of the rest."""
        n = self.conservative_samples
        ood = n * self.conservative_ood_share
        if (self.conservative_ood_share * 4) % 1 or ood % 1 or (n - ood) % 3:
            raise ValueError(f"conservative_samples {n} × conservative_ood_share {self.conservative_ood_share} "
                             "must split into whole uniform samples and three equal actor groups (share a "
                             "multiple of 0.25; e.g. 12 × 0.5)")
        return int(ood), int((n - ood) // 3)

    def arch(
        self,
        obs_dim: int,
        act_dim: int,
        *,
        obs_shift: Any = None,
        obs_scale: Any = None,
        obs_fourier: Any = None,
    ) -> dict[str, Any]:
        """Constructor arguments of :class:`fbconstrain.fb.model.FBModel` for this spec
        (:func:`fbconstrain.fb.model.model_arch`); the ``obs_*`` ones come from the dataset and the seed
        (observation statistics with ``obs_norm``, Fourier frequencies with ``fourier_features``)."""
        from fbconstrain.fb.model import model_arch

        return model_arch(
            obs_dim, act_dim, self.latent_dim, preprocessor_hidden=self.preprocessor_hidden,
            embed_dim=self.embed_dim, forward_hidden=self.forward_hidden, backward_hidden=self.backward_hidden,
            actor_hidden=self.actor_hidden, layer_norm=self.layer_norm, obs_shift=obs_shift, obs_scale=obs_scale,
            obs_fourier=obs_fourier, fourier_in=self.fourier_in, method=self.method,
            lambda_cap=self.lambda_cap,
        )

    def record(self) -> dict[str, Any]:
        """JSON-ready flat dict (tuples as lists) for the registry header."""
        return json.loads(self.model_dump_json())


def field_group(name: str) -> str | None:
    """The group (a key of :data:`GROUPS`) of spec field ``name``; ``None`` for ``preset``, which has none."""
    extra = PretrainSpec.model_fields[name].json_schema_extra
    return extra.get("group") if isinstance(extra, dict) else None  # type: ignore[return-value]


def fields_by_group() -> dict[str, list[str]]:
    """The grouped spec fields, in :data:`GROUPS` order and declaration order within a group."""
    out: dict[str, list[str]] = {g: [] for g in GROUPS}
    for name in PretrainSpec.model_fields:
        group = field_group(name)
        if group is not None:
            out[group].append(name)
    return out


def stored_values(values: Mapping[str, Any]) -> dict[str, Any]:
    """A stored spec's values, with :data:`LEGACY_VALUES` for the fields it predates."""
    return {**LEGACY_VALUES, **dict(values)}


def make_spec(values: Mapping[str, Any], flags: Iterable[str] = ()) -> PretrainSpec:
    """Validate a dict into a :class:`PretrainSpec`, turning pydantic errors into one-line :class:`SpecError`; a
    field in ``flags`` (set by a command-line option) is named as its flag (``--batch-size``), others as fields
    (a spec file's keys)."""
    flagged = set(flags)
    try:
        return PretrainSpec(**dict(values))
    except ValidationError as exc:
        name = lambda f: "--" + f.replace("_", "-") if f in flagged else f  # noqa: E731
        raise SpecError(validation_message(exc, "pretrain spec", name)) from None
    except TypeError as exc:  # e.g. non-string keys from a hand-made mapping
        raise SpecError(f"invalid pretrain spec: {exc}") from None


def load_spec_file(path: str | Path, table: str = "pretrain") -> dict[str, Any]:
    """Read a TOML (``.toml``) or JSON spec file into a flat dict; a ``[table]`` table is used if present
    (``[pretrain]`` for ``fbc pretrain --spec``, ``[sweep]`` for ``fbc sweep --spec``)."""
    p = Path(path)
    if not p.is_file():
        raise SpecError(f"spec file not found: {p}")
    try:
        if p.suffix.lower() == ".json":
            data = json.loads(p.read_text())
        else:
            data = tomllib.loads(p.read_text())
    except (tomllib.TOMLDecodeError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise SpecError(f"{p}: cannot parse spec file ({str(exc).splitlines()[0]})") from None
    if not isinstance(data, dict):
        raise SpecError(f"{p}: a spec file must hold a table/object of fields")
    if isinstance(data.get(table), dict):
        data = data[table]
    return dict(data)


def default_preset(device: str = "auto") -> str:
    """``paper`` when training will run on CUDA, else ``cpu`` (docs/design.md A: presets)."""
    import torch

    if device == "cuda" or (device == "auto" and torch.cuda.is_available()):
        return "paper"
    return "cpu"


def resolve_spec(
    domain: str | None,
    *,
    preset: str | None = None,
    spec_file: str | Path | None = None,
    overrides: Mapping[str, Any] | None = None,
    name_flags: bool = False,
) -> PretrainSpec:
    """Resolve preset < spec file < overrides into a validated spec (``None`` overrides are ignored); with
    ``name_flags`` (the CLI's overrides are its options) an error names an override by its flag.

    ``domain`` is the canonical domain name; only the maze (``point_mass_maze``) changes a preset: ``paper``
    takes Table 3's d = 100 and γ = 0.99 there and ``tiny`` γ = 0.99, while ``cpu`` keeps d = 50 and γ = 0.98
    for every domain (:mod:`fbconstrain.fb.presets`). The preset is ``preset`` (or the spec file's), else
    :func:`default_preset` of the device asked for.
    """
    file_values = load_spec_file(spec_file) if spec_file is not None else {}
    flags = {k: v for k, v in (overrides or {}).items() if v is not None}
    name = flags.pop("preset", None) or preset or file_values.get("preset")
    if name is None:
        name = default_preset(str(flags.get("device") or file_values.get("device") or "auto"))
    if name not in PRESETS:
        raise SpecError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}")
    values = preset_values(str(name), domain)
    values.update(file_values)
    values.update(flags)
    values["preset"] = name
    return make_spec(values, flags if name_flags else ())
