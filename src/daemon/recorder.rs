//! The recorder (`skind --record FILE`): the control thread's per-tick trace written to a CSV
//! file, off the real-time path (docs/runtime.md, "Recording a run").
//!
//! The control thread pushes one [`TraceSample`] per tick into a bounded queue (wait-free; a
//! full queue drops the sample and counts it). This thread wakes every [`DRAIN_INTERVAL`], drains
//! the queue, writes the rows it keeps (every tick, or one per `interval`) and flushes, so a
//! reader following the file lags by at most that interval and a crash loses no more. A write
//! error (disk full, file system gone) stops the writing, not the daemon: the error is logged
//! and shown in `skinctl status`, and the samples drained after it are counted as unwritten.

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use super::control::TraceSample;
use crate::pipeline::supervisor::SupervisorState;
use crate::runtime::queue::{QueueCounters, RecordConsumer};
use crate::skin::SkinMode;

/// How often the recorder drains the queue and flushes the file.
pub const DRAIN_INTERVAL: Duration = Duration::from_millis(100);

/// Trace queue slots when recording: 16384 ticks, 33 s at 500 Hz, for the file to stall before
/// a sample is dropped.
pub const RECORD_QUEUE_CAPACITY: usize = 1 << 14;

/// The recorder thread's stack.
const RECORDER_STACK_BYTES: usize = 256 * 1024;

/// What to record.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordOptions {
    pub path: PathBuf,
    /// Keep one row per interval (zero: every tick).
    pub interval: Duration,
}

/// What the recorder has done, for the status (shared with the control socket).
#[derive(Debug)]
pub struct RecorderStats {
    pub path: PathBuf,
    rows: AtomicU64,
    unwritten: AtomicU64,
    error: Mutex<Option<String>>,
    queue: Arc<QueueCounters>,
}

impl RecorderStats {
    /// Rows written to the file.
    pub fn rows(&self) -> u64 {
        self.rows.load(Ordering::Relaxed)
    }
    /// Samples the control thread could not queue (the recorder fell 16384 ticks behind).
    pub fn dropped(&self) -> u64 {
        self.queue.dropped()
    }
    /// Samples kept for the file but not written because writing had failed.
    pub fn unwritten(&self) -> u64 {
        self.unwritten.load(Ordering::Relaxed)
    }
    /// The write error that stopped the recording, if any.
    pub fn error(&self) -> Option<String> {
        self.error.lock().ok().and_then(|e| e.clone())
    }
}

/// The header and the constants every row needs.
#[derive(Debug, Clone)]
pub struct RowFormat {
    /// Cell id of each row of the cell table (for `fz_cell`).
    pub cell_ids: Vec<u16>,
    /// Monotonic time of the daemon's start [ns] (`t_s` counts from it) and the wall clock's
    /// reading then [s since the Unix epoch] (`unix_s`).
    pub started_ns: u64,
    pub started_unix_s: f64,
}

impl RowFormat {
    /// The wall clock at `started_ns` is the wall clock now less the monotonic time since then:
    /// the format is made after the start has opened its sockets and files.
    pub fn new(cell_ids: Vec<u16>, started_ns: u64) -> Self {
        let wall = SystemTime::now().duration_since(UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64());
        let since_start_s = crate::runtime::rt::monotonic_ns().saturating_sub(started_ns) as f64 * 1e-9;
        Self { cell_ids, started_ns, started_unix_s: wall - since_start_s }
    }

    /// The CSV header line.
    pub fn write_header(&self, w: &mut impl Write) -> io::Result<()> {
        write!(w, "t_s,unix_s,state,fault,mode,active_cells,fz_max_n,fz_cell")?;
        for name in ["q", "qd", "qd_cmd", "tau_skin", "tau_sum"] {
            for j in 1..=6 {
                write!(w, ",{name}{j}")?;
            }
        }
        writeln!(w)
    }

