//! The steps of a run, in named phases: at the start of each step of `dt`
//! the policy's sample ([`Stepping::sample`]), the record
//! ([`Stepping::record`]) and the physical limits
//! ([`Stepping::check_limits`]); then the step integrated in substeps
//! between push boundaries, samples and events ([`Stepping::substep`]), an
//! event located in a substep taken there ([`Stepping::take_event`]).

use std::ops::ControlFlow;

use hybrid_core::{Penetration, SimulationModel};
use nalgebra::SVector;

use crate::events::{Slope, SubstepStart, next_boundary, push_force, rk4_step};
use crate::records::{EventRecord, Outcome, Push, Until, repeats_its_step};
use crate::simulator::{Checkpoint, Reached, Simulator};
use crate::{Policy, PolicyContext};

/// The caller's watch of a run ([`Simulator::run_watched`]).
type Watch<'w, const NX: usize, const NU: usize, Frame> = &'w mut dyn FnMut(&crate::Run<NX, NU, Frame>) -> bool;

impl<Sys> Simulator<'_, Sys> {
    /// The run from `from` to `until`, or to the checkpoint at the start of
    /// step `stop_at`.
    pub(crate) fn advance<P, const NX: usize, const NU: usize>(
        &self,
        policy: &mut P,
        from: Checkpoint<NX, NU, Sys::Frame>,
        until: Until,
        pushes: &[Push<Sys::Force>],
        watch: Option<Watch<'_, NX, NU, Sys::Frame>>,
        stop_at: Option<usize>,
    ) -> Reached<NX, NU, Sys::Frame>
    where
        Sys: SimulationModel<NX, NU>,
        P: Policy<NX, NU> + ?Sized,
    {
        let nout = self.sys.output_names().len();
        let steps = (until.duration / self.settings.dt - 1e-9).ceil().max(0.0) as usize;
        Stepping {
            framed: self.sys.in_frame(&from.st.frame),
            sim: self,
            policy,
            pushes,
            until,
            watch,
            steps,
            c: from,
            carried: None,
            carried_out: vec![0.0; nout],
            outbuf: vec![0.0; nout],
        }
        .run_to(stop_at)
    }
}

/// A run under way: the simulator, the model in the current frame (renewed
/// after every event, for a model that depends on it), the run's inputs, and
/// the state a checkpoint carries.
struct Stepping<'s, 'p, 'w, Sys: SimulationModel<NX, NU>, P: ?Sized, const NX: usize, const NU: usize> {
    sim: &'s Simulator<'s, Sys>,
    framed: Option<Sys>,
    policy: &'p mut P,
    pushes: &'p [Push<Sys::Force>],
    until: Until,
    watch: Option<Watch<'w, NX, NU, Sys::Frame>>,
    /// The run's steps of `dt`.
    steps: usize,
    c: Checkpoint<NX, NU, Sys::Frame>,
    /// The flow at the end of the last step (with its outputs in
    /// `carried_out` when recording), computed with its guard for a step
    /// expected to start there with the same control and force; used only
    /// if it does.
    carried: Option<Slope<NX, NU, Sys::Force>>,
    carried_out: Vec<f64>,
    /// The outputs of the current sample.
    outbuf: Vec<f64>,
}

