//! --rtde: the simulator's read-only RTDE observer follows ur-sim's joint positions while a
//! skind session holds the input registers.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use skind::rtde::{RegisterLayout, RtdeSession, SessionConfig};
use skind_tools::skinsim::rtde_q::{self, RtdeQStats};
use skind_tools::skinsim::runner::SharedQ;
use skind_tools::ursim::{Flavour, SimConfig, UrSim};

#[test]
fn observer_reads_actual_q_beside_the_daemon_session() {
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    let mut cfg = SimConfig::loopback(Flavour::ESeries);
    cfg.initial_q = [0.1, -1.2, 1.3, -1.4, -1.5, 0.6];
    let sim = rt.block_on(UrSim::start(cfg)).unwrap();
    let addr = sim.rtde_addr();
    // The daemon's session first: it owns the input registers.
    let session_cfg = SessionConfig {
        host: addr.ip().to_string(),
        port: addr.port(),
        frequency: 500.0,
        layout: RegisterLayout::new(24, 24).unwrap(),
        connect_timeout: Duration::from_secs(2),
        stale_after: Duration::from_millis(200),
    };
    let mut daemon = rt.block_on(RtdeSession::connect(&session_cfg)).unwrap();

    let q: SharedQ = Arc::new(Mutex::new(None));
    let stop = Arc::new(AtomicBool::new(false));
    let stats = Arc::new(RtdeQStats::default());
    let h = rtde_q::spawn(addr, 500.0, q.clone(), stop.clone(), stats.clone());
    let t0 = Instant::now();
    while stats.states.load(Ordering::Relaxed) < 50 {
        assert!(t0.elapsed() < Duration::from_secs(5), "no states");
        std::thread::sleep(Duration::from_millis(5));
    }
    assert_eq!(q.lock().unwrap().unwrap(), [0.1, -1.2, 1.3, -1.4, -1.5, 0.6]);
    assert_eq!(stats.errors.load(Ordering::Relaxed), 0);
    assert_eq!(stats.connects.load(Ordering::Relaxed), 1);
    // The daemon's session still streams.
    let st = rt.block_on(daemon.next_state()).unwrap();
    assert_eq!(st.actual_q, [0.1, -1.2, 1.3, -1.4, -1.5, 0.6]);
    stop.store(true, Ordering::Relaxed);
    h.join().unwrap();
}

#[test]
fn addresses_default_to_port_30004() {
    assert_eq!(rtde_q::rtde_addr("127.0.0.1").unwrap().port(), 30004);
    assert_eq!(rtde_q::rtde_addr("127.0.0.1:30010").unwrap().port(), 30010);
}