    /// One row: times in s, joint angles [rad] and velocities [rad/s] to 1e-6, forces [N] and
    /// torques [Nm] to 1e-4; empty fields where the tick had no robot state or no pressed cell.
    pub fn write_row(&self, w: &mut impl Write, s: &TraceSample) -> io::Result<()> {
        let t = s.t_ns.saturating_sub(self.started_ns) as f64 * 1e-9;
        let fault = match s.state {
            SupervisorState::Faulted(r) => r.as_str(),
            _ => "",
        };
        let mode = match s.mode {
            SkinMode::Data => "data",
            SkinMode::Event => "event",
        };
        write!(
            w,
            "{t:.6},{:.6},{},{fault},{mode},{},{:.4},",
            self.started_unix_s + t,
            s.state.name(),
            s.active_cells,
            s.fz_max
        )?;
        if s.fz_max > 0.0 {
            if let Some(id) = self.cell_ids.get(s.fz_cell) {
                write!(w, "{id}")?;
            }
        }
        for (values, digits) in [(&s.q, 6), (&s.qd, 6), (&s.qd_cmd, 6), (&s.tau_skin, 4), (&s.tau_sum, 4)] {
            for v in values {
                if v.is_finite() {
                    write!(w, ",{v:.digits$}")?;
                } else {
                    w.write_all(b",")?;
                }
            }
        }
        writeln!(w)
    }
}

/// Keeps one sample per interval, rounded up to whole control periods (every sample for an
/// interval of at most one period).
#[derive(Debug, Clone, Copy)]
struct Decimator {
    /// The interval asked for, rounded up to a multiple of the period [ns]; 0 keeps every tick.
    interval_ns: u64,
    /// Half a control period [ns]: ticks wake a little early or late.
    slack_ns: u64,
    last_ns: Option<u64>,
}

impl Decimator {
    /// One row per `interval_ns` at ticks every `period_ns`. The interval is rounded up to whole
    /// periods (3 ms at a 2 ms period keeps a row every 4 ms, never every tick) and a tick within
    /// half a period of it counts, so wake-up jitter below half a period neither drops nor adds a
    /// row.
    fn new(interval_ns: u64, period_ns: u64) -> Self {
        let period_ns = period_ns.max(1);
        let interval_ns =
            if interval_ns <= period_ns { 0 } else { interval_ns.div_ceil(period_ns).saturating_mul(period_ns) };
        Self { interval_ns, slack_ns: period_ns / 2, last_ns: None }
    }

    fn keep(&mut self, t_ns: u64) -> bool {
        let due = match self.last_ns {
            None => true,
            Some(_) if self.interval_ns == 0 => true,
            Some(last) => t_ns.saturating_sub(last).saturating_add(self.slack_ns) > self.interval_ns,
        };
        if due {
            self.last_ns = Some(t_ns);
        }
        due
    }
}

fn nanos(d: Duration) -> u64 {
    d.as_nanos().min(u128::from(u64::MAX)) as u64
}

/// The file, created before anything starts so that a bad path stops the daemon at once.
pub struct RecordFile {
    path: PathBuf,
    file: BufWriter<File>,
    interval: Duration,
}

