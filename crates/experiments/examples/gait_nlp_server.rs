//! Serves the biped's gait NLP (the transcription `cargo xtask optimize`
//! solves, at the default configuration) to another solver over stdin and
//! stdout, with its exact sparse derivatives, so that both solve the
//! identical NLP from the identical start (`scripts/ipopt_gait.py` drives
//! IPOPT with it and compares).
//!
//! One request per line; each reply is one line of numbers:
//! - `info`: `n m_e m_i nnz_jacobian nnz_hessian` (the Hessian's lower
//!   triangle, its elements summed);
//! - `bounds`: `lo` then `hi` on two lines (`inf` for an absent bound);
//! - `start NAME`: a start of the multi-start, by the first word of its
//!   label (`inverse`: the inverse-dynamics guess; `swing`: the swing foot
//!   raised 0.30 m, whose optimum is the best at 0.5 m/s);
//! - `jacobian_structure`, `hessian_structure`: rows, then columns, on two
//!   lines;
//! - `eval X...`: `f`, the gradient, the constraints (equalities, then
//!   inequalities as `<= 0`), the Jacobian values in its structure's order;
//! - `hess SIGMA Y... X...`: the lower-triangle Hessian values of `SIGMA f +
//!   Y'c` in its structure's order;
//! - `sqp NAME`: the SQP from that start with the default settings: status,
//!   iterations, objective, its own wall time in seconds;
//! - `stage1`: the whole of stage one as `cargo xtask optimize` runs it
//!   (the SQP from every start of the multi-start, in parallel, the best
//!   kept): the best start's status, iterations and objective, the wall
//!   time in seconds, then the best start's label;
//! - `clock`: the seconds spent computing the replies to `eval` and `hess`
//!   since the last `clock` (the compiled functions' share of another
//!   solver's time, without the pipe and the text), and how many there were.
//!
//! `cargo run --release -p experiments --example gait_nlp_server [-- SPEED]`

use std::collections::HashMap;
use std::io::{BufRead, Write};
use std::time::Instant;

use collocation::transcription::Transcription;
use collocation::{Evaluation, HessianElement, NlpProblem};
use experiments::config::Config;
use experiments::pipeline;

fn words<T: std::fmt::LowerExp>(v: &[T]) -> String {
    v.iter().map(|x| format!("{x:e}")).collect::<Vec<_>>().join(" ")
}

fn indices(v: &[usize]) -> String {
    v.iter().map(|x| x.to_string()).collect::<Vec<_>>().join(" ")
}

fn numbers(ws: &[&str]) -> Result<Vec<f64>, String> {
    ws.iter().map(|w| w.parse::<f64>().map_err(|e| format!("not a number: {w} ({e})"))).collect()
}

/// The Hessian's elements summed onto one lower-triangle pattern.
struct Pattern {
    rows: Vec<usize>,
    cols: Vec<usize>,
    /// Per element, per entry `(a, b)` of its dense block with `a >= b` in
    /// the full matrix: the slot in `rows`/`cols`.
    slots: Vec<Vec<(usize, usize)>>,
}

fn hessian_pattern(elements: &[Vec<usize>]) -> Pattern {
    let mut index: HashMap<(usize, usize), usize> = HashMap::new();
    let (mut rows, mut cols, mut slots) = (Vec::new(), Vec::new(), Vec::new());
    for vars in elements {
        let k = vars.len();
        let mut el = Vec::new();
        for a in 0..k {
            for b in 0..k {
                let (i, j) = (vars[a], vars[b]);
                if i < j {
                    continue;
                }
                let slot = *index.entry((i, j)).or_insert_with(|| {
                    rows.push(i);
                    cols.push(j);
                    rows.len() - 1
                });
                el.push((a * k + b, slot));
            }
        }
        slots.push(el);
    }
    Pattern { rows, cols, slots }
}

