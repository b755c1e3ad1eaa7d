//! The simulator: its runs from a start, checkpoints and runs resumed from
//! them, and the state a checkpoint carries.

use hybrid_core::SimulationModel;
use nalgebra::SVector;

use crate::records::{Outcome, Push, Run, Start, Until};
use crate::settings::SimSettings;
use crate::{Error, Policy};

/// The simulator of a model.
#[derive(Debug, Clone)]
pub struct Simulator<'a, Sys> {
    pub(crate) sys: &'a Sys,
    pub(crate) settings: SimSettings,
}

impl<'a, Sys> Simulator<'a, Sys> {
    /// A simulator with validated settings.
    pub fn new(sys: &'a Sys, settings: SimSettings) -> Result<Self, Error> {
        settings.validate()?;
        Ok(Self { sys, settings })
    }

    /// The settings.
    pub fn settings(&self) -> &SimSettings {
        &self.settings
    }
}

#[derive(Debug, Clone)]
pub(crate) struct State<const NX: usize, Frame> {
    pub(crate) x: SVector<f64, NX>,
    pub(crate) t: f64,
    pub(crate) last_event: f64,
    pub(crate) events: usize,
    pub(crate) frame: Frame,
}

/// Where a run stands at the start of one of the simulator's steps, before
/// any push: its records so far and the simulator's own state
/// ([`Simulator::checkpoint`]). Runs with different pushes branch from it
/// ([`Simulator::resume`], each with a clone of the policy as it was there)
/// instead of each simulating the common start again.
#[derive(Debug, Clone)]
pub struct Checkpoint<const NX: usize, const NU: usize, Frame> {
    pub(crate) run: Run<NX, NU, Frame>,
    pub(crate) st: State<NX, Frame>,
    pub(crate) next_sample: Option<f64>,
    pub(crate) u: SVector<f64, NU>,
    pub(crate) saturated: bool,
    pub(crate) g0: f64,
    pub(crate) g_rate: f64,
    pub(crate) fresh: bool,
    /// The first sample of the violation under way of each group of physical limits.
    pub(crate) violated_since: Vec<Option<f64>>,
    pub(crate) step: usize,
}

impl<const NX: usize, const NU: usize, Frame> Checkpoint<NX, NU, Frame> {
    /// Its time (the start of a simulator step) \[s\].
    pub fn time(&self) -> f64 {
        self.st.t
    }

    /// The run up to it.
    pub fn run(&self) -> &Run<NX, NU, Frame> {
        &self.run
    }
}

/// How far a run got: to a checkpoint, or to its end before it.
#[derive(Debug, Clone)]
pub enum Reached<const NX: usize, const NU: usize, Frame> {
    /// The checkpoint.
    Checkpoint(Checkpoint<NX, NU, Frame>),
    /// The run ended before it (a fall, say): the whole run.
    Ended(Run<NX, NU, Frame>),
}

