//! The Python module `hybrid_ocp._native` (wrapped by the pure-Python
//! package `hybrid_ocp`): the biped's model vectorised over numpy batches,
//! the gait optimisation (stage 1 collocation and stage 2 DDP), DDP's local
//! models, the controllers, the closed-loop simulation, the experiments and
//! the gait library, over the `experiments` crate's API.
//!
//! Long work (`optimize_gait`, `simulate`, `evaluate`, `build_library`)
//! runs with the interpreter detached, so other Python threads go on.
//! Errors keep the library's messages: bad input raises `ValueError`, a
//! missed experiment goal `GoalFailed` (the artifact is written), a file
//! error `OSError`, anything else `RuntimeError`.

use std::path::{Path, PathBuf};

use biped5::{Biped, HipForce, NU, NX};
use experiments::artifact::LibraryFile;
use experiments::artifact::{self, GaitFile};
use experiments::closed_loop::{BrokenLimit, Controller, Criterion, Setup};
use experiments::config::Config;
use experiments::experiment::Options;
use experiments::library;
use experiments::{Error, Quiet, basin, pipeline};
use hybrid_core::HybridSystem;
use nalgebra::SVector;
use numpy::ndarray::{Array1, Array2, Array3, ArrayViewD, Axis};
use numpy::{AllowTypeChange, IntoPyArray, PyArray2, PyArray3, PyArrayLikeDyn};
use pyo3::exceptions::{PyException, PyOSError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

pyo3::create_exception!(
    _native,
    GoalFailed,
    PyException,
    "The run completed and its artifact is written, but the default controller missed the experiment's goal."
);

/// The library's error as a Python exception with the same message.
fn to_py(e: Error) -> PyErr {
    let msg = e.to_string();
    match e {
        Error::BadInput(_) | Error::Robot(_) | Error::Hybrid(_) => PyValueError::new_err(msg),
        Error::GoalFailed(_) => GoalFailed::new_err(msg),
        Error::Io { .. } => PyOSError::new_err(msg),
        _ => PyRuntimeError::new_err(msg),
    }
}

fn bad(msg: impl Into<String>) -> PyErr {
    PyValueError::new_err(msg.into())
}

/// The experiments' setup of a gait and, for the library controllers, a library.
fn setup_of<'a>(cfg: &'a Config, gait: &'a Gait, library: Option<&'a Library>) -> Setup<'a> {
    match library {
        Some(l) => Setup::new(cfg, &gait.inner).with_library(&l.inner),
        None => Setup::new(cfg, &gait.inner),
    }
}

fn json_text<T: serde::Serialize>(value: &T) -> PyResult<String> {
    serde_json::to_string(value).map_err(|e| PyRuntimeError::new_err(e.to_string()))
}

/// The configuration: the defaults, TOML text, or the path of a TOML file
/// or of an artifact whose `config` it reuses (as the CLI's `--config`).
fn config_of(config: Option<&str>) -> PyResult<Config> {
    match config {
        None => Ok(Config::default()),
        Some(text) if text.contains('\n') || text.contains('=') => Config::from_toml(text).map_err(to_py),
        Some(path) => experiments::load_config(Some(Path::new(path))).map_err(to_py),
    }
}

/// The rows of a batch: a `(d,)` array is one row, an `(n, d)` array `n`.
/// Returns the rows and whether the input was a single one.
fn rows<const D: usize>(name: &str, a: ArrayViewD<'_, f64>) -> PyResult<(Vec<SVector<f64, D>>, bool)> {
    let shape = a.shape().to_vec();
    let (single, a2) = match shape.as_slice() {
        [d] if *d == D => (true, a.insert_axis(Axis(0))),
        [_, d] if *d == D => (false, a),
        _ => return Err(bad(format!("{name} must have shape ({D},) or (n, {D}), got {shape:?}"))),
    };
    let a2 = a2.into_dimensionality::<numpy::ndarray::Ix2>().map_err(|e| bad(format!("{name}: {e}")))?;
    let out: Vec<SVector<f64, D>> = a2.rows().into_iter().map(|r| SVector::from_iterator(r.iter().copied())).collect();
    if let Some(k) = out.iter().position(|r| !r.iter().all(|v| v.is_finite())) {
        return Err(bad(format!("{name}: row {k} is not finite ({:?})", out[k].as_slice())));
    }
    Ok((out, single))
}

