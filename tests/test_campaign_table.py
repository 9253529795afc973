"""The campaign's CSV tables (runs/campaign/common.Table): rows are never lost between
scripts that run at once."""
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(__file__), os.pardir, "runs", "campaign"))
import common  # noqa: E402


def test_two_scripts_keep_each_others_rows(tmp_path):
    # A sweep and an import, each holding the table it read at its start: the second one's
    # write must not bring back its stale copy of a row the first changed, nor drop a row
    # the first added (the loss that once reverted the paper point's row).
    path = str(tmp_path / "t.csv")
    cols, key = ["study", "eps", "wall_s"], ["study", "eps"]
    common.Table(path, cols, key).put({"study": "paper", "eps": 1.0, "wall_s": 10})
    sweep = common.Table(path, cols, key)  # read now, written much later
    importer = common.Table(path, cols, key)
    importer.put({"study": "paper", "eps": 1.0, "wall_s": 4746})  # a corrected row
    sweep.put({"study": "series", "eps": 2.0, "wall_s": 362})  # the sweep's next point
    rows = {(r["study"], r["eps"]): r["wall_s"] for r in common.Table(path, cols, key).rows}
    assert rows == {("paper", "1"): "4746", ("series", "2"): "362"}, rows
    assert common.Table(path, cols, key).find(study="series", eps=2.0)["wall_s"] == "362"


def test_a_point_that_later_meets_the_rule_replaces_its_capped_row(tmp_path):
    # A provisional (or capped) row is "paper-not-reached"; the finished point is "paper":
    # the same point, one row.  Another rule (gatol) is another row.
    path = str(tmp_path / "t.csv")
    cols, key = ["t", "delta", "gtol_rule", "U"], ["t", "delta", "gtol_rule"]
    tab = common.Table(path, cols, key)
    tab.put({"t": 0.3, "delta": 3.18, "gtol_rule": "paper-not-reached", "U": 1.0})
    tab.put({"t": 0.3, "delta": 3.18, "gtol_rule": "gatol1e-06", "U": 3.0})
    tab.put({"t": 0.3, "delta": 3.18, "gtol_rule": "paper", "U": 2.0})
    rows = sorted((r["gtol_rule"], r["U"]) for r in common.Table(path, cols, key).rows)
    assert rows == [("gatol1e-06", "3"), ("paper", "2")], rows
    annuli = common.Table(str(tmp_path / "a.csv"), cols + ["r"], key + ["r"])
    annuli.replace([{"t": 0.3, "delta": 3.18, "gtol_rule": "paper-not-reached", "r": r} for r in (1, 2)], by=key)
    annuli.replace([{"t": 0.3, "delta": 3.18, "gtol_rule": "paper", "r": r} for r in (1, 2)], by=key)
    assert [r["gtol_rule"] for r in annuli.rows] == ["paper", "paper"]
