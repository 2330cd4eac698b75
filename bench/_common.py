"""Shared by the benchmarks: one-core pinning, a results table, JSON output."""

from __future__ import annotations

import json
import os
import platform
from pathlib import Path

RESULTS = Path(__file__).parent / "results"


def pin_to_one_core() -> int:
    """Run on one core (the figures are per core); returns the core used."""
    core = sorted(os.sched_getaffinity(0))[-1]
    os.sched_setaffinity(0, {core})
    return core


def report(name: str, rows: list[dict], notes: dict | None = None) -> None:
    """Print ``rows`` as a table and write them with machine facts to bench/results/NAME.json."""
    keys = list(rows[0])
    widths = [max(len(k), *(len(_fmt(r[k])) for r in rows)) for k in keys]
    print("  ".join(k.ljust(w) for k, w in zip(keys, widths)))
    for row in rows:
        print("  ".join(_fmt(row[k]).ljust(w) for k, w in zip(keys, widths)))
    RESULTS.mkdir(exist_ok=True)
    facts = {"machine": platform.node(), "cpu": platform.processor() or platform.machine(),
             "cores_available": os.cpu_count(), "python": platform.python_version()}
    out = RESULTS / f"{name}.json"
    out.write_text(json.dumps({"rows": rows, "notes": notes or {}, "machine": facts}, indent=2))
    print(f"-> {out}")


def _fmt(value: object) -> str:
    return f"{value:,.2f}" if isinstance(value, float) else str(value)
