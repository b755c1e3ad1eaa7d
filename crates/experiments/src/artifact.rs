//! Artifacts: JSON with a schema version, written atomically (temp file in
//! the same directory, fsync, rename, fsync of the directory), and the gait
//! file of `cargo xtask optimize` that the evaluations read.

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::IoContext;
use serde::{Deserialize, Serialize};

use crate::bad_input;

/// Schema of the gait file.
pub const GAIT_SCHEMA: &str = "gait/2";
/// The robot a gait file belongs to.
pub const ROBOT_ID: &str = "biped5/liu-atkeson-table1";

/// Writes `bytes` to `path` atomically: a reader sees the old file or the
/// new one, never a part (an interrupted write leaves the old file intact).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> crate::Result<()> {
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).io_context(|| format!("creating {}", dir.display()))?;
    let name =
        path.file_name().ok_or_else(|| bad_input(format!("{} has no file name", path.display())))?.to_string_lossy();
    // unique per write, so that threads writing the same file do not share a temporary
    static WRITES: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = WRITES.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let tmp: PathBuf = dir.join(format!(".{name}.tmp-{}-{n}", std::process::id()));
    let written = (|| {
        let mut f = std::fs::File::create(&tmp).io_context(|| format!("creating {}", tmp.display()))?;
        f.write_all(bytes).io_context(|| format!("writing {}", tmp.display()))?;
        f.sync_all().io_context(|| format!("syncing {}", tmp.display()))?;
        std::fs::rename(&tmp, path).io_context(|| format!("renaming {} to {}", tmp.display(), path.display()))
    })();
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    written?;
    if let Ok(d) = std::fs::File::open(dir) {
        let _ = d.sync_all();
    }
    remove_debris(dir, &name);
    Ok(())
}

