//! Basin-of-attraction maps: whether a controller survives a push on the
//! hip by the physical test (docs/model.md section 10), over a grid of
//! (impulse, push start within one period of the gait after `at`). Every run is independent, so a map splits into shards of
//! runs ([`Shard`]: `cargo xtask basin --shard i/n`, or tasks of a Dask
//! client from Python) whose merge ([`merge`]) is the map of one process.

use std::path::Path;
use std::time::Instant;

use biped5::HipForce;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use sim::Push;

use crate::artifact::{self, GaitFile, ROBOT_ID};
use crate::closed_loop::{Controller, Criterion, Setup, Walk};
use crate::config::Config;
use crate::library::Shard;
use crate::plots::{Figure, PALETTE, Panel, Series, save};
use crate::{IoContext, Progress, Reporter, bad_input};

/// Schema of `basin.json` and of its shards.
pub const BASIN_SCHEMA: &str = "basin/2";

/// The runs of a basin map: run `k` pushes with `impulses[k / phases.len()]`
/// at `at + phases[k % phases.len()] * period`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BasinGrid {
    /// The controller, by its artifact name.
    pub controller: String,
    /// Push impulses \[N s\] (+ forward).
    pub impulses: Vec<f64>,
    /// Push starts after `at`, in fractions of the gait's period.
    pub phases: Vec<f64>,
    /// Time of the first push start \[s\].
    pub at: f64,
    /// Survival window after the push start \[s\].
    pub window: f64,
    /// Push duration \[s\].
    pub push_duration: f64,
}

impl BasinGrid {
    /// `impulses` impulses evenly from `-max_impulse` to `max_impulse` and
    /// `phases` push starts evenly over one period, with the push time,
    /// window and duration of `cfg.evaluation`.
    pub fn uniform(
        controller: Controller,
        impulses: usize,
        max_impulse: f64,
        phases: usize,
        cfg: &Config,
    ) -> crate::Result<Self> {
        if impulses < 2 || phases < 1 || impulses * phases > 10_000_000 {
            return Err(bad_input(format!(
                "a basin map needs >= 2 impulses and >= 1 push start, at most 10^7 runs; got {impulses} x {phases}"
            )));
        }
        if !(max_impulse.is_finite() && max_impulse > 0.0) {
            return Err(bad_input(format!("the largest impulse {max_impulse} must be a number > 0 N s")));
        }
        let e = &cfg.evaluation;
        Ok(Self {
            controller: controller.name().into(),
            impulses: (0..impulses)
                .map(|i| -max_impulse + 2.0 * max_impulse * i as f64 / (impulses - 1) as f64)
                .collect(),
            phases: (0..phases).map(|k| k as f64 / phases as f64).collect(),
            at: e.push_at,
            window: e.survival_window,
            push_duration: e.push_duration,
        })
    }

    /// Number of runs.
    pub fn runs(&self) -> usize {
        self.impulses.len() * self.phases.len()
    }

    /// (impulse, phase) of run `k`.
    pub fn run(&self, k: usize) -> (f64, f64) {
        (self.impulses[k / self.phases.len()], self.phases[k % self.phases.len()])
    }

    /// The runs of `shard`: every `count`-th, from its `index`-th.
    pub fn runs_of(&self, shard: Shard) -> Vec<usize> {
        (0..self.runs()).filter(|k| shard.owns(*k)).collect()
    }

    fn check(&self) -> crate::Result<Controller> {
        let fine = |v: &[f64]| !v.is_empty() && v.iter().all(|x| x.is_finite());
        if !(fine(&self.impulses)
            && fine(&self.phases)
            && self.at >= 0.0
            && self.window > 0.0
            && self.push_duration > 0.0)
        {
            return Err(bad_input(format!(
                "the basin grid {self:?} needs finite impulses and phases, at >= 0, window and push duration > 0"
            )));
        }
        Controller::named(&self.controller)
    }
}

