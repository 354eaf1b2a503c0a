"""Compiling C into a shared library in the user cache, once per content: what the simulator
library (one per layout) is built with, in a checkout and in an installed package alike.

The library's folder is named by a digest of everything the build reads: the compiler and flags,
each source file, every header in the include folders, the generated headers. The same inputs give
the same folder, so an unchanged build is found, not redone; a changed source or layout gives a new
one, so a stale library is never loaded. Builds of the same library at once (several `latpanel sim`
started together) wait for one another on a lock and then find it built.
"""
from __future__ import annotations

import fcntl
import hashlib
import os
import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from .errors import RuntimeFailure
from .user_cache import cache_root

FLAGS = ("-fPIC", "-O2", "-std=c11", "-Wall", "-Wextra")


def compiler() -> str:
    return os.environ.get("CC", "cc")


def _digest(cc: str, flags: tuple[str, ...], sources: list[Path], include: list[Path],
            generated: dict[str, str]) -> str:
    h = hashlib.sha256()
    h.update(repr((cc, flags)).encode())
    headers = sorted({p for d in include for p in d.glob("*.h")})
    for path in [*sources, *headers]:
        h.update(f"\0{path.name}\0".encode())
        h.update(path.read_bytes())
    for name in sorted(generated):
        h.update(f"\0generated {name}\0{generated[name]}".encode())
    return h.hexdigest()[:20]


def shared_library(name: str, sources: list[Path], include: list[Path], generated: dict[str, str], *,
                   what: str, strict: bool = False, jobs: int | None = None) -> Path:
    """<cache>/native/NAME-DIGEST/libNAME.so built from sources (with the include folders, and the
    generated headers written into a folder of their own first), or found there. strict adds
    -Werror (the project's own builds; a user's newer compiler may warn where ours did not).
    RuntimeFailure, naming `what`, when there is no compiler or the build fails."""
    cc = compiler()
    flags = FLAGS + (("-Werror",) if strict else ())
    missing = [str(p) for p in [*sources, *include] if not p.exists()]
    if missing:
        raise RuntimeFailure(f"building {what} failed: {missing[0]} is missing (a broken installation?)")
    out = cache_root() / "native" / f"{name}-{_digest(cc, flags, sources, include, generated)}"
    lib = out / f"lib{name}.so"
    if lib.is_file():
        return lib
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(out.parent / f".{out.name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if lib.is_file():  # another process built it while this one waited
            return lib
        if shutil.which(cc) is None:
            raise RuntimeFailure(f"building {what} needs a C compiler: {cc!r} is not installed "
                                 "(Debian: apt install gcc; or set CC)")
        if sys.stderr.isatty():
            print(f"latpanel: building {what} (once, into {out})", file=sys.stderr)
        work = out.with_name(out.name + f".tmp{os.getpid()}")
        shutil.rmtree(work, ignore_errors=True)
        (work / "generated").mkdir(parents=True)
        for header, text in generated.items():
            (work / "generated" / header).write_text(text, encoding="utf-8")
        inc = [f"-I{work / 'generated'}", *(f"-I{d}" for d in include)]

        def compile_one(k_source):
            k, source = k_source
            obj = work / f"{k:03d}-{source.stem}.o"
            r = subprocess.run([cc, *flags, *inc, "-c", str(source), "-o", str(obj)], capture_output=True, text=True)
            return obj, source, r

        with ThreadPoolExecutor(max_workers=jobs or min(8, os.cpu_count() or 1)) as pool:
            results = list(pool.map(compile_one, enumerate(sources)))
        for _, source, r in results:
            if r.returncode != 0:
                shutil.rmtree(work, ignore_errors=True)
                first = next((line for line in r.stderr.splitlines() if ": error:" in line),
                             (r.stderr.strip().splitlines() or [""])[0])
                raise RuntimeFailure(f"building {what} failed: {first or f'{cc} exited with {r.returncode}'}")
        r = subprocess.run([cc, "-shared", *flags, *(str(obj) for obj, _, _ in results), "-lm", "-o",
                            str(work / lib.name)], capture_output=True, text=True)
        if r.returncode != 0:
            shutil.rmtree(work, ignore_errors=True)
            raise RuntimeFailure(f"building {what} failed when linking: {r.stderr.strip().splitlines()[-1:]}")
        shutil.rmtree(out, ignore_errors=True)
        os.replace(work, out)  # whole: a library found in the cache is always complete
    return lib
