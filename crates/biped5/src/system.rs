//! The biped as a [`HybridSystem`] and a [`SimulationModel`], and the
//! walking task posed on it.

use nalgebra::{SMatrix, SVector};

use hybrid_core::{
    CostResidualRows, EventReport, HessianBlocks, HybridSystem, LimitViolation, Problem, Scalar, SimulationModel,
    StageFirstOrder, StageWeights, Task,
};

use crate::expansion::{Expansion, ForceFunctional, NZ, to_joint_gradient, to_joint_hessian};
use crate::model::{self, NQ};
use crate::{Biped, CopAndFriction, CostWeights, Error, Ground};

/// The task of walking (docs/model.md sections 6-7): the running and impact
/// costs of Table 2 with their desired speed and discount, and the
/// constraints of a step: the contact constraints on the stance foot (with
/// the robot's friction and foot length, [`Biped::contact`]; the centre of
/// pressure and friction ones as [`CopAndFriction`] says), the swing foot
/// above the ground, and an admissible impact.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WalkingTask {
    cost: CostWeights,
    cop_and_friction: CopAndFriction,
}

impl WalkingTask {
    /// The task with the cost weights `cost`, refused when a weight is invalid.
    pub fn new(cost: CostWeights) -> Result<Self, Error> {
        cost.validate()?;
        Ok(Self { cost, cop_and_friction: CopAndFriction::Constrained })
    }

    /// The same task keeping the centre of pressure and the friction cone as `how` says.
    pub fn with_cop_and_friction(self, how: CopAndFriction) -> Self {
        Self { cop_and_friction: how, ..self }
    }

    /// The cost weights.
    pub fn cost(&self) -> &CostWeights {
        &self.cost
    }

    /// The same task at another desired speed [m/s].
    pub fn with_speed(&self, speed: f64) -> Result<Self, Error> {
        Ok(Self::new(CostWeights { desired_speed: speed, ..self.cost })?.with_cop_and_friction(self.cop_and_friction))
    }
}

/// The biped with the walking task posed on it, what the solvers take.
pub type WalkingProblem = Problem<Biped, WalkingTask>;

/// Number of path constraints (docs/model.md section 7, see the crate docs for the order).
pub const NUM_PATH: usize = 5;

/// Number of running-cost residuals ([`OptimalControlProblem::cost_residuals`]).
pub const NUM_RESIDUALS: usize = 9;

impl Biped {
    /// Directions `gamma` of the force functionals of the path constraints
    /// and the coefficient of `u1` in each.
    fn path_rows(&self) -> [(ForceFunctional, f64); NUM_PATH] {
        let (n, t) = self.ground_frame();
        let mu = self.contact.friction;
        let d = self.contact.cop_limit;
        let f = |gh: f64, gv: f64| ForceFunctional { gh, gv };
        [
            (f(-n[0], -n[1]), 0.0),
            (f(t[0] - mu * n[0], t[1] - mu * n[1]), 0.0),
            (f(-t[0] - mu * n[0], -t[1] - mu * n[1]), 0.0),
            (f(-d * n[0], -d * n[1]), 1.0),
            (f(-d * n[0], -d * n[1]), -1.0),
        ]
    }

    fn swing_height<S: Scalar>(&self, th: &[S; NQ]) -> S {
        self.swing_height_trig(&model::Trig::new(th))
    }

    fn swing_height_trig<S: Scalar>(&self, tr: &model::Trig<S>) -> S {
        let p = model::point(&self.chain().swing_foot, tr);
        p[1] - self.ground_height(p[0])
    }

