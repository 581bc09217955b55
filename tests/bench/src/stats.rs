//! The order statistics every suite reports, defined once: percentiles by nearest rank (the
//! `p`th percentile of `n` sorted samples is the one at rank `ceil(n p / 100)`, counting from
//! 1), the median as the 50th percentile, and the minimum and maximum. For an odd number of
//! samples the median is the middle one; for an even number, the lower of the two middle ones.
//! An empty set has none of them (`None`): each caller says what it reports then.

use std::cmp::Ordering;
use std::time::Duration;

/// A value that can be ranked among its kind: a duration, a count or a float (`f64` ranks by
/// [`f64::total_cmp`], so a NaN ranks above every number and never reorders the others).
pub trait Sample: Copy {
    /// How `self` ranks against `other`.
    fn rank(&self, other: &Self) -> Ordering;
}

/// Types whose own total order ranks them.
macro_rules! ranked_by_ord {
    ($($sample:ty),*) => {
        $(impl Sample for $sample {
            fn rank(&self, other: &Self) -> Ordering {
                self.cmp(other)
            }
        })*
    };
}

ranked_by_ord!(Duration, u64, usize);

impl Sample for f64 {
    fn rank(&self, other: &Self) -> Ordering {
        self.total_cmp(other)
    }
}

/// Samples sorted once, for as many order statistics as wanted.
#[derive(Clone, Debug, Default)]
pub struct Sorted<T>(Vec<T>);

impl<T: Sample> Sorted<T> {
    /// Sorts a copy of `samples`.
    pub fn from_slice(samples: &[T]) -> Sorted<T> {
        samples.iter().copied().collect()
    }

    /// The `percent`th percentile (nearest rank, `percent` from 0 to 100: 0 is the minimum,
    /// 100 the maximum); `None` without samples.
    pub fn percentile(&self, percent: usize) -> Option<T> {
        let rank = (self.0.len() * percent.min(100)).div_ceil(100).max(1);
        self.0.get(rank - 1).copied()
    }

    /// The median: the 50th percentile.
    pub fn median(&self) -> Option<T> {
        self.percentile(50)
    }

    /// The smallest sample.
    pub fn min(&self) -> Option<T> {
        self.0.first().copied()
    }

    /// The largest sample.
    pub fn max(&self) -> Option<T> {
        self.0.last().copied()
    }

    /// The samples, smallest first.
    pub fn as_slice(&self) -> &[T] {
        &self.0
    }
}

impl<T: Sample> FromIterator<T> for Sorted<T> {
    fn from_iter<I: IntoIterator<Item = T>>(samples: I) -> Sorted<T> {
        let mut sorted: Vec<T> = samples.into_iter().collect();
        sorted.sort_unstable_by(T::rank);
        Sorted(sorted)
    }
}

/// The median of `samples` (see [`Sorted::median`]); `None` without samples.
pub fn median<T: Sample>(samples: &[T]) -> Option<T> {
    Sorted::from_slice(samples).median()
}

/// `duration` in milliseconds.
pub fn ms(duration: Duration) -> f64 {
    duration.as_secs_f64() * 1e3
}

/// `duration` in microseconds.
pub fn us(duration: Duration) -> f64 {
    duration.as_secs_f64() * 1e6
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_are_nearest_rank() {
        let times: Vec<Duration> = (1..=100).map(Duration::from_micros).collect();
        let sorted = Sorted::from_slice(&times);
        assert_eq!(sorted.percentile(50), Some(Duration::from_micros(50)));
        assert_eq!(sorted.percentile(90), Some(Duration::from_micros(90)));
        assert_eq!(sorted.percentile(99), Some(Duration::from_micros(99)));
        assert_eq!(sorted.percentile(0), sorted.min());
        assert_eq!(sorted.percentile(100), sorted.max());
        assert_eq!(
            Sorted::from_slice(&times[..1]).percentile(99),
            Some(Duration::from_micros(1))
        );
        assert_eq!(Sorted::<Duration>::from_slice(&[]).percentile(50), None);
    }

    #[test]
    fn the_median_of_an_odd_count_is_the_middle_and_of_an_even_the_lower_middle() {
        assert_eq!(median(&[5_u64, 1, 3]), Some(3));
        assert_eq!(median(&[4_u64, 1, 3, 2]), Some(2));
        assert_eq!(median::<u64>(&[]), None);
    }

    #[test]
    fn floats_rank_totally_with_nan_last() {
        let sorted: Sorted<f64> = [2.0, f64::NAN, -1.0, 0.5].into_iter().collect();
        assert_eq!(sorted.min(), Some(-1.0));
        assert!(sorted.max().is_some_and(f64::is_nan));
        assert_eq!(sorted.median(), Some(0.5));
    }
}
