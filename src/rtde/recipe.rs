//! Recipes: an ordered list of typed fields, packed without padding.

use super::error::CodecError;
use super::types::{Value, VarType};

/// A set-up recipe (what a setup reply confirmed).
#[derive(Clone, Debug, PartialEq)]
pub struct Recipe {
    pub id: u8,
    pub names: Vec<String>,
    pub types: Vec<VarType>,
}

impl Recipe {
    pub fn new(id: u8, names: Vec<String>, types: Vec<VarType>) -> Self {
        Self { id, names, types }
    }

    /// Bytes of the packed fields (recipe id excluded).
    pub fn packed_len(&self) -> usize {
        self.types.iter().map(|t| t.size()).sum()
    }

    /// Packs `values` (recipe order, types checked) after `out`'s current end.
    pub fn pack(&self, values: &[Value], out: &mut Vec<u8>) -> Result<(), CodecError> {
        if values.len() != self.types.len() || values.iter().zip(&self.types).any(|(v, t)| v.var_type() != *t) {
            return Err(CodecError::RecipeMismatch { expected: self.packed_len(), got: 0 });
        }
        values.iter().for_each(|v| v.write(out));
        Ok(())
    }

    /// Unpacks the fields of one data package.
    pub fn unpack(&self, fields: &[u8]) -> Result<Vec<Value>, CodecError> {
        let expected = self.packed_len();
        if fields.len() != expected {
            return Err(CodecError::RecipeMismatch { expected, got: fields.len() });
        }
        let mut at = 0;
        let mut out = Vec::with_capacity(self.types.len());
        for t in &self.types {
            out.push(Value::read(*t, &fields[at..])?);
            at += t.size();
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pack_unpack() {
        let r = Recipe::new(1, vec!["a".into(), "b".into()], vec![VarType::Double, VarType::Int32]);
        let mut b = Vec::new();
        r.pack(&[Value::Double(2.0), Value::Int32(-3)], &mut b).unwrap();
        assert_eq!(b.len(), 12);
        assert_eq!(r.unpack(&b).unwrap(), vec![Value::Double(2.0), Value::Int32(-3)]);
        assert!(r.unpack(&b[..11]).is_err());
        assert!(r.pack(&[Value::Int32(1), Value::Int32(-3)], &mut b).is_err());
    }
}
