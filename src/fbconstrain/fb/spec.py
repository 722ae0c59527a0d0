"""The pretraining run spec: a validated pydantic model, built from a preset, a spec file and flag overrides.

Precedence (lowest first): the spec's defaults < the preset (domain-dependent, :mod:`fbconstrain.fb.presets`)
< the spec file (TOML or JSON; flat keys, or a ``[pretrain]`` table) < flags. Unknown keys and
out-of-range values raise :class:`fbconstrain.errors.SpecError` with one line naming the field.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import Any, Literal, Mapping

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from fbconstrain.errors import SpecError
from fbconstrain.fb.presets import PRESETS, preset_values

Hidden = tuple[int, ...]

#: Fields that may change when a run is resumed (they do not change the trained online weights; ``ema_tau``
#: only changes the averaged inference copy, which starts from the current weights when it did not exist).
RESUMABLE_FIELDS = ("steps", "log_every", "save_every", "device", "sample_rows", "ema_tau")


class PretrainSpec(BaseModel):
    """Everything that defines an FB pretraining run (stored, resolved, in the checkpoint)."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True)

    preset: Literal["paper", "cpu", "tiny"] = Field("paper", description="Preset these values started from.")
    latent_dim: int = Field(50, ge=2, le=4096, description="d, dimension of z, F and B (Table 3: 50, 100 for maze).")
    preprocessor_hidden: Hidden = Field((1024, 1024), description="Hidden widths of each embedding MLP.")
    embed_dim: int = Field(512, ge=1, le=16384, description="Output width of each embedding MLP.")
    forward_hidden: Hidden = Field((1024, 1024), description="Hidden widths of each of the 2 F heads.")
    backward_hidden: Hidden = Field((256, 256, 256), description="Hidden widths of B.")
    actor_hidden: Hidden = Field((1024, 1024), description="Hidden widths of the actor trunk.")
    layer_norm: bool = Field(False, description="LayerNorm + tanh after the first layer of the embeddings and B.")
    obs_norm: bool = Field(False, description="Standardise observations with the dataset's mean and std inside "
                           "F, B and the actor (the statistics are stored with the model).")
    fourier_features: int = Field(0, ge=0, le=4096, description="K random Fourier features sin/cos(2π sW) of "
                                  "the observation appended in F, B and the actor (0: off).")
    fourier_scale: float = Field(10.0, gt=0, le=1e4, description="Std of W's entries, in cycles per unit of the "
                                 "(standardised, with obs_norm) observation.")
    fourier_in: Literal["all", "backward"] = Field("all", description="Which networks get the Fourier "
                                                   "features: all (F, B, actor) or backward (B alone).")
    batch_size: int = Field(512, ge=2, le=65536, description="Transitions per update (≥ 2: the loss needs i ≠ j).")
    lr: float = Field(1e-4, gt=0, le=1.0, description="Adam learning rate of F and B.")
    actor_lr: float = Field(1e-4, gt=0, le=1.0, description="Adam learning rate of the actor.")
    lr_decay: float = Field(0.0, ge=0, le=1, description="Share of the final steps over which both learning "
                            "rates anneal to 0 on a cosine (0: constant, as Table 3).")
    gamma: float = Field(0.98, gt=0, lt=1, description="Discount γ (Table 3: 0.98, 0.99 for maze).")
    tau: float = Field(0.01, gt=0, le=1, description="Polyak coefficient of the target networks, every step.")
    ema_tau: float = Field(0.0, ge=0, lt=1, description="Polyak rate of an averaged copy of F, B and the actor "
                           "that inference uses (0: off, inference uses the online weights).")
    policy_noise: float = Field(0.2, ge=0, le=1, description="σ of the policy smoothing noise.")
    noise_clip: float = Field(0.3, ge=0, le=1, description="Clip of the policy smoothing noise.")
    ortho_coef: float = Field(1.0, ge=0, le=1000, description="Weight of B's orthonormality regulariser.")
    z_mix_ratio: float = Field(0.5, ge=0, le=1, description="Share of training z's taken from B of batch states.")
    grad_clip: float = Field(1.0, ge=0, description="Clamp each gradient element to ±grad_clip (0: off).")
    steps: int = Field(1_000_000, ge=1, le=1_000_000_000, description="Gradient steps in total.")
    log_every: int = Field(1000, ge=1, description="Steps between metric rows.")
    save_every: int = Field(10_000, ge=1, description="Steps between checkpoints.")
    sample_rows: int = Field(50_000, ge=0, le=10_000_000, description="Transitions (next_obs, action, physics) "
                             "kept in the checkpoint for reward inference without the dataset (0: none).")
    seed: int = Field(0, ge=0, le=2**32 - 1, description="Seed of torch (init) and of the batch/noise generator.")
    device: Literal["auto", "cpu", "cuda"] = Field("auto", description="auto: CUDA when present.")
    precision: Literal["fp32", "tf32", "bf16"] = Field(
        "fp32", description="fp32: exact; tf32: fp32 matmuls on TF32 tensor cores (CUDA; no effect on CPU); "
        "bf16: autocast the network matmuls to bfloat16 (weights, optimiser and losses stay fp32)."
    )
    compile: bool = Field(False, description="Wrap the update in torch.compile (measure before using).")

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

    def arch(self, obs_dim: int, act_dim: int) -> dict[str, Any]:
        """Constructor arguments of :class:`fbconstrain.fb.networks.FBModel` for this spec."""
        return {
            "obs_dim": int(obs_dim),
            "act_dim": int(act_dim),
            "d": self.latent_dim,
            "preprocessor_hidden": list(self.preprocessor_hidden),
            "embed_dim": self.embed_dim,
            "forward_hidden": list(self.forward_hidden),
            "backward_hidden": list(self.backward_hidden),
            "actor_hidden": list(self.actor_hidden),
            "heads": 2,
            "layer_norm": self.layer_norm,
        }

    def record(self) -> dict[str, Any]:
        """JSON-ready dict (tuples as lists) for the registry header."""
        return json.loads(self.model_dump_json())


def _one_line(exc: ValidationError) -> str:
    parts = []
    for e in exc.errors():
        loc = ".".join(str(x) for x in e.get("loc", ())) or "spec"
        msg = e.get("msg", "invalid")
        if e.get("type") == "extra_forbidden":
            msg = "unknown field"
        parts.append(f"{loc}: {msg}")
    return "invalid pretrain spec: " + "; ".join(parts)


def make_spec(values: Mapping[str, Any]) -> PretrainSpec:
    """Validate a dict into a :class:`PretrainSpec`, turning pydantic errors into one-line :class:`SpecError`."""
    try:
        return PretrainSpec(**dict(values))
    except ValidationError as exc:
        raise SpecError(_one_line(exc)) from None
    except TypeError as exc:  # e.g. non-string keys from a hand-made mapping
        raise SpecError(f"invalid pretrain spec: {exc}") from None


def load_spec_file(path: str | Path) -> dict[str, Any]:
    """Read a TOML (``.toml``) or JSON spec file into a flat dict; a ``[pretrain]`` table is used if present."""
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
    if isinstance(data.get("pretrain"), dict):
        data = data["pretrain"]
    return dict(data)


def default_preset(device: str = "auto") -> str:
    """``paper`` when training will run on CUDA, else ``cpu`` (DESIGN A: presets)."""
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
) -> PretrainSpec:
    """Resolve preset < spec file < overrides into a validated spec (``None`` overrides are ignored).

    ``domain`` is the canonical domain name (``point_mass_maze`` selects the maze defaults d = 100, γ = 0.99).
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
    return make_spec(values)
