"""What every benchmark shares: best-of-k timing and the figure/reference/ratio record."""
from __future__ import annotations

import json
import time


def best_of(fn, repeat: int = 3) -> float:
    """Fastest of `repeat` wall-clock runs of fn(), in seconds (the least disturbed one)."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def record(name: str, value: float, unit: str, reference: str, reference_value: float,
           ratio: float) -> dict:
    return {"name": name, "value": value, "unit": unit, "reference": reference,
            "reference_value": reference_value, "ratio": ratio}


def emit(records: list[dict], as_json: bool) -> None:
    if as_json:
        print(json.dumps(records if len(records) > 1 else records[0]))
        return
    for r in records:
        print(f"{r['name']}: {r['value']:.4g} {r['unit']}  |  {r['reference']}: "
              f"{r['reference_value']:.4g}  |  ratio {r['ratio']:.3g}")