/// A batch of states with one control each.
fn states_and_controls(
    x: &PyArrayLikeDyn<'_, f64, AllowTypeChange>,
    u: &PyArrayLikeDyn<'_, f64, AllowTypeChange>,
) -> PyResult<(Vec<SVector<f64, NX>>, Vec<SVector<f64, NU>>, bool)> {
    let (xs, single) = rows::<NX>("x", x.as_array())?;
    let (us, _) = rows::<NU>("u", u.as_array())?;
    if us.len() != xs.len() {
        return Err(bad(format!("x has {} rows and u {}: give one control per state", xs.len(), us.len())));
    }
    Ok((xs, us, single))
}

/// Rows of `D` numbers as a numpy array, `(D,)` for a single row.
fn to_array<'py, const D: usize>(py: Python<'py>, rows: &[SVector<f64, D>], single: bool) -> Bound<'py, PyAny> {
    if single {
        return Array1::from_iter(rows[0].iter().copied()).into_pyarray(py).into_any();
    }
    let flat: Vec<f64> = rows.iter().flat_map(|r| r.iter().copied()).collect();
    Array2::from_shape_vec((rows.len(), D), flat).expect("n x D values").into_pyarray(py).into_any()
}

/// Values, one per row, as a numpy array (a float for a single row).
fn to_values<'py>(py: Python<'py>, v: Vec<f64>, single: bool) -> Bound<'py, PyAny> {
    if single { pyo3::types::PyFloat::new(py, v[0]).into_any() } else { v.into_pyarray(py).into_any() }
}

/// Rows of a fixed-size table as an `(n, D)` array.
fn table<'py, const D: usize>(py: Python<'py>, rows: &[[f64; D]]) -> Bound<'py, PyArray2<f64>> {
    let flat: Vec<f64> = rows.iter().flatten().copied().collect();
    Array2::from_shape_vec((rows.len(), D), flat).expect("n x D values").into_pyarray(py)
}

/// Row-major `R x C` matrices as an `(n, R, C)` array.
fn matrices<'py, const R: usize, const C: usize>(py: Python<'py>, m: &[[[f64; C]; R]]) -> Bound<'py, PyArray3<f64>> {
    let flat: Vec<f64> = m.iter().flat_map(|a| a.iter().flatten().copied()).collect();
    Array3::from_shape_vec((m.len(), R, C), flat).expect("n x R x C values").into_pyarray(py)
}

/// Batches this large are evaluated with the interpreter detached.
const DETACH_BATCH: usize = 256;

/// The five-link biped of the configuration's `[robot]` and `[bounds]`
/// sections on a slope: its flow, impact map, guard and ground force,
/// each on one state (shape `(10,)`) or a batch (shape `(n, 10)`).
#[pyclass(module = "hybrid_ocp._native", frozen)]
struct BipedModel {
    robot: Biped,
}

#[pymethods]
impl BipedModel {
    #[new]
    #[pyo3(signature = (slope_deg = 0.0, config = None))]
    fn new(slope_deg: f64, config: Option<&str>) -> PyResult<Self> {
        if !(slope_deg.is_finite() && slope_deg.abs() < 60.0) {
            return Err(bad(format!("slope_deg must be a finite angle in (-60, 60) degrees, got {slope_deg}")));
        }
        let cfg = config_of(config)?;
        let robot = pipeline::robot(&cfg, cfg.cost.desired_speed, slope_deg).map_err(to_py)?.system;
        Ok(Self { robot })
    }

    /// The ground slope [rad].
    #[getter]
    fn slope(&self) -> f64 {
        self.robot.slope()
    }