    /// Flow, cost and first derivatives; returns the cost terms (for the
    /// Gauss-Newton Hessian).
    fn first_order(
        &self,
        w: &CostWeights,
        x: &SVector<f64, 10>,
        u: &SVector<f64, 5>,
        out: &mut StageFirstOrder<10, 5>,
    ) -> CostTerms {
        let e = self.expansion(x, u);
        // alpha_z J (rows of the Jacobian over (q, v, u)), then a = T^{-1} alpha
        let mut rows = [[0.0; NZ]; NQ];
        for k in 0..NQ {
            rows[k] = to_joint_gradient(&e.dalpha[k]);
        }
        let a = model::to_relative(&e.alpha);
        out.fx = SMatrix::zeros();
        out.fu = SMatrix::zeros();
        for i in 0..5 {
            out.f[i] = x[5 + i];
            out.f[5 + i] = a[i];
            out.fx[(i, 5 + i)] = 1.0;
            for j in 0..NZ {
                let v = if i == 0 { rows[0][j] } else { rows[i][j] - rows[i - 1][j] };
                if j < 10 {
                    out.fx[(5 + i, j)] = v;
                } else {
                    out.fu[(5 + i, j - 10)] = v;
                }
            }
        }
        let ct = self.cost_terms(w, &e);
        let g = to_joint_gradient(&ct.grad);
        let mut c = ct.val;
        for i in 0..5 {
            c += w.torque[i] * u[i] * u[i];
        }
        out.c = c;
        for j in 0..10 {
            out.cx[j] = g[j];
        }
        for j in 0..5 {
            out.cu[j] = g[10 + j] + 2.0 * w.torque[j] * u[j];
        }
        ct
    }

    /// The accelerations and the unweighted terms of the running cost
    /// (docs/model.md section 6) at one point, for any scalar.
    fn cost_terms_generic<S: Scalar>(
        &self,
        w: &CostWeights,
        x: &SVector<S, 10>,
        u: &SVector<S, 5>,
    ) -> GenericCostTerms<S> {
        let ch = self.chain();
        let (th, om) = model::absolute_state(x);
        let tr = model::Trig::new(&th);
        let tau = model::torques_to_absolute(u.as_slice());
        let alpha = ch.accel_trig(&tr, &om, &tau);
        let speed_error = model::point_velocity(&ch.hip, &tr, &om)[0] - w.desired_speed;
        let f1h = ch.ground_force_trig(&tr, &om, &alpha)[0];
        let d = self.swing_height_trig(&tr) - w.clearance_height;
        GenericCostTerms { alpha, speed_error, f1h, clearance_gap: (d.re() < 0.0).then_some(d), torso_rate: om[2] }
    }

    fn expansion(&self, x: &SVector<f64, 10>, u: &SVector<f64, 5>) -> Expansion {
        let (th, om) = model::absolute_state(x);
        let tau = model::torques_to_absolute(u.as_slice());
        Expansion::new(self.chain(), &th, &om, &tau)
    }

    /// Running cost value, its gradient over z = (theta, omega, tau) without
    /// the torque term, and the pieces the Hessian needs.
    fn cost_terms(&self, w: &CostWeights, e: &Expansion) -> CostTerms {
        let ch = self.chain();
        let mut val = 0.0;
        let mut grad = [0.0; NZ];
        // hip speed
        let lh = &ch.hip;
        let mut vh = 0.0;
        let mut gvh = [0.0; NZ];
        for k in 0..NQ {
            vh -= lh[k] * e.cth[k] * e.om[k];
            gvh[k] = lh[k] * e.sth[k] * e.om[k];
            gvh[NQ + k] = -lh[k] * e.cth[k];
        }
        let ev = vh - w.desired_speed;
        val += w.speed * ev * ev;
        for j in 0..NZ {
            grad[j] += 2.0 * w.speed * ev * gvh[j];
        }
        // horizontal ground force
        let fh = ForceFunctional { gh: 1.0, gv: 0.0 };
        let f1h = fh.value(ch, e);
        let gf = fh.gradient(ch, e);
        val += w.ground_force * f1h * f1h;
        for j in 0..NZ {
            grad[j] += 2.0 * w.ground_force * f1h * gf[j];
        }
        // swing foot clearance
        let l2 = &ch.swing_foot;
        let mut hgt = 0.0;
        let mut gh = [0.0; NZ];
        for k in 0..NQ {
            hgt += l2[k] * (e.cth[k] + self.tan_slope * e.sth[k]);
            gh[k] = l2[k] * (-e.sth[k] + self.tan_slope * e.cth[k]);
        }
        let dc = (hgt - w.clearance_height).min(0.0);
        val += w.clearance * dc * dc;
        for j in 0..NZ {
            grad[j] += 2.0 * w.clearance * dc * gh[j];
        }
        // torso angular velocity
        let wt = e.om[2];
        val += w.torso_rate * wt * wt;
        grad[NQ + 2] += 2.0 * w.torso_rate * wt;
        CostTerms { val, grad, ev, gvh, f1h, gf, dc, gh, om2: wt }
    }
}

