"""AEDAT 4 packet bodies: LZ4 / ZSTD (de)compression with a cap against decompression bombs.

A packet may inflate to at most ``A4_MAX_PACKET_BYTES`` (256 MiB), or to a tighter cap the
reader derives from the FileDataTable's element count; bodies are inflated in 16 MiB steps, so
the cap bounds memory. A body past its cap raises :class:`TooLargeError`, one that does not
decode :class:`~nrtool.io.aedat.flatbuffers.CorruptError`.
"""

from __future__ import annotations

from nrtool.io.aedat.flatbuffers import CorruptError

__all__ = [
    "A4_COMPRESSION",
    "A4_MAX_PACKET_BYTES",
    "A4_PACKET_SLACK",
    "TooLargeError",
    "compress",
    "decompress",
]

#: IOHeader compression code → name.
A4_COMPRESSION = {0: "NONE", 1: "LZ4", 2: "LZ4_HIGH", 3: "ZSTD", 4: "ZSTD_HIGH"}

#: Largest decompressed AEDAT 4 packet (or FileDataTable) nrtool accepts: 256 MiB. DV writes
#: event packets of a few thousand events and one frame per packet (a 4096x2160 RGBA frame is
#: 34 MiB), so anything larger is a damaged or hostile file (a 73 kB ZSTD packet of RLE blocks
#: inflates to gigabytes). Packets whose element count is known from the FileDataTable get a
#: tighter cap (count x element size + slack).
A4_MAX_PACKET_BYTES = 256 << 20
A4_PACKET_SLACK = 64 << 10  # FlatBuffer overhead allowed on top of count x element size
_INFLATE_STEP = 16 << 20  # decompress in steps of this size, so the cap bounds memory


class TooLargeError(CorruptError):
    """A compressed body inflates past its cap (a decompression bomb)."""


def decompress(
    body: bytes, compression: int, max_length: int = -1, cap: int = A4_MAX_PACKET_BYTES
) -> bytes:
    """Decompress an AEDAT 4 packet body.

    Args:
        body: the compressed bytes.
        compression: IOHeader compression code (0 none, 1/2 LZ4, 3/4 ZSTD).
        max_length: return only the first ``max_length`` bytes (-1: all of it).
        cap: with ``max_length`` -1, the most bytes the body may inflate to.

    Raises:
        TooLargeError: the body inflates past ``cap`` bytes (decoding stops there).
        CorruptError: the body does not decompress.
    """
    limit = max_length if max_length >= 0 else cap + 1
    if compression == 0:
        if max_length < 0 and len(body) > cap:
            msg = f"packet of {len(body)} bytes exceeds the {cap}-byte limit"
            raise TooLargeError(msg)
        return body if max_length < 0 else body[:max_length]
    if compression not in (1, 2, 3, 4):
        msg = f"unknown compression {compression}"
        raise CorruptError(msg)
    name = A4_COMPRESSION[compression]
    out = bytearray()
    truncated = False
    try:  # lz4/zstandard are imported on first use: AEDAT 2/3 and uncompressed files need neither
        if compression in (1, 2):
            import lz4.frame  # type: ignore[import-untyped]

            d = lz4.frame.LZ4FrameDecompressor()
            data = body
            while len(out) < limit:
                part: bytes = d.decompress(data, max_length=min(_INFLATE_STEP, limit - len(out)))
                data = b""
                out += part
                if d.eof:
                    break
                if not part:
                    truncated = bool(d.needs_input)
                    break
        else:
            import zstandard

            with zstandard.ZstdDecompressor().stream_reader(body) as r:
                while len(out) < limit:
                    chunk: bytes = r.read(min(_INFLATE_STEP, limit - len(out)))
                    if not chunk:
                        break
                    out += chunk
    except MemoryError:
        msg = f"{name} data needs more memory than is available to decompress"
        raise TooLargeError(msg) from None
    except Exception as err:  # lz4/zstd raise their own error types; all mean "corrupt"
        msg = f"{name} data does not decompress ({err})"
        raise CorruptError(msg) from err
    if max_length < 0 and len(out) > cap:
        msg = (
            f"{name} data of {len(body)} bytes inflates to more than {cap} bytes, more than "
            "a packet can hold (decompression bomb?)"
        )
        raise TooLargeError(msg)
    if truncated and max_length < 0:
        msg = f"{name} frame is truncated ({len(out)} bytes decoded)"
        raise CorruptError(msg)
    return bytes(out)


def compress(raw: bytes, compression: int) -> bytes:
    """Compress a packet body as the writer's IOHeader declares it (0 none, 1 LZ4, 3 ZSTD)."""
    if compression == 1:
        import lz4.frame

        out: bytes = lz4.frame.compress(raw)
        return out
    if compression == 3:
        import zstandard

        z: bytes = zstandard.ZstdCompressor().compress(raw)
        return z
    return raw
