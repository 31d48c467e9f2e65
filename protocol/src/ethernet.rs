//! Raw Ethernet transport: destination MAC, source MAC, EtherType 0x88B5, then the frame
//! (SPEC.md 2.2). Frames shorter than the Ethernet minimum are zero-padded by the sender; the
//! record count tells the receiver where the records end.
use crate::{ETHERTYPE, Error, Result};

/// Ethernet II header length.
pub const HEADER_LEN: usize = 14;
/// Smallest Ethernet frame without FCS: senders pad to this length.
pub const MIN_FRAME_LEN: usize = 60;

/// Ethernet II header fields.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct EthernetHeader {
    /// Destination MAC.
    pub dst: [u8; 6],
    /// Source MAC.
    pub src: [u8; 6],
    /// EtherType.
    pub ethertype: u16,
}

/// Split an Ethernet frame into its header and payload; the EtherType must be 0x88B5.
pub fn split(frame: &[u8]) -> Result<(EthernetHeader, &[u8])> {
    let (h, payload) = match frame.split_first_chunk::<HEADER_LEN>() {
        Some(x) => x,
        None => return Err(Error::Truncated),
    };
    let ethertype = u16::from_be_bytes([h[12], h[13]]);
    if ethertype != ETHERTYPE {
        return Err(Error::EtherType(ethertype));
    }
    let mut dst = [0u8; 6];
    let mut src = [0u8; 6];
    dst.copy_from_slice(&h[0..6]);
    src.copy_from_slice(&h[6..12]);
    Ok((EthernetHeader { dst, src, ethertype }, payload))
}

impl EthernetHeader {
    /// A header with EtherType 0x88B5.
    pub const fn skin(dst: [u8; 6], src: [u8; 6]) -> EthernetHeader {
        EthernetHeader { dst, src, ethertype: ETHERTYPE }
    }

    /// Write the 14-byte header at the start of `buf`.
    pub fn emit(&self, buf: &mut [u8]) -> Result<usize> {
        let out = buf.get_mut(..HEADER_LEN).ok_or(Error::Exhausted)?;
        out[0..6].copy_from_slice(&self.dst);
        out[6..12].copy_from_slice(&self.src);
        out[12..14].copy_from_slice(&self.ethertype.to_be_bytes());
        Ok(HEADER_LEN)
    }
}