fn main() -> Result<(), String> {
    let speed: f64 = std::env::args().nth(1).map_or(Ok(0.5), |s| s.parse()).map_err(|e| format!("speed: {e}"))?;
    let cfg = Config::default();
    let robot = pipeline::robot(&cfg, speed, 0.0).map_err(|e| e.to_string())?;
    let settings = pipeline::transcription_settings(&cfg);
    let mut tr = Transcription::new(&robot, settings).map_err(|e| e.to_string())?;
    let starts: Vec<(String, Vec<f64>)> = pipeline::stage_one_starts(&robot, &cfg)
        .map_err(|e| e.to_string())?
        .into_iter()
        .map(|(name, guess)| tr.pack(&guess).map(|w| (name, w)).map_err(|e| e.to_string()))
        .collect::<Result<_, _>>()?;
    let (n, m_e, m_i) = (tr.num_variables(), tr.num_equalities(), tr.num_inequalities());
    let jac = tr.jacobian_structure();
    let elements = tr.hessian_structure();
    let pattern = hessian_pattern(&elements);
    let mut hel: Vec<HessianElement> =
        elements.iter().map(|v| HessianElement { vars: v.clone(), values: vec![0.0; v.len() * v.len()] }).collect();
    let mut ev = Evaluation::new(n, m_e + m_i, jac.len());
    let (mut evaluation_seconds, mut evaluations) = (0.0, 0usize);
    let stdin = std::io::stdin();
    let mut out = std::io::stdout().lock();
    for line in stdin.lock().lines() {
        let Ok(line) = line else { break };
        let ws: Vec<&str> = line.split_whitespace().collect();
        let Some((&verb, args)) = ws.split_first() else { continue };
        let start = |name: &str| {
            starts.iter().find(|(s, _)| s.starts_with(name)).map(|(_, w)| w.clone()).ok_or(format!("no start {name}"))
        };
        let reply: Result<String, String> = match verb {
            "info" => Ok(format!("{n} {m_e} {m_i} {} {}", jac.len(), pattern.rows.len())),
            "bounds" => {
                let (lo, hi) = tr.bounds();
                Ok(format!("{}\n{}", words(&lo), words(&hi)))
            }
            "start" => args.first().ok_or("start NAME".to_string()).and_then(|s| start(s)).map(|w: Vec<f64>| words(&w)),
            "jacobian_structure" => {
                let (r, c): (Vec<usize>, Vec<usize>) = jac.iter().copied().unzip();
                Ok(format!("{}\n{}", indices(&r), indices(&c)))
            }
            "hessian_structure" => Ok(format!("{}\n{}", indices(&pattern.rows), indices(&pattern.cols))),
            "eval" => numbers(args).map(|x| {
                let t0 = Instant::now();
                tr.evaluate(&x, &mut ev);
                evaluation_seconds += t0.elapsed().as_secs_f64();
                evaluations += 1;
                let mut v = vec![ev.objective];
                v.extend(&ev.gradient);
                v.extend(&ev.constraints);
                v.extend(&ev.jacobian);
                words(&v)
            }),
            "hess" => numbers(args).and_then(|v| {
                let m = m_e + m_i;
                if v.len() != 1 + m + n {
                    return Err(format!("hess SIGMA Y({m}) X({n}): {} numbers", v.len()));
                }
                let t0 = Instant::now();
                tr.hessian(&v[1 + m..], v[0], &v[1..1 + m], &mut hel);
                let mut h = vec![0.0; pattern.rows.len()];
                for (el, slots) in hel.iter().zip(&pattern.slots) {
                    for &(k, slot) in slots {
                        h[slot] += el.values[k];
                    }
                }
                evaluation_seconds += t0.elapsed().as_secs_f64();
                evaluations += 1;
                Ok(words(&h))
            }),
            "sqp" => args.first().ok_or("sqp NAME".to_string()).and_then(|s| start(s)).and_then(|w0| {
                let t0 = Instant::now();
                let sol = collocation::solve(&mut tr, &w0, &cfg.collocation.solver, &mut |_| true)
                    .map_err(|e| e.to_string())?;
                Ok(format!("{} {} {:e} {:e}", sol.status, sol.iterations, sol.objective, t0.elapsed().as_secs_f64()))
            }),
            "stage1" => {
                let t0 = Instant::now();
                pipeline::multi_start_collocation(&robot, &cfg).map_err(|e| e.to_string()).map(|one| {
                    let seconds = t0.elapsed().as_secs_f64();
                    let s = &one.sqp;
                    format!("{} {} {:e} {seconds:e} {}", s.status, s.iterations, s.objective, one.record.start)
                })
            }
            "clock" => {
                let reply = format!("{evaluation_seconds:e} {evaluations}");
                (evaluation_seconds, evaluations) = (0.0, 0);
                Ok(reply)
            }
            _ => Err(format!("unknown request {verb}")),
        };
        let text = reply.unwrap_or_else(|e| format!("error {e}"));
        writeln!(out, "{text}").map_err(|e| e.to_string())?;
        out.flush().map_err(|e| e.to_string())?;
    }
    Ok(())
}