/// Removes the temporaries of `name` in `dir` left by writers whose process
/// is gone (killed mid-write).
fn remove_debris(dir: &Path, name: &str) {
    let prefix = format!(".{name}.tmp-");
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for e in entries.flatten() {
        let file = e.file_name();
        let Some(rest) = file.to_str().and_then(|f| f.strip_prefix(&prefix)) else { continue };
        let pid = rest.split('-').next().and_then(|p| p.parse::<u32>().ok());
        if pid.is_some_and(|pid| !process_alive(pid)) {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

/// Serialises `value` as pretty JSON and writes it atomically.
pub fn write_json<T: Serialize>(path: &Path, value: &T) -> crate::Result<()> {
    let text = serde_json::to_string_pretty(value)?;
    write_atomic(path, text.as_bytes())
}

/// The collocation part of the gait file (docs/model.md section 12).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CollocationPart {
    /// Nodes x_0..x_N (N+1 x 10).
    pub states: Vec<[f64; 10]>,
    /// Controls u_0..u_{N-1} (N x 5).
    pub controls: Vec<[f64; 5]>,
    /// The cost J (eqs. 8-9).
    pub cost: f64,
    /// Largest constraint violation (unscaled).
    pub max_violation: f64,
    /// SQP iterations.
    pub iterations: usize,
    /// Solve time \[s\].
    pub seconds: f64,
    /// How the SQP ended.
    pub status: collocation::SqpStatus,
    /// Relative stationarity at the end.
    pub stationarity: f64,
    /// Per-iteration history.
    pub history: Vec<collocation::IterationRecord>,
    /// Where the time went.
    pub profile: collocation::sqp::Profile,
    /// The start the kept solution came from ("given guess" for a single start).
    #[serde(default)]
    pub start: String,
    /// Every distinct local optimum of the multi-start, best first.
    #[serde(default)]
    pub local_optima: Vec<LocalOptimum>,
}

/// The DDP part of the gait file (docs/model.md section 12).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct DdpPart {
    /// Grid step \[s\].
    pub dt: f64,
    /// States x_0..x_N (N+1 x 10).
    pub states: Vec<[f64; 10]>,
    /// Controls (N x 5).
    pub controls: Vec<[f64; 5]>,
    /// Feedback gains K_k (N x 5 x 10).
    pub gains: Vec<[[f64; 10]; 5]>,
    /// Value gradients V_x at the grid points (N x 10).
    pub value_gradients: Vec<[f64; 10]>,
    /// Value Hessians V_xx at the grid points (N x 10 x 10).
    pub value_hessians: Vec<[[f64; 10]; 10]>,
    /// Value V(x_0) per iteration (Fig. 2b).
    pub value_history: Vec<f64>,
    /// Value V(x_0) of the returned trajectory (none when DDP did not run).
    pub value: Option<f64>,
    /// Note on the solver phases (e.g. the Gauss-Newton solution was kept).
    pub note: Option<String>,
    /// Iterations.
    pub iterations: usize,
    /// Time \[s\].
    pub seconds: f64,
    /// How the DDP ended; `null` when stage two did not run (an infeasible
    /// stage one, with the reason in `note`).
    pub status: Option<ddp::DdpStatus>,
    /// Floquet multipliers of the closed loop [re, im], by decreasing modulus.
    pub floquet_multipliers: Vec<[f64; 2]>,
    /// Per-iteration history.
    pub history: Vec<ddp::DdpIteration>,
    /// Where the time went.
    pub profile: ddp::DdpProfile,
}

/// The gait file `results/gait.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct GaitFile {
    /// `"gait/2"` (the statuses are `collocation::SqpStatus` and
    /// `ddp::DdpStatus` by their snake-case names).
    pub schema: String,
    /// The robot model the gait is for.
    pub robot: String,
    /// Ground slope the gait was optimised on \[degrees\].
    pub slope_degrees: f64,
    /// Desired speed v_d [m/s].
    pub speed: f64,
    /// Period T \[s\].
    pub period: f64,
    /// Step length \[m\].
    pub step_length: f64,
    /// Mean hip speed over the step [m/s].
    pub mean_speed: f64,
    /// Largest |u_i| of the DDP gait [N m].
    pub max_torque: f64,
    /// Constraints active at the collocation solution.
    pub active_constraints: Vec<String>,
    /// The stage-one result.
    pub collocation: CollocationPart,
    /// The stage-two result.
    pub ddp: DdpPart,
    /// The resolved configuration (TOML), so the run can be reproduced from this file.
    pub config: String,
    /// When the file was written (seconds since the Unix epoch).
    pub created_unix: u64,
}

/// Reads a gait file, refusing a missing file, another schema or another robot
/// with a message saying what to do.
pub fn read_gait(path: &Path) -> crate::Result<GaitFile> {
    let g: GaitFile = read_artifact(path, GAIT_SCHEMA, "gait", "cargo xtask optimize")?;
    g.validate().map_err(|why| {
        bad_input(format!("{}: {why}; run `cargo xtask optimize` to write a new one", path.display()))
    })?;
    Ok(g)
}

/// The file of the paper's literal method's gait, beside the default's.
pub const LITERAL_GAIT: &str = "gait-paper-literal.json";

/// The paper's literal method for the experiments on the gait at `gait`:
/// its configuration (stored in its gait file) and its gait, read from
/// `explicit`, or else from `gait-paper-literal.json` beside `gait` if it
/// is there (`None` if not, or if `cfg` already is that method). Refused
/// when its speed or slope is not the gait's.
pub fn read_literal(
    gait: &Path,
    explicit: Option<&Path>,
    cfg: &crate::config::Config,
) -> crate::Result<Option<(crate::config::Config, GaitFile)>> {
    let sibling = gait.with_file_name(LITERAL_GAIT);
    let path = match explicit {
        Some(p) => p.to_path_buf(),
        None if cfg.is_paper_literal() || !sibling.exists() => return Ok(None),
        None => sibling,
    };
    let lg = read_gait(&path)?;
    let lcfg = crate::config::Config::from_toml(&lg.config)
        .map_err(|e| bad_input(format!("{}: its stored configuration: {e}", path.display())))?;
    let g = read_gait(gait)?;
    if (lg.speed - g.speed).abs() > 1e-9 || (lg.slope_degrees - g.slope_degrees).abs() > 1e-9 {
        return Err(bad_input(format!(
            "{} is a gait at {} m/s on {} degrees, {} one at {} m/s on {} degrees: optimise both with the same --speed and --slope",
            path.display(),
            lg.speed,
            lg.slope_degrees,
            gait.display(),
            g.speed,
            g.slope_degrees
        )));
    }
    Ok(Some((lcfg, lg)))
}

