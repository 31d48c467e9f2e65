//! The simulated arm and the emulation of skind's robot program: speedj kinematics, stopj, the
//! RTDE watchdog's stop. Sans-IO: stepped once per controller cycle.

use std::f64::consts::PI;

/// Joint speed limit [rad/s] (UR5/UR5e: 180 deg/s on every joint).
pub const MAX_JOINT_SPEED: f64 = PI;
/// speedj/stopj acceleration limit [rad/s^2].
pub const MAX_ACCELERATION: f64 = 40.0;
/// Joint position limit [rad].
pub const JOINT_LIMIT: f64 = 2.0 * PI;

/// Joint state.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Arm {
    pub q: [f64; 6],
    pub qd: [f64; 6],
}

impl Arm {
    /// One cycle of speedj(qd_target, a): every joint accelerates at most at `a` towards its
    /// target (scaled by the speed scaling, clamped at pi rad/s), then q integrates qd.
    /// Returns true when a joint left its position range (the controller protective-stops).
    pub fn speedj_step(&mut self, qd_target: &[f64; 6], a: f64, speed_scaling: f64, dt: f64) -> bool {
        let a = if a.is_finite() { a.clamp(0.0, MAX_ACCELERATION) } else { 0.0 };
        let s = if speed_scaling.is_finite() { speed_scaling.clamp(0.0, 1.0) } else { 0.0 };
        let dv_max = a * dt;
        let mut out_of_range = false;
        for ((q, qd), &t) in self.q.iter_mut().zip(self.qd.iter_mut()).zip(qd_target) {
            let t = if t.is_finite() { t } else { 0.0 };
            let v = (t * s).clamp(-MAX_JOINT_SPEED, MAX_JOINT_SPEED);
            let dv = (v - *qd).clamp(-dv_max, dv_max);
            *qd += dv;
            *q += *qd * dt;
            if q.abs() > JOINT_LIMIT {
                *q = q.clamp(-JOINT_LIMIT, JOINT_LIMIT);
                *qd = 0.0;
                out_of_range = true;
            }
        }
        out_of_range
    }

    /// One cycle of stopj(a) (decelerate every joint at `a` to rest). Returns true when at rest.
    pub fn stop_step(&mut self, a: f64, dt: f64) -> bool {
        let a = if a.is_finite() && a > 0.0 { a.min(MAX_ACCELERATION) } else { MAX_ACCELERATION };
        self.speedj_step(&[0.0; 6], a, 1.0, dt);
        self.is_at_rest()
    }

    pub fn is_at_rest(&self) -> bool {
        self.qd.iter().all(|v| *v == 0.0)
    }

    /// Immediate halt (protective stop, e-stop in the simulator).
    pub fn halt(&mut self) {
        self.qd = [0.0; 6];
    }
}

/// Parameters of skind's robot program, parsed from the uploaded script.
#[derive(Clone, Debug, PartialEq)]
pub struct SkindProgram {
    pub in_base: u8,
    pub out_base: u8,
    /// The run watchdog (mode run: a new counter at least this often).
    pub watchdog_hz: f64,
    /// `rtde_set_watchdog`'s frequency: a write at least this often, in every mode.
    pub hold_watchdog_hz: f64,
    pub stop_deceleration: f64,
    /// The variable `rtde_set_watchdog` watches.
    pub watchdog_variable: String,
}

impl std::fmt::Display for SkindProgram {
    /// `input registers from 24, outputs from 24, run watchdog 25 Hz, hold watchdog 2 Hz on
    /// input_int_register_24, stop at 3 rad/s^2`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "input registers from {}, outputs from {}, run watchdog {} Hz, hold watchdog {} Hz on {}, stop at {} rad/s^2",
            self.in_base,
            self.out_base,
            self.watchdog_hz,
            self.hold_watchdog_hz,
            self.watchdog_variable,
            self.stop_deceleration
        )
    }
}

