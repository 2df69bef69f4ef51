"""``benchmarks/verdict_changes.py``: which claims moved between two reports' claims.csv, from rows written here."""
from benchmarks import verdict_changes
from sles_jax.engine import results


def _report(path, claims):
    path.mkdir()
    rows = [{"claim": c, "claim_raw": raw, "claim_verdict": final, "test": t, "value": v, "low": v - 1 if v != "" else "",
             "high": v + 1 if v != "" else "", "reason": "" if v != "" else "no such run"}
            for c, raw, final, t, v in claims]
    results.write_csv(path / "claims.csv", rows)
    return path


def test_lists_the_claims_whose_raw_or_final_verdict_moved_or_that_one_report_lacks(tmp_path, capsys):
    old = _report(tmp_path / "old", [("a", "agrees", "agrees", "t1", 2.0), ("a", "agrees", "agrees", "t2", 9.0),
                                     ("b", "agrees", "undecided", "t", 1.0), ("c", "undecided", "undecided", "t", 0.5),
                                     ("gone", "agrees", "agrees", "t", 1.0)])
    new = _report(tmp_path / "new", [("a", "agrees", "agrees", "t1", 3.0), ("b", "agrees", "agrees", "t", 1.5),
                                     ("c", "undecided", "undecided", "t", ""), ("added", "disagrees", "disagrees", "t", -4.0)])
    assert verdict_changes.main([str(old), str(new)]) == 0
    lines = capsys.readouterr().out.splitlines()[2:]
    assert lines == ["| b | agrees / undecided | agrees / agrees | 1 [0, 2] | 1.5 [0.5, 2.5] | |",
                     "| added | - | disagrees / disagrees | - | -4 [-5, -3] | |",
                     "| gone | agrees / agrees | - | 1 [0, 2] | - | |"]


def test_a_directory_without_claims_csv_is_one_line_and_exit_2(tmp_path, capsys):
    assert verdict_changes.main([str(tmp_path), str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "holds no claims.csv" in err and "Traceback" not in err
