//! The paper's literal controller, eq. (30): the nearest of DDP's local
//! models (eq. 29), found by a k-d tree, and its named alternatives.

use std::num::NonZero;

use hybrid_core::{Policy, PolicyContext};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::SVector;
use serde::{Deserialize, Serialize};

use crate::{Error, LocalModel};

/// The distance used to pick models.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Metric {
    /// Euclidean distance in `x` (the paper's choice; the default).
    Euclidean,
    /// Euclidean distance after scaling each state component by its weight.
    Weighted(Vec<f64>),
}

/// How models are selected.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Selection {
    /// The single nearest model (eq. 30; the default).
    Nearest,
    /// The nearest model among those whose phase is within `window` \[s\] of
    /// the time since the last impact.
    PhaseWindow {
        /// Half width of the window \[s\].
        window: f64,
    },
    /// An inverse-squared-distance blend of the `k` nearest models' controls.
    Blend {
        /// Number of models blended.
        k: usize,
    },
}

/// The local-model controller of eq. (30).
#[derive(Debug, Clone)]
pub struct LocalModelController<const NX: usize, const NU: usize> {
    /// The models and their tree, shared by the clones (a policy is cloned
    /// for every run branched from a walk).
    pub(crate) models: std::sync::Arc<[LocalModel<NX, NU>]>,
    pub(crate) weights: SVector<f64, NX>,
    tree: std::sync::Arc<ImmutableKdTree<f64, NX>>,
    selection: Selection,
    /// Index of the model used at the last call.
    pub last_model: usize,
}

impl<const NX: usize, const NU: usize> LocalModelController<NX, NU> {
    /// The paper's controller: nearest model by Euclidean distance.
    pub fn new(models: Vec<LocalModel<NX, NU>>) -> Result<Self, Error> {
        Self::with_options(models, Metric::Euclidean, Selection::Nearest)
    }

    /// A controller with a chosen metric and selection rule (the actuator
    /// limits belong to the simulated robot, `SimulationModel::saturate`).
    pub fn with_options(models: Vec<LocalModel<NX, NU>>, metric: Metric, selection: Selection) -> Result<Self, Error> {
        if models.is_empty() {
            return Err(Error::NoModels);
        }
        if models.iter().any(|m| !(m.x.iter().chain(m.u.iter()).chain(m.gain.iter()).all(|v| v.is_finite()))) {
            return Err(Error::Invalid("a local model has a non-finite entry".into()));
        }
        let weights = match &metric {
            Metric::Euclidean => SVector::repeat(1.0),
            Metric::Weighted(w) => {
                if w.len() != NX || w.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
                    return Err(Error::Invalid(format!("the weighted metric needs {NX} positive weights")));
                }
                SVector::from_fn(|i, _| w[i])
            }
        };
        if matches!(selection, Selection::Blend { k: 0 }) {
            return Err(Error::Invalid("blending needs k >= 1".into()));
        }
        let points: Vec<[f64; NX]> = models.iter().map(|m| std::array::from_fn(|i| m.x[i] * weights[i])).collect();
        let tree = std::sync::Arc::new(ImmutableKdTree::new_from_slice(&points));
        Ok(Self { models: models.into(), weights, tree, selection, last_model: 0 })
    }

    /// The models.
    pub fn models(&self) -> &[LocalModel<NX, NU>] {
        &self.models
    }

    fn key(&self, x: &SVector<f64, NX>) -> [f64; NX] {
        std::array::from_fn(|i| x[i] * self.weights[i])
    }

    /// Index and squared distance of the nearest model (k-d tree, exact).
    pub fn nearest(&self, x: &SVector<f64, NX>) -> (usize, f64) {
        let nn = self.tree.nearest_one::<SquaredEuclidean>(&self.key(x));
        (nn.item as usize, nn.distance)
    }

    /// The control of model `i` at `x`.
    pub fn control_of(&self, i: usize, x: &SVector<f64, NX>) -> SVector<f64, NU> {
        self.models[i].control(x)
    }

    /// Squared distance of two states in the controller's metric.
    pub fn metric_distance2(&self, a: &SVector<f64, NX>, b: &SVector<f64, NX>) -> f64 {
        (0..NX).map(|j| ((a[j] - b[j]) * self.weights[j]).powi(2)).sum()
    }

    /// Squared distance (in the controller's metric) from `x` to model `i`.
    pub fn distance2(&self, i: usize, x: &SVector<f64, NX>) -> f64 {
        self.metric_distance2(&self.models[i].x, x)
    }

    /// Index and squared distance of the nearest model by brute force (the reference).
    pub fn nearest_brute_force(&self, x: &SVector<f64, NX>) -> (usize, f64) {
        let q = self.key(x);
        let mut best = (0, f64::INFINITY);
        for (i, m) in self.models.iter().enumerate() {
            let d: f64 = (0..NX).map(|j| (m.x[j] * self.weights[j] - q[j]).powi(2)).sum();
            if d < best.1 {
                best = (i, d);
            }
        }
        best
    }

    /// The control at `x` with `time_since_event` for the phase window.
    pub fn control_at(&mut self, x: &SVector<f64, NX>, time_since_event: f64) -> SVector<f64, NU> {
        match self.selection {
            Selection::Nearest => {
                let (i, _) = self.nearest(x);
                self.last_model = i;
                self.models[i].control(x)
            }
            Selection::PhaseWindow { window } => {
                let q = self.key(x);
                let mut best = None;
                for (i, m) in self.models.iter().enumerate() {
                    if (m.phase - time_since_event).abs() <= window {
                        let d: f64 = (0..NX).map(|j| (m.x[j] * self.weights[j] - q[j]).powi(2)).sum();
                        if best.is_none_or(|(_, bd)| d < bd) {
                            best = Some((i, d));
                        }
                    }
                }
                let i = best.map_or_else(|| self.nearest(x).0, |(i, _)| i);
                self.last_model = i;
                self.models[i].control(x)
            }
            Selection::Blend { k } => {
                let k = NonZero::new(k.min(self.models.len())).expect("k >= 1 checked at construction");
                let nn = self.tree.nearest_n::<SquaredEuclidean>(&self.key(x), k);
                self.last_model = nn[0].item as usize;
                if nn[0].distance == 0.0 {
                    self.models[nn[0].item as usize].control(x)
                } else {
                    let mut acc = SVector::<f64, NU>::zeros();
                    let mut wsum = 0.0;
                    for n in &nn {
                        let w = 1.0 / n.distance;
                        acc += self.models[n.item as usize].control(x) * w;
                        wsum += w;
                    }
                    acc / wsum
                }
            }
        }
    }
}

impl<const NX: usize, const NU: usize> Policy<NX, NU> for LocalModelController<NX, NU> {
    fn control(&mut self, _t: f64, x: &SVector<f64, NX>, ctx: &PolicyContext) -> SVector<f64, NU> {
        self.control_at(x, ctx.time_since_event)
    }
}
