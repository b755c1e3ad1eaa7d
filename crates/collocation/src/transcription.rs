//! The transcription of a periodic hybrid trajectory (section 2.2, eqs. 6-12)
//! into an [`NlpProblem`].
//!
//! A period has `M` phases. Phase `p` lasts `T_p` (a decision variable),
//! divided into `N_p` uniform intervals of `dt_p = T_p / N_p`; its nodes are
//! `x_{p,0..N_p}` and its controls `u_{p,0..N_p-1}` (held on each interval).
//!
//! * Dynamics: `x_{p,k+1} = F(x_{p,k}, u_{p,k}, dt_p)`, RK4 with
//!   `substeps` steps per interval ([`hybrid_core::Rk4`]).
//! * Events (eqs. 10-12): `g(x_{p,N_p}) = 0`, the impact inequalities
//!   `e(x_{p,N_p}) <= 0`, and `H(x_{p,N_p}) = x_{p+1,0}` (the last phase wraps
//!   to the first: eq. 11).
//! * Path inequalities `b(x_{p,k}, u_{p,k}) <= 0` on every interval, node
//!   inequalities `s(x_{p,k}) <= 0` on the interior nodes `k = 1..N_p-1`,
//!   bounds on every node's state, every control and every duration.
//! * Cost (eqs. 8-9, docs/model.md section 6): with `T = sum_p T_p`,
//!   `J = 1/(1 - exp(-beta T)) [ sum_{p,k} exp(-beta t_{p,k}) l(x_{p,k}, u_{p,k}, dt_p)
//!   + sum_p exp(-beta tau_p) phi(x_{p,N_p}) ]`, where `l` is the discounted
//!   running cost integrated over the interval by the RK4 stages, `t_{p,k}`
//!   the interval's start and `tau_p` the end of phase `p`. With `beta = 0`
//!   the factor is dropped and `J` is the cost of one period.
//!
//! Variables are ordered phase by phase (states of all nodes, then controls),
//! the durations last. Equalities: all defects, then per phase the guard and
//! the reset continuity; inequalities: path, node, impact. Derivatives are
//! exact: the Jacobian from the RK4 tangent sweep and the event derivatives,
//! the Hessian of the Lagrangian as one element per interval (over
//! `x_k, u_k, T_1..T_M`: the contracted RK4 second derivatives, the discount
//! factor's dependence on the durations, the path and node constraints) and
//! one per event (over `x_N, T_1..T_M`).

use nalgebra::{SMatrix, SVector};
use rayon::prelude::*;

use hybrid_core::{
    HessianBlocks, HybridSystem, OptimalControlProblem, Rk4, StageWeights, StepData, StepHessian, events,
};

use crate::Error;
use crate::nlp::{Evaluation, HessianElement, NlpProblem};

/// Options of the transcription.
#[derive(Debug, Clone, PartialEq)]
pub struct TranscriptionSettings<const NX: usize, const NU: usize> {
    /// Intervals of each phase (M = the length).
    pub intervals: Vec<usize>,
    /// RK4 steps per interval.
    pub substeps: usize,
    /// Bounds of each phase's duration \[s\].
    pub duration_bounds: Vec<(f64, f64)>,
    /// Lower state bounds at every node.
    pub state_lower: SVector<f64, NX>,
    /// Upper state bounds at every node.
    pub state_upper: SVector<f64, NX>,
    /// Lower control bounds.
    pub control_lower: SVector<f64, NU>,
    /// Upper control bounds.
    pub control_upper: SVector<f64, NU>,
    /// Typical state magnitudes (variable scaling).
    pub state_scale: SVector<f64, NX>,
    /// Typical control magnitudes (variable scaling).
    pub control_scale: SVector<f64, NU>,
    /// Evaluate the intervals in parallel (rayon).
    pub parallel: bool,
}

impl<const NX: usize, const NU: usize> TranscriptionSettings<NX, NU> {
    /// One phase of `n` intervals, no bounds, unit scales.
    pub fn single_phase(n: usize, substeps: usize, duration: (f64, f64)) -> Self {
        Self {
            intervals: vec![n],
            substeps,
            duration_bounds: vec![duration],
            state_lower: SVector::repeat(f64::NEG_INFINITY),
            state_upper: SVector::repeat(f64::INFINITY),
            control_lower: SVector::repeat(f64::NEG_INFINITY),
            control_upper: SVector::repeat(f64::INFINITY),
            state_scale: SVector::repeat(1.0),
            control_scale: SVector::repeat(1.0),
            parallel: false,
        }
    }

