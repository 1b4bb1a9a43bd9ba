//! `zenarm scenario run ... --plots DIR`: PNG figures of a run, drawn with plotters'
//! bitmap backend and a font compiled into the binary (DejaVu Sans, from the `dejavu`
//! crate), so they render with no system fonts and no GUI.
//!
//! The figures (fixed sizes, [`SIZES`]):
//! - `flange_top.png`, `flange_side.png`: the flange path against the target, in the x-y
//!   and x-z planes, the obstacles drawn at a few instants with their centres' paths;
//! - `clearance.png`: the minimum distance, whole arm to any obstacle, over time, with
//!   the safety distance;
//! - `joints.png`: every joint's position and velocity over time with their limits;
//! - `optimizer.png` (strategies with an offline plan): cost and constraint violation per
//!   SQP iteration.

use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use zenarm_config::scenario::{PrimitiveSpec, Scenario, ShapeSpec};
use zenarm_model::Robot;

use crate::scenario::RunRecord;

/// Pixel size of each figure, by file name.
pub const SIZES: [(&str, (u32, u32)); 5] = [
    ("flange_top.png", (900, 800)),
    ("flange_side.png", (900, 800)),
    ("clearance.png", (1000, 500)),
    ("joints.png", (1200, 1600)),
    ("optimizer.png", (1000, 800)),
];

fn size(name: &str) -> (u32, u32) {
    SIZES
        .iter()
        .find(|(n, _)| *n == name)
        .map_or((800, 600), |(_, s)| *s)
}

const FONT: &str = "sans-serif";
const FLANGE: RGBColor = RGBColor(31, 119, 180);
const TARGET: RGBColor = RGBColor(127, 127, 127);
const OBSTACLE: RGBColor = RGBColor(214, 39, 40);
const LIMIT: RGBColor = RGBColor(214, 39, 40);
const SAFETY: RGBColor = RGBColor(255, 127, 14);

fn register_fonts() {
    static FONTS: Once = Once::new();
    FONTS.call_once(|| {
        // The embedded font is known good; a failure would show as missing text only.
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular());
        let _ = plotters::style::register_font(FONT, FontStyle::Bold, dejavu::sans::bold());
    });
}

fn err(e: impl std::fmt::Display) -> anyhow::Error {
    anyhow::anyhow!("cannot draw the plot: {e}")
}

/// Writes every figure of `run` into `dir` (created if missing); returns their paths.
pub fn write_all(
    dir: &Path,
    scenario: &Scenario,
    strategy: &str,
    robot: &Robot,
    run: &RunRecord,
) -> anyhow::Result<Vec<PathBuf>> {
    anyhow::ensure!(
        !run.states.is_empty(),
        "the run recorded no joint state to plot"
    );
    register_fonts();
    std::fs::create_dir_all(dir)
        .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", dir.display()))?;
    let title = format!("{} ({strategy})", scenario.name);
    let mut written = Vec::new();
    for (name, axes) in [("flange_top.png", (0, 1)), ("flange_side.png", (0, 2))] {
        let path = dir.join(name);
        flange(&path, &title, scenario, run, axes)?;
        written.push(path);
    }
    let path = dir.join("clearance.png");
    clearance(&path, &title, scenario, run)?;
    written.push(path);
    let path = dir.join("joints.png");
    joints(&path, &title, robot, run)?;
    written.push(path);
    if let Some(plan) = run.plan.as_ref().filter(|p| !p.history.is_empty()) {
        let path = dir.join("optimizer.png");
        optimizer(&path, &title, plan)?;
        written.push(path);
    }
    Ok(written)
}

/// Range of `values` with a margin, never empty.
fn range(values: impl Iterator<Item = f64>, margin: f64) -> std::ops::Range<f64> {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if !lo.is_finite() {
        return -1.0..1.0;
    }
    let pad = ((hi - lo) * margin).max(1e-3);
    (lo - pad)..(hi + pad)
}

/// Bounding radius of each part of a scenario shape, with its offset.
fn parts(shape: &ShapeSpec) -> Vec<([f64; 3], f64)> {
    let radius = |p: &PrimitiveSpec| match *p {
        PrimitiveSpec::Sphere { radius_m } => radius_m,
        PrimitiveSpec::Box { size_m } => {
            (size_m[0].powi(2) + size_m[1].powi(2) + size_m[2].powi(2)).sqrt() / 2.0
        }
        PrimitiveSpec::Capsule { radius_m, length_m } => radius_m + length_m / 2.0,
        PrimitiveSpec::Cylinder { radius_m, length_m } => radius_m.hypot(length_m / 2.0),
    };
    match shape {
        ShapeSpec::Primitive(p) => vec![([0.0; 3], radius(p))],
        ShapeSpec::Compound(c) => c
            .parts
            .iter()
            .map(|p| (p.offset, radius(&p.shape)))
            .collect(),
    }
}