    /// The flow `xdot = f(x, u)` of the single-support phase (eqs. 1-3).
    fn flow<'py>(
        &self,
        py: Python<'py>,
        x: PyArrayLikeDyn<'py, f64, AllowTypeChange>,
        u: PyArrayLikeDyn<'py, f64, AllowTypeChange>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let (xs, us, single) = states_and_controls(&x, &u)?;
        let f = |xs: &[SVector<f64, NX>]| -> Vec<SVector<f64, NX>> {
            xs.iter().zip(&us).map(|(x, u)| self.robot.flow(x, u)).collect()
        };
        let out = if xs.len() >= DETACH_BATCH { py.detach(|| f(&xs)) } else { f(&xs) };
        Ok(to_array(py, &out, single))
    }

    /// The impact map `x+ = H(x-)` (relabelling and the plastic impact, eqs. 5-9).
    fn impact<'py>(
        &self,
        py: Python<'py>,
        x: PyArrayLikeDyn<'py, f64, AllowTypeChange>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let (xs, single) = rows::<NX>("x", x.as_array())?;
        let f = |xs: &[SVector<f64, NX>]| -> Vec<SVector<f64, NX>> { xs.iter().map(|x| self.robot.reset(x)).collect() };
        let out = if xs.len() >= DETACH_BATCH { py.detach(|| f(&xs)) } else { f(&xs) };
        Ok(to_array(py, &out, single))
    }

    /// The guard: the swing foot's height above the ground [m] (the impact
    /// happens where it falls through zero).
    fn guard<'py>(&self, py: Python<'py>, x: PyArrayLikeDyn<'py, f64, AllowTypeChange>) -> PyResult<Bound<'py, PyAny>> {
        let (xs, single) = rows::<NX>("x", x.as_array())?;
        let g: Vec<f64> = xs.iter().map(|x| self.robot.guard(x)).collect();
        Ok(to_values(py, g, single))
    }

    /// The centre of pressure along the ground from the stance ankle [m]
    /// (NaN where the normal force is not positive).
    fn cop<'py>(
        &self,
        py: Python<'py>,
        x: PyArrayLikeDyn<'py, f64, AllowTypeChange>,
        u: PyArrayLikeDyn<'py, f64, AllowTypeChange>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let (xs, us, single) = states_and_controls(&x, &u)?;
        let c: Vec<f64> = xs.iter().zip(&us).map(|(x, u)| self.robot.contact(x, u).cop).collect();
        Ok(to_values(py, c, single))
    }

    /// The ground reaction force on the stance foot, (tangential, normal) [N].
    fn ground_force<'py>(
        &self,
        py: Python<'py>,
        x: PyArrayLikeDyn<'py, f64, AllowTypeChange>,
        u: PyArrayLikeDyn<'py, f64, AllowTypeChange>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let (xs, us, single) = states_and_controls(&x, &u)?;
        let f: Vec<SVector<f64, 2>> = xs
            .iter()
            .zip(&us)
            .map(|(x, u)| {
                let c = self.robot.contact(x, u);
                SVector::<f64, 2>::new(c.tangential, c.normal)
            })
            .collect();
        Ok(to_array(py, &f, single))
    }
}

/// A periodic gait: the collocation optimum (stage 1) and its DDP
/// refinement with the local models `u = u_bar - K (x - x_bar)` (stage 2),
/// the same content as the CLI's `gait.json`.
#[pyclass(module = "hybrid_ocp._native", frozen)]
struct Gait {
    inner: GaitFile,
}

#[pymethods]
impl Gait {
    /// Reads a `gait.json` written by `cargo xtask optimize` or [`Gait::save`].
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Self> {
        Ok(Self { inner: artifact::read_gait(&path).map_err(to_py)? })
    }

    /// Writes the gait as `gait.json` (atomically, schema `gait/2`).
    fn save(&self, path: PathBuf) -> PyResult<()> {
        artifact::write_json(&path, &self.inner).map_err(to_py)
    }

    /// The gait as the JSON text of `gait.json`.
    fn to_json(&self) -> PyResult<String> {
        json_text(&self.inner)
    }

    /// The gait of the JSON text of a `gait.json`.
    #[staticmethod]
    fn from_json(text: &str) -> PyResult<Self> {
        let inner: GaitFile = serde_json::from_str(text).map_err(|e| bad(format!("not a gait file: {e}")))?;
        inner.validate().map_err(|why| bad(format!("not a valid gait: {why}")))?;
        Ok(Self { inner })
    }

