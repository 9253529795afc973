"""Resident memory of a process tree over time: ``python benchmarks/rss_watch.py PID OUT.jsonl [SECONDS]``.

Every SECONDS (default 1) one JSON line: the time, and the resident size of each
descendant of PID that runs Python (the MPI ranks), until PID ends.  Phases are told
apart by the run's own log lines, timestamped beside it (benchmarks/scale_bigrun.sh).
"""
import json
import os
import sys
import time


def children(pid):
    out = []
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as fh:
            kids = [int(k) for k in fh.read().split()]
    except OSError:
        return out
    for k in kids:
        out.append(k)
        out += children(k)
    return out


def rss(pid):
    try:
        with open(f"/proc/{pid}/status") as fh:
            fields = dict(ln.split(":", 1) for ln in fh if ":" in ln)
        if "python" not in fields.get("Name", ""):
            return None
        return int(fields["VmRSS"].split()[0]) * 1024
    except (OSError, KeyError, ValueError):
        return None


def main(pid, out, dt):
    with open(out, "a") as fh:
        while os.path.exists(f"/proc/{pid}"):
            sizes = {k: r for k in children(pid) if (r := rss(k)) is not None}
            fh.write(json.dumps({"t": time.time(), "rss": sizes}) + "\n")
            fh.flush()
            time.sleep(dt)


if __name__ == "__main__":
    main(int(sys.argv[1]), sys.argv[2], float(sys.argv[3]) if len(sys.argv) > 3 else 1.0)
