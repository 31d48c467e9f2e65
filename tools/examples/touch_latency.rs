//! Touch-to-command latency, in-process over loopback: skin frame sent -> the RTDE package that
//! carries the reaction. Release build (docs/bench/daemon.md):
//!
//!   cargo run --release -p skind-tools --example touch_latency -- [data|event] [TOUCHES] [SECONDS_BETWEEN]
//!
//! ur-sim (port 0) and the daemon run in this process; a skin sender steps skin-sim's core on a
//! 1 ms real-time grid with the arm fixed at paper-push's q and a sphere that touches the forearm
//! every SECONDS_BETWEEN s (0.4 by default; a 1 ms step into 10 mm of contact, 50 ms held); the sender's grid slides by
//! 0.173 ms per touch (mod 2 ms) so that the touches sample every phase. For each touch:
//! - t_touch: just before the first frame whose sample of the pressed cell carries the force is
//!   sent (CLOCK_MONOTONIC, the daemon's clock);
//! - t_tick: the first control tick after t_touch whose trace has an active cell;
//! - t_cmd: when ur-sim received the RTDE input package carrying the reaction: the first package
//!   after t_tick whose velocity registers equal the qd_cmd of that tick or of a later one (ur-sim
//!   logs every input package with CLOCK_MONOTONIC).
//!
//! In event mode the arm comes to rest between touches, so most touches wake a resting daemon
//! (the ingress rings the control thread, whose tick rings the RTDE link, which sends at once).
//! - t_frame: the send time of the frame that made the cell active: the earliest frame sent after
//!   the tick before t_tick (less 200 us for frames in flight) and before t_tick. From t_touch to
//!   t_frame is the skin's own part (the sensor's rise, event thresholds, data mode's 4 ms
//!   sampling); t_cmd - t_frame is the daemon's: the issue's "skin frame arrival to the RTDE
//!   package that carries the reaction" (arrival on loopback is microseconds after sending).
//!
//! Prints p50/p99/max of t_tick and t_cmd from t_touch and from t_frame [us] as one JSON line.
//! With `TOUCH_TRACE=1`, also every touch's ticks and received packages (6 ms from the reaction
//! tick) on stderr: how a slow reaction left.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use skind::config::load;
use skind::daemon::{Daemon, Options, TraceSample};
use skind::runtime::rt::monotonic_ns;
use skind::skin::SkinMode;
use skind_tools::sim::skinsim::transport::Transport;
use skind_tools::sim::skinsim::{Outbox, Scenario, SimOptions, SkinSim};
use skind_tools::sim::ursim::{Flavour, SimConfig, UrSim};

fn scenario(touches: usize, period_s: f64) -> String {
    let mut s = String::from(
        "name = \"poke\"\nduration_s = 1000.0\n[robot]\nq = [0.0, -1.5708, 1.5708, -1.5708, -1.5708, 0.0]\n\
         [[object]]\nname = \"poke\"\nshape = \"sphere\"\nradius = 0.05\nanchor_link = 3\nstiffness = 1000.0\n",
    );
    let (far, pressed) = (0.163, 0.101); // gap 0.052 (out of proximity range), gap -0.010
    for k in 0..touches {
        let t0 = 0.5 + k as f64 * period_s;
        for (t, z) in [(t0, far), (t0 + 0.2, far), (t0 + 0.201, pressed), (t0 + 0.251, pressed), (t0 + 0.252, far)] {
            s += &format!("[[object.waypoint]]\nt = {t:.3}\np = [0.0825, 0.0, {z}]\n");
        }
    }
    s
}