    /// Pickled as its JSON text (for multiprocessing and Dask workers).
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Bound<'py, PyAny>, (String,))> {
        Ok((slf.get_type().getattr("from_json")?, (slf.get().to_json()?,)))
    }

    /// Desired speed [m/s].
    #[getter]
    fn speed(&self) -> f64 {
        self.inner.speed
    }
    /// Ground slope [degrees].
    #[getter]
    fn slope_degrees(&self) -> f64 {
        self.inner.slope_degrees
    }
    /// Period T [s].
    #[getter]
    fn period(&self) -> f64 {
        self.inner.period
    }
    /// Step length [m].
    #[getter]
    fn step_length(&self) -> f64 {
        self.inner.step_length
    }
    /// Mean hip speed over the step [m/s].
    #[getter]
    fn mean_speed(&self) -> f64 {
        self.inner.mean_speed
    }
    /// The collocation solver's status (snake case, as in `gait.json`).
    #[getter]
    fn collocation_status(&self) -> PyResult<Option<String>> {
        status_name(&self.inner.collocation.status)
    }
    /// The collocation cost J.
    #[getter]
    fn collocation_cost(&self) -> f64 {
        self.inner.collocation.cost
    }
    /// The DDP's status (snake case, as in `gait.json`).
    #[getter]
    fn ddp_status(&self) -> PyResult<Option<String>> {
        status_name(&self.inner.ddp.status)
    }
    /// The DDP's value V(x0) (None without a DDP result).
    #[getter]
    fn value(&self) -> Option<f64> {
        self.inner.ddp.value
    }
    /// The DDP grid step [s].
    #[getter]
    fn dt(&self) -> f64 {
        self.inner.ddp.dt
    }
    /// DDP states x_bar, shape (N + 1, 10).
    #[getter]
    fn states<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        table(py, &self.inner.ddp.states)
    }
    /// DDP controls u_bar, shape (N, 5).
    #[getter]
    fn controls<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        table(py, &self.inner.ddp.controls)
    }
    /// DDP's feedback gains K, shape (N, 5, 10).
    #[getter]
    fn gains<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray3<f64>> {
        matrices(py, &self.inner.ddp.gains)
    }
    /// DDP's value gradients V_x, shape (N, 10).
    #[getter]
    fn value_gradients<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        table(py, &self.inner.ddp.value_gradients)
    }
    /// DDP's value Hessians V_xx, shape (N, 10, 10).
    #[getter]
    fn value_hessians<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray3<f64>> {
        matrices(py, &self.inner.ddp.value_hessians)
    }
    /// The resolved configuration (TOML) the gait was made with.
    #[getter]
    fn config(&self) -> &str {
        &self.inner.config
    }

    fn __repr__(&self) -> String {
        let value = self.inner.ddp.value.map_or("None".to_string(), |v| format!("{v:.6}"));
        let status = status_name(&self.inner.ddp.status).ok().flatten().unwrap_or_else(|| "None".into());
        format!(
            "Gait(speed={}, slope_degrees={}, period={:.5}, value={value}, ddp_status={status})",
            self.inner.speed, self.inner.slope_degrees, self.inner.period
        )
    }
}

fn status_name<T: serde::Serialize>(s: &T) -> PyResult<Option<String>> {
    match serde_json::to_value(s) {
        Ok(serde_json::Value::String(n)) => Ok(Some(n)),
        Ok(serde_json::Value::Null) => Ok(None),
        other => Err(PyRuntimeError::new_err(format!("a status that is not a name: {other:?}"))),
    }
}

/// A gait library: one gait per grid point of speeds and slopes, the same
/// content as the CLI's `library.json`.
#[pyclass(module = "hybrid_ocp._native", frozen)]
struct Library {
    inner: LibraryFile,
}

#[pymethods]
impl Library {
    /// Reads a `library.json` written by `cargo xtask library` or [`Library::save`].
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Self> {
        Ok(Self { inner: artifact::read_library(&path).map_err(to_py)? })
    }
    /// Writes the library as `library.json` (atomically, schema `library/2`).
    fn save(&self, path: PathBuf) -> PyResult<()> {
        artifact::write_json(&path, &self.inner).map_err(to_py)
    }
    /// The library as the JSON text of `library.json`.
    fn to_json(&self) -> PyResult<String> {
        json_text(&self.inner)
    }
    /// The library of the JSON text of a `library.json`.
    #[staticmethod]
    fn from_json(text: &str) -> PyResult<Self> {
        let inner: LibraryFile = serde_json::from_str(text).map_err(|e| bad(format!("not a library file: {e}")))?;
        Ok(Self { inner })
    }
    /// Pickled as its JSON text (for multiprocessing and Dask workers).
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Bound<'py, PyAny>, (String,))> {
        Ok((slf.get_type().getattr("from_json")?, (slf.get().to_json()?,)))
    }
    /// The gaits kept.
    #[getter]
    fn gaits(&self) -> Vec<Gait> {
        self.inner.gaits.iter().map(|g| Gait { inner: g.clone() }).collect()
    }
    /// The speed grid [m/s].
    #[getter]
    fn speeds(&self) -> Vec<f64> {
        self.inner.speeds.clone()
    }
    /// The slope grid [degrees].
    #[getter]
    fn slopes(&self) -> Vec<f64> {
        self.inner.slopes.clone()
    }
    /// The grid points left out, as JSON text (point and reason).
    #[getter]
    fn failures(&self) -> PyResult<String> {
        serde_json::to_string(&self.inner.failures).map_err(|e| PyRuntimeError::new_err(e.to_string()))
    }
    fn __len__(&self) -> usize {
        self.inner.gaits.len()
    }
}

