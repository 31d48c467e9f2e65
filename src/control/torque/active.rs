//! The list of active cells: O(1) insert, remove and membership, iteration over active cells
//! only ("for all active skin cells i", Alg. 4 l. 6 and Alg. 6 l. 15). Storage is reserved at
//! construction, so no operation allocates.

use crate::model::DOF;

const ABSENT: u32 = u32::MAX;

/// A set of cell indices `0..n`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ActiveSet {
    list: Vec<u32>,
    pos: Vec<u32>,
}

impl ActiveSet {
    /// An empty set over `n` cells.
    pub fn new(n: usize) -> Self {
        Self { list: Vec::with_capacity(n), pos: vec![ABSENT; n] }
    }

    /// Adds `i`; false if it was already present or out of range.
    #[inline]
    pub fn insert(&mut self, i: usize) -> bool {
        match self.pos.get_mut(i) {
            Some(p) if *p == ABSENT => {
                *p = self.list.len() as u32;
                self.list.push(i as u32); // capacity n: never reallocates
                true
            }
            _ => false,
        }
    }

    /// Removes `i`; false if it was absent.
    #[inline]
    pub fn remove(&mut self, i: usize) -> bool {
        let Some(&p) = self.pos.get(i) else { return false };
        if p == ABSENT {
            return false;
        }
        self.list.swap_remove(p as usize);
        if let Some(&moved) = self.list.get(p as usize) {
            self.pos[moved as usize] = p;
        }
        self.pos[i] = ABSENT;
        true
    }

    #[inline]
    pub fn contains(&self, i: usize) -> bool {
        self.pos.get(i).is_some_and(|&p| p != ABSENT)
    }

    /// Active indices, in no particular order.
    #[inline]
    pub fn as_slice(&self) -> &[u32] {
        &self.list
    }

    pub fn len(&self) -> usize {
        self.list.len()
    }

    pub fn is_empty(&self) -> bool {
        self.list.is_empty()
    }
}

/// The active-joint list K of Alg. 5: per link k, the number of active cells on it, and k_max.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ActiveJoints {
    count: [u32; DOF],
    k_max: usize,
}

impl ActiveJoints {
    /// A cell on link k (1..=DOF) became active; true when joint k becomes active (l. 17).
    #[inline]
    pub fn add(&mut self, k: usize) -> bool {
        self.count[k - 1] += 1;
        if self.count[k - 1] == 1 {
            self.k_max = self.k_max.max(k); // l. 20
            true
        } else {
            false
        }
    }

    /// A cell on link k became inactive; true when joint k becomes inactive (l. 26).
    #[inline]
    pub fn remove(&mut self, k: usize) -> bool {
        self.count[k - 1] = self.count[k - 1].saturating_sub(1);
        if self.count[k - 1] == 0 {
            self.k_max = (1..=DOF).rev().find(|&j| self.count[j - 1] > 0).unwrap_or(0); // l. 27
            true
        } else {
            false
        }
    }

    /// Whether joint k is in K.
    #[inline]
    pub fn contains(&self, k: usize) -> bool {
        self.count[k - 1] > 0
    }

    /// k_max (0 when K is empty).
    #[inline]
    pub fn k_max(&self) -> usize {
        self.k_max
    }

    /// |K|.
    pub fn len(&self) -> usize {
        self.count.iter().filter(|&&c| c > 0).count()
    }

    pub fn is_empty(&self) -> bool {
        self.k_max == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn joint_list_tracks_k_max() {
        let mut k = ActiveJoints::default();
        assert!(k.add(3) && !k.add(3) && k.add(1));
        assert_eq!((k.k_max(), k.len()), (3, 2));
        assert!(!k.remove(3) && k.remove(3));
        assert_eq!((k.k_max(), k.len()), (1, 1));
        assert!(k.remove(1) && k.is_empty());
    }

    #[test]
    fn insert_remove_keep_positions_consistent() {
        let mut s = ActiveSet::new(5);
        assert!(s.insert(1) && s.insert(3) && s.insert(4));
        assert!(!s.insert(3) && !s.insert(5));
        assert!(s.remove(1) && !s.remove(1) && !s.remove(9));
        let mut v = s.as_slice().to_vec();
        v.sort();
        assert_eq!(v, [3, 4]);
        assert!(s.contains(4) && !s.contains(1));
        assert!(s.remove(4) && s.remove(3) && s.is_empty());
    }
}
