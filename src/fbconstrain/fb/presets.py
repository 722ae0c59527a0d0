"""Pretraining presets: ``paper`` (Table 3), ``cpu`` (2 CPU cores) and ``tiny`` (tests) (docs/pretraining.md).

Each preset is a function of the domain, because Table 3 makes two fields domain-dependent: d = 50 (100 for
the maze) and γ = 0.98 (0.99 for the maze); a domain declares where a preset departs for it
(``DomainSpec.preset_changes``, ``envs/maze.py``). A preset gives every
:class:`fbconstrain.fb.spec.PretrainSpec` field that differs from the spec's own defaults.

Reading of Table 3 (the public code of Jeen et al. 2024, which the paper follows, fixes the layer layout):
- "Preprocessor dimensions (1024, 1024)": two hidden ReLU layers of 1024 in each embedding MLP, whose
  ReLU output has 512 features (public code's ``preprocessor_output_dimension``);
- "F / ψ dimensions (1024, 1024)": two hidden layers of 1024 in each of the 2 F heads (the public
  config, ``agents/fb/config.yaml``, has ``forward_hidden_dimension: 1024`` too: docs/pretraining.md, Presets);
- "B / φ dimensions (256, 256, 256)": three hidden ReLU layers of 256, then d outputs projected to √d;
- the actor uses the same embedding sizes and a (1024, 1024) trunk, as in the public code.
"""

from __future__ import annotations

from typing import Any, Callable, Literal, get_args

PresetName = Literal["paper", "cpu", "tiny"]
PRESETS: tuple[str, ...] = get_args(PresetName)


def _changes(preset: str, domain: str | None) -> dict[str, Any]:
    """Where ``preset`` departs for ``domain`` (name or short name; ``None``: nowhere), as the domain declares."""
    if domain is None:
        return {}
    from fbconstrain.envs import get_domain

    return dict(get_domain(domain).preset_changes.get(preset, {}))


def paper(domain: str | None) -> dict[str, Any]:
    """Table 3 exactly: d 50 (100 maze), γ 0.98 (0.99 maze), batch 512, Adam 1e-4, τ 0.01, σ 0.2 / 0.3, 1M steps."""
    return {
        "preset": "paper",
        "latent_dim": 50,
        "preprocessor_hidden": (1024, 1024),
        "embed_dim": 512,
        "forward_hidden": (1024, 1024),
        "backward_hidden": (256, 256, 256),
        "actor_hidden": (1024, 1024),
        "batch_size": 512,
        "lr": 1e-4,
        "actor_lr": 1e-4,
        "gamma": 0.98,
        "tau": 0.01,
        "policy_noise": 0.2,
        "noise_clip": 0.3,
        "ortho_coef": 1.0,
        "z_mix_ratio": 0.5,
        "steps": 1_000_000,
        "log_every": 1000,
        "save_every": 10_000,
    } | _changes("paper", domain)


def cpu(domain: str | None) -> dict[str, Any]:
    """Networks 256 wide, d 50, γ 0.98, batch 512, 30k steps, LayerNorm + tanh first layers: for 2 CPU cores.

    Why each departs from ``paper`` (measured seed by seed): docs/pretraining.md (Presets) and docs/results.md.
    """
    out = paper(domain)
    out.update(
        preset="cpu",
        latent_dim=50,
        preprocessor_hidden=(256, 256),
        embed_dim=256,
        forward_hidden=(256, 256),
        backward_hidden=(256, 256, 256),
        actor_hidden=(256, 256),
        layer_norm=True,
        gamma=0.98,
        batch_size=512,
        steps=30_000,
        log_every=1000,
        save_every=10_000,
        # bf16 autocast where it runs fast (AMX tiles / CUDA bf16), else fp32: it learns at least as well as
        # fp32, in more updates per second (docs/pretraining.md, "bf16 training on the maze recipe").
        precision="auto",
    )
    return out


def tiny(domain: str | None) -> dict[str, Any]:
    """Seconds on one core: for tests and smoke runs only (the model is not useful)."""
    out = paper(domain)
    out.update(
        preset="tiny",
        latent_dim=8,
        preprocessor_hidden=(32,),
        embed_dim=32,
        forward_hidden=(32,),
        backward_hidden=(32, 32),
        actor_hidden=(32,),
        batch_size=32,
        lr=1e-3,
        actor_lr=1e-3,
        gamma=0.98,
        steps=200,
        log_every=50,
        save_every=100,
    )
    return out | _changes("tiny", domain)


_BUILDERS: dict[str, Callable[[str | None], dict[str, Any]]] = {"paper": paper, "cpu": cpu, "tiny": tiny}


def preset_values(name: str, domain: str | None) -> dict[str, Any]:
    """The field values of preset ``name`` for ``domain`` (canonical name or ``None`` for non-maze defaults)."""
    return dict(_BUILDERS[name](domain))


def format_value(v: Any) -> str:
    """A field value as help text shows it: on/off, widths as a flag takes them (256,256), 1,000,000, 1e-4."""
    if isinstance(v, bool):
        return "on" if v else "off"
    if isinstance(v, (tuple, list)):
        return ",".join(str(x) for x in v)
    if isinstance(v, int):
        return f"{v:,}"
    if isinstance(v, float):
        if v != 0 and abs(v) <= 1e-3:
            mantissa, exponent = f"{v:e}".split("e")
            return f"{mantissa.rstrip('0').rstrip('.')}e{int(exponent)}"
        return f"{v:g}"
    return str(v)


def describe(field: str, default: Any) -> str:
    """What the presets set spec field ``field`` to, as a sentence of help text (``default``: the spec's).

    E.g. ``Presets: paper 50 (maze 100); cpu 50; tiny 8.``, ``Every preset: 0.01.`` or, for a field no preset
    sets, ``Default: auto.``
    """
    from fbconstrain.envs import DOMAINS

    domains = [None, *(d.short for d in DOMAINS.values() if d.preset_changes)]
    values = {(name, dom): preset_values(name, dom) for name in PRESETS for dom in domains}
    if not any(field in v for v in values.values()):
        return "" if default is None else f"Default: {format_value(default)}."  # None: the help says what it means
    texts: dict[str, list[str]] = {}
    for name in PRESETS:
        plain = values[name, None].get(field, default)
        text = format_value(plain) + "".join(f" ({dom} {format_value(v)})" for dom in domains[1:]
                                             if (v := values[name, dom].get(field, default)) != plain)
        texts.setdefault(text, []).append(name)
    if len(texts) == 1:
        return f"Every preset: {next(iter(texts))}."
    return "Presets: " + "; ".join(f"{' and '.join(names)} {text}" for text, names in texts.items()) + "."
