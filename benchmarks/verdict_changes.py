"""The claims whose verdict moved between two reports, as the Markdown table RESULTS.md keeps for each regeneration.

    python -m benchmarks.verdict_changes OLD_REPORT_DIR NEW_REPORT_DIR

Each directory holds a ``claims.csv`` (``sles_jax.reproduce``'s, one row per test). A claim is listed where its
raw or final verdict differs, or where it is in one report only; the ``why`` column is left for the reader, who
explains each flip from the two reports' readings and values.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from sles_jax.engine import results
from sles_jax.engine.config import ConfigError


def first_tests(report_dir: Path) -> dict[str, dict]:
    """Per claim, in the report's order: its first test's row (which carries the claim's verdicts)."""
    path = Path(report_dir) / "claims.csv"
    if not path.is_file():
        raise ConfigError(f"{str(report_dir)!r} holds no claims.csv: give a report directory of sles_jax.reproduce")
    out: dict[str, dict] = {}
    for row in results.read_csv(path):
        out.setdefault(row["claim"], row)
    return out


def measured(row: dict | None) -> str:
    if row is None:
        return "-"
    if row["value"] == "":
        return f"unmeasurable ({row['reason']})" if row["reason"] else "-"
    return f"{float(row['value']):.3g} [{float(row['low']):.3g}, {float(row['high']):.3g}]"


def verdicts(row: dict | None) -> str:
    return "-" if row is None else f"{row['claim_raw']} / {row['claim_verdict']}"


def table(old: dict[str, dict], new: dict[str, dict]) -> list[str]:
    rows = ["| claim | before raw / verdict | now raw / verdict | first test, before | first test, now | why |",
            "|---|---|---|---|---|---|"]
    for claim in [*new, *(c for c in old if c not in new)]:
        a, b = old.get(claim), new.get(claim)
        if verdicts(a) != verdicts(b):
            rows.append(f"| {claim} | {verdicts(a)} | {verdicts(b)} | {measured(a)} | {measured(b)} | |")
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("old", type=Path)
    p.add_argument("new", type=Path)
    args = p.parse_args(argv)
    try:
        old, new = first_tests(args.old), first_tests(args.new)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print("\n".join(table(old, new)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
