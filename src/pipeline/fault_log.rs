//! The supervisor's fault log: how often each [`FaultReason`] has faulted it, and the newest
//! fault (for `skinctl status`).

use super::supervisor::FaultReason;

/// How often each reason has faulted the supervisor, and the newest fault: for operators who
/// run the arm for hours (`skinctl status`). Fixed size, kept on the control thread without
/// allocating.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FaultLog {
    counts: [u64; FaultReason::ALL.len()],
    newest: Option<(FaultReason, u64)>,
}

impl FaultLog {
    /// One more fault for `reason`, entered at `at_ns`.
    pub fn record(&mut self, reason: FaultReason, at_ns: u64) {
        self.counts[reason as usize] += 1;
        self.newest = Some((reason, at_ns));
    }

    /// Faults for `reason` so far.
    pub fn count(&self, reason: FaultReason) -> u64 {
        self.counts[reason as usize]
    }

    /// Faults so far, every reason.
    pub fn total(&self) -> u64 {
        self.counts.iter().sum()
    }

    /// The newest fault's reason and when it was entered [ns].
    pub fn newest(&self) -> Option<(FaultReason, u64)> {
        self.newest
    }

    /// The reasons that have faulted, with their counts, in [`FaultReason::ALL`] order.
    pub fn counts(&self) -> impl Iterator<Item = (FaultReason, u64)> + '_ {
        FaultReason::ALL.iter().map(|&r| (r, self.count(r))).filter(|&(_, n)| n > 0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_per_reason_and_keeps_the_newest() {
        let mut log = FaultLog::default();
        assert_eq!((log.total(), log.newest(), log.counts().count()), (0, None, 0));
        log.record(FaultReason::SkinSilence, 10);
        log.record(FaultReason::OverrunBurst, 20);
        log.record(FaultReason::SkinSilence, 30);
        assert_eq!(log.total(), 3);
        assert_eq!(log.count(FaultReason::SkinSilence), 2);
        assert_eq!(log.counts().collect::<Vec<_>>(), [(FaultReason::SkinSilence, 2), (FaultReason::OverrunBurst, 1)]);
        assert_eq!(log.newest(), Some((FaultReason::SkinSilence, 30)));
    }
}
