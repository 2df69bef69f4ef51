"""Tests of our own decided with the report's machinery (``claims.judge``), as a benchmark writes and prints them."""
from __future__ import annotations

from pathlib import Path

from sles_jax.engine import results


def write_and_print(decided: list, path: Path, units: str) -> list[dict]:
    """One row per test of the decided claims into ``path`` (csv) and a line each on stdout; ``units``: what
    a test's units are ("attempts", "seeds")."""
    rows = [{"check": r.claim.id, "test": t.label, "a": t.a, "b": t.b, "difference": t.interval.value,
             "low": t.interval.low, "high": t.interval.high, "units": t.units, "raw": t.verdict,
             "holm": t.adjusted, "robustness": r.robustness, "final": r.final, "device": results.device_description()}
            for r in decided for t in r.tests]
    results.write_csv(path, rows)
    width = max(len(r["check"]) for r in rows)
    for r in rows:
        print(f"{r['check']:<{width}} A {r['a']:9.3f}  B {r['b']:9.3f}  A - B = {r['difference']:+9.3f} "
              f"[{r['low']:+.3f}, {r['high']:+.3f}]  {r['units']} {units}  raw {r['raw']}, final {r['final']}")
    return rows
