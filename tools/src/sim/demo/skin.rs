//! skin-sim on its own thread in real time over UDP, joint positions live from a UR controller's
//! RTDE interface as `skin-sim --rtde` does (for tests that run the `skind` binary).

use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::sim::skinsim::runner::{RunOptions, RunReport, SharedQ, run_realtime};
use crate::sim::skinsim::transport::Transport;
use crate::sim::skinsim::{Scenario, SimOptions, SkinSim, rtde_q};
use skind::config::Config;

/// A running skin-sim; [`SkinThread::finish`] stops it and returns its report.
pub struct SkinThread {
    stop: Arc<AtomicBool>,
    runner: Option<JoinHandle<RunReport>>,
    observer: Option<JoinHandle<()>>,
}

impl SkinThread {
    /// Starts the boxes of `cfg` (sending to each box's `listen` address). With `rtde`, waits up
    /// to 5 s for the first joint positions before the first step.
    pub fn start(
        cfg: &Config,
        scenario: Scenario,
        opts: SimOptions,
        rtde: Option<SocketAddr>,
        duration: Option<Duration>,
    ) -> Result<SkinThread, String> {
        let mut sim = SkinSim::new(cfg, scenario, opts).map_err(|e| format!("skin-sim: {e}"))?;
        let mut transport = Transport::udp(&cfg.skin().boxes, None).map_err(|e| format!("skin-sim: {e}"))?;
        let stop = Arc::new(AtomicBool::new(false));
        let mut observer = None;
        let mut live_q = None;
        if let Some(addr) = rtde {
            let q: SharedQ = Arc::new(Mutex::new(None));
            let stats = Arc::new(rtde_q::RtdeQStats::default());
            observer = Some(rtde_q::spawn(addr, cfg.rtde().frequency, q.clone(), stop.clone(), stats));
            let t0 = Instant::now();
            while q.lock().map(|g| g.is_none()).unwrap_or(true) {
                if t0.elapsed() > Duration::from_secs(5) {
                    stop.store(true, Ordering::Relaxed);
                    return Err(format!("skin-sim: no joint positions from {addr} within 5 s"));
                }
                std::thread::sleep(Duration::from_millis(5));
            }
            live_q = Some(q);
        }
        let run_opts = RunOptions { duration, tick_ns: None, live_q };
        let s = stop.clone();
        let runner = std::thread::Builder::new()
            .name("skin-sim".into())
            .spawn(move || run_realtime(&mut sim, &mut transport, &run_opts, &s))
            .map_err(|e| format!("skin-sim thread: {e}"))?;
        Ok(SkinThread { stop, runner: Some(runner), observer })
    }

    pub fn is_finished(&self) -> bool {
        self.runner.as_ref().is_none_or(|r| r.is_finished())
    }

    /// Stops the simulator (if still running) and its RTDE observer.
    pub fn finish(mut self) -> RunReport {
        self.stop.store(true, Ordering::Relaxed);
        let rep = self.runner.take().and_then(|r| r.join().ok()).unwrap_or_default();
        if let Some(o) = self.observer.take() {
            let _ = o.join();
        }
        rep
    }
}

impl Drop for SkinThread {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}
