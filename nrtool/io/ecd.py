"""Event Camera Dataset (ECD) text layout: ``events.txt``, ``images.txt``, ``images/``, calib.

``formats.md`` §10: ``events.txt`` lines ``t x y p`` (t in seconds with ns digits, p 1 = ON);
``images.txt`` lines ``t path`` (8-bit grayscale PNGs, DAVIS240C 180×240); ``calib.txt`` one
line ``fx fy cx cy k1 k2 p1 p2 k3``; ``groundtruth.txt`` lines ``t px py pz qx qy qz qw``.
Times are converted to int64 µs by **rounding** (``0.003811`` s → 3811 µs). The text is parsed
in blocks of ``_BLOCK_LINES`` lines with pandas' C parser, so memory is bounded by the chunk
size.

A timestamp that is not finite or whose µs value does not fit an int64 (|t| > 9.2·10¹² s), and
x or y outside 0..65535, are refused with a ``ReaderError`` naming the file and line. Frames
listed out of order in ``images.txt`` are sorted, with a warning giving the count (events out of
order are re-sorted, and counted, by the shared chunker).

The sensor is the DAVIS240C's 240×180 unless the frames say otherwise; a file whose first block
of events does not fit takes its size from the data (max coordinate + 1) with a warning.
"""

from __future__ import annotations

from collections.abc import Generator, Iterator
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from nrtool.core.events import EventArray
from nrtool.core.frames import ColorOrder, FrameStream, as_uint8_image
from nrtool.core.geometry import SensorGeometry
from nrtool.core.units import s_to_us
from nrtool.errors import ReaderError
from nrtool.io._chunks import EventChunker, warn_reader
from nrtool.io.base import Recording, StreamInfo, window_slice
from nrtool.io.sniff import ecd_events_file, sniff_ecd, with_sniff

__all__ = ["DAVIS240", "EcdRecording", "read_ecd_events_block"]

Ints = NDArray[np.int64]

DAVIS240 = SensorGeometry(240, 180)
_BLOCK_LINES = 1 << 20
#: Largest |t| in seconds whose µs value fits an int64 (2**63 µs ≈ 9.2e12 s); beyond it (or
#: inf/nan) a timestamp cannot be represented and the line is refused.
_MAX_ABS_T_S = 9.2e12
_MAX_COORD = 65535  # x and y are uint16 inside nrtool


def _first_last_line(path: Path) -> tuple[bytes, bytes]:
    with path.open("rb") as fh:
        first = b""
        for ln in fh:
            if ln.strip() and not ln.lstrip().startswith(b"#"):
                first = ln
                break
        fh.seek(0, 2)
        size = fh.tell()
        back = min(size, 4096)
        fh.seek(size - back)
        tail = [ln for ln in fh.read(back).splitlines() if ln.strip()]
    last = tail[-1] if tail else b""
    return first, last


def _line_time_us(line: bytes) -> int | None:
    """µs time of an events line (None when it is not a representable time)."""
    v = float(line.split()[0])
    return int(s_to_us(v)) if abs(v) <= _MAX_ABS_T_S else None


def read_ecd_events_block(
    path: Path, block_lines: int = _BLOCK_LINES
) -> Generator[tuple[Ints, Ints, Ints, Ints], None, None]:
    """Yield ``(t µs, x, y, p)`` int64 blocks of an ECD ``events.txt``.

    Raises:
        ReaderError: a line that is not ``t x y p`` (the message names the line).
    """
    import pandas as pd

    try:
        with pd.read_csv(
            path,
            sep=r"\s+",
            header=None,
            names=["t", "x", "y", "p"],
            usecols=[0, 1, 2, 3],
            comment="#",
            dtype=np.float64,
            chunksize=block_lines,
            engine="c",
        ) as reader:
            yield from _blocks(path, reader)
    except (ValueError, pd.errors.ParserError) as err:
        first = str(err).strip().splitlines()[-1] if str(err).strip() else type(err).__name__
        msg = f"{path}: not ECD event text ('t x y p' per line): {first}"
        raise ReaderError(msg) from None
    except pd.errors.EmptyDataError:
        return


