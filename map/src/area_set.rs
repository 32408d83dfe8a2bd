//! A set of areas as a dense bitset over [`AreaId`]s.
//!
//! Claims, `vp`/`barvp` closures and conflict sets are all sets of areas; the claim update
//! intersects them constantly, so they are bit vectors rather than hash sets.

use crate::AreaId;

/// A set of [`AreaId`]s of one map. Iteration is in ascending id order (deterministic).
#[derive(Clone, PartialEq, Eq, Hash, Default)]
pub struct AreaSet {
    words: Vec<u64>,
}

impl std::fmt::Debug for AreaSet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_set().entries(self.iter().map(|a| a.0)).finish()
    }
}

impl AreaSet {
    /// An empty set able to hold ids `< n_areas` without reallocating.
    pub fn with_capacity(n_areas: usize) -> Self {
        Self {
            words: vec![0; n_areas.div_ceil(64)],
        }
    }

    fn ensure(&mut self, word: usize) {
        if self.words.len() <= word {
            self.words.resize(word + 1, 0);
        }
    }

    pub fn insert(&mut self, a: AreaId) {
        let (w, b) = (a.index() / 64, a.index() % 64);
        self.ensure(w);
        self.words[w] |= 1 << b;
    }

    pub fn remove(&mut self, a: AreaId) {
        let (w, b) = (a.index() / 64, a.index() % 64);
        if let Some(word) = self.words.get_mut(w) {
            *word &= !(1 << b);
        }
    }

    pub fn contains(&self, a: AreaId) -> bool {
        let (w, b) = (a.index() / 64, a.index() % 64);
        self.words.get(w).is_some_and(|word| word & (1 << b) != 0)
    }

    pub fn intersects(&self, other: &Self) -> bool {
        self.words.iter().zip(&other.words).any(|(a, b)| a & b != 0)
    }

    pub fn union_with(&mut self, other: &Self) {
        if self.words.len() < other.words.len() {
            self.words.resize(other.words.len(), 0);
        }
        for (a, b) in self.words.iter_mut().zip(&other.words) {
            *a |= b;
        }
    }

    pub fn intersection(&self, other: &Self) -> Self {
        Self {
            words: self
                .words
                .iter()
                .zip(&other.words)
                .map(|(a, b)| a & b)
                .collect(),
        }
    }

    pub fn clear(&mut self) {
        self.words.iter_mut().for_each(|w| *w = 0);
    }

    pub fn is_empty(&self) -> bool {
        self.words.iter().all(|w| *w == 0)
    }

    pub fn len(&self) -> usize {
        self.words.iter().map(|w| w.count_ones() as usize).sum()
    }

    /// Ids in ascending order.
    pub fn iter(&self) -> impl Iterator<Item = AreaId> + '_ {
        self.words.iter().enumerate().flat_map(|(wi, &w)| {
            let mut bits = w;
            std::iter::from_fn(move || {
                if bits == 0 {
                    return None;
                }
                let b = bits.trailing_zeros();
                bits &= bits - 1;
                Some(AreaId((wi * 64) as u32 + b))
            })
        })
    }
}

impl FromIterator<AreaId> for AreaSet {
    fn from_iter<I: IntoIterator<Item = AreaId>>(iter: I) -> Self {
        let mut s = Self::default();
        for a in iter {
            s.insert(a);
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn set_operations_match_a_naive_model() {
        let a: AreaSet = [1, 5, 64, 130].into_iter().map(AreaId).collect();
        let b: AreaSet = [5, 7, 200].into_iter().map(AreaId).collect();
        assert!(a.intersects(&b));
        assert_eq!(
            a.intersection(&b).iter().collect::<Vec<_>>(),
            vec![AreaId(5)]
        );
        let mut u = a.clone();
        u.union_with(&b);
        assert_eq!(u.len(), 6);
        assert_eq!(
            u.iter().map(|x| x.0).collect::<Vec<_>>(),
            vec![1, 5, 7, 64, 130, 200]
        );
        u.remove(AreaId(5));
        assert!(!u.contains(AreaId(5)));
        let c: AreaSet = [2].into_iter().map(AreaId).collect();
        assert!(!a.intersects(&c));
    }
}
