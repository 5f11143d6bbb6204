//! What every figure of the CLI shares: the bundled font (nothing is looked up on the
//! system), the legend's line marks and its box.

use plotters::coord::CoordTranslate;
use plotters::prelude::*;

const FONT: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");

/// The ten colours of matplotlib's "tab10", in its order.
pub const TAB10: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

pub type DrawResult = std::result::Result<(), Box<dyn std::error::Error>>;

/// Makes the bundled DejaVu Sans the "sans-serif" of every figure.
pub fn register_font() {
    let _ = plotters::style::register_font("sans-serif", plotters::style::FontStyle::Normal, FONT);
}

/// A legend's mark for a line series of colour `c`.
pub fn line_mark(c: RGBColor) -> impl Fn((i32, i32)) -> PathElement<(i32, i32)> {
    move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
}

/// Draws the legend box of `chart` in its upper left corner (or where plotters puts it when
/// `upper_left` is false), with labels of `size` points.
pub fn legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    size: u32,
    upper_left: bool,
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    let mut labels = chart.configure_series_labels();
    if upper_left {
        labels.position(SeriesLabelPosition::UpperLeft);
    }
    labels
        .label_font(("sans-serif", size))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    Ok(())
}