fn circle(centre: (f64, f64), r: f64) -> Vec<(f64, f64)> {
    (0..=64)
        .map(|i| {
            let a = f64::from(i) / 64.0 * std::f64::consts::TAU;
            (centre.0 + r * a.cos(), centre.1 + r * a.sin())
        })
        .collect()
}

fn flange(
    path: &Path,
    title: &str,
    scenario: &Scenario,
    run: &RunRecord,
    (a, b): (usize, usize),
) -> anyhow::Result<()> {
    let axis = ["x (m)", "y (m)", "z (m)"];
    let flange: Vec<(f64, f64)> = run
        .states
        .iter()
        .map(|s| (s.flange.position[a], s.flange.position[b]))
        .collect();
    let target: Vec<(f64, f64)> = run
        .states
        .iter()
        .map(|s| {
            let p = scenario.task.target(s.sim_time_s);
            (p[a], p[b])
        })
        .collect();
    let t_end = run.states.last().map_or(0.0, |s| s.sim_time_s);
    // Obstacles at five instants (fading with time), and their centres' paths.
    let instants: Vec<f64> = (0..5).map(|i| t_end * f64::from(i) / 4.0).collect();
    let mut outlines: Vec<(Vec<(f64, f64)>, f64)> = Vec::new();
    let mut centre_paths: Vec<Vec<(f64, f64)>> = Vec::new();
    for o in &scenario.obstacles {
        for (k, &t) in instants.iter().enumerate() {
            let c = o.motion.position(t);
            for (offset, r) in parts(&o.shape) {
                let centre = (c[a] + offset[a], c[b] + offset[b]);
                outlines.push((circle(centre, r), 1.0 - 0.18 * k as f64));
            }
        }
        centre_paths.push(
            run.states
                .iter()
                .map(|s| {
                    let c = o.motion.position(s.sim_time_s);
                    (c[a], c[b])
                })
                .collect(),
        );
    }
    let all = || {
        flange
            .iter()
            .chain(&target)
            .copied()
            .chain(outlines.iter().flat_map(|(o, _)| o.iter().copied()))
    };
    // Equal scales on both axes: one square span around everything.
    let xr = range(all().map(|p| p.0), 0.05);
    let yr = range(all().map(|p| p.1), 0.05);
    let span = (xr.end - xr.start).max(yr.end - yr.start);
    let (xc, yc) = ((xr.start + xr.end) / 2.0, (yr.start + yr.end) / 2.0);
    let root = BitMapBackend::new(path, size(file_name(path))).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let view = if b == 1 { "top view" } else { "side view" };
    let mut chart = ChartBuilder::on(&root)
        .caption(format!("flange path, {view}: {title}"), (FONT, 20))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(
            (xc - span / 2.0)..(xc + span / 2.0),
            (yc - span / 2.0)..(yc + span / 2.0),
        )
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc(axis[a])
        .y_desc(axis[b])
        .label_style((FONT, 14))
        .draw()
        .map_err(err)?;
    for (outline, alpha) in &outlines {
        chart
            .draw_series(std::iter::once(PathElement::new(
                outline.clone(),
                OBSTACLE.mix(*alpha).stroke_width(2),
            )))
            .map_err(err)?;
    }
    for (i, centres) in centre_paths.into_iter().enumerate() {
        let series = chart
            .draw_series(LineSeries::new(centres, OBSTACLE.mix(0.5)))
            .map_err(err)?;
        if i == 0 {
            series
                .label("obstacles (t = 0 .. end, fading) and their centres")
                .legend(legend_line(OBSTACLE.into()));
        }
    }
    chart
        .draw_series(LineSeries::new(target, TARGET.stroke_width(2)))
        .map_err(err)?
        .label("target")
        .legend(legend_line(TARGET.stroke_width(2)));
    chart
        .draw_series(LineSeries::new(flange, FLANGE.stroke_width(2)))
        .map_err(err)?
        .label("flange")
        .legend(legend_line(FLANGE.stroke_width(2)));
    draw_legend(&mut chart, 14, SeriesLabelPosition::UpperRight)?;
    root.present().map_err(err)
}

/// Draws the chart's legend: the series labels in a framed box at `position`.
fn draw_legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    font_size: u32,
    position: SeriesLabelPosition,
) -> anyhow::Result<()> {
    chart
        .configure_series_labels()
        .label_font((FONT, font_size))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(position)
        .draw()
        .map_err(err)
}

