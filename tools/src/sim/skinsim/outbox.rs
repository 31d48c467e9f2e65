//! Frames produced by the simulator core, in one caller-owned reusable buffer.

use skin_protocol::{Flags, Frame, FrameHeader, HEADER_LEN, Record};

/// One finished frame in an [`Outbox`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Slot {
    box_id: u16,
    start: usize,
    end: usize,
}

/// Frames (box id + bytes) appended by [`super::SkinSim::step`] and
/// [`super::SkinSim::handle_command`]. The caller sends them and calls [`Outbox::clear`]; the
/// buffers keep their capacity, so a steady run does not allocate.
#[derive(Debug, Default, Clone)]
pub struct Outbox {
    buf: Vec<u8>,
    slots: Vec<Slot>,
    open: Option<Open>,
}

#[derive(Debug, Clone, Copy)]
struct Open {
    box_id: u16,
    start: usize,
    count: u16,
}

impl Outbox {
    pub fn new() -> Outbox {
        Outbox { buf: Vec::with_capacity(64 << 10), slots: Vec::with_capacity(64), open: None }
    }

    /// Forget all frames (capacity is kept).
    pub fn clear(&mut self) {
        self.buf.clear();
        self.slots.clear();
        self.open = None;
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.slots.len()
    }

    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }

    /// Total bytes of all frames.
    pub fn bytes(&self) -> usize {
        self.slots.iter().map(|s| s.end - s.start).sum()
    }

    /// Frames in sending order: (box id, frame bytes).
    pub fn iter(&self) -> impl Iterator<Item = (u16, &[u8])> + '_ {
        self.slots.iter().map(|s| (s.box_id, &self.buf[s.start..s.end]))
    }

    /// Owned copies of the frames (tests and tools).
    pub fn to_vecs(&self) -> Vec<(u16, Vec<u8>)> {
        self.iter().map(|(b, f)| (b, f.to_vec())).collect()
    }

    // ---- building (crate-internal) ----

    pub(crate) fn slot_count(&self) -> usize {
        self.slots.len()
    }

    /// Start a frame: header written now, record count set by `finish`.
    pub(crate) fn begin(&mut self, header: FrameHeader) {
        self.finish();
        let start = self.buf.len();
        self.buf.resize(start + HEADER_LEN, 0);
        let mut f = Frame::new_unchecked(&mut self.buf[start..]);
        // Cannot fail: the slice is exactly HEADER_LEN long.
        let _ = FrameHeader { record_count: 0, ..header }.emit(&mut f);
        self.open = Some(Open { box_id: header.box_id, start, count: 0 });
    }

    /// Bytes of the open frame (0 when none is open).
    pub(crate) fn open_len(&self) -> usize {
        self.open.map_or(0, |o| self.buf.len() - o.start)
    }

    pub(crate) fn is_open(&self) -> bool {
        self.open.is_some()
    }

    /// Append a record to the open frame. Fails (leaving the frame as it was) on a value that does
    /// not fit its wire width.
    pub(crate) fn push(&mut self, rec: &Record) -> Result<(), skin_protocol::Error> {
        let Some(open) = self.open.as_mut() else { return Err(skin_protocol::Error::Exhausted) };
        let at = self.buf.len();
        self.buf.resize(at + rec.buffer_len(), 0);
        match rec.emit(&mut self.buf[at..]) {
            Ok(n) => {
                self.buf.truncate(at + n);
                open.count += 1;
                Ok(())
            }
            Err(e) => {
                self.buf.truncate(at);
                Err(e)
            }
        }
    }

    /// Close the open frame, if any.
    pub(crate) fn finish(&mut self) {
        if let Some(open) = self.open.take() {
            let mut f = Frame::new_unchecked(&mut self.buf[open.start..]);
            f.set_record_count(open.count);
            self.slots.push(Slot { box_id: open.box_id, start: open.start, end: self.buf.len() });
        }
    }

    /// Copy of frame `i`'s bytes.
    pub(crate) fn frame_bytes(&self, i: usize) -> &[u8] {
        let s = self.slots[i];
        &self.buf[s.start..s.end]
    }

    pub(crate) fn frame_box(&self, i: usize) -> u16 {
        self.slots[i].box_id
    }

    /// Append an already built frame.
    pub(crate) fn push_frame(&mut self, box_id: u16, bytes: &[u8]) {
        self.finish();
        let start = self.buf.len();
        self.buf.extend_from_slice(bytes);
        self.slots.push(Slot { box_id, start, end: self.buf.len() });
    }

    /// Replace the frames from slot `from` on by `order` (indices into the current slots; an
    /// index may repeat (duplication) or be left out (loss)).
    pub(crate) fn reorder_tail(&mut self, from: usize, order: &[usize]) {
        let tail: Vec<Slot> = order.iter().map(|&i| self.slots[i]).collect();
        self.slots.truncate(from);
        self.slots.extend(tail);
    }

    /// Flip one bit of frame `i`.
    pub(crate) fn flip_bit(&mut self, i: usize, bit: usize) {
        let s = self.slots[i];
        let len = s.end - s.start;
        if len > 0 {
            let byte = s.start + (bit / 8) % len;
            self.buf[byte] ^= 1 << (bit % 8);
        }
    }
}

/// Flags of the first frame a box sends.
pub(crate) fn first_flags(first: bool) -> Flags {
    if first { Flags::RESTART } else { Flags::NONE }
}
