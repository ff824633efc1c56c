//! How a DC-synchronous SubDevice's outputs met its SYNC0 events: for each SYNC0 in OP, the
//! outputs it applied and how long before it they came (the LRW → SYNC0 margin the MainDevice's
//! cycle leaves), or that none had come since the last one (the drive repeats its old
//! set-point: a missed cycle); and outputs overwritten by the next LRW before any SYNC0
//! applied them.

/// Width of a margin bucket: the resolution of the percentiles.
const BUCKET_NS: u64 = 10_000;

/// A SubDevice's SYNC0 figures so far.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Sync0Stats {
    /// SYNC0 events in OP that applied new outputs.
    pub applied: u64,
    /// SYNC0 events in OP, after the first applied, with no new outputs since the one before.
    pub without_new_outputs: u64,
    /// Outputs, after the first applied, that the next outputs replaced before a SYNC0 applied
    /// them.
    pub overwritten: u64,
    /// The longest margin, outputs arrived → SYNC0 (ns).
    pub max_margin_ns: u64,
    /// Margins counted in buckets of 10 µs.
    buckets: std::collections::BTreeMap<u64, u64>,
}

impl Sync0Stats {
    /// A SYNC0 applied outputs that arrived `margin_ns` before it.
    pub(crate) fn applied(&mut self, margin_ns: u64) {
        self.applied += 1;
        self.max_margin_ns = self.max_margin_ns.max(margin_ns);
        *self.buckets.entry(margin_ns / BUCKET_NS).or_default() += 1;
    }

    /// The margin below which a fraction `q` of the applied outputs came (to 10 µs, the bucket's
    /// upper edge); `None` before any.
    pub fn margin_quantile_ns(&self, q: f64) -> Option<u64> {
        let rank = ((self.applied as f64 * q).ceil() as u64).clamp(1, self.applied.max(1));
        let mut seen = 0;
        for (bucket, count) in &self.buckets {
            seen += count;
            if seen >= rank {
                return Some(((bucket + 1) * BUCKET_NS).min(self.max_margin_ns.max(bucket * BUCKET_NS)));
            }
        }
        None
    }

    /// These figures and `other`'s together (a segment's drives).
    pub fn merge(&mut self, other: &Self) {
        self.applied += other.applied;
        self.without_new_outputs += other.without_new_outputs;
        self.overwritten += other.overwritten;
        self.max_margin_ns = self.max_margin_ns.max(other.max_margin_ns);
        for (bucket, count) in &other.buckets {
            *self.buckets.entry(*bucket).or_default() += count;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_median_margin_is_read_from_its_bucket_and_capped_by_the_longest() {
        let mut stats = Sync0Stats::default();
        for margin in [499_000, 501_000, 502_000] {
            stats.applied(margin);
        }
        assert_eq!(stats.margin_quantile_ns(0.5), Some(502_000), "the 500–510 µs bucket, capped at the max");
        assert_eq!(stats.margin_quantile_ns(0.0), Some(500_000), "the 490–500 µs bucket's upper edge");
        assert_eq!(Sync0Stats::default().margin_quantile_ns(0.5), None);
        let mut both = stats.clone();
        both.merge(&stats);
        assert_eq!((both.applied, both.max_margin_ns), (6, 502_000));
    }
}
