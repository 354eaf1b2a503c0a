"""`latpanel sim`: the software panel (firmware core + virtual board) on a pseudo-terminal."""
from __future__ import annotations

from .arg_types import layout_file, number, probability
from ..errors import RuntimeFailure, UserError
from ..outputs import PICTURE, formats_text


def configure(sim) -> None:
    """The `latpanel sim` parser's options and handler."""
    sim.description = ("Start the simulated panel for a layout (the real firmware core on a virtual board) "
                       "behind a pseudo-terminal. The pty's path is the first line on stdout; open it like a "
                       "serial port (e.g. latpanel info --port PATH); with --usbip the board is a USB device instead and the "
                       "first line is its usbip:// URL. Runs until SIGINT or SIGTERM (or "
                       "--duration), then writes the requested outputs. With --flash-file the board has a bootloader "
                       "whose logic (erase, write, verify, which image boots) runs on that file. In-process, "
                       "pyserial's URL sim://LAYOUT.json?baud=B&ber=P&drop=P&latency=S&seed=N&flash=PATH does the same.")
    sim.add_argument("--layout", required=True, metavar="FILE", type=layout_file,
                     help="the panel's layout file, or the name of a shipped layout (latpanel layout list)")
    sim.add_argument("--board-layout", metavar="FILE", type=layout_file,
                     help="the board's layout when it differs from the firmware's (default: the same file)")
    sim.add_argument("--flash-file", metavar="PATH",
                     help="keep the board's flash in PATH (created erased when missing: a board with a bootloader "
                          "and no application); firmware updates then run on it (default: no bootloader). With "
                          "--board stm32f4: the chip's whole 1 MB flash, created from --image when missing")
    sim.add_argument("--board", choices=("host", "stm32f4"), default="host",
                     help="host (default): the firmware core on the host port with a virtual board; stm32f4: the "
                          "real STM32F4 binaries (--image) on an emulated STM32F405 (Cortex-M4 emulation and "
                          "peripheral models), the light decoded from its drive pins")
    sim.add_argument("--image", metavar="FILE.bin",
                     help="with --board stm32f4: what the chip's flash holds at 0x08000000, as make firmware "
                          "BOARD=stm32f4 writes it (build/firmware/stm32f4-NAME/latpanel-full.bin)")
    link = sim.add_argument_group("link model")
    link.add_argument("--baud", type=number(int), default=0, metavar="B",
                      help="pace the link as an 8N1 UART at B baud, B/10 bytes per second (default 0: unpaced)")
    link.add_argument("--latency", type=number(float), default=0.0, metavar="S",
                      help="one-way link latency in seconds (default 0)")
    link.add_argument("--ber", type=probability, default=0.0, metavar="P",
                      help="bit-error rate: each data bit flips with probability P (default 0)")
    link.add_argument("--drop", type=probability, default=0.0, metavar="P",
                      help="each byte is lost with probability P (default 0)")
    link.add_argument("--seed", type=number(int), default=0, metavar="N", help="seed of the fault injection (default 0)")
    link.add_argument("--speed", type=number(float), default=1.0, metavar="X",
                      help="virtual seconds per wall-clock second; 0 runs as fast as possible (default 1)")
    link.add_argument("--duration", type=number(float), metavar="S",
                      help="stop after S seconds of virtual time (default: run until a signal)")
    out = sim.add_argument_group("outputs (written on exit)")
    out.add_argument("--snapshot", metavar="FILE.png",
                     help="picture of the panel at physical scale, cells filled with the perceived colours "
                          f"({formats_text(PICTURE)})")
    out.add_argument("--snapshot-every", type=number(int, positive=True), metavar="N",
                     help="also a picture every N refreshes, named by its refresh index R: FILE-RRRRRR.png "
                          "next to --snapshot (6 digits, e.g. panel-000120.png)")
    out.add_argument("--video", metavar="FILE",
                     help="the whole run as a video: .mp4 (mp4v), .avi (MJPG), or animated .png/.webp")
    out.add_argument("--video-fps", type=number(float, positive=True), default=30.0, metavar="FPS",
                     help="video frames per second of virtual time (default 30)")
    out.add_argument("--record", metavar="FILE.npz",
                     help="every perceived frame: frame_ids (-1 when none), cells (frames x cells x 3 uint8, "
                          "logical order), refresh, t_ns")
    out.add_argument("--scale", type=number(float, positive=True), default=2.0, metavar="PX_PER_MM",
                     help="picture scale in pixels per mm (default 2)")
    out.add_argument("--outlines", action="store_true", help="draw the cell outlines in pictures")
    out.add_argument("--no-modules", action="store_true", help="do not draw the module borders in pictures")
    out.add_argument("--beside-source", action="store_true",
                     help="show the last frame the host sent beside the perceived panel in pictures")
    live = sim.add_argument_group("live view")
    live.add_argument("--view", nargs="?", const="127.0.0.1", metavar="ADDR",
                      help="serve a live view of the panel to a browser at ADDR (HOST or HOST:PORT; default "
                           "127.0.0.1 and a free port); its URL is the second line on stdout")
    live.add_argument("--open", action="store_true", help="with --view: open the view in the default browser")
    usb = sim.add_argument_group("USB")
    from ..sim.usbip_export import DEFAULT_ADDRESS

    usb.add_argument("--usbip", nargs="?", const=DEFAULT_ADDRESS, metavar="HOST:PORT",
                     help="the board's link is its USB device (the firmware's USB core), served over USB/IP at "
                          f"HOST:PORT (default {DEFAULT_ADDRESS}, usbipd's port; port 0: a free one) instead of a pty; "
                          "the first line on stdout is its URL usbip://HOST:PORT/1-1 for --port, and on Linux "
                          "`usbip attach -r HOST -b 1-1` makes it a local USB device. The link model options do "
                          "not apply (the bus has full-speed timing)")
    sim.set_defaults(handler=_sim)


