"""The release check (`make release-check`, part of `make test`): latpanel as a user gets it.

Builds the wheel from the checkout, installs it with pipx into a fresh, private pipx home (its own
virtualenv, dependencies pinned by requirements.lock), and then, in an empty folder outside the
checkout with a private cache folder, runs the installed `latpanel`: --version, `layout list`,
`layout check` of a shipped layout by name, a `sim` on a pty with a `stream` to it, and a
`stream` to a sim:// URL. It checks that the installed package, not the checkout, answered, and
that nothing was written into the installed package (the simulator library goes to the cache).
Exit status 0 when all of it holds, 1 with the failing step's output otherwise.
"""
from __future__ import annotations

import json
import os
import select
import subprocess
import sys
import tempfile
import urllib.request
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


class Failed(Exception):
    pass


def run(step: str, cmd: list[str], **kwargs) -> subprocess.CompletedProcess:
    print(f"release check: {step}", flush=True)
    r = subprocess.run(cmd, capture_output=True, text=True, **kwargs)
    if r.returncode != 0:
        raise Failed(f"{step}: exit {r.returncode}\n$ {' '.join(cmd)}\n{r.stdout}{r.stderr}")
    return r


def files_under(folder: Path) -> set[Path]:
    return {p for p in folder.rglob("*") if p.is_file() and "__pycache__" not in p.parts}


