//! Figures: a small description of panels and series, rendered by plotters
//! to SVG and PNG (same content), written atomically.

use std::path::Path;

use crate::IoContext;
use plotters::coord::Shift;
use plotters::prelude::*;

/// Colours used in order.
pub const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
];

/// How a series is drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Style {
    /// A line.
    Line,
    /// A thin line (no legend entry if the label is empty).
    Thin,
    /// Markers.
    Points,
}

/// One series of a panel.
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend label (empty: none).
    pub label: String,
    /// Points.
    pub points: Vec<(f64, f64)>,
    /// Colour.
    pub color: RGBColor,
    /// Style.
    pub style: Style,
}

impl Series {
    /// A labelled line.
    pub fn line(label: impl Into<String>, points: Vec<(f64, f64)>, color: RGBColor) -> Self {
        Self { label: label.into(), points, color, style: Style::Line }
    }
}

/// One panel.
#[derive(Debug, Clone, Default)]
pub struct Panel {
    /// Title.
    pub title: String,
    /// X axis label with unit.
    pub xlabel: String,
    /// Y axis label with unit.
    pub ylabel: String,
    /// Series.
    pub series: Vec<Series>,
    /// Vertical marker lines (x, label).
    pub vlines: Vec<(f64, String)>,
    /// Keep the aspect ratio 1 (for stick diagrams).
    pub equal_aspect: bool,
    /// Logarithmic y axis.
    pub log_y: bool,
}

/// A figure: panels on a grid.
#[derive(Debug, Clone)]
pub struct Figure {
    /// Panels, row by row.
    pub panels: Vec<Panel>,
    /// Columns of the grid.
    pub columns: usize,
    /// Size of one panel \[px\].
    pub panel_size: (u32, u32),
}

fn bounds(p: &Panel) -> ((f64, f64), (f64, f64)) {
    let mut x = (f64::INFINITY, f64::NEG_INFINITY);
    let mut y = (f64::INFINITY, f64::NEG_INFINITY);
    for s in &p.series {
        for &(a, b) in &s.points {
            if a.is_finite() && b.is_finite() && (!p.log_y || b > 0.0) {
                x = (x.0.min(a), x.1.max(a));
                y = (y.0.min(b), y.1.max(b));
            }
        }
    }
    for (v, _) in &p.vlines {
        x = (x.0.min(*v), x.1.max(*v));
    }
    if !x.0.is_finite() {
        x = (0.0, 1.0);
    }
    if !y.0.is_finite() {
        y = (0.0, 1.0);
    }
    let pad = |(a, b): (f64, f64), log: bool| {
        if log {
            return (a / 2.0, b * 2.0);
        }
        let d = if b > a { 0.05 * (b - a) } else { 0.5 * a.abs().max(1.0) };
        (a - d, b + d)
    };
    (pad(x, false), pad(y, p.log_y))
}