    /// Checks the settings, naming the bad field.
    pub fn validate(&self) -> Result<(), Error> {
        let bad = |s: String| Err(Error::Transcription(s));
        if self.intervals.is_empty() || self.intervals.contains(&0) {
            return bad("every phase needs at least one interval".into());
        }
        if self.duration_bounds.len() != self.intervals.len() {
            return bad("one duration bound pair per phase is needed".into());
        }
        for (p, (lo, hi)) in self.duration_bounds.iter().enumerate() {
            if !(lo.is_finite() && hi.is_finite() && *lo > 0.0 && lo <= hi) {
                return bad(format!("duration bounds of phase {p} must satisfy 0 < lo <= hi, got [{lo}, {hi}]"));
            }
        }
        if self.substeps == 0 {
            return bad("substeps must be >= 1".into());
        }
        for i in 0..NX {
            if !(self.state_lower[i] <= self.state_upper[i]) {
                return bad(format!("state bound {i} is inverted: [{}, {}]", self.state_lower[i], self.state_upper[i]));
            }
            if !(self.state_scale[i] > 0.0 && self.state_scale[i].is_finite()) {
                return bad(format!("state scale {i} must be positive"));
            }
        }
        for i in 0..NU {
            if !(self.control_lower[i] <= self.control_upper[i]) {
                return bad(format!(
                    "control bound {i} is inverted: [{}, {}]",
                    self.control_lower[i], self.control_upper[i]
                ));
            }
            if !(self.control_scale[i] > 0.0 && self.control_scale[i].is_finite()) {
                return bad(format!("control scale {i} must be positive"));
            }
        }
        Ok(())
    }
}

/// One phase of a periodic trajectory.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Phase<const NX: usize, const NU: usize> {
    /// Nodes `x_0..x_N` (x_N is the pre-event state).
    pub states: Vec<SVector<f64, NX>>,
    /// Controls `u_0..u_{N-1}`.
    pub controls: Vec<SVector<f64, NU>>,
    /// Duration \[s\].
    pub duration: f64,
}

/// A periodic hybrid trajectory: phases separated by events.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PeriodicTrajectory<const NX: usize, const NU: usize> {
    /// The phases in order; the reset after the last one leads to the first.
    pub phases: Vec<Phase<NX, NU>>,
}

impl<const NX: usize, const NU: usize> PeriodicTrajectory<NX, NU> {
    /// The period.
    pub fn period(&self) -> f64 {
        self.phases.iter().map(|p| p.duration).sum()
    }

    /// The one-phase trajectory on a grid of `grid` uniform steps (a multiple
    /// of its intervals), the starting trajectory of DDP: each interval's
    /// control held over its grid steps, the states integrated from the
    /// interval's start by RK4 with `substeps` substeps per grid step; the
    /// last state is the trajectory's pre-impact state. Returns the states
    /// `x_0..x_grid`, the controls and the grid step.
    #[allow(clippy::type_complexity)]
    pub fn resample<Sys: HybridSystem<NX, NU>>(
        &self,
        sys: &Sys,
        grid: usize,
        substeps: usize,
    ) -> Result<(Vec<SVector<f64, NX>>, Vec<SVector<f64, NU>>, f64), Error> {
        let [ph] = &self.phases[..] else {
            return Err(Error::Dimension {
                what: "phases of a trajectory to resample",
                expected: 1,
                got: self.phases.len(),
            });
        };
        let n = ph.controls.len();
        if n == 0 || ph.states.len() != n + 1 || !grid.is_multiple_of(n) || substeps == 0 {
            return Err(Error::Structure(format!(
                "resampling {n} intervals ({} states) onto {grid} grid steps with {substeps} substeps: the grid must \
                 be a positive multiple of the intervals, with N + 1 states and at least one substep",
                ph.states.len()
            )));
        }
        let per = grid / n;
        let dt = ph.duration / grid as f64;
        let rk4 = Rk4::new(substeps);
        let mut xs = Vec::with_capacity(grid + 1);
        let mut us = Vec::with_capacity(grid);
        for k in 0..n {
            let mut x = ph.states[k];
            for _ in 0..per {
                xs.push(x);
                us.push(ph.controls[k]);
                x = rk4.step_state(sys, &x, &ph.controls[k], dt);
            }
        }
        xs.push(ph.states[n]);
        Ok((xs, us, dt))
    }
}

