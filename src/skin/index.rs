//! Cell id -> controller index: a 16384-entry table (ids are 14 bits), O(1) and allocation-free
//! per lookup ("map id to i" of Alg. 3 and Alg. 5).

use super::Cell;

/// Number of distinct 14-bit cell ids; also the most cells a table can hold.
pub const MAX_CELLS: usize = 1 << 14;
const NONE: u16 = u16::MAX;

/// Why a cell table cannot be indexed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CellIndexError {
    /// The id does not fit 14 bits.
    IdOutOfRange { id: u16 },
    /// Two rows carry the same id.
    Duplicate { id: u16, first: usize, second: usize },
}

impl core::fmt::Display for CellIndexError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::IdOutOfRange { id } => write!(f, "cell id {id} does not fit 14 bits (0..=16383)"),
            Self::Duplicate { id, first, second } => write!(f, "cell id {id} appears in rows {first} and {second}"),
        }
    }
}

impl std::error::Error for CellIndexError {}

/// The id -> index table.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CellIndex {
    table: Box<[u16; MAX_CELLS]>,
    len: usize,
}

impl CellIndex {
    /// Index i of a cell = its row in `cells`.
    pub fn new(cells: &[Cell]) -> Result<Self, CellIndexError> {
        Self::from_ids(cells.iter().map(|c| c.id))
    }

    /// From ids in index order.
    pub fn from_ids(ids: impl IntoIterator<Item = u16>) -> Result<Self, CellIndexError> {
        let mut table = Box::new([NONE; MAX_CELLS]);
        let mut len = 0;
        for (i, id) in ids.into_iter().enumerate() {
            let slot = table.get_mut(id as usize).ok_or(CellIndexError::IdOutOfRange { id })?;
            if *slot != NONE {
                return Err(CellIndexError::Duplicate { id, first: *slot as usize, second: i });
            }
            // i < MAX_CELLS here: more rows than ids would have hit a duplicate.
            *slot = i as u16;
            len = i + 1;
        }
        Ok(Self { table, len })
    }

    /// The index of cell `id`, or `None` for an unknown id.
    #[inline]
    pub fn get(&self, id: u16) -> Option<usize> {
        match self.table.get(id as usize) {
            Some(&i) if i != NONE => Some(i as usize),
            _ => None,
        }
    }

    /// Number of cells indexed.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when no cell is indexed.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn maps_ids_and_rejects_bad_tables() {
        let idx = CellIndex::from_ids([5, 16383, 0]).unwrap();
        assert_eq!(
            (idx.get(5), idx.get(16383), idx.get(0), idx.get(1), idx.get(u16::MAX)),
            (Some(0), Some(1), Some(2), None, None)
        );
        assert_eq!(idx.len(), 3);
        assert_eq!(CellIndex::from_ids([1, 2, 1]), Err(CellIndexError::Duplicate { id: 1, first: 0, second: 2 }));
        assert_eq!(CellIndex::from_ids([16384]), Err(CellIndexError::IdOutOfRange { id: 16384 }));
        assert!(CellIndex::from_ids(0..16384).is_ok());
    }
}