impl<Sys, P, const NX: usize, const NU: usize> Stepping<'_, '_, '_, Sys, P, NX, NU>
where
    Sys: SimulationModel<NX, NU>,
    P: Policy<NX, NU> + ?Sized,
{
    /// The steps from the checkpoint's to the end of the run, or to the
    /// checkpoint at the start of step `stop_at`.
    fn run_to(mut self, stop_at: Option<usize>) -> Reached<NX, NU, Sys::Frame> {
        let dt = self.sim.settings.dt;
        for k in self.c.step..self.steps {
            if stop_at == Some(k) {
                self.c.st.t = k as f64 * dt;
                self.c.step = k;
                return Reached::Checkpoint(self.c);
            }
            if let ControlFlow::Break(outcome) = self.step(k) {
                return Reached::Ended(self.sim.finish(self.c.run, self.c.st, outcome));
            }
        }
        if stop_at.is_some_and(|k| k >= self.steps) {
            self.c.st.t = self.steps as f64 * dt;
            self.c.step = self.steps;
            return Reached::Checkpoint(self.c);
        }
        Reached::Ended(self.sim.finish(self.c.run, self.c.st, Outcome::Completed))
    }

    /// Step `k`, `[k dt, (k + 1) dt]` (the last one cut at the duration).
    fn step(&mut self, k: usize) -> ControlFlow<Outcome> {
        let settings = self.sim.settings;
        let t0 = k as f64 * settings.dt;
        let t1 = ((k + 1) as f64 * settings.dt).min(self.until.duration);
        self.c.st.t = t0;
        if self.c.next_sample.is_none_or(|ts| ts <= t0 + 1e-12) {
            self.sample(t0);
        }
        // the flow at the sample: the first slope of its step
        let mut slope = self.carried.take();
        if settings.record {
            slope = Some(self.record(t0, slope)?);
        }
        if settings.physical_limits {
            self.check_limits(t0)?;
        }
        while self.c.st.t < t1 - 1e-15 {
            self.substep(k, t1, &slope)?;
        }
        self.c.st.t = t1;
        if self.c.st.t - self.c.st.last_event > settings.max_time_without_event {
            let reason = format!("no impact for {} s", settings.max_time_without_event);
            return ControlFlow::Break(Outcome::Failed { time: self.c.st.t, reason });
        }
        ControlFlow::Continue(())
    }

    /// The policy's command at time `t` and the current state, through the
    /// model's actuator limits, held until its next sample.
    fn sample(&mut self, t: f64) {
        let c = &mut self.c;
        let ctx = PolicyContext { time_since_event: t - c.st.last_event, events: c.st.events };
        let commanded = self.policy.control(t, &c.st.x, &ctx);
        let applied = self.sim.sys.saturate(&commanded);
        c.run.peak_commanded_control = c.run.peak_commanded_control.max(commanded.amax());
        (c.u, c.saturated) = (applied, applied != commanded);
        c.next_sample = self.policy.next_sample(t - c.st.last_event).map(|s| c.st.last_event + s);
    }

    /// Records the sample at `t0` with its outputs, computed with the flow
    /// there (or taken from the last step's `carried`); the watch may end
    /// the run here. Returns the step's first slope.
    fn record(
        &mut self,
        t0: f64,
        carried: Option<Slope<NX, NU, Sys::Force>>,
    ) -> ControlFlow<Outcome, Slope<NX, NU, Sys::Force>> {
        let sys = self.framed.as_ref().unwrap_or(self.sim.sys);
        let c = &mut self.c;
        let f = push_force(self.pushes, t0);
        let flow = match carried.filter(|(x, v, g, _)| *x == c.st.x && *v == c.u && *g == f) {
            Some((.., flow)) => {
                std::mem::swap(&mut self.outbuf, &mut self.carried_out);
                flow
            }
            None => sys.outputs_and_flow(&c.st.x, &c.u, &f, &mut self.outbuf),
        };
        c.run.times.push(t0);
        c.run.states.push(c.st.x);
        c.run.controls.push(c.u);
        c.run.outputs.extend_from_slice(&self.outbuf);
        c.run.frames.push(c.st.frame);
        if let Some(w) = self.watch.as_mut() {
            if !w(&c.run) {
                return ControlFlow::Break(Outcome::Stopped { time: t0 });
            }
        }
        ControlFlow::Continue((c.st.x, c.u, f, flow))
    }

    /// The model's groups of physical limits at the sample at `t0`: a
    /// group's violation that has lasted longer than its grace ends the run.
    fn check_limits(&mut self, t0: f64) -> ControlFlow<Outcome> {
        let sys = self.framed.as_ref().unwrap_or(self.sim.sys);
        let c = &mut self.c;
        let force = push_force(self.pushes, t0);
        c.violated_since.resize(sys.limit_groups().len(), None);
        for (group, since) in c.violated_since.iter_mut().enumerate() {
            match sys.limit_violation(group, &c.st.x, &c.u, &force) {
                Some(violation) => {
                    let since = *since.get_or_insert(t0);
                    // longer than the grace on the clock (its resolution as for the samples)
                    if violation.grace <= 0.0 || t0 - since > violation.grace + 1e-12 {
                        return ControlFlow::Break(Outcome::Violated { time: t0, since, violation });
                    }
                }
                None => *since = None,
            }
        }
        ControlFlow::Continue(())
    }

    /// One substep of step `k`, to the next push boundary, sample or the
    /// step's end `t1`, or to the event inside it.
    fn substep(&mut self, k: usize, t1: f64, slope: &Option<Slope<NX, NU, Sys::Force>>) -> ControlFlow<Outcome> {
        let sim = self.sim;
        let mut tb = next_boundary(self.pushes, self.c.st.t, t1);
        if let Some(ts) = self.c.next_sample {
            if ts > self.c.st.t + 1e-12 && ts < tb {
                tb = ts;
            } else if ts <= self.c.st.t + 1e-12 {
                self.sample(self.c.st.t);
                return ControlFlow::Continue(());
            }
        }
        let sys = self.framed.as_ref().unwrap_or(sim.sys);
        let (x, u) = (self.c.st.x, self.c.u);
        let force = push_force(self.pushes, self.c.st.t);
        let h = tb - self.c.st.t;
        let k1 = slope.as_ref().filter(|(sx, v, f, _)| *sx == x && *v == u && *f == force).map(|s| &s.3);
        let start = SubstepStart { sys, x: &x, u: &u, force: &force, k1 };
        let x_end = rk4_step(&start, h);
        // the next step starts at x_end with this control and force
        // unless an event, a sample or a push boundary comes first
        let next_t0 = (k + 1) as f64 * sim.settings.dt;
        let carries = tb == t1
            && k + 1 < self.steps
            && self.c.next_sample.is_some_and(|ts| ts > next_t0 + 1e-12)
            && push_force(self.pushes, next_t0) == force;
        let (g1, failure) = if carries {
            let out = if sim.settings.record { Some(&mut self.carried_out[..]) } else { None };
            let (g1, failure, flow) = sys.guard_failure_and_flow(&x_end, &u, &force, out);
            self.carried = Some((x_end, u, force, flow));
            (g1, failure)
        } else {
            sys.guard_and_failure(&x_end)
        };
        // the event of this substep: a located downward crossing at an
        // enabled guard, or a penetration taken as the event
        let mut event = self.crossing(&start, h, &x_end, g1);
        // past the surface at an enabled guard without a crossing: the
        // state just reset onto the surface may stay there while it
        // does not sink further (`fresh`)
        if event.is_none() && g1 < 0.0 && !(self.c.fresh && g1 >= self.c.g0) && sys.guard_enabled(&x_end) {
            match sys.penetration() {
                Penetration::Fail => {
                    let reason = sys.penetration_reason().to_string();
                    self.c.run.charge(&u, self.c.saturated, h);
                    (self.c.st.x, self.c.st.t) = (x_end, tb);
                    return ControlFlow::Break(Outcome::Penetration { time: tb, reason });
                }
                Penetration::Event => {
                    let s = sim.locate_enabling(&start, h);
                    event = Some((s, rk4_step(&start, s)));
                }
            }
        }
        let failure = match event {
            Some((s, xm)) => self.take_event(s, &xm)?,
            None => {
                let c = &mut self.c;
                c.run.charge(&u, c.saturated, h);
                (c.st.x, c.st.t) = (x_end, tb);
                if g1 > 0.0 || (c.fresh && g1 <= 0.0 && !sys.guard_enabled(&c.st.x)) {
                    c.fresh = false;
                }
                c.g_rate = (g1 - c.g0).abs() / h;
                c.g0 = g1;
                failure
            }
        };
        match failure {
            Some(reason) => ControlFlow::Break(Outcome::Failed { time: self.c.st.t, reason: reason.to_string() }),
            None => ControlFlow::Continue(()),
        }
    }

    /// The located downward crossing of an enabled guard inside the substep
    /// from `start` of length `h` to `x_end` (guard `g1` there), or of a dip
    /// below the surface and back when the guard is within one substep's
    /// change of it: its time from the substep's start and the state there.
    fn crossing(
        &self,
        start: &SubstepStart<'_, Sys, NX, NU>,
        h: f64,
        x_end: &SVector<f64, NX>,
        g1: f64,
    ) -> Option<(f64, SVector<f64, NX>)> {
        let (g0, g_rate) = (self.c.g0, self.c.g_rate);
        let bracket = if g0 > 0.0 && g1 <= 0.0 {
            Some((h, g1))
        } else if g0 > 0.0 && g1 > 0.0 && g0.min(g1) <= (g1 - g0).abs().max(g_rate * h) {
            let f_end = self.carried.as_ref().map(|c| &c.3);
            self.sim.dip(start, h, (x_end, f_end))
        } else {
            None
        };
        let (b, gb) = bracket?;
        let s = self.sim.locate(start, b, (g0, gb));
        let xm = rk4_step(start, s);
        start.sys.guard_enabled(&xm).then_some((s, xm))
    }

    /// The event `s` seconds into the substep at the pre-event state `xm`:
    /// the reset, the frame, the record, and the policy's command at the
    /// post-event state (the old one is in the old coordinates). Ends the
    /// run after its last event or when it repeats its step; returns the
    /// model's failure at the post-event state, if any.
    fn take_event(&mut self, s: f64, xm: &SVector<f64, NX>) -> ControlFlow<Outcome, Option<&'static str>> {
        let sim = self.sim;
        let c = &mut self.c;
        c.run.charge(&c.u, c.saturated, s);
        let sys = self.framed.as_ref().unwrap_or(sim.sys);
        let report = sys.event_report(xm);
        let xp = sys.reset(xm);
        c.st.frame = sys.next_frame(&c.st.frame, xm);
        self.framed = sim.sys.in_frame(&c.st.frame);
        c.st.t += s;
        c.st.last_event = c.st.t;
        c.st.events += 1;
        c.run.events.push(EventRecord {
            time: c.st.t,
            x_minus: std::array::from_fn(|i| xm[i]),
            x_plus: std::array::from_fn(|i| xp[i]),
            impulse: report.impulse,
            violations: report.violations,
            frame: c.st.frame,
        });
        c.st.x = xp;
        let failure;
        (c.g0, failure) = self.framed.as_ref().unwrap_or(sim.sys).guard_and_failure(&c.st.x);
        c.g_rate = f64::INFINITY;
        c.fresh = true;
        if c.st.events >= self.until.max_events && failure.is_none() {
            return ControlFlow::Break(Outcome::Completed);
        }
        if failure.is_none() && self.until.periodic.is_some_and(|tol| repeats_its_step(&c.run.events, self.pushes, tol))
        {
            return ControlFlow::Break(Outcome::Periodic { time: c.st.t });
        }
        let t = c.st.t;
        self.sample(t);
        ControlFlow::Continue(failure)
    }
}