/// The commented default configuration (TOML), as `cargo xtask config --print-default`.
#[pyfunction]
fn default_config() -> String {
    Config::default_commented()
}

/// Checks a configuration (TOML text or a path) and returns it resolved, as TOML.
#[pyfunction]
fn check_config(config: &str) -> PyResult<String> {
    Ok(config_of(Some(config))?.to_toml())
}

/// Optimises the periodic gait at `speed` [m/s] on `slope` [degrees]:
/// stage 1 (the multi-start collocation), then stage 2 (the DDP refinement).
#[pyfunction]
#[pyo3(signature = (speed = None, slope = 0.0, config = None))]
fn optimize_gait(py: Python<'_>, speed: Option<f64>, slope: f64, config: Option<&str>) -> PyResult<Gait> {
    let cfg = config_of(config)?;
    let speed = speed.unwrap_or(cfg.cost.desired_speed);
    experiments::optimize::check_target(speed, slope, ["speed", "slope"]).map_err(to_py)?;
    let g = py.detach(|| experiments::optimize::optimize_gait(&cfg, speed, slope, &Quiet)).map_err(to_py)?;
    Ok(Gait { inner: g })
}

/// Builds the gait library of the configuration's `[library]` grid; with
/// `out`, writes `library.json` there and resumes from its checkpoints.
#[pyfunction]
#[pyo3(signature = (config = None, out = None))]
fn build_library(py: Python<'_>, config: Option<&str>, out: Option<PathBuf>) -> PyResult<Library> {
    let cfg = config_of(config)?;
    let lib = py
        .detach(|| match &out {
            Some(dir) => {
                let _lock = artifact::OutputLock::acquire(dir)?;
                library::run(&cfg, dir, &Quiet)
            }
            None => library::build(&cfg, &Quiet, None),
        })
        .map_err(to_py)?;
    Ok(Library { inner: lib })
}

/// Every controller, the default first.
fn every_controller() -> impl Iterator<Item = Controller> {
    Controller::ALL.into_iter().chain(Controller::LIBRARY)
}

/// The controllers' names, the default first.
#[pyfunction]
fn controllers() -> Vec<&'static str> {
    every_controller().map(|c| c.name()).collect()
}

fn controller_named(name: &str) -> PyResult<Controller> {
    Controller::named(name).map_err(to_py)
}