struct IntervalSlot<const NX: usize, const NU: usize> {
    phase: usize,
    k: usize,
    data: StepData<NX, NU>,
}

/// The NLP of a periodic trajectory of `sys`.
pub struct Transcription<'a, Sys, const NX: usize, const NU: usize> {
    sys: &'a Sys,
    set: TranscriptionSettings<NX, NU>,
    rk4: Rk4,
    phase_offset: Vec<usize>,
    n: usize,
    n_path: usize,
    n_node: usize,
    n_imp: usize,
    rows: Rows,
    slots: Vec<IntervalSlot<NX, NU>>,
    last_w: Option<Vec<f64>>,
}

struct Rows {
    defects: usize,
    events: usize,
    path: usize,
    node: usize,
    impact: usize,
    m_e: usize,
    m_i: usize,
}

impl<'a, Sys: OptimalControlProblem<NX, NU>, const NX: usize, const NU: usize> Transcription<'a, Sys, NX, NU> {
    /// The transcription of `sys` with `settings`.
    pub fn new(sys: &'a Sys, settings: TranscriptionSettings<NX, NU>) -> Result<Self, Error> {
        settings.validate()?;
        let mut phase_offset = Vec::new();
        let mut off = 0;
        for &n in &settings.intervals {
            phase_offset.push(off);
            off += (n + 1) * NX + n * NU;
        }
        let nphase = settings.intervals.len();
        let n = off + nphase;
        let n_path = sys.num_path_constraints();
        let n_node = sys.num_node_constraints();
        let n_imp = sys.num_impact_constraints();
        let total_int: usize = settings.intervals.iter().sum();
        let interior: usize = settings.intervals.iter().map(|n| n - 1).sum();
        let defects = 0;
        let events = total_int * NX;
        let m_e = events + nphase * (1 + NX);
        let path = m_e;
        let node = path + total_int * n_path;
        let impact = node + interior * n_node;
        let m_i = impact + nphase * n_imp - m_e;
        let rk4 = Rk4::new(settings.substeps);
        let mut slots = Vec::new();
        for (p, &np) in settings.intervals.iter().enumerate() {
            for k in 0..np {
                slots.push(IntervalSlot { phase: p, k, data: rk4.create_data() });
            }
        }
        Ok(Self {
            sys,
            rk4,
            phase_offset,
            n,
            n_path,
            n_node,
            n_imp,
            rows: Rows { defects, events, path, node, impact, m_e, m_i },
            slots,
            last_w: None,
            set: settings,
        })
    }

    /// Number of phases.
    pub fn num_phases(&self) -> usize {
        self.set.intervals.len()
    }

    fn xi(&self, p: usize, k: usize) -> usize {
        self.phase_offset[p] + k * NX
    }
    fn ui(&self, p: usize, k: usize) -> usize {
        self.phase_offset[p] + (self.set.intervals[p] + 1) * NX + k * NU
    }
    fn ti(&self, p: usize) -> usize {
        self.n - self.num_phases() + p
    }
    fn x_at(&self, w: &[f64], p: usize, k: usize) -> SVector<f64, NX> {
        let i = self.xi(p, k);
        SVector::from_fn(|r, _| w[i + r])
    }
    fn u_at(&self, w: &[f64], p: usize, k: usize) -> SVector<f64, NU> {
        let i = self.ui(p, k);
        SVector::from_fn(|r, _| w[i + r])
    }

    /// Packs a trajectory into the NLP's variable vector.
    pub fn pack(&self, t: &PeriodicTrajectory<NX, NU>) -> Result<Vec<f64>, Error> {
        if t.phases.len() != self.num_phases() {
            return Err(Error::Dimension { what: "phases", expected: self.num_phases(), got: t.phases.len() });
        }
        let mut w = vec![0.0; self.n];
        for (p, ph) in t.phases.iter().enumerate() {
            let np = self.set.intervals[p];
            if ph.states.len() != np + 1 || ph.controls.len() != np {
                return Err(Error::Dimension { what: "nodes of a phase", expected: np + 1, got: ph.states.len() });
            }
            for k in 0..=np {
                let i = self.xi(p, k);
                w[i..i + NX].copy_from_slice(ph.states[k].as_slice());
            }
            for k in 0..np {
                let i = self.ui(p, k);
                w[i..i + NU].copy_from_slice(ph.controls[k].as_slice());
            }
            w[self.ti(p)] = ph.duration;
        }
        Ok(w)
    }