/// A legend entry's sample: a short line in `style`.
fn legend_line(style: ShapeStyle) -> impl Fn((i32, i32)) -> PathElement<(i32, i32)> {
    move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style)
}

fn file_name(path: &Path) -> &str {
    path.file_name().and_then(|n| n.to_str()).unwrap_or("")
}

fn clearance(path: &Path, title: &str, scenario: &Scenario, run: &RunRecord) -> anyhow::Result<()> {
    let series: Vec<(f64, f64)> = run
        .distances
        .iter()
        .filter_map(|d| Some((d.sim_time_s, d.min_distance()?)))
        .collect();
    let root = BitMapBackend::new(path, size(file_name(path))).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let t_end = run.states.last().map_or(1.0, |s| s.sim_time_s).max(1e-3);
    let yr = range(
        series
            .iter()
            .map(|p| p.1)
            .chain([0.0, scenario.safety_distance_m]),
        0.08,
    );
    let mut chart = ChartBuilder::on(&root)
        .caption(format!("minimum clearance, whole arm: {title}"), (FONT, 20))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..t_end, yr)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("time (s)")
        .y_desc("distance (m)")
        .label_style((FONT, 14))
        .draw()
        .map_err(err)?;
    chart
        .draw_series(LineSeries::new(
            [
                (0.0, scenario.safety_distance_m),
                (t_end, scenario.safety_distance_m),
            ],
            SAFETY.stroke_width(2),
        ))
        .map_err(err)?
        .label(format!(
            "safety distance {:.3} m",
            scenario.safety_distance_m
        ))
        .legend(legend_line(SAFETY.stroke_width(2)));
    chart
        .draw_series(LineSeries::new([(0.0, 0.0), (t_end, 0.0)], BLACK.mix(0.4)))
        .map_err(err)?;
    if series.is_empty() {
        root.draw(&Text::new(
            "no obstacle in this scenario",
            (100, 100),
            (FONT, 18).into_font(),
        ))
        .map_err(err)?;
    } else {
        chart
            .draw_series(LineSeries::new(series, FLANGE.stroke_width(2)))
            .map_err(err)?
            .label("minimum distance, robot capsules to obstacles")
            .legend(legend_line(FLANGE.stroke_width(2)));
    }
    draw_legend(&mut chart, 14, SeriesLabelPosition::MiddleRight)?;
    root.present().map_err(err)
}

fn joints(path: &Path, title: &str, robot: &Robot, run: &RunRecord) -> anyhow::Result<()> {
    let limits = robot.limits();
    let dof = run.states[0].q.len();
    let t_end = run.states.last().map_or(1.0, |s| s.sim_time_s).max(1e-3);
    let root = BitMapBackend::new(path, size(file_name(path))).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let (header, body) = root.split_vertically(40);
    header
        .draw(&Text::new(
            format!("joint positions (left) and velocities (right) with limits: {title}"),
            (15, 10),
            (FONT, 20).into_font(),
        ))
        .map_err(err)?;
    let cells = body.split_evenly((dof.max(1), 2));
    for j in 0..dof {
        let limit = limits.get(j);
        let q: Vec<(f64, f64)> = run.states.iter().map(|s| (s.sim_time_s, s.q[j])).collect();
        let qd: Vec<(f64, f64)> = run.states.iter().map(|s| (s.sim_time_s, s.qd[j])).collect();
        let name = format!("joint {}", j + 1);
        panel(
            &cells[2 * j],
            &format!("{name} (rad)"),
            t_end,
            &q,
            limit.map(|l| (l.lower, l.upper)),
            j + 1 == dof,
        )?;
        panel(
            &cells[2 * j + 1],
            &format!("{name} (rad/s)"),
            t_end,
            &qd,
            limit.map(|l| (-l.velocity, l.velocity)),
            j + 1 == dof,
        )?;
    }
    root.present().map_err(err)
}

