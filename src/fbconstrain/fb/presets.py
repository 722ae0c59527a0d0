"""Pretraining presets: ``paper`` (Table 3), ``cpu`` (2 CPU cores, ≈ 25 min for the maze) and ``tiny`` (tests).

Each preset is a function of the (canonical) domain name, because Table 3 makes two fields
domain-dependent: d = 50 (100 for the maze) and γ = 0.98 (0.99 for the maze). A preset gives every
:class:`fbconstrain.fb.spec.PretrainSpec` field that differs from the spec's own defaults.

Reading of Table 3 (the public code of Jeen et al. 2024, which the paper follows, fixes the layer layout):
- "Preprocessor dimensions (1024, 1024)": two hidden ReLU layers of 1024 in each embedding MLP, whose
  ReLU output has 512 features (public code's ``preprocessor_output_dimension``);
- "F / ψ dimensions (1024, 1024)": two hidden layers of 1024 in each of the 2 F heads (the public
  config, ``agents/fb/config.yaml``, has ``forward_hidden_dimension: 1024`` too; revisions before
  January 2025 had 256);
- "B / φ dimensions (256, 256, 256)": three hidden ReLU layers of 256, then d outputs projected to √d;
- the actor uses the same embedding sizes and a (1024, 1024) trunk, as in the public code.
"""

from __future__ import annotations

from typing import Any, Callable

PRESETS = ("paper", "cpu", "tiny")
MAZE = "point_mass_maze"


def _is_maze(domain: str | None) -> bool:
    return domain in (MAZE, "maze")


def paper(domain: str | None) -> dict[str, Any]:
    """Table 3 exactly: d 50 (100 maze), γ 0.98 (0.99 maze), batch 512, Adam 1e-4, τ 0.01, σ 0.2 / 0.3, 1M steps."""
    maze = _is_maze(domain)
    return {
        "preset": "paper",
        "latent_dim": 100 if maze else 50,
        "preprocessor_hidden": (1024, 1024),
        "embed_dim": 512,
        "forward_hidden": (1024, 1024),
        "backward_hidden": (256, 256, 256),
        "actor_hidden": (1024, 1024),
        "batch_size": 512,
        "lr": 1e-4,
        "actor_lr": 1e-4,
        "gamma": 0.99 if maze else 0.98,
        "tau": 0.01,
        "policy_noise": 0.2,
        "noise_clip": 0.3,
        "ortho_coef": 1.0,
        "z_mix_ratio": 0.5,
        "steps": 1_000_000,
        "log_every": 1000,
        "save_every": 10_000,
    }


def cpu(domain: str | None) -> dict[str, Any]:
    """Networks 256 wide, d 50, γ 0.98, batch 512, 30k steps, LayerNorm + tanh first layers: ≈ 25 min on 2 cores.

    Same method and the Table 3 optimiser, batch, target and smoothing settings; widths and step count shrink
    (the size of DESIGN B2's probe; ≈ 20 updates/s with 2 threads at batch 512).

    γ = 0.98 for every domain, the maze included (Table 3 has 0.99 there): on the same three seeds (0, 1, 3)
    the maze models at 0.98 hit 38 / 50 / 19 % of 32 random goals at 30k against 16 / 41 / 16 % at 0.99,
    came to rest a median 3.2 / 2.4 / 3.6 cm from them against 6.1 / 3.1 / 4.9 cm, and scored ≥ 450 on
    top-left at 6 of 9 checkpoints (18k, 24k, 30k) against 2 of 9 (docs/results.md). 0.95 (seed 0) hit
    fewer random goals than 0.98 (25 %).

    Batch 512 (Table 3's; the preset had 256 until the shipped maze model v3 was made): at 256 the maze's
    goal-reaching return swung between checkpoints at every length measured (three seeds, 14 of 36
    checkpoints ≥ 450 on top-left, many near 0); at 512 one seed of four held ≥ 450 from 14k steps on, two
    swung (4–939) and one stayed low (6–343), all at low cost (docs/results.md). 30k steps: the losses level
    off by ≈ 20k, and longer did not help (the weak seed at 0.99; two seeds at 0.98 resumed to 50k). The miss
    is precision: on 32 random goals every seed at γ 0.99 stopped a median 3–6 cm away (hits 12–41 %; five
    seeds at 0.98: 2.3–3.6 cm, 19–50 %), its inferred reward 7–8 times broader than the goal; d = 100,
    ``obs_norm``, ``lr_decay``, ``fourier_features`` (in all nets or B alone) and resting-state data
    (measured on seeds 0 and 1) did not remove it, so none is on.

    ``layer_norm`` (as in Touati et al.'s FB code) because without it this size diverged on a 300k-transition
    maze dataset (random actions held 1–40 steps, uniform starts): the off-diagonal measure loss grew from
    ≈ 470 at 11k steps to 11,300 at 24k and the orthonormality loss from 100 to 1,080, while with it the
    orthonormality loss stayed below 45 and Q levelled off (≈ 188) over the same 24k steps.

    d = 50 for every domain, the maze included (the paper has 100 there): at batch 256 with d = 100 the
    maze run degraded from 8k steps on (off-diagonal loss 133 → 511, orthonormality 1.4 → 77, measure loss
    −548 → +371 by 32k), while d = 50 stayed level over 100k steps (docs/results.md).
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
    )
    return out


def tiny(domain: str | None) -> dict[str, Any]:
    """Seconds on one core: for tests and smoke runs only (the model is not useful)."""
    maze = _is_maze(domain)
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
        gamma=0.99 if maze else 0.98,
        steps=200,
        log_every=50,
        save_every=100,
    )
    return out


_BUILDERS: dict[str, Callable[[str | None], dict[str, Any]]] = {"paper": paper, "cpu": cpu, "tiny": tiny}


def preset_values(name: str, domain: str | None) -> dict[str, Any]:
    """The field values of preset ``name`` for ``domain`` (canonical name or ``None`` for non-maze defaults)."""
    return dict(_BUILDERS[name](domain))