/// Simulates `controller` on `gait` for `horizon` seconds on `slope`
/// [degrees] from the gait's start (or `x0`), with `pushes` on the hip, each
/// `(impulse [N s], start [s], duration [s])` (a negative impulse pushes
/// backward). With `physical` (the default) the run ends when the robot
/// breaks one of its physical limits (the stance contact, the joints'
/// ranges and speeds; `broken_limit` says which, when and by how much);
/// without, the pinned-foot model only falls. Returns the time series as
/// numpy arrays.
#[pyfunction]
#[pyo3(signature = (gait, controller = "phase-interpolated", horizon = 10.0, slope = 0.0, pushes = Vec::new(), x0 = None, library = None, config = None, physical = true))]
fn simulate<'py>(
    py: Python<'py>,
    gait: &Gait,
    controller: &str,
    horizon: f64,
    slope: f64,
    pushes: Vec<(f64, f64, f64)>,
    x0: Option<PyArrayLikeDyn<'py, f64, AllowTypeChange>>,
    library: Option<&Library>,
    config: Option<&str>,
    physical: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let criterion = if physical { Criterion::Physical } else { Criterion::PinnedFoot };
    let cfg = match config {
        Some(c) => config_of(Some(c))?,
        None => Config::from_toml(&gait.inner.config).map_err(to_py)?,
    };
    let c = controller_named(controller)?;
    if !(horizon.is_finite() && horizon > 0.0 && horizon <= 1e4) {
        return Err(bad(format!("horizon must be a time in (0, 1e4] s, got {horizon}")));
    }
    if !(slope.is_finite() && slope.abs() < 60.0) {
        return Err(bad(format!("slope must be a finite angle in (-60, 60) degrees, got {slope}")));
    }
    let mut ps = Vec::with_capacity(pushes.len());
    for (i, &(impulse, start, duration)) in pushes.iter().enumerate() {
        if !(impulse.is_finite() && start.is_finite() && start >= 0.0 && duration.is_finite() && duration > 0.0) {
            return Err(bad(format!(
                "push {i}: (impulse, start, duration) must be finite with start >= 0 and duration > 0, got {:?}",
                (impulse, start, duration)
            )));
        }
        ps.push(sim::Push::impulse(start, duration, HipForce::new(impulse, 0.0)));
    }
    let start = match x0 {
        Some(a) => {
            let (r, single) = rows::<NX>("x0", a.as_array())?;
            if !single {
                return Err(bad("x0 must be one state of shape (10,)"));
            }
            Some(r[0])
        }
        None => None,
    };
    let run = py
        .detach(|| {
            let setup = setup_of(&cfg, gait, library);
            let settings = setup.settings(true, criterion);
            match start {
                None => setup.run(c, slope, &ps, sim::Until::time(horizon), settings),
                Some(x) => {
                    let plant = setup.plant(slope)?;
                    let simulator = sim::Simulator::new(&plant, settings)?;
                    let mut p = setup.policy(c, slope)?;
                    Ok(simulator.run(p.as_mut(), &x, horizon, &ps))
                }
            }
        })
        .map_err(to_py)?;
    let d = PyDict::new(py);
    d.set_item("t", run.times.clone().into_pyarray(py))?;
    d.set_item("x", to_array(py, &run.states, false))?;
    d.set_item("u", to_array(py, &run.controls, false))?;
    let n = run.output_names.len();
    if n > 0 && !run.times.is_empty() {
        let outputs =
            Array2::from_shape_vec((run.times.len(), n), run.outputs.clone()).map_err(|e| bad(e.to_string()))?;
        d.set_item("outputs", outputs.into_pyarray(py))?;
    }
    d.set_item("output_names", run.output_names.to_vec())?;
    d.set_item("impact_times", run.events.iter().map(|e| e.time).collect::<Vec<f64>>())?;
    d.set_item("survived", run.outcome.survived())?;
    d.set_item("fall_reason", run.outcome.reason())?;
    let broken = match BrokenLimit::of(&run) {
        Some(b) => {
            let e = PyDict::new(py);
            let v = &b.violation;
            e.set_item("limit", v.limit)?;
            e.set_item("quantity", v.quantity)?;
            e.set_item("value", v.value)?;
            e.set_item("bound", v.bound)?;
            e.set_item("unit", v.unit)?;
            e.set_item("grace", v.grace)?;
            e.set_item("since", b.since)?;
            e.set_item("time", b.time)?;
            Some(e)
        }
        None => None,
    };
    d.set_item("broken_limit", broken)?;
    d.set_item("final_time", run.final_time)?;
    d.set_item("torque_cost", run.torque_cost)?;
    d.set_item("peak_torque", run.peak_control)?;
    Ok(d)
}

