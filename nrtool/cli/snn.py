"""``nrtool snn EVENTS -o OUT.h5``: events → event images → C-SNN → decoder → φ per step.

The work is done by :mod:`nrtool.experiments.offline_snn` (shared with recipes of kind ``snn``);
this module parses the options, writes the HDF5 output (layout in :mod:`nrtool.snn.output`) and
the figures.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from nrtool.cli._choices import (
    DECODER_NAMES,
    SNN_BACKENDS,
    ReaderFormatOpt,
    decoder_registry,
    registry_choice,
    snn_backend_registry,
)
from nrtool.cli._options import (
    SEED_MAX,
    CliUsageError,
    Compression,
    ForceOpt,
    JsonOpt,
    QuietOpt,
    SeedOpt,
    console,
    echo_json,
    int_range,
    set_option,
)
from nrtool.cli._options import progress as progress_bar
from nrtool.cli._paths import Out, check_paths
from nrtool.errors import ConfigError, ReaderError

__all__ = ["PLOTS", "register", "run_snn"]

#: the figures ``--plot`` writes
PLOTS = ("raster.png", "potential_field.png", "compute_time.png", "phi.png")

SnnSetOpt = Annotated[
    list[str] | None,
    set_option("decode.t_act=0.4", "a parameter of the network (snn.*) or decoder (decode.*)"),
]


def _window_check(value: str | None) -> str | None:
    """Typer callback: ``--window`` is a positive duration with a unit."""
    if value is None:
        return None
    # offline_snn loads numpy: imported only when --window is given (cold start)
    from nrtool.experiments.offline_snn import parse_duration_us

    try:
        parse_duration_us(value, "--window")
    except ConfigError as err:
        raise CliUsageError(str(err)) from None
    return value


def _device_check(value: str | None) -> str | None:
    """Typer callback: ``--device`` is cpu, cuda or cuda:N."""
    import re

    if value is not None and re.fullmatch(r"cpu|cuda(:\d+)?", value.strip().lower()) is None:
        msg = f"--device {value}: expected cpu, cuda or cuda:N"
        raise CliUsageError(msg)
    return value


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
    format: str | None = None,
) -> dict[str, Any]:
    """Run the whole ``nrtool snn`` command; return a summary dict.

    Raises:
        NrtoolError: bad input, options or config.
    """
    import numpy as np

    from nrtool.experiments.offline_snn import load_snn_input, run_offline_snn, snn_run_config
    from nrtool.snn.output import write_snn_h5

    cfg: Any = snn_run_config({}, overrides or [])
    data = load_snn_input(path, frames=True if frames else None, window=window, format=format)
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
    from nrtool.reporting import snn_plots as plots

    plots.save(fig, path)


def _plots(out: Path, res: Any, t_act_ms: float) -> None:
    from nrtool.reporting import snn_plots as plots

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
            typer.Option(
                "--window",
                help="Fixed windows, e.g. 33ms, 0.033s, 33000us (not with --frames).",
                callback=_window_check,
            ),
        ] = None,
        decoder: Annotated[
            str,
            typer.Option(
                "--decoder",
                help=f"Decoder: {', '.join(DECODER_NAMES)}.",
                callback=registry_choice("--decoder", decoder_registry),
            ),
        ] = "fst",
        backend: Annotated[
            str | None,
            typer.Option(
                "--backend",
                help=f"SNN backend: auto (numba on the CPU, torch on CUDA), "
                f"{', '.join(SNN_BACKENDS)}. Default: auto.",
                show_default=False,
                callback=registry_choice("--backend", snn_backend_registry, extra=("auto",)),
            ),
        ] = None,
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
            str | None,
            typer.Option(
                "--device", help="cpu, cuda or cuda:N (cuda uses torch).", callback=_device_check
            ),
        ] = None,
        set_: SnnSetOpt = None,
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
        fmt: ReaderFormatOpt = None,
        force: ForceOpt = False,
        quiet: QuietOpt = False,
        as_json: JsonOpt = False,
    ) -> None:
        """Run the spiking network and the avoidance decoder over an event recording.

        The output never replaces the input; an existing output (or figures in the --plot
        folder) is replaced only with --force, once the new one is complete.
        """
        if frames and window is not None:
            msg = "--frames and --window exclude each other"
            raise CliUsageError(msg)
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
        if backend is not None:
            ov.append(f'snn.backend="{backend.strip().lower()}"')
        ov.extend(set_ or [])
        summary = run_snn(
            events, output, frames=frames, window=window, seed=seed, overrides=ov, plot_dir=plot,
            progress=not quiet, compression=compression.value, format=fmt,
        )  # fmt: skip
        if as_json:
            echo_json(summary)
            return
        console().print(
            f"{summary['presentations']} presentations → {summary['output']} "
            f"(backend {summary['backend']}, median {summary['median_compute_ms']:.3g} ms per "
            f"presentation, {summary['mean_obstacle_points']:.1f} obstacle points on average)"
        )
