//! Lines as pixels: cut to their drawing area, dashed, and rasterised with a round pen into a
//! mask of the area (memory bounded by pixels, whatever the values).

use plotters::coord::CoordTranslate;
use plotters::prelude::*;

use super::DResult;
use super::style::Style;

/// Draws a polyline given in `area`'s coordinates, `width` px wide, optionally dashed
/// (`dash` = on, off lengths in px); bitmaps through [`rasterize`].
pub(super) fn polyline<DB, CT>(
    area: &DrawingArea<DB, CT>,
    pts: &[CT::From],
    color: RGBColor,
    width: u32,
    dash: Option<(f64, f64)>,
    st: &Style,
) -> DResult<DB>
where
    DB: DrawingBackend,
    CT: CoordTranslate,
{
    let base = area.get_base_pixel();
    let raw = area.strip_coord_spec();
    let mut pix: Vec<(i32, i32)> = Vec::with_capacity(pts.len().min(1 << 16));
    for p in pts {
        let q = area.map_coordinate(p);
        let q = (q.0.saturating_sub(base.0), q.1.saturating_sub(base.1));
        if pix.last() != Some(&q) {
            pix.push(q);
        }
    }
    // The area and a margin for the pen: a point far outside (a coordinate maps to up to ±2³¹
    // px) is cut away here, so that what is drawn is bounded by the area, whatever the values.
    let (w, h) = area.dim_in_pixel();
    let m = 2 * width as i32 + 2;
    let rect = Rect { x0: -m, y0: -m, x1: w as i32 + m, y1: h as i32 + m };
    let pieces: Vec<Vec<(i32, i32)>> = clip(&pix, &rect)
        .into_iter()
        .flat_map(|piece| match dash {
            None => vec![piece],
            Some((on, off)) => dashes(&piece, on, off),
        })
        .collect();
    for piece in pieces.into_iter().filter(|p| !p.is_empty()) {
        if st.bitmap {
            for q in rasterize(&piece, width) {
                raw.draw_pixel(q, &color)?;
            }
        } else {
            raw.draw(&PathElement::new(piece, color.stroke_width(width)))?;
        }
    }
    Ok(())
}

/// A rectangle of pixels, bounds included.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Rect {
    pub(super) x0: i32,
    pub(super) y0: i32,
    pub(super) x1: i32,
    pub(super) y1: i32,
}

impl Rect {
    pub(super) fn contains(&self, p: (i32, i32)) -> bool {
        (self.x0..=self.x1).contains(&p.0) && (self.y0..=self.y1).contains(&p.1)
    }
}

/// The part of the segment a–b inside `r` (Liang–Barsky), None if there is none.
pub(super) fn clip_segment(a: (i32, i32), b: (i32, i32), r: &Rect) -> Option<((i32, i32), (i32, i32))> {
    let (x0, y0) = (f64::from(a.0), f64::from(a.1));
    let (dx, dy) = (f64::from(b.0) - x0, f64::from(b.1) - y0);
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (p, q) in [
        (-dx, x0 - f64::from(r.x0)),
        (dx, f64::from(r.x1) - x0),
        (-dy, y0 - f64::from(r.y0)),
        (dy, f64::from(r.y1) - y0),
    ] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else if p < 0.0 {
            t0 = t0.max(q / p);
        } else {
            t1 = t1.min(q / p);
        }
    }
    if t0 > t1 {
        return None;
    }
    let at = |t: f64| ((x0 + t * dx).round() as i32, (y0 + t * dy).round() as i32);
    Some((if t0 > 0.0 { at(t0) } else { a }, if t1 < 1.0 { at(t1) } else { b }))
}

/// A pixel polyline cut to `r`: the pieces inside it, in order (a polyline inside stays one
/// piece, unchanged).
pub(super) fn clip(pix: &[(i32, i32)], r: &Rect) -> Vec<Vec<(i32, i32)>> {
    if let [only] = pix {
        return if r.contains(*only) { vec![vec![*only]] } else { Vec::new() };
    }
    let mut out: Vec<Vec<(i32, i32)>> = Vec::new();
    let mut current: Vec<(i32, i32)> = Vec::new();
    for w in pix.windows(2) {
        match clip_segment(w[0], w[1], r) {
            None => out.extend((!current.is_empty()).then(|| std::mem::take(&mut current))),
            Some((a, b)) => {
                if current.last() != Some(&a) {
                    out.extend((!current.is_empty()).then(|| std::mem::take(&mut current)));
                    current.push(a);
                }
                if current.last() != Some(&b) {
                    current.push(b);
                }
                if b != w[1] {
                    out.push(std::mem::take(&mut current));
                }
            }
        }
    }
    out.extend((!current.is_empty()).then_some(current));
    out
}

