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