fn finite_rows<const N: usize>(name: &str, rows: &[[f64; N]]) -> Result<(), String> {
    match rows.iter().enumerate().find_map(|(k, r)| r.iter().position(|v| !v.is_finite()).map(|i| (k, i))) {
        Some((k, i)) => Err(format!("`{name}[{k}][{i}]` is not a finite number")),
        None => Ok(()),
    }
}

impl GaitFile {
    /// Checks what the experiments use of a gait: consistent array lengths,
    /// finite numbers, and a period, grid step, speed and slope in range.
    /// `Err` names the first field that is not.
    pub fn validate(&self) -> Result<(), String> {
        let in_range = |name: &str, v: f64, lo: f64, hi: f64| {
            if v.is_finite() && v > lo && v < hi {
                Ok(())
            } else {
                Err(format!("`{name}` = {v} is outside ({lo}, {hi})"))
            }
        };
        in_range("period", self.period, 0.0, 10.0)?;
        in_range("speed", self.speed, 0.0, 10.0)?;
        in_range("slope_degrees", self.slope_degrees, -60.0, 60.0)?;
        in_range("ddp.dt", self.ddp.dt, 0.0, 1.0)?;
        let d = &self.ddp;
        if d.controls.is_empty() || d.states.len() != d.controls.len() + 1 || d.gains.len() != d.controls.len() {
            return Err(format!(
                "inconsistent DDP arrays: {} states, {} controls, {} gains (need N + 1, N >= 1, N)",
                d.states.len(),
                d.controls.len(),
                d.gains.len()
            ));
        }
        if !d.value_gradients.is_empty() && d.value_gradients.len() != d.controls.len() {
            return Err(format!(
                "`ddp.value_gradients` has {} rows, need {}",
                d.value_gradients.len(),
                d.controls.len()
            ));
        }
        if !d.value_hessians.is_empty() && d.value_hessians.len() != d.controls.len() {
            return Err(format!("`ddp.value_hessians` has {} rows, need {}", d.value_hessians.len(), d.controls.len()));
        }
        finite_rows("ddp.states", &d.states)?;
        finite_rows("ddp.controls", &d.controls)?;
        for (k, g) in d.gains.iter().enumerate() {
            finite_rows(&format!("ddp.gains[{k}]"), g)?;
        }
        finite_rows("ddp.value_gradients", &d.value_gradients)?;
        for (k, h) in d.value_hessians.iter().enumerate() {
            finite_rows(&format!("ddp.value_hessians[{k}]"), h)?;
        }
        let c = &self.collocation;
        if !c.states.is_empty() && c.states.len() != c.controls.len() + 1 {
            return Err(format!(
                "inconsistent collocation arrays: {} states, {} controls",
                c.states.len(),
                c.controls.len()
            ));
        }
        finite_rows("collocation.states", &c.states)?;
        finite_rows("collocation.controls", &c.controls)?;
        Ok(())
    }
}

