"""The numbers docs/notes/campaign.md's "What remains" quotes about the series' extrapolation
(its block ``extrapolation``, which report.py rebuilds), printed from the committed fig2.csv by
report.py's own models.

    .venv/bin/python runs/campaign/extrapolation.py
"""
import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import report  # noqa: E402


def main():
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args()  # no options: --help, or refuse
    f2 = report.read("fig2.csv")
    by = report.best_depth(report.depth_check(f2)[1])  # the remaining table's depth
    print("\n".join(report.extrapolation_lines(report.extrapolation(f2, report.read("probes.csv"), by))))


if __name__ == "__main__":
    main()