def _sim(args) -> int:
    import os

    from ..layout.load import load_layout

    from ..outputs import PICTURE, VIDEO, check_output, check_picture_size

    layout = load_layout(args.layout)  # UserError (exit 2) when missing or invalid
    if args.board_layout:
        load_layout(args.board_layout)
    if args.snapshot_every and not args.snapshot:
        raise UserError("--snapshot-every needs --snapshot FILE.png (the numbered files go next to it)")
    # every output is checked before the run: a run's pictures are never lost at its end
    if args.snapshot:
        check_output(args.snapshot, "--snapshot", PICTURE)
    if args.video:
        check_output(args.video, "--video", VIDEO)
    if args.record:
        check_output(args.record, "--record", (".npz",))
    if args.snapshot or args.video:
        pw, ph = layout.panel_mm
        k = 2 if args.beside_source else 1
        check_picture_size(k * pw * args.scale, ph * args.scale, f"--scale {args.scale:g}")
    if args.usbip is not None:
        from ..sim.usbip_export import parse_address

        parse_address(args.usbip)  # UserError (exit 2) before anything is built
        if args.baud or args.latency or args.ber or args.drop:
            raise UserError("--baud, --latency, --ber and --drop model the serial link; with --usbip the link is USB")
    panel = None
    if args.board == "stm32f4":
        if args.board_layout:
            raise UserError("--board-layout is for --board host (the emulated board is wired as --layout says)")
        from ..emu.panel import EmulatedPanel, read_image

        if args.image is None and not (args.flash_file and os.path.exists(args.flash_file)):
            raise UserError("--board stm32f4 needs --image FILE.bin (latpanel-full.bin) or an existing --flash-file")
        if args.image is not None:
            read_image(args.image)  # UserError (exit 2) for a missing or truncated image, before anything runs
        panel = EmulatedPanel(args.layout, args.image, flash_file=args.flash_file)
    elif args.image:
        raise UserError("--image is for --board stm32f4")
    elif args.flash_file:
        from ..sim.engine import check_flash_file

        check_flash_file(args.flash_file)  # UserError (exit 2) before anything is built

    from ..sim import output, pty
    from ..sim.link import NS, LinkConfig
    from ..sim.runner import SimRunner

    config = LinkConfig(baud=args.baud or None, latency_ns=int(round(args.latency * NS)), ber=args.ber,
                        drop=args.drop, seed=args.seed)
    pictures = None
    if args.snapshot or args.video:
        pictures = output.Pictures(layout, args.scale, args.outlines, not args.no_modules, args.beside_source)
    try:
        runner = SimRunner(args.layout, config, board_layout_path=args.board_layout, speed=args.speed,
                           tap_sent=1 if args.beside_source else False, flash_file=args.flash_file, panel=panel)
    except ValueError as exc:  # a board that does not fit the firmware (--board-layout)
        raise UserError(f"--board-layout: {exc}") from None
    except (OSError, RuntimeError) as exc:
        raise RuntimeFailure(f"cannot start the simulator: {exc}") from None
    recorder = video = None
    if args.record:
        recorder = output.Recorder()
        runner.add_observer(recorder)
    if args.snapshot_every:
        runner.add_observer(output.Snapshots(pictures, args.snapshot, args.snapshot_every))
    if args.video:
        video = output.Video(pictures, args.video, args.video_fps)
        runner.add_observer(video)

    def finish() -> None:
        if args.snapshot:
            output.write_png(args.snapshot, pictures.image(runner))
        if video is not None:
            video.close(runner)
        if recorder is not None:
            recorder.save(args.record)

    duration = None if args.duration is None else int(args.duration * NS)
    view = usbip = None
    announce = []
    try:
        if args.usbip is not None:
            from ..sim import usbip_export

            usbip, url = usbip_export.start(runner, args.usbip, report=True)
            announce.append(url)
        if args.view:
            view, url = _start_view(runner, layout, args.view)
            announce.append(url)
            if args.open:
                import webbrowser

                webbrowser.open(url)
        pty.run(runner, finish, duration, announce, use_pty=usbip is None)
    except RuntimeError as exc:
        raise RuntimeFailure(str(exc)) from None
    finally:
        if view is not None:
            view.stop()
        if usbip is not None:
            usbip.close()
        runner.close()
    return 0


def _start_view(runner, layout, address: str):
    """The live view (latpanel.sim.view) at HOST[:PORT]: (the view, its URL)."""
    from ..address import host_port

    try:
        host, port_number = host_port(address, 0)
    except ValueError:
        raise UserError(f"--view {address}: not HOST or HOST:PORT") from None
    try:
        from ..sim.view import View
    except ImportError as exc:  # aiohttp missing: a broken installation
        raise RuntimeFailure(f"--view needs aiohttp: {exc}") from None
    view = View(runner, layout, host, port_number)
    try:
        return view, view.start()
    except OSError as exc:
        raise RuntimeFailure(f"--view {address}: cannot listen: {exc.strerror or exc}") from None