    /// Unpacks a variable vector into a trajectory.
    pub fn unpack(&self, w: &[f64]) -> PeriodicTrajectory<NX, NU> {
        let phases = (0..self.num_phases())
            .map(|p| {
                let np = self.set.intervals[p];
                Phase {
                    states: (0..=np).map(|k| self.x_at(w, p, k)).collect(),
                    controls: (0..np).map(|k| self.u_at(w, p, k)).collect(),
                    duration: w[self.ti(p)],
                }
            })
            .collect();
        PeriodicTrajectory { phases }
    }

    /// Discount weights of an interval or event starting/ending at
    /// `t = sum_{q<p} T_q + frac T_p`: the value `a = D(T) exp(-beta t)`, its
    /// gradient and Hessian over the durations.
    fn discount(&self, w: &[f64], p: usize, frac: f64) -> (f64, Vec<f64>, Vec<f64>) {
        let m = self.num_phases();
        let beta = self.sys.discount_rate();
        let tau: Vec<f64> = (0..m).map(|q| w[self.ti(q)]).collect();
        let period: f64 = tau.iter().sum();
        let c: Vec<f64> = (0..m)
            .map(|q| {
                if q < p {
                    1.0
                } else if q == p {
                    frac
                } else {
                    0.0
                }
            })
            .collect();
        let t: f64 = c.iter().zip(&tau).map(|(c, t)| c * t).sum();
        if beta == 0.0 {
            return (1.0, vec![0.0; m], vec![0.0; m * m]);
        }
        let eb = (-beta * period).exp();
        let d = 1.0 / (1.0 - eb);
        let d1 = -beta * eb * d * d;
        let d2 = beta * beta * eb * d * d + 2.0 * beta * beta * eb * eb * d * d * d;
        let e = (-beta * t).exp();
        let a = d * e;
        let g: Vec<f64> = (0..m).map(|q| e * (d1 - beta * c[q] * d)).collect();
        let mut h = vec![0.0; m * m];
        for q in 0..m {
            for r in 0..m {
                h[q * m + r] = e * (d2 - beta * d1 * (c[q] + c[r]) + beta * beta * c[q] * c[r] * d);
            }
        }
        (a, g, h)
    }

    fn linearize_all(&mut self, w: &[f64]) {
        if self.last_w.as_deref() == Some(w) {
            return;
        }
        let sys = self.sys;
        let rk4 = self.rk4;
        let xs: Vec<(SVector<f64, NX>, SVector<f64, NU>, f64)> = self
            .slots
            .iter()
            .map(|s| {
                let np = self.set.intervals[s.phase];
                (self.x_at(w, s.phase, s.k), self.u_at(w, s.phase, s.k), w[self.ti(s.phase)] / np as f64)
            })
            .collect();
        if self.set.parallel {
            self.slots
                .par_iter_mut()
                .zip(xs.par_iter())
                .for_each(|(s, (x, u, dt))| rk4.linearize(sys, x, u, *dt, &mut s.data));
        } else {
            for (s, (x, u, dt)) in self.slots.iter_mut().zip(&xs) {
                rk4.linearize(sys, x, u, *dt, &mut s.data);
            }
        }
        self.last_w = Some(w.to_vec());
    }

    /// The cost `J` of a trajectory evaluated with `refine` times as many
    /// RK4 substeps (the quadrature error check of docs/model.md section 6).
    pub fn cost_with_substeps(&self, t: &PeriodicTrajectory<NX, NU>, substeps: usize) -> Result<f64, Error> {
        let w = self.pack(t)?;
        let rk4 = Rk4::new(substeps);
        let mut j = 0.0;
        for (p, ph) in t.phases.iter().enumerate() {
            let np = self.set.intervals[p];
            for k in 0..np {
                let (a, _, _) = self.discount(&w, p, k as f64 / np as f64);
                let (_, l) = rk4.step_f64(self.sys, &ph.states[k], &ph.controls[k], ph.duration / np as f64);
                j += a * l;
            }
            let (a, _, _) = self.discount(&w, p, 1.0);
            j += a * self.sys.impact_cost(&ph.states[np]);
        }
        Ok(j)
    }

