//! SVG figures drawn like the paper's: errors against K on a log axis.

use plotters::prelude::*;

use super::output::Summary;
use super::run::Prepared;

const COLOURS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

struct Line {
    label: String,
    points: Vec<(f64, f64)>,
    colour: RGBColor,
    dashed: bool,
}

fn draw(title: &str, lines: &[Line], k_max: f64) -> anyhow::Result<String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (820, 520)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e}"))?;
        let y_max = lines.iter().flat_map(|l| l.points.iter().map(|p| p.1)).fold(1.0f64, f64::max) * 1.5;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(55)
            .build_cartesian_2d((0.8f64..k_max * 1.25).log_scale(), 0f64..y_max)
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        chart
            .configure_mesh()
            .x_desc("number of hidden states K (log scale)")
            .y_desc("errors per test trajectory (mean over runs)")
            .x_label_formatter(&|x| format!("{}", x.round()))
            .draw()
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        for l in lines {
            let style = ShapeStyle::from(&l.colour).stroke_width(2);
            let series = if l.dashed {
                chart.draw_series(DashedLineSeries::new(l.points.iter().copied(), 6, 4, style))
            } else {
                chart.draw_series(LineSeries::new(l.points.iter().copied(), style))
            };
            let colour = l.colour;
            series
                .map_err(|e| anyhow::anyhow!("{e}"))?
                .label(l.label.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2)));
            if !l.dashed {
                chart
                    .draw_series(l.points.iter().map(|&p| Circle::new(p, 3, l.colour.filled())))
                    .map_err(|e| anyhow::anyhow!("{e}"))?;
            }
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        root.present().map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    Ok(svg)
}

fn hmm_line(s: &[Summary], task: &str, predictor: &str, demos: usize) -> Vec<(f64, f64)> {
    let mut pts: Vec<(f64, f64)> = s
        .iter()
        .filter(|x| x.test_task == task && x.predictor == predictor && x.demos == Some(demos))
        .filter_map(|x| x.states.map(|k| (k as f64, x.mean)))
        .collect();
    pts.sort_by(|a, b| a.0.total_cmp(&b.0));
    pts
}

fn flat(s: &[Summary], task: &str, predictor: &str, k_max: f64) -> Option<Vec<(f64, f64)>> {
    s.iter()
        .find(|x| x.test_task == task && x.predictor == predictor)
        .map(|x| vec![(0.8, x.mean), (k_max * 1.25, x.mean)])
}

fn k_max(p: &Prepared) -> f64 {
    p.cfg.states.iter().copied().max().unwrap_or(1) as f64
}

/// Errors against K for one test task: a line per demo count, the Bayes
/// floor and the no-information count.
pub(crate) fn per_task(p: &Prepared, task: &str, s: &[Summary]) -> anyhow::Result<String> {
    let km = k_max(p);
    let mut lines: Vec<Line> = p
        .cfg
        .demos
        .iter()
        .enumerate()
        .map(|(i, &d)| Line {
            label: format!("HMM, {d} demos"),
            points: hmm_line(s, task, "hmm", d),
            colour: COLOURS[i % COLOURS.len()],
            dashed: false,
        })
        .collect();
    let d = p.cfg.compare_demos;
    let adapted = hmm_line(s, task, "hmm_adapted", d);
    if !adapted.is_empty() {
        let colour = COLOURS[p.cfg.demos.len() % COLOURS.len()];
        lines.push(Line { label: format!("HMM adapted, {d} demos"), points: adapted, colour, dashed: false });
    }
    if let Some(points) = flat(s, task, "bayes_floor", km) {
        lines.push(Line { label: "Bayes floor".into(), points, colour: RGBColor(0, 0, 0), dashed: true });
    }
    if let Some(points) = flat(s, task, "no_information", km) {
        lines.push(Line { label: "no information".into(), points, colour: RGBColor(128, 128, 128), dashed: true });
    }
    let title =
        format!("trained on `{}`, tested on `{task}`, {} training trajectories", p.train.name(), p.cfg.train_size);
    draw(&title, &lines, km)
}

/// Every test task at `compare_demos` demos, with their floors.
pub(crate) fn comparison(p: &Prepared, s: &[Summary]) -> anyhow::Result<String> {
    let km = k_max(p);
    let mut lines = Vec::new();
    for (i, t) in p.tests.iter().enumerate() {
        let colour = COLOURS[i % COLOURS.len()];
        lines.push(Line {
            label: format!("tested on `{}`", t.name()),
            points: hmm_line(s, t.name(), "hmm", p.cfg.compare_demos),
            colour,
            dashed: false,
        });
        let adapted = hmm_line(s, t.name(), "hmm_adapted", p.cfg.compare_demos);
        if !adapted.is_empty() {
            lines.push(Line {
                label: format!("adapted to `{}`", t.name()),
                points: adapted,
                colour: COLOURS[(i + 3) % COLOURS.len()],
                dashed: false,
            });
        }
        if let Some(points) = flat(s, t.name(), "bayes_floor", km) {
            lines.push(Line { label: format!("Bayes floor, `{}`", t.name()), points, colour, dashed: true });
        }
    }
    let title = format!("trained on `{}`: transfer against baseline, {} demos", p.train.name(), p.cfg.compare_demos);
    draw(&title, &lines, km)
}
