//! A calibration's picture: above, the daily heat-pump electricity as metered, of the calibrated
//! twin and of the base twin; below, the hourly indoor temperature as measured and of the
//! calibrated twin. The validation days are shaded in both.

use plotters::prelude::*;

use super::{
    Area, COLOURS, DrawResult, Format, Key, LEGEND_STRIP_PX, Picture, SIZE, err, range,
    render_picture, side_legend,
};

/// What a calibration's picture shows (days counted from the history's first midnight).
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrationPicture {
    pub title: String,
    /// Per day: metered, calibrated twin, base twin (kWh); `None` where the day is incomplete.
    pub daily_kwh: Vec<(Option<f64>, f64, f64)>,
    /// Per hour: measured indoor (°C, when there) and the calibrated twin's.
    pub hourly_indoor_c: Vec<(Option<f64>, f64)>,
    /// The first validation day.
    pub validation_from_day: f64,
}

impl Picture for CalibrationPicture {
    fn draw<DB: DrawingBackend>(&self, root: &Area<'_, DB>) -> DrawResult {
        let root = root.titled(&self.title, ("sans-serif", 22)).map_err(err)?;
        let (charts, legends) = root.split_horizontally(SIZE.0 - LEGEND_STRIP_PX);
        let (top, bottom) = charts.split_vertically(SIZE.1 / 2 - 20);
        let (top_legend, bottom_legend) = legends.split_vertically(SIZE.1 / 2 - 20);
        let days = self.daily_kwh.len() as f64;
        let shade = RGBColor(255, 236, 179).filled();

        let (lo, hi) = range(
            self.daily_kwh
                .iter()
                .flat_map(|(m, c, b)| m.iter().copied().chain([*c, *b])),
        );
        let mut chart = ChartBuilder::on(&top)
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..days, lo.min(0.0)..hi)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("day of the history")
            .y_desc("heat-pump electricity (kWh/day)")
            .draw()
            .map_err(err)?;
        chart
            .draw_series([Rectangle::new(
                [(self.validation_from_day, lo.min(0.0)), (days, hi)],
                shade,
            )])
            .map_err(err)?;
        let mid = |i: usize| i as f64 + 0.5;
        let metered: Vec<(f64, f64)> = self
            .daily_kwh
            .iter()
            .enumerate()
            .filter_map(|(i, (m, _, _))| m.map(|v| (mid(i), v)))
            .collect();
        chart
            .draw_series(metered.iter().map(|p| Circle::new(*p, 4, BLACK.filled())))
            .map_err(err)?;
        for (k, pick) in [
            |d: &(Option<f64>, f64, f64)| d.1,
            |d: &(Option<f64>, f64, f64)| d.2,
        ]
        .into_iter()
        .enumerate()
        {
            let line: Vec<(f64, f64)> = self
                .daily_kwh
                .iter()
                .enumerate()
                .map(|(i, d)| (mid(i), pick(d)))
                .collect();
            chart
                .draw_series(LineSeries::new(line, COLOURS[k].stroke_width(2)))
                .map_err(err)?;
        }
        side_legend(
            &top_legend,
            &[
                ("metered", Key::Line(BLACK.stroke_width(4))),
                ("calibrated twin", Key::Line(COLOURS[0].stroke_width(2))),
                ("base twin", Key::Line(COLOURS[1].stroke_width(2))),
                ("validation days", Key::Band(shade)),
            ],
        )?;

        let (lo, hi) = range(
            self.hourly_indoor_c
                .iter()
                .flat_map(|(m, c)| m.iter().copied().chain([*c])),
        );
        let mut chart = ChartBuilder::on(&bottom)
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..days, lo..hi)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("day of the history")
            .y_desc("indoor (°C)")
            .draw()
            .map_err(err)?;
        chart
            .draw_series([Rectangle::new(
                [(self.validation_from_day, lo), (days, hi)],
                shade,
            )])
            .map_err(err)?;
        let hour = |i: usize| (i as f64 + 0.5) / 24.0;
        let measured: Vec<(f64, f64)> = self
            .hourly_indoor_c
            .iter()
            .enumerate()
            .filter_map(|(i, (m, _))| m.map(|v| (hour(i), v)))
            .collect();
        chart
            .draw_series(measured.iter().map(|p| Circle::new(*p, 1, BLACK.filled())))
            .map_err(err)?;
        let twin: Vec<(f64, f64)> = self
            .hourly_indoor_c
            .iter()
            .enumerate()
            .map(|(i, (_, c))| (hour(i), *c))
            .collect();
        chart
            .draw_series(LineSeries::new(twin, COLOURS[0].stroke_width(1)))
            .map_err(err)?;
        side_legend(
            &bottom_legend,
            &[
                ("measured", Key::Line(BLACK.stroke_width(3))),
                ("calibrated twin", Key::Line(COLOURS[0].stroke_width(2))),
            ],
        )
    }
}

pub fn render(picture: &CalibrationPicture, format: Format) -> Result<Vec<u8>, String> {
    render_picture(picture, format)
}
