//! SVG figures drawn like the paper's: errors against K on a log axis,
//! every run as a marker, the spread (one sd either side of the mean) as a
//! band.

use plotters::prelude::*;

use super::paper;
use super::run::Prepared;
use super::summary::Summary;

const COLOURS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

/// The task-structured HMM: one colour of its own.
const TASK_HMM: RGBColor = RGBColor(227, 119, 194);

/// How a line is drawn.
#[derive(Clone, Copy, PartialEq)]
enum Style {
    /// Solid, with a marker at each point.
    Solid,
    /// Dashed (reference levels).
    Dashed,
    /// Dotted, with hollow markers: the paper's published curve.
    Paper,
}

/// The paper's curves: dark grey.
const PAPER: RGBColor = RGBColor(60, 60, 60);

struct Line {
    label: String,
    /// `(x, mean, sd)`.
    points: Vec<(f64, f64, f64)>,
    /// `(x, value)` of every run.
    runs: Vec<(f64, f64)>,
    colour: RGBColor,
    style: Style,
    /// Drawn thicker (a K-independent predictor across the whole axis).
    wide: bool,
}

fn err(e: impl std::fmt::Display) -> anyhow::Error {
    anyhow::anyhow!("{e}")
}

/// The horizontal axis of a figure.
#[derive(Clone, Copy)]
enum Axis {
    /// The number of hidden states, on a log scale up to this K.
    States(f64),
    /// The test trajectories' deviation rate, up to this one.
    Rate(f64),
}

fn draw(title: &str, lines: &[Line], axis: Axis, unit: &str) -> anyhow::Result<String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (860, 540)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let top = lines
            .iter()
            .flat_map(|l| l.points.iter().map(|p| p.1 + p.2).chain(l.runs.iter().map(|r| r.1)))
            .fold(1.0f64, f64::max);
        let mut builder = ChartBuilder::on(&root);
        builder.caption(title, ("sans-serif", 20)).margin(12).x_label_area_size(45).y_label_area_size(55);
        let y_desc = format!("{unit} (mean over runs; band: 1 sd; dots: runs)");
        match axis {
            Axis::States(k_max) => {
                let mut chart =
                    builder.build_cartesian_2d((0.8f64..k_max * 1.7).log_scale(), 0f64..top * 1.6).map_err(err)?;
                chart
                    .configure_mesh()
                    .x_desc("number of hidden states K (log scale)")
                    .y_desc(y_desc)
                    .x_label_formatter(&|x| format!("{}", x.round()))
                    .draw()
                    .map_err(err)?;
                plot_lines(&mut chart, lines)?;
            }
            Axis::Rate(r_max) => {
                let mut chart =
                    builder.build_cartesian_2d(-0.01f64..r_max * 1.08 + 0.01, 0f64..top * 1.4).map_err(err)?;
                chart
                    .configure_mesh()
                    .x_desc("deviations per step of the test trajectories (total rate)")
                    .y_desc(y_desc)
                    .draw()
                    .map_err(err)?;
                plot_lines(&mut chart, lines)?;
            }
        }
        root.present().map_err(err)?;
    }
    Ok(svg)
}