/// [`Biped::cost_terms_generic`]: the absolute accelerations, the hip speed
/// error, the horizontal ground force, the clearance shortfall (when the
/// swing foot is below `h_d`) and the torso's angular velocity.
struct GenericCostTerms<S> {
    alpha: [S; 5],
    speed_error: S,
    f1h: S,
    clearance_gap: Option<S>,
    torso_rate: S,
}

struct CostTerms {
    val: f64,
    grad: [f64; NZ],
    ev: f64,
    gvh: [f64; NZ],
    f1h: f64,
    gf: [f64; NZ],
    dc: f64,
    gh: [f64; NZ],
    om2: f64,
}

fn add_outer(out: &mut [[f64; NZ]; NZ], w: f64, a: &[f64; NZ]) {
    if w == 0.0 {
        return;
    }
    for i in 0..NZ {
        if a[i] == 0.0 {
            continue;
        }
        let wa = w * a[i];
        for j in 0..NZ {
            out[i][j] += wa * a[j];
        }
    }
}

/// `xdot = (qdot, qddot)` from the absolute angular accelerations.
fn state_derivative<S: Scalar>(x: &SVector<S, 10>, al: &[S; 5]) -> SVector<S, 10> {
    let a = model::to_relative(al);
    SVector::from_fn(|i, _| if i < 5 { x[5 + i] } else { a[i - 5] })
}

impl HybridSystem<10, 5> for Biped {
    fn flow<S: Scalar>(&self, x: &SVector<S, 10>, u: &SVector<S, 5>) -> SVector<S, 10> {
        let (th, om) = model::absolute_state(x);
        let tau = model::torques_to_absolute(u.as_slice());
        state_derivative(x, &self.chain().accel_abs(&th, &om, &tau))
    }

    /// Swing-foot height above the ground line, `p2v - p2h tan(alpha)`.
    fn guard<S: Scalar>(&self, x: &SVector<S, 10>) -> S {
        let th = model::to_absolute(&x.as_slice()[..5]);
        self.swing_height(&th)
    }

    fn reset<S: Scalar>(&self, x: &SVector<S, 10>) -> SVector<S, 10> {
        self.impact_map(x).x_plus
    }

    fn guard_enabled(&self, x: &SVector<f64, 10>) -> bool {
        let th = model::to_absolute(&x.as_slice()[..5]);
        self.chain().point(&self.chain().swing_foot, &th)[0] > 0.0
    }
}

impl Task<Biped, 10, 5> for WalkingTask {
    /// docs/model.md section 6: `u^T W_u u + w_v (p3h_dot - v_d)^2 + w_r f1h^2 +
    /// w_c min(0, height - h_d)^2 + w_t (qdot1 + qdot2 + qdot3)^2`.
    fn running_cost<S: Scalar>(&self, sys: &Biped, x: &SVector<S, 10>, u: &SVector<S, 5>) -> S {
        self.flow_and_running_cost(sys, x, u).1
    }

    /// One evaluation of the angles' sines and cosines and of the
    /// accelerations for both (the running cost needs the ground force).
    fn flow_and_running_cost<S: Scalar>(
        &self,
        sys: &Biped,
        x: &SVector<S, 10>,
        u: &SVector<S, 5>,
    ) -> (SVector<S, 10>, S) {
        let w = &self.cost;
        let t = sys.cost_terms_generic(&self.cost, x, u);
        let mut c = S::zero();
        for i in 0..5 {
            c += u[i] * u[i] * w.torque[i];
        }
        c += t.speed_error * t.speed_error * w.speed;
        c += t.f1h * t.f1h * w.ground_force;
        if let Some(d) = t.clearance_gap {
            c += d * d * w.clearance;
        }
        c += t.torso_rate * t.torso_rate * w.torso_rate;
        (state_derivative(x, &t.alpha), c)
    }

    /// `w_I (p2h_dot)^2` at the pre-impact state.
    fn impact_cost<S: Scalar>(&self, sys: &Biped, x: &SVector<S, 10>) -> S {
        let (th, om) = model::absolute_state(x);
        let v = sys.chain().point_velocity(&sys.chain().swing_foot, &th, &om);
        v[0] * v[0] * self.cost.impact
    }

