//! Hash maps keyed by station / agent ids with a multiplicative hash (FxHash's constant): the
//! per-tick bookkeeping does hundreds of thousands of id lookups, where SipHash's DoS resistance
//! buys nothing and costs most of the time. Iteration order never affects a result.

use std::collections::{HashMap, HashSet};
use std::hash::{BuildHasherDefault, Hasher};

/// FxHash-style hasher for integer keys.
#[derive(Clone, Copy, Debug, Default)]
pub struct IdHasher(u64);

const SEED: u64 = 0x51_7c_c1_b7_27_22_0a_95;

impl Hasher for IdHasher {
    fn finish(&self) -> u64 {
        self.0
    }

    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0.rotate_left(5) ^ u64::from(b)).wrapping_mul(SEED);
        }
    }

    fn write_u32(&mut self, n: u32) {
        self.0 = (self.0.rotate_left(5) ^ u64::from(n)).wrapping_mul(SEED);
    }

    fn write_u64(&mut self, n: u64) {
        self.0 = (self.0.rotate_left(5) ^ n).wrapping_mul(SEED);
    }

    fn write_usize(&mut self, n: usize) {
        self.write_u64(n as u64);
    }
}

/// A map keyed by ids.
pub type IdMap<K, V> = HashMap<K, V, BuildHasherDefault<IdHasher>>;
/// A set of ids.
pub type IdSet<K> = HashSet<K, BuildHasherDefault<IdHasher>>;

/// Ids up to this bound are indexed by a dense table; larger ones by a hash map.
const DENSE_LIMIT: u32 = 1 << 22;

/// The position of each id in a list of ids (the tick's connected vehicles), for lookups by the
/// tens of thousands per tick: a dense table when the ids are small (they are counters in every
/// traffic source), a hash map otherwise.
#[derive(Clone, Debug)]
pub enum IdIndex {
    /// `slots[id]` is the position, or `u32::MAX`.
    Dense(Vec<u32>),
    /// Id → position.
    Sparse(IdMap<u32, usize>),
}

impl IdIndex {
    /// Index `ids` by their position in the iteration.
    pub fn new(ids: impl Iterator<Item = u32> + Clone) -> Self {
        Self::from_pairs(ids.enumerate().map(|(i, id)| (id, i as u32)))
    }

    /// Index `(id, value)` pairs: [`get`](Self::get) answers the value given with `id`.
    pub fn from_pairs(pairs: impl Iterator<Item = (u32, u32)> + Clone) -> Self {
        let max = pairs.clone().map(|(id, _)| id).max().unwrap_or(0);
        if max < DENSE_LIMIT {
            let mut slots = vec![u32::MAX; max as usize + 1];
            for (id, value) in pairs {
                slots[id as usize] = value;
            }
            IdIndex::Dense(slots)
        } else {
            IdIndex::Sparse(pairs.map(|(id, value)| (id, value as usize)).collect())
        }
    }

    /// The position of `id`, if listed.
    #[inline]
    pub fn get(&self, id: u32) -> Option<usize> {
        match self {
            IdIndex::Dense(slots) => match slots.get(id as usize) {
                Some(&i) if i != u32::MAX => Some(i as usize),
                _ => None,
            },
            IdIndex::Sparse(map) => map.get(&id).copied(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dense_and_sparse_indices_agree() {
        let small = [7u32, 3, 12];
        let dense = IdIndex::new(small.iter().copied());
        assert!(matches!(dense, IdIndex::Dense(_)));
        assert_eq!(
            (dense.get(7), dense.get(3), dense.get(12)),
            (Some(0), Some(1), Some(2))
        );
        assert_eq!(
            (dense.get(4), dense.get(13), dense.get(u32::MAX)),
            (None, None, None)
        );
        let large = [7u32, DENSE_LIMIT + 5, 12];
        let sparse = IdIndex::new(large.iter().copied());
        assert!(matches!(sparse, IdIndex::Sparse(_)));
        assert_eq!(
            (sparse.get(7), sparse.get(DENSE_LIMIT + 5), sparse.get(12)),
            (Some(0), Some(1), Some(2))
        );
        assert_eq!(sparse.get(3), None);
        assert_eq!(IdIndex::new(std::iter::empty()).get(0), None);
    }
}
