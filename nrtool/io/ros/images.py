"""Image messages ↔ arrays: ``sensor_msgs/Image`` and ``sensor_msgs/CompressedImage``.

``formats.md`` §7. ``sensor_msgs/Image`` encodings rgb8, bgr8, rgba8, bgra8, mono8, mono16,
8UC1/3/4, 16UC1, rgb16/bgr16, bayer_*8/16 and yuv422 (UYVY/YUYV) are read with their ``step``
padding; 16-bit data keep their high byte. ``sensor_msgs/CompressedImage`` goes through
``cv2.imdecode`` (the ``format`` string is not trusted). Output: uint8 (H, W) or (H, W, 3) with
its colour order. :func:`serialize_image_cdr` writes the CDR form.

OpenCV is imported on first use, not with this module.
"""

from __future__ import annotations

import struct

import numpy as np
from numpy.typing import NDArray

from nrtool.core.frames import ColorOrder, as_uint8_image
from nrtool.io.ros.cdr import ByteCursor, cdr_header, pad4
from nrtool.io.ros.msgtypes import Serialization

__all__ = ["decode_compressed_image", "decode_image", "serialize_image_cdr"]

_BAYER = {
    # ROS encoding → OpenCV conversion (cv_bridge's mapping: OpenCV names the second row)
    "bayer_rggb": "COLOR_BayerBG2BGR",
    "bayer_bggr": "COLOR_BayerRG2BGR",
    "bayer_gbrg": "COLOR_BayerGR2BGR",
    "bayer_grbg": "COLOR_BayerGB2BGR",
}
#: encoding → (channels, bytes per channel)
_LAYOUTS = {
    "rgb8": (3, 1),
    "bgr8": (3, 1),
    "rgba8": (4, 1),
    "bgra8": (4, 1),
    "mono8": (1, 1),
    "8uc1": (1, 1),
    "8uc3": (3, 1),
    "8uc4": (4, 1),
    "mono16": (1, 2),
    "16uc1": (1, 2),
    "rgb16": (3, 2),
    "bgr16": (3, 2),
    "yuv422": (2, 1),
    "yuv422_yuy2": (2, 1),
    "uyvy": (2, 1),
    "yuyv": (2, 1),
}


def _image_array(
    data: NDArray[np.uint8], height: int, width: int, step: int, encoding: str, big: bool
) -> tuple[NDArray[np.uint8], ColorOrder]:
    enc = encoding.lower()
    bayer = next((k for k in _BAYER if enc.startswith(k)), None)
    layout = (1, 2 if enc.endswith("16") else 1) if bayer is not None else _LAYOUTS.get(enc)
    if layout is None:
        msg = f"image encoding {encoding!r} is not supported"
        raise ValueError(msg)
    ch, bpc = layout
    row = width * ch * bpc
    step = step or row
    if step < row or height * step > len(data) + (step - row):
        msg = (
            f"image {width}x{height} {encoding} with step {step} needs more than {len(data)} bytes"
        )
        raise ValueError(msg)
    buf = data
    if len(buf) < height * step:  # the last row may omit its padding
        buf = np.concatenate([buf, np.zeros(height * step - len(buf), np.uint8)])
    rows = buf[: height * step].reshape(height, step)[:, :row]
    if bpc == 2:
        px: NDArray[np.uint16] = np.ascontiguousarray(rows).view(">u2" if big else "<u2")
        arr = np.right_shift(px, 8).astype(np.uint8)
    else:
        arr = rows
    arr = arr.reshape(height, width, ch) if ch > 1 else arr.reshape(height, width)
    if bayer is not None:
        import cv2

        return np.ascontiguousarray(
            cv2.cvtColor(np.ascontiguousarray(arr), getattr(cv2, _BAYER[bayer]))
        ), "bgr"
    if enc in ("yuv422", "uyvy", "yuv422_yuy2", "yuyv"):
        import cv2

        code = cv2.COLOR_YUV2BGR_UYVY if enc in ("yuv422", "uyvy") else cv2.COLOR_YUV2BGR_YUY2
        return np.ascontiguousarray(cv2.cvtColor(np.ascontiguousarray(arr), code)), "bgr"
    if ch == 1:
        return np.ascontiguousarray(arr), "gray"
    if enc.startswith("rgb"):
        return np.ascontiguousarray(arr[..., :3]), "rgb"
    return np.ascontiguousarray(arr[..., :3]), "bgr"


def decode_image(
    raw: bytes | memoryview, ser: Serialization
) -> tuple[NDArray[np.uint8], ColorOrder, int]:
    """Decode a ``sensor_msgs/Image``; return (uint8 (H, W[, 3]), colour order, stamp ns).

    Raises:
        ValueError: malformed bytes or an unsupported encoding.
    """
    b = ByteCursor(raw, ser)
    stamp = b.header()
    height, width = b.u32(), b.u32()
    enc = b.string()
    big = bool(b.u8())
    step = b.u32()
    data = b.bytes_seq()
    img, color = _image_array(data, height, width, step, enc, big)
    return img, color, stamp


def decode_compressed_image(
    raw: bytes | memoryview, ser: Serialization
) -> tuple[NDArray[np.uint8], ColorOrder, int]:
    """Decode a ``sensor_msgs/CompressedImage`` with OpenCV (jpeg, png, …).

    Raises:
        ValueError: malformed bytes or data OpenCV cannot decode.
    """
    import cv2

    b = ByteCursor(raw, ser)
    stamp = b.header()
    fmt = b.string()
    data = b.bytes_seq()
    img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if len(data) else None
    if img is None:
        msg = f"compressed image ({fmt!r}, {len(data)} bytes) does not decode"
        raise ValueError(msg)
    img = as_uint8_image(img)
    return img, ("gray" if img.ndim == 2 else "bgr"), stamp


def serialize_image_cdr(
    img: NDArray[np.uint8], encoding: str, stamp_ns: int, frame_id: str = "camera"
) -> bytes:
    """CDR bytes of a ROS2 ``sensor_msgs/msg/Image`` (rows unpadded).

    Args:
        img: uint8 (H, W) or (H, W, C).
        encoding: the ROS encoding name (``mono8``, ``bgr8``, …).
        stamp_ns: header stamp [ns].
        frame_id: header frame id.
    """
    h, w = img.shape[:2]
    ch = 1 if img.ndim == 2 else img.shape[2]
    enc = encoding.encode() + b"\x00"
    b = cdr_header(stamp_ns, frame_id) + struct.pack("<III", h, w, len(enc)) + enc
    b = pad4(b + b"\x00")  # is_bigendian
    data = np.ascontiguousarray(img).tobytes()
    return b + struct.pack("<II", w * ch, len(data)) + data
