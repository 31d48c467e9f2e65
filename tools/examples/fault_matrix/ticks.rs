//! The daemon's per-tick trace, from the in-process daemon's TraceSample stream or from a skind
//! child's `--record` CSV (docs/runtime.md, "Recording a run"), and what the fault matrix reads
//! from it: the first Faulted tick, the first tick whose command is zero, the first Active tick.

use skind::daemon::TraceSample;
use skind::pipeline::supervisor::SupervisorState;

#[derive(Debug, Clone)]
pub struct Tick {
    /// CLOCK_MONOTONIC [ns].
    pub t_ns: u64,
    /// The supervisor state's name (`active`, `faulted`, ...).
    pub state: String,
    /// The fault reason while faulted.
    pub fault: Option<String>,
    pub qd_cmd: [f64; 6],
}

impl Tick {
    pub fn from_trace(s: &TraceSample) -> Tick {
        let fault = match s.state {
            SupervisorState::Faulted(r) => Some(r.as_str().to_string()),
            _ => None,
        };
        Tick { t_ns: s.t_ns, state: s.state.name().to_string(), fault, qd_cmd: s.qd_cmd }
    }

    pub fn speed(&self) -> f64 {
        self.qd_cmd.iter().fold(0.0f64, |m, v| m.max(v.abs()))
    }
    pub fn is_zero(&self) -> bool {
        self.qd_cmd.iter().all(|v| *v == 0.0)
    }
    pub fn faulted(&self) -> bool {
        self.state == "faulted"
    }
    pub fn active(&self) -> bool {
        self.state == "active"
    }
}

/// The rows of a recording (`t_s,unix_s,state,fault,mode,...,qd_cmd1..6,...`), on this
/// process's CLOCK_MONOTONIC: `unix_s` less `realtime_minus_mono_s` (the two clocks' offset, read
/// in this process).
pub fn from_recording(csv: &str, realtime_minus_mono_s: f64) -> Vec<Tick> {
    let mut lines = csv.lines();
    let Some(header) = lines.next() else { return Vec::new() };
    let cols: Vec<&str> = header.split(',').collect();
    let col = |name: &str| cols.iter().position(|c| *c == name);
    let (Some(unix), Some(state), Some(fault), Some(qd1)) = (col("unix_s"), col("state"), col("fault"), col("qd_cmd1"))
    else {
        return Vec::new();
    };
    let mut out = Vec::new();
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        let Some(u) = f.get(unix).and_then(|v| v.parse::<f64>().ok()) else { continue };
        let mut qd_cmd = [0.0; 6];
        for (j, q) in qd_cmd.iter_mut().enumerate() {
            *q = f.get(qd1 + j).and_then(|v| v.parse().ok()).unwrap_or(0.0);
        }
        let fault = f.get(fault).filter(|v| !v.is_empty()).map(|v| v.to_string());
        let t_ns = ((u - realtime_minus_mono_s) * 1e9).max(0.0) as u64;
        out.push(Tick { t_ns, state: f.get(state).unwrap_or(&"").to_string(), fault, qd_cmd });
    }
    out
}

/// CLOCK_REALTIME - CLOCK_MONOTONIC [s], now.
pub fn realtime_minus_mono_s() -> f64 {
    let mono = skind::runtime::rt::monotonic_ns() as f64 * 1e-9;
    let real = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64());
    real - mono
}

/// The last tick before `t_ns`.
pub fn before(ticks: &[Tick], t_ns: u64) -> Option<&Tick> {
    ticks.iter().rev().find(|t| t.t_ns < t_ns)
}

/// The first tick at or after `t_ns` that satisfies `f`.
pub fn first_after(ticks: &[Tick], t_ns: u64, f: impl Fn(&Tick) -> bool) -> Option<&Tick> {
    ticks.iter().find(|t| t.t_ns >= t_ns && f(t))
}

pub fn ms(a: u64, b: u64) -> f64 {
    (b as f64 - a as f64) * 1e-6
}