def main() -> int:
    with tempfile.TemporaryDirectory(prefix="latpanel-release-") as tmp_name:
        tmp = Path(tmp_name)
        dist, work, cache = tmp / "dist", tmp / "work", tmp / "cache"
        work.mkdir()
        env = {k: v for k, v in os.environ.items() if not k.startswith(("PIPX_", "VIRTUAL_ENV", "PYTHONPATH"))}
        env.update(PIPX_HOME=str(tmp / "pipx"), PIPX_BIN_DIR=str(tmp / "bin"), PIPX_MAN_DIR=str(tmp / "man"),
                   LATPANEL_CACHE_DIR=str(cache), PATH=f"{tmp / 'bin'}{os.pathsep}{env.get('PATH', '')}")
        try:
            run("build the wheel", [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation",
                                    str(ROOT), "-w", str(dist)], cwd=tmp, env=env)
            wheel = next(dist.glob("latpanel-*.whl"))
            run(f"pipx install {wheel.name}", [sys.executable, "-m", "pipx", "install", "--python", sys.executable,
                                              f"--pip-args=-q -c {ROOT / 'requirements.lock'}", str(wheel)],
                cwd=work, env=env)
            latpanel = str(tmp / "bin" / "latpanel")
            venv_python = next((tmp / "pipx" / "venvs" / "latpanel" / "bin").glob("python*"))
            where = run("find the installed package", [str(venv_python), "-c",
                                                        "import latpanel; print(latpanel.__file__)"],
                        cwd=work, env=env).stdout.strip()
            package = Path(where).parent
            if ROOT in package.parents:
                raise Failed(f"the installed latpanel is the checkout's ({where})")
            before = files_under(package)

            version = run("latpanel --version", [latpanel, "--version"], cwd=work, env=env).stdout
            if not version.startswith("latpanel "):
                raise Failed(f"--version printed {version!r}")
            listed = run("latpanel layout list", [latpanel, "layout", "list"], cwd=work, env=env).stdout
            if "quad1024" not in listed or str(ROOT) in listed:
                raise Failed(f"layout list does not show the installed quad1024:\n{listed}")
            checked = run("latpanel layout check quad1024", [latpanel, "layout", "check", "quad1024"],
                          cwd=work, env=env).stdout
            if "1024" not in checked:
                raise Failed(f"layout check quad1024 printed:\n{checked}")

            run("the emulator's C part builds from the installed sources",
                [str(venv_python), "-c", "from latpanel.emu.native import library; library()"], cwd=work, env=env)
            if not list((cache / "native").glob("lpemu-*/liblpemu.so")):
                raise Failed(f"no emulator library in the cache folder {cache / 'native'}")

            print("release check: latpanel sim --layout hex256 --view, its page, and a stream to its pty", flush=True)
            sim = subprocess.Popen([latpanel, "sim", "--layout", "hex256", "--duration", "120", "--view"], cwd=work,
                                   env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            try:
                ready, _, _ = select.select([sim.stdout], [], [], 120)
                if not ready:
                    raise Failed("latpanel sim printed no pty path within 120 s")
                pty = sim.stdout.readline().strip()
                if not pty.startswith("/dev/"):
                    raise Failed(f"latpanel sim printed {pty!r}, not a pty: {sim.stderr.read() if sim.poll() else ''}")
                url = sim.stdout.readline().strip()  # printed right after the pty's path
                with urllib.request.urlopen(url, timeout=30) as page, \
                        urllib.request.urlopen(url + "view.js", timeout=30) as script:
                    if b"<canvas" not in page.read() or b"WebSocket" not in script.read():
                        raise Failed(f"the view at {url} is not the page and its script")
                shown = run("latpanel stream pattern:bars to the sim's pty",
                            [latpanel, "stream", "pattern:bars", "--port", pty, "--layout", "hex256", "--frames", "1",
                             "--keep", "--json"], cwd=work, env=env).stdout
                if json.loads(shown)["frames_shown"] != 1:
                    raise Failed(f"the stream to the pty did not show its frame:\n{shown}")
            finally:
                sim.terminate()
                try:
                    sim.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    sim.kill()
            shown = run("latpanel stream pattern:gradient --port sim://quad1024",
                        [latpanel, "stream", "pattern:gradient", "--port", "sim://quad1024", "--layout", "quad1024",
                         "--frames", "1", "--keep", "--json"], cwd=work, env=env).stdout
            if json.loads(shown)["frames_shown"] != 1:
                raise Failed(f"the stream to sim://quad1024 did not show its frame:\n{shown}")
            # the per-cell pattern: the scene kernel compiled into the wheel, its sample points cached
            shown = run("latpanel stream pattern:checkerboard-perspective --port sim://quad1024",
                        [latpanel, "stream", "pattern:checkerboard-perspective", "--port", "sim://quad1024",
                         "--layout", "quad1024", "--frames", "1", "--keep", "--json"], cwd=work, env=env).stdout
            if json.loads(shown)["frames_shown"] != 1:
                raise Failed(f"pattern:checkerboard-perspective did not show its frame:\n{shown}")
            if not list((cache / "cell_samples").glob("*.npz")):
                raise Failed(f"pattern:checkerboard-perspective left no sample points in {cache / 'cell_samples'}")

            paper = tmp / "paper"
            done = run("latpanel paper fig9 fig13 at a small size, Fig. 13's pictures from the package",
                       [latpanel, "paper", "fig9", "fig13", "-o", str(paper), "--size", "32", "--max-spp", "4",
                        "--fig13-size", "128", "--fig13-cells", "64", "--json"], cwd=work, env=env).stdout
            rows = json.loads((paper / "fig13.json").read_text())["rows"]
            pictures = {r["picture"] for r in rows}
            if not {"astronaut", "chelsea", "coffee", "rocket", "zoneplate"} <= pictures:
                raise Failed(f"fig13 did not measure the shipped pictures: {sorted(pictures)}\n{done}")
            if not (paper / "index.html").is_file() or not (paper / "fig9.png").is_file():
                raise Failed(f"latpanel paper wrote no index.html or fig9.png: {sorted(p.name for p in paper.iterdir())}")

            written = files_under(package) - before
            if written:
                raise Failed(f"files were written into the installed package: {sorted(map(str, written))[:5]}")
            if not list((cache / "native").glob("lpsim-*/liblpsim.so")):
                raise Failed(f"no simulator library in the cache folder {cache / 'native'}")
            if list(work.iterdir()):
                raise Failed(f"files were left in the working folder: {sorted(p.name for p in work.iterdir())}")
        except Failed as exc:
            print(f"release check: FAILED: {exc}", file=sys.stderr)
            return 1
        except StopIteration:
            print("release check: FAILED: no wheel or no pipx virtualenv was made", file=sys.stderr)
            return 1
    print("release check: passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