impl SkindProgram {
    /// Recognises skind's program (`def skind_program():`) and reads its parameters; `None` for
    /// any other script.
    pub fn parse(script: &str) -> Option<Self> {
        if !script.lines().any(|l| l.trim() == "def skind_program():") {
            return None;
        }
        let get = |key: &str| -> Option<&str> {
            script.lines().map(str::trim).find_map(|l| {
                let (k, v) = l.split_once('=')?;
                (k.trim() == key).then(|| v.trim())
            })
        };
        let in_base: u8 = get("in_base")?.parse().ok()?;
        let out_base: u8 = get("out_base")?.parse().ok()?;
        let watchdog_hz: f64 = get("watchdog_hz")?.parse().ok()?;
        let hold_watchdog_hz: f64 = get("hold_watchdog_hz")?.parse().ok()?;
        let stop_deceleration: f64 = get("stop_deceleration")?.parse().ok()?;
        let watchdog_variable = script.lines().map(str::trim).find_map(|l| {
            let rest = l.strip_prefix("rtde_set_watchdog(\"")?;
            Some(rest.split('"').next()?.to_string())
        })?;
        if in_base > 41
            || out_base > 46
            || watchdog_hz.is_nan()
            || watchdog_hz <= 0.0
            || hold_watchdog_hz.is_nan()
            || hold_watchdog_hz <= 0.0
            || stop_deceleration.is_nan()
            || stop_deceleration <= 0.0
        {
            return None;
        }
        Some(Self { in_base, out_base, watchdog_hz, hold_watchdog_hz, stop_deceleration, watchdog_variable })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn speedj_accelerates_at_a_and_clamps() {
        let mut arm = Arm::default();
        let dt = 0.002;
        // a = 1 rad/s^2 towards 0.1 rad/s: 50 cycles to reach it.
        for _ in 0..49 {
            arm.speedj_step(&[0.1; 6], 1.0, 1.0, dt);
        }
        assert!((arm.qd[0] - 0.098).abs() < 1e-12, "{}", arm.qd[0]);
        arm.speedj_step(&[0.1; 6], 1.0, 1.0, dt);
        assert!((arm.qd[0] - 0.1).abs() < 1e-12);
        // Over pi is clamped.
        let mut arm = Arm::default();
        for _ in 0..1000 {
            arm.speedj_step(&[10.0, -10.0, 0.0, 0.0, 0.0, 0.0], 40.0, 1.0, dt);
        }
        assert_eq!(arm.qd[0], PI);
        assert_eq!(arm.qd[1], -PI);
        // Speed scaling halves the speed.
        let mut arm = Arm::default();
        for _ in 0..100 {
            arm.speedj_step(&[1.0; 6], 40.0, 0.5, dt);
        }
        assert!((arm.qd[0] - 0.5).abs() < 1e-12);
        // stopj: 0.5 rad/s at 10 rad/s^2 = 0.05 s = 25 cycles.
        let mut n = 0;
        while !arm.stop_step(10.0, dt) {
            n += 1;
        }
        assert_eq!(n, 24);
    }

    #[test]
    fn parses_the_rendered_program() {
        let p = skind::rtde::ProgramParams::from_section(&skind::rtde::RtdeParams::default()).unwrap();
        let s = skind::rtde::render_program(&p).unwrap();
        let sp = SkindProgram::parse(&s).unwrap();
        assert_eq!(sp.in_base, 24);
        assert_eq!(sp.out_base, 24);
        assert_eq!(sp.watchdog_hz, 20.0);
        assert_eq!(sp.hold_watchdog_hz, 2.0);
        assert_eq!(sp.watchdog_variable, "input_int_register_24");
        let shown = sp.to_string();
        assert!(shown.starts_with("input registers from 24, outputs from 24, run watchdog 20 Hz"), "{shown}");
        assert!(!shown.contains('{'), "a log line, not a debug struct: {shown}");
        assert!(SkindProgram::parse("def foo():\n  popup(\"x\")\nend\n").is_none());
    }
}

/// Longest servo lag [`Measurement`] models [controller cycles].
pub const MAX_LAG_CYCLES: usize = 16;

/// What the controller reports as `actual_q` / `actual_qd`: the commanded motion (`target_*`) as
/// the joint servos follow it, `lag_cycles` behind, with white noise of `qd_noise` rad/s (standard
/// deviation) on the velocity, as encoder differentiation gives it. A real UR's actual state
/// trails the target by a few cycles and its velocity is noisy; at `lag_cycles = 0` and
/// `qd_noise = 0` (the default) actual equals target, a perfect plant. Seeded, deterministic.
#[derive(Clone, Debug)]
pub struct Measurement {
    pub lag_cycles: usize,
    pub qd_noise: f64,
    history: [Arm; MAX_LAG_CYCLES + 1],
    next: usize,
    filled: usize,
    rng: u64,
    /// The newest reported state.
    pub actual: Arm,
}

impl Measurement {
    pub fn new(lag_cycles: usize, qd_noise: f64, seed: u64, arm: Arm) -> Self {
        Self {
            lag_cycles: lag_cycles.min(MAX_LAG_CYCLES),
            qd_noise: if qd_noise.is_finite() { qd_noise.max(0.0) } else { 0.0 },
            history: [arm; MAX_LAG_CYCLES + 1],
            next: 0,
            filled: 0,
            rng: seed | 1,
            actual: arm,
        }
    }

    fn uniform(&mut self) -> f64 {
        // xorshift64*
        self.rng ^= self.rng >> 12;
        self.rng ^= self.rng << 25;
        self.rng ^= self.rng >> 27;
        (self.rng.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Takes the arm's state of this cycle; `actual` becomes the state `lag_cycles` ago, noisy.
    pub fn observe(&mut self, arm: &Arm) {
        let len = self.history.len();
        self.history[self.next] = *arm;
        self.next = (self.next + 1) % len;
        self.filled = (self.filled + 1).min(len);
        let back = self.lag_cycles.min(self.filled - 1);
        let mut a = self.history[(self.next + len - 1 - back) % len];
        if self.qd_noise > 0.0 {
            for v in a.qd.iter_mut() {
                // A sum of four uniforms: roughly Gaussian, standard deviation qd_noise.
                let s: f64 = (0..4).map(|_| self.uniform()).sum::<f64>() - 2.0;
                *v += s * self.qd_noise * 3f64.sqrt();
            }
        }
        self.actual = a;
    }
}

#[cfg(test)]
mod measurement_tests {
    use super::*;

    #[test]
    fn the_actual_state_trails_the_target_by_the_lag_and_carries_the_noise() {
        let mut m = Measurement::new(3, 0.0, 1, Arm::default());
        let mut arm = Arm::default();
        for k in 1..=10 {
            arm.q[0] = k as f64;
            m.observe(&arm);
            assert_eq!(m.actual.q[0], (k as f64 - 3.0).max(1.0), "cycle {k}");
        }
        let mut m = Measurement::new(0, 0.01, 7, Arm::default());
        let n = 20_000;
        let (mut sum, mut sq) = (0.0, 0.0);
        for _ in 0..n {
            m.observe(&Arm::default());
            assert_eq!(m.actual.q, [0.0; 6], "noise on the velocity only");
            sum += m.actual.qd[0];
            sq += m.actual.qd[0] * m.actual.qd[0];
        }
        let (mean, sd) = (sum / n as f64, (sq / n as f64).sqrt());
        assert!(mean.abs() < 5e-4 && (sd - 0.01).abs() < 5e-4, "mean {mean} sd {sd}");
    }
}
