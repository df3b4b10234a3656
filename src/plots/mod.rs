//! Pictures rendered in Rust with plotters: SVG, and PNG (text drawn with the DejaVu Sans font
//! shipped in `assets/fonts/`). `evaluation`: an evaluation's plots; `offer`: an offer's.

use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;

pub mod calibration;
pub mod evaluation;
pub mod offer;

pub use evaluation::{PLOTS, render};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Svg,
    Png,
}

impl Format {
    pub fn parse(ext: &str) -> Option<Format> {
        match ext {
            "svg" => Some(Format::Svg),
            "png" => Some(Format::Png),
            _ => None,
        }
    }

    pub fn content_type(self) -> &'static str {
        match self {
            Format::Svg => "image/svg+xml",
            Format::Png => "image/png",
        }
    }
}

/// Size of every picture (px).
pub(crate) const SIZE: (u32, u32) = (1200, 800);
pub(crate) const COLOURS: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

fn font() {
    static FONT: Once = Once::new();
    FONT.call_once(|| {
        let bytes: &'static [u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");
        for style in [FontStyle::Normal, FontStyle::Bold] {
            let _ = plotters::style::register_font("sans-serif", style, bytes);
        }
    });
}

pub(crate) type Area<'a, DB> = DrawingArea<DB, Shift>;
pub(crate) type DrawResult = Result<(), String>;

pub(crate) fn err<E: std::fmt::Debug>(e: E) -> String {
    format!("{e:?}")
}

pub(crate) fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    });
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.08).max(1e-3);
    (lo - pad, hi + pad)
}

/// The legend box every chart uses.
pub(crate) fn legend<'a, DB: DrawingBackend + 'a, CT: plotters::coord::CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
) -> DrawResult {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(err)
}

/// Width of the strip beside a chart that holds its legend (px).
pub const LEGEND_STRIP_PX: u32 = 250;

/// What a legend entry shows before its label.
pub(crate) enum Key {
    Line(ShapeStyle),
    Band(ShapeStyle),
}

/// A legend drawn in its own strip beside the chart (`area`), so it can never cover the data.
pub(crate) fn side_legend<DB: DrawingBackend>(
    area: &Area<'_, DB>,
    entries: &[(&str, Key)],
) -> DrawResult {
    for (i, (label, key)) in entries.iter().enumerate() {
        let y = 60 + 24 * i as i32;
        match key {
            Key::Line(style) => area.draw(&PathElement::new(vec![(8, y), (30, y)], *style)),
            Key::Band(style) => area.draw(&Rectangle::new([(8, y - 7), (30, y + 7)], *style)),
        }
        .map_err(err)?;
        area.draw(&Text::new(
            label.to_string(),
            (38, y - 8),
            ("sans-serif", 14),
        ))
        .map_err(err)?;
    }
    Ok(())
}

/// Something drawn on a drawing area of any backend.
pub(crate) trait Picture {
    fn draw<DB: DrawingBackend>(&self, root: &Area<'_, DB>) -> DrawResult;
}

/// Renders `picture` at [`SIZE`] on a white background.
pub(crate) fn render_picture(picture: &impl Picture, format: Format) -> Result<Vec<u8>, String> {
    font();
    fn on<DB: DrawingBackend>(root: Area<'_, DB>, picture: &impl Picture) -> DrawResult {
        root.fill(&WHITE).map_err(err)?;
        picture.draw(&root)?;
        root.present().map_err(err)
    }
    match format {
        Format::Svg => {
            let mut svg = String::new();
            on(
                SVGBackend::with_string(&mut svg, SIZE).into_drawing_area(),
                picture,
            )?;
            Ok(svg.into_bytes())
        }
        Format::Png => {
            let mut rgb = vec![0u8; (SIZE.0 * SIZE.1 * 3) as usize];
            on(
                BitMapBackend::with_buffer(&mut rgb, SIZE).into_drawing_area(),
                picture,
            )?;
            let mut out = Vec::new();
            let mut encoder = png::Encoder::new(&mut out, SIZE.0, SIZE.1);
            encoder.set_color(png::ColorType::Rgb);
            encoder.set_depth(png::BitDepth::Eight);
            let mut writer = encoder.write_header().map_err(err)?;
            writer.write_image_data(&rgb).map_err(err)?;
            writer.finish().map_err(err)?;
            Ok(out)
        }
    }
}
