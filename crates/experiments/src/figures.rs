//! The paper's figures built from artifacts.

use std::path::Path;

use biped5::Biped;
use nalgebra::SVector;

use crate::artifact::GaitFile;
use crate::plots::{Figure, PALETTE, Panel, Series, Style, save};

/// The stick figure (polylines) of a configuration, shifted by `origin`.
pub fn stick(robot: &Biped, q: &[f64; 5], origin: [f64; 2]) -> Vec<Vec<(f64, f64)>> {
    let p = robot.skeleton(q);
    let s = |i: usize| (p[i][0] + origin[0], p[i][1] + origin[1]);
    vec![vec![s(0), s(1), s(2), s(3)], vec![s(2), s(4), s(5)]]
}

/// Fig. 2: (a) stick diagram every 50 ms over two steps, (b) value per DDP
/// iteration, (c) norms of each control's feedback gains, (d) joint torques.
pub fn fig2(robot: &Biped, g: &GaitFile, out: &Path) -> crate::Result<()> {
    let dt = g.ddp.dt;
    let n = g.ddp.controls.len();
    // (a)
    let mut a = Panel {
        title: "(a) stick diagram every 50 ms".into(),
        xlabel: "x [m]".into(),
        ylabel: "y [m]".into(),
        equal_aspect: true,
        ..Default::default()
    };
    let step = g.step_length;
    let mut t = 0.0;
    let mut i = 0;
    while t < 2.0 * g.period - 1e-9 {
        let stepno = (t / g.period).floor() as usize;
        let k = (((t - stepno as f64 * g.period) / dt).round() as usize).min(n);
        let x = g.ddp.states[k];
        let q: [f64; 5] = std::array::from_fn(|j| x[j]);
        let color = PALETTE[stepno % 2];
        for line in stick(robot, &q, [stepno as f64 * step, 0.0]) {
            a.series.push(Series { label: String::new(), points: line, color, style: Style::Thin });
        }
        t += 0.05;
        i += 1;
    }
    let _ = i;
    a.series.push(Series {
        label: "ground".into(),
        points: vec![(-0.5, 0.0), (2.0 * step + 0.5, 0.0)],
        color: PALETTE[2],
        style: Style::Line,
    });
    // (b)
    let b = Panel {
        title: "(b) value V(x0) per DDP iteration".into(),
        xlabel: "iteration".into(),
        ylabel: "V(x0)".into(),
        series: vec![Series::line(
            "V(x0)",
            g.ddp.value_history.iter().enumerate().map(|(i, v)| (i as f64, *v)).collect(),
            PALETTE[0],
        )],
        ..Default::default()
    };
    // (c)
    let names = ["u1 stance ankle", "u2 stance knee", "u3 stance hip", "u4 swing hip", "u5 swing knee"];
    let mut c = Panel {
        title: "(c) norm of each control's feedback gains".into(),
        xlabel: "t [s]".into(),
        ylabel: "|K_i| [N m / state unit]".into(),
        ..Default::default()
    };
    let mut d = Panel {
        title: "(d) joint torques".into(),
        xlabel: "t [s]".into(),
        ylabel: "u [N m]".into(),
        ..Default::default()
    };
    for j in 0..5 {
        let pts =
            (0..n).map(|k| (k as f64 * dt, g.ddp.gains[k][j].iter().map(|v| v * v).sum::<f64>().sqrt())).collect();
        c.series.push(Series::line(names[j], pts, PALETTE[j]));
        let pts = (0..n).map(|k| (k as f64 * dt, g.ddp.controls[k][j])).collect();
        d.series.push(Series::line(names[j], pts, PALETTE[j]));
    }
    let size = (760, 520);
    save(&Figure { panels: vec![a], columns: 1, panel_size: (1100, 460) }, &out.join("fig2a.svg"))?;
    save(&Figure { panels: vec![b], columns: 1, panel_size: size }, &out.join("fig2b.svg"))?;
    save(&Figure { panels: vec![c], columns: 1, panel_size: size }, &out.join("fig2c.svg"))?;
    save(&Figure { panels: vec![d], columns: 1, panel_size: size }, &out.join("fig2d.svg"))?;
    Ok(())
}

/// States of a gait file's DDP grid as vectors.
pub fn ddp_states(g: &GaitFile) -> Vec<SVector<f64, 10>> {
    g.ddp.states.iter().map(|x| SVector::from(*x)).collect()
}
