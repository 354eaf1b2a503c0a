"""Firmware update over the panel's link: how long `latpanel flash` takes to update the quad1024
host image in the simulator at 2 Mbaud, against the time the link needs for the payload alone.

The simulator runs in this process (`sim://hw_layouts/LAYOUT.json?baud=2000000&flash=F`, its link
model paced in real time). Image A, the built host image (build/firmware/host-LAYOUT/latpanel.lpfw,
made first with `make firmware BOARD=host`), is installed untimed; then image B, the same payload
with one byte changed every 4 KB and version + 1, so every sector differs, is timed through
`latpanel.flash.update.flash`: HELLO, ENTER_BOOTLOADER, GET_SLOT, UPDATE_BEGIN, erase and write of
every sector, UPDATE_VERIFY, BOOT and the new application's INFO — the whole update a user waits for.
Figure: seconds of that update (best of --repeat, alternating A and B so each run changes every
sector). Reference, same run: payload bytes x 10 bits / 2 Mbaud (8N1), the link time of the payload
with no framing, no replies and no waiting. Ratio: reference / figure, the link efficiency.
Goal: >= 0.8. The simulator does not model erase or programming time of real flash (an STM32F4
erases a 128 KB sector in 1-2 s), so this figure is the protocol's and the host's, not a board's.
"""
from __future__ import annotations

import argparse
import subprocess
import tempfile
import time
from pathlib import Path

from benchlib import emit, record

ROOT = Path(__file__).resolve().parents[1]
BAUD = 2_000_000
BITS_PER_BYTE = 10  # 8N1


def images(layout: str):
    from latpanel.flash.image import read_image, write_image

    subprocess.run(["make", "--no-print-directory", "-s", "firmware", "BOARD=host", f"LAYOUT=hw_layouts/{layout}.json"],
                   cwd=ROOT, check=True, stdout=subprocess.DEVNULL)
    a = read_image((ROOT / "build" / "firmware" / f"host-{layout}" / "latpanel.lpfw").read_bytes())
    payload = bytearray(a.payload)
    for i in range(0, len(payload), 4096):
        payload[i] ^= 0x5A
    b = read_image(write_image(bytes(payload), a.board_id, a.layout_id, a.firmware_version + 1, a.load_address))
    return a, b


def measure(layout: str, repeat: int) -> tuple[float, int, dict]:
    import serial

    import latpanel.sim.serial_url  # noqa: F401  (registers sim://)
    from latpanel.flash.update import flash

    a, b = images(layout)
    with tempfile.TemporaryDirectory() as d:
        port = serial.serial_for_url(f"sim://{ROOT}/hw_layouts/{layout}.json?baud={BAUD}&flash={d}/flash.bin")
        try:
            flash(port, a, name="A", port_name="sim", warn=lambda line: None)  # untimed: an application to update
            best, summary = float("inf"), {}
            for k in range(repeat):
                image = b if k % 2 == 0 else a
                t0 = time.perf_counter()
                s = flash(port, image, name="B" if image is b else "A", port_name="sim")
                took = time.perf_counter() - t0
                if s["sectors_skipped"] or s["new_version"] is None:
                    raise SystemExit(f"bench/flash.py: the update skipped sectors or did not boot: {s}")
                if took < best:
                    best, summary = took, s
        finally:
            port.close()
    return best, b.payload_size, summary


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--layout", default="quad1024", help="a layout in hw_layouts/ (default quad1024)")
    ap.add_argument("--repeat", type=int, default=3, help="timed updates, the fastest counts (default 3)")
    ap.add_argument("--json", action="store_true", help="print the record as JSON")
    args = ap.parse_args()
    seconds, payload, s = measure(args.layout, args.repeat)
    link_s = payload * BITS_PER_BYTE / BAUD
    emit([record(f"flash_update_{args.layout}_2mbaud", seconds, "s",
                 f"link time of the {payload}-byte payload ({s['sectors_written']} sectors, "
                 f"{s['wire_bytes']} wire bytes, {s['resends']} resends)", link_s, link_s / seconds)], args.json)


if __name__ == "__main__":
    main()
