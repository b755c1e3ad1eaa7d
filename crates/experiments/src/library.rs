//! `cargo xtask library`: a family of optimal periodic gaits over a grid of
//! walking speeds and ground slopes (the paper's section 5, future work),
//! built with continuation, and the library controller over all their local
//! models.
//!
//! Continuation (`library.continuation`):
//!
//! * `"always"` (default): the point nearest to `(cost.desired_speed, 0
//!   deg)` from the default guess, then rings of grid points around it
//!   (grid steps along the axes, `|di| + |dj|`), each warm-started from the
//!   collocation solution of its nearest solved point of the inner rings
//!   (distance in units of 0.1 m/s and 10 degrees), the default guess if
//!   that start fails. With rings along the axes every point is continued
//!   from a neighbour one step away in speed or in slope, never from a
//!   diagonal one: on the default grid the diagonal start from (0.5 m/s, 0
//!   deg) takes (0.4 m/s, -10 deg) to J = 4.987950, its axis neighbour
//!   (0.5 m/s, -10 deg) to 4.825821 (RESULTS.md). Points run in parallel as
//!   soon as their start is settled (not ring by ring; the starts are the
//!   same).
//! * `"fallback"`: every grid point first from the default guess, all in
//!   parallel; a point where that fails is then warm-started from its
//!   nearest solved neighbour, in waves, retried whenever a nearer neighbour
//!   has been solved. Measured on the default 7 x 5 grid (RESULTS.md): 22 s
//!   and 33 gaits against 49 s and 32 (the default guess needs fewer SQP
//!   iterations than a neighbour's gait at most points), but the gaits are
//!   other local optima, and the library controller does worse with them on
//!   the 10 degree incline.
//!
//! A gait is kept only when DDP converged from a feasible collocation gait
//! (max violation <= 1e-8; the SQP status is recorded, since on slopes it
//! often stops at its iteration limit at a feasible point); everything else
//! is listed in `failures` with its reasons (every start tried), never kept.

use biped5::{NU, NX};
use std::path::Path;
use std::time::Instant;

use collocation::transcription::{PeriodicTrajectory, Phase};
use nalgebra::SVector;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::artifact::{self, Failure, GaitFile, LIBRARY_SCHEMA, LibraryFile, ROBOT_ID};
use crate::config::{Config, Continuation};
use crate::plots::{Figure, PALETTE, Panel, Series, save};
use crate::{IoContext, Quiet, Reporter, bad_input, optimize};

fn trajectory_of(g: &GaitFile) -> PeriodicTrajectory<NX, NU> {
    PeriodicTrajectory {
        phases: vec![Phase {
            states: g.collocation.states.iter().map(|x| SVector::from(*x)).collect(),
            controls: g.collocation.controls.iter().map(|u| SVector::from(*u)).collect(),
            duration: g.period,
        }],
    }
}

/// Why a gait is not kept (`None`: keep it).
fn rejection(g: &GaitFile) -> Option<String> {
    if g.collocation.max_violation > 1e-8 || !g.collocation.max_violation.is_finite() {
        return Some(format!(
            "collocation {} with violation {:.1e}",
            g.collocation.status, g.collocation.max_violation
        ));
    }
    if g.ddp.status != Some(ddp::DdpStatus::Converged) {
        return Some(format!("DDP {}", g.ddp.status.map_or("not run".to_string(), |s| s.to_string())));
    }
    None
}

/// Solves one grid point from each start in turn until a gait is kept
/// (`None`: the default guess). With `collocation.multi_start` a neighbour
/// joins the multi-start's structured starts, which are the default guess,
/// so the first start alone is solved: the best of the neighbour and the
/// structured starts is kept.
fn solve_point(cfg: &Config, speed: f64, slope: f64, starts: &[Option<&GaitFile>]) -> (Option<GaitFile>, Vec<String>) {
    let mut why = Vec::new();
    let starts = if cfg.collocation.multi_start { &starts[..starts.len().min(1)] } else { starts };
    for start in starts {
        let (name, guess) = match start {
            Some(n) => {
                let name = format!("the neighbour ({} m/s, {} deg)", n.speed, n.slope_degrees);
                (name.clone(), Some((name, trajectory_of(n))))
            }
            None => ("the default guess".to_string(), None),
        };
        match optimize::optimize_gait_from(cfg, speed, slope, guess, &Quiet) {
            Ok(g) => match rejection(&g) {
                None => return (Some(g), why),
                Some(r) => why.push(format!("from {name}: {r}")),
            },
            Err(e) => why.push(format!("from {name}: {e:#}")),
        }
    }
    (None, why)
}

/// The checkpoints of a library build: every solve of a grid point from
/// its starts, written atomically to `<out>/library-checkpoints/` as it
/// finishes, so that a build that is killed resumes where it stopped. The
/// directory holds the configuration it was made with; a build with another
/// configuration refuses to resume from it. It is removed once
/// `library.json` is written.
pub struct Checkpoints {
    dir: std::path::PathBuf,
    /// Checkpoints that could not be written (the build goes on without them).
    unwritten: std::sync::Mutex<Vec<String>>,
}

