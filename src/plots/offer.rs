//! An offer's picture: above, the D-prognosis, the request's bounds over the whole day (the
//! requested range of each requested ISP, the available range of the others) and each option's
//! demand with the ISPs it lists besides the requested ones marked; below, the indoor temperature of each option and of its policy without
//! requests, with the household's comfort band. Over the options' whole horizon (the day and the
//! rebound window after the last requested ISP); legends in strips beside the charts.

use plotters::prelude::*;

use super::{
    Area, COLOURS, DrawResult, Format, Key, LEGEND_STRIP_PX, Picture, SIZE, err, range,
    render_picture, side_legend,
};
use crate::domain::records::OptionProfile;

/// What an offer's picture shows.
#[derive(Debug, Clone, PartialEq)]
pub struct OfferPicture {
    pub title: String,
    /// Length of an ISP (s).
    pub isp_s: i64,
    /// The day's first instant as the reader knows it (the x axis counts hours from it).
    pub day_start: String,
    /// The D-prognosis per ISP of the day (W).
    pub prognosis_w: Vec<f64>,
    /// Requested ISPs: number (from 1) and bounds as deviations from the D-prognosis (W).
    pub requested: Vec<(usize, f64, f64)>,
    /// Available ISPs, the same way.
    pub available: Vec<(usize, f64, f64)>,
    /// Each option's label, policy and profile.
    pub options: Vec<OfferedProfile>,
}

/// One option as the picture draws it.
#[derive(Debug, Clone, PartialEq)]
pub struct OfferedProfile {
    pub label: String,
    pub policy: String,
    /// ISPs (numbers) the option lists besides the requested ones: pre-heating and recovery.
    pub listed: Vec<usize>,
    /// The heat it leaves borrowed at the horizon's end and that heat's value, in a few words.
    pub end_note: String,
    pub profile: OptionProfile,
}

impl OfferPicture {
    fn isp_hours(&self) -> f64 {
        self.isp_s as f64 / 3600.0
    }

    /// Hours the options cover (at least the day's).
    fn horizon_hours(&self) -> f64 {
        let isps = self
            .options
            .iter()
            .map(|o| o.profile.energy_kwh.len())
            .chain([self.prognosis_w.len()])
            .max()
            .unwrap_or(0);
        (isps as f64 * self.isp_hours()).max(1.0)
    }

    /// A per-ISP series as a staircase (value held over each ISP).
    fn steps(&self, values: impl Iterator<Item = f64>) -> Vec<(f64, f64)> {
        let h = self.isp_hours();
        values
            .enumerate()
            .flat_map(|(i, v)| [(i as f64 * h, v), ((i + 1) as f64 * h, v)])
            .collect()
    }

    /// A per-ISP series at the middle of each ISP.
    fn midpoints(&self, values: &[f64]) -> Vec<(f64, f64)> {
        let h = self.isp_hours();
        values
            .iter()
            .enumerate()
            .map(|(i, v)| ((i as f64 + 0.5) * h, *v))
            .collect()
    }

    /// Mean power of an ISP from its energy (kW).
    fn kw(&self, kwh: f64) -> f64 {
        kwh / self.isp_hours()
    }

    /// The range of each ISP of `isps` in absolute power (kW), not below zero.
    fn bounds_kw(&self, isps: &[(usize, f64, f64)]) -> Vec<(usize, f64, f64)> {
        isps.iter()
            .map(|&(n, min_w, max_w)| {
                let f = self.prognosis_w.get(n - 1).copied().unwrap_or(0.0);
                (
                    n,
                    ((f + min_w) / 1000.0).max(0.0),
                    ((f + max_w) / 1000.0).max(0.0),
                )
            })
            .collect()
    }

