"""``nrtool snn EVENTS -o OUT.h5``: events → event images → C-SNN → decoder → φ per step.

Wiring (io → transforms → snn → decode): any recording :func:`nrtool.io.open_recording` reads is
binned into event images, either one per emulated frame (``--frames``: the events of one frame
share its timestamp, as ``nrtool emulate`` writes them) or per fixed window (``--window 33ms``).
Each image is eroded, resized and presented to the network (state carried over, spec §6.4),
decoded (``--decoder``) and turned into φ by the potential field. The output layout is documented
in :mod:`nrtool.snn.output`.
"""

from __future__ import annotations

import re
import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from nrtool.cli._options import SeedOpt, SetOpt, console
from nrtool.core.config import StageConfig
from nrtool.errors import ConfigError, ReaderError

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray

    from nrtool.core.events import EventArray

__all__ = ["bin_events", "parse_duration_us", "register", "run_snn"]

_DUR_RE = re.compile(r"^\s*([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)\s*(us|µs|ms|s)\s*$")
_UNIT_US = {"us": 1.0, "µs": 1.0, "ms": 1e3, "s": 1e6}
_MAX_FRAMES = 100_000


def parse_duration_us(text: str) -> int:
    """Parse ``"33ms"``, ``"0.033s"``, ``"33000us"`` into integer µs.

    Raises:
        ConfigError: not a positive duration with a unit.
    """
    m = _DUR_RE.match(text)
    if not m:
        msg = f"--window {text!r}: expected a duration with a unit, e.g. 33ms, 0.033s, 33000us"
        raise ConfigError(msg)
    us = round(float(m.group(1)) * _UNIT_US[m.group(2)])
    if us <= 0:
        msg = f"--window {text!r}: the window must be at least 1 µs"
        raise ConfigError(msg)
    return int(us)


def _config_model() -> type[StageConfig]:
    from nrtool.decode.config import DecodeConfig
    from nrtool.snn.config import SnnConfig

    class SnnRunConfig(StageConfig):
        """Root config of ``nrtool snn``: ``snn.*`` and ``decode.*`` keys."""

        snn: SnnConfig = SnnConfig()
        decode: DecodeConfig = DecodeConfig()

    return SnnRunConfig