/// The bands, runs, lines and legend of `lines` on `chart`.
fn plot_lines<'a, X>(
    chart: &mut ChartContext<'a, SVGBackend<'a>, Cartesian2d<X, plotters::coord::types::RangedCoordf64>>,
    lines: &[Line],
) -> anyhow::Result<()>
where
    X: Ranged<ValueType = f64> + plotters::coord::ranged1d::ValueFormatter<f64>,
{
    {
        // Bands first, so that lines and markers are drawn over them.
        for l in lines {
            if l.points.len() > 1 && l.points.iter().any(|p| p.2 > 0.0) {
                let upper = l.points.iter().map(|&(x, m, s)| (x, m + s));
                let lower = l.points.iter().rev().map(|&(x, m, s)| (x, (m - s).max(0.0)));
                chart
                    .draw_series(std::iter::once(Polygon::new(
                        upper.chain(lower).collect::<Vec<_>>(),
                        l.colour.mix(0.12),
                    )))
                    .map_err(err)?;
            }
        }
        for l in lines {
            chart.draw_series(l.runs.iter().map(|&p| Circle::new(p, 2, l.colour.mix(0.45).filled()))).map_err(err)?;
        }
        for l in lines {
            let width = if l.wide { 3 } else { 2 };
            let style = ShapeStyle::from(&l.colour).stroke_width(width);
            let line = l.points.iter().map(|p| (p.0, p.1));
            let series = match l.style {
                Style::Dashed => chart.draw_series(DashedLineSeries::new(line, 6, 4, style)),
                Style::Paper => chart.draw_series(DashedLineSeries::new(line, 2, 3, style)),
                Style::Solid => chart.draw_series(LineSeries::new(line, style)),
            };
            let (colour, pattern) = (l.colour, l.style);
            series.map_err(err)?.label(l.label.clone()).legend(move |(x, y)| {
                let s = colour.stroke_width(width);
                // A dashed or dotted line gets a legend entry like it.
                let segments: Vec<(i32, i32)> = match pattern {
                    Style::Dashed => vec![(0, 6), (10, 16), (20, 24)],
                    Style::Paper => vec![(0, 2), (11, 13), (22, 24)],
                    Style::Solid => vec![(0, 24)],
                };
                EmptyElement::at((x, y))
                    + PathElement::new(vec![(segments[0].0, 0), (segments[0].1, 0)], s)
                    + PathElement::new(segments.get(1).map_or_else(Vec::new, |&(a, b)| vec![(a, 0), (b, 0)]), s)
                    + PathElement::new(segments.get(2).map_or_else(Vec::new, |&(a, b)| vec![(a, 0), (b, 0)]), s)
            });
            if l.style == Style::Solid && !l.wide {
                chart
                    .draw_series(l.points.iter().map(|p| Circle::new((p.0, p.1), 3, l.colour.filled())))
                    .map_err(err)?;
            }
            if l.style == Style::Paper {
                chart
                    .draw_series(l.points.iter().map(|p| Circle::new((p.0, p.1), 4, l.colour.stroke_width(1))))
                    .map_err(err)?;
            }
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(err)?;
    }
    Ok(())
}

/// `(x, mean, sd)` of each point of a line, and `(x, value)` of each run.
type Points = (Vec<(f64, f64, f64)>, Vec<(f64, f64)>);

/// Mean, sd and runs against K of one HMM predictor.
fn hmm_line(s: &[Summary], task: &str, predictor: &str, demos: usize) -> Points {
    let mut rows: Vec<&Summary> = s
        .iter()
        .filter(|x| x.test_task == task && x.predictor == predictor && x.demos == Some(demos) && x.states.is_some())
        .collect();
    rows.sort_by_key(|x| x.states);
    let points = rows.iter().map(|x| (x.states.unwrap_or(1) as f64, x.mean, x.sd)).collect();
    let runs = rows
        .iter()
        .flat_map(|x| {
            let k = x.states.unwrap_or(1) as f64;
            let n = x.values.len();
            // Spread the runs a little along the (log) axis so that they do
            // not hide each other.
            x.values.iter().enumerate().map(move |(r, &v)| (k * 1.035f64.powf(r as f64 - (n as f64 - 1.0) / 2.0), v))
        })
        .collect();
    (points, runs)
}

/// A K-independent predictor as a flat line with its band, its runs at the
/// right edge.
fn flat(s: &[Summary], task: &str, predictor: &str, demos: Option<usize>, k_max: f64) -> Option<Line> {
    let x = s.iter().find(|x| x.test_task == task && x.predictor == predictor && x.demos == demos)?;
    // Right of the largest K, clear of its runs.
    let right = k_max * 1.45;
    let n = x.values.len();
    Some(Line {
        label: String::new(),
        points: vec![(0.8, x.mean, x.sd), (k_max * 1.7, x.mean, x.sd)],
        runs: x
            .values
            .iter()
            .enumerate()
            .map(|(r, &v)| (right * 1.012f64.powf(r as f64 - (n as f64 - 1.0) / 2.0), v))
            .collect(),
        colour: BLACK,
        style: Style::Dashed,
        wide: false,
    })
}

fn k_max(p: &Prepared) -> f64 {
    p.cfg.states.iter().copied().max().unwrap_or(1) as f64
}

/// The task-structured HMM at `demos` demos, if it ran.
fn task_hmm_line(s: &[Summary], task: &str, demos: usize, k_max: f64, label: String) -> Option<Line> {
    flat(s, task, "task_hmm", Some(demos), k_max).map(|l| Line {
        label,
        colour: TASK_HMM,
        style: Style::Solid,
        wide: true,
        ..l
    })
}

/// A curve of the paper, `(K, errors)`, dotted.
fn paper_line(label: String, curve: impl Iterator<Item = (usize, f64)>) -> Line {
    Line {
        label,
        points: curve.map(|(k, v)| (k as f64, v, 0.0)).collect(),
        runs: Vec::new(),
        colour: PAPER,
        style: Style::Paper,
        wide: false,
    }
}

/// The Bayes floor and the no-information count of a task, dashed, without
/// their runs' markers when `runs` is false.
fn references(s: &[Summary], task: &str, k_max: f64, colour: RGBColor, suffix: &str, out: &mut Vec<Line>) {
    if let Some(l) = flat(s, task, "bayes_floor", None, k_max) {
        out.push(Line { label: format!("Bayes floor{suffix}"), colour, ..l });
    }
}

/// Errors against K for one test task: a line per demo count, the HMM
/// adapted to the task, the task-structured HMM, the Bayes floor and the
/// no-information count.
pub(crate) fn per_task(p: &Prepared, task: &str, s: &[Summary]) -> anyhow::Result<String> {
    let km = k_max(p);
    let mut lines: Vec<Line> = p
        .cfg
        .demos
        .iter()
        .enumerate()
        .map(|(i, &d)| {
            let (points, runs) = hmm_line(s, task, "hmm", d);
            Line {
                label: format!("HMM, {d} demos"),
                points,
                runs,
                colour: COLOURS[i % COLOURS.len()],
                style: Style::Solid,
                wide: false,
            }
        })
        .collect();
    let d = p.cfg.compare_demos;
    let (points, runs) = hmm_line(s, task, "hmm_adapted", d);
    if !points.is_empty() {
        let colour = COLOURS[p.cfg.demos.len() % COLOURS.len()];
        lines.push(Line {
            label: format!("HMM adapted, {d} demos"),
            points,
            runs,
            colour,
            style: Style::Solid,
            wide: false,
        });
    }
    let (points, runs) = hmm_line(s, task, "hmm_binarised", d);
    if !points.is_empty() {
        lines.push(Line {
            label: format!("HMM on features binarised at 0.5, {d} demos"),
            points,
            runs,
            colour: RGBColor(127, 127, 127),
            style: Style::Solid,
            wide: false,
        });
    }
    lines.extend(task_hmm_line(s, task, d, km, format!("task_hmm, {d} demos")));
    if let Some(l) = flat(s, task, "task_hmm_robust", Some(d), km) {
        let label = format!("task_hmm, robust, {d} demos");
        lines.push(Line { label, colour: RGBColor(23, 190, 207), style: Style::Solid, wide: true, ..l });
    }
    if let Some(l) = flat(s, task, "task_hmm_rearranged", Some(d), km) {
        let label = format!("task_hmm on the tree found from unlabeled data, {d} demos");
        lines.push(Line { label, colour: RGBColor(188, 189, 34), style: Style::Solid, wide: true, ..l });
    }
    if let Some(l) = flat(s, task, "task_hmm_induced_tree", Some(d), km) {
        let label = format!("task_hmm on the tree built over the learned leaves, {d} demos");
        lines.push(Line { label, colour: RGBColor(148, 103, 189), style: Style::Solid, wide: true, ..l });
    }
    if let Some(l) = flat(s, task, "task_hmm_induced", Some(d), km) {
        let label = format!("task_hmm on the task learned from the frames, {d} demos");
        lines.push(Line { label, colour: RGBColor(140, 86, 75), style: Style::Solid, wide: true, ..l });
    }
    // The paper's Figure 1 at `compare_demos`, where `[paper]` names this task.
    if p.cfg.paper.figure1.as_deref() == Some(task)
        && let Some(j) = paper::FIGURE1_DEMOS.iter().position(|&x| x == d)
    {
        let curve = paper::STATES.iter().zip(paper::FIGURE1.iter()).map(|(&k, row)| (k, row[j]));
        lines.push(paper_line(format!("paper, Figure 1, {d} demos"), curve));
    }
    references(s, task, km, BLACK, "", &mut lines);
    if let Some(l) = flat(s, task, "no_information", None, km) {
        lines.push(Line { label: "no information".into(), colour: RGBColor(128, 128, 128), runs: Vec::new(), ..l });
    }
    let title =
        format!("trained on `{}`, tested on `{task}`, {} training trajectories", p.train.name(), p.cfg.train_size);
    draw(&title, &lines, Axis::States(km), p.cfg.error_unit())
}

/// Every test task at `compare_demos` demos, with their floors.
pub(crate) fn comparison(p: &Prepared, s: &[Summary]) -> anyhow::Result<String> {
    let km = k_max(p);
    let d = p.cfg.compare_demos;
    let mut lines = Vec::new();
    for (i, t) in p.tests.iter().enumerate() {
        let colour = COLOURS[i % COLOURS.len()];
        let (points, runs) = hmm_line(s, t.name(), "hmm", d);
        lines.push(Line {
            label: format!("tested on `{}`", t.name()),
            points,
            runs,
            colour,
            style: Style::Solid,
            wide: false,
        });
        let (points, runs) = hmm_line(s, t.name(), "hmm_adapted", d);
        if !points.is_empty() {
            let colour = COLOURS[(i + 3) % COLOURS.len()];
            lines.push(Line {
                label: format!("adapted to `{}`", t.name()),
                points,
                runs,
                colour,
                style: Style::Solid,
                wide: false,
            });
        }
        if let Some(l) = task_hmm_line(s, t.name(), d, km, format!("task_hmm on `{}`", t.name())) {
            let shade = if i == 0 { TASK_HMM } else { RGBColor(188, 189, 34) };
            lines.push(Line { colour: shade, ..l });
        }
        references(s, t.name(), km, colour, &format!(", `{}`", t.name()), &mut lines);
    }
    let pp = &p.cfg.paper;
    if let (Some(_), Some(_)) = (&pp.figure2_transfer, &pp.figure2_baseline) {
        let zip = |c: &'static [f64; 8]| paper::STATES.iter().copied().zip(c.iter().copied());
        lines.push(paper_line("paper, Figure 2, transfer".into(), zip(&paper::FIGURE2_TRANSFER)));
        lines.push(Line {
            colour: RGBColor(150, 150, 150),
            ..paper_line("paper, Figure 2, baseline".into(), zip(&paper::FIGURE2_BASELINE))
        });
    }
    let title = format!("trained on `{}`: transfer against baseline, {d} demos", p.train.name());
    draw(&title, &lines, Axis::States(km), p.cfg.error_unit())
}

/// Errors against the test trajectories' deviation rate on `task`, for the
/// predictors fitted on training data of rate `train` (`compare_demos`
/// demos): the HMM at each K, the task-structured models and both floors.
pub(crate) fn deviations(p: &Prepared, task: &str, train: f64, s: &[Summary]) -> anyhow::Result<String> {
    let demos = p.cfg.compare_demos;
    let rates = &p.cfg.deviations.test;
    let r_max = rates.iter().copied().fold(0.0, f64::max).max(0.05);
    let line = |pred: &str, states: Option<usize>, d: Option<usize>, label: String, colour, style, wide| {
        let mut rows: Vec<&Summary> = s
            .iter()
            .filter(|x| x.test_task == task && x.predictor == pred && x.states == states && x.demos == d)
            .filter(|x| x.train_deviation.is_none_or(|t| t == train))
            .collect();
        rows.sort_by(|a, b| a.test_deviation.total_cmp(&b.test_deviation));
        let n = rows.first().map_or(0, |x| x.values.len());
        let spread = r_max / 150.0;
        Line {
            label,
            points: rows.iter().map(|x| (x.test_deviation, x.mean, x.sd)).collect(),
            runs: rows
                .iter()
                .flat_map(|x| {
                    x.values
                        .iter()
                        .enumerate()
                        .map(move |(r, &v)| (x.test_deviation + spread * (r as f64 - (n as f64 - 1.0) / 2.0), v))
                })
                .collect(),
            colour,
            style,
            wide,
        }
    };
    let mut lines = Vec::new();
    let mut states = p.cfg.states.clone();
    states.sort_unstable();
    for (i, &k) in states.iter().enumerate() {
        lines.push(line(
            "hmm",
            Some(k),
            Some(demos),
            format!("HMM, K = {k}"),
            COLOURS[i % COLOURS.len()],
            Style::Solid,
            false,
        ));
    }
    for (pred, label, colour) in [
        ("task_hmm", "task_hmm", TASK_HMM),
        ("task_hmm_robust", "task_hmm, robust", RGBColor(23, 190, 207)),
        ("task_hmm_adapted", "task_hmm, robust, rates adapted", RGBColor(148, 103, 189)),
        ("task_hmm_induced", "task_hmm, task learned from the frames", RGBColor(140, 86, 75)),
    ] {
        let l = line(pred, None, Some(demos), label.to_owned(), colour, Style::Solid, true);
        if !l.points.is_empty() {
            lines.push(l);
        }
    }
    for (pred, label, colour) in [
        ("bayes_floor", "Bayes floor, knows the rates", BLACK),
        ("bayes_floor_strict", "Bayes floor, strict task", RGBColor(127, 127, 127)),
        ("no_information", "no information", RGBColor(188, 189, 34)),
    ] {
        lines.push(line(pred, None, None, label.to_owned(), colour, Style::Dashed, false));
    }
    lines.retain(|l| !l.points.is_empty());
    let title = format!("{task}: errors against deviations, training rate {train}, {demos} demos");
    draw(&title, &lines, Axis::Rate(r_max), p.cfg.error_unit())
}