/// Schema of one checkpoint.
pub const CHECKPOINT_SCHEMA: &str = "library-checkpoint/2";

#[derive(Serialize, Deserialize)]
struct Checkpoint {
    schema: String,
    key: String,
    gait: Option<GaitFile>,
    why: Vec<String>,
}

impl Checkpoints {
    /// The checkpoints of a build of `cfg` into `out`: resumed when the
    /// directory exists with the same configuration, `Err` (exit 2) when it
    /// holds another one.
    pub fn open(out: &Path, cfg: &Config) -> crate::Result<Self> {
        let dir = out.join("library-checkpoints");
        let config = cfg.to_toml();
        let stored = dir.join("config.toml");
        match std::fs::read_to_string(&stored) {
            Ok(text) if text == config => {}
            Ok(_) => {
                return Err(bad_input(format!(
                    "{} holds the checkpoints of a library build with another configuration;                      rerun with that configuration to resume it, or remove the directory to start afresh",
                    dir.display()
                )));
            }
            Err(_) => artifact::write_atomic(&stored, config.as_bytes())?,
        }
        Ok(Self { dir, unwritten: std::sync::Mutex::new(Vec::new()) })
    }

    fn path(&self, key: &str) -> std::path::PathBuf {
        let name: String =
            key.chars().map(|c| if c.is_ascii_alphanumeric() || c == '.' || c == '-' { c } else { '_' }).collect();
        self.dir.join(format!("{name}.json"))
    }

    /// The stored solve of `key`, if a readable one of this key exists.
    fn load(&self, key: &str) -> Option<(Option<GaitFile>, Vec<String>)> {
        let text = std::fs::read_to_string(self.path(key)).ok()?;
        let c: Checkpoint = serde_json::from_str(&text).ok()?;
        (c.schema == CHECKPOINT_SCHEMA && c.key == key && c.gait.as_ref().is_none_or(|g| g.validate().is_ok()))
            .then_some((c.gait, c.why))
    }

    /// Stores the solve of `key`; a checkpoint that cannot be written only
    /// costs the resume, and is reported by [`Checkpoints::unwritten`].
    fn store(&self, key: &str, res: &(Option<GaitFile>, Vec<String>)) {
        let c =
            Checkpoint { schema: CHECKPOINT_SCHEMA.into(), key: key.into(), gait: res.0.clone(), why: res.1.clone() };
        if let Err(e) = artifact::write_json(&self.path(key), &c) {
            self.unwritten.lock().unwrap_or_else(|p| p.into_inner()).push(format!("{key}: {e:#}"));
        }
    }

    /// The checkpoints that could not be written, with the reason.
    pub fn unwritten(&self) -> Vec<String> {
        self.unwritten.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }

    /// Removes the checkpoints (the library is written).
    pub fn remove(self) -> crate::Result<()> {
        std::fs::remove_dir_all(&self.dir).io_context(|| format!("removing {}", self.dir.display()))
    }
}

/// One grid point of a library build solved as the build solves it: from
/// `start` (then the default guess) or from the default guess alone; the
/// gait kept, or the reasons every start failed (a [`ContinuationPlan`]
/// driven elsewhere completes its points with this).
pub fn solve_point_from(
    cfg: &Config,
    speed: f64,
    slope: f64,
    start: Option<&GaitFile>,
) -> (Option<GaitFile>, Vec<String>) {
    solve_point(cfg, speed, slope, &starts_of(start))
}

/// The checkpoint of a solve of (`speed`, `slope`) from `starts`.
fn checkpoint_key(speed: f64, slope: f64, starts: &[Option<&GaitFile>]) -> String {
    let from: Vec<String> = starts
        .iter()
        .map(|s| s.map_or("default".to_string(), |g| format!("{:.6}_{:.6}", g.speed, g.slope_degrees)))
        .collect();
    format!("{speed:.6}_{slope:.6}-from-{}", from.join("+"))
}

/// [`solve_point`] through the checkpoints: a solve already stored for the
/// same point and starts is read back instead of being run again.
fn solve_point_checkpointed(
    cfg: &Config,
    speed: f64,
    slope: f64,
    starts: &[Option<&GaitFile>],
    checkpoints: Option<&Checkpoints>,
) -> (Option<GaitFile>, Vec<String>) {
    let Some(cp) = checkpoints else { return solve_point(cfg, speed, slope, starts) };
    let key = checkpoint_key(speed, slope, starts);
    if let Some(res) = cp.load(&key) {
        return res;
    }
    let res = solve_point(cfg, speed, slope, starts);
    cp.store(&key, &res);
    res
}

/// One grid point's slot in a [`ContinuationPlan`].
enum Slot<G> {
    Waiting,
    Running,
    Solved(Box<G>),
    Failed(Vec<String>),
}

/// The schedule of the `"always"` continuation, apart from whoever runs
/// the solves (rayon in [`build`], the shards of [`build_shard`], a Dask
/// client from Python): each point is warm-started from its nearest solved
/// point of the inner rings (`dist`; ties to the inner ring, then to grid
/// order), the default guess after it, or from the default guess alone
/// when no inner point was solved. A point is ready once that choice is
/// settled, i.e. when its nearest inner point that did not fail is solved,
/// not when its whole ring is done; the starts, and so the gaits, are those
/// of solving ring by ring.
pub struct ContinuationPlan<G> {
    /// The points in (ring, grid) order.
    order: Vec<(usize, usize)>,
    /// For each point, the points of the inner rings, nearest first.
    candidates: Vec<Vec<usize>>,
    slots: Vec<Slot<G>>,
}

