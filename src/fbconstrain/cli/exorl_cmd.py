"""``fbc import-exorl``: turn an ExORL ``buffer/`` folder of .npz episodes into a registry dataset."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from fbconstrain.envs.tasks import default_limits_text
from fbconstrain.cli.common import JsonOpt, RegistryOpt, handle_errors, registry_from


def register(app: typer.Typer) -> None:
    @app.command("import-exorl")
    @handle_errors
    def import_exorl_cmd(
        path: Path = typer.Argument(..., help="ExORL buffer/ folder of <timestamp>_<index>_<length>.npz episodes "
                                    "(or the folder that contains buffer/, e.g. datasets/walker/rnd).",
                                    show_default=False),
        domain: str = typer.Option(..., "--domain", help="Domain the episodes belong to: walker, quadruped or maze "
                                   "(= point_mass_maze); their dimensions are checked against it.",
                                   show_default=False),
        speed_limit: Optional[float] = typer.Option(None, "--speed-limit", help="Speed limit v_max in m/s for the "
                                                    "cost summary, stored with the dataset (default: the domain's: "
                                                    f"{default_limits_text()}).", show_default=False),
        max_episodes: Optional[int] = typer.Option(None, "--max-episodes", min=1, help="Import only the first N "
                                                   "episodes in ExORL order (default: all).", show_default=False),
        registry: Optional[Path] = RegistryOpt,
        as_json: bool = JsonOpt,
    ) -> None:
        """Import ExORL episodes as one dataset; a bad file stops the import and nothing is written."""
        from fbconstrain.cli.collect_cmd import show_dataset
        from fbconstrain.cli.common import progress_bar
        from fbconstrain.data.exorl import import_exorl
        from fbconstrain.envs.cost import check_speed_limit

        check_speed_limit(speed_limit, "--speed-limit")
        reg = registry_from(registry)
        with progress_bar("import-exorl") as progress:
            result = import_exorl(path, domain, reg, speed_limit=speed_limit, max_episodes=max_episodes,
                                  progress=progress)
        meta = result.meta
        show_dataset(result, as_json, ("domain", "source_path", "files", "episodes", "transitions", "speed_limit",
                                       "wall_seconds"),
                     f"{meta['domain']}, {meta['files']} ExORL files from {meta['source_path']}, "
                     f"{meta['wall_seconds']:.1f} s")
