"""The numbers campaign.md's "What remains" quotes about the series' extrapolation, from the
committed fig2.csv through report.py's own models: the deepest chi^-1 = 39 point by the pooled
depth fit, the factor a slope 0.2 steeper makes there, and the estimate with a third term,
n = n0 (eps/chi)^p (chi^-1)^q.

    .venv/bin/python runs/campaign/extrapolation.py
"""
import math
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import fig2  # noqa: E402
import report  # noqa: E402


def main():
    import numpy as np

    f2 = report.read("fig2.csv")
    n0, p = report.depth_model(f2)
    spi = report.cost_model(f2, [r for r in report.read("probes.csv") if r["study"] == "fig2"])[0][300.0]
    pts = report._depth_points(f2)
    mid = math.exp(sum(math.log(x) for x, _ in pts) / len(pts))
    deep = min(x for x, _ in pts)
    x39 = fig2.series_epsilons(39)[-1] * 39
    n = n0 * x39 ** p
    print(f"pooled fit n = {n0:.3g} (eps/chi)^{p:.3f} over {len(pts)} points; {spi:.4f} s per iteration")
    print(f"chi^-1 = 39 ends at eps/chi = {x39:.3g}, {deep / x39:.0f}x below the deepest measured ({deep:.3g}): "
          f"{n:,.0f} iterations, {n * spi / 3600:.1f} h; a slope 0.2 steeper about eps/chi = {mid:.2g}: "
          f"{(mid / x39) ** 0.2:.2f}x")
    rows = [r for r in f2 if report._depth_points([r])]
    A = np.array([[1.0, math.log(float(r["epsilon"]) * float(r["chi_inv"])), math.log(float(r["chi_inv"]))]
                  for r in rows])
    c, *_ = np.linalg.lstsq(A, np.log([float(r["iterations"]) for r in rows]), rcond=None)
    two = three = 0.0
    for _, _, ci, _, _, todo in report.todo_points(f2, "series"):
        two += sum(spi * n0 * (e * ci) ** p for e in todo) / 3600
        three += sum(spi * math.exp(c[0] + c[1] * math.log(e * ci) + c[2] * math.log(ci)) for e in todo) / 3600
    print(f"with a chi^-1 term: p = {c[1]:.3f}, q = {c[2]:.3f}; the series left {two:.1f} h (pooled) "
          f"against {three:.1f} h (with q)")


if __name__ == "__main__":
    main()
