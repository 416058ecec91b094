//! A Q-table: two action values per visited state, all zero until updated.

use rustc_hash::FxHashMap;

/// Q(s, ·) for every visited state key (index 0 = flap, 1 = idle, the paper's encoding).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct QTable {
    values: FxHashMap<u64, [f64; 2]>,
}

impl QTable {
    /// An empty table.
    pub fn new() -> Self {
        Self::default()
    }

    /// Q(s, ·), zeros for a state never updated.
    #[inline]
    pub fn get(&self, state: u64) -> [f64; 2] {
        self.values.get(&state).copied().unwrap_or([0.0; 2])
    }

    /// A mutable Q(s, ·), inserting zeros first.
    #[inline]
    pub fn get_mut(&mut self, state: u64) -> &mut [f64; 2] {
        self.values.entry(state).or_insert([0.0; 2])
    }

    /// Number of states with values.
    pub fn len(&self) -> usize {
        self.values.len()
    }

    /// Whether no state has a value yet.
    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }

    /// Every entry, sorted by key (a canonical order for checkpoints).
    pub fn to_sorted_vec(&self) -> Vec<(u64, [f64; 2])> {
        let mut v: Vec<_> = self.values.iter().map(|(&k, &q)| (k, q)).collect();
        v.sort_unstable_by_key(|e| e.0);
        v
    }

    /// A table of these states and their two action values.
    pub fn from_entries(entries: impl IntoIterator<Item = (u64, [f64; 2])>) -> Self {
        QTable {
            values: entries.into_iter().collect(),
        }
    }

    /// Any value that is not finite (NaN or infinite).
    pub fn first_non_finite(&self) -> Option<(u64, [f64; 2])> {
        self.values
            .iter()
            .find(|(_, q)| !q.iter().all(|v| v.is_finite()))
            .map(|(&k, &q)| (k, q))
    }
}
