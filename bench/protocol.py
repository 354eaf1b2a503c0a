"""Wire protocol codec speed: one frame of cells to wire bytes and back, in Python and in C.

The frame: --cells cells of RGB888 (default 1024, seeded random colours) as FRAME_DATA chunks at
max_payload 1024 plus PRESENT. Throughput is wire bytes per second, best of 3 runs of
--iterations frames each. Figures:
- python_encode: frame_packets() + wire() of every message (cells -> wire bytes);
  reference: the C encode figure from the same run; ratio = Python / C.
- python_decode: StreamDecoder.feed() of the frame's wire bytes + decode() of every packet
  (wire bytes -> messages); reference: the C decode figure from the same run; ratio = Python / C.
- c_encode, c_decode: `build/firmware-tests/lp_bench_codec --cells N --iterations K` (CMake target
  lp_bench_codec in firmware/CMakeLists.txt, configured and built here); reference: the memcpy
  figure the C bench measures in the same run; ratio = C / memcpy.
- python_encode_vs_link: python_encode against the 4 Mbaud link's 400 kB/s, a nominal figure
  (4e6 baud / 10 bits per byte), not measured; the requirement is ratio >= 10.
Without the C bench (no firmware/CMakeLists.txt, or the build fails) the script fails: the Python
figures have no reference without it.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
from benchlib import best_of, emit, record

from latpanel.protocol.constants import PixelFormat
from latpanel.protocol.frames import frame_packets
from latpanel.protocol.framing import Packet, StreamDecoder
from latpanel.protocol.messages import decode, wire

ROOT = Path(__file__).resolve().parents[1]
BUILD = ROOT / "build" / "firmware-tests"
MAX_PAYLOAD = 1024
LINK_BYTES_PER_S = 4_000_000 / 10  # 4 Mbaud, 8N1
C_KEYS = {"cells", "max_payload", "wire_bytes", "encode_bytes_per_s", "decode_bytes_per_s",
          "memcpy_bytes_per_s"}


class CBenchUnavailable(Exception):
    pass


def encode_frame(frame_id: int, cells: np.ndarray) -> bytes:
    msgs = frame_packets(frame_id, cells, PixelFormat.RGB888, MAX_PAYLOAD)
    return b"".join(wire(m, (frame_id * len(msgs) + k) & 0xFFFF) for k, m in enumerate(msgs))


def decode_frame(stream: bytes) -> list:
    return [decode(e.type, e.payload) for e in StreamDecoder(MAX_PAYLOAD).feed(stream)
            if isinstance(e, Packet)]


def python_figures(cells: np.ndarray, iterations: int) -> tuple[int, float, float]:
    stream = encode_frame(0, cells)
    msgs = decode_frame(stream)
    assert len(msgs) == len(frame_packets(0, cells, PixelFormat.RGB888, MAX_PAYLOAD))

    def encode_all():
        for k in range(iterations):
            encode_frame(k & 0xFFFF, cells)

    def decode_all():
        for _ in range(iterations):
            decode_frame(stream)

    total = len(stream) * iterations
    return len(stream), total / best_of(encode_all), total / best_of(decode_all)


def run(cmd: list[str], what: str) -> str:
    try:
        out = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    except OSError as exc:
        raise CBenchUnavailable(f"{what}: {exc}") from None
    if out.returncode != 0:
        tail = "\n".join((out.stderr or out.stdout).strip().splitlines()[-15:])
        raise CBenchUnavailable(f"{what} failed (exit {out.returncode}):\n{tail}")
    return out.stdout


def c_figures(cells: int, iterations: int) -> dict:
    if not (ROOT / "firmware" / "CMakeLists.txt").exists():
        raise CBenchUnavailable("firmware/CMakeLists.txt does not exist (no lp_bench_codec target yet)")
    if not (BUILD / "CMakeCache.txt").exists():
        run(["cmake", "-S", "firmware", "-B", str(BUILD), f"-DPython3_EXECUTABLE={sys.executable}"],
            "cmake configure")
    run(["cmake", "--build", str(BUILD), "--target", "lp_bench_codec"], "cmake build of lp_bench_codec")
    out = run([str(BUILD / "lp_bench_codec"), "--cells", str(cells), "--iterations", str(iterations)],
              "lp_bench_codec")
    try:
        fig = json.loads(out)
    except json.JSONDecodeError:
        raise CBenchUnavailable(f"lp_bench_codec printed no JSON object: {out[:200]!r}") from None
    if not isinstance(fig, dict) or set(fig) != C_KEYS:
        raise CBenchUnavailable(f"lp_bench_codec printed {fig!r}, expected the keys {sorted(C_KEYS)}")
    if fig["cells"] != cells or fig["max_payload"] != MAX_PAYLOAD:
        raise CBenchUnavailable(f"lp_bench_codec measured {fig['cells']} cells at max_payload "
                                f"{fig['max_payload']}, not {cells} at {MAX_PAYLOAD}")
    return fig


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cells", type=int, default=1024)
    ap.add_argument("--iterations", type=int, default=2000)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if args.cells < 1 or args.iterations < 1:
        ap.error("--cells and --iterations must be at least 1")

    cells = np.random.default_rng(0).integers(0, 256, (args.cells, 3), dtype=np.uint8)
    wire_bytes, py_enc, py_dec = python_figures(cells, args.iterations)
    try:
        c = c_figures(args.cells, args.iterations)
    except CBenchUnavailable as exc:
        print(f"bench/protocol.py: C bench unavailable: {exc}", file=sys.stderr)
        return 1
    c_enc, c_dec, memcpy = c["encode_bytes_per_s"], c["decode_bytes_per_s"], c["memcpy_bytes_per_s"]

    n = args.cells
    emit([
        record(f"python_encode cells={n} wire_bytes={wire_bytes}", py_enc, "B/s",
               "C encode (lp_bench_codec), same run", c_enc, py_enc / c_enc),
        record(f"python_decode cells={n} wire_bytes={wire_bytes}", py_dec, "B/s",
               "C decode (lp_bench_codec), same run", c_dec, py_dec / c_dec),
        record(f"c_encode cells={n} wire_bytes={c['wire_bytes']}", c_enc, "B/s",
               "memcpy (lp_bench_codec), same run", memcpy, c_enc / memcpy),
        record(f"c_decode cells={n} wire_bytes={c['wire_bytes']}", c_dec, "B/s",
               "memcpy (lp_bench_codec), same run", memcpy, c_dec / memcpy),
        record(f"python_encode_vs_link cells={n}", py_enc, "B/s",
               "4 Mbaud link, nominal 400 kB/s (not measured; requirement ratio >= 10)",
               LINK_BYTES_PER_S, py_enc / LINK_BYTES_PER_S),
    ], args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
