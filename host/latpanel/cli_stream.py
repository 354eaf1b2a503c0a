"""`latpanel stream`: pictures, videos, cameras, patterns to a panel; `latpanel ports`: find panels."""
from __future__ import annotations

import json
import sys
import time

from .cli_types import byte, positive
from .errors import RuntimeFailure, UserError

DEFAULT_BAUD = 2_000_000
DEFAULT_FPS = 30.0  # for sources without a frame rate of their own


def register(groups) -> None:
    st = groups.add_parser(
        "stream", help="stream pictures, video, a camera or test patterns to a panel",
        description="Resample each frame of SOURCE onto the layout's cells and stream it to the panel with "
                    "credit-based flow control (newest frame wins: stale frames are dropped, never queued). "
                    "SOURCE: an image or video file, camera:N, an image sequence glob ('dir/*.png'), - for raw "
                    "RGB888 frames on stdin (--size WxH), or pattern:NAME (bars, gradient, checkerboard, "
                    "zoneplate, walk, solid:RRGGBB). Ends at the source's end, after --frames or --duration, "
                    "or on Ctrl-C; then shows black unless --keep, and prints a summary.")
    st.add_argument("source", metavar="SOURCE")
    st.add_argument("--port", required=True, metavar="PORT",
                    help="serial port or pyserial URL (sim://LAYOUT.json?baud=B, /dev/ttyACM0), hid:VID:PID[:SERIAL] "
                         "or hid:path=PATH (USB HID), usb:VID:PID[:SERIAL] (USB bulk), or auto (the one panel with "
                         "the layout's id)")
    st.add_argument("--layout", required=True, metavar="FILE", help="the panel's layout file")
    st.add_argument("--fps", type=positive(float), metavar="F",
                    help=f"frames per second (default: the video's or camera's own rate, else {DEFAULT_FPS:g})")
    st.add_argument("--frames", type=positive(int), metavar="N", help="stop after N source frames")
    st.add_argument("--duration", type=positive(float), metavar="S", help="stop after S seconds")
    st.add_argument("--fit", choices=("contain", "cover", "stretch"), default="contain",
                    help="how the picture fits the panel (default contain)")
    st.add_argument("--brightness", type=byte, metavar="B",
                    help="panel brightness 0..255 (the output-enable duty; cell values are not scaled)")
    st.add_argument("--loop", action="store_true", help="start a video or image sequence again at its end")
    st.add_argument("--size", metavar="WxH", help="frame size of raw RGB on stdin (SOURCE -)")
    st.add_argument("--baud", type=positive(int), default=DEFAULT_BAUD, metavar="BAUD",
                    help=f"UART baud rate (default {DEFAULT_BAUD}); also the link rate for link_utilization")
    st.add_argument("--timeout", type=positive(float), default=2.0, metavar="S",
                    help="seconds to wait for the panel's INFO (default 2)")
    st.add_argument("--preview", metavar="FILE.png", help="write the last frame sent as a picture of the panel")
    st.add_argument("--dump", metavar="FILE.npy",
                    help="write the cell colours sent: frames x cells x 3 uint8, logical order")
    st.add_argument("--json", action="store_true", help="print the summary as JSON")
    st.add_argument("--force", action="store_true", help="stream to a panel with another layout id")
    st.add_argument("--keep", action="store_true", help="leave the last frame on the panel (no black frame)")
    st.set_defaults(handler=_stream)

    ports = groups.add_parser(
        "ports", help="list serial ports and HID devices, and the panels among them",
        description="List serial ports, the ptys of running `latpanel sim` processes and HID devices, with "
                    "VID/PID/serial; each one that answers HELLO within --timeout also shows its board and "
                    "layout id (vendor-defined HID devices only are probed).")
    ports.add_argument("--json", action="store_true", help="print a JSON list")
    ports.add_argument("--timeout", type=positive(float), default=0.5, metavar="S",
                       help="seconds each port has to answer HELLO (default 0.5)")
    ports.add_argument("--also", action="append", default=[], metavar="PORT",
                       help="probe this port or URL too (repeatable)")
    ports.set_defaults(handler=_ports)


def _link_bytes_per_s(port: str, baud: int) -> float | None:
    if port.startswith(("hid:", "usb:")):
        return None
    if port.startswith("sim://"):
        from .sim.protocol_sim import parse_url

        try:
            b = parse_url(port)[1].get("baud")
        except ValueError:
            return None
        return b / 10 if b else None
    return baud / 10


class _Bar:
    """The live frame rate on stderr, on a terminal only."""

    def __init__(self, stream=None) -> None:
        self.stream = stream or sys.stderr
        self.enabled = self.stream.isatty()
        self._last = 0.0
        self.shown = False

    def __call__(self, session, elapsed: float, total: int | None) -> None:
        now = time.monotonic()
        if not self.enabled or now - self._last < 0.25:
            return
        self._last = now
        fps = session.frames_acked / elapsed if elapsed > 0 else 0.0
        part = f" {session.frames_submitted}/{total}" if total else f" {session.frames_submitted}"
        self.stream.write(f"\rstreaming{part} frames  {fps:6.1f} fps  sent {session.frames_sent}  "
                          f"dropped {session.frames_dropped}  naks {sum(session.naks.values())} ")
        self.stream.flush()
        self.shown = True

    def close(self) -> None:
        if self.shown:
            self.stream.write("\n")
            self.stream.flush()