    fn discount_rate(&self) -> f64 {
        self.cost.discount
    }

    /// All five rows, or with [`CopAndFriction::Penalised`] the first (`-f_n <= 0`) alone.
    fn num_path_constraints(&self) -> usize {
        match self.cop_and_friction {
            CopAndFriction::Constrained => NUM_PATH,
            CopAndFriction::Penalised => 1,
        }
    }

    fn path_constraints<S: Scalar>(&self, sys: &Biped, x: &SVector<S, 10>, u: &SVector<S, 5>, out: &mut [S]) {
        let ch = sys.chain();
        let (th, om) = model::absolute_state(x);
        let tau = model::torques_to_absolute(u.as_slice());
        let al = ch.accel_abs(&th, &om, &tau);
        let f1 = ch.ground_force(&th, &om, &al);
        for ((g, cu), out) in sys.path_rows().iter().zip(&mut out[..self.num_path_constraints()]) {
            *out = f1[0] * g.gh + f1[1] * g.gv + u[0] * *cu;
        }
    }

    fn num_node_constraints(&self) -> usize {
        1
    }

    /// The swing foot stays above the ground: `-height <= 0`.
    fn node_constraints<S: Scalar>(&self, sys: &Biped, x: &SVector<S, 10>, out: &mut [S]) {
        out[0] = -sys.guard(x);
    }

    fn num_impact_constraints(&self) -> usize {
        2
    }

    /// `gdot <= 0` (moving down through the ground line) and `-p2h <= 0` (ahead).
    fn impact_constraints<S: Scalar>(&self, sys: &Biped, x: &SVector<S, 10>, out: &mut [S]) {
        let (th, om) = model::absolute_state(x);
        let ch = sys.chain();
        let v = ch.point_velocity(&ch.swing_foot, &th, &om);
        let p = ch.point(&ch.swing_foot, &th);
        out[0] = v[1] - v[0] * sys.tan_slope;
        out[1] = -p[0];
    }

    /// Nine residuals, `c = |r|^2`: `sqrt(W_u) u` (5), `sqrt(w_v) (p3h_dot -
    /// v_d)`, `sqrt(w_r) f1h`, `sqrt(w_c) min(0, p2v - h_d)`, `sqrt(w_t)
    /// (qdot1 + qdot2 + qdot3)` (docs/model.md section 6).
    fn num_cost_residuals(&self) -> usize {
        NUM_RESIDUALS
    }

    fn cost_residuals<S: Scalar>(&self, sys: &Biped, x: &SVector<S, 10>, u: &SVector<S, 5>, out: &mut [S]) {
        let w = &self.cost;
        let t = sys.cost_terms_generic(&self.cost, x, u);
        for i in 0..5 {
            out[i] = u[i] * w.torque[i].sqrt();
        }
        out[5] = t.speed_error * w.speed.sqrt();
        out[6] = t.f1h * w.ground_force.sqrt();
        out[7] = t.clearance_gap.map_or(S::zero(), |d| d * w.clearance.sqrt());
        out[8] = t.torso_rate * w.torso_rate.sqrt();
    }

    /// The residual rows from the gradients that the first order computes anyway.
    fn stage_first_order_residuals(
        &self,
        sys: &Biped,
        x: &SVector<f64, 10>,
        u: &SVector<f64, 5>,
        out: &mut StageFirstOrder<10, 5>,
        rows: &mut CostResidualRows<10, 5>,
    ) {
        let ct = sys.first_order(&self.cost, x, u, out);
        let w = &self.cost;
        rows.len = NUM_RESIDUALS;
        for i in 0..5 {
            let s = w.torque[i].sqrt();
            rows.r[i] = s * u[i];
            rows.rx[i] = SVector::zeros();
            rows.ru[i] = SVector::zeros();
            rows.ru[i][i] = s;
        }
        let mut set = |k: usize, weight: f64, value: f64, grad: &[f64; NZ]| {
            let (s, g) = (weight.sqrt(), to_joint_gradient(grad));
            rows.r[k] = s * value;
            rows.rx[k] = SVector::from_fn(|j, _| s * g[j]);
            rows.ru[k] = SVector::from_fn(|j, _| s * g[10 + j]);
        };
        set(5, w.speed, ct.ev, &ct.gvh);
        set(6, w.ground_force, ct.f1h, &ct.gf);
        // an inactive clearance term has a zero residual and a zero row
        set(7, w.clearance, ct.dc.min(0.0), if ct.dc < 0.0 { &ct.gh } else { &[0.0; NZ] });
        let mut torso = [0.0; NZ];
        torso[NQ + 2] = 1.0;
        set(8, w.torso_rate, ct.om2, &torso);
    }