/// Reads a JSON artifact of `schema` for this robot, refusing a missing or
/// unreadable file, another schema, another robot or a malformed body with a
/// message that names `remedy` (the command that writes a new one).
pub fn read_artifact<T: serde::de::DeserializeOwned>(
    path: &Path,
    schema: &str,
    what: &str,
    remedy: &str,
) -> crate::Result<T> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| bad_input(format!("cannot read the {what} file {}: {e}; run `{remedy}` first", path.display())))?;
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| {
        bad_input(format!("{} is not valid JSON ({e}); run `{remedy}` to write a new one", path.display()))
    })?;
    let found = v.get("schema").and_then(|s| s.as_str()).unwrap_or("<none>");
    if found != schema {
        return Err(bad_input(format!(
            "{} has schema `{found}`, this tool reads `{schema}`: it is stale or not a {what} file; run `{remedy}` to write a new one",
            path.display()
        )));
    }
    let robot = v.get("robot").and_then(|s| s.as_str()).unwrap_or("<none>");
    if robot != ROBOT_ID {
        return Err(bad_input(format!(
            "{} is a {what} of robot `{robot}`, not `{ROBOT_ID}`; run `{remedy}` for this robot",
            path.display()
        )));
    }
    serde_json::from_value(v).map_err(|e| {
        bad_input(format!("{} is a malformed {what} file ({e}); run `{remedy}` to write a new one", path.display()))
    })
}

/// Writes a CSV (header + rows) atomically.
pub fn write_csv(path: &Path, header: &[&str], rows: &[Vec<f64>]) -> crate::Result<()> {
    let mut s = header.join(",");
    s.push('\n');
    for r in rows {
        let line: Vec<String> = r.iter().map(|v| format!("{v}")).collect();
        s.push_str(&line.join(","));
        s.push('\n');
    }
    write_atomic(path, s.as_bytes())
}

/// Seconds since the Unix epoch.
pub fn now_unix() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs())
}

/// One writer per output directory: an advisory lock file
/// `<dir>/.xtask.lock` holding the writer's process id, created atomically
/// and removed when the lock is dropped. A lock whose process no longer
/// exists (checked in `/proc`) is stale and taken over.
#[derive(Debug)]
pub struct OutputLock {
    path: PathBuf,
}

impl OutputLock {
    /// Takes the lock of `dir` (created if absent), or refuses (exit 2)
    /// naming the process that holds it.
    pub fn acquire(dir: &Path) -> crate::Result<Self> {
        Self::acquire_named(dir, "xtask")
    }

    /// [`Self::acquire`] of the lock `name` of `dir` (`.{name}.lock`): runs
    /// that write separate files into one directory, such as the shards of
    /// a library build, each take their own.
    pub fn acquire_named(dir: &Path, name: &str) -> crate::Result<Self> {
        std::fs::create_dir_all(dir).io_context(|| format!("creating {}", dir.display()))?;
        let path = dir.join(format!(".{name}.lock"));
        for _ in 0..3 {
            match std::fs::OpenOptions::new().write(true).create_new(true).open(&path) {
                Ok(mut f) => {
                    write!(f, "{}", std::process::id()).io_context(|| format!("writing {}", path.display()))?;
                    return Ok(Self { path });
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    let holder = std::fs::read_to_string(&path).ok().and_then(|t| t.trim().parse::<u32>().ok());
                    match holder {
                        Some(pid) if process_alive(pid) => {
                            return Err(bad_input(format!(
                                "{} is in use by another run (process {pid}, lock file {}); wait for it to finish or choose another --out",
                                dir.display(),
                                path.display()
                            )));
                        }
                        // stale (its process is gone) or unreadable: take it over
                        _ => {
                            let _ = std::fs::remove_file(&path);
                        }
                    }
                }
                Err(e) => return Err::<Self, _>(e).io_context(|| format!("creating the lock file {}", path.display())),
            }
        }
        Err(bad_input(format!(
            "could not take the lock file {}; remove it if no run uses {}",
            path.display(),
            dir.display()
        )))
    }
}

impl Drop for OutputLock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

