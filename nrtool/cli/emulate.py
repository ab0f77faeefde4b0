"""``nrtool emulate``: frames (video, image folder, HDF5 with frames) → emulated events (HDF5)."""

from __future__ import annotations

from contextlib import ExitStack
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from nrtool.cli._choices import (
    EMULATION_METHODS,
    ReaderFormatOpt,
    ResizeMode,
    emulator_registry,
    registry_choice,
)
from nrtool.cli._options import (
    MAX_ERODE,
    MAX_FPS,
    MIN_FPS,
    Compression,
    CompressionOpt,
    ForceOpt,
    JsonOpt,
    QuietOpt,
    SeedOpt,
    StartOpt,
    StopOpt,
    check_window,
    console,
    echo_json,
    float_range,
    int_range,
    progress,
    set_option,
    size_check,
)
from nrtool.cli._paths import Out, check_paths
from nrtool.core.geometry import parse_size

if TYPE_CHECKING:
    from rich.progress import Progress, TaskID

    from nrtool.emulate.job import EmulationSummary

__all__ = ["register", "summary_json"]

_METHODS = ", ".join(EMULATION_METHODS)

EmulateSetOpt = Annotated[
    list[str] | None, set_option("theta=30", "a parameter of the method's config (as --theta)")
]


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
            help=f"Emulation method ({_METHODS} or a plugin's name; case-insensitive). "
            "Default: the --config file's method, else m1.",
            show_default=False,
            callback=registry_choice("--method", emulator_registry),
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
        ResizeMode,
        typer.Option(
            "--resize",
            help="Resize rule: max (OR-pooling), nearest or linear_label.",
            case_sensitive=False,
        ),
    ] = ResizeMode.max,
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
    fmt: ReaderFormatOpt = None,
    seed: SeedOpt = 0,
    set_: EmulateSetOpt = None,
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
    quiet: QuietOpt = False,
    as_json: JsonOpt = False,
) -> None:
    """Emulate event-camera output from frames and write nrtool HDF5 events.

    M0-M5 give one event per event-image pixel, stamped with the current frame's time; dvs
    interpolates timestamps between frames. Every parameter is stored in the file's attributes.
    With --config, the method and parameters come from a recipe file; the command line wins.
    Outputs never replace the input or each other; an existing output (or event images in the
    --images folder) is replaced only with --force, once the new one is complete. --start and
    --stop count seconds from the recording's first timestamp.
    """
    from nrtool.emulate.job import emulate_file, load_emulate_recipe, resolve_recipe

    check_window(start, stop)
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
            resize_mode=resize.value,
            start_s=start,
            stop_s=stop,
            fps=fps,
            format=fmt,
            seed=seed,
            preview=preview,
            images_dir=images,
            on_start=begin,
            on_progress=advance,
            compression=compression.value,
            overwrite=force,
        )
    if as_json:
        echo_json(summary_json(summary))
        return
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


def summary_json(s: EmulationSummary) -> dict[str, Any]:
    """``emulate --json``: the summary as JSON values (paths as strings, sizes as [w, h])."""
    return {
        "output": str(s.output),
        "method": s.method,
        "n_frames": s.n_frames,
        "n_images": s.n_images,
        "n_events": s.n_events,
        "n_on": s.n_on,
        "n_off": s.n_off,
        "duration_s": s.duration_s,
        "events_per_s": s.events_per_s,
        "wall_s": s.wall_s,
        "input_size": [s.input_size.width, s.input_size.height],
        "output_size": [s.output_size.width, s.output_size.height],
        "preview": None if s.preview is None else str(s.preview),
        "images_dir": None if s.images_dir is None else str(s.images_dir),
    }


def register(app: typer.Typer) -> None:
    """Add ``nrtool emulate``."""
    app.command("emulate", no_args_is_help=True)(emulate_cmd)
