"""The client side of the NLP servers (the `hs_server` example of the
collocation crate, the `gait_nlp_server` example of the experiments crate):
a server process spoken to one line at a time, and the cyipopt callbacks
that ask it for values and derivatives. Used by ipopt_hock_schittkowski.py
and ipopt_gait.py."""
import subprocess

import numpy as np


class Server:
    """A `cargo run --release --quiet -p PACKAGE --example NAME -- ARGS` process."""

    def __init__(self, package, example, *args):
        self.p = subprocess.Popen(
            ["cargo", "run", "--release", "--quiet", "-p", package, "--example", example, "--", *map(str, args)],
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


def ints(line):
    return np.array([int(w) for w in line.split()], dtype=int) if line else np.zeros(0, dtype=int)


def numbers(*vectors):
    return " ".join(repr(float(v)) for vec in vectors for v in np.atleast_1d(vec))


class PipedNlp:
    """cyipopt's problem object over a server: `eval X` answers f, the
    gradient, the constraints and the Jacobian values, cached per point;
    `intermediate` keeps IPOPT's iteration count."""

    def __init__(self, server, n, m):
        self.s, self.n, self.m = server, n, m
        self.iterations = 0
        self._x, self._v = None, None

    def _eval(self, x):
        if self._x is None or not np.array_equal(x, self._x):
            self._x = np.array(x)
            self._v = floats(self.s.ask("eval " + numbers(x))[0])
        return self._v

    def objective(self, x):
        return self._eval(x)[0]

    def gradient(self, x):
        return self._eval(x)[1:1 + self.n]

    def constraints(self, x):
        return self._eval(x)[1 + self.n:1 + self.n + self.m]

    def jacobian(self, x):
        return self._eval(x)[1 + self.n + self.m:]

    def hessian_reply(self, x, lagrange, obj_factor):
        return floats(self.s.ask("hess " + numbers(obj_factor, lagrange, x))[0])

    def intermediate(self, alg_mod, iter_count, *args):
        self.iterations = iter_count
        return True
