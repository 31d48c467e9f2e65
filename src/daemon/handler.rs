//! The daemon's side of the control socket: status assembled from the control thread's
//! published snapshot and the counters, requests handed to the control thread at a tick
//! boundary. Nothing here touches the control thread's memory directly.

use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};

use crossbeam_channel::Sender;

use super::command_log::BoxRequest;
use super::control::ControlRequest;
use super::{Shared, cpu};
use crate::calibration::NoiseReport;
use crate::config::FusionReach;
use crate::control::behaviour::Preset;
use crate::control_socket::{
    BoxSetupStatus, BoxStatus, CellBaseline, ControlHandler, FaultCount, LastFault, LastRtdeError, Params, Percentiles,
    RecordingStatus, RequestCounters, RestStatus, RtdeStatus, StatusReport, ThreadCpu,
};
use crate::pipeline::PipelineStatus;
use crate::runtime::histogram::LatencySummary;
use crate::runtime::rt::monotonic_ns;
use crate::runtime::slot::SlotReader;
use crate::skin::SkinMode;

pub struct DaemonHandler {
    pub shared: Arc<Shared>,
    pub status: Mutex<SlotReader<PipelineStatus>>,
    pub requests: Sender<ControlRequest>,
    /// Rung after each request: a resting control loop takes it at once.
    pub doorbell: Arc<crate::runtime::doorbell::Doorbell>,
    pub cpu: Mutex<cpu::CpuSampler>,
    /// The largest F_c and F_p the cell table can report: `set_params` refuses thresholds above.
    pub reach: Option<FusionReach>,
}

fn percentiles(s: &LatencySummary) -> Percentiles {
    let us = |ns: u64| ns as f64 / 1000.0;
    Percentiles { p50: us(s.p50_ns), p99: us(s.p99_ns), p999: us(s.p999_ns), max: us(s.max_ns) }
}

fn safety_name(mode: u64) -> &'static str {
    match mode {
        1 => "normal",
        2 => "reduced",
        3 => "protective stop",
        4 => "recovery",
        5 => "safeguard stop",
        6 => "system emergency stop",
        7 => "robot emergency stop",
        8 => "violation",
        9 => "fault",
        _ => "unknown",
    }
}

impl DaemonHandler {
    fn request(&self, r: ControlRequest) -> Result<(), String> {
        self.requests.try_send(r).map_err(|e| format!("the control thread does not take requests: {e}"))?;
        self.doorbell.ring();
        Ok(())
    }

    /// The newest published pipeline snapshot.
    pub fn pipeline_status(&self) -> Option<PipelineStatus> {
        self.status.lock().ok()?.read().ok().map(|s| s.value)
    }
}

/// Nanoseconds as seconds to the microsecond, without float noise digits in the JSON (an integer
/// divided by a power of ten is the nearest float to the decimal: 12.503212, not
/// 12.503212000000001).
fn seconds_us(ns: u64) -> f64 {
    (ns / 1000) as f64 / 1e6
}