impl RecordFile {
    /// Creates (or truncates) the file; for a directory, a new file in it named after the start
    /// time, `skind-20261214T093000Z.csv`, so that a restarted service keeps the run before.
    pub fn create(opts: &RecordOptions) -> Result<Self, String> {
        let (path, file) = if opts.path.is_dir() {
            let unix_s = SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_secs());
            new_file_in(&opts.path, &utc_stamp(unix_s))?
        } else {
            let file = File::create(&opts.path).map_err(|e| format!("cannot create {}: {e}", opts.path.display()))?;
            (opts.path.clone(), file)
        };
        Ok(Self { path, file: BufWriter::with_capacity(1 << 16, file), interval: opts.interval })
    }

    pub fn path(&self) -> &std::path::Path {
        &self.path
    }

    /// Writes the header and starts the recorder thread on `trace`, whose samples come once per
    /// control period `period` (`[runtime] period_us`).
    pub fn start(
        self,
        trace: RecordConsumer<TraceSample>,
        format: RowFormat,
        period: Duration,
    ) -> Result<Recorder, String> {
        let stats = Arc::new(RecorderStats {
            path: self.path.clone(),
            rows: AtomicU64::new(0),
            unwritten: AtomicU64::new(0),
            error: Mutex::new(None),
            queue: trace.counters(),
        });
        let stop = Arc::new(AtomicBool::new(false));
        let mut writer = Writer {
            file: self.file,
            format,
            trace,
            decimator: Decimator::new(nanos(self.interval), nanos(period)),
            stats: stats.clone(),
            failed: false,
        };
        let thread = {
            let stop = stop.clone();
            std::thread::Builder::new()
                .name("skind-recorder".into())
                // Under mlockall(MCL_FUTURE) a thread's whole stack is resident: formatting rows
                // needs little of the default 2 MiB.
                .stack_size(RECORDER_STACK_BYTES)
                .spawn(move || {
                    writer.header();
                    loop {
                        let last = stop.load(Ordering::Acquire);
                        writer.drain();
                        if last {
                            break;
                        }
                        std::thread::park_timeout(DRAIN_INTERVAL);
                    }
                })
                .map_err(|e| format!("cannot start the recorder thread: {e}"))?
        };
        tracing::info!(path = %self.path.display(), every_ms = self.interval.as_millis() as u64, "recording the control loop's trace (every_ms 0: every tick)");
        Ok(Recorder { thread: Some(thread), stop, stats })
    }
}

/// `dir/skind-STAMP.csv`, or `skind-STAMP-2.csv` ... when a start in the same second took it.
fn new_file_in(dir: &std::path::Path, stamp: &str) -> Result<(PathBuf, File), String> {
    for n in 1..100 {
        let name = if n == 1 { format!("skind-{stamp}.csv") } else { format!("skind-{stamp}-{n}.csv") };
        let path = dir.join(name);
        match File::options().write(true).create_new(true).open(&path) {
            Ok(f) => return Ok((path, f)),
            Err(e) if e.kind() == io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(format!("cannot create {}: {e}", path.display())),
        }
    }
    Err(format!("cannot create a recording in {}: 99 files of this second exist", dir.display()))
}

/// `20261214T093000Z` for a time in s since the Unix epoch (UTC; the civil-from-days rule of
/// the proleptic Gregorian calendar).
fn utc_stamp(unix_s: u64) -> String {
    let days = (unix_s / 86_400) as i64;
    let secs = unix_s % 86_400;
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!("{year:04}{month:02}{day:02}T{:02}{:02}{:02}Z", secs / 3600, secs / 60 % 60, secs % 60)
}

struct Writer {
    file: BufWriter<File>,
    format: RowFormat,
    trace: RecordConsumer<TraceSample>,
    decimator: Decimator,
    stats: Arc<RecorderStats>,
    failed: bool,
}

impl Writer {
    fn header(&mut self) {
        let r = self.format.write_header(&mut self.file).and_then(|_| self.file.flush());
        self.check(r);
    }

    /// Everything queued so far, then a flush.
    fn drain(&mut self) {
        let mut result = Ok(());
        let mut written = 0u64;
        let mut unwritten = 0u64;
        let Self { file, format, trace, decimator, failed, .. } = self;
        trace.drain(usize::MAX, |s| {
            if !decimator.keep(s.t_ns) {
                return;
            }
            if *failed || result.is_err() {
                unwritten += 1;
                return;
            }
            match format.write_row(file, &s) {
                Ok(()) => written += 1,
                Err(e) => {
                    unwritten += 1;
                    result = Err(e);
                }
            }
        });
        if result.is_ok() && !*failed {
            result = file.flush();
        }
        if result.is_err() {
            // A row counts as written once its batch is flushed; a failed batch counts as
            // unwritten (part of it may have reached the file).
            unwritten += written;
            written = 0;
        }
        self.stats.rows.fetch_add(written, Ordering::Relaxed);
        self.stats.unwritten.fetch_add(unwritten, Ordering::Relaxed);
        self.check(result);
    }