fn pct(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() { f64::NAN } else { v[((v.len() - 1) as f64 * p).round() as usize] }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let mode = if args.get(1).map(String::as_str) == Some("event") { SkinMode::Event } else { SkinMode::Data };
    let touches: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(50);
    // Seconds between touches: 0.4 keeps the arm moving; 2.0 lets it come to rest in between.
    let period_s: f64 = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(0.4);
    let mut config = load(concat!(env!("CARGO_MANIFEST_DIR"), "/../config/tomm-right-arm.toml")).expect("config");
    let scenario = Scenario::parse(&scenario(touches, period_s)).expect("scenario");
    let free = || std::net::UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build().unwrap();
    rt.block_on(async {
        let mut sc = SimConfig::loopback(Flavour::ESeries);
        sc.initial_q = scenario.q_at(0.0);
        let ur = UrSim::start(sc).await.expect("ur-sim");
        config = config
            .with_edits(|f| {
                f.rtde.port = ur.rtde_addr().port();
                f.rtde.script_port = ur.primary_addr().unwrap().port();
                f.rtde.dashboard_port = ur.dashboard_addr().unwrap().port();
            })
            .expect("a valid edit");
        let listen = format!("127.0.0.1:{}", free());
        config = config
            .with_edits(|f| {
                f.skin.boxes[0].listen = Some(listen.clone());
                f.skin.boxes[0].command = Some(format!("127.0.0.1:{}", free()));
            })
            .expect("a valid edit");
        let mut transport = Transport::udp(&config.skin().boxes, Some(listen.parse().unwrap())).unwrap();
        let mut daemon =
            Daemon::start(&config, &Options { mode: Some(mode), trace: true, ..Options::default() }).await.unwrap();

        // Robot-state arrivals, polled from the state slot.
        let stop = Arc::new(AtomicBool::new(false));
        let states = Arc::new(Mutex::new(Vec::<u64>::new()));
        let (shared, st, stop2) = (daemon.shared.clone(), states.clone(), stop.clone());
        let poller = std::thread::spawn(move || {
            let mut last = 0;
            while !stop2.load(Ordering::Relaxed) {
                if let Some(s) = shared.robot_state.lock().ok().and_then(|mut r| r.read().ok())
                    && s.stamp_ns != last
                {
                    last = s.stamp_ns;
                    st.lock().unwrap().push(last);
                }
                std::thread::sleep(Duration::from_micros(100));
            }
        });
        // The skin sender: 1 ms real-time grid, commands answered.
        let sim_cfg = config.clone();
        let sender = std::thread::spawn(move || {
            let mut sim = SkinSim::new(&sim_cfg, scenario, SimOptions { mode: Some(mode), ..SimOptions::default() })
                .expect("sim");
            let ids: Vec<u16> = sim_cfg.skin().cells.iter().map(|c| c.id).collect();
            let mut out = Outbox::new();
            let mut rx = vec![0u8; 2048];
            let mut touch_ns = Vec::new();
            let mut sent_ns = Vec::with_capacity(1 << 16);
            let mut pressed = false;
            let start = Instant::now();
            let steps = ((0.5 + touches as f64 * period_s + 0.3) * 1000.0) as u64;
            for k in 0..steps {
                // The grid slides by 0.173 ms per touch period (mod 2 ms), so the touches sample
                // every phase against the control tick and the RTDE cycle.
                let slide = (k / (period_s * 1000.0) as u64 * 173_000) % 2_000_000;
                let due = start + Duration::from_millis(k) + Duration::from_nanos(slide);
                if let Some(d) = due.checked_duration_since(Instant::now()) {
                    std::thread::sleep(d);
                }
                while let Ok(Some((n, peer, recv))) = transport.recv(&mut rx) {
                    out.clear();
                    let _ = sim.handle_command_on(k * 1_000_000, &rx[..n], recv, &mut out);
                    for (b, f) in out.iter() {
                        let _ = transport.send_to(b, f, peer);
                    }
                }
                out.clear();
                sim.step_scripted(k * 1_000_000, &mut out);
                let force = ids.iter().filter_map(|id| sim.truth(*id)).fold(0.0f64, |m, t| m.max(t.force_n));
                let now_pressed = force > 1.0;
                if now_pressed && !pressed && k > 400 {
                    touch_ns.push(monotonic_ns());
                }
                pressed = now_pressed;
                for (b, f) in out.iter() {
                    sent_ns.push(monotonic_ns());
                    let _ = transport.send(b, f);
                }
            }
            (touch_ns, sent_ns)
        });
        let mut trace: Vec<TraceSample> = Vec::new();
        while !sender.is_finished() {
            tokio::time::sleep(Duration::from_millis(20)).await;
            daemon.drain_trace(&mut trace);
        }
        let (touches_ns, sent_ns) = sender.join().unwrap();
        tokio::time::sleep(Duration::from_millis(50)).await;
        daemon.drain_trace(&mut trace);
        stop.store(true, Ordering::Relaxed);
        poller.join().unwrap();
        let states = states.lock().unwrap().clone();
        let received = ur.with_controller(|c| c.received_log.clone());
        let rests = daemon.shared.loop_stats.woken();
        let (mut to_tick, mut to_cmd, mut frame_to_tick, mut frame_to_cmd) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for &t in &touches_ns {
            let Some(k) = trace.iter().position(|s| s.t_ns >= t && s.active_cells > 0 && s.is_active()) else {
                continue;
            };
            let tick = &trace[k];
            if tick.t_ns - t > 100_000_000 {
                continue; // not this touch's reaction (the daemon was not active)
            }
            to_tick.push((tick.t_ns - t) as f64 * 1e-3);
            // The frame that made the cell active arrived after the previous tick drained the
            // queue (it saw no active cell) and before this one: the earliest frame sent in that
            // window (200 us before the previous tick's start, for frames in flight) is the
            // conservative choice.
            let prev = if k > 0 { trace[k - 1].t_ns.max(t) } else { t };
            let frame = sent_ns.iter().copied().find(|&f| f + 200_000 >= prev && f <= tick.t_ns);
            // The first package after that tick that carries its command or a later tick's (a
            // package that left late carries the newer command).
            let later: Vec<[f64; 6]> = trace
                .iter()
                .filter(|s| s.t_ns >= tick.t_ns && s.t_ns < tick.t_ns + 100_000_000)
                .map(|s| s.qd_cmd)
                .collect();
            if std::env::var("TOUCH_TRACE").is_ok_and(|v| v == "1") {
                eprintln!("touch: tick at +{} us, qd_cmd {:?}", (tick.t_ns - t) / 1000, &tick.qd_cmd[..2]);
                for s in trace.iter().filter(|s| s.t_ns >= tick.t_ns && s.t_ns < tick.t_ns + 6_000_000) {
                    eprintln!("   tick +{} us qd {:?}", (s.t_ns - tick.t_ns) / 1000, &s.qd_cmd[..2]);
                }
                for (at, qd) in received.iter().filter(|(at, _)| *at + 4_000_000 > tick.t_ns && *at < tick.t_ns + 6_000_000) {
                    eprintln!("   recv {} us qd {:?}", (*at as i64 - tick.t_ns as i64) / 1000, &qd[..2]);
                }
            }
            if let Some((c, _)) = received.iter().find(|(at, qd)| *at > tick.t_ns && later.contains(qd)) {
                to_cmd.push((c - t) as f64 * 1e-3);
                if let Some(f) = frame {
                    frame_to_tick.push((tick.t_ns.saturating_sub(f)) as f64 * 1e-3);
                    frame_to_cmd.push((c - f) as f64 * 1e-3);
                }
            }
        }
        // Phase of the tick against the robot clock: from every tick to the next state arrival
        // (the phase lock aims at its 400 us lead).
        let mut lead: Vec<f64> = Vec::new();
        let mut j = 0;
        for s in &trace {
            while j < states.len() && states[j] <= s.t_ns {
                j += 1;
            }
            if let Some(&c) = states.get(j) {
                lead.push((c - s.t_ns) as f64 * 1e-3);
            }
        }
        let summary = daemon.stop(Duration::from_secs(2)).await;
        println!(
            "{{\"mode\":\"{}\",\"touches\":{},\"measured\":{},\"touch_to_tick_us\":{{\"p50\":{:.0},\"p99\":{:.0},\"max\":{:.0}}},\"touch_to_command_us\":{{\"p50\":{:.0},\"p99\":{:.0},\"max\":{:.0}}},\"frame_to_tick_us\":{{\"p50\":{:.0},\"p99\":{:.0},\"max\":{:.0}}},\"frame_to_command_us\":{{\"p50\":{:.0},\"p99\":{:.0},\"max\":{:.0}}},\"robot_states\":{},\"frames\":{},\"rests_woken\":{},\"tick_to_next_state_us\":{{\"p10\":{:.0},\"p50\":{:.0},\"p90\":{:.0}}}}}",
            if mode == SkinMode::Event { "event" } else { "data" },
            touches_ns.len(),
            to_cmd.len(),
            pct(&mut to_tick.clone(), 0.5),
            pct(&mut to_tick.clone(), 0.99),
            pct(&mut to_tick, 1.0),
            pct(&mut to_cmd.clone(), 0.5),
            pct(&mut to_cmd.clone(), 0.99),
            pct(&mut to_cmd, 1.0),
            pct(&mut frame_to_tick.clone(), 0.5),
            pct(&mut frame_to_tick.clone(), 0.99),
            pct(&mut frame_to_tick, 1.0),
            pct(&mut frame_to_cmd.clone(), 0.5),
            pct(&mut frame_to_cmd.clone(), 0.99),
            pct(&mut frame_to_cmd, 1.0),
            states.len(),
            summary.boxes[0].frames,
            rests,
            pct(&mut lead.clone(), 0.1),
            pct(&mut lead.clone(), 0.5),
            pct(&mut lead, 0.9),
        );
        drop(ur);
    });
}