/// A point of a [`ContinuationPlan`] whose start is settled.
#[derive(Debug, Clone, PartialEq)]
pub struct ReadyPoint<G> {
    /// Its index in the plan's (ring, grid) order.
    pub index: usize,
    /// Its (speed, slope) grid indices.
    pub point: (usize, usize),
    /// The solved gait it starts from (then the default guess), `None`: the default guess alone.
    pub start: Option<G>,
}

impl<G: Clone> ContinuationPlan<G> {
    /// The plan over `points`, in rings `ring(p)` around the seed (ring 0).
    pub fn new(
        points: &[(usize, usize)],
        ring: &dyn Fn((usize, usize)) -> usize,
        dist: &dyn Fn((usize, usize), (usize, usize)) -> f64,
    ) -> Self {
        let mut order = points.to_vec();
        order.sort_by_key(|p| ring(*p));
        let n = order.len();
        // the stable sort keeps (ring, grid) order on ties, as the ring-by-ring `nearest` does
        let candidates: Vec<Vec<usize>> = order
            .iter()
            .map(|p| {
                let mut c: Vec<usize> = (0..n).filter(|&k| ring(order[k]) < ring(*p)).collect();
                c.sort_by(|&a, &b| dist(order[a], *p).total_cmp(&dist(order[b], *p)));
                c
            })
            .collect();
        Self { order, candidates, slots: (0..n).map(|_| Slot::Waiting).collect() }
    }

    /// The points in (ring, grid) order.
    pub fn points(&self) -> &[(usize, usize)] {
        &self.order
    }

    /// The start of point `k` once settled: `Some(Some(c))` from point `c`,
    /// `Some(None)` from the default guess; `None` while a nearer inner point
    /// that may succeed is not done.
    fn settled(&self, k: usize) -> Option<Option<usize>> {
        for &c in &self.candidates[k] {
            match self.slots[c] {
                Slot::Solved(_) => return Some(Some(c)),
                Slot::Failed(_) => {}
                Slot::Waiting | Slot::Running => return None,
            }
        }
        Some(None)
    }

    /// Every waiting point whose start is settled, now marked as running.
    pub fn take_ready(&mut self) -> Vec<ReadyPoint<G>> {
        let ready: Vec<(usize, Option<usize>)> = (0..self.slots.len())
            .filter(|&k| matches!(self.slots[k], Slot::Waiting))
            .filter_map(|k| self.settled(k).map(|start| (k, start)))
            .collect();
        ready
            .into_iter()
            .map(|(k, start)| {
                self.slots[k] = Slot::Running;
                let start = start.and_then(|c| match &self.slots[c] {
                    Slot::Solved(g) => Some(g.as_ref().clone()),
                    _ => None,
                });
                ReadyPoint { index: k, point: self.order[k], start }
            })
            .collect()
    }

    /// Records the result of point `k` (taken by [`Self::take_ready`]):
    /// its gait, or the reasons every start failed. `Err` if `k` is not a
    /// running point of the plan.
    pub fn complete(&mut self, k: usize, result: Result<G, Vec<String>>) -> crate::Result<()> {
        match self.slots.get(k) {
            Some(Slot::Running) => {}
            _ => return Err(bad_input(format!("point {k} of the continuation is not running"))),
        }
        self.slots[k] = match result {
            Ok(g) => Slot::Solved(Box::new(g)),
            Err(why) => Slot::Failed(why),
        };
        Ok(())
    }

    /// Whether point `k` has its result.
    pub fn is_completed(&self, k: usize) -> bool {
        matches!(self.slots.get(k), Some(Slot::Solved(_) | Slot::Failed(_)))
    }

    /// Points not yet completed.
    pub fn remaining(&self) -> usize {
        self.slots.iter().filter(|s| matches!(s, Slot::Waiting | Slot::Running)).count()
    }

    /// Every point, in (ring, grid) order, with its gait or the reasons it
    /// failed; `Err` naming the points not completed.
    pub fn into_results(self) -> crate::Result<Vec<((usize, usize), Result<G, Vec<String>>)>> {
        let open: Vec<(usize, usize)> = self
            .order
            .iter()
            .zip(&self.slots)
            .filter(|(_, s)| matches!(s, Slot::Waiting | Slot::Running))
            .map(|(p, _)| *p)
            .collect();
        if !open.is_empty() {
            return Err(bad_input(format!("the continuation has {} points not solved: {open:?}", open.len())));
        }
        Ok(self
            .order
            .into_iter()
            .zip(self.slots)
            .map(|(p, slot)| match slot {
                Slot::Solved(g) => (p, Ok(*g)),
                Slot::Failed(why) => (p, Err(why)),
                Slot::Waiting | Slot::Running => unreachable!("checked above"),
            })
            .collect())
    }
}

