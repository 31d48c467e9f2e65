//! CPU seconds of the process and of named threads, from /proc (Linux).

use skind::daemon::cpu::{clock_ticks_per_s, process_cpu_s, stat_ticks};

/// user + sys of the whole process [s].
pub fn process_s() -> f64 {
    process_cpu_s()
}

/// user + sys of the live threads whose name is `name` [s].
pub fn threads_s(name: &str) -> f64 {
    let Ok(dir) = std::fs::read_dir("/proc/self/task") else { return 0.0 };
    let mut ticks = 0u64;
    for e in dir.flatten() {
        let comm = std::fs::read_to_string(e.path().join("comm")).unwrap_or_default();
        if comm.trim_end() != name {
            continue;
        }
        if let Some(t) = std::fs::read_to_string(e.path().join("stat")).ok().and_then(|s| stat_ticks(&s)) {
            ticks += t;
        }
    }
    ticks as f64 / clock_ticks_per_s()
}
