//! CPU time per thread from /proc (for `skinctl status` and the measurement scripts), and each
//! thread's scheduling as the kernel has it (SCHED_FIFO priority, the core it is pinned to): what
//! the real-time set-up really achieved, not what the daemon asked for.

use std::collections::HashMap;

/// utime + stime of a /proc stat line, in clock ticks.
pub fn stat_ticks(stat: &str) -> Option<u64> {
    // The command name is in parentheses and may hold spaces: fields start after the last ')'.
    let rest = stat.get(stat.rfind(')')? + 2..)?;
    let mut f = rest.split_ascii_whitespace();
    let utime: u64 = f.nth(11)?.parse().ok()?;
    let stime: u64 = f.next()?.parse().ok()?;
    Some(utime + stime)
}

/// The SCHED_FIFO priority of a /proc stat line (fields 40 `rt_priority` and 41 `policy`);
/// `None` for any other policy.
pub fn stat_fifo_priority(stat: &str) -> Option<i32> {
    let rest = stat.get(stat.rfind(')')? + 2..)?;
    let mut f = rest.split_ascii_whitespace();
    let rt_priority: i32 = f.nth(37)?.parse().ok()?;
    let policy: i32 = f.next()?.parse().ok()?;
    (policy == libc::SCHED_FIFO).then_some(rt_priority)
}

/// The one core a thread may run on, from the `Cpus_allowed_list:` line of its /proc status
/// (`1`); `None` when it may run on several (`0-1`, `0,2`).
pub fn pinned_core(status: &str) -> Option<usize> {
    let list = status.lines().find_map(|l| l.strip_prefix("Cpus_allowed_list:"))?.trim();
    list.parse().ok()
}

/// One thread (or several of the same name) as [`CpuSampler::sample`] sees it.
#[derive(Debug, Clone, PartialEq)]
pub struct ThreadSample {
    pub name: String,
    /// Percent of one core since the previous sample.
    pub cpu_percent: f64,
    /// SCHED_FIFO priority (`None`: another policy), of the first thread of that name.
    pub fifo_priority: Option<i32>,
    /// The core it is pinned to (`None`: not pinned to one), of the first thread of that name.
    pub core: Option<usize>,
}

/// Clock ticks per second of /proc's CPU times (`_SC_CLK_TCK`; 100 when unknown).
pub fn clock_ticks_per_s() -> f64 {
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
    /// Each thread's CPU share since the last call and its scheduling; threads of the same name
    /// are summed. Sorted by name.
    pub fn sample(&mut self) -> Vec<ThreadSample> {
        let now = crate::runtime::rt::monotonic_ns();
        let mut ticks: HashMap<String, u64> = HashMap::new();
        let mut sched: HashMap<String, (Option<i32>, Option<usize>)> = HashMap::new();
        if let Ok(dir) = std::fs::read_dir("/proc/self/task") {
            for e in dir.flatten() {
                let p = e.path();
                let name = std::fs::read_to_string(p.join("comm")).unwrap_or_default().trim().to_string();
                let Ok(stat) = std::fs::read_to_string(p.join("stat")) else { continue };
                let Some(t) = stat_ticks(&stat) else { continue };
                *ticks.entry(name.clone()).or_default() += t;
                sched.entry(name).or_insert_with(|| {
                    let status = std::fs::read_to_string(p.join("status")).unwrap_or_default();
                    (stat_fifo_priority(&stat), pinned_core(&status))
                });
            }
        }
        let dt = now.saturating_sub(self.last_ns) as f64 * 1e-9;
        let hz = clock_ticks_per_s();
        let mut out: Vec<ThreadSample> = ticks
            .iter()
            .map(|(name, &t)| {
                let before = self.last.get(name).copied().unwrap_or(0);
                // Hundredths of a percent: no float noise digits in the status JSON.
                let cpu_percent = if dt <= 0.0 {
                    0.0
                } else {
                    (t.saturating_sub(before) as f64 / hz / dt * 10_000.0).round() / 100.0
                };
                let (fifo_priority, core) = sched.get(name).copied().unwrap_or_default();
                ThreadSample { name: name.clone(), cpu_percent, fifo_priority, core }
            })
            .collect();
        out.sort_by(|a, b| a.name.cmp(&b.name));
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

    /// A control thread's stat line; fields 39-41: processor 1, rt_priority 80, policy 1 (SCHED_FIFO).
    const CONTROL_STAT: &str = "4242 (skind-control) S 1 4240 4240 0 -1 4194624 76 0 0 0 21 95 0 0 -81 0 \
        7 0 12345 1000000 900 18446744073709551615 1 1 0 0 0 0 0 0 0 0 0 0 -1 1 80 1 0 0 0";

    #[test]
    fn reads_the_fifo_priority() {
        assert_eq!(super::stat_fifo_priority(CONTROL_STAT), Some(80));
        let other = CONTROL_STAT.replace(" 80 1 0 0 0", " 0 0 0 0 0");
        assert_eq!(super::stat_fifo_priority(&other), None, "SCHED_OTHER");
        assert_eq!(super::stat_fifo_priority("1 (x) S 1 2"), None, "a short line is no priority");
        assert_eq!(super::stat_fifo_priority("1 (x)"), None, "nothing after the name");
        assert_eq!(super::stat_ticks("1 (x)"), None);
    }

    #[test]
    fn a_single_allowed_cpu_is_the_pinned_core() {
        assert_eq!(super::pinned_core("Name:\tskind\nCpus_allowed:\t2\nCpus_allowed_list:\t1\n"), Some(1));
        assert_eq!(super::pinned_core("Cpus_allowed_list:\t0-1\n"), None);
        assert_eq!(super::pinned_core("Cpus_allowed_list:\t0,2\n"), None);
        assert_eq!(super::pinned_core("Name:\tskind\n"), None);
    }

    /// The test process's own threads, read back from /proc.
    #[test]
    fn samples_the_calling_process() {
        let mut s = super::CpuSampler::new(0);
        let threads = s.sample();
        assert!(!threads.is_empty());
        assert!(threads.iter().all(|t| t.cpu_percent >= 0.0 && t.cpu_percent.is_finite()));
    }
}