/// The pixels of a pixel polyline (cut to its area by [`clip`]) drawn with a round pen `width`
/// px wide (Bresenham), each once, in (x, y) order. plotters' own thick lines are mitred
/// polygons that grow spikes at the sharp turns of dense data, and its thin lines drop pixels
/// on short segments. The pen is stamped into a mask of the line's bounding box, so memory is
/// bounded by those pixels however often a dense line passes over them.
pub(super) fn rasterize(pix: &[(i32, i32)], width: u32) -> Vec<(i32, i32)> {
    let w = width.max(1) as i32;
    let lo = -(w - 1) / 2;
    let r2 = (w as f64 / 2.0 + 0.25).powi(2);
    let c = (w - 1) as f64 / 2.0 + lo as f64;
    let pen: Vec<(i32, i32)> = (lo..lo + w)
        .flat_map(|dx| (lo..lo + w).map(move |dy| (dx, dy)))
        .filter(|(dx, dy)| w < 3 || (*dx as f64 - c).powi(2) + (*dy as f64 - c).powi(2) <= r2)
        .collect();
    let Some(first) = pix.first() else { return Vec::new() };
    let bbox = pix.iter().fold(Rect { x0: first.0, y0: first.1, x1: first.0, y1: first.1 }, |r, p| Rect {
        x0: r.x0.min(p.0),
        y0: r.y0.min(p.1),
        x1: r.x1.max(p.0),
        y1: r.y1.max(p.1),
    });
    let mask = Rect { x0: bbox.x0 - w, y0: bbox.y0 - w, x1: bbox.x1 + w, y1: bbox.y1 + w };
    let (cols, rows) = ((mask.x1 - mask.x0 + 1).max(0) as usize, (mask.y1 - mask.y0 + 1).max(0) as usize);
    // Column-major, so that reading it gives the (x, y) order of a sort.
    let mut set = vec![false; cols * rows];
    let mut stamp = |x: i32, y: i32| {
        for (dx, dy) in &pen {
            let (px, py) = (x + dx, y + dy);
            if mask.contains((px, py)) {
                set[(px - mask.x0) as usize * rows + (py - mask.y0) as usize] = true;
            }
        }
    };
    if let [only] = pix {
        stamp(only.0, only.1);
    }
    for seg in pix.windows(2) {
        let ((mut x, mut y), (x1, y1)) = (seg[0], seg[1]);
        let (dx, dy) = ((x1 - x).abs(), -(y1 - y).abs());
        let (sx, sy) = (if x < x1 { 1 } else { -1 }, if y < y1 { 1 } else { -1 });
        let mut err = dx + dy;
        loop {
            stamp(x, y);
            if x == x1 && y == y1 {
                break;
            }
            let e2 = 2 * err;
            if e2 >= dy {
                err += dy;
                x += sx;
            }
            if e2 <= dx {
                err += dx;
                y += sy;
            }
        }
    }
    set.iter()
        .enumerate()
        .filter(|(_, on)| **on)
        .map(|(i, _)| (mask.x0 + (i / rows) as i32, mask.y0 + (i % rows) as i32))
        .collect()
}

/// Cuts a pixel polyline into dashes `on` px long, `off` px apart.
pub(super) fn dashes(pix: &[(i32, i32)], on: f64, off: f64) -> Vec<Vec<(i32, i32)>> {
    let mut out: Vec<Vec<(i32, i32)>> = Vec::new();
    let (on, off) = (on.max(1.0), off.max(1.0));
    let mut drawing = true;
    let mut left = on;
    let mut current: Vec<(i32, i32)> = pix.first().copied().into_iter().collect();
    for w in pix.windows(2) {
        let (a, b) = ((w[0].0 as f64, w[0].1 as f64), (w[1].0 as f64, w[1].1 as f64));
        let len = (b.0 - a.0).hypot(b.1 - a.1);
        let mut pos = 0.0;
        while len - pos > left {
            pos += left;
            let q = ((a.0 + (b.0 - a.0) * pos / len).round() as i32, (a.1 + (b.1 - a.1) * pos / len).round() as i32);
            if drawing {
                current.push(q);
                out.push(std::mem::take(&mut current));
            } else {
                current = vec![q];
            }
            drawing = !drawing;
            left = if drawing { on } else { off };
        }
        left -= len - pos;
        if drawing {
            current.push(w[1]);
        }
    }
    if drawing && current.len() > 1 {
        out.push(current);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn far_points_cost_only_the_pixels_of_the_area() {
        // A value near the edge of f64 maps to ±2³¹ px: the line to it is cut at the area.
        let r = Rect { x0: -6, y0: -6, x1: 106, y1: 56 };
        let pieces = clip(&[(10, 10), (i32::MAX, i32::MAX), (20, 20), (i32::MIN, 30)], &r);
        assert!(!pieces.is_empty());
        assert!(pieces.iter().flatten().all(|p| r.contains(*p)), "{pieces:?}");
        let drawn: usize = pieces.iter().map(|p| rasterize(p, 3).len()).sum();
        assert!(drawn < 3 * 113 * 63, "{drawn} pixels");
        // A polyline inside stays one piece, unchanged.
        let inside = vec![(0, 0), (50, 20), (100, 50)];
        assert_eq!(clip(&inside, &r), vec![inside.clone()]);
        // A dense line over the same pixels again and again: each pixel once.
        let zigzag: Vec<(i32, i32)> = (0..10_000).map(|i| (i % 100, if i % 2 == 0 { 0 } else { 50 })).collect();
        let px = rasterize(&zigzag, 2);
        assert!(px.len() <= 103 * 53, "{}", px.len());
        assert!(px.windows(2).all(|w| w[0] < w[1]), "sorted, each pixel once");
    }
}