    fn stage_first_order(
        &self,
        sys: &Biped,
        x: &SVector<f64, 10>,
        u: &SVector<f64, 5>,
        out: &mut StageFirstOrder<10, 5>,
    ) {
        sys.first_order(&self.cost, x, u, out);
    }

    fn stage_hessian(
        &self,
        sys: &Biped,
        x: &SVector<f64, 10>,
        u: &SVector<f64, 5>,
        weights: &StageWeights<'_, 10>,
        out: &mut HessianBlocks<10, 5>,
    ) {
        let ch = sys.chain();
        let e = sys.expansion(x, u);
        let mut h = [[0.0; NZ]; NZ];
        // flow: mu_a . a = (T^{-T} mu_a) . alpha
        let mu_a: [f64; NQ] = std::array::from_fn(|i| weights.flow[5 + i]);
        let mut mu = model::torques_to_absolute(&mu_a);
        let wc = weights.cost;
        if wc != 0.0 {
            let w = &self.cost;
            let ct = sys.cost_terms(&self.cost, &e);
            // hip speed: 2 w_v (g g^T + e H), H diagonal blocks
            add_outer(&mut h, 2.0 * wc * w.speed, &ct.gvh);
            let lh = &ch.hip;
            for k in 0..NQ {
                let s = 2.0 * wc * w.speed * ct.ev;
                h[k][k] += s * lh[k] * e.cth[k] * e.om[k];
                h[k][NQ + k] += s * lh[k] * e.sth[k];
                h[NQ + k][k] += s * lh[k] * e.sth[k];
            }
            // w_r f1h^2
            let fh = ForceFunctional { gh: 1.0, gv: 0.0 };
            add_outer(&mut h, 2.0 * wc * w.ground_force, &ct.gf);
            let lam = 2.0 * wc * w.ground_force * ct.f1h;
            fh.add_direct_hessian(ch, &e, lam, &mut h);
            let fa = fh.alpha_coefficients(ch, &e);
            for k in 0..NQ {
                mu[k] += lam * fa[k];
            }
            // clearance
            if ct.dc < 0.0 {
                add_outer(&mut h, 2.0 * wc * w.clearance, &ct.gh);
                let l2 = &ch.swing_foot;
                for k in 0..NQ {
                    h[k][k] += 2.0 * wc * w.clearance * ct.dc * l2[k] * (-e.cth[k] - sys.tan_slope * e.sth[k]);
                }
            }
            h[NQ + 2][NQ + 2] += 2.0 * wc * w.torso_rate;
        }
        if !weights.path.is_empty() {
            for ((g, _), &lam) in sys.path_rows().iter().zip(weights.path) {
                if lam != 0.0 {
                    g.add_direct_hessian(ch, &e, lam, &mut h);
                    let fa = g.alpha_coefficients(ch, &e);
                    for k in 0..NQ {
                        mu[k] += lam * fa[k];
                    }
                }
            }
        }
        e.add_contracted_hessian(ch, &mu, &mut h);
        let hq = to_joint_hessian(&h);
        for i in 0..10 {
            for j in 0..10 {
                out.xx[(i, j)] = hq[i][j];
            }
            for j in 0..5 {
                out.xu[(i, j)] = hq[i][10 + j];
            }
        }
        for i in 0..5 {
            for j in 0..5 {
                out.uu[(i, j)] = hq[10 + i][10 + j];
            }
            out.uu[(i, i)] += 2.0 * wc * self.cost.torque[i];
        }
    }