def bin_events(
    events: EventArray,
    *,
    window_us: int | None,
    frame_times_us: NDArray[np.int64] | None = None,
) -> tuple[NDArray[np.int8], NDArray[np.int64], NDArray[np.int64]]:
    """Bin events into event images.

    Args:
        events: the whole event stream.
        window_us: fixed window length, or None for frame mode.
        frame_times_us: frame mode: the presentation timestamps (default: the distinct event
            timestamps); image k holds the events with ``t_{k−1} < t ≤ t_k``.

    Returns:
        ``(images int8 (n, H, W), t_us int64 (n,), n_events int64 (n,))``; in window mode image
        k covers ``[t0 + k·w, t0 + (k+1)·w)`` and is stamped with its end.
    """
    import numpy as np

    from nrtool.transforms.event_image import event_images_from_events

    h, w = events.sensor.shape
    if len(events) == 0 and frame_times_us is None:
        return np.zeros((0, h, w), np.int8), np.zeros(0, np.int64), np.zeros(0, np.int64)
    if window_us is not None:
        t0 = int(events.t[0])
        n = max(1, -(-(int(events.t[-1]) - t0 + 1) // window_us))
        edges = t0 + np.arange(n + 1, dtype=np.int64) * window_us
        stack = event_images_from_events(events, edges)
        counts = np.diff(np.searchsorted(events.t, edges, side="left"))
        return np.asarray(stack.images), np.asarray(stack.t), counts.astype(np.int64)
    ts = np.unique(events.t) if frame_times_us is None else np.unique(frame_times_us)
    # Window k = (t_{k-1}, t_k]: as half-open [t_{k-1}+1, t_k+1).
    edges = np.concatenate([[ts[0] - 1 if len(ts) else 0], ts]).astype(np.int64) + 1
    if len(ts) == 0:
        return np.zeros((0, h, w), np.int8), np.zeros(0, np.int64), np.zeros(0, np.int64)
    stack = event_images_from_events(events, edges)
    counts = np.diff(np.searchsorted(events.t, edges, side="left"))
    return np.asarray(stack.images), ts.astype(np.int64), counts.astype(np.int64)


def _read_input(
    path: Path, frames: bool, window: str | None
) -> tuple[EventArray, int | None, Any, dict[str, Any]]:
    from nrtool.io import open_recording

    with open_recording(path) as rec:
        if not rec.streams_of("events"):
            msg = f"{path}: the recording has no event stream"
            raise ReaderError(msg)
        events = rec.read_events()
        meta = dict(rec.metadata)
        frame_t = None
        if rec.streams_of("frames"):
            import numpy as np

            parts = [fs.t for fs in rec.frames()]
            frame_t = np.concatenate(parts) if parts else None
    emulated = "method" in meta
    if window is not None and frames:
        msg = "--frames and --window exclude each other"
        raise ConfigError(msg)
    window_us = parse_duration_us(window) if window is not None else None
    if window_us is None and not frames and not emulated:
        window_us = parse_duration_us("33ms")
    frame_times = None
    if window_us is None:
        import numpy as np

        if frame_t is not None and len(frame_t):
            # One presentation per frame: image k holds the events of (t_{k-1}, t_k]. Frame 0
            # is dropped when nothing precedes it (emulated data: it has no predecessor).
            ft = np.unique(frame_t)
            if len(ft) > 1 and not (len(events) and int(events.t[0]) <= int(ft[0])):
                ft = ft[1:]
            frame_times = ft
        elif len(events) and len(np.unique(events.t)) > _MAX_FRAMES:
            msg = (
                f"{path}: --frames would give more than {_MAX_FRAMES} images (the events do not "
                "share frame timestamps); use --window instead"
            )
            raise ConfigError(msg)
    return events, window_us, frame_times, meta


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
) -> dict[str, Any]:
    """Run the whole ``nrtool snn`` command; return a summary dict.

    Raises:
        NrtoolError: bad input, options or config.
    """
    import numpy as np

    from nrtool.cli._options import progress as progress_bar
    from nrtool.core.config import build_config
    from nrtool.core.seeding import stage_rng
    from nrtool.decode import DECODERS, AvoidanceDecoder
    from nrtool.snn.output import write_snn_h5
    from nrtool.snn.runner import SnnRunner, preprocess

    model = _config_model()
    cfg: Any = build_config(model, {}, overrides or [])
    scfg, dcfg = cfg.snn, cfg.decode
    decoder = DECODERS.get(dcfg.decoder)
    events, window_us, frame_times, _meta = _read_input(path, frames, window)
    images, t_us, n_ev = bin_events(events, window_us=window_us, frame_times_us=frame_times)
    if len(images) == 0:
        msg = f"{path}: no events to present"
        raise ReaderError(msg)
    runner = SnnRunner(scfg)
    rng = stage_rng(seed, "snn", "poisson")
    dec_rng = stage_rng(seed, "decode", dcfg.decoder)
    pf = AvoidanceDecoder(dcfg.pf)
    rows: dict[str, list[Any]] = {
        k: []
        for k in (
            "t_us", "activation", "fst_ms", "obstacle_mask", "output_spikes", "phi_img_raw",
            "phi_img_clipped", "phi_img", "phi_ee", "n_input_events", "n_active_pixels",
            "layer_counts", "synops", "compute_ms",
        )
    }  # fmt: skip
    records = []
    fields = []
    t_start = time.perf_counter()
    with progress_bar(transient=True, disable=not progress) as bar:
        task = bar.add_task("snn", total=len(images))
        for k in range(len(images)):
            img = preprocess(images[k], scfg)
            rec = runner.step(img, rng, t_us=int(t_us[k]), n_events=int(n_ev[k]), preprocessed=True)
            om = decoder(rec, dcfg, dec_rng)
            stp = pf.update(om.mask, om.weight)
            rows["t_us"].append(rec.t_us)
            rows["activation"].append(om.activation)
            rows["fst_ms"].append(om.fst_ms)
            rows["obstacle_mask"].append(om.mask)
            rows["output_spikes"].append(rec.output)
            rows["phi_img_raw"].append(stp.phi_img_raw)
            rows["phi_img_clipped"].append(stp.phi_img_clipped)
            rows["phi_img"].append(stp.phi_img_avg)
            rows["phi_ee"].append(stp.phi_ee)
            rows["n_input_events"].append(rec.n_input_events)
            rows["n_active_pixels"].append(int(np.count_nonzero(img)))
            rows["layer_counts"].append(rec.layer_counts)
            rows["synops"].append(rec.synops)
            rows["compute_ms"].append(rec.compute_s * 1e3)
            records.append(rec)
            fields.append(stp.field)
            bar.advance(task)
    wall = time.perf_counter() - t_start
    steps = {k: np.stack([np.asarray(x) for x in v]) for k, v in rows.items()}
    attrs = {
        "source": str(path),
        "backend": runner.backend.name,
        "device": scfg.device,
        "seed": int(seed),
        "weight_seed": int(scfg.weight_seed),
        "decoder": dcfg.decoder,
        "mode": "window" if window_us is not None else "frames",
        "window_us": int(window_us or 0),
        "layer_names": list(runner.spec.layer_names),
        "config_json": cfg.model_dump(mode="json"),
    }
    write_snn_h5(output, steps, attrs)
    if plot_dir is not None:
        _plots(plot_dir, steps, records, fields, dcfg.t_act * scfg.t_sim_ms)
    return {
        "output": str(output),
        "presentations": len(images),
        "backend": runner.backend.name,
        "mean_obstacle_points": float(steps["obstacle_mask"].sum(axis=(1, 2)).mean()),
        "median_compute_ms": float(np.median(steps["compute_ms"])),
        "wall_s": wall,
    }


def _plots(
    out: Path, steps: dict[str, Any], records: list[Any], fields: list[Any], t_act_ms: float
) -> None:
    import numpy as np

    from nrtool.decode import plots

    out.mkdir(parents=True, exist_ok=True)
    masks = steps["obstacle_mask"]
    # The presentation with the most obstacle points (first on ties) is the most telling one.
    k = int(np.argmax(masks.sum(axis=(1, 2))))
    rec = records[k]
    plots.save(
        plots.raster_figure(rec.output, rec.dt_ms, t_act_ms, f"output spikes, step {k}"),
        out / "raster.png",
    )
    f = fields[k]
    plots.save(
        plots.potential_field_figure(
            steps["activation"][k], masks[k], f.grad_r, f.grad_c, f.phi_img,
            f"potential field, step {k}: φ̃ = ({f.phi_img[0]:.3g}, {f.phi_img[1]:.3g})",
        ),
        out / "potential_field.png",
    )  # fmt: skip
    plots.save(
        plots.compute_time_figure(steps["n_active_pixels"], steps["compute_ms"]),
        out / "compute_time.png",
    )
    t = (steps["t_us"] - steps["t_us"][0]) / 1e6
    plots.save(plots.phi_figure(t, steps["phi_img"]), out / "phi.png")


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
            int | None, typer.Option("--weights-seed", help="Weight seed (default 1).")
        ] = None,
        device: Annotated[
            str | None, typer.Option("--device", help="cpu or cuda (cuda uses torch).")
        ] = None,
        set_: SetOpt = None,
        plot: Annotated[
            Path | None, typer.Option("--plot", help="Write figures into this folder.")
        ] = None,
    ) -> None:
        """Run the spiking network and the avoidance decoder over an event recording."""
        ov = [f'decode.decoder="{decoder}"']
        if weights_seed is not None:
            ov.append(f"snn.weight_seed={weights_seed}")
        if device is not None:
            ov.append(f'snn.device="{device}"')
        ov.extend(set_ or [])
        summary = run_snn(
            events, output, frames=frames, window=window, seed=seed, overrides=ov, plot_dir=plot
        )
        console().print(
            f"{summary['presentations']} presentations → {summary['output']} "
            f"(backend {summary['backend']}, median {summary['median_compute_ms']:.3g} ms per "
            f"presentation, {summary['mean_obstacle_points']:.1f} obstacle points on average)"
        )
