//! Series for the report's plots, built while the recording streams past in one pass and
//! bounded in memory whatever the run's length: a time series keeps the minimum and the
//! maximum of each of about a plot's width of time buckets (so a one-cycle peak survives any
//! decimation), a path in the plane keeps every n-th point, and a histogram of cycle times
//! keeps counts in fixed logarithmic bins.

/// Buckets a time series may hold before neighbouring pairs are merged: between half this and
/// this many remain, 2–4 points each, for a plot about 700 pixels wide.
const MAX_BUCKETS: usize = 2048;
/// The first bucket width: one control cycle at 1 kHz.
const FIRST_BUCKET_S: f64 = 1e-3;

/// One bucket of a time series: its lowest and highest value, each with its time.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Bucket {
    min: (f64, f64),
    max: (f64, f64),
}

impl Bucket {
    fn of(t: f64, value: f64) -> Self {
        Self { min: (t, value), max: (t, value) }
    }

    fn add(&mut self, t: f64, value: f64) {
        if value < self.min.1 {
            self.min = (t, value);
        }
        if value > self.max.1 {
            self.max = (t, value);
        }
    }

    fn merge(&mut self, other: &Bucket) {
        self.add(other.min.0, other.min.1);
        self.add(other.max.0, other.max.1);
    }
}

/// A time series decimated to min/max per bucket, buckets widened as time goes on.
#[derive(Debug, Clone)]
pub struct MinMaxSeries {
    bucket_s: f64,
    /// By bucket index (`t / bucket_s`), in time order; `None` for a bucket without samples.
    buckets: Vec<Option<Bucket>>,
}

impl Default for MinMaxSeries {
    fn default() -> Self {
        Self { bucket_s: FIRST_BUCKET_S, buckets: Vec::new() }
    }
}

impl MinMaxSeries {
    /// One sample at run time `t_s`; non-finite values and times are left out (a plot draws
    /// no point for them).
    pub fn push(&mut self, t_s: f64, value: f64) {
        if !(t_s.is_finite() && value.is_finite()) || t_s < 0.0 {
            return;
        }
        let mut index = (t_s / self.bucket_s) as usize;
        while index >= MAX_BUCKETS {
            self.widen();
            index = (t_s / self.bucket_s) as usize;
        }
        if index >= self.buckets.len() {
            self.buckets.resize(index + 1, None);
        }
        match &mut self.buckets[index] {
            Some(bucket) => bucket.add(t_s, value),
            empty => *empty = Some(Bucket::of(t_s, value)),
        }
    }

    /// Twice as wide buckets, half as many.
    fn widen(&mut self) {
        self.bucket_s *= 2.0;
        let merged = self
            .buckets
            .chunks(2)
            .map(|pair| {
                let mut kept = pair.iter().flatten();
                let mut bucket = *kept.next()?;
                kept.for_each(|other| bucket.merge(other));
                Some(bucket)
            })
            .collect();
        self.buckets = merged;
    }

    /// The points to draw: each bucket's minimum and maximum in time order.
    pub fn points(&self) -> Vec<(f64, f64)> {
        let mut points = Vec::with_capacity(2 * self.buckets.len());
        for bucket in self.buckets.iter().flatten() {
            let (first, second) =
                if bucket.min.0 <= bucket.max.0 { (bucket.min, bucket.max) } else { (bucket.max, bucket.min) };
            points.push(first);
            if second != first {
                points.push(second);
            }
        }
        points
    }
}

/// Points a path keeps before it drops every other one.
const MAX_PATH_POINTS: usize = 4096;

/// A path in the plane (a trajectory): every n-th point, n doubling as the path grows; the
/// last point is always kept.
#[derive(Debug, Clone)]
pub struct PathSeries {
    kept: Vec<(f64, f64)>,
    stride: usize,
    seen: usize,
    last: Option<(f64, f64)>,
}

impl Default for PathSeries {
    fn default() -> Self {
        Self { kept: Vec::new(), stride: 1, seen: 0, last: None }
    }
}

impl PathSeries {
    /// The next point; non-finite ones are left out.
    pub fn push(&mut self, x: f64, y: f64) {
        if !(x.is_finite() && y.is_finite()) {
            return;
        }
        if self.seen.is_multiple_of(self.stride) {
            self.kept.push((x, y));
            if self.kept.len() >= MAX_PATH_POINTS {
                self.kept = self.kept.iter().copied().step_by(2).collect();
                self.stride *= 2;
            }
        }
        self.seen += 1;
        self.last = Some((x, y));
    }

    /// The points to draw.
    pub fn points(&self) -> Vec<(f64, f64)> {
        let mut points = self.kept.clone();
        if let Some(last) = self.last
            && points.last() != Some(&last)
        {
            points.push(last);
        }
        points
    }
}

/// Logarithmic bins per decade of the cycle-time histogram: a bin is 1.2 % wide.
const BINS_PER_DECADE: usize = 200;
/// From 0.01 µs to 100 s: anything a cycle can take.
const LOWEST_US: f64 = 1e-2;
const DECADES: usize = 10;