def run_stream(args, resampler=None, stdin=None, opener=None) -> dict:
    """The whole `latpanel stream` run; returns the summary. resampler / opener replace the
    Resampler class and the transport opener (tests)."""
    import numpy as np

    from .layout.load import load_layout
    from .stream.pipeline import ToCells
    from .stream.session import DeviceGone, NoAnswer, Session, WrongPanel
    from .stream.sources import open_source, parse_size
    from .stream.transport import PortUnavailable, open_transport

    layout = load_layout(args.layout)
    cells = layout.cells_total
    pw, ph = layout.panel_mm
    size = parse_size(args.size) if args.size else None
    source = open_source(args.source, cells=cells, aspect=pw / ph, size=size, stdin=stdin)
    try:
        to_cells = ToCells(layout, args.fit, resampler)
        first = to_cells(source.read(), source.kind)  # a resampling problem shows before the port opens
        port = args.port
        if port == "auto":
            from .stream.discovery import pick

            port = pick(layout.layout_id, min(args.timeout, 1.0))
        open_ = opener or (lambda: open_transport(port, args.baud))
        session = Session(open_, layout.layout_id, cells, force=args.force, hello_timeout=args.timeout)
        try:
            session.open()
        except PortUnavailable as exc:
            raise UserError(str(exc)) from None
        except (NoAnswer, WrongPanel) as exc:
            raise UserError(str(exc)) from None
        if session.forced_mismatch:
            print(f"latpanel: warning: streaming to a panel with layout id {session.info.layout_id:08x}, "
                  f"not {layout.layout_id} (--force)", file=sys.stderr)
        sent: list = []
        if args.dump or args.preview:
            session.on_sent = lambda fid, c, keepalive: None if keepalive else sent.append(c)
        fps = args.fps or source.fps or DEFAULT_FPS
        dt = 1.0 / fps
        bar = _Bar()
        interrupted = False
        t0 = time.monotonic()
        try:
            if args.brightness is not None:
                session.set_brightness(args.brightness)
            frame = first
            n = 0
            t_next = t0
            while frame is not None:
                session.submit(frame)
                n += 1
                if args.frames and n >= args.frames:
                    break
                t_next += dt
                now = time.monotonic()
                if now > t_next + dt:  # fell behind (slow source or resampling): no burst to catch up
                    t_next = now
                if args.duration and t_next - t0 >= args.duration:
                    session.pump(t0 + args.duration)
                    break
                session.pump(t_next)
                bar(session, time.monotonic() - t0, args.frames)
                raw = source.read()
                if raw is None and args.loop and source.rewind():
                    raw = source.read()
                frame = None if raw is None else to_cells(raw, source.kind)
            session.drain(1.0)
        except KeyboardInterrupt:
            interrupted = True
        except (DeviceGone, WrongPanel) as exc:  # gone for good, or another panel came back
            raise RuntimeFailure(str(exc)) from None
        finally:
            bar.close()
            elapsed = time.monotonic() - t0
            session.close(black=not args.keep)
        summary = session.summary(elapsed, _link_bytes_per_s(port, args.baud))
        summary["interrupted"] = interrupted
        if args.dump:
            arr = np.stack(sent) if sent else np.zeros((0, cells, 3), np.uint8)
            try:
                with open(args.dump, "wb") as f:  # np.save would add .npy to other names
                    np.save(f, arr)
            except OSError as exc:
                raise RuntimeFailure(f"cannot write {args.dump}: {exc}") from None
        if args.preview and sent:
            from .sim.output import Pictures, write_png

            write_png(args.preview, Pictures(layout).compose(sent[-1]))
        return summary
    finally:
        source.close()


def summary_text(s: dict) -> str:
    lat = s["latency_ms"]
    util = s["link_utilization"]
    naks = ", ".join(f"{k} {v}" for k, v in s["naks"].items()) or "none"
    return "\n".join([
        f"frames   submitted {s['frames_submitted']}, sent {s['frames_sent']} ({s['keepalives']} keep-alive, "
        f"{s['exit_frames']} black at exit), "
        f"acked {s['frames_acked']}, shown {s['frames_shown']}, dropped {s['frames_dropped']} (stale), "
        f"naked {s['frames_naked']}, unanswered {s['frames_unanswered']}",
        f"rate     {s['fps']:.1f} fps over {s['elapsed_s']:.2f} s"
        + (f", link {100 * util:.1f} % used" if util is not None else ""),
        "latency  " + (f"p50 {lat['p50']:.1f} ms, p99 {lat['p99']:.1f} ms (send to on the LEDs)"
                       if lat["p50"] is not None else "-"),
        f"naks     {naks}" + (f"; reconnects {s['reconnects']}" if s["reconnects"] else ""),
    ])


def _stream(args) -> int:
    s = run_stream(args)
    print(json.dumps(s) if args.json else summary_text(s))
    return 0


def _ports(args) -> int:
    from .stream.discovery import discover

    ports = discover(args.timeout, tuple(args.also))
    if args.json:
        print(json.dumps(ports, indent=2))
        return 0
    if not ports:
        print("no serial ports or HID devices")
    for p in ports:
        ids = f"{p['vid']}:{p['pid']}" if p["vid"] else "-"
        if p.get("mode") == "bootloader":
            panel = f"{p['board']}, in its bootloader (latpanel info --port {p['port']} tells more)"
        elif p["layout_id"]:
            panel = f"{p['board']}, layout {p['layout_id']}, {p['cells']} cells"
        else:
            panel = "no answer"
        print(f"{p['port']:<24} {p['kind']:<6} {ids:<9} {p['serial'] or '-':<14} {p['description'] or '-'}: {panel}")
    return 0
