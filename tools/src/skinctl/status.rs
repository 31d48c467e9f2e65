//! `skinctl status [--watch]`: the daemon's state as a readable summary.

use std::fmt::Write as _;
use std::io::Write as _;
use std::process::ExitCode;
use std::time::Duration;

use skind::control_socket::{RecordingStatus, Request, RtdeStatus, StatusReport, ThreadCpu};
use skind::skin::SkinMode;

use super::ctl::{SocketArgs, finish, mode_name};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Refresh the summary until interrupted.
    #[arg(long)]
    pub watch: bool,
    /// Seconds between refreshes with --watch.
    #[arg(long, default_value_t = 1.0, value_parser = super::ctl::positive_seconds)]
    pub interval: f64,
    /// With --watch: stop after this many refreshes (0 = never).
    #[arg(long, default_value_t = 0)]
    pub count: u64,
    #[command(flatten)]
    pub socket: SocketArgs,
}

pub fn run(a: Args) -> ExitCode {
    if !a.watch {
        let r = a.socket.call(&Request::Status);
        return finish(&a.socket, r, |r| r.status.as_ref().map(summary).unwrap_or_default());
    }
    let mut client = match a.socket.connect() {
        Ok(c) => c,
        Err(e) => return finish(&a.socket, Err(e), |_| String::new()),
    };
    let interval = Duration::from_secs_f64(a.interval.clamp(0.05, 3600.0));
    let mut n = 0u64;
    loop {
        // The daemon closes connections idle for IDLE_TIMEOUT (10 s), and a reserved connection
        // after one request: connect again.
        let mut r = client.call(&Request::Status).map_err(|e| e.to_string());
        if r.is_err() {
            if let Ok(c) = a.socket.connect() {
                client = c;
                r = client.call(&Request::Status).map_err(|e| e.to_string());
            }
        }
        match r {
            Ok(reply) => {
                let mut out = std::io::stdout().lock();
                if a.socket.json {
                    let _ = writeln!(out, "{}", serde_json::to_string(&reply).unwrap_or_default());
                } else {
                    // Clear the screen and home the cursor, then the summary.
                    let _ = write!(out, "\x1b[2J\x1b[H{}", reply.status.as_ref().map(summary).unwrap_or_default());
                }
                let _ = out.flush();
            }
            Err(e) => return finish(&a.socket, Err(e), |_| String::new()),
        }
        n += 1;
        if a.count != 0 && n >= a.count {
            return ExitCode::SUCCESS;
        }
        std::thread::sleep(interval);
    }
}

/// The summary `skinctl status` prints.
pub fn summary(s: &StatusReport) -> String {
    let mut o = String::new();
    let state = match &s.reason {
        Some(r) => format!("{} ({r})", s.state),
        None => s.state.clone(),
    };
    let _ = writeln!(o, "state      {state}");
    let _ = writeln!(
        o,
        "mode       {}   behaviour {}   uptime {:.1} s   params v{}",
        mode_name(s.mode),
        s.behaviour.name(),
        s.uptime_s,
        s.params_version
    );
    let silent = if s.cells_silent > 0 {
        format!(", {} SILENT (not heard, force zeroed)", s.cells_silent)
    } else {
        String::new()
    };
    let stale = if s.stale_records > 0 {
        format!(", {} stale records not applied (a newer frame had set them)", s.stale_records)
    } else {
        String::new()
    };
    let _ = writeln!(o, "cells      {} active of {}{silent}{stale}", s.cells_active, s.cells_total);
    let _ = writeln!(o, "ticks      {}   overruns {}", s.ticks, s.overruns);
    let _ = writeln!(o, "faults     {}", faults_line(s));
    let c = &s.control_socket;
    let _ = writeln!(o, "requests   {} answered   malformed {}   refused {}", c.requests, c.malformed, c.refused);
    let _ = writeln!(
        o,
        "connections {} served ({} reserved)   turned away {} (socket full)   closed idle {}   closed stalled {}",
        c.connections, c.reserved_connections, c.turned_away, c.idle_timeouts, c.stall_timeouts
    );
    let rest = &s.rest;
    if rest.period_ms > 0 {
        let _ = writeln!(
            o,
            "rest       {}   rests {}   woken early {}   link exchanges {}   ({})",
            if rest.resting { "resting" } else { "awake" },
            rest.rests,
            rest.woken,
            rest.link_exchanges,
            if s.mode == SkinMode::Event {
                format!("event mode, arm at rest: a tick every {} ms", rest.period_ms)
            } else {
                "data mode: the loop never rests".to_string()
            }
        );
    }
    let p = |p: &skind::control_socket::Percentiles| {
        format!("p50 {:.0}  p99 {:.0}  p99.9 {:.0}  max {:.0} us", p.p50, p.p99, p.p999, p.max)
    };
    let _ = writeln!(o, "lateness   {}", p(&s.lateness_us));
    let _ = writeln!(o, "compute    {}", p(&s.compute_us));
    let r = &s.rtde;
    let _ = writeln!(
        o,
        "rtde       {}   program {}   safety {}   {}   {:.0} Hz   prompt sends {}   stale commands zeroed {}   program restarts {}   contended state reads {}   contended command reads {}",
        if r.connected { "connected" } else { "DISCONNECTED" },
        match (r.program_running, r.foreign_program) {
            (true, _) => "running",
            (false, true) => "NOT SKIND'S (left alone; skinctl recover replaces it)",
            (false, false) => "STOPPED",
        },
        r.safety_mode,
        state_age(r.state_age_ms),
        r.frequency_hz,
        r.prompt_sends,
        r.stale_commands,
        r.program_restarts,
        r.contended_reads,
        r.contended_command_reads
    );
    let _ = writeln!(o, "rtde errors {}", rtde_errors_line(r));
    if let Some(rec) = &s.recording {
        let _ = writeln!(o, "recording  {}", recording_line(rec));
    }
    for b in &s.boxes {
        let heard = match b.last_heard_ms {
            Some(ms) if ms < 10_000.0 => format!("heard {ms:.0} ms ago"),
            Some(ms) => format!("heard {:.0} s ago", ms * 1e-3),
            None => "NOT HEARD YET".to_string(),
        };
        let _ = writeln!(
            o,
            "box {:<5}  {heard}  frames {}  records {}  bytes {}  malformed {}  foreign {}  unknown cells {}  unknown records {}  unknown flags {}  gaps {}  drops {} (kernel {})  box overflows {}  keyframes asked {}  mode re-sent {}",
            b.counters.box_id,
            b.counters.frames,
            b.counters.records,
            b.counters.bytes,
            b.counters.malformed_frames,
            b.counters.foreign_sources,
            b.counters.unknown_cells,
            b.counters.unknown_records,
            b.counters.unknown_flags,
            b.counters.sequence_gaps,
            b.counters.queue_drops,
            b.counters.kernel_drops,
            b.counters.box_overflows,
            b.counters.keyframe_requests,
            b.counters.mode_resends
        );
        let _ = writeln!(o, "           records: {}", b.counters.kinds);
        let _ = writeln!(
            o,
            "           sequence: gaps {}, duplicates {}, late {} (applied where newer), out of window {}, resyncs {}, restarts {}, unsolicited acks {}",
            b.counters.sequence_gaps,
            b.counters.duplicates,
            b.counters.reordered,
            b.counters.out_of_window,
            b.counters.resyncs,
            b.counters.restarts,
            b.counters.unsolicited_acks
        );
        let u = &b.setup;
        let _ = writeln!(
            o,
            "           commanded: {} Hz, events when force moves > {} counts, proximity > {} counts",
            u.rate_hz, u.event_delta_force, u.event_delta_proximity
        );
    }
    if !s.threads.is_empty() {
        let t: Vec<String> = s.threads.iter().map(thread_line).collect();
        let _ = writeln!(o, "cpu        {}", t.join("   "));
    }
    o
}

