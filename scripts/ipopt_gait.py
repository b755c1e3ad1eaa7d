#!/usr/bin/env python3
"""IPOPT and the SQP side by side on the biped's gait NLP: the transcription
`cargo xtask optimize` solves (default configuration), served with its exact
sparse derivatives by the `gait_nlp_server` example of the experiments crate,
from the same start.

    .venv/bin/python scripts/ipopt_gait.py [--speed 0.5] [--start swing] [--repeat 3]

(the venv as in scripts/ipopt_hock_schittkowski.py). IPOPT runs with its
default options; its time is reported without the function evaluations
(which cross a pipe here): IPOPT's own "Total CPU secs in IPOPT (w/o function
evaluations)". The SQP's time is its wall time inside the server, function
evaluations included. Medians of --repeat runs.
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

from nlp_client import PipedNlp, Server, floats, ints, write_json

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
    x, info = nlp.solve(x0)
    text = open(log).read()
    os.unlink(log)
    m = re.search(r"Total CPU secs in IPOPT \(w/o function evaluations\)\s*=\s*([0-9.]+)", text)
    return {"status": int(info["status"]), "iterations": g.iterations, "objective": float(info["obj_val"]),
            "seconds_without_evaluations": float(m.group(1)) if m else None,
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
        runs.append({"sqp": sqp, "ipopt": ipopt_once(s, a.start)})
        print(json.dumps(runs[-1]), flush=True)
    med = lambda xs: statistics.median(xs)
    summary = {
        "speed": a.speed, "start": a.start, "repeat": a.repeat,
        "sqp": {"status": runs[0]["sqp"]["status"], "iterations": runs[0]["sqp"]["iterations"],
                "objective": runs[0]["sqp"]["objective"], "median_seconds": med([r["sqp"]["seconds"] for r in runs])},
        "ipopt": {"status": runs[0]["ipopt"]["status"], "iterations": runs[0]["ipopt"]["iterations"],
                  "objective": runs[0]["ipopt"]["objective"],
                  "median_seconds_without_evaluations": med([r["ipopt"]["seconds_without_evaluations"] for r in runs])},
    }
    print(json.dumps(summary, indent=1))
    if a.json:
        write_json(a.json, {"summary": summary, "runs": runs})


if __name__ == "__main__":
    sys.exit(main())