    fn check(&mut self, result: io::Result<()>) {
        if let Err(e) = result {
            if !self.failed {
                self.failed = true;
                let message = format!("writing {} failed: {e}; recording stopped", self.stats.path.display());
                tracing::error!("{message}");
                if let Ok(mut slot) = self.stats.error.lock() {
                    *slot = Some(message);
                }
            }
        }
    }
}

/// The running recorder.
pub struct Recorder {
    thread: Option<JoinHandle<()>>,
    stop: Arc<AtomicBool>,
    pub stats: Arc<RecorderStats>,
}

impl Recorder {
    /// Writes what is still queued, flushes and ends the thread (call after the control thread
    /// has stopped, so nothing is left behind).
    pub fn finish(self) -> Arc<RecorderStats> {
        self.stats.clone()
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            t.thread().unpark();
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::fault::FaultReason;
    use crate::runtime::queue::record_queue;

    /// The control period of the recorder tests.
    const PERIOD: Duration = Duration::from_millis(2);

    fn sample(t_ms: u64) -> TraceSample {
        TraceSample {
            t_ns: 5_000_000_000 + t_ms * 1_000_000,
            fz_max: 0.0,
            fz_cell: 0,
            fz_terms: [0.0; 2],
            active_cells: 0,
            tau_skin: [0.0; 6],
            tau_sum: [0.0; 6],
            qd_cmd: [0.0; 6],
            q: [0.1, -1.2, 1.4, -1.8, -1.57, 0.0],
            qd: [0.0; 6],
            state: SupervisorState::Active,
            mode: SkinMode::Event,
        }
    }

    fn format() -> RowFormat {
        RowFormat { cell_ids: vec![10, 11, 12], started_ns: 5_000_000_000, started_unix_s: 1_800_000_000.0 }
    }

    fn fields(row: &str) -> Vec<String> {
        row.trim_end().split(',').map(str::to_string).collect()
    }

    fn temp(name: &str) -> PathBuf {
        std::env::temp_dir().join(format!("skind-recorder-{}-{name}.csv", std::process::id()))
    }

    /// `unix_s` is the wall clock at the tick's instant, however long after the daemon's start
    /// the format is made (the start opens sockets and files first: tens of ms on a loaded PC).
    #[test]
    fn unix_s_is_the_wall_clock_at_the_ticks_instant() {
        let now_ns = crate::runtime::rt::monotonic_ns();
        let f = RowFormat::new(vec![10], now_ns - 2_000_000_000);
        let mut s = sample(0);
        s.t_ns = now_ns;
        let mut row = Vec::new();
        f.write_row(&mut row, &s).unwrap();
        let unix_s: f64 = fields(std::str::from_utf8(&row).unwrap())[1].parse().unwrap();
        let wall = SystemTime::now().duration_since(UNIX_EPOCH).unwrap().as_secs_f64();
        assert!((unix_s - wall).abs() < 0.05, "unix_s {unix_s:.6}, the wall clock {wall:.6}");
    }

    #[test]
    fn a_row_has_one_field_per_header_column_with_the_values_in_si_units() {
        let f = format();
        let mut header = Vec::new();
        f.write_header(&mut header).unwrap();
        let header = fields(std::str::from_utf8(&header).unwrap());
        assert_eq!(header.len(), 8 + 5 * 6);
        assert_eq!(&header[..3], ["t_s", "unix_s", "state"]);
        assert_eq!(header[8], "q1");
        assert_eq!(header[37], "tau_sum6");

        let mut s = sample(1500);
        s.fz_max = 3.25;
        s.fz_cell = 2;
        s.active_cells = 4;
        s.qd_cmd[1] = -0.0123456;
        s.tau_skin[2] = 1.5;
        s.state = SupervisorState::Faulted(FaultReason::StaleRobotState);
        let mut row = Vec::new();
        f.write_row(&mut row, &s).unwrap();
        let row = fields(std::str::from_utf8(&row).unwrap());
        assert_eq!(row.len(), header.len());
        let col = |name: &str| row[header.iter().position(|h| h == name).unwrap()].clone();
        assert_eq!(col("t_s"), "1.500000");
        assert_eq!(col("unix_s"), "1800000001.500000");
        assert_eq!(col("state"), "faulted");
        assert_eq!(col("fault"), "stale robot state");
        assert_eq!(col("mode"), "event");
        assert_eq!(col("active_cells"), "4");
        assert_eq!(col("fz_max_n"), "3.2500");
        assert_eq!(col("fz_cell"), "12", "the cell's id, not its row");
        assert_eq!(col("q2"), "-1.200000");
        assert_eq!(col("qd_cmd2"), "-0.012346");
        assert_eq!(col("tau_skin3"), "1.5000");
    }

    #[test]
    fn a_tick_without_robot_state_or_touch_leaves_those_fields_empty() {
        let mut s = sample(0);
        s.q = [f64::NAN; 6];
        s.qd = [f64::NAN; 6];
        let mut row = Vec::new();
        format().write_row(&mut row, &s).unwrap();
        let row = fields(std::str::from_utf8(&row).unwrap());
        assert_eq!(row.len(), 38);
        assert_eq!(row[7], "", "no pressed cell");
        assert!(row[8..20].iter().all(String::is_empty), "{row:?}");
        assert_eq!(row[20], "0.000000", "the command is still there");
    }

    #[test]
    fn an_interval_keeps_one_tick_per_interval_despite_wake_up_jitter() {
        let mut d = Decimator::new(10_000_000, 2_000_000);
        // 2 ms ticks, each 0.3 ms early or late.
        let kept: Vec<u64> =
            (0..50u64).map(|k| k * 2_000_000 + if k % 2 == 0 { 300_000 } else { 0 }).filter(|&t| d.keep(t)).collect();
        assert_eq!(kept.len(), 10, "{kept:?}");
        assert!(kept.windows(2).all(|w| (w[1] - w[0]).abs_diff(10_000_000) <= 300_000), "{kept:?}");
        let mut every = Decimator::new(0, 2_000_000);
        assert!((0..20u64).all(|k| every.keep(k * 2_000_000)));
    }

    /// `--record-every-ms 3` or `5` at the 2 ms control period: one row per 4 or 6 ms (the
    /// interval rounded up to whole periods), even with ticks 0.3 ms early or late; never every
    /// tick, never rows closer than the interval asked for.
    #[test]
    fn an_interval_longer_than_the_period_never_keeps_every_tick() {
        for (interval_ms, gap_ms) in [(3u64, 4u64), (5, 6), (4, 4)] {
            let mut d = Decimator::new(interval_ms * 1_000_000, 2_000_000);
            let kept: Vec<u64> = (0..300u64)
                .map(|k| k * 2_000_000 + if k % 2 == 0 { 300_000 } else { 0 })
                .filter(|&t| d.keep(t))
                .collect();
            assert_eq!(kept.len() as u64, 600 / gap_ms, "--record-every-ms {interval_ms}: {kept:?}");
            assert!(
                kept.windows(2).all(|w| (w[1] - w[0]).abs_diff(gap_ms * 1_000_000) <= 300_000),
                "--record-every-ms {interval_ms}: {kept:?}"
            );
        }
    }

    /// An interval of at most one period keeps every tick, even a tick that wakes early.
    #[test]
    fn an_interval_of_at_most_one_period_keeps_every_tick() {
        for interval_ns in [1_000_000, 2_000_000] {
            let mut d = Decimator::new(interval_ns, 2_000_000);
            assert!((0..50u64).all(|k| d.keep(k * 2_000_000 + if k % 2 == 0 { 300_000 } else { 0 })));
        }
    }

    #[test]
    fn the_recorder_writes_every_queued_tick_and_counts_the_ones_the_queue_dropped() {
        let path = temp("all");
        let (mut tx, rx) = record_queue::<TraceSample>(64);
        let file = RecordFile::create(&RecordOptions { path: path.clone(), interval: Duration::ZERO }).unwrap();
        // 100 ticks into a 64-slot queue before the recorder runs: 36 dropped.
        for k in 0..100 {
            tx.push(sample(2 * k));
        }
        let recorder = file.start(rx, format(), PERIOD).unwrap();
        for k in 100..150 {
            while tx.free() == 0 {
                std::thread::yield_now();
            }
            assert!(tx.push(sample(2 * k)));
        }
        let stats = recorder.finish();
        let text = std::fs::read_to_string(&path).unwrap();
        let _ = std::fs::remove_file(&path);
        let lines: Vec<&str> = text.lines().collect();
        assert!(lines[0].starts_with("t_s,unix_s,state"));
        assert_eq!(lines.len(), 1 + 64 + 50);
        assert_eq!((stats.rows(), stats.dropped(), stats.unwritten(), stats.error()), (114, 36, 0, None));
        assert!(lines[1].starts_with("0.000000,"), "{}", lines[1]);
        assert!(lines.last().unwrap().starts_with("0.298000,"), "{}", lines.last().unwrap());
    }

    #[test]
    fn a_full_disk_stops_the_recording_with_the_error_and_counts_what_was_not_written() {
        // /dev/full: every write fails with ENOSPC.
        let (mut tx, rx) = record_queue::<TraceSample>(64);
        let file = RecordFile::create(&RecordOptions { path: "/dev/full".into(), interval: Duration::ZERO }).unwrap();
        for k in 0..40 {
            tx.push(sample(2 * k));
        }
        let stats = file.start(rx, format(), PERIOD).unwrap().finish();
        assert_eq!(stats.rows(), 0);
        assert_eq!(stats.unwritten(), 40);
        let e = stats.error().expect("the error is kept");
        assert!(e.contains("/dev/full") && e.contains("recording stopped"), "{e}");
    }

    #[test]
    fn utc_stamps_follow_the_calendar() {
        assert_eq!(utc_stamp(0), "19700101T000000Z");
        assert_eq!(utc_stamp(951_782_400), "20000229T000000Z");
        assert_eq!(utc_stamp(1_796_549_399), "20261206T092959Z");
        assert_eq!(utc_stamp(4_107_542_400), "21000301T000000Z");
    }

    #[test]
    fn a_directory_gets_a_new_file_per_start() {
        let dir = std::env::temp_dir().join(format!("skind-recorder-dir-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let opts = RecordOptions { path: dir.clone(), interval: Duration::ZERO };
        let a = RecordFile::create(&opts).unwrap().path().to_path_buf();
        let b = RecordFile::create(&opts).unwrap().path().to_path_buf();
        let _ = std::fs::remove_dir_all(&dir);
        assert_ne!(a, b, "the second start in the same second does not overwrite the first");
        for p in [&a, &b] {
            assert_eq!(p.parent(), Some(dir.as_path()));
            let name = p.file_name().unwrap().to_string_lossy();
            assert!(name.starts_with("skind-20") && name.ends_with(".csv"), "{name}");
        }
    }

    #[test]
    fn a_path_that_cannot_be_created_is_refused_with_the_path() {
        let e =
            RecordFile::create(&RecordOptions { path: "/nonexistent-dir/run.csv".into(), interval: Duration::ZERO })
                .err()
                .expect("refused");
        assert!(e.contains("/nonexistent-dir/run.csv"), "{e}");
    }
}
