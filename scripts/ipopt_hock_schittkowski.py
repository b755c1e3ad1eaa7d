#!/usr/bin/env python3
"""IPOPT and the SQP side by side on the Hock-Schittkowski collection of
crates/collocation/tests/hs, with the same exact derivatives (served by the
`hs_server` example of the collocation crate).

    python3 -m venv .venv && .venv/bin/pip install numpy cyipopt
    (cyipopt builds against Debian's coinor-libipopt-dev, liblapack-dev, libblas-dev)
    .venv/bin/python scripts/ipopt_hock_schittkowski.py [--json OUT]

Both solvers start from the standard start with their default options
(IPOPT: tol 1e-8, mumps). A solve counts as solved when its status is a
success (SQP: converged or acceptable; IPOPT: Solve_Succeeded or
Solved_To_Acceptable_Level) at the published optimum or at a local minimum
the collection lists, within 1e-5 relative to max(weight, |f*|).
"""
import argparse
import json
import statistics
import sys

import numpy as np
import cyipopt

from nlp_client import PipedNlp, Server, floats
from results_json import write_json

INF = 2e19


class Hs(PipedNlp):
    """One problem of the collection: a dense Jacobian and Hessian."""

    def __init__(self, server, n, m):
        super().__init__(server, n, m)

    def jacobianstructure(self):
        return (np.repeat(np.arange(self.m), self.n), np.tile(np.arange(self.n), self.m))

    def hessianstructure(self):
        return np.tril_indices(self.n)

    def hessian(self, x, lagrange, obj_factor):
        h = self.hessian_reply(x, lagrange, obj_factor).reshape(self.n, self.n)
        return h[np.tril_indices(self.n)]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", help="write the table as JSON here")
    args = ap.parse_args()
    s = Server("collocation", "hs_server")
    local = {w.split(":")[0]: float(w.split(":")[1]) for w in s.ask("locals")[0].split()}
    rows = []
    for word in s.ask("list")[0].split():
        name, scale, weight = word.split(":")
        head = s.ask(f"open {name} {scale} {weight}", 4)
        n, m_e, m_i, f_star = head[0].split()
        n, m_e, m_i, f_star = int(n), int(m_e), int(m_i), float(f_star)
        lo, hi, x0 = (np.clip(floats(h), -INF, INF) for h in head[1:])
        w = float(weight)
        targets = [f_star] + ([local[name] * w] if name in local and scale == "1" else [])

        def at_optimum(f):
            return any(abs(f - t) <= 1e-5 * max(w, abs(t)) for t in targets)

        status, its, f = s.ask("sqp")[0].split()
        sqp = {"status": status, "iterations": int(its), "objective": float(f)}
        sqp["solved"] = status in ("converged", "acceptable") and at_optimum(sqp["objective"])
        m = m_e + m_i
        hs = Hs(s, n, m)
        nlp = cyipopt.Problem(n=n, m=m, problem_obj=hs, lb=lo, ub=hi,
                              cl=np.concatenate([np.zeros(m_e), -INF * np.ones(m_i)]), cu=np.zeros(m))
        nlp.add_option("print_level", 0)
        nlp.add_option("sb", "yes")
        x, info = nlp.solve(x0)
        ip = {"status": info["status_msg"].decode() if isinstance(info["status_msg"], bytes) else str(info["status_msg"]),
              "code": int(info["status"]), "iterations": hs.iterations, "objective": float(info["obj_val"])}
        ip["solved"] = ip["code"] in (0, 1) and at_optimum(ip["objective"])
        label = name + ("" if scale == "1" and weight == "1" else f" x{scale}" if scale != "1" else f" f{weight}")
        rows.append({"problem": label, "f_star": f_star, "sqp": sqp, "ipopt": ip})
        print(f"{label:<14} sqp {sqp['status']:<18} {sqp['iterations']:>4}  {'ok ' if sqp['solved'] else 'NO '}"
              f"  ipopt {ip['code']:>3} {ip['iterations']:>4}  {'ok' if ip['solved'] else 'NO'}", flush=True)
    both = [r for r in rows if r["sqp"]["solved"] and r["ipopt"]["solved"]]
    ratios = [r["sqp"]["iterations"] / max(r["ipopt"]["iterations"], 1) for r in both]
    summary = {
        "problems": len(rows),
        "sqp_solved": sum(r["sqp"]["solved"] for r in rows),
        "ipopt_solved": sum(r["ipopt"]["solved"] for r in rows),
        "sqp_median_iterations": statistics.median(r["sqp"]["iterations"] for r in rows if r["sqp"]["solved"]),
        "ipopt_median_iterations": statistics.median(r["ipopt"]["iterations"] for r in rows if r["ipopt"]["solved"]),
        "both_solved": len(both),
        "median_iteration_ratio_sqp_over_ipopt": statistics.median(ratios) if ratios else None,
        "ipopt": cyipopt.IPOPT_VERSION if hasattr(cyipopt, "IPOPT_VERSION") else None,
    }
    print(json.dumps(summary, indent=1))
    if args.json:
        write_json(args.json, {"summary": summary, "rows": rows})


if __name__ == "__main__":
    sys.exit(main())