impl ControlHandler for DaemonHandler {
    fn status(&self) -> StatusReport {
        let sh = &self.shared;
        let p = self.pipeline_status();
        let loop_snap = sh.loop_stats.snapshot();
        let now = monotonic_ns();
        let threads = self.cpu.lock().map(|mut c| c.sample()).unwrap_or_default();
        StatusReport {
            state: p.map_or("starting", |p| p.state.name()).to_string(),
            reason: p.and_then(|p| p.reason_text()),
            mode: p.map_or(sh.initial_mode, |p| p.mode),
            behaviour: p.map_or(sh.initial_preset, |p| p.preset),
            uptime_s: seconds_us(now.saturating_sub(sh.started_ns)),
            cells_total: sh.cells as u32,
            cells_active: p.map_or(0, |p| p.torque.active_cells as u32),
            cells_silent: p.map_or(0, |p| p.silent_cells as u32),
            stale_records: p.map_or(0, |p| p.skin.stale_records),
            ticks: loop_snap.ticks,
            overruns: loop_snap.overruns,
            lateness_us: percentiles(&loop_snap.lateness),
            compute_us: percentiles(&loop_snap.compute),
            compute_total_us: (loop_snap.compute_total_ns / 1000) as f64,
            boxes: sh
                .boxes
                .iter()
                .map(|b| {
                    let s = b.counters.snapshot(b.id);
                    BoxStatus {
                        counters: s,
                        // Whole microseconds: a float of the nanosecond difference carries noise
                        // digits (2.9649319999999997).
                        last_heard_ms: (s.last_frame_ns > 0)
                            .then(|| (now.saturating_sub(s.last_frame_ns) / 1000) as f64 / 1000.0),
                        setup: {
                            let u = b.commander.setup();
                            BoxSetupStatus {
                                rate_hz: u.rate_hz,
                                event_delta_force: u.delta_force,
                                event_delta_proximity: u.delta_proximity,
                            }
                        },
                    }
                })
                .collect(),
            threads: threads
                .into_iter()
                .map(|t| ThreadCpu {
                    name: t.name,
                    cpu_percent: t.cpu_percent,
                    fifo_priority: t.fifo_priority,
                    core: t.core,
                })
                .collect(),
            rtde: RtdeStatus {
                connected: sh.link.connected.load(Ordering::Relaxed),
                program_running: sh.link.playing.load(Ordering::Relaxed),
                foreign_program: sh.link.foreign_program.load(Ordering::Relaxed),
                safety_mode: safety_name(sh.link.safety_mode.load(Ordering::Relaxed)).to_string(),
                state_age_ms: sh.robot_age_ms(now),
                frequency_hz: sh.link.frequency_mhz.load(Ordering::Relaxed) as f64 / 1000.0,
                prompt_sends: sh.link.prompt_sends.load(Ordering::Relaxed),
                stale_commands: sh.link.stale_commands.load(Ordering::Relaxed),
                program_restarts: sh.link.program_restarts.load(Ordering::Relaxed),
                upload_failures: sh.link.upload_failures.load(Ordering::Relaxed),
                contended_reads: sh.link.contended_reads.load(Ordering::Relaxed),
                contended_command_reads: sh.link.contended_command_reads.load(Ordering::Relaxed),
                stream_losses: sh.link.stream_losses.load(Ordering::Relaxed),
                connect_failures: sh.link.connect_failures.load(Ordering::Relaxed),
                last_error: sh
                    .link
                    .last_error()
                    .map(|(age, message)| LastRtdeError { message, age_s: seconds_us(age.as_nanos() as u64) }),
            },
            rest: RestStatus {
                resting: p.is_some_and(|p| p.resting),
                rests: p.map_or(0, |p| p.rests),
                woken: loop_snap.woken,
                link_exchanges: sh.link.rest_exchanges.load(Ordering::Relaxed),
                period_ms: sh.rest_period_ms,
            },
            params_version: sh.params.version(),
            faults: p
                .iter()
                .flat_map(|p| p.faults.counts())
                .map(|(r, count)| FaultCount { reason: r.as_str().to_string(), count })
                .collect(),
            last_fault: p.and_then(|p| p.faults.newest()).map(|(r, at_ns)| LastFault {
                reason: r.as_str().to_string(),
                ago_s: seconds_us(now.saturating_sub(at_ns)),
            }),
            // The dispatcher fills it in.
            control_socket: RequestCounters::default(),
            recording: sh.recorder.as_ref().map(|r| RecordingStatus {
                path: r.path.display().to_string(),
                rows: r.rows(),
                dropped: r.dropped(),
                unwritten: r.unwritten(),
                error: r.error(),
            }),
        }
    }

    fn params(&self) -> Params {
        self.shared.params.load().1
    }

    fn set_params(&self, params: Params) -> Result<u64, String> {
        params.validate_within(self.reach.as_ref())?;
        Ok(self.shared.params.publish(params))
    }

    fn set_mode(&self, mode: SkinMode) -> Result<(), String> {
        self.request(ControlRequest::SetMode(mode))?;
        for b in &self.shared.boxes {
            let commander = b.commander.clone();
            tokio::spawn(async move {
                let result = commander.set_mode(mode).await;
                commander.report(BoxRequest::Mode(mode), &result);
            });
        }
        Ok(())
    }