def _blocks(
    path: Path, reader: Any
) -> Iterator[tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]]:
    line0 = 1
    for df in reader:
        arr = df.to_numpy(np.float64)
        bad = np.isnan(arr).any(axis=1)
        if bool(bad.any()):
            k = int(np.argmax(bad))
            if k == len(arr) - 1:
                warn_reader(
                    f"{path}: truncated last line {line0 + k} (fewer than 4 fields); dropped"
                )
                arr = arr[:k]
            else:
                msg = f"{path}: line {line0 + k}: expected 't x y p', got missing fields"
                raise ReaderError(msg)
        line0 += len(df)
        if not len(arr):
            continue
        first_line = line0 - len(df)
        t_s = arr[:, 0]
        bad_t = ~(np.abs(t_s) <= _MAX_ABS_T_S)  # also catches inf and nan
        if bool(bad_t.any()):
            k = int(np.argmax(bad_t))
            msg = (
                f"{path}: line {first_line + k}: timestamp {float(t_s[k])!r} s is not a finite "
                f"time within ±{_MAX_ABS_T_S:.3g} s (int64 µs); expected seconds"
            )
            raise ReaderError(msg)
        xy = arr[:, 1:3]
        bad_xy = ~((xy >= 0) & (xy <= _MAX_COORD) & (xy == np.floor(xy))).all(axis=1)
        if bool(bad_xy.any()):
            k = int(np.argmax(bad_xy))
            msg = (
                f"{path}: line {first_line + k}: x and y must be integers in 0..{_MAX_COORD}, "
                f"got {float(xy[k, 0])!r} {float(xy[k, 1])!r}"
            )
            raise ReaderError(msg)
        bad_p = ~np.isfinite(arr[:, 3])
        if bool(bad_p.any()):
            k = int(np.argmax(bad_p))
            msg = f"{path}: line {first_line + k}: polarity {float(arr[k, 3])!r}, expected 0 or 1"
            raise ReaderError(msg)
        yield (
            s_to_us(arr[:, 0]),
            arr[:, 1].astype(np.int64),
            arr[:, 2].astype(np.int64),
            # 0/1 (or ±1); a value above 1 stays above 1 so the chunker counts it in a warning
            np.clip(np.ceil(arr[:, 3]), -1, 2).astype(np.int64),
        )


