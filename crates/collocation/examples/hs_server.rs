//! Serves the Hock-Schittkowski collection of the SQP's tests to another
//! solver, over stdin and stdout, so that both solve the same problems with
//! the same exact derivatives (`scripts/ipopt_hock_schittkowski.py` drives
//! IPOPT with it and compares).
//!
//! One request per line, words separated by spaces; each reply is one line
//! of numbers (or names) separated by spaces:
//! - `list`: the problems, with their copies (`hs006`, `hs006 x1e3`, ...) as
//!   `name:scale:weight` words;
//! - `open NAME SCALE WEIGHT`: makes it the current problem; replies
//!   `n m_e m_i f*`, then `lo`, `hi` and `x0` on three more lines
//!   (`inf` for an absent bound);
//! - `eval X...`: `f`, the gradient, the constraints (equalities, then
//!   inequalities as `<= 0`) and the dense Jacobian, row-major;
//! - `hess SIGMA Y... X...`: the dense Hessian of `SIGMA f + Y'c`, row-major;
//! - `sqp`: the SQP from the start with default settings: its status, its
//!   iterations and its objective;
//! - `locals`: the local minima other than the published optimum that the
//!   SQP is known to reach, as `name:f` words.
//!
//! `cargo run --release -p collocation --example hs_server`

#[allow(dead_code)]
#[path = "../tests/hs/mod.rs"]
mod hs;

use std::io::{BufRead, Write};

use collocation::{HessianElement, NlpProblem, SqpSettings, solve};
use hs::{Copy, Hs, LOCAL, Nlp, SCALED};

/// The current problem, behind the one interface the requests need.
trait Served {
    fn header(&self) -> Vec<String>;
    fn num_variables(&self) -> usize;
    fn eval(&mut self, x: &[f64]) -> Vec<f64>;
    fn hess(&mut self, sigma: f64, y: &[f64], x: &[f64]) -> Vec<f64>;
    fn sqp(&mut self) -> String;
}

struct Instance<P, const N: usize> {
    nlp: Nlp<P, N>,
    copy: Copy,
}

fn open<P: Hs<N> + 'static, const N: usize>(copy: Copy) -> Box<dyn Served> {
    Box::new(Instance::<P, N> { nlp: Nlp::new(copy), copy })
}

fn words(v: &[f64]) -> String {
    v.iter().map(|x| format!("{x:e}")).collect::<Vec<_>>().join(" ")
}

impl<P: Hs<N>, const N: usize> Served for Instance<P, N> {
    fn header(&self) -> Vec<String> {
        let (lo, hi) = self.nlp.bounds();
        let x0: Vec<f64> = P::x0().iter().map(|v| v * self.copy.scale).collect();
        vec![
            format!("{N} {} {} {:e}", P::M_E, P::M_I, P::f_star() * self.copy.weight),
            words(&lo),
            words(&hi),
            words(&x0),
        ]
    }

    fn num_variables(&self) -> usize {
        N
    }

    fn eval(&mut self, x: &[f64]) -> Vec<f64> {
        let (f, g, c, j) = self.nlp.derivatives(x);
        [vec![f], g, c, j].concat()
    }

    fn hess(&mut self, sigma: f64, y: &[f64], x: &[f64]) -> Vec<f64> {
        let mut el = vec![HessianElement { vars: (0..N).collect(), values: vec![0.0; N * N] }];
        self.nlp.hessian(x, sigma, y, &mut el);
        el.swap_remove(0).values
    }

    fn sqp(&mut self) -> String {
        let x0: Vec<f64> = P::x0().iter().map(|v| v * self.copy.scale).collect();
        // one solver for all problems (through the trait object), not one compiled per problem
        let problem: &mut dyn NlpProblem = &mut self.nlp;
        match solve(problem, &x0, &SqpSettings::default(), &mut |_| true) {
            Ok(s) => format!("{} {} {:e}", s.status, s.iterations, s.objective),
            Err(e) => format!("error {e}"),
        }
    }
}

const PROBLEMS: &[(&str, fn(Copy) -> Box<dyn Served>)] = collection!(open);

fn numbers(ws: &[&str]) -> Result<Vec<f64>, String> {
    ws.iter().map(|w| w.parse::<f64>().map_err(|e| format!("not a number: {w} ({e})"))).collect()
}

fn reply(current: &mut Option<Box<dyn Served>>, line: &str) -> Result<Vec<String>, String> {
    let ws: Vec<&str> = line.split_whitespace().collect();
    let Some((&verb, args)) = ws.split_first() else { return Ok(vec![]) };
    let open_one = "no problem is open".to_string();
    match verb {
        "list" => {
            let mut names = Vec::new();
            for (name, _) in PROBLEMS {
                names.push(format!("{name}:1:1"));
                if SCALED.contains(name) {
                    names.extend([format!("{name}:1e3:1"), format!("{name}:1:1e8"), format!("{name}:1:1e-6")]);
                }
            }
            Ok(vec![names.join(" ")])
        }
        "open" => {
            let [name, scale, weight] = args else { return Err("open NAME SCALE WEIGHT".into()) };
            let (_, make) = PROBLEMS.iter().find(|(n, _)| n == name).ok_or(format!("no problem {name}"))?;
            let v = numbers(&[scale, weight])?;
            let served = make(Copy { scale: v[0], weight: v[1] });
            let head = served.header();
            *current = Some(served);
            Ok(head)
        }
        "eval" => {
            let p = current.as_mut().ok_or(open_one)?;
            Ok(vec![words(&p.eval(&numbers(args)?))])
        }
        "hess" => {
            let p = current.as_mut().ok_or(open_one)?;
            let v = numbers(args)?;
            let n = p.num_variables();
            let m = v.len().checked_sub(1 + n).ok_or("hess SIGMA Y... X...")?;
            Ok(vec![words(&p.hess(v[0], &v[1..1 + m], &v[1 + m..]))])
        }
        "sqp" => Ok(vec![current.as_mut().ok_or(open_one)?.sqp()]),
        "locals" => Ok(vec![LOCAL.iter().map(|(n, f)| format!("{n}:{f:e}")).collect::<Vec<_>>().join(" ")]),
        _ => Err(format!("unknown request {verb}")),
    }
}

fn main() {
    let stdin = std::io::stdin();
    let mut out = std::io::stdout().lock();
    let mut current = None;
    for line in stdin.lock().lines() {
        let Ok(line) = line else { break };
        let lines = reply(&mut current, &line).unwrap_or_else(|e| vec![format!("error {e}")]);
        for l in lines {
            let _ = writeln!(out, "{l}");
        }
        let _ = out.flush();
    }
}
