#!/usr/bin/env python3
"""IPOPT and the SQP side by side on the biped's gait NLP: the transcription
`cargo xtask optimize` solves (default configuration), served with its exact
sparse derivatives by the `gait_nlp_server` example of the experiments crate,
from the same start.

    .venv/bin/python scripts/ipopt_gait.py [--speed 0.5] [--start swing] [--repeat 3]

(the venv as in scripts/ipopt_hock_schittkowski.py). IPOPT runs with its
default options; its time is reported without the function evaluations
(which cross a pipe here): IPOPT's own "Total CPU secs in IPOPT (w/o function
evaluations)", and with them as compiled functions: that plus the time the
server spent computing its `eval` and `hess` replies (the same compiled
Rust the SQP calls, without the pipe and the text). The SQP's time is its
wall time inside the server, function evaluations included, from the one
start and for the whole of stage one (every start of the multi-start in
parallel, the best kept, as `cargo xtask optimize` runs it). Medians of
--repeat runs; each ratio is the median of the ratios of one run.
"""
import argparse
import json
import os
import re
import statistics
import sys
import tempfile

import numpy as np
import cyipopt

from nlp_client import PipedNlp, Server, floats, ints
from results_json import write_json

INF = 2e19


class Gait(PipedNlp):
    """The gait NLP: sparse structures as the server gives them."""

    def __init__(self, s):
        n, m_e, m_i, _, _ = (int(w) for w in s.ask("info")[0].split())
        super().__init__(s, n, m_e + m_i)
        self.m_e = m_e
        self.jac = tuple(ints(line) for line in s.ask("jacobian_structure", 2))
        self.hes = tuple(ints(line) for line in s.ask("hessian_structure", 2))

    def jacobianstructure(self):
        return self.jac

    def hessianstructure(self):
        return self.hes

    def hessian(self, x, lagrange, obj_factor):
        return self.hessian_reply(x, lagrange, obj_factor)


def ipopt_once(s, start):
    g = Gait(s)
    lo, hi = (np.clip(floats(l), -INF, INF) for l in s.ask("bounds", 2))
    x0 = floats(s.ask(f"start {start}")[0])
    nlp = cyipopt.Problem(n=g.n, m=g.m, problem_obj=g, lb=lo, ub=hi,
                          cl=np.concatenate([np.zeros(g.m_e), -INF * np.ones(g.m - g.m_e)]), cu=np.zeros(g.m))
    log = tempfile.NamedTemporaryFile(suffix=".txt", delete=False).name
    nlp.add_option("print_level", 0)
    nlp.add_option("sb", "yes")
    nlp.add_option("output_file", log)
    nlp.add_option("file_print_level", 3)
    nlp.add_option("print_timing_statistics", "yes")
    s.ask("clock")
    x, info = nlp.solve(x0)
    evaluation_seconds, evaluations = s.ask("clock")[0].split()
    text = open(log).read()
    os.unlink(log)
    m = re.search(r"Total CPU secs in IPOPT \(w/o function evaluations\)\s*=\s*([0-9.]+)", text)
    if m is None:
        raise RuntimeError("IPOPT printed no timing statistics")
    own = float(m.group(1))
    return {"status": int(info["status"]), "iterations": g.iterations, "objective": float(info["obj_val"]),
            "seconds_without_evaluations": own,
            "evaluation_seconds": float(evaluation_seconds), "evaluation_requests": int(evaluations),
            "seconds_with_compiled_evaluations": own + float(evaluation_seconds),
            "max_violation": float(np.max(np.concatenate([np.abs(info["g"][:g.m_e]),
                                                           np.maximum(info["g"][g.m_e:], 0)])))}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--speed", type=float, default=0.5)
    ap.add_argument("--start", default="swing")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json")
    a = ap.parse_args()
    s = Server("experiments", "gait_nlp_server", a.speed)
    runs = []
    for _ in range(a.repeat):
        status, its, f, sec = s.ask(f"sqp {a.start}")[0].split()
        sqp = {"status": status, "iterations": int(its), "objective": float(f), "seconds": float(sec)}
        status, its, f, sec, label = s.ask("stage1")[0].split(maxsplit=4)
        stage1 = {"status": status, "iterations": int(its), "objective": float(f), "seconds": float(sec),
                  "best_start": label}
        runs.append({"sqp": sqp, "stage1": stage1, "ipopt": ipopt_once(s, a.start)})
        print(json.dumps(runs[-1]), flush=True)
    med = lambda xs: statistics.median(xs)
    summary = {
        "speed": a.speed, "start": a.start, "repeat": a.repeat,
        "sqp": {"status": runs[0]["sqp"]["status"], "iterations": runs[0]["sqp"]["iterations"],
                "objective": runs[0]["sqp"]["objective"], "median_seconds": med([r["sqp"]["seconds"] for r in runs])},
        "stage1": {"status": runs[0]["stage1"]["status"], "iterations": runs[0]["stage1"]["iterations"],
                   "objective": runs[0]["stage1"]["objective"], "best_start": runs[0]["stage1"]["best_start"],
                   "median_seconds": med([r["stage1"]["seconds"] for r in runs])},
        "ipopt": {"status": runs[0]["ipopt"]["status"], "iterations": runs[0]["ipopt"]["iterations"],
                  "objective": runs[0]["ipopt"]["objective"],
                  "evaluation_requests": runs[0]["ipopt"]["evaluation_requests"],
                  "median_seconds_without_evaluations": med([r["ipopt"]["seconds_without_evaluations"] for r in runs]),
                  "median_seconds_with_compiled_evaluations":
                      med([r["ipopt"]["seconds_with_compiled_evaluations"] for r in runs])},
        "median_ratio": {
            f"ipopt_{w}_to_{b}": med([r["ipopt"][f"seconds_{w}"] / r[b]["seconds"] for r in runs])
            for w in ("without_evaluations", "with_compiled_evaluations") for b in ("sqp", "stage1")},
    }
    print(json.dumps(summary, indent=1))
    if a.json:
        write_json(a.json, {"summary": summary, "runs": runs})


if __name__ == "__main__":
    sys.exit(main())