    fn path_jacobian(
        &self,
        sys: &Biped,
        x: &SVector<f64, 10>,
        u: &SVector<f64, 5>,
        b: &mut [f64],
        jx: &mut [f64],
        ju: &mut [f64],
    ) {
        let ch = sys.chain();
        let e = sys.expansion(x, u);
        for (i, (g, cu)) in sys.path_rows().iter().take(self.num_path_constraints()).enumerate() {
            b[i] = g.value(ch, &e) + cu * u[0];
            let gr = to_joint_gradient(&g.gradient(ch, &e));
            jx[i * 10..(i + 1) * 10].copy_from_slice(&gr[..10]);
            ju[i * 5..(i + 1) * 5].copy_from_slice(&gr[10..]);
            ju[i * 5] += cu;
        }
    }
}

/// A push on the biped: a force `(F_h, F_v)` \[N\] on its hip, world horizontal and vertical.
pub type HipForce = nalgebra::Vector2<f64>;

impl SimulationModel<10, 5> for Biped {
    type Force = HipForce;
    /// The stance ankle's world position \[m\] (the step frame's origin).
    type Frame = [f64; 2];

    /// The flow under a force `(F_h, F_v)` \[N\] on the hip: `u + J_hip^T F`.
    fn forced_flow(&self, x: &SVector<f64, 10>, u: &SVector<f64, 5>, force: &HipForce) -> SVector<f64, 10> {
        self.flow(x, &self.joint_torques(x, u, force))
    }

    /// The new stance ankle: the swing foot at the impact.
    fn next_frame(&self, frame: &[f64; 2], x_minus: &SVector<f64, 10>) -> [f64; 2] {
        let th = model::to_absolute(&x_minus.as_slice()[..5]);
        let foot = self.chain().point(&self.chain().swing_foot, &th);
        [frame[0] + foot[0], frame[1] + foot[1]]
    }

