"""``nrtool snn EVENTS -o OUT.h5``: events → event images → C-SNN → decoder → φ per step.

The work is done by :mod:`nrtool.experiments.offline_snn` (shared with recipes of kind ``snn``);
this module parses the options, writes the HDF5 output (layout in :mod:`nrtool.snn.output`) and
the figures.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from nrtool.cli._options import (
    SEED_MAX,
    Compression,
    ForceOpt,
    SeedOpt,
    SetOpt,
    console,
    int_range,
)
from nrtool.errors import ReaderError

__all__ = ["PLOTS", "register", "run_snn"]

#: the figures ``--plot`` writes
PLOTS = ("raster.png", "potential_field.png", "compute_time.png", "phi.png")


def run_snn(
    path: Path,
    output: Path,
    *,
    frames: bool = False,
    window: str | None = None,
    seed: int = 0,
    overrides: list[str] | None = None,
    plot_dir: Path | None = None,
    progress: bool = True,
    compression: str = "gzip",
) -> dict[str, Any]:
    """Run the whole ``nrtool snn`` command; return a summary dict.

    Raises:
        NrtoolError: bad input, options or config.
    """
    import numpy as np

    from nrtool.cli._options import progress as progress_bar
    from nrtool.experiments.offline_snn import load_snn_input, run_offline_snn, snn_run_config
    from nrtool.snn.output import write_snn_h5

    cfg: Any = snn_run_config({}, overrides or [])
    data = load_snn_input(path, frames=True if frames else None, window=window)
    if len(data.images) == 0:
        msg = f"{path}: no events to present"
        raise ReaderError(msg)
    with progress_bar(transient=True, disable=not progress) as bar:
        task = bar.add_task("snn", total=len(data.images))
        res = run_offline_snn(data, cfg, seed, on_step=lambda: bar.advance(task))
    steps = {k: v for k, v in res.steps.items() if k not in ("snn_ms", "decode_ms")}
    attrs = {
        "source": str(path),
        "backend": res.backend,
        "device": cfg.snn.device,
        "seed": int(seed),
        "weight_seed": int(cfg.snn.weight_seed),
        "decoder": cfg.decode.decoder,
        "mode": data.mode,
        "window_us": int(data.window_us or 0),
        "layer_names": list(res.layer_names),
        "config_json": cfg.model_dump(mode="json"),
    }
    write_snn_h5(output, steps, attrs, compression=compression)
    if plot_dir is not None:
        _plots(plot_dir, res, cfg.decode.t_act * cfg.snn.t_sim_ms)
    return {
        "output": str(output),
        "presentations": len(res),
        "backend": res.backend,
        "mean_obstacle_points": float(steps["obstacle_mask"].sum(axis=(1, 2)).mean()),
        "median_compute_ms": float(np.median(steps["compute_ms"])),
        "wall_s": res.wall_s,
    }


def _save(fig: Any, path: Path) -> None:
    """Save a figure (``plots.save`` writes a temporary name: a failure keeps the old one)."""
    from nrtool.decode import plots

    plots.save(fig, path)


def _plots(out: Path, res: Any, t_act_ms: float) -> None:
    from nrtool.decode import plots

    out.mkdir(parents=True, exist_ok=True)
    steps = res.steps
    # The presentation with the most obstacle points (first on ties) is the most telling one.
    k, rec, f = res.best, res.best_record, res.best_field
    _save(
        plots.raster_figure(rec.output, rec.dt_ms, t_act_ms, f"output spikes, step {k}"),
        out / "raster.png",
    )
    _save(
        plots.potential_field_figure(
            steps["activation"][k], steps["obstacle_mask"][k], f.grad_r, f.grad_c, f.phi_img,
            f"potential field, step {k}: φ̃ = ({f.phi_img[0]:.3g}, {f.phi_img[1]:.3g})",
        ),
        out / "potential_field.png",
    )  # fmt: skip
    _save(
        plots.compute_time_figure(steps["n_active_pixels"], steps["compute_ms"]),
        out / "compute_time.png",
    )
    t = (steps["t_us"] - steps["t_us"][0]) / 1e6
    _save(plots.phi_figure(t, steps["phi_img"]), out / "phi.png")


def register(app: typer.Typer) -> None:
    """Add the ``snn`` command."""

    @app.command("snn")
    def snn(
        events: Annotated[Path, typer.Argument(help="Event recording (any format nrtool reads).")],
        output: Annotated[Path, typer.Option("-o", "--output", help="Output HDF5 file.")],
        frames: Annotated[
            bool,
            typer.Option(
                "--frames",
                help="One image per frame: emulated frame timestamps or the frame stream.",
            ),
        ] = False,
        window: Annotated[
            str | None,
            typer.Option("--window", help="Fixed windows, e.g. 33ms, 0.033s, 33000us."),
        ] = None,
        decoder: Annotated[
            str, typer.Option("--decoder", help="fst, spike-count, raw-events, random-events.")
        ] = "fst",
        seed: SeedOpt = 0,
        weights_seed: Annotated[
            int | None,
            typer.Option(
                "--weights-seed",
                help="Weight seed in [0, 2**63-1] (default 1).",
                callback=int_range("--weights-seed", 0, SEED_MAX),
            ),
        ] = None,
        device: Annotated[
            str | None, typer.Option("--device", help="cpu or cuda (cuda uses torch).")
        ] = None,
        set_: SetOpt = None,
        plot: Annotated[
            Path | None,
            typer.Option("--plot", help=f"Write figures ({', '.join(PLOTS)}) into this folder."),
        ] = None,
        compression: Annotated[
            Compression,
            typer.Option(
                "--compression",
                help="HDF5 compression of the large datasets: gzip (any HDF5 reader), "
                "blosc-lz4 (needs hdf5plugin to read) or none.",
                case_sensitive=False,
            ),
        ] = Compression.gzip,
        force: ForceOpt = False,
    ) -> None:
        """Run the spiking network and the avoidance decoder over an event recording.

        The output never replaces the input; an existing output (or figures in the --plot
        folder) is replaced only with --force, once the new one is complete.
        """
        from nrtool.cli._paths import Out, check_paths

        check_paths(
            {"EVENTS": events},
            [Out("-o", output), Out("--plot", plot, folder=True, names=PLOTS)],
            force=force,
        )
        ov = [f'decode.decoder="{decoder}"']
        if weights_seed is not None:
            ov.append(f"snn.weight_seed={weights_seed}")
        if device is not None:
            ov.append(f'snn.device="{device}"')
        ov.extend(set_ or [])
        summary = run_snn(
            events, output, frames=frames, window=window, seed=seed, overrides=ov, plot_dir=plot,
            compression=compression.value,
        )  # fmt: skip
        console().print(
            f"{summary['presentations']} presentations → {summary['output']} "
            f"(backend {summary['backend']}, median {summary['median_compute_ms']:.3g} ms per "
            f"presentation, {summary['mean_obstacle_points']:.1f} obstacle points on average)"
        )