    /// Per-interval defects `|x_{k+1} - F(x_k, u_k, dt)|_inf` with `F`
    /// integrated by `substeps` RK4 steps (a fine reference integration).
    pub fn defects_with_substeps(&self, t: &PeriodicTrajectory<NX, NU>, substeps: usize) -> Vec<f64> {
        let rk4 = Rk4::new(substeps);
        let mut out = Vec::new();
        for ph in &t.phases {
            let np = ph.controls.len();
            for k in 0..np {
                let xn = rk4.step_state(self.sys, &ph.states[k], &ph.controls[k], ph.duration / np as f64);
                out.push((xn - ph.states[k + 1]).amax());
            }
        }
        out
    }
}

impl<Sys: OptimalControlProblem<NX, NU>, const NX: usize, const NU: usize> NlpProblem
    for Transcription<'_, Sys, NX, NU>
{
    fn num_variables(&self) -> usize {
        self.n
    }
    fn num_equalities(&self) -> usize {
        self.rows.m_e
    }
    fn num_inequalities(&self) -> usize {
        self.rows.m_i
    }
    fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
        let mut lo = vec![f64::NEG_INFINITY; self.n];
        let mut hi = vec![f64::INFINITY; self.n];
        for p in 0..self.num_phases() {
            let np = self.set.intervals[p];
            for k in 0..=np {
                let i = self.xi(p, k);
                for r in 0..NX {
                    lo[i + r] = self.set.state_lower[r];
                    hi[i + r] = self.set.state_upper[r];
                }
            }
            for k in 0..np {
                let i = self.ui(p, k);
                for r in 0..NU {
                    lo[i + r] = self.set.control_lower[r];
                    hi[i + r] = self.set.control_upper[r];
                }
            }
            lo[self.ti(p)] = self.set.duration_bounds[p].0;
            hi[self.ti(p)] = self.set.duration_bounds[p].1;
        }
        (lo, hi)
    }
    fn variable_scales(&self) -> Option<Vec<f64>> {
        let mut s = vec![1.0; self.n];
        for p in 0..self.num_phases() {
            let np = self.set.intervals[p];
            for k in 0..=np {
                let i = self.xi(p, k);
                s[i..i + NX].copy_from_slice(self.set.state_scale.as_slice());
            }
            for k in 0..np {
                let i = self.ui(p, k);
                s[i..i + NU].copy_from_slice(self.set.control_scale.as_slice());
            }
            s[self.ti(p)] = 0.5 * (self.set.duration_bounds[p].0 + self.set.duration_bounds[p].1);
        }
        Some(s)
    }

    fn jacobian_structure(&self) -> Vec<(usize, usize)> {
        let mut e = Vec::new();
        let np_all = self.num_phases();
        // defects
        let mut row = self.rows.defects;
        for p in 0..np_all {
            for k in 0..self.set.intervals[p] {
                for i in 0..NX {
                    e.push((row + i, self.xi(p, k + 1) + i));
                    for j in 0..NX {
                        e.push((row + i, self.xi(p, k) + j));
                    }
                    for j in 0..NU {
                        e.push((row + i, self.ui(p, k) + j));
                    }
                    e.push((row + i, self.ti(p)));
                }
                row += NX;
            }
        }
        // events: guard, reset continuity
        let mut row = self.rows.events;
        for p in 0..np_all {
            let np = self.set.intervals[p];
            let next = (p + 1) % np_all;
            for j in 0..NX {
                e.push((row, self.xi(p, np) + j));
            }
            row += 1;
            for i in 0..NX {
                for j in 0..NX {
                    e.push((row + i, self.xi(p, np) + j));
                }
                e.push((row + i, self.xi(next, 0) + i));
            }
            row += NX;
        }
        // path
        let mut row = self.rows.path;
        for p in 0..np_all {
            for k in 0..self.set.intervals[p] {
                for i in 0..self.n_path {
                    for j in 0..NX {
                        e.push((row + i, self.xi(p, k) + j));
                    }
                    for j in 0..NU {
                        e.push((row + i, self.ui(p, k) + j));
                    }
                }
                row += self.n_path;
            }
        }
        // node
        let mut row = self.rows.node;
        for p in 0..np_all {
            for k in 1..self.set.intervals[p] {
                for i in 0..self.n_node {
                    for j in 0..NX {
                        e.push((row + i, self.xi(p, k) + j));
                    }
                }
                row += self.n_node;
            }
        }
        // impact
        let mut row = self.rows.impact;
        for p in 0..np_all {
            let np = self.set.intervals[p];
            for i in 0..self.n_imp {
                for j in 0..NX {
                    e.push((row + i, self.xi(p, np) + j));
                }
            }
            row += self.n_imp;
        }
        e
    }

    fn hessian_structure(&self) -> Vec<Vec<usize>> {
        let m = self.num_phases();
        let ts: Vec<usize> = (0..m).map(|p| self.ti(p)).collect();
        let mut els = Vec::new();
        for s in &self.slots {
            let mut v: Vec<usize> = (0..NX).map(|i| self.xi(s.phase, s.k) + i).collect();
            v.extend((0..NU).map(|i| self.ui(s.phase, s.k) + i));
            v.extend(&ts);
            els.push(v);
        }
        for p in 0..m {
            let mut v: Vec<usize> = (0..NX).map(|i| self.xi(p, self.set.intervals[p]) + i).collect();
            v.extend(&ts);
            els.push(v);
        }
        els
    }

    fn evaluate(&mut self, w: &[f64], out: &mut Evaluation) {
        self.linearize_all(w);
        let m = self.num_phases();
        out.objective = 0.0;
        out.gradient.iter_mut().for_each(|g| *g = 0.0);
        let mut jk = 0usize; // running index into the Jacobian structure
        // defects and interval costs
        let mut row = self.rows.defects;
        for s in &self.slots {
            let (p, k) = (s.phase, s.k);
            let np = self.set.intervals[p] as f64;
            let d = &s.data;
            let xn = self.x_at(w, p, k + 1);
            for i in 0..NX {
                out.constraints[row + i] = xn[i] - d.x_next[i];
                out.jacobian[jk] = 1.0;
                jk += 1;
                for j in 0..NX {
                    out.jacobian[jk] = -d.fx[(i, j)];
                    jk += 1;
                }
                for j in 0..NU {
                    out.jacobian[jk] = -d.fu[(i, j)];
                    jk += 1;
                }
                out.jacobian[jk] = -d.fdt[i] / np;
                jk += 1;
            }
            row += NX;
            let (a, ga, _) = self.discount(w, p, k as f64 / np);
            out.objective += a * d.cost;
            let xi = self.xi(p, k);
            let ui = self.ui(p, k);
            for j in 0..NX {
                out.gradient[xi + j] += a * d.lx[j];
            }
            for j in 0..NU {
                out.gradient[ui + j] += a * d.lu[j];
            }
            for q in 0..m {
                out.gradient[self.ti(q)] += ga[q] * d.cost;
            }
            out.gradient[self.ti(p)] += a * d.ldt / np;
        }
        // events
        let mut row = self.rows.events;
        for p in 0..m {
            let np = self.set.intervals[p];
            let next = (p + 1) % m;
            let xn = self.x_at(w, p, np);
            let (g, gx, _) = events::guard_derivatives(self.sys, &xn);
            out.constraints[row] = g;
            for j in 0..NX {
                out.jacobian[jk] = gx[j];
                jk += 1;
            }
            row += 1;
            let (h, hx) = events::reset_jacobian(self.sys, &xn);
            let x0 = self.x_at(w, next, 0);
            for i in 0..NX {
                out.constraints[row + i] = h[i] - x0[i];
                for j in 0..NX {
                    out.jacobian[jk] = hx[(i, j)];
                    jk += 1;
                }
                out.jacobian[jk] = -1.0;
                jk += 1;
            }
            row += NX;
            // impact cost
            let (a, ga, _) = self.discount(w, p, 1.0);
            let (phi, phix, _) = events::impact_cost_derivatives(self.sys, &xn);
            out.objective += a * phi;
            for j in 0..NX {
                out.gradient[self.xi(p, np) + j] += a * phix[j];
            }
            for q in 0..m {
                out.gradient[self.ti(q)] += ga[q] * phi;
            }
        }
        // path constraints
        let np_ = self.n_path;
        let mut row = self.rows.path;
        let mut b = vec![0.0; np_];
        let mut bx = vec![0.0; np_ * NX];
        let mut bu = vec![0.0; np_ * NU];
        for s in &self.slots {
            if np_ == 0 {
                break;
            }
            let x = self.x_at(w, s.phase, s.k);
            let u = self.u_at(w, s.phase, s.k);
            self.sys.path_jacobian(&x, &u, &mut b, &mut bx, &mut bu);
            for i in 0..np_ {
                out.constraints[row + i] = b[i];
                for j in 0..NX {
                    out.jacobian[jk] = bx[i * NX + j];
                    jk += 1;
                }
                for j in 0..NU {
                    out.jacobian[jk] = bu[i * NU + j];
                    jk += 1;
                }
            }
            row += np_;
        }
        // node constraints
        let nn = self.n_node;
        let mut row = self.rows.node;
        let mut sv = vec![0.0; nn];
        let mut sx = vec![0.0; nn * NX];
        for p in 0..m {
            for k in 1..self.set.intervals[p] {
                if nn == 0 {
                    break;
                }
                events::node_constraints_jacobian(self.sys, &self.x_at(w, p, k), &mut sv, &mut sx);
                for i in 0..nn {
                    out.constraints[row + i] = sv[i];
                    for j in 0..NX {
                        out.jacobian[jk] = sx[i * NX + j];
                        jk += 1;
                    }
                }
                row += nn;
            }
        }
        // impact constraints
        let ni = self.n_imp;
        let mut row = self.rows.impact;
        let mut ev = vec![0.0; ni];
        let mut ex = vec![0.0; ni * NX];
        for p in 0..m {
            if ni == 0 {
                break;
            }
            events::impact_constraints_jacobian(self.sys, &self.x_at(w, p, self.set.intervals[p]), &mut ev, &mut ex);
            for i in 0..ni {
                out.constraints[row + i] = ev[i];
                for j in 0..NX {
                    out.jacobian[jk] = ex[i * NX + j];
                    jk += 1;
                }
            }
            row += ni;
        }
        debug_assert_eq!(jk, out.jacobian.len());
    }

    fn hessian(&mut self, w: &[f64], sigma: f64, y: &[f64], elements: &mut [HessianElement]) {
        self.linearize_all(w);
        let m = self.num_phases();
        let nz = NX + NU + m;
        let sys = self.sys;
        let rk4 = self.rk4;
        // per interval element
        let mut path_rows = Vec::new();
        let mut node_rows = Vec::new();
        {
            let mut prow = self.rows.path;
            let mut nrow = self.rows.node;
            for s in &self.slots {
                path_rows.push(prow);
                prow += self.n_path;
                if s.k >= 1 {
                    node_rows.push(Some(nrow));
                    nrow += self.n_node;
                } else {
                    node_rows.push(None);
                }
            }
        }
        let discounts: Vec<(f64, Vec<f64>, Vec<f64>)> = self
            .slots
            .iter()
            .map(|s| self.discount(w, s.phase, s.k as f64 / self.set.intervals[s.phase] as f64))
            .collect();
        let xs: Vec<(SVector<f64, NX>, SVector<f64, NU>)> =
            self.slots.iter().map(|s| (self.x_at(w, s.phase, s.k), self.u_at(w, s.phase, s.k))).collect();
        let intervals = &self.set.intervals;
        let n_path = self.n_path;
        let n_node = self.n_node;
        let work = |idx: usize, el: &mut HessianElement| {
            let s = &self.slots[idx];
            let p = s.phase;
            let np = intervals[p] as f64;
            let d = &s.data;
            let row = idx * NX;
            let lam: SVector<f64, NX> = SVector::from_fn(|i, _| -y[row + i]);
            let (a, ga, ha) = &discounts[idx];
            let mut sh = StepHessian::<NX, NU>::default();
            rk4.hessian(sys, d, &lam, sigma * a, &mut sh);
            let v = &mut el.values;
            v.iter_mut().for_each(|x| *x = 0.0);
            let put = |v: &mut Vec<f64>, i: usize, j: usize, val: f64| {
                v[i * nz + j] += val;
                if i != j {
                    v[j * nz + i] += val;
                }
            };
            add_blocks(v, nz, &sh.blocks);
            let tp = NX + NU + p;
            for i in 0..NX {
                put(v, i, tp, sh.xdt[i] / np);
            }
            for i in 0..NU {
                put(v, NX + i, tp, sh.udt[i] / np);
            }
            put(v, tp, tp, sh.dtdt / (np * np));
            // the discount factor's dependence on the durations
            for q in 0..m {
                let tq = NX + NU + q;
                let gq = sigma * ga[q];
                for i in 0..NX {
                    put(v, i, tq, gq * d.lx[i]);
                }
                for i in 0..NU {
                    put(v, NX + i, tq, gq * d.lu[i]);
                }
                for r in 0..=q {
                    let tr = NX + NU + r;
                    let mut val = sigma * ha[q * m + r] * d.cost;
                    if r == p {
                        val += gq * d.ldt / np;
                    }
                    if q == p {
                        val += sigma * ga[r] * d.ldt / np;
                    }
                    put(v, tq, tr, val);
                }
            }
            // path and node constraints
            let (x, u) = &xs[idx];
            if n_path > 0 {
                let pw = &y[path_rows[idx]..path_rows[idx] + n_path];
                if pw.iter().any(|v| *v != 0.0) {
                    let mut hb = HessianBlocks::<NX, NU>::zeros();
                    sys.stage_hessian(x, u, &StageWeights::path_only(pw), &mut hb);
                    add_blocks(v, nz, &hb);
                }
            }
            if let Some(nr) = node_rows[idx] {
                if n_node > 0 {
                    let nw = &y[nr..nr + n_node];
                    if nw.iter().any(|v| *v != 0.0) {
                        let hn: SMatrix<f64, NX, NX> = events::node_constraints_hessian(sys, x, nw);
                        for i in 0..NX {
                            for j in 0..=i {
                                put(v, i, j, hn[(i, j)]);
                            }
                        }
                    }
                }
            }
        };
        let nslots = self.slots.len();
        let (int_els, ev_els) = elements.split_at_mut(nslots);
        if self.set.parallel {
            int_els.par_iter_mut().enumerate().for_each(|(i, el)| work(i, el));
        } else {
            for (i, el) in int_els.iter_mut().enumerate() {
                work(i, el);
            }
        }
        self.event_hessians(w, sigma, y, ev_els);
    }
}