    fn demand<DB: DrawingBackend>(&self, area: &Area<'_, DB>, key: &Area<'_, DB>) -> DrawResult {
        let (h, end) = (self.isp_hours(), self.horizon_hours());
        let bounds = self.bounds_kw(&self.requested);
        // Bounds far outside the demand (a DSO's "anything goes") would flatten the chart: the
        // available range is drawn clipped to a little above the highest demand.
        let demand_top = self
            .options
            .iter()
            .flat_map(|o| o.profile.energy_kwh.iter().map(|e| self.kw(*e)))
            .chain(self.prognosis_w.iter().map(|w| w / 1000.0))
            .fold(0.0, f64::max);
        let available: Vec<(usize, f64, f64)> = self
            .bounds_kw(&self.available)
            .into_iter()
            .map(|(n, lo, hi)| (n, lo.min(demand_top * 1.25), hi.min(demand_top * 1.25)))
            .collect();
        let option_kw = |o: &OfferedProfile| -> Vec<f64> {
            o.profile.energy_kwh.iter().map(|e| self.kw(*e)).collect()
        };
        let ys = range(
            self.options
                .iter()
                .flat_map(option_kw)
                .chain(self.prognosis_w.iter().map(|w| w / 1000.0))
                .chain(bounds.iter().chain(&available).flat_map(|b| [b.1, b.2]))
                .chain([0.0]),
        );
        let mut chart = ChartBuilder::on(area)
            .caption(&self.title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(35)
            .y_label_area_size(60)
            .build_cartesian_2d(0f64..end, 0f64.min(ys.0)..ys.1)
            .map_err(err)?;
        chart
            .configure_mesh()
            .y_desc("mean power per ISP (kW)")
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(err)?;
        let spare = RGBColor(230, 150, 40).mix(0.18).filled();
        chart
            .draw_series(available.iter().map(|&(n, lo, hi)| {
                let x = (n - 1) as f64 * h;
                Rectangle::new([(x, lo), (x + h, hi)], spare)
            }))
            .map_err(err)?;
        let band = GREEN.mix(0.25).filled();
        chart
            .draw_series(bounds.iter().map(|&(n, lo, hi)| {
                let x = (n - 1) as f64 * h;
                Rectangle::new([(x, lo), (x + h, hi)], band)
            }))
            .map_err(err)?;
        chart
            .draw_series(LineSeries::new(
                self.steps(self.prognosis_w.iter().map(|w| w / 1000.0)),
                BLACK.stroke_width(2),
            ))
            .map_err(err)?;
        let mut entries = vec![
            ("requested range", Key::Band(GREEN.mix(0.45).filled())),
            (
                "available range",
                Key::Band(RGBColor(230, 150, 40).mix(0.35).filled()),
            ),
            ("D-prognosis", Key::Line(BLACK.stroke_width(2))),
        ];
        for (i, o) in self.options.iter().enumerate() {
            let colour = COLOURS[i % COLOURS.len()];
            let style = colour.stroke_width(2);
            let kw = option_kw(o);
            chart
                .draw_series(LineSeries::new(self.steps(kw.iter().copied()), style))
                .map_err(err)?;
            // The ISPs it lists besides the requested ones (its pre-heating and recovery).
            chart
                .draw_series(o.listed.iter().filter_map(|&n| {
                    kw.get(n - 1)
                        .map(|y| Circle::new(((n as f64 - 0.5) * h, *y), 3, colour.filled()))
                }))
                .map_err(err)?;
            entries.push((o.label.as_str(), Key::Line(style)));
        }
        side_legend(key, &entries)?;
        // What each option leaves borrowed at its horizon's end, below the legend.
        let top = 60 + 24 * entries.len() as i32 + 8;
        let notes = std::iter::once("left at the horizon end:")
            .chain(self.options.iter().map(|o| o.end_note.as_str()));
        for (i, note) in notes.enumerate() {
            key.draw(&Text::new(
                note.to_owned(),
                (8, top + 20 * i as i32),
                ("sans-serif", 14),
            ))
            .map_err(err)?;
        }
        Ok(())
    }

    fn indoor<DB: DrawingBackend>(&self, area: &Area<'_, DB>, key: &Area<'_, DB>) -> DrawResult {
        let end = self.horizon_hours();
        let profiles = || self.options.iter().map(|o| &o.profile);
        let ys = range(
            profiles()
                .flat_map(|p| {
                    p.indoor_c
                        .iter()
                        .chain(&p.baseline_indoor_c)
                        .copied()
                        .chain([p.comfort_min_c, p.comfort_max_c])
                })
                .filter(|t| t.is_finite()),
        );
        let mut chart = ChartBuilder::on(area)
            .caption("indoor temperature", ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0f64..end, ys.0..ys.1)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc(format!("hours from {}", self.day_start))
            .y_desc("°C")
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(err)?;
        let band_style = BLUE.mix(0.12).filled();
        if let Some(p) = self.options.first().map(|o| &o.profile) {
            chart
                .draw_series([Rectangle::new(
                    [(0.0, p.comfort_min_c), (end, p.comfort_max_c)],
                    band_style,
                )])
                .map_err(err)?;
        }
        let mut entries = vec![("comfort band", Key::Band(BLUE.mix(0.3).filled()))];
        // One line without requests per policy: options of one policy share it.
        let mut drawn: Vec<&str> = Vec::new();
        let mut baseline_labels = Vec::new();
        for o in &self.options {
            if drawn.contains(&o.policy.as_str()) {
                continue;
            }
            let grey = RGBColor(60, 60, 60).mix(1.0 - 0.25 * drawn.len().min(3) as f64);
            chart
                .draw_series(LineSeries::new(
                    self.midpoints(&o.profile.baseline_indoor_c),
                    grey.stroke_width(2),
                ))
                .map_err(err)?;
            drawn.push(&o.policy);
            baseline_labels.push((format!("{}, no requests", o.policy), grey.stroke_width(2)));
        }
        for (label, style) in &baseline_labels {
            entries.push((label.as_str(), Key::Line(*style)));
        }
        for (i, o) in self.options.iter().enumerate() {
            let style = COLOURS[i % COLOURS.len()].stroke_width(2);
            chart
                .draw_series(LineSeries::new(self.midpoints(&o.profile.indoor_c), style))
                .map_err(err)?;
            entries.push((o.label.as_str(), Key::Line(style)));
        }
        side_legend(key, &entries)
    }
}

impl Picture for OfferPicture {
    fn draw<DB: DrawingBackend>(&self, root: &Area<'_, DB>) -> DrawResult {
        if self.options.is_empty() {
            return root
                .draw(&Text::new(
                    "this offer has no profiles (made before they were kept)",
                    (40, 40),
                    ("sans-serif", 24),
                ))
                .map_err(err);
        }
        let (upper, lower) = root.split_vertically(SIZE.1 * 3 / 5);
        let (upper, upper_key) = upper.split_horizontally(SIZE.0 - LEGEND_STRIP_PX);
        let (lower, lower_key) = lower.split_horizontally(SIZE.0 - LEGEND_STRIP_PX);
        self.demand(&upper, &upper_key)?;
        self.indoor(&lower, &lower_key)
    }
}

/// Renders an offer's picture.
pub fn render(picture: &OfferPicture, format: Format) -> Result<Vec<u8>, String> {
    render_picture(picture, format)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn picture() -> OfferPicture {
        let profile = OptionProfile {
            energy_kwh: vec![0.5, 0.0, 0.0, 0.6, 0.5],
            indoor_c: vec![21.0, 20.8, 20.6, 20.9, 21.0],
            baseline_energy_kwh: vec![0.5, 0.4, 0.4, 0.3, 0.3],
            baseline_indoor_c: vec![21.0, 21.0, 21.0, 21.0, 21.0],
            comfort_min_c: 20.0,
            comfort_max_c: 22.0,
        };
        OfferPicture {
            title: "offer".into(),
            isp_s: 900,
            day_start: "2025-01-15 00:00 Europe/Stockholm".into(),
            prognosis_w: vec![1600.0, 1600.0, 1600.0, 1600.0],
            requested: vec![(2, -3000.0, -500.0), (3, -3000.0, -500.0)],
            available: vec![(1, -10000.0, 10000.0), (4, -10000.0, 500.0)],
            options: vec![OfferedProfile {
                label: "option-1: comfort-flex, band 1".into(),
                policy: "comfort-flex".into(),
                listed: vec![4],
                end_note: "option-1: -0.40 kWh heat, +0.12 SEK".into(),
                profile,
            }],
        }
    }

    #[test]
    fn the_requested_range_is_absolute_and_not_below_zero() {
        let p = picture();
        assert_eq!(
            p.bounds_kw(&p.requested),
            vec![(2, 0.0, 1.1), (3, 0.0, 1.1)]
        );
        assert_eq!(p.bounds_kw(&p.available)[1], (4, 0.0, 2.1));
        assert_eq!(p.horizon_hours(), 1.25, "the options' five ISPs");
        assert_eq!(p.steps([2.0].into_iter()), vec![(0.0, 2.0), (0.25, 2.0)]);
        assert_eq!(p.kw(0.5), 2.0);
    }

    #[test]
    fn both_formats_render_and_name_what_they_draw() {
        let svg = String::from_utf8(render(&picture(), Format::Svg).unwrap()).unwrap();
        for text in [
            "D-prognosis",
            "requested range",
            "available range",
            "left at the horizon end:",
            "option-1: -0.40 kWh heat, +0.12 SEK",
            "option-1: comfort-flex, band 1",
            "comfort-flex, no requests",
            "comfort band",
        ] {
            assert!(svg.contains(text), "`{text}` missing");
        }
        let png = render(&picture(), Format::Png).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    }
}
