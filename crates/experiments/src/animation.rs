//! Animations of the walking robot: one self-contained SVG (SMIL animation,
//! plays in any browser, no script) with one lane per run, the sloped ground,
//! the push marked by an arrow on the hip, a time bar, and each lane's
//! outcome (a run that fell freezes at its last frame and says why).

use std::fmt::Write;
use std::path::Path;

use biped5::Biped;
use nalgebra::SVector;

use crate::artifact;
use crate::controllers::Controller;
use crate::pipeline::BipedRun;

/// One animated run.
pub struct Lane<'a> {
    /// Label shown above the lane (e.g. the controller).
    pub label: String,
    /// The robot (its ground is drawn).
    pub robot: &'a Biped,
    /// Sample times \[s\].
    pub times: &'a [f64],
    /// States at the samples.
    pub states: &'a [SVector<f64, 10>],
    /// World position of the stance ankle at the samples.
    pub stance: &'a [[f64; 2]],
    /// How the run ended, if not completed (shown in the lane).
    pub outcome: Option<String>,
}

/// A horizontal push to draw: start \[s\], duration \[s\], impulse [N s].
#[derive(Debug, Clone, Copy)]
pub struct PushMark {
    /// Start \[s\].
    pub start: f64,
    /// Duration \[s\].
    pub duration: f64,
    /// Impulse [N s] (sign: direction).
    pub impulse: f64,
}

/// The two polylines of a lane at time `t` (world coordinates): stance leg
/// and torso, swing leg; `None` before the first sample.
type Pose = (Vec<(f64, f64)>, Vec<(f64, f64)>);

fn pose(lane: &Lane<'_>, t: f64) -> Option<Pose> {
    let i = lane.times.partition_point(|s| *s <= t).saturating_sub(1).min(lane.times.len().saturating_sub(1));
    let x = lane.states.get(i)?;
    let q: [f64; 5] = std::array::from_fn(|j| x[j]);
    let o = lane.stance[i];
    let p = lane.robot.skeleton(&q);
    let w = |k: usize| (p[k][0] + o[0], p[k][1] + o[1]);
    Some((vec![w(0), w(1), w(2), w(3)], vec![w(2), w(4), w(5)]))
}