fn draw_panel<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, p: &Panel) -> crate::Result<()>
where
    DB::ErrorType: 'static,
{
    let ((mut x0, mut x1), (mut y0, mut y1)) = bounds(p);
    if p.equal_aspect {
        let (w, h) = area.dim_in_pixel();
        let (w, h) = (w.saturating_sub(70) as f64, h.saturating_sub(60) as f64);
        let sx = (x1 - x0) / w;
        let sy = (y1 - y0) / h;
        if sx > sy {
            let c = 0.5 * (y0 + y1);
            y0 = c - 0.5 * sx * h;
            y1 = c + 0.5 * sx * h;
        } else {
            let c = 0.5 * (x0 + x1);
            x0 = c - 0.5 * sy * w;
            x1 = c + 0.5 * sy * w;
        }
    }
    let mut b = ChartBuilder::on(area);
    b.caption(&p.title, ("sans-serif", 18)).margin(10).x_label_area_size(40).y_label_area_size(60);
    macro_rules! body {
        ($chart:ident) => {{
            $chart
                .configure_mesh()
                .x_desc(p.xlabel.as_str())
                .y_desc(p.ylabel.as_str())
                .label_style(("sans-serif", 13))
                .axis_desc_style(("sans-serif", 14))
                .draw()
                .map_err(|e| crate::Error::Figure(format!("drawing the mesh: {e}")))?;
            let mut any_label = false;
            for s in &p.series {
                // a non-finite point breaks a line (e.g. across an impact)
                let mut runs: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
                for &(a, b) in &s.points {
                    if a.is_finite() && b.is_finite() && (!p.log_y || b > 0.0) {
                        if let Some(last) = runs.last_mut() {
                            last.push((a, b));
                        }
                    } else if runs.last().is_some_and(|r| !r.is_empty()) {
                        runs.push(Vec::new());
                    }
                }
                let color = s.color;
                let width = if s.style == Style::Line { 2 } else { 1 };
                let ann = match s.style {
                    Style::Line | Style::Thin => $chart.draw_series(
                        runs.into_iter()
                            .filter(|r| !r.is_empty())
                            .map(|r| PathElement::new(r, color.stroke_width(width))),
                    ),
                    Style::Points => {
                        $chart.draw_series(runs.into_iter().flatten().map(|q| Circle::new(q, 2, color.filled())))
                    }
                }
                .map_err(|e| crate::Error::Figure(format!("drawing a series: {e}")))?;
                if !s.label.is_empty() {
                    any_label = true;
                    ann.label(s.label.clone())
                        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2)));
                }
            }
            for (v, label) in &p.vlines {
                let (ya, yb) = (y0, y1);
                let ann = $chart
                    .draw_series(LineSeries::new(vec![(*v, ya), (*v, yb)], RED.mix(0.6).stroke_width(1)))
                    .map_err(|e| crate::Error::Figure(format!("drawing a marker: {e}")))?;
                if !label.is_empty() {
                    any_label = true;
                    ann.label(label.clone()).legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], RED.mix(0.6)));
                }
            }
            if any_label {
                $chart
                    .configure_series_labels()
                    .background_style(WHITE.mix(0.85))
                    .border_style(BLACK)
                    .label_font(("sans-serif", 13))
                    .draw()
                    .map_err(|e| crate::Error::Figure(format!("drawing the legend: {e}")))?;
            }
        }};
    }
    if p.log_y {
        let mut chart = b
            .build_cartesian_2d(x0..x1, (y0..y1).log_scale())
            .map_err(|e| crate::Error::Figure(format!("chart: {e}")))?;
        body!(chart);
    } else {
        let mut chart =
            b.build_cartesian_2d(x0..x1, y0..y1).map_err(|e| crate::Error::Figure(format!("chart: {e}")))?;
        body!(chart);
    }
    Ok(())
}

fn draw<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, fig: &Figure) -> crate::Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(|e| crate::Error::Figure(e.to_string()))?;
    let cols = fig.columns.max(1);
    let rows = fig.panels.len().div_ceil(cols);
    let areas = root.split_evenly((rows, cols));
    for (a, p) in areas.iter().zip(&fig.panels) {
        draw_panel(a, p)?;
    }
    root.present().map_err(|e| crate::Error::Figure(e.to_string()))?;
    Ok(())
}

fn register_font() {
    use std::sync::Once;
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // the embedded DejaVu Sans (assets/, Bitstream Vera licence) renders PNG text
        let _ =
            plotters::style::register_font("sans-serif", FontStyle::Normal, include_bytes!("../assets/DejaVuSans.ttf"));
    });
}

/// Renders `fig` to `<stem>.svg` and `<stem>.png` beside it (atomically).
pub fn save(fig: &Figure, svg_path: &Path) -> crate::Result<()> {
    register_font();
    let cols = fig.columns.max(1) as u32;
    let rows = fig.panels.len().div_ceil(cols as usize) as u32;
    let size = (fig.panel_size.0 * cols, fig.panel_size.1 * rows);
    let dir = svg_path.parent().unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).io_context(|| format!("creating {}", dir.display()))?;
    let stem = svg_path
        .file_stem()
        .ok_or_else(|| crate::Error::Figure(format!("{} has no file stem", svg_path.display())))?
        .to_string_lossy()
        .to_string();
    let tmp_svg = dir.join(format!(".{stem}.tmp.svg"));
    draw(SVGBackend::new(&tmp_svg, size).into_drawing_area(), fig)
        .map_err(|e| crate::Error::Figure(format!("rendering {}: {e}", svg_path.display())))?;
    std::fs::rename(&tmp_svg, svg_path).io_context(|| format!("renaming {}", tmp_svg.display()))?;
    let png = dir.join(format!("{stem}.png"));
    let tmp_png = dir.join(format!(".{stem}.tmp.png"));
    draw(BitMapBackend::new(&tmp_png, size).into_drawing_area(), fig)
        .map_err(|e| crate::Error::Figure(format!("rendering {}: {e}", png.display())))?;
    std::fs::rename(&tmp_png, &png).io_context(|| format!("renaming {}", tmp_png.display()))?;
    Ok(())
}
