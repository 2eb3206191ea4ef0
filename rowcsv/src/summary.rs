//! What the rows of a run were, by status: the tally `codegen eval` and `ehs law` keep while
//! they map rows (a [`crate::RowMap::Tally`]) and report on stderr when some are not `ok`.

/// Counts by status index (0 = ok) and the first row (1-based) that is not ok.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct StatusSummary<const N: usize> {
    pub rows: usize,
    pub counts: [usize; N],
    pub first_bad: Option<usize>,
}

impl<const N: usize> Default for StatusSummary<N> {
    fn default() -> Self {
        StatusSummary { rows: 0, counts: [0; N], first_bad: None }
    }
}

impl<const N: usize> StatusSummary<N> {
    /// One more row, of status index `status` (0 = ok).
    pub fn record(&mut self, status: usize) {
        self.rows += 1;
        // An index past the last status counts as the last (no panic on a bad index; N = 0
        // keeps only the row count).
        if let Some(c) = self.counts.get_mut(status.min(N.saturating_sub(1))) {
            *c += 1;
        }
        if status != 0 && self.first_bad.is_none() {
            self.first_bad = Some(self.rows);
        }
    }

    /// Appends the tally of the `later` rows, which start after `offset` rows of this one.
    pub fn merge(&mut self, later: Self, offset: usize) {
        self.rows += later.rows;
        for (a, b) in self.counts.iter_mut().zip(later.counts) {
            *a += b;
        }
        if self.first_bad.is_none() {
            self.first_bad = later.first_bad.map(|r| r + offset);
        }
    }

    /// Rows that are not `ok`.
    pub fn failed(&self) -> usize {
        self.rows - self.counts.first().copied().unwrap_or(0)
    }

    /// `3 of 10 rows not ok (sqrt-domain 2, non-finite-output 1), first at row 4`, the statuses
    /// named by `names` (index 0 = ok).
    pub fn describe(&self, names: &[&str; N]) -> String {
        let parts: Vec<String> =
            (1..N).filter(|&k| self.counts[k] > 0).map(|k| format!("{} {}", names[k], self.counts[k])).collect();
        format!(
            "{} of {} rows not ok ({}), first at row {}",
            self.failed(),
            self.rows,
            parts.join(", "),
            self.first_bad.unwrap_or(0)
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tallies_merge_and_describe() {
        let mut a = StatusSummary::<3>::default();
        for st in [0, 2, 0, 1] {
            a.record(st);
        }
        let mut b = StatusSummary::<3>::default();
        b.record(0);
        b.record(7); // past the last status: counted as the last, no panic
        a.merge(b, 4);
        assert_eq!((a.rows, a.counts, a.first_bad, a.failed()), (6, [3, 1, 2], Some(2), 3));
        assert_eq!(a.describe(&["ok", "x", "y"]), "3 of 6 rows not ok (x 1, y 2), first at row 2");
        let mut z = StatusSummary::<0>::default();
        z.record(0);
        assert_eq!((z.rows, z.failed()), (1, 1));
    }
}
