//! Time series as the figures draw them: split at missing samples, decimated per pixel
//! column, bounded to ±[`super::PLOT_LIMIT`], and the axis ranges fitted to them.

use super::PLOT_LIMIT;
use super::run::Run;
use crate::fleet::engine::StateSample;
use crate::paper::control::FollowerSample;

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

/// A follower's computed series (one value per sample it ran).
pub(super) fn follower_series(run: &Run, id: u32, f: impl Fn(&FollowerSample) -> f64) -> Vec<Seg> {
    split_series(run.dt(), run.samples(id).iter().map(|s| (s.step, f(s))))
}

/// A vehicle's state series.
pub(super) fn state_series(run: &Run, id: u32, f: impl Fn(&StateSample) -> f64) -> Vec<Seg> {
    let Some(track) = run.track(id) else { return Vec::new() };
    split_series(run.dt(), track.samples.iter().map(|s| (s.step, f(s))))
}

/// Min/max decimation of a time series into `columns` buckets over `x`: each bucket keeps its
/// first, smallest, largest and last point in time order, so peaks survive and the line stays
/// connected. Non-finite values are dropped.
pub(super) fn decimate(seg: &[(f64, f64)], x: (f64, f64), columns: usize) -> Seg {
    let columns = columns.max(1);
    if seg.len() <= 4 * columns {
        return seg.iter().copied().filter(|p| p.1.is_finite()).collect();
    }
    let span = (x.1 - x.0).max(f64::MIN_POSITIVE);
    let bucket = |t: f64| (((t - x.0) / span * columns as f64).floor().max(0.0) as usize).min(columns);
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

    #[test]
    fn padded_ranges_are_never_empty() {
        let (lo, hi) = padded(Some((0.0, 0.0)), 0.05);
        assert!(hi > lo);
        let (lo, hi) = padded(None, 0.05);
        assert!(hi > lo);
    }
}
