//! CPU time per thread from /proc (for `skinctl status` and the measurement scripts).

use std::collections::HashMap;

/// utime + stime of a /proc stat line, in clock ticks.
pub fn stat_ticks(stat: &str) -> Option<u64> {
    // The command name is in parentheses and may hold spaces: fields start after the last ')'.
    let rest = &stat[stat.rfind(')')? + 2..];
    let mut f = rest.split_ascii_whitespace();
    let utime: u64 = f.nth(11)?.parse().ok()?;
    let stime: u64 = f.next()?.parse().ok()?;
    Some(utime + stime)
}

fn clock_ticks_per_s() -> f64 {
    // SAFETY: sysconf has no preconditions.
    let t = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    if t > 0 { t as f64 } else { 100.0 }
}

/// CPU seconds (user + sys) of the whole process so far.
pub fn process_cpu_s() -> f64 {
    std::fs::read_to_string("/proc/self/stat").ok().and_then(|s| stat_ticks(&s)).unwrap_or(0) as f64
        / clock_ticks_per_s()
}

/// Samples the process's threads and reports each one's CPU share since the previous sample.
pub struct CpuSampler {
    last: HashMap<String, u64>,
    last_ns: u64,
}

impl CpuSampler {
    /// The first sample reports the average since `started_ns` (the daemon's start).
    pub fn new(started_ns: u64) -> Self {
        Self { last: HashMap::new(), last_ns: started_ns }
    }
}

impl CpuSampler {
    /// (thread name, percent of one core) since the last call, threads of the same name summed.
    pub fn sample(&mut self) -> Vec<(String, f64)> {
        let now = crate::runtime::rt::monotonic_ns();
        let mut ticks: HashMap<String, u64> = HashMap::new();
        if let Ok(dir) = std::fs::read_dir("/proc/self/task") {
            for e in dir.flatten() {
                let p = e.path();
                let name = std::fs::read_to_string(p.join("comm")).unwrap_or_default().trim().to_string();
                if let Some(t) = std::fs::read_to_string(p.join("stat")).ok().and_then(|s| stat_ticks(&s)) {
                    *ticks.entry(name).or_default() += t;
                }
            }
        }
        let dt = now.saturating_sub(self.last_ns) as f64 * 1e-9;
        let hz = clock_ticks_per_s();
        let mut out: Vec<(String, f64)> = ticks
            .iter()
            .map(|(name, &t)| {
                let before = self.last.get(name).copied().unwrap_or(0);
                let pct = if dt <= 0.0 { 0.0 } else { t.saturating_sub(before) as f64 / hz / dt * 100.0 };
                (name.clone(), pct)
            })
            .collect();
        out.sort_by(|a, b| a.0.cmp(&b.0));
        self.last = ticks;
        self.last_ns = now;
        out
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn parses_a_stat_line_with_spaces_in_the_name() {
        let line = "1234 (skind control) S 1 2 3 4 5 6 7 8 9 10 250 50 0 0 20 0 1 0";
        assert_eq!(super::stat_ticks(line), Some(300));
    }
}