    fn set_event_deltas(&self, force: u16, proximity: u16) -> Result<String, String> {
        for b in &self.shared.boxes {
            let commander = b.commander.clone();
            tokio::spawn(async move {
                let result = commander.set_event_deltas(force, proximity).await;
                commander.report(BoxRequest::EventDeltas { force, proximity }, &result);
            });
        }
        Ok(format!(
            "event thresholds force > {force}, proximity > {proximity} counts sent to {} box(es); \
             they go with every set-up from now on",
            self.shared.boxes.len()
        ))
    }

    fn set_behaviour(&self, behaviour: Preset) -> Result<(), String> {
        self.request(ControlRequest::SetPreset(behaviour))?;
        tracing::info!(
            behaviour = behaviour.name(),
            "behaviour switched (control socket): the control thread takes it at its next tick"
        );
        Ok(())
    }

    fn recover(&self) -> Result<String, String> {
        use crate::pipeline::supervisor::{FaultReason, SupervisorState};
        let Some(p) = self.pipeline_status() else { return Err("the control loop has not started".into()) };
        // Still connecting, waiting for the program (an operator stopped it, or another one
        // plays, before skind was ever Active): the re-arm is all there is to do.
        if p.state == SupervisorState::Connecting && p.problem == Some(FaultReason::ProgramNotPlaying) {
            self.shared.link.rearm.store(true, Ordering::Relaxed);
            return Ok(
                "the robot link is re-armed: skind's program replaces whatever plays, or is uploaded, once the \
                       arm can run it (powered on, brakes released, no safety stop); connecting goes on then"
                    .into(),
            );
        }
        let SupervisorState::Faulted(r) = p.state else {
            return Err(format!("nothing to recover from: the supervisor is {}", p.state.name()));
        };
        let manual = p.recovery == crate::pipeline::Recovery::Manual;
        match p.problem {
            // The operator's decision re-arms the robot link: a program an operator, an e-stop or
            // a protective stop ended (or another program that plays) is replaced by skind's once
            // the arm can run it. The supervisor's own recovery follows once it plays.
            Some(FaultReason::ProgramNotPlaying) => {
                self.shared.link.rearm.store(true, Ordering::Relaxed);
                let then = if manual { "; with recovery = \"manual\", recover again once it plays" } else { "" };
                if self.shared.link.foreign_program.load(Ordering::Relaxed) {
                    return Ok(format!(
                        "recovery from `{r}` requested: the program that plays is not skind's; skind's replaces it \
                         once the arm can run it (powered on, brakes released, no safety stop){then}"
                    ));
                }
                Ok(format!(
                    "recovery from `{r}` requested: the robot program is uploaded again once the arm can run it \
                     (powered on, brakes released, no safety stop){then}"
                ))
            }
            // A request the supervisor would refuse is refused here, with the reason: nothing
            // keeps it for later (the arm must not start on its own when the cause clears).
            Some(_) => {
                let problem = p.problem_text().unwrap_or_default();
                let then = if manual {
                    "recover again once it has cleared"
                } else {
                    "skind recovers on its own once it has cleared (recovery = \"auto\")"
                };
                Err(format!("recovery from `{r}` refused: the cause is still present ({problem}); {then}"))
            }
            None => {
                self.request(ControlRequest::Recover)?;
                Ok(format!("recovering from `{r}`: every check passes"))
            }
        }
    }

    fn noise_start(&self) -> Result<(), String> {
        if self.pipeline_status().is_some_and(|p| p.mode == SkinMode::Event) {
            return Err("noise statistics need data mode (events carry only changes): `skinctl mode data` first".into());
        }
        self.shared.noise.start();
        Ok(())
    }

    fn noise_stop(&self) -> Result<(), String> {
        self.shared.noise.stop();
        Ok(())
    }

    fn noise_report(&self, histograms: bool) -> Result<NoiseReport, String> {
        Ok(self.shared.noise.report(histograms))
    }

    fn set_baselines(&self, cells: &[CellBaseline]) -> Result<(), String> {
        self.shared.baselines.publish(cells).map(|_| ())
    }
}