impl<Sys> Simulator<'_, Sys> {
    /// Simulates from `x0` at `t = 0` for `duration` seconds under `policy`
    /// and the external `pushes`.
    pub fn run<P, const NX: usize, const NU: usize>(
        &self,
        policy: &mut P,
        x0: &SVector<f64, NX>,
        duration: f64,
        pushes: &[Push<Sys::Force>],
    ) -> Run<NX, NU, Sys::Frame>
    where
        Sys: SimulationModel<NX, NU>,
        P: Policy<NX, NU> + ?Sized,
    {
        self.run_from(policy, Start { state: *x0, time_since_event: 0.0 }, Until::time(duration), pushes)
    }

    /// [`Simulator::run`] from a state `start` part way through a step, to
    /// `until`: `Until::next_event` with `time_since_event` 0 is one step of
    /// a walker, with `tau` the rest of a step.
    pub fn run_from<P, const NX: usize, const NU: usize>(
        &self,
        policy: &mut P,
        start: Start<NX>,
        until: Until,
        pushes: &[Push<Sys::Force>],
    ) -> Run<NX, NU, Sys::Frame>
    where
        Sys: SimulationModel<NX, NU>,
        P: Policy<NX, NU> + ?Sized,
    {
        self.simulate(policy, start, until, pushes, None)
    }

    /// [`Simulator::run_from`] that shows the run to `watch` after every
    /// recorded sample (with [`SimSettings::record`]; without it `watch` is
    /// never called) and ends it with [`Outcome::Stopped`] as soon as
    /// `watch` returns `false`: a test of the run that need not see the rest
    /// once it has failed. Until then the run is the same as `run_from`'s.
    pub fn run_watched<P, const NX: usize, const NU: usize>(
        &self,
        policy: &mut P,
        start: Start<NX>,
        until: Until,
        pushes: &[Push<Sys::Force>],
        watch: &mut dyn FnMut(&Run<NX, NU, Sys::Frame>) -> bool,
    ) -> Run<NX, NU, Sys::Frame>
    where
        Sys: SimulationModel<NX, NU>,
        P: Policy<NX, NU> + ?Sized,
    {
        self.simulate(policy, start, until, pushes, Some(watch))
    }

    /// [`Simulator::run_from`] without pushes up to the start of the last
    /// simulator step that begins at or before `time`: the checkpoint there,
    /// or the run if it ended before. Resumed with [`Simulator::resume`], a
    /// policy in the state this one is left in and pushes that start at or
    /// after the checkpoint, the run is bit for bit [`Simulator::run_from`]'s
    /// with those pushes.
    pub fn checkpoint<P, const NX: usize, const NU: usize>(
        &self,
        policy: &mut P,
        start: Start<NX>,
        time: f64,
    ) -> Reached<NX, NU, Sys::Frame>
    where
        Sys: SimulationModel<NX, NU>,
        P: Policy<NX, NU> + ?Sized,
    {
        let step = (time / self.settings.dt + 1e-9).floor().max(0.0) as usize;
        let until = Until::time(step as f64 * self.settings.dt);
        match self.begin(start, until) {
            Reached::Checkpoint(c) => self.advance(policy, c, until, &[], None, Some(step)),
            ended => ended,
        }
    }

    /// The run from `checkpoint` to `until` under `policy` (the policy as it
    /// was at the checkpoint) and `pushes`; `Err` if a push starts before
    /// the checkpoint.
    pub fn resume<P, const NX: usize, const NU: usize>(
        &self,
        policy: &mut P,
        checkpoint: Checkpoint<NX, NU, Sys::Frame>,
        until: Until,
        pushes: &[Push<Sys::Force>],
    ) -> Result<Run<NX, NU, Sys::Frame>, Error>
    where
        Sys: SimulationModel<NX, NU>,
        P: Policy<NX, NU> + ?Sized,
    {
        if let Some(p) = pushes.iter().find(|p| !(p.start >= checkpoint.time())) {
            return Err(Error::PushBeforeCheckpoint { start: p.start, checkpoint: checkpoint.time() });
        }
        match self.advance(policy, checkpoint, until, pushes, None, None) {
            Reached::Ended(run) => Ok(run),
            Reached::Checkpoint(c) => Ok(c.run),
        }
    }

    fn simulate<P, const NX: usize, const NU: usize>(
        &self,
        policy: &mut P,
        start: Start<NX>,
        until: Until,
        pushes: &[Push<Sys::Force>],
        watch: Option<&mut dyn FnMut(&Run<NX, NU, Sys::Frame>) -> bool>,
    ) -> Run<NX, NU, Sys::Frame>
    where
        Sys: SimulationModel<NX, NU>,
        P: Policy<NX, NU> + ?Sized,
    {
        let reached = match self.begin(start, until) {
            Reached::Checkpoint(c) => self.advance(policy, c, until, pushes, watch, None),
            ended => ended,
        };
        match reached {
            Reached::Ended(run) => run,
            Reached::Checkpoint(c) => c.run,
        }
    }

    /// The state of a run at its start (or the run, failed there).
    fn begin<const NX: usize, const NU: usize>(&self, start: Start<NX>, until: Until) -> Reached<NX, NU, Sys::Frame>
    where
        Sys: SimulationModel<NX, NU>,
    {
        let (x0, time_since_event) = (&start.state, start.time_since_event);
        let steps = (until.duration / self.settings.dt - 1e-9).ceil().max(0.0) as usize;
        let names = self.sys.output_names();
        let nout = names.len();
        let cap = if self.settings.record { steps + 1 } else { 0 };
        let mut run = Run {
            times: Vec::with_capacity(cap),
            states: Vec::with_capacity(cap),
            controls: Vec::with_capacity(cap),
            outputs: Vec::with_capacity(cap * nout),
            output_names: names,
            frames: Vec::with_capacity(cap),
            events: Vec::new(),
            outcome: Outcome::Completed,
            final_time: 0.0,
            final_state: *x0,
            torque_cost: 0.0,
            peak_control: 0.0,
            peak_commanded_control: 0.0,
            saturated_time: 0.0,
        };
        let st = State { x: *x0, t: 0.0, last_event: -time_since_event, events: 0, frame: Sys::Frame::default() };
        let framed = self.sys.in_frame(&st.frame);
        let sys = framed.as_ref().unwrap_or(self.sys);
        if let Some(reason) = sys.failure(&st.x) {
            run.outcome = Outcome::Failed { time: 0.0, reason: reason.to_string() };
            return Reached::Ended(run);
        }
        Reached::Checkpoint(Checkpoint {
            run,
            // the guard at the current state, carried from step to step
            g0: sys.guard(&st.x),
            // the guard's last change per second (unknown: infinite)
            g_rate: f64::INFINITY,
            st,
            // the next sample time of a sampled policy (absolute), and the held control
            next_sample: None,
            u: SVector::zeros(),
            saturated: false,
            // the state is on the surface as an event left it (or as the run
            // starts): not a penetration while it does not sink further
            fresh: true,
            violated_since: vec![None; sys.limit_groups().len()],
            step: 0,
        })
    }

    pub(crate) fn finish<const NX: usize, const NU: usize>(
        &self,
        mut run: Run<NX, NU, Sys::Frame>,
        st: State<NX, Sys::Frame>,
        outcome: Outcome,
    ) -> Run<NX, NU, Sys::Frame>
    where
        Sys: SimulationModel<NX, NU>,
    {
        run.outcome = outcome;
        run.final_time = st.t;
        run.final_state = st.x;
        run
    }
}
