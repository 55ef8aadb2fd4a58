"""Measure snapopt sweep on the 1000-point family: 1 vs 2 LocalCluster workers, the per-task
overhead, and whether the records equal an in-process loop's.

    python examples/studies/measure_scaling.py [--count 1000] [--repeat 1] [--out DIR]

The variants run interleaved in one process (1 worker, 2 workers, repeated), each on a cluster
started beforehand, so cluster start-up is reported apart. Overhead per task =
(elapsed x workers - sum of the tasks' own wall times) / points: the time a worker is not
inside a task (dispatch, results, the table writes). Prints a JSON report.
"""
import argparse
import json
import os
import shutil
import statistics
import tempfile
import time

from snapopt import study as study_mod
from snapopt import sweep


def family(count):
    return study_mod.study_from_dict({"study": {"name": "family", "model": "paper", "motion": "walk", "seed": 0},
                                      "perturb": {"deg": 5.0, "count": count}}, source="<family>")


def run(st, workers, out):
    from dask.distributed import Client, LocalCluster
    t = time.perf_counter()
    with sweep.dask_client(workers=workers) as c:
        startup = time.perf_counter() - t
        res = sweep.run_study(st, out, client=c, quiet=True, summary=False)
    recs = res["records"]
    task = sum(r["wall_time_s"] for r in recs)
    return {"workers": workers, "startup_s": startup, "elapsed_s": res["wall_s"],
            "task_wall_sum_s": task, "overhead_per_task_s": (res["wall_s"] * workers - task) / len(recs),
            "median_solve_s": statistics.median(r["solve_time_s"] for r in recs if r["solve_time_s"] is not None),
            "median_task_wall_s": statistics.median(r["wall_time_s"] for r in recs),
            "feasible": sum(bool(r["feasible"]) for r in recs), "n": len(recs),
            "loadavg": os.getloadavg(), "records": recs}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--count", type=int, default=1000)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--loop", action="store_true", help="also solve the points in a plain loop (no Dask)")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2], help="the cluster sizes, in order")
    a = ap.parse_args()
    st = family(a.count)
    tmp = tempfile.mkdtemp()
    report = {"date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "points": st.n_points,
              "cores": sweep.usable_cores(), "loadavg_start": os.getloadavg(), "runs": []}
    ref = None
    if a.loop:
        t = time.perf_counter()
        ref = [sweep.solve_point(st, p) for p in st.points()]
        report["loop_s"] = time.perf_counter() - t
    for _ in range(a.repeat):
        for w in a.workers:
            out = os.path.join(tmp, f"w{w}")
            shutil.rmtree(out, ignore_errors=True)
            os.makedirs(out)
            r = run(st, w, out)
            recs = r.pop("records")
            strip = [{k: v for k, v in x.items() if k not in sweep.RUN_FIELDS} for x in recs]
            if ref is None:
                ref = recs
            r["same_records"] = strip == [{k: v for k, v in x.items() if k not in sweep.RUN_FIELDS} for x in ref]
            report["runs"].append(r)
            print(json.dumps(r), flush=True)
    one = [r["elapsed_s"] for r in report["runs"] if r["workers"] == 1]
    two = [r["elapsed_s"] for r in report["runs"] if r["workers"] == 2]
    if one and two:
        report["speedup_2_over_1"] = [x / y for x, y in zip(one, two)]
    report["loadavg_end"] = os.getloadavg()
    print(json.dumps({k: v for k, v in report.items() if k != "runs"}, indent=1))
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
