"""A frame of cell colours as packets: FRAME_DATA chunks, then PRESENT; and back.

Cell bytes by format: RGB888 = R, G, B bytes per cell; RGB565 = one little-endian u16 per cell,
R in bits 15..11, G in 10..5, B in 4..0 (8-bit channels truncated), expanded back to 8 bits by bit
replication (r8 = r5 << 3 | r5 >> 2, g8 = g6 << 2 | g6 >> 4). FRAME_DATA.offset counts cells from
the start of the frame; PRESENT.frame_crc is zlib.crc32 of all the frame's cell bytes in its
format. Everything is vectorized with numpy; this module is not imported by the package's
__init__, so `import latpanel.protocol` stays numpy-free.
"""
from __future__ import annotations

import zlib
from collections.abc import Iterable

import numpy as np

from .constants import ErrorCode, PixelFormat
from .errors import ProtocolError
from .messages import FrameData, Present

BYTES_PER_CELL = {PixelFormat.RGB888: 3, PixelFormat.RGB565: 2}
FRAME_DATA_HEADER = 7  # frame_id u16, format u8, offset u32


def bytes_per_cell(fmt: int) -> int:
    try:
        return BYTES_PER_CELL[PixelFormat(fmt)]
    except ValueError:
        raise ProtocolError(ErrorCode.UNSUPPORTED_FORMAT, f"unknown pixel format {fmt}") from None


def cells_per_packet(fmt: int, max_payload: int) -> int:
    """How many cells one FRAME_DATA payload of at most max_payload bytes carries."""
    n = (max_payload - FRAME_DATA_HEADER) // bytes_per_cell(fmt)
    if n < 1:
        raise ProtocolError(ErrorCode.BAD_VALUE, f"max_payload {max_payload} cannot carry one cell")
    return n


def _check_cells(cells: np.ndarray) -> np.ndarray:
    cells = np.asarray(cells)
    if cells.ndim != 2 or cells.shape[1] != 3 or cells.dtype != np.uint8:
        raise ProtocolError(ErrorCode.BAD_VALUE,
                            f"cells must be an (N, 3) uint8 array, not {cells.shape} {cells.dtype}")
    return np.ascontiguousarray(cells)


def pack_cells(cells: np.ndarray, fmt: int) -> bytes:
    """The cell bytes of an (N, 3) uint8 RGB array in a pixel format."""
    bytes_per_cell(fmt)
    cells = _check_cells(cells)
    if fmt == PixelFormat.RGB888:
        return cells.tobytes()
    c = cells.astype(np.uint16)
    v = (c[:, 0] >> 3) << 11 | (c[:, 1] >> 2) << 5 | c[:, 2] >> 3
    return v.astype("<u2").tobytes()


def unpack_cells(data: bytes, fmt: int) -> np.ndarray:
    """The (N, 3) uint8 RGB array of some cell bytes (RGB565 expanded by bit replication)."""
    size = bytes_per_cell(fmt)
    if len(data) % size:
        raise ProtocolError(ErrorCode.BAD_LENGTH,
                            f"{len(data)} bytes are not a whole number of {size}-byte cells")
    if fmt == PixelFormat.RGB888:
        return np.frombuffer(data, np.uint8).reshape(-1, 3).copy()
    v = np.frombuffer(data, "<u2")
    r5, g6, b5 = v >> 11, (v >> 5) & 0x3F, v & 0x1F
    out = np.empty((len(v), 3), np.uint8)
    out[:, 0] = r5 << 3 | r5 >> 2
    out[:, 1] = g6 << 2 | g6 >> 4
    out[:, 2] = b5 << 3 | b5 >> 2
    return out


def frame_packets(frame_id: int, cells: np.ndarray, fmt: int, max_payload: int) -> list:
    """FRAME_DATA chunks of (max_payload - 7) // bytes_per_cell cells each, then PRESENT."""
    size = bytes_per_cell(fmt)
    per = cells_per_packet(fmt, max_payload)
    data = pack_cells(cells, fmt)
    n = len(data) // size
    view = memoryview(data)
    out: list = [FrameData(frame_id, fmt, k, bytes(view[k * size:(k + per) * size]))
                 for k in range(0, n, per)]
    out.append(Present(frame_id, n, zlib.crc32(data)))
    return out


def reassemble(messages: Iterable) -> np.ndarray:
    """The cells of one frame from its FRAME_DATA chunks (any order) and its PRESENT, checked:
    one frame id and format, chunks inside the frame, every cell covered, frame_crc right."""
    chunks: list[FrameData] = []
    present = None
    for msg in messages:
        if isinstance(msg, FrameData):
            chunks.append(msg)
        elif isinstance(msg, Present):
            present = msg
        else:
            raise ProtocolError(ErrorCode.BAD_VALUE, f"{type(msg).__name__} is not part of a frame")
    if present is None:
        raise ProtocolError(ErrorCode.FRAME_INCOMPLETE, "no PRESENT")
    if any(c.frame_id != present.frame_id for c in chunks):
        raise ProtocolError(ErrorCode.BAD_VALUE, "chunks of another frame id")
    formats = {c.format for c in chunks}
    if len(formats) > 1:
        raise ProtocolError(ErrorCode.BAD_VALUE, f"mixed pixel formats {sorted(formats)}")
    fmt = formats.pop() if formats else PixelFormat.RGB888
    size = bytes_per_cell(fmt)
    n = present.cells
    buf = bytearray(n * size)
    covered = np.zeros(n, bool)
    for c in chunks:
        if len(c.data) % size:
            raise ProtocolError(ErrorCode.BAD_LENGTH, f"chunk at {c.offset} is not whole cells")
        end = c.offset + len(c.data) // size
        if end > n:
            raise ProtocolError(ErrorCode.BAD_OFFSET, f"chunk at {c.offset}..{end} is past {n} cells")
        buf[c.offset * size:end * size] = c.data
        covered[c.offset:end] = True
    if not covered.all():
        raise ProtocolError(ErrorCode.FRAME_INCOMPLETE, f"{int((~covered).sum())} of {n} cells missing")
    if zlib.crc32(buf) != present.frame_crc:
        raise ProtocolError(ErrorCode.FRAME_CRC, "frame CRC mismatch")
    return unpack_cells(bytes(buf), fmt)
