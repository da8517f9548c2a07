//! Time series as the figures draw them: split at missing samples, decimated per pixel
//! column, bounded to ±[`super::PLOT_LIMIT`], and the axis ranges fitted to them.
//!
//! A figure never holds a recording: [`Reducer`] takes a series one sample at a time as the
//! recording streams past and keeps, per segment (samples without a gap), either every point
//! (while the segment has at most 4 points per pixel column of its panel) or, per pixel column,
//! the first, smallest, largest and last point — exactly the points [`decimate`] would keep of
//! the whole series at draw time, so the figure is the same, pixel for pixel, and its memory is
//! bounded by the panel's width, not by the run's length.

use super::PLOT_LIMIT;

pub(super) type Seg = Vec<(f64, f64)>;

/// (step, value) points as (t, value) segments, split where samples are missing (a dead
/// follower), t in s.
pub(super) fn split_series(dt: f64, points: impl Iterator<Item = (u64, f64)>) -> Vec<Seg> {
    let mut segs: Vec<Seg> = Vec::new();
    let mut last: Option<u64> = None;
    for (step, value) in points {
        if last.is_none_or(|l| step != l + 1) {
            segs.push(Vec::new());
        }
        last = Some(step);
        if let Some(seg) = segs.last_mut() {
            // NaN stays NaN (skipped when drawn); ±∞ and huge values are drawn at the limit.
            seg.push((step as f64 * dt, at_limit(value)));
        }
    }
    segs
}

/// The pixel column (0..=`columns`) of time `t` on the axis `x` (s): the bucket of
/// [`decimate`] and [`Reducer`] alike.
fn column_of(t: f64, x: (f64, f64), columns: usize) -> usize {
    let span = (x.1 - x.0).max(f64::MIN_POSITIVE);
    (((t - x.0) / span * columns as f64).floor().max(0.0) as usize).min(columns)
}

/// A segment kept whole while it has at most this many points per pixel column.
const RAW_PER_COLUMN: usize = 4;

/// One series of a panel, decimated as its samples stream in (see the module's note): what
/// [`split_series`] then [`decimate`] would give of the whole series, in memory bounded by
/// `columns` (at most 4·(`columns` + 1) points per segment, plus as many while a segment is
/// still short enough to keep whole).
pub(super) struct Reducer {
    dt: f64,
    x: (f64, f64),
    columns: usize,
    segs: Vec<Seg>,
    /// The open segment's every point, while it has at most [`RAW_PER_COLUMN`] per column.
    raw: Option<Seg>,
    /// The open segment's decimated points, of the columns already closed.
    kept: Seg,
    /// The open column and the indices (in the segment) and points it keeps.
    column: Option<Column>,
    /// Points of the open segment.
    len: usize,
    last_step: Option<u64>,
}

/// One pixel column of a segment: its first, smallest, largest and last finite point, each
/// with its index in the segment (the earliest of equal values, as [`decimate`] keeps).
struct Column {
    at: usize,
    first: Option<(usize, (f64, f64))>,
    lo: Option<(usize, (f64, f64))>,
    hi: Option<(usize, (f64, f64))>,
    last: Option<(usize, (f64, f64))>,
}

impl Reducer {
    /// A series sampled every `dt` s, drawn on the time axis `x` (s) of a panel `columns`
    /// pixels wide.
    pub(super) fn new(dt: f64, x: (f64, f64), columns: usize) -> Self {
        let columns = columns.max(1);
        Reducer {
            dt,
            x,
            columns,
            segs: Vec::new(),
            raw: Some(Vec::new()),
            kept: Vec::new(),
            column: None,
            len: 0,
            last_step: None,
        }
    }

    /// The value at sample `step` (steps come in increasing order; a gap starts a segment).
    pub(super) fn push(&mut self, step: u64, value: f64) {
        if self.last_step.is_none_or(|l| step != l + 1) {
            self.close();
        }
        self.last_step = Some(step);
        // NaN stays NaN (skipped when drawn); ±∞ and huge values are drawn at the limit.
        let p = (step as f64 * self.dt, at_limit(value));
        let i = self.len;
        self.len += 1;
        if self.len > RAW_PER_COLUMN * self.columns {
            self.raw = None;
        } else if let Some(raw) = self.raw.as_mut() {
            raw.push(p);
        }
        let at = column_of(p.0, self.x, self.columns);
        if self.column.as_ref().is_some_and(|c| c.at != at) {
            self.flush();
        }
        let c = self.column.get_or_insert(Column { at, first: None, lo: None, hi: None, last: None });
        if p.1.is_finite() {
            c.first.get_or_insert((i, p));
            if c.lo.is_none_or(|(_, q)| p.1 < q.1) {
                c.lo = Some((i, p));
            }
            if c.hi.is_none_or(|(_, q)| p.1 > q.1) {
                c.hi = Some((i, p));
            }
            c.last = Some((i, p));
        }
    }

    /// The open column's points, in time order, once each.
    fn flush(&mut self) {
        if let Some(c) = self.column.take() {
            let mut keep: Vec<(usize, (f64, f64))> = [c.first, c.lo, c.hi, c.last].into_iter().flatten().collect();
            keep.sort_unstable_by_key(|k| k.0);
            keep.dedup_by_key(|k| k.0);
            self.kept.extend(keep.into_iter().map(|k| k.1));
        }
    }

    /// Ends the open segment: whole if it stayed short, else decimated.
    fn close(&mut self) {
        if self.len == 0 {
            return;
        }
        self.flush();
        let seg = match self.raw.replace(Vec::new()) {
            Some(raw) => {
                self.kept.clear();
                raw
            }
            None => std::mem::take(&mut self.kept),
        };
        self.segs.push(seg);
        self.len = 0;
    }

