//! `cargo xtask model`: the model's quantities at one state, as JSON.

use anyhow::Result;
use biped5::Biped;
use clap::Args;
use hybrid_core::HybridSystem;
use nalgebra::SVector;
use serde_json::json;

use crate::bad_input;

/// Arguments of `cargo xtask model`.
#[derive(Args, Debug)]
pub struct ModelArgs {
    /// Joint angles q1..q5 [rad], comma separated.
    #[arg(long, allow_hyphen_values = true)]
    q: String,
    /// Joint velocities qdot1..qdot5 [rad/s], comma separated.
    #[arg(long, allow_hyphen_values = true)]
    qdot: String,
    /// Joint torques u1..u5 [N m], comma separated (default zero).
    #[arg(long, allow_hyphen_values = true)]
    u: Option<String>,
    /// Ground slope [degrees], uphill positive.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    slope: f64,
    /// Apply the impact map regardless of the guard value.
    #[arg(long)]
    impact: bool,
}

/// Parses exactly five finite comma-separated numbers.
pub fn parse_vec5(flag: &str, s: &str) -> Result<[f64; 5]> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != 5 {
        return Err(bad_input(format!(
            "--{flag} needs 5 comma-separated numbers (e.g. 0,0.3,-0.2,0.1,-0.4), got {} in '{s}'",
            parts.len()
        )));
    }
    let mut v = [0.0; 5];
    for (i, p) in parts.iter().enumerate() {
        v[i] = p.parse::<f64>().map_err(|_| bad_input(format!("--{flag}: '{p}' (entry {}) is not a number", i + 1)))?;
        if !v[i].is_finite() {
            return Err(bad_input(format!("--{flag}: entry {} is not finite ({p})", i + 1)));
        }
    }
    Ok(v)
}

/// Runs the command.
pub fn run(a: &ModelArgs) -> Result<()> {
    let q = parse_vec5("q", &a.q)?;
    let qd = parse_vec5("qdot", &a.qdot)?;
    let u = match &a.u {
        Some(s) => parse_vec5("u", s)?,
        None => [0.0; 5],
    };
    if !a.slope.is_finite() || a.slope.abs() >= 60.0 {
        return Err(bad_input(format!("--slope must be a finite angle in (-60, 60) degrees, got {}", a.slope)));
    }
    let robot = Biped::default().with_slope(a.slope.to_radians()).map_err(|e| bad_input(e.to_string()))?;
    let x = SVector::<f64, 10>::from_fn(|i, _| if i < 5 { q[i] } else { qd[i - 5] });
    let uv = SVector::<f64, 5>::from(u);
    let m = robot.mass_matrix(&q);
    let h = robot.bias(&q, &qd);
    let qdd = robot.forward_dynamics(&x, &uv);
    let k = robot.kinematics(&x);
    let c = robot.contact(&x, &uv);
    let g = robot.guard(&x);
    let mrows: Vec<Vec<f64>> = (0..5).map(|i| (0..5).map(|j| m[(i, j)]).collect()).collect();
    let (kinetic, potential) = robot.energy(&x);
    let cop = if c.cop.is_finite() { json!(c.cop) } else { json!(null) };
    let mut out = json!({
        "M": mrows,
        "h": h.as_slice(),
        "qddot": qdd.as_slice(),
        "hip": k.hip,
        "swing_foot": k.swing_foot,
        "com": k.com,
        "stance_knee": k.stance_knee,
        "swing_knee": k.swing_knee,
        "grf": c.force,
        "grf_normal": c.normal,
        "grf_tangential": c.tangential,
        "cop": cop,
        "guard": g,
        "energy": {"kinetic": kinetic, "potential": potential},
        "slope_rad": robot.slope(),
    });
    if a.impact || g.abs() < 1e-9 {
        let imp = robot.impact(&x);
        let names: Vec<&str> = imp.violations.iter().map(|v| v.name()).collect();
        out["impact"] = json!({
            "x_plus": imp.x_plus,
            "impulse": imp.impulse,
            "old_stance_foot_vel": imp.old_stance_foot_vel,
            "violations": names,
        });
    }
    println!("{}", serde_json::to_string_pretty(&out)?);
    Ok(())
}
