//! Building frames into caller-provided buffers, without allocation.
use crate::{Error, Frame, FrameHeader, HEADER_LEN, Record, Result};

/// Appends records after a header into a caller-provided buffer and finalises the record count.
///
/// The usable size is `buf.len()`; pass a `MAX_FRAME`-sized buffer (or slice) to respect the MTU.
/// ```
/// use skin_protocol::{CellSample, FrameHeader, FrameWriter, MAX_FRAME, Record, decode};
/// let mut buf = [0u8; MAX_FRAME];
/// let mut w = FrameWriter::new(&mut buf, FrameHeader { box_id: 1, sequence: 7, ..Default::default() }).unwrap();
/// while w.push(&Record::Data(CellSample { cell: w.count(), ..Default::default() })).is_ok() {}
/// let frame = w.finish();
/// let (header, records) = decode(frame).unwrap();
/// assert_eq!((header.record_count, records.count()), (90, 90));
/// ```
#[derive(Debug)]
pub struct FrameWriter<'a> {
    buf: &'a mut [u8],
    len: usize,
    count: u16,
}

impl<'a> FrameWriter<'a> {
    /// Write `header` (its `record_count` is ignored and set by [`finish`](Self::finish)).
    pub fn new(buf: &'a mut [u8], header: FrameHeader) -> Result<FrameWriter<'a>> {
        let mut frame = Frame::new_unchecked(&mut *buf);
        FrameHeader { record_count: 0, ..header }.emit(&mut frame)?;
        Ok(FrameWriter { buf, len: HEADER_LEN, count: 0 })
    }

    /// Append one record. On [`Error::Exhausted`] (it does not fit) or [`Error::Value`] the frame
    /// is left as it was, so a sender can `finish` it and start the next one.
    pub fn push(&mut self, record: &Record) -> Result<()> {
        if self.count == u16::MAX {
            return Err(Error::Exhausted);
        }
        let n = record.emit(&mut self.buf[self.len..])?;
        self.len += n;
        self.count += 1;
        Ok(())
    }

    /// True when one more record of `len` bytes fits.
    pub fn fits(&self, len: usize) -> bool {
        self.remaining() >= len && self.count < u16::MAX
    }

    /// Bytes left in the buffer.
    pub fn remaining(&self) -> usize {
        self.buf.len() - self.len
    }

    /// Records appended so far.
    pub fn count(&self) -> u16 {
        self.count
    }

    /// Frame length so far.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when no record has been appended.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// Write the record count and return the finished frame.
    pub fn finish(self) -> &'a [u8] {
        let mut frame = Frame::new_unchecked(&mut *self.buf);
        frame.set_record_count(self.count);
        &self.buf[..self.len]
    }
}

/// Emit a whole frame (header + `records`) into `buf`; returns its length.
pub fn emit_frame(header: &FrameHeader, records: &[Record], buf: &mut [u8]) -> Result<usize> {
    let mut w = FrameWriter::new(buf, *header)?;
    for r in records {
        w.push(r)?;
    }
    Ok(w.finish().len())
}

/// Encode a frame into a new `Vec` (std convenience for tests and tools).
#[cfg(feature = "std")]
pub fn encode_frame(header: &FrameHeader, records: &[Record]) -> Result<Vec<u8>> {
    let len = HEADER_LEN + records.iter().map(Record::buffer_len).sum::<usize>();
    let mut buf = vec![0u8; len];
    let n = emit_frame(header, records, &mut buf)?;
    buf.truncate(n);
    Ok(buf)
}

/// Split `samples` into as few DATA frames of at most `max_frame` bytes as possible; the header's
/// sequence increments per frame (std convenience for the simulator and tests).
#[cfg(feature = "std")]
pub fn pack_data_frames(header: &FrameHeader, samples: &[crate::CellSample], max_frame: usize) -> Result<Vec<Vec<u8>>> {
    let per_frame = max_frame.saturating_sub(HEADER_LEN) / crate::record::DATA_LEN;
    if per_frame == 0 {
        return Err(Error::Exhausted);
    }
    let mut out = Vec::with_capacity(samples.len().div_ceil(per_frame));
    for (i, chunk) in samples.chunks(per_frame).enumerate() {
        let h = FrameHeader { sequence: header.sequence.wrapping_add(i as u32), ..*header };
        let mut buf = vec![0u8; HEADER_LEN + chunk.len() * crate::record::DATA_LEN];
        let mut w = FrameWriter::new(&mut buf, h)?;
        for s in chunk {
            w.push(&Record::Data(*s))?;
        }
        w.finish();
        out.push(buf);
    }
    Ok(out)
}