/// Runs an experiment (`"push"`, `"incline"`, `"pd"` or `"compare"`, the
/// last with a library) and returns the JSON text of the artifact the CLI
/// writes (`evaluate-<experiment>.json`); `out` keeps the artifacts, CSVs
/// and figures (a temporary directory otherwise). `literal`, the gait of
/// the paper's literal method (`gait-paper-literal.json`, or
/// `optimize_gait` with the configuration of `configs/paper-literal.toml`),
/// adds its `paper-literal` row.
#[pyfunction]
#[pyo3(signature = (experiment, gait, library = None, config = None, out = None, sweep = false, horizon = None, impulse = None, at = None, duration = None, backward = false, degrees = None, literal = None))]
fn evaluate(
    py: Python<'_>,
    experiment: &str,
    gait: &Gait,
    library: Option<&Library>,
    config: Option<&str>,
    out: Option<PathBuf>,
    sweep: bool,
    horizon: Option<f64>,
    impulse: Option<f64>,
    at: Option<f64>,
    duration: Option<f64>,
    backward: bool,
    degrees: Option<f64>,
    literal: Option<&Gait>,
) -> PyResult<String> {
    let cfg = config_of(config)?;
    let literal_cfg = literal.map(|g| Config::from_toml(&g.inner.config)).transpose().map_err(to_py)?;
    let opts = Options { impulse, at, duration, backward, degrees, sweep, horizon };
    opts.validate().map_err(to_py)?;
    let named = experiments::experiment::experiment(experiment).map_err(to_py)?;
    let tmp = match out {
        Some(_) => None,
        None => Some(tempfile::tempdir().map_err(|e| PyOSError::new_err(format!("a temporary directory: {e}")))?),
    };
    let dir = out.unwrap_or_else(|| tmp.as_ref().expect("made above").path().to_path_buf());
    let file = dir.join(named.artifact());
    let result = py.detach(|| {
        std::fs::create_dir_all(&dir)
            .map_err(|e| experiments::bad_input(format!("cannot create {}: {e}", dir.display())))?;
        let _lock = artifact::OutputLock::acquire(&dir)?;
        let ctx = experiments::experiment::Context {
            cfg: &cfg,
            gait: Some(&gait.inner),
            library: library.map(|l| &l.inner),
            literal: literal.zip(literal_cfg.as_ref()).map(|(g, c)| (c, &g.inner)),
        };
        experiments::experiment::run(experiment, &ctx, &opts, &dir, &Quiet)
    });
    // a missed goal still wrote the artifact: the caller gets the error
    result.map_err(to_py)?;
    std::fs::read_to_string(&file).map_err(|e| PyOSError::new_err(format!("{}: {e}", file.display())))
}

/// The schedule of a library build's continuation, for a driver that runs
/// the solves elsewhere (`hybrid_ocp.distributed.build_library` on a Dask
/// client): take the ready points, solve each with
/// [`solve_library_point`], complete it with the result, until none
/// remains; `finish` is then the library of `build_library`.
#[pyclass(module = "hybrid_ocp._native")]
struct LibraryPlan {
    cfg: Config,
    grid: library::Grid,
    plan: library::ContinuationPlan<GaitFile>,
    started: std::time::Instant,
}

#[pymethods]
impl LibraryPlan {
    #[new]
    #[pyo3(signature = (config = None))]
    fn new(config: Option<&str>) -> PyResult<Self> {
        let cfg = config_of(config)?;
        library::require_always(&cfg, "a library plan").map_err(to_py)?;
        let grid = library::Grid::of(&cfg).map_err(to_py)?;
        let plan = grid.plan();
        Ok(Self { cfg, grid, plan, started: std::time::Instant::now() })
    }

    /// The resolved configuration (TOML) the points are solved with.
    #[getter]
    fn config(&self) -> String {
        self.cfg.to_toml()
    }

    /// The points whose start is settled, now running: `(index, speed,
    /// slope, start)` with `start` the JSON text of the gait to start from
    /// (then the default guess), `None` for the default guess alone.
    fn take_ready(&mut self) -> PyResult<Vec<(usize, f64, f64, Option<String>)>> {
        self.plan
            .take_ready()
            .into_iter()
            .map(|r| {
                let (v, s) = self.grid.at(r.point);
                Ok((r.index, v, s, r.start.as_ref().map(json_text).transpose()?))
            })
            .collect()
    }

    /// Records the result of point `index`: the JSON text [`solve_library_point`] returned.
    fn complete(&mut self, index: usize, result: &str) -> PyResult<()> {
        let r: PointResult = serde_json::from_str(result).map_err(|e| bad(format!("not a point result: {e}")))?;
        self.plan.complete(index, r.gait.ok_or(r.why)).map_err(to_py)
    }

    /// Points not completed yet.
    #[getter]
    fn remaining(&self) -> usize {
        self.plan.remaining()
    }

    /// Number of grid points.
    fn __len__(&self) -> usize {
        self.grid.points.len()
    }

    /// The library, once every point is completed (`seconds`: since the plan was made).
    fn finish(&mut self) -> PyResult<Library> {
        let plan = std::mem::replace(&mut self.plan, self.grid.plan());
        let results = plan.into_results().map_err(to_py)?;
        Ok(Library { inner: self.grid.library(&self.cfg, results, self.started.elapsed().as_secs_f64()) })
    }
}

/// The result of one grid point, as JSON between the workers and the plan.
#[derive(serde::Serialize, serde::Deserialize)]
struct PointResult {
    gait: Option<GaitFile>,
    why: Vec<String>,
}

