//! A basin map run in shards and merged is the map of one process; a merge
//! refuses shards of different grids, runs missing or run twice. The runs
//! branched from one walk up to their push, and ended once they repeat their
//! step, are the runs from the gait's start.

use experiments::basin::{self, BasinFile, BasinGrid};
use experiments::closed_loop::{Controller, Criterion, Setup};
use experiments::library::Shard;
use experiments::{Quiet, Reporter, config::Config, optimize};

#[test]
fn shards_merged_equal_the_whole_map_and_bad_merges_are_refused() {
    let cfg = Config::default();
    let gait = optimize::optimize_gait(&cfg, 0.5, 0.0, &Quiet).expect("the default gait");
    let s = Setup::new(&cfg, &gait);
    // wide enough that some runs fall and others survive
    let grid = BasinGrid::uniform(Controller::DEFAULT, 5, 120.0, 3, &cfg).expect("grid");
    let whole = BasinFile::compute(&s, &grid, None, &Quiet).expect("whole map");
    assert!(whole.survived_count > 0 && whole.survived_count < grid.runs(), "{:?}", whole.survived);
    let shards: Vec<BasinFile> = (1..=3)
        .map(|index| BasinFile::compute(&s, &grid, Some(Shard { index, count: 3 }), &Quiet).expect("shard"))
        .collect();
    assert_eq!(shards.iter().map(|f| f.runs.len()).sum::<usize>(), 15);
    let merged = basin::merge(&shards).expect("merge");
    assert_eq!((merged.survived.clone(), merged.runs.clone()), (whole.survived.clone(), whole.runs.clone()));
    assert_eq!(merged.shard, None);
    assert_eq!(merged.survived_count, whole.survived_count);

    let refused = |files: &[BasinFile], want: &str| {
        let msg = format!("{:#}", basin::merge(files).expect_err(want));
        assert!(msg.contains(want), "{msg}");
    };
    refused(&shards[..2], "5 of the 15 basin runs are in no shard");
    refused(&[shards[0].clone(), shards[0].clone(), shards[1].clone(), shards[2].clone()], "is in two shards");
    let mut other = shards[1].clone();
    other.grid.window += 1.0;
    refused(&[shards[0].clone(), other, shards[2].clone()], "another grid");
    refused(&[], "no basin shard");
}

#[test]
fn bad_grids_and_runs_are_refused_with_their_reason() {
    let cfg = Config::default();
    for (n, m, j) in [(1, 3, 60.0), (4, 0, 60.0), (4, 3, f64::NAN), (4, 3, -1.0)] {
        assert!(BasinGrid::uniform(Controller::DEFAULT, n, j, m, &cfg).is_err(), "{n} x {m}, {j}");
    }
    let grid = BasinGrid::uniform(Controller::DEFAULT, 2, 10.0, 1, &cfg).expect("grid");
    assert_eq!(grid.impulses, vec![-10.0, 10.0]);
    assert_eq!(grid.run(1), (10.0, 0.0));
    let gait = optimize::optimize_gait(&cfg, 0.5, 0.0, &Quiet).expect("the default gait");
    let s = Setup::new(&cfg, &gait);
    let err = basin::survival(&s, &grid, &[2], Quiet.progress("", 1).as_ref()).expect_err("run 2 of 2");
    assert!(format!("{err}").contains("outside the grid's 2 runs"), "{err}");
    let lib = BasinGrid { controller: "library".into(), ..grid.clone() };
    let err = basin::survival(&s, &lib, &[0], Quiet.progress("", 1).as_ref()).expect_err("no library");
    assert!(format!("{err}").contains("need `--library"), "{err}");
}

#[test]
fn ending_runs_that_repeat_their_step_leaves_the_map_as_it_is() {
    let on = Config::default();
    let off = Config {
        evaluation: experiments::config::EvaluationConfig { periodic_tolerance: 0.0, ..on.evaluation.clone() },
        ..on.clone()
    };
    let gait = optimize::optimize_gait(&on, 0.5, 0.0, &Quiet).expect("the default gait");
    // the scaled-metric rule, sampled at the DDP grid from each impact, settles to its orbit
    let grid = BasinGrid::uniform(Controller::ProposedScaled, 5, 60.0, 2, &on).expect("grid");
    let maps: Vec<BasinFile> = [&on, &off]
        .iter()
        .map(|cfg| BasinFile::compute(&Setup::new(cfg, &gait), &grid, None, &Quiet).expect("map"))
        .collect();
    assert_eq!(maps[0].survived, maps[1].survived);
    assert!(maps[0].survived_count > 0 && maps[0].survived_count < grid.runs(), "{:?}", maps[0].survived);
    // and a survivor did end early, before the window's end
    let s = Setup::new(&on, &gait);
    let (j, p) = grid.run(2);
    let start = grid.at + p * gait.period;
    let push = sim::Push::impulse(start, grid.push_duration, biped5::HipForce::new(j, 0.0));
    let until = sim::Until::time(start + grid.window).or_periodic(on.evaluation.periodic_tolerance);
    let settings = s.settings(false, Criterion::Physical);
    let run = s.run(Controller::ProposedScaled, 0.0, &[push], until, settings).expect("run");
    assert!(matches!(run.outcome, sim::Outcome::Periodic { time } if time < start + grid.window), "{:?}", run.outcome);
}

#[test]
fn runs_branched_from_a_walk_are_the_runs_from_the_gaits_start() {
    let cfg = Config::default();
    let gait = optimize::optimize_gait(&cfg, 0.5, 0.0, &Quiet).expect("the default gait");
    let s = Setup::new(&cfg, &gait);
    for (c, criterion) in [
        (Controller::DEFAULT, Criterion::Physical),
        (Controller::DEFAULT, Criterion::PinnedFoot),
        (Controller::ProposedScaled, Criterion::PinnedFoot),
        (Controller::PdFf, Criterion::PinnedFoot),
    ] {
        let at = 1.0 + 0.37 * gait.period;
        let settings = s.settings(true, criterion);
        let walk = s.walk_to(c, at, settings).expect("walk");
        for j in [-40.0, 15.0, 60.0] {
            let pushes = [sim::Push::impulse(at, cfg.evaluation.push_duration, biped5::HipForce::new(j, 0.0))];
            let until = sim::Until::time(at + 2.0);
            let plain = s.run(c, 0.0, &pushes, until, settings).expect("plain run");
            let branched = walk.resume(&pushes, until).expect("branched run");
            assert_eq!(
                (&branched.times, &branched.states, &branched.controls),
                (&plain.times, &plain.states, &plain.controls)
            );
            assert_eq!(
                (&branched.outputs, &branched.events, &branched.outcome),
                (&plain.outputs, &plain.events, &plain.outcome)
            );
            assert_eq!((branched.torque_cost, branched.final_state), (plain.torque_cost, plain.final_state));
            // through impacts, or to the broken limit that ended it
            let through = plain.events.len() >= 2 || matches!(plain.outcome, sim::Outcome::Violated { .. });
            assert!(through, "{} {j}: {:?}", c.name(), plain.outcome);
        }
        let early = [sim::Push::impulse(at - 0.1, cfg.evaluation.push_duration, biped5::HipForce::new(5.0, 0.0))];
        let err = walk.resume(&early, sim::Until::time(at + 1.0)).expect_err("a push before the walk's end");
        assert!(format!("{err}").contains("before the checkpoint"), "{err}");
    }
}