@with_sniff(sniff_ecd)
class EcdRecording(Recording):
    """An Event Camera Dataset folder (or one of its ``events*.txt`` / ``images.txt`` files).

    Streams: ``events`` (when an events file exists) and ``frames`` (when ``images.txt`` does).
    ``metadata`` holds ``calib`` (9 floats) and the number of ground-truth poses.
    """

    format = "ecd"

    def __init__(self, path: str | Path) -> None:
        super().__init__(path)
        p = self.path
        if p.is_dir():
            self.folder = p
            self.events_file = ecd_events_file(p)
        else:
            self.folder = p.parent
            self.events_file = p if p.name != "images.txt" else ecd_events_file(p.parent)
        images = self.folder / "images.txt"
        self.images_file = images if images.is_file() else None
        if self.events_file is None and self.images_file is None:
            msg = f"{p}: no events.txt or images.txt (Event Camera Dataset layout)"
            raise ReaderError(msg)
        self._frames_index: tuple[NDArray[np.int64], list[Path]] | None = None
        self._sensor: SensorGeometry | None = None
        self._streams: list[StreamInfo] | None = None

    # ------------------------------------------------------------------ frames index
    def _frames(self) -> tuple[NDArray[np.int64], list[Path]]:
        if self._frames_index is None:
            ts: list[float] = []
            paths: list[Path] = []
            if self.images_file is not None:
                for i, ln in enumerate(self.images_file.read_text().splitlines(), start=1):
                    if not ln.strip() or ln.lstrip().startswith("#"):
                        continue
                    parts = ln.split()
                    try:
                        ts.append(float(parts[0]))
                        paths.append(self.folder / parts[1])
                    except (ValueError, IndexError):
                        msg = f"{self.images_file}: line {i}: expected 't path', got {ln!r}"
                        raise ReaderError(msg) from None
            t_s = np.asarray(ts, np.float64)
            bad = ~(np.abs(t_s) <= _MAX_ABS_T_S)
            if bool(bad.any()):
                k = int(np.argmax(bad))
                msg = (
                    f"{self.images_file}: timestamp {float(t_s[k])!r} s of {paths[k].name} is "
                    f"not a finite time within ±{_MAX_ABS_T_S:.3g} s"
                )
                raise ReaderError(msg)
            t = s_to_us(t_s)
            if len(t) > 1 and bool(np.any(t[1:] < t[:-1])):
                n_back = int(np.count_nonzero(t[1:] < t[:-1]))
                warn_reader(
                    f"{self.images_file}: frame timestamps are not monotonic ({n_back} backward "
                    "steps); frames re-sorted into time order"
                )
                order = np.argsort(t, kind="stable")
                t, paths = t[order], [paths[i] for i in order]
            self._frames_index = (t, paths)
        return self._frames_index

    def _load(self, path: Path) -> NDArray[np.uint8]:
        import cv2

        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if img is None:
            msg = f"{path}: missing or unreadable image (listed in {self.images_file})"
            raise ReaderError(msg)
        return as_uint8_image(img)

    # ------------------------------------------------------------------ metadata
    @property
    def sensor(self) -> SensorGeometry:
        """DAVIS240C unless the frames or the data say otherwise."""
        if self._sensor is None:
            _t, paths = self._frames()
            if paths:
                img = self._load(paths[0])
                self._sensor = SensorGeometry(int(img.shape[1]), int(img.shape[0]))
            else:
                self._sensor = DAVIS240
            if self.events_file is not None:
                blocks = read_ecd_events_block(self.events_file)
                first = next(blocks, None)
                blocks.close()
                if first is not None and len(first[1]):
                    mx, my = int(first[1].max()), int(first[2].max())
                    if mx >= self._sensor.width or my >= self._sensor.height:
                        for _, x, y, _ in read_ecd_events_block(self.events_file):
                            mx, my = max(mx, int(x.max())), max(my, int(y.max()))
                        self._sensor = SensorGeometry(mx + 1, my + 1)
                        warn_reader(
                            f"{self.events_file}: events exceed the DAVIS240C 240x180 array; "
                            f"using {self._sensor} from the data"
                        )
        return self._sensor

    @property
    def streams(self) -> list[StreamInfo]:
        """``events`` (count unknown until read) and ``frames``."""
        if self._streams is None:
            out: list[StreamInfo] = []
            if self.events_file is not None:
                first, last = _first_last_line(self.events_file)
                t0 = t1 = None
                try:
                    if first:
                        t0 = _line_time_us(first)
                    if last:
                        t1 = _line_time_us(last)
                except (ValueError, IndexError):
                    t0 = t1 = None
                out.append(
                    StreamInfo(
                        "events",
                        "events",
                        count=None,
                        sensor=self.sensor,
                        t_start_us=t0,
                        t_end_us=t1,
                        msg_type="ECD events.txt",
                        extra={"file": self.events_file.name},
                    )
                )
            if self.images_file is not None:
                t, _ = self._frames()
                out.append(
                    StreamInfo(
                        "frames",
                        "frames",
                        count=len(t),
                        sensor=self.sensor,
                        t_start_us=int(t[0]) if len(t) else None,
                        t_end_us=int(t[-1]) if len(t) else None,
                        msg_type="ECD images.txt (PNG)",
                    )
                )
            self._streams = out
        return self._streams

    @property
    def metadata(self) -> dict[str, Any]:
        """``calib`` (fx fy cx cy k1 k2 p1 p2 k3) and ``n_groundtruth`` poses when present."""
        out: dict[str, Any] = {"folder": str(self.folder)}
        calib = self.folder / "calib.txt"
        if calib.is_file():
            try:
                out["calib"] = [float(v) for v in calib.read_text().split()]
            except ValueError:
                warn_reader(f"{calib}: not a line of numbers; ignored")
        gt = self.folder / "groundtruth.txt"
        if gt.is_file():
            out["n_groundtruth"] = sum(1 for ln in gt.read_text().splitlines() if ln.strip())
        return out

    def read_groundtruth(self) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """Return ground-truth poses: t int64 µs (n,), pose float64 (n, 7) px py pz qx qy qz qw."""
        gt = self.folder / "groundtruth.txt"
        if not gt.is_file():
            msg = f"{self.folder}: no groundtruth.txt"
            raise ReaderError(msg)
        arr = np.loadtxt(gt, ndmin=2)
        if arr.shape[1] != 8:
            msg = f"{gt}: expected 8 columns (t px py pz qx qy qz qw), got {arr.shape[1]}"
            raise ReaderError(msg)
        return s_to_us(arr[:, 0]), arr[:, 1:]

    # ------------------------------------------------------------------ payload
    def _iter_events(
        self, info: StreamInfo, start_us: int | None, stop_us: int | None, chunk_size: int
    ) -> Iterator[EventArray]:
        if self.events_file is None:  # pragma: no cover - streams has no events entry then
            return
        ch = EventChunker(self.sensor, chunk_size, start_us, stop_us, str(self.events_file))
        yield from ch.feed((x, y, t, p) for t, x, y, p in read_ecd_events_block(self.events_file))

    def _iter_frames(
        self, info: StreamInfo, start_us: int | None, stop_us: int | None, chunk_size: int
    ) -> Iterator[FrameStream]:
        t, paths = self._frames()
        sl = window_slice(t, start_us, stop_us)
        for a in range(sl.start, sl.stop, chunk_size):
            b = min(a + chunk_size, sl.stop)
            imgs = [self._load(q) for q in paths[a:b]]
            color: ColorOrder = "gray" if imgs[0].ndim == 2 else "bgr"
            yield FrameStream(np.stack(imgs), t[a:b], color)
