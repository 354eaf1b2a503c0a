"""Output files, one rule for every command: checked before any work starts, written whole or not at all.

- The format is the name's extension, from a fixed set per option (its help names them); a name with
  no extension or another one is refused before work (UserError, exit 2).
- A missing folder is created (as `mkdir -p`) before work; a folder that cannot be created or written
  in, or a name that is a folder, is refused before work (UserError, exit 2).
- Files are written under a temporary name in the same folder and then renamed over the target, so a
  failed or interrupted write leaves the previous file as it was and never a half-written one. A write
  that fails while working is a RuntimeFailure (exit 1).
- Pictures are at most MAX_PICTURE_PX on either side (a 16384 x 16384 RGB picture is 768 MiB).
"""
from __future__ import annotations

import os
from pathlib import Path

from .errors import RuntimeFailure, UserError

PICTURE = (".png", ".jpg", ".jpeg")
VIDEO = (".mp4", ".avi", ".png", ".webp")  # mp4v, MJPG, animated PNG / WebP
MAX_PICTURE_PX = 16384


def formats_text(formats) -> str:
    """(".png", ".jpg") -> ".png or .jpg", for messages and help texts."""
    return formats[0] if len(formats) == 1 else ", ".join(formats[:-1]) + " or " + formats[-1]


def check_output(path, option: str, formats=None, *, exclusive: bool = False) -> Path:
    """The output path, checked as the module says; `option` names it in messages ("-o", "--snapshot").
    formats: the extensions accepted (lower case, with the dot), or None for any name.
    exclusive: an existing file is refused (the caller offers --force)."""
    p = Path(path)
    where = f"{option} {path}"
    if formats is not None and p.suffix.lower() not in formats:
        got = f"cannot write {p.suffix}" if p.suffix else "no extension"
        raise UserError(f"{where}: {got}; name it {formats_text(formats)} (the extension sets the format)")
    if p.is_dir():
        raise UserError(f"{where}: is a folder; give a file name")
    if exclusive and p.exists():
        raise UserError(f"{where}: exists; use --force to overwrite it")
    folder = p.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"{where}: cannot create the folder {folder}: {exc.strerror}") from None
    try:
        probe = _temporary(p)
        os.close(os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
        os.unlink(probe)
    except OSError as exc:
        raise UserError(f"{where}: cannot write in {folder}: {exc.strerror}") from None
    return p


def check_picture_size(width: float, height: float, what: str) -> None:
    """UserError unless a width x height picture is at least 1 px and at most MAX_PICTURE_PX a side."""
    w, h = round(width), round(height)
    if max(w, h) > MAX_PICTURE_PX:
        raise UserError(f"{what}: the picture would be {w} x {h} px, larger than {MAX_PICTURE_PX} px a side")
    if min(w, h) < 1:
        raise UserError(f"{what}: the picture would be {w} x {h} px, smaller than 1 px")


def _temporary(p: Path) -> Path:
    return p.with_name(f".{p.name}.{os.getpid()}.{os.urandom(4).hex()}.tmp")


def write_bytes(path, data: bytes, *, exclusive: bool = False) -> None:
    """data into path through a temporary file and a rename; exclusive: never over an existing file."""
    p = Path(path)
    tmp = _temporary(p)
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        if exclusive:
            os.link(tmp, p)  # fails when p appeared meanwhile: nothing is overwritten
        else:
            os.replace(tmp, p)
    except FileExistsError:
        raise UserError(f"{path} exists; use --force to overwrite it") from None
    except OSError as exc:
        raise RuntimeFailure(f"cannot write {path}: {exc.strerror}") from None
    finally:
        try:
            os.unlink(tmp)
        except OSError:
            pass


def write_text(path, text: str, *, exclusive: bool = False) -> None:
    write_bytes(path, text.encode("utf-8"), exclusive=exclusive)


def write_picture(path, image_bgr) -> None:
    """A BGR uint8 image as PNG or JPEG, by the name's extension (check_output has checked it)."""
    import cv2

    ext = Path(path).suffix.lower()
    ok, data = cv2.imencode(ext if ext in PICTURE else ".png", image_bgr)
    if not ok:
        raise RuntimeFailure(f"cannot encode {path} as {ext or 'png'}")
    write_bytes(path, data.tobytes())
