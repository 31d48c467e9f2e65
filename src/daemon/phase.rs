//! Locks the control tick's phase to the robot's packet clock.
//!
//! The RTDE task sends the newest command as soon as a robot state package arrives. A tick that
//! runs just after a package has to wait almost a whole RTDE period before its command leaves; a
//! tick that runs just before the next package is due sends at once. And the host clock that
//! paces the tick drifts against the controller's clock, so a fixed phase would not stay put.
//! [`PhaseLock`] measures, at every new robot state, how far the next deadline is from
//! "`lead` before the state is due" (modulo the control period, so a 125 Hz CB3 stream locks
//! every fourth 2 ms tick) and moves the deadline by a fraction of that error, bounded per tick:
//! a first-order phase-locked loop. Pure arithmetic on times passed in.

/// Phase-lock parameters and state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhaseLock {
    /// How long before the robot state is due the tick should run [ns]: the tick's own compute
    /// time plus wake-up lateness fit inside it.
    pub lead_ns: u64,
    /// Fraction of the phase error corrected per observation (0..=1).
    pub gain: f64,
    /// Largest correction per tick [ns].
    pub max_step_ns: i64,
    last_version: u64,
    /// Newest phase error [ns] (diagnostics).
    pub error_ns: i64,
}

impl Default for PhaseLock {
    fn default() -> Self {
        Self { lead_ns: 250_000, gain: 0.1, max_step_ns: 20_000, last_version: 0, error_ns: 0 }
    }
}

/// `x` mod `m`, mapped to (-m/2, m/2].
fn centred(x: i128, m: i128) -> i64 {
    let r = x.rem_euclid(m);
    (if r > m / 2 { r - m } else { r }) as i64
}

impl PhaseLock {
    /// With a robot state of `version` received at `state_ns`, and the next deadline at
    /// `next_deadline_ns`: the shift to apply to the following deadlines (0 when the state is not
    /// new).
    pub fn update(&mut self, next_deadline_ns: u64, period_ns: u64, state_ns: u64, version: u64) -> i64 {
        if version == self.last_version || period_ns == 0 {
            return 0;
        }
        self.last_version = version;
        let target = i128::from(state_ns) - i128::from(self.lead_ns);
        let err = centred(i128::from(next_deadline_ns) - target, i128::from(period_ns));
        self.error_ns = err;
        let step = (-(err as f64) * self.gain) as i64;
        step.clamp(-self.max_step_ns, self.max_step_ns)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Simulates a 500 Hz tick against a robot clock running 200 ppm fast with 50 us of arrival
    /// jitter; the lock must pull the tick to `lead` before the arrivals and hold it there.
    #[test]
    fn locks_to_lead_before_the_state_and_tracks_drift() {
        let period = 2_000_000u64;
        let robot_period = (period as f64 * (1.0 - 200e-6)) as u64;
        let mut lock = PhaseLock::default();
        let mut deadline = 1_000_000_000u64; // tick phase starts arbitrary
        let mut arrival = 1_000_700_000u64;
        let mut version = 0u64;
        let mut seed = 1u64;
        let mut errors = Vec::new();
        for k in 0..5000 {
            // The newest state received before this tick.
            while arrival + robot_period <= deadline {
                arrival += robot_period;
                version += 1;
            }
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            let jitter = (seed >> 40) % 50_000;
            let shift = lock.update(deadline + period, period, arrival + jitter, version);
            deadline = (deadline + period).saturating_add_signed(shift);
            if k > 3000 {
                errors.push(lock.error_ns.abs());
            }
        }
        let worst = errors.iter().max().copied().unwrap_or(0);
        assert!(worst < 120_000, "locked within 120 us of the target phase, worst {worst} ns");
    }

    #[test]
    fn a_stale_state_changes_nothing() {
        let mut lock = PhaseLock::default();
        assert_ne!(lock.update(10_000_000, 2_000_000, 9_000_000, 1), 0);
        assert_eq!(lock.update(12_000_000, 2_000_000, 9_000_000, 1), 0);
    }

    #[test]
    fn corrections_are_bounded() {
        let mut lock = PhaseLock::default();
        let s = lock.update(10_000_000, 2_000_000, 10_900_000, 1);
        assert!(s.abs() <= lock.max_step_ns);
    }
}
