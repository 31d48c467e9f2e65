//! An in-process [`ControlHandler`] for tests of the socket and of skinctl: it keeps its state in
//! memory, publishes parameter sets to a real [`ParamsSlot`] and serves noise statistics from a
//! real [`NoiseCollector`] fed by a caller-supplied sample source. It is not the daemon. Built for
//! skind's own tests and with the `test-support` feature (the tools' tests, the fuzzers).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use super::params::{Params, ParamsSlot};
use super::proto::{
    BoxSetupStatus, BoxStatus, CellBaseline, FaultCount, LastFault, LastRtdeError, Percentiles, RequestCounters,
    RestStatus, RtdeStatus, StatusReport, ThreadCpu,
};
use super::server::ControlHandler;
use crate::calibration::NoiseCollector;
use crate::calibration::NoiseReport;
use crate::config::FusionReach;
use crate::control::behaviour::Preset;
use crate::pipeline::accept::counters::{BoxCountersSnapshot, RecordKinds};
use crate::skin::SkinMode;

/// Feeds the collector; called once per `noise_fetch` while collecting, with the fetch number.
/// Returns the seconds of samples it added.
pub type Feeder = Box<dyn FnMut(&mut NoiseCollector, u64) -> f64 + Send>;

struct Noise {
    collector: NoiseCollector,
    feeder: Option<Feeder>,
    fetches: u64,
    elapsed_s: f64,
}

pub struct MockHandler {
    pub slot: Arc<ParamsSlot>,
    pub mode: Mutex<SkinMode>,
    pub behaviour: Mutex<Preset>,
    pub faulted: Mutex<Option<String>>,
    pub collecting: AtomicBool,
    pub baselines: Mutex<Vec<CellBaseline>>,
    /// Every mutating call, in order (`set_mode event`, `noise_start`, ...).
    pub calls: Mutex<Vec<String>>,
    /// What the cells (unit scales) can report; `set_params` refuses thresholds above, as the daemon.
    pub reach: Option<FusionReach>,
    noise: Mutex<Noise>,
}

impl MockHandler {
    pub fn new(params: Params, cell_ids: &[u16], feeder: Option<Feeder>) -> Self {
        Self {
            slot: Arc::new(ParamsSlot::new(params)),
            mode: Mutex::new(SkinMode::Data),
            behaviour: Mutex::new(Preset::Reactive),
            faulted: Mutex::new(None),
            collecting: AtomicBool::new(false),
            baselines: Mutex::new(Vec::new()),
            calls: Mutex::new(Vec::new()),
            reach: FusionReach::of_scales(cell_ids.iter().map(|_| [1.0; 4])),
            noise: Mutex::new(Noise { collector: NoiseCollector::new(cell_ids), feeder, fetches: 0, elapsed_s: 0.0 }),
        }
    }

    fn log(&self, s: String) {
        self.calls.lock().unwrap_or_else(|e| e.into_inner()).push(s);
    }

