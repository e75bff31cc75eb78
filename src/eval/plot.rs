//! The demo's picture: who spoke from where, the robot's heading, and its decisions, over time
//! (SVG, with `plotters`).

use crate::messages::events::{Event, EventKind};
use crate::sim::scenario::Scenario;
use plotters::prelude::*;
use std::path::Path;

const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(140, 86, 75),
    RGBColor(23, 190, 207),
];

pub fn timeline_svg(path: &Path, s: &Scenario, events: &[Event]) -> Result<(), String> {
    let err = |e: &dyn std::fmt::Display| format!("{}: {e}", path.display());
    let root = SVGBackend::new(path, (1200, 520)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("{}: speakers, robot heading and decisions", s.name),
            ("sans-serif", 20),
        )
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(52)
        .build_cartesian_2d(0.0..s.duration_s, 0.0..360.0)
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc("time (s)")
        .y_desc("room azimuth (°)")
        .y_labels(13)
        .draw()
        .map_err(|e| err(&e))?;
    for (i, p) in s.people.iter().enumerate() {
        let color = PALETTE[i % PALETTE.len()];
        let az = s.room_azimuth(p.azimuth_deg);
        chart
            .draw_series(LineSeries::new(
                [(0.0, az), (s.duration_s, az)],
                color.mix(0.25),
            ))
            .map_err(|e| err(&e))?
            .label(&p.name)
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], color.stroke_width(4)));
        for u in s.utterances.iter().filter(|u| u.who == i) {
            chart
                .draw_series(std::iter::once(PathElement::new(
                    [(u.start_s, az), (u.start_s + u.duration_s, az)],
                    color.stroke_width(8),
                )))
                .map_err(|e| err(&e))?;
        }
    }
    for n in &s.noises {
        let az = s.room_azimuth(n.azimuth_deg);
        chart
            .draw_series(std::iter::once(Cross::new(
                (n.start_s, az),
                8,
                RED.stroke_width(3),
            )))
            .map_err(|e| err(&e))?;
    }
    // The heading, broken where it wraps so no line crosses the whole chart.
    let mut segment: Vec<(f64, f64)> = Vec::new();
    let mut segments = Vec::new();
    for e in events {
        let EventKind::Heading { heading_deg: h, .. } = e.kind else {
            continue;
        };
        if segment.last().is_some_and(|&(_, p)| (h - p).abs() > 180.0) {
            segments.push(std::mem::take(&mut segment));
        }
        segment.push((e.t, h));
    }
    segments.push(segment);
    for (k, seg) in segments.into_iter().enumerate() {
        let series = chart
            .draw_series(LineSeries::new(seg, BLACK.stroke_width(2)))
            .map_err(|e| err(&e))?;
        if k == 0 {
            series
                .label("robot heading")
                .legend(|(x, y)| PathElement::new([(x, y), (x + 16, y)], BLACK.stroke_width(2)));
        }
    }
    let turns = super::metrics::turn_commands(events);
    chart
        .draw_series(
            turns
                .iter()
                .map(|&(t, d)| TriangleMarker::new((t, d), 7, RED.filled())),
        )
        .map_err(|e| err(&e))?
        .label("turn command")
        .legend(|(x, y)| TriangleMarker::new((x + 8, y), 6, RED.filled()));
    let doas = super::metrics::doas(events);
    chart
        .draw_series(
            doas.iter()
                .map(|&(t, d)| Circle::new((t, d), 3, BLUE.filled())),
        )
        .map_err(|e| err(&e))?
        .label("DOA")
        .legend(|(x, y)| Circle::new((x + 8, y), 3, BLUE.filled()));
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(|e| err(&e))?;
    root.present().map_err(|e| err(&e))
}