    /// The swing foot passing under the ground line ahead of the stance foot
    /// (below it when it came ahead) ends the run: a trip.
    fn penetration_reason(&self) -> &'static str {
        "the swing foot passed under the ground (below it as it came ahead of the stance foot)"
    }

    /// docs/model.md section 10: every joint torque clamped to `+-torque_limit`.
    fn saturate(&self, u: &SVector<f64, 5>) -> SVector<f64, 5> {
        let l = self.torque_limit();
        u.map(|v| v.clamp(-l, l))
    }

    /// docs/model.md section 10: hip below 0.5 m, torso |phi3| > 1.2 rad, a knee on
    /// the ground, or a non-finite state.
    fn failure(&self, x: &SVector<f64, 10>) -> Option<&'static str> {
        self.guard_and_failure(x).1
    }

    /// The swing-foot height ([`HybridSystem::guard`]) and [`Self::failure`]
    /// from one evaluation of the sines and cosines.
    fn guard_and_failure(&self, x: &SVector<f64, 10>) -> (f64, Option<&'static str>) {
        self.guard_and_failure_trig(x, &model::Trig::new(&model::to_absolute(&x.as_slice()[..5])))
    }

    /// The guard, the failure, the flow and the outputs share the sines,
    /// cosines and accelerations.
    fn guard_failure_and_flow(
        &self,
        x: &SVector<f64, 10>,
        u: &SVector<f64, 5>,
        force: &HipForce,
        out: Option<&mut [f64]>,
    ) -> (f64, Option<&'static str>, SVector<f64, 10>) {
        let (tr, om, al) = self.trig_and_accelerations(x, u, force);
        let (guard, failure) = self.guard_and_failure_trig(x, &tr);
        if let Some(out) = out {
            self.write_outputs(&tr, &om, &al, u, force, out);
        }
        (guard, failure, state_derivative(x, &al))
    }

    /// docs/model.md section 10: the joints' stops ([`crate::MechanicalLimits`]:
    /// the knees bent backwards, then the knees', hips' and stance ankle's
    /// ranges; they count at once), the joints' speeds, and the stance
    /// contact (the foot pulling, its centre of pressure off the foot,
    /// slipping); these two with [`crate::MechanicalLimits::grace`].
    fn limit_groups(&self) -> &'static [&'static str] {
        &["joint stops", "joint speeds", "stance contact"]
    }

    /// The first limit of `group` broken, in [`Self::limit_groups`]' order.
    fn limit_violation(
        &self,
        group: usize,
        x: &SVector<f64, 10>,
        u: &SVector<f64, 5>,
        force: &HipForce,
    ) -> Option<LimitViolation> {
        let l = &self.limits;
        let broken = |limit, quantity, value: f64, bound: f64, unit, grace| {
            // NaN breaks every limit
            (!(value <= bound)).then_some(LimitViolation { limit, quantity, value, bound, unit, grace })
        };
        match group {
            0 => {
                let ankle = x[0] - self.slope();
                let stops = [
                    ("stance knee bent backwards", "-q2", -x[1], l.knee_hyperextension),
                    ("swing knee bent backwards", "q5", x[4], l.knee_hyperextension),
                    ("stance knee beyond its flexion", "q2", x[1], l.knee_flexion),
                    ("swing knee beyond its flexion", "-q5", -x[4], l.knee_flexion),
                    ("stance hip beyond its flexion", "-q3", -x[2], l.hip_flexion),
                    ("stance hip beyond its extension", "q3", x[2], l.hip_extension),
                    ("swing hip beyond its flexion", "q4", x[3], l.hip_flexion),
                    ("swing hip beyond its extension", "-q4", -x[3], l.hip_extension),
                    ("stance ankle beyond its dorsiflexion", "slope - q1", -ankle, l.ankle_dorsiflexion),
                    ("stance ankle beyond its plantarflexion", "q1 - slope", ankle, l.ankle_plantarflexion),
                ];
                stops.iter().find_map(|(limit, q, value, bound)| broken(*limit, *q, *value, *bound, "rad", 0.0))
            }
            1 => {
                const SPEEDS: [(&str, &str); 5] = [
                    ("stance ankle faster than its actuator", "|qdot1|"),
                    ("stance knee faster than its actuator", "|qdot2|"),
                    ("stance hip faster than its actuator", "|qdot3|"),
                    ("swing hip faster than its actuator", "|qdot4|"),
                    ("swing knee faster than its actuator", "|qdot5|"),
                ];
                SPEEDS
                    .iter()
                    .enumerate()
                    .find_map(|(i, (limit, q))| broken(*limit, *q, x[5 + i].abs(), l.joint_speed, "rad/s", l.grace))
            }
            2 => {
                let (tr, om, al) = self.trig_and_accelerations(x, u, force);
                let (_, normal, tangential) = self.stance_force(&tr, &om, &al, force);
                let (mu, half_foot) = (self.contact.friction, self.contact.cop_limit);
                let cop = (u[0] / normal).abs();
                let slip = (tangential / normal).abs();
                broken("stance foot pulling on the ground", "-f_n", -normal, 0.0, "N", l.grace)
                    .or_else(|| broken("centre of pressure off the foot", "|u1 / f_n|", cop, half_foot, "m", l.grace))
                    .or_else(|| broken("stance foot slipping", "|f_t / f_n|", slip, mu, "", l.grace))
            }
            _ => None,
        }
    }

    /// The robot on the ground as it is around the stance ankle at `frame`
    /// (only a ground that bends depends on it).
    fn in_frame(&self, frame: &[f64; 2]) -> Option<Self> {
        matches!(self.ground(), Ground::OntoSlope { .. }).then(|| self.at(*frame))
    }

    fn event_report(&self, x_minus: &SVector<f64, 10>) -> EventReport {
        let imp = self.impact(x_minus);
        EventReport { impulse: imp.impulse.to_vec(), violations: imp.violations.iter().map(|v| v.name()).collect() }
    }

    fn output_names(&self) -> &'static [&'static str] {
        &["f1h", "f1v", "f_normal", "f_tangential", "cop", "com_x", "com_y", "com_vx", "com_vy", "hip_x", "hip_vx"]
    }

    fn outputs(&self, x: &SVector<f64, 10>, u: &SVector<f64, 5>, force: &HipForce, out: &mut [f64]) {
        let (tr, om, al) = self.trig_and_accelerations(x, u, force);
        self.write_outputs(&tr, &om, &al, u, force, out);
    }

    /// The outputs share the flow's sines, cosines and accelerations.
    fn outputs_and_flow(
        &self,
        x: &SVector<f64, 10>,
        u: &SVector<f64, 5>,
        force: &HipForce,
        out: &mut [f64],
    ) -> SVector<f64, 10> {
        let (tr, om, al) = self.trig_and_accelerations(x, u, force);
        self.write_outputs(&tr, &om, &al, u, force, out);
        state_derivative(x, &al)
    }
}