fn panel(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    label: &str,
    t_end: f64,
    series: &[(f64, f64)],
    limits: Option<(f64, f64)>,
    time_axis: bool,
) -> anyhow::Result<()> {
    let yr = range(
        series
            .iter()
            .map(|p| p.1)
            .chain(limits.into_iter().flat_map(|(a, b)| [a, b])),
        0.08,
    );
    let mut chart = ChartBuilder::on(area)
        .margin(6)
        .x_label_area_size(if time_axis { 30 } else { 18 })
        .y_label_area_size(55)
        .build_cartesian_2d(0.0..t_end, yr)
        .map_err(err)?;
    chart
        .configure_mesh()
        .y_desc(label)
        .x_desc(if time_axis { "time (s)" } else { "" })
        .x_labels(6)
        .y_labels(4)
        .label_style((FONT, 11))
        .draw()
        .map_err(err)?;
    if let Some((lo, hi)) = limits {
        for v in [lo, hi] {
            chart
                .draw_series(LineSeries::new(
                    [(0.0, v), (t_end, v)],
                    LIMIT.stroke_width(1),
                ))
                .map_err(err)?;
        }
    }
    chart
        .draw_series(LineSeries::new(
            series.iter().copied(),
            FLANGE.stroke_width(2),
        ))
        .map_err(err)?;
    Ok(())
}