/// Solves one library grid point from `start` (the JSON text of a gait,
/// then the default guess) or from the default guess alone, as the
/// single-process build does; returns the result as JSON text for
/// [`LibraryPlan::complete`].
#[pyfunction]
#[pyo3(signature = (speed, slope, start = None, config = None))]
fn solve_library_point(
    py: Python<'_>,
    speed: f64,
    slope: f64,
    start: Option<&str>,
    config: Option<&str>,
) -> PyResult<String> {
    let cfg = config_of(config)?;
    let start = start.map(Gait::from_json).transpose()?;
    let (gait, why) = py.detach(|| library::solve_point_from(&cfg, speed, slope, start.as_ref().map(|g| &g.inner)));
    json_text(&PointResult { gait, why })
}

/// The grid of a basin map (JSON text): `impulses` evenly over
/// `[-max_impulse, max_impulse]` N s, `phases` push starts over one period
/// after `evaluation.push_at`.
#[pyfunction]
#[pyo3(signature = (controller = "phase-interpolated", impulses = 17, max_impulse = 60.0, phases = 10, config = None))]
fn basin_grid(
    controller: &str,
    impulses: usize,
    max_impulse: f64,
    phases: usize,
    config: Option<&str>,
) -> PyResult<String> {
    let cfg = config_of(config)?;
    let c = controller_named(controller)?;
    json_text(&basin::BasinGrid::uniform(c, impulses, max_impulse, phases, &cfg).map_err(to_py)?)
}

/// Runs `runs` (all by default) of the basin map `grid` (JSON text of
/// [`basin_grid`]) on `gait`: the JSON text of `basin.json`, or of a shard
/// of it when `runs` is given.
#[pyfunction]
#[pyo3(signature = (grid, gait, runs = None, library = None, config = None))]
fn basin_map(
    py: Python<'_>,
    grid: &str,
    gait: &Gait,
    runs: Option<Vec<usize>>,
    library: Option<&Library>,
    config: Option<&str>,
) -> PyResult<String> {
    let cfg = match config {
        Some(c) => config_of(Some(c))?,
        None => Config::from_toml(&gait.inner.config).map_err(to_py)?,
    };
    let grid: basin::BasinGrid = serde_json::from_str(grid).map_err(|e| bad(format!("not a basin grid: {e}")))?;
    let map = py
        .detach(|| {
            let setup = setup_of(&cfg, gait, library);
            match runs {
                None => basin::BasinFile::compute(&setup, &grid, None, &Quiet),
                Some(runs) => {
                    let label = format!("{} runs", runs.len());
                    basin::BasinFile::of_runs(&setup, &grid, runs, Some(label), &Quiet)
                }
            }
        })
        .map_err(to_py)?;
    json_text(&map)
}

/// The whole map of basin shards (JSON texts of [`basin_map`] with `runs`),
/// as the CLI's `merge basin`: refused when they differ in grid, gait or
/// configuration, or miss or repeat a run.
#[pyfunction]
fn merge_basin(shards: Vec<String>) -> PyResult<String> {
    let files = shards
        .iter()
        .map(|t| serde_json::from_str(t).map_err(|e| bad(format!("not a basin shard: {e}"))))
        .collect::<PyResult<Vec<basin::BasinFile>>>()?;
    json_text(&basin::merge(&files).map_err(to_py)?)
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<BipedModel>()?;
    m.add_class::<Gait>()?;
    m.add_class::<Library>()?;
    m.add_class::<LibraryPlan>()?;
    m.add_function(wrap_pyfunction!(solve_library_point, m)?)?;
    m.add_function(wrap_pyfunction!(basin_grid, m)?)?;
    m.add_function(wrap_pyfunction!(basin_map, m)?)?;
    m.add_function(wrap_pyfunction!(merge_basin, m)?)?;
    m.add_function(wrap_pyfunction!(default_config, m)?)?;
    m.add_function(wrap_pyfunction!(check_config, m)?)?;
    m.add_function(wrap_pyfunction!(optimize_gait, m)?)?;
    m.add_function(wrap_pyfunction!(build_library, m)?)?;
    m.add_function(wrap_pyfunction!(controllers, m)?)?;
    m.add_function(wrap_pyfunction!(simulate, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate, m)?)?;
    m.add("GoalFailed", m.py().get_type::<GoalFailed>())?;
    Ok(())
}