/// Whether the controller of `grid` survives each of `runs` (indices into
/// the grid), run in parallel, each advancing `progress`. `Err` for a bad
/// grid, a run index out of range or a controller that cannot be built (a
/// library controller without a library).
pub fn survival(s: &Setup<'_>, grid: &BasinGrid, runs: &[usize], progress: &dyn Progress) -> crate::Result<Vec<bool>> {
    let c = grid.check()?;
    if let Some(k) = runs.iter().find(|k| **k >= grid.runs()) {
        return Err(bad_input(format!("basin run {k} is outside the grid's {} runs", grid.runs())));
    }
    s.policy(c, 0.0)?;
    // the runs of one push start branch from one walk up to it
    let mut starts: Vec<f64> = runs.iter().map(|k| grid.run(*k).1).collect();
    starts.sort_by(f64::total_cmp);
    starts.dedup();
    let walks: Vec<Walk<'_>> = starts
        .par_iter()
        .map(|p| s.walk_to(c, grid.at + p * s.gait.period, s.settings(false, Criterion::Physical)))
        .collect::<crate::Result<_>>()?;
    runs.par_iter()
        .map(|k| {
            let (j, p) = grid.run(*k);
            let start = grid.at + p * s.gait.period;
            let push = Push::impulse(start, grid.push_duration, HipForce::new(j, 0.0));
            let walk = &walks[starts.partition_point(|q| *q < p)];
            let survived = walk.survives(&[push], start + grid.window)?;
            progress.advance("");
            Ok(survived)
        })
        .collect()
}

/// The gait a map was run on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GaitId {
    /// Desired speed [m/s].
    pub speed: f64,
    /// Slope \[degrees\].
    pub slope_degrees: f64,
    /// Period \[s\].
    pub period: f64,
    /// DDP's value at the orbit start.
    pub value: Option<f64>,
}

impl GaitId {
    /// The identity of `g`.
    pub fn of(g: &GaitFile) -> Self {
        Self { speed: g.speed, slope_degrees: g.slope_degrees, period: g.period, value: g.ddp.value }
    }
}

/// `basin.json`, or one shard of it (`basin-shard-i-of-n.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct BasinFile {
    /// `"basin/2"`.
    pub schema: String,
    /// The robot model.
    pub robot: String,
    /// The runs.
    pub grid: BasinGrid,
    /// The gait the controller was made of.
    pub gait: GaitId,
    /// `"i/n"` for a shard, `None` for the whole map.
    pub shard: Option<String>,
    /// The run indices of this file (every one, in order, for the whole map).
    pub runs: Vec<usize>,
    /// Whether each of `runs` survived.
    pub survived: Vec<bool>,
    /// Runs that survived.
    pub survived_count: usize,
    /// Wall time of the runs \[s\] (of a merge: the sum of its shards').
    pub seconds: f64,
    /// The resolved configuration (TOML).
    pub config: String,
    /// When the file was written (seconds since the Unix epoch).
    pub created_unix: u64,
}

impl BasinFile {
    /// The runs of `grid` on setup `s`, as the whole map (`shard` `None`)
    /// or a shard, with a progress bar on `rep`.
    pub fn compute(s: &Setup<'_>, grid: &BasinGrid, shard: Option<Shard>, rep: &dyn Reporter) -> crate::Result<Self> {
        let runs = match shard {
            Some(sh) => grid.runs_of(sh),
            None => (0..grid.runs()).collect(),
        };
        Self::of_runs(s, grid, runs, shard.map(|sh| sh.to_string()), rep)
    }

    /// The runs `runs` of `grid` on setup `s` as a file labelled `shard`
    /// (`None`: the whole map, `runs` all of them in order).
    pub fn of_runs(
        s: &Setup<'_>,
        grid: &BasinGrid,
        runs: Vec<usize>,
        shard: Option<String>,
        rep: &dyn Reporter,
    ) -> crate::Result<Self> {
        let t0 = Instant::now();
        let bar = rep.progress("basin runs", runs.len() as u64);
        let survived = survival(s, grid, &runs, bar.as_ref())?;
        bar.finish();
        Ok(Self::new(s.cfg, s.gait, grid.clone(), shard, runs, survived, t0.elapsed().as_secs_f64()))
    }

    /// A file of the given runs and their survival.
    pub fn new(
        cfg: &Config,
        gait: &GaitFile,
        grid: BasinGrid,
        shard: Option<String>,
        runs: Vec<usize>,
        survived: Vec<bool>,
        seconds: f64,
    ) -> Self {
        Self {
            schema: BASIN_SCHEMA.into(),
            robot: ROBOT_ID.into(),
            grid,
            gait: GaitId::of(gait),
            shard,
            survived_count: survived.iter().filter(|s| **s).count(),
            runs,
            survived,
            seconds,
            config: cfg.to_toml(),
            created_unix: artifact::now_unix(),
        }
    }

    /// The file name of the map or of its shard.
    pub fn file_name(shard: Option<Shard>) -> String {
        match shard {
            Some(s) => format!("basin-shard-{}-of-{}.json", s.index, s.count),
            None => "basin.json".into(),
        }
    }
}

