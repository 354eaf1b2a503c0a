"""Prints a target's sources or include folders from components.json, for make (firmware.mk):

    python3 firmware/components.py TARGET sources|include

Standard library only: make runs it with the system's python3, before any virtualenv exists.
"""
import json
import sys
from pathlib import Path


def main(argv: list[str]) -> int:
    spec = json.loads((Path(__file__).resolve().parent / "components.json").read_text(encoding="utf-8"))
    if len(argv) != 2 or argv[0] not in spec["targets"] or argv[1] not in ("sources", "include"):
        print(f"usage: components.py {{{','.join(spec['targets'])}}} sources|include", file=sys.stderr)
        return 2
    out: list[str] = []
    for component in spec["targets"][argv[0]]:
        out += [p for p in spec["components"][component][argv[1]] if p not in out]
    print(" ".join(out))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