    pub fn calls(&self) -> Vec<String> {
        self.calls.lock().unwrap_or_else(|e| e.into_inner()).clone()
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl ControlHandler for MockHandler {
    fn status(&self) -> StatusReport {
        let faulted = lock(&self.faulted).clone();
        StatusReport {
            state: if faulted.is_some() { "faulted".into() } else { "active".into() },
            reason: faulted,
            mode: *lock(&self.mode),
            behaviour: *lock(&self.behaviour),
            uptime_s: 12.5,
            cells_total: lock(&self.noise).collector.cells() as u32,
            cells_active: 3,
            cells_silent: 0,
            stale_records: 0,
            ticks: 6250,
            overruns: 1,
            lateness_us: Percentiles { p50: 31.0, p99: 48.0, p999: 210.0, max: 950.0 },
            compute_us: Percentiles { p50: 12.0, p99: 20.0, p999: 41.0, max: 77.0 },
            compute_total_us: 75_000.0,
            boxes: vec![BoxStatus {
                counters: BoxCountersSnapshot {
                    box_id: 1,
                    frames: 1000,
                    records: 25300,
                    bytes: 404800,
                    kinds: RecordKinds { data: 25290, heartbeats: 10, ..RecordKinds::default() },
                    ..BoxCountersSnapshot::default()
                },
                last_heard_ms: Some(3.0),
                setup: BoxSetupStatus { rate_hz: 250, event_delta_force: 5, event_delta_proximity: 96 },
            }],
            threads: vec![
                ThreadCpu { name: "skind".into(), cpu_percent: 1.25, ..ThreadCpu::default() },
                ThreadCpu { name: "skind-control".into(), cpu_percent: 2.5, fifo_priority: Some(80), core: Some(1) },
            ],
            rtde: RtdeStatus {
                connected: true,
                program_running: true,
                foreign_program: false,
                safety_mode: "normal".into(),
                state_age_ms: Some(1.2),
                frequency_hz: 500.0,
                prompt_sends: 7,
                stale_commands: 0,
                program_restarts: 0,
                upload_failures: 0,
                contended_reads: 0,
                contended_command_reads: 0,
                stream_losses: 1,
                connect_failures: 3,
                last_error: Some(LastRtdeError {
                    message: "the controller closed the RTDE connection".into(),
                    age_s: 42.0,
                }),
            },
            rest: RestStatus { resting: false, rests: 4, woken: 3, link_exchanges: 120, period_ms: 20 },
            params_version: self.slot.version(),
            faults: vec![
                FaultCount { reason: "skin silence".into(), count: 2 },
                FaultCount { reason: "stale robot state".into(), count: 1 },
            ],
            last_fault: Some(LastFault { reason: "skin silence".into(), ago_s: 12.5 }),
            // The dispatcher fills it in.
            control_socket: RequestCounters::default(),
            recording: None,
        }
    }

    fn params(&self) -> Params {
        self.slot.load().1
    }

    fn set_params(&self, params: Params) -> Result<u64, String> {
        params.validate_within(self.reach.as_ref())?;
        self.log("set_params".into());
        Ok(self.slot.publish(params))
    }

    fn set_mode(&self, mode: SkinMode) -> Result<(), String> {
        self.log(format!("set_mode {mode:?}"));
        *lock(&self.mode) = mode;
        Ok(())
    }

    fn set_behaviour(&self, behaviour: Preset) -> Result<(), String> {
        self.log(format!("set_behaviour {}", behaviour.name()));
        *lock(&self.behaviour) = behaviour;
        Ok(())
    }

    fn recover(&self) -> Result<String, String> {
        self.log("recover".into());
        match lock(&self.faulted).take() {
            Some(reason) => Ok(format!("recovering from: {reason}")),
            None => Err("not faulted".into()),
        }
    }

    fn noise_start(&self) -> Result<(), String> {
        self.log("noise_start".into());
        if *lock(&self.mode) != SkinMode::Data {
            return Err("noise statistics need data mode (event mode sends only changes)".into());
        }
        let mut n = lock(&self.noise);
        n.collector.reset();
        n.fetches = 0;
        n.elapsed_s = 0.0;
        self.collecting.store(true, Ordering::SeqCst);
        Ok(())
    }

    fn noise_stop(&self) -> Result<(), String> {
        self.log("noise_stop".into());
        self.collecting.store(false, Ordering::SeqCst);
        Ok(())
    }

    fn noise_report(&self, histograms: bool) -> Result<NoiseReport, String> {
        let collecting = self.collecting.load(Ordering::SeqCst);
        let mut guard = lock(&self.noise);
        let n = &mut *guard;
        if collecting {
            n.fetches += 1;
            if let Some(f) = n.feeder.as_mut() {
                n.elapsed_s += f(&mut n.collector, n.fetches);
            }
        }
        Ok(n.collector.report(collecting, n.elapsed_s, histograms))
    }

    fn set_baselines(&self, cells: &[CellBaseline]) -> Result<(), String> {
        self.log(format!("set_baselines {}", cells.len()));
        lock(&self.baselines).extend_from_slice(cells);
        Ok(())
    }

    fn set_event_deltas(&self, force: u16, proximity: u16) -> Result<String, String> {
        self.log(format!("set_event_deltas {force} {proximity}"));
        Ok(format!("force > {force}, proximity > {proximity} counts"))
    }
}