/// Adds the symmetric blocks `xx`, `xu`, `uu` of `h` into the dense element
/// `v` (row length `nz`, the interval's `(x, u, ...)` variables first).
fn add_blocks<const NX: usize, const NU: usize>(v: &mut [f64], nz: usize, h: &HessianBlocks<NX, NU>) {
    let mut put = |i: usize, j: usize, val: f64| {
        v[i * nz + j] += val;
        if i != j {
            v[j * nz + i] += val;
        }
    };
    for i in 0..NX {
        for j in 0..=i {
            put(i, j, h.xx[(i, j)]);
        }
        for j in 0..NU {
            put(i, NX + j, h.xu[(i, j)]);
        }
    }
    for i in 0..NU {
        for j in 0..=i {
            put(NX + i, NX + j, h.uu[(i, j)]);
        }
    }
}

impl<Sys: OptimalControlProblem<NX, NU>, const NX: usize, const NU: usize> Transcription<'_, Sys, NX, NU> {
    /// The event elements of the Lagrangian Hessian, over `(x_N, T_1..T_M)`
    /// of each phase: the guard, the reset, the impact constraints and the
    /// discounted impact cost.
    fn event_hessians(&self, w: &[f64], sigma: f64, y: &[f64], ev_els: &mut [HessianElement]) {
        let (sys, m) = (self.sys, self.num_phases());
        let ne = NX + m;
        let mut erow = self.rows.events;
        let mut irow = self.rows.impact;
        for p in 0..m {
            let el = &mut ev_els[p];
            let v = &mut el.values;
            v.iter_mut().for_each(|x| *x = 0.0);
            let xn = self.x_at(w, p, self.set.intervals[p]);
            let mut hx = SMatrix::<f64, NX, NX>::zeros();
            let (_, _, gxx) = events::guard_derivatives(sys, &xn);
            hx += gxx * y[erow];
            let mu: SVector<f64, NX> = SVector::from_fn(|i, _| y[erow + 1 + i]);
            hx += events::reset_hessian(sys, &xn, &mu);
            erow += 1 + NX;
            if self.n_imp > 0 {
                hx += events::impact_constraints_hessian(sys, &xn, &y[irow..irow + self.n_imp]);
                irow += self.n_imp;
            }
            let (a, ga, ha) = self.discount(w, p, 1.0);
            let (phi, phix, phixx) = events::impact_cost_derivatives(sys, &xn);
            hx += phixx * (sigma * a);
            for i in 0..NX {
                for j in 0..NX {
                    v[i * ne + j] = hx[(i, j)];
                }
            }
            for q in 0..m {
                for i in 0..NX {
                    let val = sigma * ga[q] * phix[i];
                    v[i * ne + NX + q] += val;
                    v[(NX + q) * ne + i] += val;
                }
                for r in 0..m {
                    v[(NX + q) * ne + NX + r] += sigma * ha[q * m + r] * phi;
                }
            }
        }
    }
}