/// A solve of one grid point from the given starts (a gait `G` or the
/// default guess), tried in order: the gait or the reasons it failed.
type SolvePoint<'a, G> = dyn Fn((usize, usize), &[Option<&G>]) -> (Option<G>, Vec<String>) + Sync + 'a;

/// The starts of a ready point, tried in order.
fn starts_of<G>(start: Option<&G>) -> Vec<Option<&G>> {
    match start {
        Some(g) => vec![Some(g), None],
        None => vec![None],
    }
}

/// A [`ContinuationPlan`] run by rayon tasks.
struct Outward<'a, G> {
    plan: std::sync::Mutex<ContinuationPlan<G>>,
    solve: &'a SolvePoint<'a, G>,
}

impl<G: Clone + Send + Sync> Outward<'_, G> {
    fn lock(&self) -> std::sync::MutexGuard<'_, ContinuationPlan<G>> {
        // a panic in one solve poisons the lock while the other tasks finish;
        // `rayon::scope` then resumes the panic
        self.plan.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Solves a ready point, then spawns the points its result settled.
    fn run<'s>(&'s self, scope: &rayon::Scope<'s>, r: ReadyPoint<G>) {
        let (gait, why) = (self.solve)(r.point, &starts_of(r.start.as_ref()));
        let next = {
            let mut plan = self.lock();
            plan.complete(r.index, gait.ok_or(why)).expect("a point taken from the plan is running");
            plan.take_ready()
        };
        for r in next {
            scope.spawn(move |s| self.run(s, r));
        }
    }
}

/// The `"always"` continuation ([`ContinuationPlan`]) run in this process:
/// each finished point spawns the points it settled as rayon tasks (the
/// solves' own parallel loops share the pool), so only the idle time
/// waiting for the slowest gait of a ring is gone. Returns every point, in
/// (ring, grid) order, with its gait or the reasons it failed.
fn continuation_outward<G: Clone + Send + Sync>(
    points: &[(usize, usize)],
    ring: &(dyn Fn((usize, usize)) -> usize + Sync),
    dist: &(dyn Fn((usize, usize), (usize, usize)) -> f64 + Sync),
    solve: &SolvePoint<'_, G>,
) -> Vec<((usize, usize), Result<G, Vec<String>>)> {
    let outward = Outward { plan: std::sync::Mutex::new(ContinuationPlan::new(points, ring, dist)), solve };
    rayon::scope(|scope| {
        let first = outward.lock().take_ready();
        for r in first {
            let o = &outward;
            scope.spawn(move |s| o.run(s, r));
        }
    });
    // the scope resumes any panic of a task, so the lock is not poisoned here,
    // and it waits for every task it spawned, so every point is settled
    let plan = outward.plan.into_inner().expect("not poisoned: rayon::scope resumed no panic");
    plan.into_results().expect("the scope ended with every point solved")
}

/// The grid of a library build: `cfg.library.speeds` x `cfg.library.slopes`,
/// with the seed of the continuation (the point nearest to
/// `(cost.desired_speed, 0 deg)`) and its distance (units of 0.1 m/s and
/// 10 degrees).
pub struct Grid {
    /// Speeds [m/s].
    pub speeds: Vec<f64>,
    /// Slopes \[degrees\].
    pub slopes: Vec<f64>,
    /// Every (speed, slope) index pair, in grid order.
    pub points: Vec<(usize, usize)>,
    /// The seed of the continuation.
    pub seed: (usize, usize),
}

impl Grid {
    /// The grid of `cfg`, `Err` for an empty grid or a value out of range.
    pub fn of(cfg: &Config) -> crate::Result<Self> {
        let (speeds, slopes) = (&cfg.library.speeds, &cfg.library.slopes);
        if speeds.is_empty() || slopes.is_empty() {
            return Err(bad_input("config keys `library.speeds` and `library.slopes` must not be empty"));
        }
        for (key, vals, lo, hi) in [("library.speeds", speeds, 0.05, 3.0), ("library.slopes", slopes, -45.0, 45.0)] {
            if let Some(v) = vals.iter().find(|v| !(v.is_finite() && **v > lo && **v < hi)) {
                return Err(bad_input(format!("config key `{key}`: {v} is outside ({lo}, {hi})")));
            }
        }
        let points: Vec<(usize, usize)> =
            (0..speeds.len()).flat_map(|i| (0..slopes.len()).map(move |j| (i, j))).collect();
        let mut grid = Self { speeds: speeds.clone(), slopes: slopes.clone(), points, seed: (0, 0) };
        let nominal = (cfg.cost.desired_speed, 0.0);
        grid.seed = *grid
            .points
            .iter()
            .min_by(|a, b| Self::d2(grid.at(**a), nominal).total_cmp(&Self::d2(grid.at(**b), nominal)))
            .expect("the grid is not empty");
        Ok(grid)
    }

    /// Squared distance of two (speed, slope) pairs.
    fn d2(a: (f64, f64), b: (f64, f64)) -> f64 {
        ((a.0 - b.0) / 0.1).powi(2) + ((a.1 - b.1) / 10.0).powi(2)
    }

