"""``fbc pretrain``: train a reward-free FB model on a registry dataset, checkpointed and resumable."""

from __future__ import annotations

from enum import Enum
from pathlib import Path
from typing import Any, Optional

import typer

from fbconstrain.cli.common import (
    JsonOpt, RegistryOpt, emit_json, err_console, fail, handle_errors, out_console, progress_bar, registry_from,
)
from fbconstrain.errors import SpecError


class Preset(str, Enum):
    paper = "paper"
    cpu = "cpu"
    tiny = "tiny"


class Device(str, Enum):
    auto = "auto"
    cpu = "cpu"
    cuda = "cuda"


class Precision(str, Enum):
    fp32 = "fp32"
    tf32 = "tf32"
    bf16 = "bf16"


def _fmt(v: Any) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def register(app: typer.Typer) -> None:
    @app.command("pretrain")
    @handle_errors
    def pretrain(
        domain: Optional[str] = typer.Option(None, "--domain", help="Domain to train: walker, quadruped or maze "
                                             "(= point_mass_maze). Uses the domain's newest dataset unless --dataset "
                                             "is given.", show_default=False),
        dataset: Optional[str] = typer.Option(None, "--dataset", help="Dataset id to train on (default: the newest "
                                              "dataset of --domain).", show_default=False),
        resume: Optional[str] = typer.Option(None, "--resume", help="Continue the run of this model id from its last "
                                             "checkpoint (only --steps, --log-every, --save-every, --device, "
                                             "--sample-rows and --ema-tau may change).", show_default=False),
        preset: Optional[Preset] = typer.Option(None, "--preset", help="paper = Table 3 of the paper (a GPU job); "
                                                "cpu = 2 CPU cores, ≈ 25 min for the maze; tiny = seconds, for tests. "
                                                "Default: paper with CUDA, else cpu.", show_default=False),
        spec_file: Optional[Path] = typer.Option(None, "--spec", help="TOML or JSON file of spec fields (flat, or "
                                                 "under [pretrain]); flags override it.", show_default=False),
        steps: Optional[int] = typer.Option(None, "--steps", help="Gradient steps in total (paper 1,000,000; cpu "
                                            "30,000; tiny 200).", show_default=False),
        batch_size: Optional[int] = typer.Option(None, "--batch-size", help="Transitions per update (paper and "
                                                 "cpu 512, tiny 32).", show_default=False),
        lr: Optional[float] = typer.Option(None, "--lr", help="Adam learning rate of F and B (paper 1e-4).",
                                           show_default=False),
        actor_lr: Optional[float] = typer.Option(None, "--actor-lr", help="Adam learning rate of the actor "
                                                 "(paper 1e-4).", show_default=False),
        lr_decay: Optional[float] = typer.Option(None, "--lr-decay", help="Share of the final steps over which both "
                                                 "learning rates anneal to 0 on a cosine, in [0, 1] (paper 0: "
                                                 "constant).", show_default=False),
        latent_dim: Optional[int] = typer.Option(None, "--latent-dim", "-d", help="Latent dimension d of z, F and B "
                                                 "(paper 50, 100 for maze).", show_default=False),
        gamma: Optional[float] = typer.Option(None, "--gamma", help="Discount γ in (0, 1) (paper 0.98, 0.99 for "
                                              "maze; cpu 0.98 everywhere).", show_default=False),
        tau: Optional[float] = typer.Option(None, "--tau", help="Polyak coefficient of the target networks, applied "
                                            "every step (paper 0.01).", show_default=False),
        ema_tau: Optional[float] = typer.Option(None, "--ema-tau", help="Polyak rate of an averaged copy of F, B "
                                                "and the actor that evaluate/calibrate use, every step; 0 = off "
                                                "(paper 0; may be set when resuming).", show_default=False),
        preprocessor_hidden: Optional[str] = typer.Option(None, "--preprocessor-hidden", help="Hidden widths of each "
                                                          "embedding MLP, comma-separated (paper 1024,1024; cpu "
                                                          "256,256).", show_default=False),
        embed_dim: Optional[int] = typer.Option(None, "--embed-dim", help="Output width of each embedding MLP (paper "
                                                "512, cpu 256).", show_default=False),
        forward_hidden: Optional[str] = typer.Option(None, "--forward-hidden", help="Hidden widths of each F head "
                                                     "(paper 1024,1024; cpu 256,256).", show_default=False),
        backward_hidden: Optional[str] = typer.Option(None, "--backward-hidden", help="Hidden widths of B (paper and "
                                                      "cpu 256,256,256).", show_default=False),
        actor_hidden: Optional[str] = typer.Option(None, "--actor-hidden", help="Hidden widths of the actor trunk "
                                                   "(paper 1024,1024; cpu 256,256).", show_default=False),
        layer_norm: Optional[bool] = typer.Option(None, "--layer-norm/--no-layer-norm", help="LayerNorm + tanh after "
                                                  "the first layer of the embeddings and B (paper off, cpu on).",
                                                  show_default=False),
        obs_norm: Optional[bool] = typer.Option(None, "--obs-norm/--no-obs-norm", help="Standardise observations "
                                                "with the dataset's mean and std inside F, B and the actor "
                                                "(paper off).", show_default=False),
        fourier_features: Optional[int] = typer.Option(None, "--fourier-features", help="Append K random Fourier "
                                                       "features sin/cos(2π sW) of the observation in F, B and the "
                                                       "actor (0 = off, every preset).", show_default=False),
        fourier_scale: Optional[float] = typer.Option(None, "--fourier-scale", help="Std of the frequencies W, in "
                                                      "cycles per unit of observation (default 10: maze "
                                                      "positions in metres → features down to a few cm).",
                                                      show_default=False),
        fourier_in: Optional[str] = typer.Option(None, "--fourier-in", help="Which networks get the Fourier "
                                                 "features: all (F, B and the actor; the default) or backward "
                                                 "(B alone: a sharper inferred reward, a smooth F and actor).",
                                                 show_default=False),
        ortho_coef: Optional[float] = typer.Option(None, "--ortho-coef", help="Weight of B's orthonormality "
                                                   "regulariser (default 1).", show_default=False),
        z_mix_ratio: Optional[float] = typer.Option(None, "--z-mix-ratio", help="Share of training z's taken from B "
                                                    "of batch states, the rest Gaussian (default 0.5).",
                                                    show_default=False),
        policy_noise: Optional[float] = typer.Option(None, "--policy-noise", help="σ of the policy smoothing noise "
                                                     "(paper 0.2).", show_default=False),
        noise_clip: Optional[float] = typer.Option(None, "--noise-clip", help="Clip of the smoothing noise (paper "
                                                   "0.3).", show_default=False),
        grad_clip: Optional[float] = typer.Option(None, "--grad-clip", help="Clamp each gradient element to "
                                                  "±value, 0 = off (default 1).", show_default=False),
        log_every: Optional[int] = typer.Option(None, "--log-every", help="Steps between metric rows and progress "
                                                "figures (default 1000; tiny 50).", show_default=False),
        save_every: Optional[int] = typer.Option(None, "--save-every", help="Steps between checkpoints (default "
                                                 "10,000; tiny 100).", show_default=False),
        sample_rows: Optional[int] = typer.Option(None, "--sample-rows", help="Transitions kept inside the "
                                                  "checkpoint for reward inference without the dataset (default "
                                                  "50,000; 0 = none).", show_default=False),
        seed: Optional[int] = typer.Option(None, "--seed", help="Seed of the initial weights and of batch, z and "
                                           "noise sampling (default 0).", show_default=False),
        device: Optional[Device] = typer.Option(None, "--device", help="Torch device: auto (CUDA when present), cpu "
                                                "or cuda (default auto).", show_default=False),
        precision: Optional[Precision] = typer.Option(None, "--precision", help="fp32 (exact, default); tf32: "
                                                      "fp32 matmuls on TF32 tensor cores (CUDA only); bf16: autocast "
                                                      "the network matmuls to bfloat16, weights and losses stay fp32 "
                                                      "(about 3x faster at paper size on CPUs with AMX).",
                                                      show_default=False),
        compile_: Optional[bool] = typer.Option(None, "--compile/--no-compile", help="torch.compile the loss "
                                                "(default off; measure first).", show_default=False),
        threads: Optional[int] = typer.Option(None, "--threads", help="CPU threads for torch in this process "
                                              "(default: torch's choice, usually all cores).", show_default=False),
        registry: Optional[Path] = RegistryOpt,
        as_json: bool = JsonOpt,
    ) -> None:
        """Pretrain a reward-free FB model (F, B, actor) on a dataset and save it as a resumable checkpoint."""
        from fbconstrain.fb import train as engine
        from fbconstrain.fb.spec import resolve_spec
        from fbconstrain.registry import Registry

        overrides: dict[str, Any] = {
            "steps": steps, "batch_size": batch_size, "lr": lr, "actor_lr": actor_lr, "lr_decay": lr_decay,
            "latent_dim": latent_dim,
            "gamma": gamma, "tau": tau, "ema_tau": ema_tau, "preprocessor_hidden": preprocessor_hidden,
            "embed_dim": embed_dim,
            "forward_hidden": forward_hidden, "backward_hidden": backward_hidden, "actor_hidden": actor_hidden,
            "layer_norm": layer_norm, "obs_norm": obs_norm,
            "fourier_features": fourier_features, "fourier_scale": fourier_scale,
            "fourier_in": fourier_in, "ortho_coef": ortho_coef,
            "z_mix_ratio": z_mix_ratio,
            "policy_noise": policy_noise, "noise_clip": noise_clip, "grad_clip": grad_clip, "log_every": log_every,
            "save_every": save_every,
            "sample_rows": sample_rows, "seed": seed, "device": device.value if device else None,
            "precision": precision.value if precision else None, "compile": compile_,
        }
        if threads is not None:
            if threads < 1:
                raise SpecError(f"--threads must be ≥ 1, got {threads}")
            import torch

            torch.set_num_threads(threads)
        reg = registry_from(registry)
        model_id: Optional[str] = None
        try:
            if resume is not None:
                if dataset is not None or preset is not None or spec_file is not None:
                    raise SpecError("--resume continues a run as it was; drop --dataset, --preset and --spec")
                from fbconstrain.fb.checkpoint import load_checkpoint

                ck_entry = reg.resolve(resume, "model")
                if domain is not None:
                    from fbconstrain.envs import get_domain

                    if get_domain(domain).name != ck_entry.domain:
                        from fbconstrain.errors import DomainMismatchError

                        raise DomainMismatchError(f"model {ck_entry.id} is of domain {ck_entry.domain}, not {domain}")
                ck = load_checkpoint(reg, ck_entry.id)
                engine.resume_spec(ck, overrides)  # validate before any output
                model_id = ck_entry.id
                with progress_bar(f"pretrain {ck_entry.domain} (resume {ck.step})") as progress:
                    result = engine.resume(reg, ck_entry.id, overrides=overrides, progress=progress)
            else:
                from fbconstrain.envs import get_domain

                if domain is None and dataset is None:
                    raise SpecError("say what to train on: --domain NAME (newest dataset) or --dataset ID")
                if domain is None:
                    domain = reg.resolve(str(dataset), "dataset").domain
                dom = get_domain(domain)
                spec = resolve_spec(dom.name, preset=preset.value if preset else None, spec_file=spec_file,
                                    overrides=overrides)
                entry = engine.find_dataset(reg, dom.name, dataset)
                engine.resolve_device(spec.device)
                model_id = Registry.new_id("model", dom.name)
                with progress_bar(f"pretrain {dom.short} ({spec.preset})") as progress:
                    result = engine.pretrain(reg, dom.name, spec, dataset=entry.id, model_id=model_id,
                                             progress=progress)
        except KeyboardInterrupt:
            hint = f"; resume with: fbc pretrain --resume {model_id}" if model_id and _exists(reg, model_id) else ""
            fail(f"interrupted{hint}", 130)
            return
        if as_json:
            emit_json(result.summary())
            return
        s = result.summary()
        out_console.print(
            f"model [bold]{result.id}[/]  ({result.domain}, preset {result.spec.preset}, {result.steps} steps on "
            f"{result.dataset}, {result.seconds:.1f} s, {s['updates_per_s']:.1f} updates/s on {result.device})",
            highlight=False,
        )
        if result.final_metrics:
            m = result.final_metrics
            keys = ("fb_loss", "fb_offdiag", "fb_diag", "ortho_loss", "actor_loss", "q_mean")
            out_console.print("final metrics: " + "  ".join(f"{k} {_fmt(m[k])}" for k in keys if k in m),
                              highlight=False)
        err_console.print(f"metrics: {reg.folder('model') / (str(result.id) + '.metrics.csv')}", highlight=False)


def _exists(reg: Any, model_id: str) -> bool:
    try:
        reg.resolve(model_id, "model")
        return True
    except Exception:  # noqa: BLE001 - only deciding whether to print a hint
        return False