/// Whether process `pid` exists (Linux `/proc`; elsewhere every holder is
/// taken to be alive, and a stale lock file must be removed by hand).
fn process_alive(pid: u32) -> bool {
    let proc_dir = Path::new("/proc");
    if !proc_dir.is_dir() {
        return true;
    }
    proc_dir.join(pid.to_string()).exists()
}

/// Schema of the library file.
pub const LIBRARY_SCHEMA: &str = "library/2";

/// A grid point that did not give a gait.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Failure {
    /// Speed [m/s].
    pub speed: f64,
    /// Slope \[degrees\].
    pub slope: f64,
    /// Why it was left out.
    pub reason: String,
}

/// The library file `results/library.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct LibraryFile {
    /// `"library/2"` (its gaits are `gait/2`).
    pub schema: String,
    /// The robot model.
    pub robot: String,
    /// The speed grid [m/s].
    pub speeds: Vec<f64>,
    /// The slope grid \[degrees\].
    pub slopes: Vec<f64>,
    /// The gaits kept, each as in `gait.json`.
    pub gaits: Vec<GaitFile>,
    /// The grid points left out.
    pub failures: Vec<Failure>,
    /// Build time \[s\] (of a merge of shards: the merge's).
    pub seconds: f64,
    /// The resolved configuration (TOML).
    pub config: String,
    /// When the file was written (seconds since the Unix epoch).
    pub created_unix: u64,
}

impl LibraryFile {
    /// A library of `copies` copies of `gait` (at its speed and slope), e.g.
    /// to time a library controller whatever its gaits are, or to compare it
    /// with the single gait.
    pub fn repeated(gait: &GaitFile, copies: usize) -> Self {
        Self {
            schema: LIBRARY_SCHEMA.into(),
            robot: gait.robot.clone(),
            speeds: vec![gait.speed],
            slopes: vec![gait.slope_degrees],
            gaits: vec![gait.clone(); copies],
            failures: Vec::new(),
            seconds: 0.0,
            config: String::new(),
            created_unix: 0,
        }
    }
}

/// Reads a library file, refusing a missing file, another schema, another
/// robot or inconsistent gaits with a message saying what to do.
pub fn read_library(path: &Path) -> crate::Result<LibraryFile> {
    let lib: LibraryFile = read_artifact(path, LIBRARY_SCHEMA, "library", "cargo xtask library")?;
    if lib.gaits.is_empty() {
        return Err(bad_input(format!("{} holds no gait; run `cargo xtask library`", path.display())));
    }
    for (i, g) in lib.gaits.iter().enumerate() {
        let why = if g.schema != GAIT_SCHEMA { Err(format!("schema `{}`", g.schema)) } else { g.validate() };
        if let Err(why) = why {
            return Err(bad_input(format!(
                "{}: `gaits[{i}]`: {why}; run `cargo xtask library` to write a new one",
                path.display()
            )));
        }
    }
    for (name, grid, lo, hi) in [("speeds", &lib.speeds, 0.0, 10.0), ("slopes", &lib.slopes, -60.0, 60.0)] {
        if let Some(v) = grid.iter().find(|v| !(v.is_finite() && **v > lo && **v < hi)) {
            return Err(bad_input(format!(
                "{}: `{name}` holds {v}, outside ({lo}, {hi}); run `cargo xtask library` to write a new one",
                path.display()
            )));
        }
    }
    Ok(lib)
}

/// One local optimum found by the stage-1 multi-start.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LocalOptimum {
    /// The starts that reached it.
    pub starts: Vec<String>,
    /// Solver status.
    pub status: collocation::SqpStatus,
    /// The cost J (eqs. 8-9).
    pub cost: f64,
    /// Period T \[s\].
    pub period: f64,
    /// Step length \[m\].
    pub step_length: f64,
    /// Largest constraint violation.
    pub max_violation: f64,
    /// SQP iterations.
    pub iterations: usize,
    /// The swing pattern, e.g. "swing knee flexes once".
    pub swing_pattern: String,
}