/// Counts of values (cycle compute times, µs) in fixed logarithmic bins.
#[derive(Debug, Clone)]
pub struct LogHistogram {
    counts: Vec<u64>,
    total: u64,
}

impl Default for LogHistogram {
    fn default() -> Self {
        Self { counts: vec![0; BINS_PER_DECADE * DECADES + 2], total: 0 }
    }
}

impl LogHistogram {
    fn bin(value: f64) -> usize {
        if value < LOWEST_US {
            return 0;
        }
        let bin = 1 + ((value / LOWEST_US).log10() * BINS_PER_DECADE as f64) as usize;
        bin.min(BINS_PER_DECADE * DECADES + 1)
    }

    /// A bin's middle value (its lower edge for the first).
    fn middle(bin: usize) -> f64 {
        if bin == 0 {
            return 0.0;
        }
        LOWEST_US * 10f64.powf((bin as f64 - 0.5) / BINS_PER_DECADE as f64)
    }

    /// One value; non-finite and negative ones are left out.
    pub fn push(&mut self, value: f64) {
        if value.is_finite() && value >= 0.0 {
            self.counts[Self::bin(value)] += 1;
            self.total += 1;
        }
    }

    /// The value below which `fraction` of the values lie, to a bin's width.
    pub fn quantile(&self, fraction: f64) -> Option<f64> {
        if self.total == 0 {
            return None;
        }
        let rank = ((self.total - 1) as f64 * fraction.clamp(0.0, 1.0)) as u64;
        let mut below = 0;
        for (bin, count) in self.counts.iter().enumerate() {
            below += count;
            if below > rank {
                return Some(Self::middle(bin));
            }
        }
        None
    }

    /// The values in `bins` equal bins from 0 to `top`, each bin's values counted at its
    /// middle; what lies above `top` in the last.
    pub fn linear(&self, top: f64, bins: usize) -> Vec<u64> {
        let mut out = vec![0; bins.max(1)];
        let width = top / out.len() as f64;
        for (bin, count) in self.counts.iter().enumerate().filter(|(_, count)| **count > 0) {
            let at = ((Self::middle(bin) / width) as usize).min(out.len() - 1);
            out[at] += count;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_one_sample_peak_survives_an_hour_of_samples_and_memory_stays_bounded() {
        let mut series = MinMaxSeries::default();
        let cycles = 3_600_000;
        for k in 0..cycles {
            let t = k as f64 * 1e-3;
            let value = if k == 1_234_567 {
                50.0
            } else if k == 2_000_000 {
                -7.0
            } else {
                (t * 0.1).sin()
            };
            series.push(t, value);
        }
        assert!(series.buckets.len() <= MAX_BUCKETS, "{}", series.buckets.len());
        let points = series.points();
        assert!(points.len() <= 2 * MAX_BUCKETS && points.len() > MAX_BUCKETS / 2, "{}", points.len());
        assert!(points.contains(&(1234.567, 50.0)), "the peak is kept at its time");
        assert!(points.iter().any(|&(t, v)| v == -7.0 && (t - 2000.0).abs() < 1e-9), "and the dip");
        assert!(points.windows(2).all(|w| w[0].0 <= w[1].0), "in time order");
        let last = points.last().unwrap();
        assert!(last.0 > 3599.0, "the series runs to the end: {last:?}");
    }

    #[test]
    fn a_short_series_keeps_every_sample_and_skips_non_finite_ones() {
        let mut series = MinMaxSeries::default();
        for (t, v) in [(0.0, 1.0), (0.001, f64::NAN), (0.002, 3.0), (f64::INFINITY, 1.0)] {
            series.push(t, v);
        }
        assert_eq!(series.points(), vec![(0.0, 1.0), (0.002, 3.0)]);
    }

    #[test]
    fn a_long_path_is_thinned_evenly_and_keeps_its_last_point() {
        let mut path = PathSeries::default();
        for k in 0..100_001 {
            let angle = k as f64 * 1e-4;
            path.push(angle.cos(), angle.sin());
        }
        let points = path.points();
        assert!(points.len() <= MAX_PATH_POINTS + 1 && points.len() > MAX_PATH_POINTS / 2, "{}", points.len());
        assert_eq!(points.first(), Some(&(1.0, 0.0)));
        assert_eq!(*points.last().unwrap(), (10f64.cos(), 10f64.sin()));
    }

    #[test]
    fn the_histogram_finds_quantiles_to_a_bins_width_and_rebins_linearly() {
        let mut histogram = LogHistogram::default();
        for k in 1..=1000 {
            histogram.push(k as f64);
        }
        histogram.push(f64::NAN);
        let p50 = histogram.quantile(0.5).unwrap();
        assert!((p50 / 500.0 - 1.0).abs() < 0.02, "{p50}");
        let p999 = histogram.quantile(0.999).unwrap();
        assert!((p999 / 999.0 - 1.0).abs() < 0.02, "{p999}");
        let bins = histogram.linear(1000.0, 10);
        assert_eq!(bins.iter().sum::<u64>(), 1000);
        assert!(bins.iter().all(|&count| (90..=110).contains(&count)), "{bins:?}");
    }
}
