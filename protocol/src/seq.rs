//! Sequence-number arithmetic for gap detection (SPEC.md 3.3).

/// How a received sequence number relates to the previous one from the same sender.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeqStep {
    /// Exactly the next number.
    Next,
    /// `n` frames were lost in between.
    Gap(u32),
    /// Equal to or behind the previous one (duplicate or reordered): not newer.
    Stale,
}

/// Compare `next` with `prev` modulo 2^32: a forward distance of 1 is [`SeqStep::Next`], 2..=2^31
/// a gap of distance - 1 frames, anything else (0 or "behind") [`SeqStep::Stale`]. A frame with
/// the RESTART flag resets the receiver's `prev` without counting a gap.
pub fn sequence_step(prev: u32, next: u32) -> SeqStep {
    match next.wrapping_sub(prev) {
        1 => SeqStep::Next,
        d if d != 0 && d <= 1 << 31 => SeqStep::Gap(d - 1),
        _ => SeqStep::Stale,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn steps() {
        assert_eq!(sequence_step(7, 8), SeqStep::Next);
        assert_eq!(sequence_step(u32::MAX, 0), SeqStep::Next);
        assert_eq!(sequence_step(7, 10), SeqStep::Gap(2));
        assert_eq!(sequence_step(u32::MAX - 1, 2), SeqStep::Gap(3));
        assert_eq!(sequence_step(7, 7), SeqStep::Stale);
        assert_eq!(sequence_step(7, 6), SeqStep::Stale);
    }
}