    /// (speed [m/s], slope \[degrees\]) of a grid point.
    pub fn at(&self, p: (usize, usize)) -> (f64, f64) {
        (self.speeds[p.0], self.slopes[p.1])
    }

    /// Squared distance of two grid points.
    pub fn dist(&self, a: (usize, usize), b: (usize, usize)) -> f64 {
        Self::d2(self.at(a), self.at(b))
    }

    /// Ring of a grid point: grid steps from the seed along the axes.
    pub fn ring(&self, p: (usize, usize)) -> usize {
        p.0.abs_diff(self.seed.0) + p.1.abs_diff(self.seed.1)
    }

    /// The checkpoint of a ready point's solve.
    fn checkpoint_key(&self, r: &ReadyPoint<GaitFile>) -> String {
        let (v, s) = self.at(r.point);
        checkpoint_key(v, s, &starts_of(r.start.as_ref()))
    }

    /// The `"always"` continuation over the grid.
    pub fn plan<G: Clone>(&self) -> ContinuationPlan<G> {
        ContinuationPlan::new(&self.points, &|p| self.ring(p), &|a, b| self.dist(a, b))
    }

    /// The library file of the results of every grid point.
    pub fn library(
        &self,
        cfg: &Config,
        results: Vec<((usize, usize), Result<GaitFile, Vec<String>>)>,
        seconds: f64,
    ) -> LibraryFile {
        let mut solved = Vec::new();
        let mut failures = Vec::new();
        for (p, res) in results {
            match res {
                Ok(g) => solved.push((p, g)),
                Err(why) => failures.push(Failure { speed: self.at(p).0, slope: self.at(p).1, reason: why.join("; ") }),
            }
        }
        solved.sort_by_key(|a| a.0);
        LibraryFile {
            schema: LIBRARY_SCHEMA.into(),
            robot: ROBOT_ID.into(),
            speeds: self.speeds.clone(),
            slopes: self.slopes.clone(),
            gaits: solved.into_iter().map(|(_, g)| g).collect(),
            failures,
            seconds,
            config: cfg.to_toml(),
            created_unix: artifact::now_unix(),
        }
    }
}

/// Builds the library over `cfg.library.speeds` x `cfg.library.slopes`.
pub fn build(cfg: &Config, rep: &dyn Reporter, checkpoints: Option<&Checkpoints>) -> crate::Result<LibraryFile> {
    let t0 = Instant::now();
    let grid = Grid::of(cfg)?;
    let (speeds, slopes, points, seed) = (&grid.speeds, &grid.slopes, &grid.points, grid.seed);
    let at = |p: (usize, usize)| grid.at(p);
    let v = rep.wants_lines();
    if v {
        let how = if cfg.library.continuation == Continuation::Always {
            format!("continuation outward from v = {} m/s, slope {} deg", speeds[seed.0], slopes[seed.1])
        } else {
            "each from the default guess, then from its nearest solved neighbour where that fails".to_string()
        };
        rep.line(&format!(
            "library: {} speeds x {} slopes = {} gaits, {how}",
            speeds.len(),
            slopes.len(),
            points.len()
        ));
    }
    let bar = rep.progress("gaits", points.len() as u64);
    type Attempt = ((usize, usize), (Option<GaitFile>, Vec<String>));
    let tick = |p: (usize, usize)| {
        bar.advance(&format!("last: {} m/s, {} deg", at(p).0, at(p).1));
    };
    // index in `solved` of the solved point nearest to `p`
    let nearest = |solved: &[((usize, usize), GaitFile)], p: (usize, usize)| {
        (0..solved.len()).min_by(|a, b| grid.dist(solved[*a].0, p).total_cmp(&grid.dist(solved[*b].0, p)))
    };
    if cfg.library.continuation == Continuation::Always {
        let results = continuation_outward(points, &|p| grid.ring(p), &|a, b| grid.dist(a, b), &|p, starts| {
            let res = solve_point_checkpointed(cfg, at(p).0, at(p).1, starts, checkpoints);
            tick(p);
            res
        });
        bar.finish();
        return Ok(grid.library(cfg, results, t0.elapsed().as_secs_f64()));
    }
    let mut solved: Vec<((usize, usize), GaitFile)> = Vec::new();
    let mut failures: Vec<((usize, usize), Result<GaitFile, Vec<String>>)> = Vec::new();
    {
        // every point from the default guess, all at once
        let results: Vec<Attempt> = points
            .par_iter()
            .map(|p| {
                let res = solve_point_checkpointed(cfg, at(*p).0, at(*p).1, &[None], checkpoints);
                tick(*p);
                (*p, res)
            })
            .collect();
        // (point, reasons so far, neighbours tried)
        let mut pending: Vec<((usize, usize), Vec<String>, Vec<(usize, usize)>)> = Vec::new();
        for (p, (g, why)) in results {
            match g {
                Some(g) => solved.push((p, g)),
                None => pending.push((p, why, Vec::new())),
            }
        }
        // continuation for the rest: waves, each point from its nearest solved
        // neighbour not tried yet, until a wave has nothing new to try
        loop {
            let wave: Vec<usize> = (0..pending.len())
                .filter(|k| {
                    // only when the nearest solved point overall is new to this point
                    let p = &pending[*k];
                    nearest(&solved, p.0).is_some_and(|i| !p.2.contains(&solved[i].0))
                })
                .collect();
            if wave.is_empty() {
                break;
            }
            bar.extend(wave.len() as u64);
            let results: Vec<(usize, (usize, usize), (Option<GaitFile>, Vec<String>))> = wave
                .par_iter()
                .map(|k| {
                    let p = pending[*k].0;
                    // the wave holds only points with a solved neighbour
                    let i = nearest(&solved, p).expect("a solved neighbour");
                    let res = solve_point_checkpointed(cfg, at(p).0, at(p).1, &[Some(&solved[i].1)], checkpoints);
                    tick(p);
                    (*k, solved[i].0, res)
                })
                .collect();
            for (k, q, (g, why)) in results {
                pending[k].2.push(q);
                match g {
                    Some(g) => solved.push((pending[k].0, g)),
                    None => pending[k].1.extend(why),
                }
            }
            pending.retain(|(p, ..)| !solved.iter().any(|(q, _)| q == p));
        }
        failures.extend(pending.into_iter().map(|(p, why, _)| (p, Err(why))));
    }
    bar.finish();
    let results = solved.into_iter().map(|(p, g)| (p, Ok(g))).chain(failures).collect();
    Ok(grid.library(cfg, results, t0.elapsed().as_secs_f64()))
}