/// The age of the newest robot state, or that there is none yet (robot off, not yet connected).
fn state_age(ms: Option<f64>) -> String {
    match ms {
        Some(ms) => format!("state age {ms:.1} ms"),
        None => "no robot state yet".to_string(),
    }
}

/// `skind-control 0.7 % (FIFO 80, core 1)`: CPU share and the scheduling the kernel reports.
fn thread_line(t: &ThreadCpu) -> String {
    let sched = match (t.fifo_priority, t.core) {
        (Some(p), Some(c)) => format!(" (FIFO {p}, core {c})"),
        (Some(p), None) => format!(" (FIFO {p})"),
        (None, Some(c)) => format!(" (core {c})"),
        (None, None) => String::new(),
    };
    format!("{} {:.1} %{sched}", t.name, t.cpu_percent)
}

/// `3 since start: skin silence 2, stale robot state 1; newest 12 s ago (skin silence)`, or
/// `none since start`.
fn faults_line(s: &StatusReport) -> String {
    let total: u64 = s.faults.iter().map(|f| f.count).sum();
    if total == 0 {
        return "none since start".into();
    }
    let each: Vec<String> = s.faults.iter().map(|f| format!("{} {}", f.reason, f.count)).collect();
    let mut line = format!("{total} since start: {}", each.join(", "));
    if let Some(l) = &s.last_fault {
        let _ = write!(line, "; newest {} ago ({})", ago(l.ago_s), l.reason);
    }
    line
}

/// `12 s`, `3 min`.
fn ago(s: f64) -> String {
    if s < 120.0 { format!("{s:.0} s") } else { format!("{:.0} min", s / 60.0) }
}

/// `/var/log/skind/run.csv   120345 rows   dropped 0`, and the error once writing failed.
fn recording_line(r: &RecordingStatus) -> String {
    let mut line = format!("{}   {} rows   dropped {}", r.path, r.rows, r.dropped);
    if let Some(e) = &r.error {
        let _ = write!(line, "   STOPPED, {} rows unwritten: {e}", r.unwritten);
    }
    line
}

/// `streams lost 1   connect failures 3   upload failures 0   newest 42 s ago: the controller closed the RTDE
/// connection`, or `none since start` when the link has had no error.
fn rtde_errors_line(r: &RtdeStatus) -> String {
    let Some(e) = &r.last_error else { return "none since start".into() };
    format!(
        "streams lost {}   connect failures {}   upload failures {}   newest {} ago: {}",
        r.stream_losses,
        r.connect_failures,
        r.upload_failures,
        ago(e.age_s),
        e.message
    )
}