/// The whole map of `shards` (of one grid, gait and configuration, every
/// run exactly once); `Err` naming what differs, or the runs missing or
/// run twice.
pub fn merge(shards: &[BasinFile]) -> crate::Result<BasinFile> {
    let first = shards.first().ok_or_else(|| bad_input("no basin shard to merge"))?;
    let n = first.grid.runs();
    let mut survived: Vec<Option<bool>> = vec![None; n];
    for (i, s) in shards.iter().enumerate() {
        let name = s.shard.as_deref().unwrap_or("the whole map");
        if s.schema != BASIN_SCHEMA || s.runs.len() != s.survived.len() {
            return Err(bad_input(format!(
                "basin shard {name}: schema `{}` or its runs and results differ in length",
                s.schema
            )));
        }
        for (what, same) in [
            ("grid", s.grid == first.grid),
            ("gait", s.gait == first.gait),
            ("configuration", s.config == first.config),
        ] {
            if !same {
                return Err(bad_input(format!("basin shard {name} (file {i}) has another {what} than the first")));
            }
        }
        for (k, ok) in s.runs.iter().zip(&s.survived) {
            match survived.get_mut(*k) {
                Some(slot @ None) => *slot = Some(*ok),
                Some(Some(_)) => return Err(bad_input(format!("basin run {k} is in two shards (one is {name})"))),
                None => return Err(bad_input(format!("basin shard {name} has run {k}, outside the grid's {n}"))),
            }
        }
    }
    let missing: Vec<usize> = (0..n).filter(|k| survived[*k].is_none()).collect();
    if !missing.is_empty() {
        return Err(bad_input(format!(
            "{} of the {n} basin runs are in no shard (first: {:?}); run the missing shards",
            missing.len(),
            &missing[..missing.len().min(8)]
        )));
    }
    let mut merged = first.clone();
    merged.shard = None;
    merged.runs = (0..n).collect();
    merged.survived = survived.into_iter().map(|s| s.unwrap_or(false)).collect();
    merged.survived_count = merged.survived.iter().filter(|s| **s).count();
    merged.seconds = shards.iter().map(|s| s.seconds).sum();
    merged.created_unix = artifact::now_unix();
    Ok(merged)
}

/// Reads the shards `basin-shard-*-of-*.json` of `dir`.
pub fn read_shards(dir: &Path) -> crate::Result<Vec<BasinFile>> {
    let mut paths: Vec<_> = std::fs::read_dir(dir)
        .io_context(|| format!("reading {}", dir.display()))?
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .and_then(|f| f.to_str())
                .is_some_and(|f| f.starts_with("basin-shard-") && f.ends_with(".json"))
        })
        .collect();
    paths.sort();
    if paths.is_empty() {
        return Err(bad_input(format!(
            "{} holds no basin shard (basin-shard-i-of-n.json); run `cargo xtask basin --shard i/n`",
            dir.display()
        )));
    }
    paths.iter().map(|p| artifact::read_artifact(p, BASIN_SCHEMA, "basin map", "cargo xtask basin")).collect()
}

/// The basin figure of maps of one grid: one panel per map, survived in
/// green, fell in orange.
pub fn figure(maps: &[(&str, &BasinFile)], path: &Path) -> crate::Result<()> {
    let panels = maps
        .iter()
        .map(|(name, m)| {
            let pts = |want: bool| -> Vec<(f64, f64)> {
                m.runs
                    .iter()
                    .zip(&m.survived)
                    .filter(|(_, o)| **o == want)
                    .map(|(k, _)| {
                        let (j, p) = m.grid.run(*k);
                        (p, j)
                    })
                    .collect()
            };
            Panel {
                title: format!("{name}: survived {} of {}", m.survived_count, m.survived.len()),
                xlabel: format!("push start after t = {} s [fraction of the period]", m.grid.at),
                ylabel: "impulse [N s] (+ forward)".into(),
                series: vec![
                    Series {
                        label: "survived".into(),
                        points: pts(true),
                        color: PALETTE[2],
                        style: crate::plots::Style::Points,
                    },
                    Series {
                        label: "fell".into(),
                        points: pts(false),
                        color: PALETTE[3],
                        style: crate::plots::Style::Points,
                    },
                ],
                ..Default::default()
            }
        })
        .collect();
    save(&Figure { panels, columns: maps.len(), panel_size: (560, 460) }, path)
}