/// One of `count` shards of a library build (1-based, as in `--shard 2/4`):
/// the shard owns every `count`-th point of the continuation's (ring, grid)
/// order, starting at its `index`-th, so that each ring is spread over the
/// shards.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// 1..=count.
    pub index: usize,
    /// Number of shards, >= 1.
    pub count: usize,
}

impl Shard {
    /// Whether the shard owns the point of (ring, grid) order `k`.
    pub fn owns(&self, k: usize) -> bool {
        k % self.count == self.index - 1
    }
}

impl std::str::FromStr for Shard {
    type Err = crate::Error;

    /// `"i/n"` with 1 <= i <= n.
    fn from_str(text: &str) -> crate::Result<Self> {
        let parsed = text.split_once('/').and_then(|(i, n)| Some((i.trim().parse().ok()?, n.trim().parse().ok()?)));
        match parsed {
            Some((index, count)) if index >= 1 && index <= count => Ok(Self { index, count }),
            _ => Err(bad_input(format!("shard `{text}` must be `i/n` with 1 <= i <= n, e.g. `1/4`"))),
        }
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// What one run of a shard did.
#[derive(Debug, Clone, Serialize)]
pub struct ShardReport {
    /// `"i/n"`.
    pub shard: String,
    /// Points of this shard solved (or read back from its own checkpoints).
    pub solved: usize,
    /// Points of the other shards read from their checkpoints.
    pub read: usize,
    /// Points of this shard still open: they wait for points of other shards.
    pub remaining: usize,
    /// (speed, slope) of the other shards' points they wait for.
    pub waiting_for: Vec<(f64, f64)>,
}

/// `Err` (bad input) unless `cfg` builds with the `"always"` continuation.
pub fn require_always(cfg: &Config, what: &str) -> crate::Result<()> {
    if cfg.library.continuation == Continuation::Always {
        Ok(())
    } else {
        Err(bad_input(format!(
            "{what} needs `library.continuation = \"always\"` (its schedule is a fixed graph of starts); \
             the `\"fallback\"` waves depend on the whole grid's results"
        )))
    }
}

/// One shard of a library build of `cfg` whose shards share `checkpoints`
/// (the same output directory, e.g. on a cluster's shared file system).
///
/// The shard walks the whole continuation: it solves its own points as
/// their starts are settled, writing each as a checkpoint, and reads the
/// other shards' points from their checkpoints, waiting up to `wait` for
/// those it needs. Each point is solved from the start of the
/// single-process build, so the shards' checkpoints merged ([`merge`]) are
/// that build's library. A shard that stops with points open (the other
/// shards are behind) resumes from its checkpoints when run again.
pub fn build_shard(
    cfg: &Config,
    shard: Shard,
    checkpoints: &Checkpoints,
    wait: std::time::Duration,
    rep: &dyn Reporter,
) -> crate::Result<ShardReport> {
    require_always(cfg, "a sharded library build")?;
    let grid = Grid::of(cfg)?;
    let mut plan = grid.plan::<GaitFile>();
    let owned: Vec<usize> = (0..grid.points.len()).filter(|k| shard.owns(*k)).collect();
    if rep.wants_lines() {
        rep.line(&format!(
            "library shard {shard}: {} of the {} grid points, continuation outward from v = {} m/s, slope {} deg",
            owned.len(),
            grid.points.len(),
            grid.at(grid.seed).0,
            grid.at(grid.seed).1
        ));
    }
    let bar = rep.progress("gaits of this shard", owned.len() as u64);
    let deadline = Instant::now() + wait;
    let (mut solved, mut read) = (0, 0);
    let mut foreign: Vec<ReadyPoint<GaitFile>> = Vec::new();
    loop {
        let (mine, theirs): (Vec<_>, Vec<_>) = plan.take_ready().into_iter().partition(|r| shard.owns(r.index));
        foreign.extend(theirs);
        let results: Vec<(usize, (Option<GaitFile>, Vec<String>))> = mine
            .par_iter()
            .map(|r| {
                let (v, s) = grid.at(r.point);
                let res = solve_point_checkpointed(cfg, v, s, &starts_of(r.start.as_ref()), Some(checkpoints));
                bar.advance(&format!("last: {v} m/s, {s} deg"));
                (r.index, res)
            })
            .collect();
        let mut progressed = !results.is_empty();
        for (k, (g, why)) in results {
            plan.complete(k, g.ok_or(why))?;
            solved += 1;
        }
        let mut open = Vec::new();
        for r in foreign.drain(..) {
            match checkpoints.load(&grid.checkpoint_key(&r)) {
                Some((g, why)) => {
                    plan.complete(r.index, g.ok_or(why))?;
                    read += 1;
                    progressed = true;
                }
                None => open.push(r),
            }
        }
        foreign = open;
        let remaining = owned.iter().filter(|k| !plan.is_completed(**k)).count();
        if remaining == 0 || (!progressed && Instant::now() >= deadline) {
            bar.finish();
            return Ok(ShardReport {
                shard: shard.to_string(),
                solved,
                read,
                remaining,
                waiting_for: if remaining == 0 {
                    Vec::new()
                } else {
                    foreign.iter().map(|r| grid.at(r.point)).collect()
                },
            });
        }
        if !progressed {
            std::thread::sleep(std::time::Duration::from_millis(200));
        }
    }
}

/// The library of the shards' checkpoints of a build of `cfg` (every point
/// solved by some shard, [`build_shard`]): `Err` (exit 2) naming the points
/// no shard has solved yet. Its `seconds` are the merge's.
pub fn merge(cfg: &Config, checkpoints: &Checkpoints) -> crate::Result<LibraryFile> {
    require_always(cfg, "merging a sharded library build")?;
    let t0 = Instant::now();
    let grid = Grid::of(cfg)?;
    let mut plan = grid.plan::<GaitFile>();
    let mut missing = Vec::new();
    loop {
        let ready = plan.take_ready();
        if ready.is_empty() {
            break;
        }
        for r in ready {
            match checkpoints.load(&grid.checkpoint_key(&r)) {
                Some((g, why)) => plan.complete(r.index, g.ok_or(why))?,
                None => missing.push(grid.at(r.point)),
            }
        }
    }
    if !missing.is_empty() {
        return Err(bad_input(format!(
            "{} of the {} grid points are not solved by any shard yet: (m/s, deg) {missing:?}, and {} that start from them; \
             run the shards (`cargo xtask library --shard i/n`) until each reports no point open",
            missing.len(),
            grid.points.len(),
            plan.remaining() - missing.len()
        )));
    }
    Ok(grid.library(cfg, plan.into_results()?, t0.elapsed().as_secs_f64()))
}

/// Spectral radius of a gait's closed-loop Floquet multipliers.
fn spectral_radius(g: &GaitFile) -> f64 {
    g.ddp.floquet_multipliers.iter().map(|m| m[0].hypot(m[1])).fold(0.0, f64::max)
}

/// Reports the summary table.
pub fn print_summary(lib: &LibraryFile, rep: &dyn Reporter) {
    rep.line(&format!(
        "  {:>6} {:>7} {:>8} {:>8} {:>10} {:>10} {:>8} {:>9} {:>9}",
        "v_d", "slope", "T [s]", "step [m]", "J", "V(x0)", "DDP its", "rho", "SQP"
    ));
    for g in &lib.gaits {
        rep.line(&format!(
            "  {:>6.2} {:>7.1} {:>8.4} {:>8.4} {:>10.4} {:>10.4} {:>8} {:>9.4} {:>9}",
            g.speed,
            g.slope_degrees,
            g.period,
            g.step_length,
            g.collocation.cost,
            g.ddp.value.unwrap_or(f64::NAN),
            g.ddp.iterations,
            spectral_radius(g),
            g.collocation.status
        ));
    }
    for f in &lib.failures {
        rep.line(&format!("  {:>6.2} {:>7.1}  left out: {}", f.speed, f.slope, f.reason));
    }
    rep.line(&format!(
        "  {} of {} gaits kept, {} left out, built in {:.1} s",
        lib.gaits.len(),
        lib.gaits.len() + lib.failures.len(),
        lib.failures.len(),
        lib.seconds
    ));
}

/// The figure of J, T and step length over the grid (one line per slope).
pub fn figure(lib: &LibraryFile, out: &Path) -> crate::Result<()> {
    let mut panels = Vec::new();
    for (title, ylabel, f) in [
        ("cost J of the gaits", "J", (|g: &GaitFile| g.collocation.cost) as fn(&GaitFile) -> f64),
        ("period T", "T [s]", |g: &GaitFile| g.period),
        ("step length", "step [m]", |g: &GaitFile| g.step_length),
    ] {
        let mut p =
            Panel { title: title.into(), xlabel: "v_d [m/s]".into(), ylabel: ylabel.into(), ..Default::default() };
        for (k, s) in lib.slopes.iter().enumerate() {
            let pts: Vec<(f64, f64)> =
                lib.gaits.iter().filter(|g| (g.slope_degrees - *s).abs() < 1e-6).map(|g| (g.speed, f(g))).collect();
            if !pts.is_empty() {
                let mut ser = Series::line(format!("slope {s} deg"), pts, PALETTE[k % PALETTE.len()]);
                ser.style = crate::plots::Style::Line;
                p.series.push(ser);
            }
        }
        panels.push(p);
    }
    save(&Figure { panels, columns: 3, panel_size: (520, 420) }, &out.join("library.svg"))
}

/// `cargo xtask library`: builds (resuming from the checkpoints of a build
/// of the same configuration into `out` that was killed), prints, writes
/// `library.json` and `library.{svg,png}`.
pub fn run(cfg: &Config, out: &Path, rep: &dyn Reporter) -> crate::Result<LibraryFile> {
    let checkpoints = Checkpoints::open(out, cfg)?;
    let lib = build(cfg, rep, Some(&checkpoints))?;
    write(lib, checkpoints, out, rep)
}

/// `cargo xtask library --merge`: [`merge`] of the shards' checkpoints in
/// `out`, written as [`run`] writes a build.
pub fn run_merge(cfg: &Config, out: &Path, rep: &dyn Reporter) -> crate::Result<LibraryFile> {
    let checkpoints = Checkpoints::open(out, cfg)?;
    let lib = merge(cfg, &checkpoints)?;
    write(lib, checkpoints, out, rep)
}

/// Writes `library.json` and its figure, then removes the checkpoints.
fn write(lib: LibraryFile, checkpoints: Checkpoints, out: &Path, rep: &dyn Reporter) -> crate::Result<LibraryFile> {
    artifact::write_json(&out.join("library.json"), &lib)?;
    let unwritten = checkpoints.unwritten();
    if !unwritten.is_empty() {
        rep.warning(&format!(
            "warning: {} checkpoints could not be written (a killed build would have solved those points again); first: {}",
            unwritten.len(),
            unwritten[0]
        ));
    }
    checkpoints.remove()?;
    figure(&lib, out)?;
    if rep.wants_lines() {
        print_summary(&lib, rep);
        rep.line(&format!("wrote {}/library.json, library.svg, library.png", out.display()));
    }
    Ok(lib)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A stand-in solve whose result records the start chain, failing at
    /// some points from a neighbour's start and at others from the guess.
    fn solve(p: (usize, usize), starts: &[Option<&String>]) -> (Option<String>, Vec<String>) {
        let mut why = Vec::new();
        for s in starts {
            let fails = match s {
                Some(_) => (p.0 * 7 + p.1 * 3).is_multiple_of(4),
                None => (p.0 + 2 * p.1).is_multiple_of(5),
            };
            if fails {
                why.push(format!("{p:?} failed from {s:?}"));
            } else {
                return (Some(format!("{p:?} <- {}", s.map_or("guess", |g| g.as_str()))), why);
            }
        }
        (None, why)
    }

    #[test]
    fn outward_continuation_takes_the_starts_of_the_ring_by_ring_schedule() {
        let points: Vec<(usize, usize)> = (0..6).flat_map(|i| (0..5).map(move |j| (i, j))).collect();
        let seed = (2, 1);
        let ring = |p: (usize, usize)| p.0.abs_diff(seed.0).max(p.1.abs_diff(seed.1));
        let dist = |a: (usize, usize), b: (usize, usize)| {
            (a.0 as f64 - b.0 as f64).powi(2) + (0.8 * (a.1 as f64 - b.1 as f64)).powi(2)
        };
        // the reference: ring by ring, each from the nearest solved point so far (first on ties)
        let mut solved: Vec<((usize, usize), String)> = Vec::new();
        let mut expected = Vec::new();
        for r in 0..=points.iter().map(|p| ring(*p)).max().unwrap_or(0) {
            let wave: Vec<(usize, usize)> = points.iter().copied().filter(|p| ring(*p) == r).collect();
            let results: Vec<_> = wave
                .iter()
                .map(|p| {
                    let n = (0..solved.len())
                        .min_by(|a, b| dist(solved[*a].0, *p).total_cmp(&dist(solved[*b].0, *p)))
                        .map(|i| &solved[i].1);
                    let starts: Vec<Option<&String>> = if n.is_some() { vec![n, None] } else { vec![None] };
                    (*p, solve(*p, &starts))
                })
                .collect();
            for (p, (g, why)) in results {
                if let Some(g) = &g {
                    solved.push((p, g.clone()));
                }
                expected.push((p, g.ok_or(why)));
            }
        }
        let got = continuation_outward(&points, &ring, &dist, &solve);
        assert_eq!(got, expected);
        // the stand-in exercises every branch: failures, guess fallbacks, chains
        assert!(got.iter().any(|(_, r)| r.is_err()));
        assert!(got.iter().any(|(_, r)| r.as_ref().is_ok_and(|g| g.matches("<-").count() > 2)));
        assert!(got.iter().any(|(p, r)| ring(*p) > 0 && r.as_ref().is_ok_and(|g| g.ends_with("<- guess"))));
    }
}
