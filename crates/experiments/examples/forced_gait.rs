//! Which gait of the library would have recovered from a push: the walker
//! is pushed at `evaluation.push_at` on flat ground under the single-gait
//! controller's models, and from the first impact after the push every
//! step is walked with one fixed flat gait of the library (the per-step
//! library controller with `choose_gait`), once per gait. Prints, per gait,
//! its orbit start's distance (scaled metric) from the post-impact state,
//! whether the run survives, and which gait the nearest-orbit-start choice
//! and the lookahead choose at that impact; then the lookahead library
//! controller's own run (the evidence behind it, RESULTS.md).
//!
//! `cargo run --release -p experiments --example forced_gait -- IMPULSE [results/library.json] [results/gait.json]`

use biped5::HipForce;
use biped5::{NU, NX};
use experiments::pipeline::BipedPush;
use experiments::pipeline::BipedRun;
use std::path::Path;

use anyhow::Context;
use nalgebra::SVector;
use sim::{Policy, PolicyContext, Push, SimSettings, Simulator};

/// The single gait's models until the first impact after the push, then one gait.
struct Forced {
    library: controller::LibraryController<NX, NU>,
    single: usize,
    gait: usize,
    switch_at_event: usize,
}

impl Policy<NX, NU> for Forced {
    fn control(&mut self, t: f64, x: &SVector<f64, 10>, ctx: &PolicyContext) -> SVector<f64, 5> {
        let g = if ctx.events >= self.switch_at_event { self.gait } else { self.single };
        self.library.choose_gait(g, ctx.events);
        self.library.control(t, x, ctx)
    }
    fn next_sample(&self, time_since_event: f64) -> Option<f64> {
        self.library.next_sample(time_since_event)
    }
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let impulse: f64 = args.get(1).context("usage: forced_gait IMPULSE [library.json] [gait.json]")?.parse()?;
    let lib =
        experiments::artifact::read_library(Path::new(args.get(2).map_or("results/library.json", String::as_str)))?;
    let g = experiments::artifact::read_gait(Path::new(args.get(3).map_or("results/gait.json", String::as_str)))?;
    let cfg = experiments::load_config(None)?;
    let e = &cfg.evaluation;
    let flat = experiments::closed_loop::gaits_on(&lib, Some(0.0));
    let single = flat
        .iter()
        .position(|f| (f.speed - g.speed).abs() < 1e-9)
        .context("the library has no flat gait at the single gait's speed")?;
    let robot = experiments::pipeline::robot(&cfg, g.speed, 0.0)?;
    let sim = Simulator::new(&robot.system, SimSettings { record: false, ..cfg.simulation })?;
    let x0 = SVector::from(g.ddp.states[0]);
    let push = [Push::impulse(e.push_at, e.push_duration, HipForce::new(impulse, 0.0))];
    let window = e.push_at + e.survival_window;
    // the impact after the push, under the single gait
    let reference = sim.run(
        &mut experiments::closed_loop::library_controller(&lib, &cfg, true, Some(0.0))?.per_step(),
        &x0,
        window,
        &push,
    );
    match reference.events.iter().position(|ev| ev.time > e.push_at) {
        Some(after) => forced_runs(&cfg, &lib, &g, &sim, &push, window, after, single, &reference)?,
        None => println!(
            "{impulse} N s at {} s: under the single gait there is no impact after the push ({}), so no choice made at an impact can help",
            e.push_at,
            reference.outcome.reason().unwrap_or_else(|| "it ends before one".into())
        ),
    }
    let setup = experiments::closed_loop::Setup::new(&cfg, &g).with_library(&lib);
    let r = experiments::experiment::lookahead_report(&setup, String::new(), 0.0, &push, window)?;
    let path: Vec<String> =
        r.switches.iter().map(|(t, v, _, mid)| format!("{t:.2}{} {v:.1}", if *mid { "*" } else { "" })).collect();
    println!(
        "the lookahead library controller (a new choice at every impact and mid-step, * ): {}; gaits (from s, m/s): {}",
        r.fell.map_or("survived".to_string(), |f| format!("fell: {f}")),
        path.join(" -> ")
    );
    Ok(())
}

/// Walks each flat gait for good from the impact number `after` (0-based) after the push.
#[allow(clippy::too_many_arguments)]
fn forced_runs(
    cfg: &experiments::config::Config,
    lib: &experiments::artifact::LibraryFile,
    g: &experiments::artifact::GaitFile,
    sim: &Simulator<'_, biped5::Biped>,
    push: &[BipedPush],
    window: f64,
    after: usize,
    single: usize,
    reference: &BipedRun,
) -> anyhow::Result<()> {
    let (e, impulse, flat) =
        (&cfg.evaluation, push[0].force[0] * push[0].duration, experiments::closed_loop::gaits_on(lib, Some(0.0)));
    let x0 = SVector::from(g.ddp.states[0]);
    let x_impact = SVector::from(reference.events[after].x_plus);
    let scoring = experiments::closed_loop::library_controller(lib, cfg, true, Some(0.0))?;
    let nearest = (0..scoring.num_gaits())
        .min_by(|a, b| scoring.start_score(*a, &x_impact).total_cmp(&scoring.start_score(*b, &x_impact)));
    let mut la = experiments::closed_loop::lookahead_controller(lib, g, cfg, 0.0)?;
    let _ = la.control(0.0, &x_impact, &PolicyContext { time_since_event: 0.0, events: 0 });
    let lookahead = la.decisions[0].gait;
    println!(
        "{impulse} N s at {} s; first impact after it at {:.3} s; each flat gait walked from there:",
        e.push_at, reference.events[after].time
    );
    for (k, f) in flat.iter().enumerate() {
        let mut p = Forced {
            library: experiments::closed_loop::library_controller(lib, cfg, true, Some(0.0))?.per_step(),
            single,
            gait: k,
            switch_at_event: after + 1,
        };
        let run = sim.run(&mut p, &x0, window, push);
        let marks = [
            (Some(k) == nearest, "nearest orbit start"),
            (Some(k) == lookahead, "lookahead"),
            (k == single, "single gait"),
        ];
        let marks: Vec<&str> = marks.iter().filter(|(m, _)| *m).map(|(_, s)| *s).collect();
        println!(
            "  {:.1} m/s (orbit start {:.3} away): {:<60} {}",
            f.speed,
            scoring.start_score(k, &x_impact).sqrt(),
            run.outcome.reason().map_or("survived".to_string(), |r| format!("fell at {:.2} s: {r}", run.final_time)),
            marks.join(", ")
        );
    }
    Ok(())
}
