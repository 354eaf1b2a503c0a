"""The parts of the build pyproject.toml cannot say: the resampling kernel as a compiled extension,
and the repository's data folders copied into the package (latpanel/_data/) so that an installed
latpanel finds them (latpanel.resources). An editable install (a checkout) copies nothing: it reads
them where they are."""
import shutil
from pathlib import Path

from setuptools import Extension, setup
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent
# (folder, the files of it an installed package needs)
DATA = (
    ("hw_layouts", ("*.json", "schema/*.json")),
    ("firmware", ("components.json", "src/**/*.c", "src/**/*.h", "ports/host/*.c", "ports/host/*.h",
                  "ports/stm32f4/stm32f4_memory.ld")),
    ("simulator", ("*.c", "*.h")),
    ("demo", ("*.png", "*.jpg", "SOURCES.md")),   # the pictures `latpanel paper fig13` measures
)


class BuildWithData(build_py):
    def run(self):
        super().run()
        if getattr(self, "editable_mode", False):
            return
        target = Path(self.build_lib) / "latpanel" / "_data"
        shutil.rmtree(target, ignore_errors=True)
        for folder, patterns in DATA:
            for pattern in patterns:
                for src in sorted((ROOT / folder).glob(pattern)):
                    dst = target / src.relative_to(ROOT)
                    dst.parent.mkdir(parents=True, exist_ok=True)
                    shutil.copyfile(src, dst)


KERNEL = "host/latpanel/resample"
setup(
    cmdclass={"build_py": BuildWithData},
    ext_modules=[Extension("latpanel.resample._kernel",
                           [f"{KERNEL}/kernel.c", f"{KERNEL}/coverage.c", f"{KERNEL}/scene_means.c",
                            f"{KERNEL}/kernel_module.c"],
                           extra_compile_args=["-std=c11", "-O2"])],
)
