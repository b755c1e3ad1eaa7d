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
import subprocess
import sys

import numpy as np
import cyipopt

INF = 2e19


class Server:
    def __init__(self):
        self.p = subprocess.Popen(
            ["cargo", "run", "--release", "--quiet", "-p", "collocation", "--example", "hs_server"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, bufsize=1)

    def ask(self, line, lines=1):
        self.p.stdin.write(line + "\n")
        out = [self.p.stdout.readline().strip() for _ in range(lines)]
        for o in out:
            if o.startswith("error"):
                raise RuntimeError(o)
        return out


def floats(line):
    return np.array([float(w) for w in line.split()]) if line else np.zeros(0)


class Hs:
    """One problem of the collection as a cyipopt problem."""

    def __init__(self, server, n, m_e, m_i):
        self.s, self.n, self.m_e, self.m = server, n, m_e, m_e + m_i
        self.iterations = 0
        self._x, self._v = None, None

    def _eval(self, x):
        if self._x is None or not np.array_equal(x, self._x):
            self._x = np.array(x)
            self._v = floats(self.s.ask("eval " + " ".join(repr(float(v)) for v in x))[0])
        return self._v

    def objective(self, x):
        return self._eval(x)[0]

    def gradient(self, x):
        return self._eval(x)[1:1 + self.n]

    def constraints(self, x):
        v = self._eval(x)
        return v[1 + self.n:1 + self.n + self.m]

    def jacobianstructure(self):
        return (np.repeat(np.arange(self.m), self.n), np.tile(np.arange(self.n), self.m))

    def jacobian(self, x):
        return self._eval(x)[1 + self.n + self.m:]

    def hessianstructure(self):
        return np.tril_indices(self.n)

    def hessian(self, x, lagrange, obj_factor):
        words = [repr(float(obj_factor))] + [repr(float(v)) for v in lagrange] + [repr(float(v)) for v in x]
        h = floats(self.s.ask("hess " + " ".join(words))[0]).reshape(self.n, self.n)
        r, c = np.tril_indices(self.n)
        return h[r, c]

    def intermediate(self, alg_mod, iter_count, *args):
        self.iterations = iter_count
        return True


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", help="write the table as JSON here")
    args = ap.parse_args()
    s = Server()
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
        hs = Hs(s, n, m_e, m_i)
        m = m_e + m_i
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
        with open(args.json + ".tmp", "w") as fh:
            json.dump({"schema_version": 1, "summary": summary, "rows": rows}, fh, indent=1)
        import os
        os.replace(args.json + ".tmp", args.json)


if __name__ == "__main__":
    sys.exit(main())
