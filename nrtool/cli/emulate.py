"""``nrtool emulate``: frames (video, image folder, HDF5 with frames) → emulated events (HDF5)."""

from __future__ import annotations

from contextlib import ExitStack
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from nrtool.cli._options import (
    MAX_ERODE,
    MAX_FPS,
    MIN_FPS,
    Compression,
    CompressionOpt,
    ForceOpt,
    SeedOpt,
    SetOpt,
    StartOpt,
    StopOpt,
    console,
    float_range,
    int_range,
    progress,
    size_check,
)

if TYPE_CHECKING:
    from rich.progress import Progress, TaskID

__all__ = ["register"]

_METHODS = "m0, m1, m2, m3, m4, m5, dvs"


def emulate_cmd(
    input_path: Annotated[
        Path,
        typer.Argument(
            metavar="INPUT",
            help="Video file, image folder (optional timestamps.txt/images.txt) or nrtool HDF5 "
            "with frames.",
            show_default=False,
        ),
    ],
    output: Annotated[
        Path, typer.Option("-o", "--output", help="Output HDF5 events file.", show_default=False)
    ],
    method: Annotated[
        str | None,
        typer.Option(
            "--method",
            "-m",
            help=f"Emulation method ({_METHODS}; case-insensitive). Default: the --config "
            "file's method, else m1.",
            show_default=False,
        ),
    ] = None,
    config: Annotated[
        Path | None,
        typer.Option(
            "--config",
            "-c",
            help='Recipe TOML with method = "M1" and a [params] table (e.g. '
            "recipes/emulate_m1_sim.toml); --method, --theta and --set override it.",
            show_default=False,
        ),
    ] = None,
    theta: Annotated[
        float | None,
        typer.Option(
            "--theta",
            help="Threshold θ; default per method: M0-M2 28, M3 0.20, M4 0.25, M5 12 (>= 4), "
            "dvs 0.2 (ln units).",
            show_default=False,
            callback=float_range("--theta"),
        ),
    ] = None,
    erosion: Annotated[
        int,
        typer.Option(
            "--erosion",
            help="Binary-erosion structure size s_BE at the input resolution; 0 or 1 = off. "
            "Default 0: the raw emulator output (the SNN node applies its own s_BE = 2, stage E'). "
            f"At most {MAX_ERODE}.",
            callback=int_range("--erosion", 0, MAX_ERODE),
        ),
    ] = 0,
    size: Annotated[
        str | None,
        typer.Option(
            "--size",
            help="Output sensor WIDTHxHEIGHT (e.g. 160x120), OR-pooled before events are made; "
            "default: the input resolution. Each side at most 8192.",
            show_default=False,
            callback=size_check(),
        ),
    ] = None,
    resize: Annotated[
        str, typer.Option("--resize", help="Resize rule: max (OR-pooling), nearest, linear_label.")
    ] = "max",
    start: StartOpt = None,
    stop: StopOpt = None,
    fps: Annotated[
        float | None,
        typer.Option(
            "--fps",
            help="Frame rate for index-based timestamps: overrides a video's container times; "
            f"image folders without a timestamps file default to 30. Range [{MIN_FPS:g}, "
            f"{MAX_FPS:g}].",
            show_default=False,
            callback=float_range("--fps", MIN_FPS, MAX_FPS, unit="frames/s"),
        ),
    ] = None,
    seed: SeedOpt = 0,
    set_: SetOpt = None,
    preview: Annotated[
        Path | None,
        typer.Option(
            "--preview", help="Also write a preview video (ON red, OFF blue).", show_default=False
        ),
    ] = None,
    images: Annotated[
        Path | None,
        typer.Option(
            "--images",
            help="Also write PNG event images (255 ON, 0 OFF, 128 none) and their "
            "timestamps.txt into this folder.",
            show_default=False,
        ),
    ] = None,
    compression: CompressionOpt = Compression.blosc_lz4,
    force: ForceOpt = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")] = False,
) -> None:
    """Emulate event-camera output from frames and write nrtool HDF5 events.

    M0-M5 give one event per event-image pixel, stamped with the current frame's time; dvs
    interpolates timestamps between frames. Every parameter is stored in the file's attributes.
    With --config, the method and parameters come from a recipe file; the command line wins.
    Outputs never replace the input or each other; an existing output (or event images in the
    --images folder) is replaced only with --force, once the new one is complete.
    """
    from nrtool.cli._paths import Out, check_paths
    from nrtool.core.geometry import parse_size
    from nrtool.emulate.job import emulate_file, load_emulate_recipe, resolve_recipe
    from nrtool.errors import ConfigError

    check_paths(
        {"INPUT": input_path, "--config": config},
        [
            Out("-o", output),
            Out("--preview", preview),
            Out("--images", images, folder=True, names=("event_*.png", "timestamps.txt")),
        ],
        force=force,
    )
    recipe = load_emulate_recipe(config) if config is not None else None
    method, params = resolve_recipe(recipe, method)

    out_size = parse_size(size) if size is not None else None  # checked by size_check
    if resize not in ("max", "nearest", "linear_label"):
        msg = f"--resize: expected max, nearest or linear_label, got {resize!r}"
        raise ConfigError(msg)
    overrides = ([f"theta={theta!r}"] if theta is not None else []) + list(set_ or [])
    with ExitStack() as stack:
        bar_task: list[tuple[Progress, TaskID]] = []

        def begin(n: int | None) -> None:
            # Opened only once the method, options and input are valid: errors stay one line.
            bar = stack.enter_context(progress(disable=quiet))
            bar_task.append((bar, bar.add_task(f"emulate {method.lower()}", total=n)))

        def advance(n: int) -> None:
            if bar_task:
                bar_task[0][0].advance(bar_task[0][1], n)

        summary = emulate_file(
            input_path,
            output,
            method=method,
            params=params,
            overrides=overrides,
            erosion=erosion,
            size=out_size,
            resize_mode=resize,  # type: ignore[arg-type]
            start_s=start,
            stop_s=stop,
            fps=fps,
            seed=seed,
            preview=preview,
            images_dir=images,
            on_start=begin,
            on_progress=advance,
            compression=compression.value,
            overwrite=force,
        )
    s = summary
    con = console()
    con.print(
        f"[bold]{s.method}[/bold]: {s.n_frames} frames {s.input_size} -> {s.n_images} event "
        f"images {s.output_size} in {s.wall_s:.2f} s ({s.n_frames / max(s.wall_s, 1e-9):.0f} "
        "frames/s)",
        highlight=False,
        soft_wrap=True,
    )
    con.print(
        f"events: {s.n_events} (ON {s.n_on} / OFF {s.n_off}), {s.events_per_s:.0f} events/s "
        f"over {s.duration_s:.3f} s of recording",
        highlight=False,
        soft_wrap=True,
    )
    con.print(f"output: {s.output}", highlight=False, soft_wrap=True)
    if s.preview is not None:
        con.print(f"preview: {s.preview}", highlight=False, soft_wrap=True)
    if s.images_dir is not None:
        con.print(f"images: {s.images_dir}", highlight=False, soft_wrap=True)


def register(app: typer.Typer) -> None:
    """Add ``nrtool emulate``."""
    app.command("emulate", no_args_is_help=True)(emulate_cmd)