    /// The series' segments, as [`split_series`] gives them (decimated where long).
    pub(super) fn finish(mut self) -> Vec<Seg> {
        self.close();
        self.segs
    }
}

/// Min/max decimation of a time series into `columns` buckets over `x`: each bucket keeps its
/// first, smallest, largest and last point in time order, so peaks survive and the line stays
/// connected. Non-finite values are dropped.
pub(super) fn decimate(seg: &[(f64, f64)], x: (f64, f64), columns: usize) -> Seg {
    let columns = columns.max(1);
    if seg.len() <= RAW_PER_COLUMN * columns {
        return seg.iter().copied().filter(|p| p.1.is_finite()).collect();
    }
    let bucket = |t: f64| column_of(t, x, columns);
    let mut out = Vec::with_capacity(4 * columns + 2);
    let mut i = 0;
    while i < seg.len() {
        let b = bucket(seg[i].0);
        let start = i;
        let (mut lo, mut hi) = (usize::MAX, usize::MAX);
        let mut last = usize::MAX;
        while i < seg.len() && bucket(seg[i].0) == b {
            let y = seg[i].1;
            if y.is_finite() {
                if lo == usize::MAX || y < seg[lo].1 {
                    lo = i;
                }
                if hi == usize::MAX || y > seg[hi].1 {
                    hi = i;
                }
                last = i;
            }
            i += 1;
        }
        let first = (start..i).find(|j| seg[*j].1.is_finite());
        let mut keep: Vec<usize> =
            [first.unwrap_or(usize::MAX), lo, hi, last].into_iter().filter(|j| *j != usize::MAX).collect();
        keep.sort_unstable();
        keep.dedup();
        out.extend(keep.into_iter().map(|j| seg[j]));
    }
    out
}

/// A value as drawn: within ±[`PLOT_LIMIT`], inside every axis fitted to the data (plotters
/// maps a point far outside an axis with an overflowing integer addition); NaN stays NaN.
pub(super) fn at_limit(v: f64) -> f64 {
    v.clamp(-PLOT_LIMIT, PLOT_LIMIT)
}

pub(super) fn finite_range<'a>(values: impl IntoIterator<Item = &'a f64>) -> Option<(f64, f64)> {
    values.into_iter().filter(|v| v.is_finite()).map(|v| at_limit(*v)).fold(None, |acc, v| match acc {
        None => Some((v, v)),
        Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
    })
}

/// A padded axis range around `lo..hi`.
pub(super) fn padded(r: Option<(f64, f64)>, frac: f64) -> (f64, f64) {
    match r {
        None => (-1.0, 1.0),
        Some((lo, hi)) => {
            let span = hi - lo;
            if span <= 1e-12 * lo.abs().max(hi.abs()).max(1e-300) {
                let d = lo.abs().max(1e-3) * 0.1;
                (lo - d, hi + d)
            } else {
                (lo - frac * span, hi + frac * span)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decimation_keeps_peaks_and_order() {
        let seg: Seg =
            (0..10_000).map(|i| (i as f64 * 0.01, if i == 4321 { 50.0 } else { (i as f64).sin() })).collect();
        let d = decimate(&seg, (0.0, 100.0), 200);
        assert!(d.len() <= 4 * 201);
        assert!(d.iter().any(|p| p.1 == 50.0));
        assert!(d.windows(2).all(|w| w[0].0 <= w[1].0));
        let lo = seg.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
        assert!(d.iter().any(|p| p.1 == lo));
    }

    /// The series of a run, with a dead follower's gap, a NaN and a one-sample spike.
    fn long_series() -> Vec<(u64, f64)> {
        (0..60_000u64)
            .filter(|k| !(20_000..20_500).contains(k))
            .map(|k| {
                let v = match k {
                    31_337 => 1e3,
                    40_000 => f64::NAN,
                    _ => (k as f64 * 1e-3).sin(),
                };
                (k, v)
            })
            .collect()
    }

    fn reduced(points: &[(u64, f64)], x: (f64, f64), columns: usize) -> Vec<Seg> {
        let mut r = Reducer::new(0.01, x, columns);
        points.iter().for_each(|(k, v)| r.push(*k, *v));
        r.finish()
    }

    #[test]
    fn streaming_decimation_keeps_what_decimate_keeps() {
        let points = long_series();
        let (x, columns) = ((0.0, 600.0), 470);
        let whole = split_series(0.01, points.iter().copied());
        let streamed = reduced(&points, x, columns);
        assert_eq!(whole.len(), 2);
        assert_eq!(streamed.len(), 2);
        for (w, s) in whole.iter().zip(&streamed) {
            assert!(s.len() <= RAW_PER_COLUMN * (columns + 1), "bounded by the pixels: {}", s.len());
            // Drawn, the streamed series is the whole one, point for point.
            let (dw, ds) = (decimate(w, x, columns), decimate(s, x, columns));
            assert_eq!(dw.len(), ds.len());
            assert!(dw.iter().zip(&ds).all(|(a, b)| a.0 == b.0 && a.1.to_bits() == b.1.to_bits()));
        }
        // The one-sample spike survives the decimation.
        assert!(streamed.iter().flatten().any(|p| p.1 == 1e3));
    }

    #[test]
    fn a_short_series_is_kept_whole() {
        let points: Vec<(u64, f64)> = (0..1000u64).map(|k| (k, k as f64)).collect();
        let streamed = reduced(&points, (0.0, 10.0), 470);
        assert_eq!(streamed, split_series(0.01, points.iter().copied()));
    }

    #[test]
    fn padded_ranges_are_never_empty() {
        let (lo, hi) = padded(Some((0.0, 0.0)), 0.05);
        assert!(hi > lo);
        let (lo, hi) = padded(None, 0.05);
        assert!(hi > lo);
    }
}