impl Biped {
    /// The joint torques `u` plus those of the hip force, `J_hip^T F` (`u`
    /// itself without a force).
    fn joint_torques(&self, x: &SVector<f64, 10>, u: &SVector<f64, 5>, force: &HipForce) -> SVector<f64, 5> {
        if force[0] == 0.0 && force[1] == 0.0 {
            return *u;
        }
        let q: [f64; 5] = std::array::from_fn(|i| x[i]);
        u + self.hip_force_to_joints(&q, &[force[0], force[1]])
    }

    /// The sines and cosines of the absolute angles at `x`, their rates and
    /// the accelerations under [`Biped::joint_torques`]: the same operations
    /// as `forced_flow`'s, so its values bit for bit.
    fn trig_and_accelerations(
        &self,
        x: &SVector<f64, 10>,
        u: &SVector<f64, 5>,
        force: &HipForce,
    ) -> (model::Trig<f64>, [f64; 5], [f64; 5]) {
        let ue = self.joint_torques(x, u, force);
        let (th, om) = model::absolute_state(x);
        let tr = model::Trig::new(&th);
        let al = self.chain().accel_trig(&tr, &om, &model::torques_to_absolute(ue.as_slice()));
        (tr, om, al)
    }

    /// [`SimulationModel::guard_and_failure`] from the sines and cosines of
    /// the absolute angles.
    fn guard_and_failure_trig(&self, x: &SVector<f64, 10>, tr: &model::Trig<f64>) -> (f64, Option<&'static str>) {
        let ch = self.chain();
        let guard = self.swing_height_trig(tr);
        if !x.iter().all(|v| v.is_finite()) {
            return (guard, Some("non-finite state"));
        }
        let failure = if self.height_above_ground(&model::point(&ch.hip, tr)) < 0.5 {
            Some("hip below 0.5 m above the ground")
        } else if (x[0] + x[1] + x[2]).abs() > 1.2 {
            Some("torso pitched beyond 1.2 rad")
        } else if self.height_above_ground(&model::point(&ch.stance_knee, tr)) <= 0.0 {
            Some("stance knee touched the ground")
        } else if self.height_above_ground(&model::point(&ch.swing_knee, tr)) <= 0.0 {
            Some("swing knee touched the ground")
        } else {
            None
        };
        (guard, failure)
    }

    /// The recorded outputs (`output_names`) from the sines and cosines of
    /// the absolute angles, their rates and accelerations (under the joint
    /// torques and the hip force's), with `u` the joint torques and `force`
    /// the hip force.
    /// The stance foot's ground force in the world frame and along the
    /// normal and the tangent of the ground under it (it balances the hip
    /// force too).
    fn stance_force(
        &self,
        tr: &model::Trig<f64>,
        om: &[f64; 5],
        al: &[f64; 5],
        force: &HipForce,
    ) -> ([f64; 2], f64, f64) {
        let f = self.chain().ground_force_trig(tr, om, al);
        let f = [f[0] - force[0], f[1] - force[1]];
        let (n, t) = self.ground_frame();
        (f, f[0] * n[0] + f[1] * n[1], f[0] * t[0] + f[1] * t[1])
    }

    fn write_outputs(
        &self,
        tr: &model::Trig<f64>,
        om: &[f64; 5],
        al: &[f64; 5],
        u: &SVector<f64, 5>,
        force: &HipForce,
        out: &mut [f64],
    ) {
        let ch = self.chain();
        // the stance ankle torque is u1 alone
        let (f, normal, tangential) = self.stance_force(tr, om, al, force);
        let com_l: [f64; 5] = std::array::from_fn(|k| ch.b[k] / ch.total_mass);
        let (com, com_v) = (model::point(&com_l, tr), model::point_velocity(&com_l, tr, om));
        let (hip, hip_v) = (model::point(&ch.hip, tr), model::point_velocity(&ch.hip, tr, om));
        let vals =
            [f[0], f[1], normal, tangential, u[0] / normal, com[0], com[1], com_v[0], com_v[1], hip[0], hip_v[0]];
        out[..vals.len()].copy_from_slice(&vals);
    }
}