fn optimizer(path: &Path, title: &str, plan: &zenarm_messages::SolverStats) -> anyhow::Result<()> {
    let root = BitMapBackend::new(path, size(file_name(path))).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let (top, bottom) = root.split_vertically(400);
    let n = plan.history.len() as f64;
    let log = |v: f64| v.max(1e-12).log10();
    let series = |f: fn(&zenarm_messages::IterationRecord) -> f64| -> Vec<(f64, f64)> {
        plan.history
            .iter()
            .enumerate()
            .map(|(i, r)| ((i + 1) as f64, log(f(r))))
            .collect()
    };
    let cost = series(|r| r.cost);
    let tracking = series(|r| r.tracking_cost);
    let smoothness = series(|r| r.smoothness_cost);
    let violation = series(|r| r.max_violation);
    let step = series(|r| r.step_norm);
    for (area, caption, ydesc, lines) in [
        (
            &top,
            format!(
                "SQP cost per iteration ({:?}, {} iterations): {title}",
                plan.status,
                plan.history.len()
            ),
            "log10 cost",
            vec![
                ("total", &cost, FLANGE),
                ("tracking", &tracking, TARGET),
                ("smoothness", &smoothness, SAFETY),
            ],
        ),
        (
            &bottom,
            "constraint violation and step per iteration".to_owned(),
            "log10 (m or rad)",
            vec![
                ("max violation", &violation, OBSTACLE),
                ("step norm", &step, FLANGE),
            ],
        ),
    ] {
        let yr = range(
            lines.iter().flat_map(|(_, s, _)| s.iter().map(|p| p.1)),
            0.08,
        );
        let mut chart = ChartBuilder::on(area)
            .caption(caption, (FONT, 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0.5..(n + 0.5), yr)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("iteration")
            .y_desc(ydesc)
            .label_style((FONT, 13))
            .draw()
            .map_err(err)?;
        for (name, s, color) in lines {
            chart
                .draw_series(LineSeries::new(s.iter().copied(), color.stroke_width(2)))
                .map_err(err)?
                .label(name)
                .legend(legend_line(color.stroke_width(2)));
        }
        draw_legend(&mut chart, 13, SeriesLabelPosition::MiddleRight)?;
    }
    root.present().map_err(err)
}

/// One configuration of the fleet bench (`services/cli/benches/fleet.rs`).
#[derive(Debug, Clone, PartialEq)]
pub struct FleetPoint {
    /// Robots in the process.
    pub robots: usize,
    /// Realtime (else lockstep).
    pub realtime: bool,
    /// CPU of the whole process per robot, % of one core.
    pub cpu_per_robot_percent: f64,
    /// Tick period at a subscriber one hop away, p99, ms (realtime).
    pub period_p99_ms: f64,
    /// Tick period at that subscriber, max, ms (realtime).
    pub period_max_ms: f64,
    /// Ticks per second over all robots (lockstep: the throughput).
    pub ticks_per_s_total: f64,
}

/// A panel of the fleet curve: robots across (log scale), `y_desc` from 0 to `top` up.
type RobotsChart<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<LogCoord<f64>, RangedCoordf64>>;

/// Builds one panel of the fleet curve on `area`, its mesh drawn.
fn robots_panel<'a, 'b>(
    area: &'a DrawingArea<BitMapBackend<'b>, Shift>,
    caption: &str,
    y_label_area: u32,
    max_robots: f64,
    top: f64,
    y_desc: &str,
) -> anyhow::Result<RobotsChart<'a, 'b>> {
    let mut chart = ChartBuilder::on(area)
        .caption(caption, (FONT, 18))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(y_label_area)
        .build_cartesian_2d((1.0..max_robots * 1.2).log_scale(), 0.0..top)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("robots in one process")
        .x_labels(6)
        .x_label_formatter(&|x| format!("{x:.0}"))
        .light_line_style(WHITE)
        .y_desc(y_desc)
        .label_style((FONT, 13))
        .draw()
        .map_err(err)?;
    Ok(chart)
}

/// A line through `values` in `color`, labelled in the legend when `label` is given,
/// with a dot on each value.
fn line_with_dots(
    chart: &mut RobotsChart<'_, '_>,
    values: Vec<(f64, f64)>,
    color: RGBColor,
    label: Option<&str>,
) -> anyhow::Result<()> {
    let line = chart
        .draw_series(LineSeries::new(values.clone(), color.stroke_width(2)))
        .map_err(err)?;
    if let Some(label) = label {
        line.label(label).legend(legend_line(color.stroke_width(2)));
    }
    chart
        .draw_series(
            values
                .into_iter()
                .map(|v| Circle::new(v, 4, color.filled())),
        )
        .map_err(err)?;
    Ok(())
}

/// Draws the fleet curve into `path` (a PNG): realtime tick period (p99, max) and CPU
/// per robot, and lockstep ticks per second in all, against the number of robots;
/// `setting` (e.g. the sim's spin) is written above the panels.
pub fn fleet_curve(path: &Path, setting: &str, points: &[FleetPoint]) -> anyhow::Result<()> {
    register_fonts();
    let root = BitMapBackend::new(path, (1500, 510)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let root = root
        .titled(
            &format!(
                "robots in one zenarm up (sim + qp controller each, one shared session): {setting}"
            ),
            (FONT, 20),
        )
        .map_err(err)?;
    let panels = root.split_evenly((1, 3));
    let max_robots = points.iter().map(|p| p.robots).max().unwrap_or(1).max(2) as f64;
    let realtime: Vec<&FleetPoint> = points.iter().filter(|p| p.realtime).collect();
    let lockstep: Vec<&FleetPoint> = points.iter().filter(|p| !p.realtime).collect();
    let series = |points: &[&FleetPoint], value: fn(&FleetPoint) -> f64| -> Vec<(f64, f64)> {
        points.iter().map(|p| (p.robots as f64, value(p))).collect()
    };
    // The largest finite value of `value` (and `floor`), for a panel's top.
    let largest = |points: &[&FleetPoint], value: fn(&FleetPoint) -> f64, floor: f64| {
        points
            .iter()
            .map(|p| value(p))
            .chain([floor])
            .filter(|v| v.is_finite())
            .fold(0.0, f64::max)
    };

    // The realtime tick period.
    let top = largest(&realtime, |p| p.period_max_ms, 10.0) * 1.1;
    let mut chart = robots_panel(
        &panels[0],
        "realtime tick period at a subscriber",
        55,
        max_robots,
        top,
        "period (ms)",
    )?;
    let max = series(&realtime, |p| p.period_max_ms);
    line_with_dots(&mut chart, max, OBSTACLE, Some("max"))?;
    let p99 = series(&realtime, |p| p.period_p99_ms);
    line_with_dots(&mut chart, p99, FLANGE, Some("p99"))?;
    for (level, color, label) in [
        (1e3 / 240.0, TARGET, "1/240 s"),
        (5.0, SAFETY, "5 ms (the issue's p99 bound)"),
    ] {
        chart
            .draw_series(LineSeries::new(
                [(1.0, level), (max_robots * 1.2, level)],
                color.stroke_width(1),
            ))
            .map_err(err)?
            .label(label)
            .legend(legend_line(color.stroke_width(1)));
    }
    chart
        .configure_series_labels()
        .border_style(BLACK.mix(0.3))
        .background_style(WHITE.mix(0.8))
        .label_font((FONT, 13))
        .draw()
        .map_err(err)?;

    // CPU per robot (realtime) and the lockstep throughput: a line each.
    let cpu: fn(&FleetPoint) -> f64 = |p| p.cpu_per_robot_percent;
    let throughput: fn(&FleetPoint) -> f64 = |p| p.ticks_per_s_total;
    for (panel, caption, y_label_area, points, value, floor, y_desc) in [
        (
            &panels[1],
            "realtime CPU per robot (sim + qp)",
            55,
            &realtime,
            cpu,
            1.0,
            "% of one core",
        ),
        (
            &panels[2],
            "lockstep ticks per second, all robots",
            65,
            &lockstep,
            throughput,
            100.0,
            "ticks / s",
        ),
    ] {
        let top = largest(points, value, floor) * 1.2;
        let mut chart = robots_panel(panel, caption, y_label_area, max_robots, top, y_desc)?;
        line_with_dots(&mut chart, series(points, value), FLANGE, None)?;
    }
    root.present().map_err(err)?;
    Ok(())
}