/// A filmstrip of the same runs as a static figure (SVG and PNG next to
/// `svg_path`): one panel per lane, the robot every `every` seconds.
pub fn write_filmstrip(svg_path: &Path, title: &str, lanes: &[Lane<'_>], every: f64) -> crate::Result<()> {
    use crate::plots::{Figure, PALETTE, Panel, Series, Style, save};
    let mut panels = Vec::new();
    for lane in lanes {
        let t_end = lane.times.last().copied().unwrap_or(0.0);
        let mut panel = Panel {
            title: format!(
                "{title}: {}{}",
                lane.label,
                lane.outcome.as_ref().map(|o| format!(" ({o})")).unwrap_or_default()
            ),
            xlabel: "x [m]".into(),
            ylabel: "y [m]".into(),
            equal_aspect: true,
            ..Default::default()
        };
        let mut t = 0.0;
        let (mut xmin, mut xmax) = (f64::INFINITY, f64::NEG_INFINITY);
        while t <= t_end + 1e-9 {
            if let Some((a, b)) = pose(lane, t) {
                for &(x, _) in a.iter().chain(&b) {
                    xmin = xmin.min(x);
                    xmax = xmax.max(x);
                }
                panel.series.push(Series { label: String::new(), points: a, color: PALETTE[0], style: Style::Thin });
                panel.series.push(Series { label: String::new(), points: b, color: PALETTE[1], style: Style::Thin });
            }
            t += every;
        }
        if xmin.is_finite() {
            panel.series.push(Series::line("ground", ground_line(lane.robot, xmin - 0.2, xmax + 0.2), PALETTE[2]));
        }
        panels.push(panel);
    }
    let fig = Figure { panels, columns: 1, panel_size: (1400, 330) };
    save(&fig, svg_path)
}

/// The robot's ground from `x0` to `x1` (world x), as a polyline: its ends and its bend.
fn ground_line(robot: &Biped, x0: f64, x1: f64) -> Vec<(f64, f64)> {
    let ground = robot.ground();
    let mut xs = vec![x0];
    if let biped5::Ground::OntoSlope { onset, .. } = ground {
        if (x0..x1).contains(onset) {
            xs.push(*onset);
        }
    }
    xs.push(x1);
    xs.into_iter().map(|x| (x, ground.height(x))).collect()
}

const LANE_HEIGHT: f64 = 1.9;
const SCALE: f64 = 160.0; // pixels per metre
const FPS: f64 = 30.0;

fn fmt_points(pts: &[(f64, f64)]) -> String {
    let mut s = String::new();
    for (i, (x, y)) in pts.iter().enumerate() {
        if i > 0 {
            s.push(' ');
        }
        let _ = write!(s, "{:.1},{:.1}", x * SCALE, -y * SCALE);
    }
    s
}

/// Writes the animation to `path` (atomically).
pub fn write_svg(path: &Path, title: &str, lanes: &[Lane<'_>], push: Option<PushMark>) -> crate::Result<()> {
    let t_end = lanes.iter().filter_map(|l| l.times.last().copied()).fold(0.0, f64::max).max(1.0 / FPS);
    let frames = (t_end * FPS).ceil() as usize + 1;
    // extent of the world over all lanes
    let (mut xmin, mut xmax) = (f64::INFINITY, f64::NEG_INFINITY);
    for l in lanes {
        for s in l.stance {
            xmin = xmin.min(s[0]);
            xmax = xmax.max(s[0]);
        }
    }
    if !xmin.is_finite() {
        (xmin, xmax) = (0.0, 1.0);
    }
    let (xmin, xmax) = (xmin - 0.8, xmax + 0.8);
    let width = (xmax - xmin) * SCALE;
    let height = LANE_HEIGHT * SCALE * lanes.len() as f64 + 70.0;
    let mut svg = String::new();
    let _ = writeln!(
        svg,
        r#"<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 {width:.0} {height:.0}" width="{width:.0}" height="{height:.0}" font-family="sans-serif">"#
    );
    let _ = writeln!(svg, r#"<rect width="100%" height="100%" fill="white"/>"#);
    let _ = writeln!(svg, r#"<text x="10" y="22" font-size="18">{}</text>"#, xml(title));
    // time bar
    let _ = writeln!(
        svg,
        r##"<rect x="10" y="34" width="{:.0}" height="8" fill="#eee"/><rect x="10" y="34" width="0" height="8" fill="#4c72b0"><animate attributeName="width" from="0" to="{:.0}" dur="{t_end:.3}s" repeatCount="indefinite"/></rect>"##,
        width - 20.0,
        width - 20.0
    );
    let _ = writeln!(
        svg,
        r#"<text x="{:.0}" y="60" font-size="13" text-anchor="end">{t_end:.1} s (real time, loops)</text>"#,
        width - 10.0
    );
    for (li, lane) in lanes.iter().enumerate() {
        let y0 = 70.0 + LANE_HEIGHT * SCALE * (li as f64 + 1.0) - 0.25 * SCALE;
        let _ = writeln!(svg, r#"<g transform="translate({:.1},{y0:.1})">"#, -xmin * SCALE);
        let _ = writeln!(
            svg,
            r#"<text x="{:.1}" y="{:.1}" font-size="15">{}</text>"#,
            (xmin + 0.1) * SCALE,
            -(LANE_HEIGHT - 0.35) * SCALE,
            xml(&lane.label)
        );
        if let Some(o) = &lane.outcome {
            let _ = writeln!(
                svg,
                r##"<text x="{:.1}" y="{:.1}" font-size="14" fill="#c44e52">{}</text>"##,
                (xmin + 0.1) * SCALE,
                -(LANE_HEIGHT - 0.6) * SCALE,
                xml(o)
            );
        }
        // the ground, in the world frame of the first stance ankle
        let g = ground_line(lane.robot, xmin, xmax);
        let _ =
            writeln!(svg, r##"<polyline points="{}" stroke="#555" stroke-width="2" fill="none"/>"##, fmt_points(&g));
        let (mut legs, mut swing, mut arrow_x) = (Vec::new(), Vec::new(), Vec::new());
        for f in 0..frames {
            let Some((a, b)) = pose(lane, f as f64 / FPS) else { continue };
            arrow_x.push(a[2]);
            legs.push(fmt_points(&a));
            swing.push(fmt_points(&b));
        }
        let anim = |vals: &[String]| {
            format!(
                r#"<animate attributeName="points" dur="{t_end:.3}s" repeatCount="indefinite" calcMode="discrete" values="{}"/>"#,
                vals.join(";")
            )
        };
        let first = |v: &[String]| v.first().cloned().unwrap_or_default();
        let _ = writeln!(
            svg,
            r##"<polyline points="{}" stroke="#4c72b0" stroke-width="5" stroke-linejoin="round" stroke-linecap="round" fill="none">{}</polyline>"##,
            first(&legs),
            anim(&legs)
        );
        let _ = writeln!(
            svg,
            r##"<polyline points="{}" stroke="#dd8452" stroke-width="5" stroke-linejoin="round" stroke-linecap="round" fill="none">{}</polyline>"##,
            first(&swing),
            anim(&swing)
        );
        if let Some(pm) = push {
            // an arrow into the hip, shown for 0.4 s from the push start
            let f = ((pm.start * FPS).round() as usize).min(arrow_x.len().saturating_sub(1));
            if let Some(&(hx, hy)) = arrow_x.get(f) {
                let dir = pm.impulse.signum();
                let tail = (hx - dir * 0.45, hy);
                let pts = fmt_points(&[tail, (hx - dir * 0.05, hy)]);
                let show = pm.start / t_end;
                let hide = ((pm.start + pm.duration.max(0.4)) / t_end).min(1.0);
                let _ = writeln!(
                    svg,
                    r##"<g opacity="0"><polyline points="{pts}" stroke="#c44e52" stroke-width="6" fill="none"/><text x="{:.1}" y="{:.1}" font-size="14" fill="#c44e52">push {:.0} N s</text><animate attributeName="opacity" dur="{t_end:.3}s" repeatCount="indefinite" calcMode="discrete" keyTimes="0;{show:.4};{hide:.4}" values="0;1;0"/></g>"##,
                    tail.0 * SCALE,
                    -(hy + 0.1) * SCALE,
                    pm.impulse.abs()
                );
            }
        }
        let _ = writeln!(svg, "</g>");
    }
    let _ = writeln!(svg, "</svg>");
    artifact::write_atomic(path, svg.as_bytes())
}

fn xml(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}

/// Writes the animation of `runs` (one lane per controller) to `path`, on `plant`'s ground.
pub fn animate_runs(
    plant: &Biped,
    runs: &[(Controller, BipedRun)],
    title: &str,
    push: Option<PushMark>,
    path: &Path,
) -> crate::Result<()> {
    let lanes: Vec<Lane<'_>> = runs
        .iter()
        .map(|(c, r)| Lane {
            label: c.name().to_string(),
            robot: plant,
            times: &r.times,
            states: &r.states,
            stance: &r.frames,
            outcome: r.outcome.reason().map(|why| format!("ended at {:.2} s: {why}", r.final_time)),
        })
        .collect();
    write_svg(path, title, &lanes, push)?;
    let stem = path.file_stem().map_or("animation".into(), |s| s.to_string_lossy().into_owned());
    write_filmstrip(&path.with_file_name(format!("{stem}-frames.svg")), title, &lanes, 0.25)
}
