//! The look shared by every figure: font sizes, colours, line width, and the text of marks
//! (η̃, f̂) that the two backends place differently.

use plotters::prelude::*;

use super::FAMILY;
use super::run::Run;
use muv_fleet::engine::divergence::short_time;

pub(super) const FS_TITLE: u32 = 30;
pub(super) const FS_PANEL: u32 = 24;
pub(super) const FS_AXIS: u32 = 21;
pub(super) const FS_TICK: u32 = 18;
pub(super) const FS_LEGEND: u32 = 21;
pub(super) const LINE_W: u32 = 2;

/// The colours of followers 1, 2, … in every figure.
pub const PALETTE: [RGBColor; 10] = [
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
pub(super) const LEADER: RGBColor = RGBColor(0, 0, 0);
pub(super) const GRAY: RGBColor = RGBColor(110, 110, 110);
pub(super) const LIMIT: RGBColor = RGBColor(200, 0, 0);

pub(super) fn colour(index: usize) -> RGBColor {
    PALETTE[index % PALETTE.len()]
}

pub(super) fn font(size: u32) -> TextStyle<'static> {
    (FAMILY, size).into_font().color(&BLACK)
}

/// Backend-specific text: plotters' bitmap text ignores glyph bearings, so a combining mark
/// goes before its base letter there (it is then drawn over it) and after it in SVG.
pub(super) struct Style {
    pub(super) bitmap: bool,
}

impl Style {
    /// `base` with a combining tilde (U+0303).
    pub(super) fn tilde(&self, base: &str) -> String {
        self.mark(base, '\u{303}')
    }
    /// `base` with a combining circumflex (U+0302).
    pub(super) fn hat(&self, base: &str) -> String {
        self.mark(base, '\u{302}')
    }
    pub(super) fn mark(&self, base: &str, mark: char) -> String {
        let mut chars = base.chars();
        let Some(first) = chars.next() else { return String::new() };
        let rest: String = chars.collect();
        if !self.bitmap {
            return format!("{first}{mark}{rest}");
        }
        // A mark placed at x-height disappears into a tall letter: those get the spacing
        // modifier letter after them instead (f˜ style).
        if first.is_uppercase() || "bdfhkltθδλϑ".contains(first) {
            let spacing = if mark == '\u{303}' { '\u{2dc}' } else { '\u{2c6}' };
            format!("{first}{spacing}{rest}")
        } else {
            format!("{mark}{first}{rest}")
        }
    }
}

/// A number in Unicode subscript digits (η̃₁₂).
pub(super) fn subscript(n: u32) -> String {
    n.to_string().chars().map(|c| char::from_u32(0x2080 + c.to_digit(10).unwrap_or(0)).unwrap_or(c)).collect()
}

pub(super) fn title(run: &Run, what: &str) -> String {
    let diverged =
        run.report.diverged.as_ref().map_or(String::new(), |d| format!(" · DIVERGED at t = {} s", short_time(d.at_s)));
    format!("{} · {}{diverged} — {}", run.report.scenario, run.report.controller, what)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn subscripts() {
        assert_eq!(subscript(12), "₁₂");
    }

    #[test]
    fn marks_go_before_the_letter_in_bitmaps() {
        assert_eq!(Style { bitmap: true }.tilde("x"), "\u{303}x");
        assert_eq!(Style { bitmap: false }.tilde("x"), "x\u{303}");
    }
}
